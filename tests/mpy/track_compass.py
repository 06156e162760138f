# The compass's displacement (firmware/lib/trackcompass.py) under a MicroPython unix port (tests/test_trackcompass.py):
# the outputs of the cases in a JSON file (each [rc, rs, v_mm_s, mx, my, dt_ms]), one line "out <json>"; the
# heap run() allocates per step with the collector off ("run bytes/step N"); and, once the node's own modules
# are loaded (mlpq, sampling, track, as positioning has them), the heap trackcompass's import takes and a
# Compass's state ("code N state M").
#     micropython tests/mpy/track_compass.py cases.json
import gc
import json
import sys

import mlpq  # noqa: F401 - the node has these loaded: not the compass's
import sampling  # noqa: F401
import track  # noqa: F401

cases = json.load(open(sys.argv[1]))
gc.collect()
a0 = gc.mem_alloc()
import trackcompass  # noqa: E402

gc.collect()
a1 = gc.mem_alloc()
c = trackcompass.Compass(cases[0][0], cases[0][1], cases[0][2])
gc.collect()
print("code", a1 - a0, "state", gc.mem_alloc() - a1)

out = []
for rc, rs, v, mx, my, dt in cases:
    k = trackcompass.Compass(rc, rs, v)
    ok = k.run(mx, my, dt)
    out.append([k.out[0], k.out[1], k.out[2], ok])
print("out", json.dumps(out))

STEPS = 200
fields = [(c_[3], c_[4], c_[5]) for c_ in cases]
n = len(fields)
gc.collect()
gc.disable()
b0 = gc.mem_alloc()
for i in range(STEPS):
    f = fields[i % n]
    c.run(f[0], f[1], f[2])
b1 = gc.mem_alloc()
gc.enable()
print("run bytes/step", (b1 - b0) / STEPS)
