# The heap the node's grid filter allocates per step (tests/test_track.py): the cells model of
# tests/vectors/track.json, its filter stepped STEPS times through run() (integers in, self.out out) with the
# collector off, and gc.mem_alloc() read before and after; likewise through step() (the floats the POSITION
# frame takes) and the Kalman filter's step(), whose figures are printed, not held to zero.
#     micropython tests/mpy/track_alloc.py tests/vectors/track.json
import gc
import json
import sys
from binascii import unhexlify

import mlpq
import track

STEPS = 200
data = json.load(open(sys.argv[1]))
cells = mlpq.Model(unhexlify(data["models"]["cells"]))
pos = mlpq.Model(unhexlify(data["models"]["position"]))
grid = [c for c in data["cases"] if c["kind"] == "grid"][0]["steps"]
logits = [mlpq.new_array("i", len(s["logits"])) for s in grid]
for k in range(len(grid)):
    for o in range(len(grid[k]["logits"])):
        logits[k][o] = grid[k]["logits"][o]
g = track.for_model(cells)
k = track.for_model(pos)
n = len(logits)
g.run(logits[0], 0, 0, 0, False)  # the first step (a restart) before the count
z = (1.0, 2.0)
r = (0.3, 0.0, 0.3)


def per_step(fn):
    gc.collect()
    gc.disable()
    a0 = gc.mem_alloc()
    for i in range(STEPS):
        fn(i)
    a1 = gc.mem_alloc()
    gc.enable()
    return (a1 - a0) / STEPS


def grid_run(i):
    if i % 3:
        g.run(logits[i % n], 500, 240 - (i % 7) * 40, 60, True)
    else:
        g.run(logits[i % n], 500, 0, 0, False)


def grid_step(i):
    g.step(logits[i % n], 0.5, None if i % 3 == 0 else (0.24, 0.06))


def kalman_step(i):
    k.step(z, r, 0.5, None if i % 3 == 0 else (0.24, 0.06))


flags = 0


def grid_flags(i):
    global flags
    grid_run(i)
    flags |= g.out[5]


print("grid run bytes/step", per_step(grid_run))
per_step(grid_flags)  # the same steps again, their flags kept: restarts and gated fixes among them
print("grid step bytes/step", per_step(grid_step))
print("kalman step bytes/step", per_step(kalman_step))
print("flags seen", flags)
