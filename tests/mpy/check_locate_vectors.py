# Checks tests/vectors/locate.json under MicroPython: the node's estimate, with the plain and the viper
# inference, equals the firmware's answers under CPython bit for bit.
import json
import sys
from binascii import unhexlify

import locate
import mlpq
import sampling

PERIOD = 1 << 30


def diff(a, b):
    half = PERIOD >> 1
    return ((a - b + half) % PERIOD) - half


data = json.load(open(sys.argv[1]))
classes = [("plain", mlpq.Model)]
if sys.implementation.name == "micropython":
    import mlpq_fast

    classes.append(("viper", mlpq_fast.FastModel))
bad = total = 0
for name, cls in classes:
    models = {}
    for k in data["models"]:
        models[k] = cls(unhexlify(data["models"][k]))
    for c in data["cases"]:
        total += 1
        win = locate.Windows(data["anchors"], data["n"])
        for a, r, t in c["beacons"]:
            win.add_beacon(a, r, t)
        for m in c["mag"]:
            win.add_mag(m)
        cal = None if c["cal"] is None else sampling.calibration(c["cal"][0], c["cal"][1])
        rot = None if c["heading_cdeg"] is None else sampling.cos_sin_cdeg(c["heading_cdeg"])
        fix = locate.estimate(
            win, models[c["model"]], c["now"], c["horizon_ms"], diff, c["gain"], cal, rot, c["heading_stale"]
        )
        got = None if fix is None else [fix[0], fix[1], list(fix[2]), fix[3], fix[4]]
        if got != c["expected"]:
            bad += 1
            print("mismatch", name, c["model"], got, c["expected"])
print(str(total - bad) + " passed, " + str(bad) + " failed")
sys.exit(1 if bad else 0)
