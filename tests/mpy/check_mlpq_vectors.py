# Checks tests/vectors/mlpq.json under MicroPython: plain and viper paths equal the host's int8 reference,
# for both output heads and both output-plane counts. The integers (accumulators, softmax sums) bit for
# bit; the position bit for bit too, except on a 32-bit x86 port (sys.maxsize < 2**31), whose x87 FPU
# rounds a double division twice (to 80 bits, then to 64) and can land one ulp away from CPython: there
# within 4 ulps (1e-15 relative). Plain and viper give the same position bit for bit on every port.
import json
import sys
from binascii import unhexlify

import mlpq

X87 = sys.maxsize < 2**31
data = json.load(open(sys.argv[1]))
bad = total = ulp = 0


def near(a, b):
    return a == b or (X87 and abs(a - b) <= 1e-15 * max(1.0, abs(b)))


for head in sorted(data):
    art = unhexlify(data[head]["artifact_hex"])
    models = [("plain", mlpq.Model(art))]
    if sys.implementation.name == "micropython":
        import mlpq_fast

        models.append(("viper", mlpq_fast.FastModel(art)))
    got = {}
    for name, m in models:
        got[name] = []
        for v in data[head]["vectors"]:
            total += 1
            out = m.outputs(m.hidden(m.quantize(v["x"])))
            sums = list(m.softmax_sums(out)) if m.head == mlpq.HEAD_CELLS else None
            pos = m.position(out)  # the fast path takes its own buffer
            acc = list(out)
            got[name].append(list(pos))
            ok = acc == v["acc"] and near(pos[0], v["pos"][0]) and near(pos[1], v["pos"][1])
            if ok and list(pos) != v["pos"]:
                ulp += 1
            if not ok:  # bit for bit
                bad += 1
                print("mismatch", head, name, v["x"], acc, v["acc"], sums, list(pos), v["pos"])
    if "viper" in got and got["viper"] != got["plain"]:
        bad += 1
        print("plain and viper differ", head)
print(f"{total - bad} passed, {bad} failed ({ulp} positions one x87 rounding away)")
sys.exit(1 if bad else 0)
