# Checks tests/vectors/track.json under MicroPython: the node's tracking filters (track.py; with the compass,
# trackcompass.py, on the compass cases), fed by the plain and the viper inference, give the firmware's answers
# under CPython: both filters compute in integers, so their outputs are the same integers, here as floats
# (mm / 1000 ...) to within 1e-12: MicroPython's float parser may read the file's decimals one ulp away from
# CPython's. The field filter's cases (trackfield.py) are checked on its run()'s integers, exactly.
import json
import sys
from binascii import unhexlify

import mlpq
import track
import trackcompass
import trackfield

data = json.load(open(sys.argv[1]))
classes = [("plain", mlpq.Model)]
if sys.implementation.name == "micropython":
    import mlpq_fast

    classes.append(("viper", mlpq_fast.FastModel))


def same(got, want):
    if got[3] != want[3]:
        return False
    vals = [(got[0], want[0]), (got[1], want[1])] + [(got[2][i], want[2][i]) for i in range(3)]
    for a, b in vals:
        if abs(a - b) > 1e-12 * (1 + abs(b)):
            return False
    return True


def diff(a, b):
    return a - b


def compass_case(c, cls):
    """The node's Tracker fed the compass (trackcompass.Compass.give, as positioning feeds it): the
    first step whose output differs, or -1."""
    m = cls(unhexlify(data["models"][c["model"]]))
    t = track.Tracker()
    t.prepare(m)
    cp = trackcompass.of_model(m)
    now = 0
    for i in range(len(c["steps"])):
        s = c["steps"][i]
        now += s["dt_ms"]
        if s["odo"] is not None:
            t.odometry(s["odo"][0], s["odo"][1])
        cp.give(t, s["mag"], now, diff)
        x, y = m.predict(s["vec"])
        got = t.fix(m, x, y, (m.cov[0], m.cov[1], m.cov[2]), now, diff)
        if not same(got, c["expected"][i]):
            print("mismatch", c["model"], i, got, c["expected"][i])
            return i
    return -1


bad = total = 0
for name, cls in classes:
    for c in data["cases"]:
        total += 1
        if c["kind"] == "compass":
            bad += compass_case(c, cls) >= 0
            continue
        cells = cls(unhexlify(data["models"]["cells"]))
        if c["kind"] == "kalman":
            f = track.for_model(cls(unhexlify(data["models"]["position"])))
        else:
            f = track.for_model(cells)
        for i in range(len(c["steps"])):
            s = c["steps"][i]
            odo = None if s["odo"] is None else (s["odo"][0], s["odo"][1])
            if c["kind"] == "kalman":
                got = f.step((s["z"][0], s["z"][1]), (s["r"][0], s["r"][1], s["r"][2]), s["dt"], odo)
            else:
                if c["kind"] == "model":
                    cells.predict(s["vec"])
                    logits = cells.cell_logits()
                else:
                    logits = s["logits"]
                got = f.step(logits, s["dt"], odo)
            if not same(got, c["expected"][i]):
                bad += 1
                print("mismatch", name, c["kind"], i, got, c["expected"][i])
                break
print(str(total - bad) + " passed, " + str(bad) + " failed")


def field_filter(filt):
    """The field filter of the vectors' spec (tools/gen_track_vectors.py field_filter)."""
    s = list(filt["spec"])
    s[5], s[6] = unhexlify(s[5]), mlpq.new_array("b", len(s[6]))
    for i in range(len(filt["spec"][6])):
        s[6][i] = filt["spec"][6][i]
    return trackfield.FieldFilter(tuple(s), tuple(filt["params"]), tuple(filt["cov"]))


# the field filter's cases: its run()'s integers, exactly; the filter of the vectors' spec, then those of
# the version-10 models' field map part (as mlpq reads it: the same spec)
fbad = 0
m = mlpq.new_array("i", 6)
makers = [lambda: field_filter(data["field_filter"])]
for name in ("position_field", "position_field_compass"):
    makers.append(
        lambda name=name: trackfield.FieldFilter(
            mlpq.Model(unhexlify(data["models"][name])).track[11], tuple(data["field_filter"]["params"]),
            tuple(data["field_filter"]["cov"]))
    )  # fmt: skip
runs = [(c, mk) for c in data["field_cases"] for mk in makers]
for c, mk in runs:
    f = mk()
    for i in range(len(c["steps"])):
        s = c["steps"][i]
        for j in range(6):
            m[j] = s["m"][j]
        o = s["odo_mm"]
        if o is None:
            f.run(m, s["dt_ms"], 0, 0, False)
        else:
            f.run(m, s["dt_ms"], o[0], o[1], True)
        if list(f.out) != c["expected"][i]:
            fbad += 1
            print("mismatch field", i, list(f.out), c["expected"][i])
            break
print("field " + str(len(runs) - fbad) + " passed, " + str(fbad) + " failed")
sys.exit(1 if bad or fbad else 0)
