# The heap the node's tracking filters allocate per step (tests/test_track.py): the cells model of
# tests/vectors/track.json, its grid filter stepped STEPS times through run() (integers in, self.out out)
# with the collector off, and gc.mem_alloc() read before and after; the position model's Kalman filter
# likewise through its run() (fixes, odometry, outliers and restarts among them); and both through step()
# (the floats the POSITION frame takes), whose figures are printed, not held to zero; and the field filter
# (trackfield.py) of the vectors' field map through run() on its first case's fixes.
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


def per_step(fn, steps=STEPS):
    gc.collect()
    gc.disable()
    a0 = gc.mem_alloc()
    for i in range(steps):
        fn(i)
    a1 = gc.mem_alloc()
    gc.enable()
    return (a1 - a0) / steps


def grid_run(i):
    if i % 3:
        g.run(logits[i % n], 500, 240 - (i % 7) * 40, 60, True)
    else:
        g.run(logits[i % n], 500, 0, 0, False)


def grid_step(i):
    g.step(logits[i % n], 0.5, None if i % 3 == 0 else (0.24, 0.06))


def kalman_step(i):
    k.step(z, r, 0.5, None if i % 3 == 0 else (0.24, 0.06))


kal = [c for c in data["cases"] if c["kind"] == "kalman"][0]["steps"]  # the kidnapped robot's track
kin = []
for s in kal:
    o = s["odo"]
    kin.append(
        (round(s["z"][0] * 1000), round(s["z"][1] * 1000), round(s["r"][0] * 1000000),
         round(s["r"][1] * 1000000), round(s["r"][2] * 1000000), round(s["dt"] * 1000),
         0 if o is None else round(o[0] * 1000), 0 if o is None else round(o[1] * 1000), o is not None)
    )  # fmt: skip
k.run(*kin[0])


def kalman_run(i):
    a = kin[i % len(kin)]
    if i % 4 == 1:  # odometry on some steps that have none
        k.run(a[0], a[1], a[2], a[3], a[4], a[5], 240, -60, True)
    else:
        k.run(a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8])


def kalman_flags(i):
    global kflags
    kalman_run(i)
    kflags |= k.out[5]


flags = kflags = 0


def grid_flags(i):
    global flags
    grid_run(i)
    flags |= g.out[5]


# the field filter (trackfield.FieldFilter) of the vectors' spec, through run() on its first case's steps
import trackfield  # noqa: E402

ff = data["field_filter"]
spec = list(ff["spec"])
spec[5], spec[6] = unhexlify(spec[5]), mlpq.new_array("b", len(ff["spec"][6]))
for j in range(len(ff["spec"][6])):
    spec[6][j] = ff["spec"][6][j]
fld = trackfield.FieldFilter(tuple(spec), tuple(ff["params"]), tuple(ff["cov"]))
fsteps = data["field_cases"][0]["steps"]
fms = []
for s in fsteps:
    a = mlpq.new_array("i", 6)
    for j in range(6):
        a[j] = s["m"][j]
    fms.append(a)
fld.run(fms[0], 0, 0, 0, False)
fflags = 0


def field_run(i):
    global fflags
    m = fms[i % len(fms)]
    if i % 3 == 2:  # as track.Tracker runs it: the Kalman filter's arguments, the field given before
        for j in range(2, 6):  # (the harness's own: a tuple of four would allocate)
            fld.m[j] = m[j]
        fld.run(m[0], m[1], 0, 0, 0, 500, 80, -40, True)
    elif i % 3:
        fld.run(m, 500, 120 - (i % 5) * 40, 60, True)
    else:
        fld.run(m, 500, 0, 0, False)
    fflags |= fld.out[5]


# the ends of its ranges: the largest lattice (SIDE_MAX x SQUARES_MAX // SIDE_MAX, every square free), the
# map at +-127 with the finest scale and a sigma below it, a fix and a field far off, the longest step and
# odometry: no value grows beyond a small integer (which would allocate on the 32-bit port)
bx, by = trackfield.SIDE_MAX, trackfield.SQUARES_MAX // trackfield.SIDE_MAX
big = mlpq.new_array("b", 3 * bx * by)
for j in range(len(big)):
    big[j] = 127 if (j * 7) % 3 else -127
ends = trackfield.FieldFilter(
    (200, -5000, 3000, bx, by, bytes([255] * ((bx * by + 7) // 8)), big, (0, 0, 0), (1, 1, 1),
     (0.0001, 0.0001, 0.0001), 1.0), (4.0, 20.0, 10.0, 13.8, 0.5, 3), (1e-6, 0.0, 1e-6)
)  # fmt: skip
far = [mlpq.new_array("i", 6) for _ in range(3)]
for j, v in enumerate((1000000, -1000000, 50000000, -50000000, 50000000, 3)):
    far[0][j] = v
for j, v in enumerate((-5000, 3000, -127, 127, -127, 3)):
    far[1][j] = v
for j, v in enumerate((7000, 8000, 0, 0, 90000, 1)):
    far[2][j] = v


def ends_run(i):
    global fflags
    if i % 2:
        ends.run(far[i % 3], 10000, 20000 if i % 4 == 1 else -20000, -20000, True)
    else:
        ends.run(far[i % 3], 10000, 0, 0, False)
    fflags |= ends.out[5]


ends.run(far[0], 0, 0, 0, False)
print("field ends bytes/step", per_step(ends_run, 12))
print("field run bytes/step", per_step(field_run))
print("field flags seen", fflags)
print("grid run bytes/step", per_step(grid_run))
per_step(grid_flags)  # the same steps again, their flags kept: restarts and gated fixes among them
print("grid step bytes/step", per_step(grid_step))
print("kalman step bytes/step", per_step(kalman_step))
print("kalman run bytes/step", per_step(kalman_run))
per_step(kalman_flags)
print("flags seen", flags)
print("kalman flags seen", kflags)
