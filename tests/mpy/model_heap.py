# Measures, for each artifact path given, the heap a loaded model holds: gc.mem_alloc() after gc.collect()
# before and after mlpq.load (plain Model and FastModel), the bytes allocated while loading with the
# collector off (the load's peak, transients included), and bytes allocated per inference. One line each:
# path class resident peak per_inference
import gc
import sys

import mlpq
import mlpq_fast


def measure(path, cls):
    gc.collect()
    a0 = gc.mem_alloc()
    gc.disable()
    m = mlpq.load(path, cls)
    peak = gc.mem_alloc() - a0
    gc.enable()
    gc.collect()
    resident = gc.mem_alloc() - a0
    vec = [-60.0] * m.d
    m.predict(vec)
    gc.collect()
    gc.disable()
    b0 = gc.mem_alloc()
    n = 10 if cls is not mlpq.Model else 1  # the plain path's big ints would fill the heap
    for _ in range(n):
        m.predict(vec)
    per = (gc.mem_alloc() - b0) // n
    gc.enable()
    hd = (m.d, m.h, m.head, m.c, len(m.lut), len(m.anchor_ids), len(m.feature_set), m.out_planes)
    return resident, peak, per, hd


for path in sys.argv[1:]:
    for name, cls in (("plain", mlpq.Model), ("fast", mlpq_fast.FastModel)):
        resident, peak, per, hd = measure(path, cls)
        print(path, name, resident, peak, per, " ".join(str(v) for v in hd))
        gc.collect()
