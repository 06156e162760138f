# Checks tests/vectors/mlpq.json under MicroPython: plain and viper paths equal the host's int8 reference,
# for both output heads.
import json
import sys
from binascii import unhexlify

import mlpq

data = json.load(open(sys.argv[1]))
bad = total = 0
for head in sorted(data):
    art = unhexlify(data[head]["artifact_hex"])
    models = [("plain", mlpq.Model(art))]
    if sys.implementation.name == "micropython":
        import mlpq_fast

        models.append(("viper", mlpq_fast.FastModel(art)))
    for name, m in models:
        for v in data[head]["vectors"]:
            total += 1
            out = m.outputs(m.hidden(m.quantize(v["x"])))
            pos = m.position(out)  # the fast path takes its own buffer
            acc = list(out)
            if acc != v["acc"] or list(pos) != v["pos"]:  # bit for bit
                bad += 1
                print("mismatch", head, name, v["x"], acc, v["acc"])
print(f"{total - bad} passed, {bad} failed")
sys.exit(1 if bad else 0)
