# The compass's displacement (firmware/lib/trackcompass.py) under a MicroPython unix port (tests/test_trackcompass.py):
# the outputs of the cases in a JSON file (each [rc, rs, v_mm_s, still_nt, [[mx, my, mz, dt_ms], ...]]: one
# Compass stepped through its fixes), one line "out <json>"; the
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
c = trackcompass.Compass(cases[0][0], cases[0][1], cases[0][2], cases[0][3])
gc.collect()
print("code", a1 - a0, "state", gc.mem_alloc() - a1)

out = []
for rc, rs, v, still, steps in cases:
    k = trackcompass.Compass(rc, rs, v, still)
    for mx, my, mz, dt in steps:
        state = k.run(mx, my, mz, dt)
        out.append([k.out[0], k.out[1], k.out[2], state])
print("out", json.dumps(out))

STEPS = 200
fields = [f for c_ in cases for f in c_[4]]
n = len(fields)
for f in fields:  # once before the count: what a first call sets up is not a step's
    c.run(f[0], f[1], f[2], f[3])


def per_step():
    gc.collect()
    gc.disable()
    b0 = gc.mem_alloc()
    for i in range(STEPS):
        f = fields[i % n]
        c.run(f[0], f[1], f[2], f[3])
    b1 = gc.mem_alloc()
    gc.enable()
    return (b1 - b0) / STEPS


print("run bytes/step", per_step())
