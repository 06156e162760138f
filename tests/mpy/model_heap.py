# Measures, for each artifact path given, the heap a loaded model holds: gc.mem_alloc() after gc.collect()
# before and after a load (plain Model and FastModel, mlpq.load's steps one by one), the bytes allocated
# while reading with the collector off (the read's peak, transients included), the bytes the validation
# allocates (mlpqcheck, imported and let go, once the file is closed), and bytes allocated per inference.
# One line each: path class resident peak per_inference check, and its header fields.
import gc
import os
import sys

import mlpq
import mlpq_fast


def measure(path, cls):
    gc.collect()
    a0 = gc.mem_alloc()
    gc.disable()
    with open(path, "rb") as f:  # mlpq.load: the read, then the checks and prepare() once the file is closed
        m = cls(None, f, os.stat(path)[6])
    peak = gc.mem_alloc() - a0
    gc.enable()
    gc.collect()
    c0 = gc.mem_alloc()
    gc.disable()
    mlpq.validate(m)
    check = gc.mem_alloc() - c0
    gc.enable()
    m.prepare()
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
    deep = "-".join(str(mlpq.count(layer[1])) for layer in m.deep) or "-"  # the deeper layers' widths
    hd = (m.d, m.h, m.head, m.c, mlpq.count(m.lut), len(m.anchor_ids), len(m.feature_set), m.out_planes, deep)
    return resident, peak, per, check, hd


# What the node already holds by its first load: features (locate imports it), and the names the checks'
# module (mlpqcheck, imported for each load's validation and let go after it) interns once per process.
import features  # noqa: E402, F401

# Both classes loaded and run once: what a process's first loads and inferences intern or allocate once
# (16 bytes seen; mlpqsize's margin holds it) is not the measured model's.
for cls in (mlpq.Model, mlpq_fast.FastModel):
    m = mlpq.load(sys.argv[1], cls)
    m.predict([-60.0] * m.d)
m = None
gc.collect()

for path in sys.argv[1:]:
    for name, cls in (("plain", mlpq.Model), ("fast", mlpq_fast.FastModel)):
        resident, peak, per, check, hd = measure(path, cls)
        print(path, name, resident, peak, per, check, " ".join(str(v) for v in hd))
        gc.collect()
