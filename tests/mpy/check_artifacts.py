"""Parse int8 artifacts with the firmware's own loader under whatever interpreter runs this, as the node does.

    MICROPYPATH=firmware/lib micropython tests/mpy/check_artifacts.py A.mfq B.mfq ...

One line per file: `refused MESSAGE` (mlpq.load raised ValueError: the node answers MODEL_MISMATCH with
MESSAGE), `accepted X Y` (the model loaded and predicted X, Y from an input of -60 everywhere), or
`crash NAME MESSAGE` (anything else: what would have stopped the node). Then `done N`. The node's loader is
mlpq.load with mlpq_fast.FastModel under MicroPython, mlpq.Model under CPython.
"""

import sys

import mlpq

if sys.implementation.name == "micropython":
    import mlpq_fast

    CLS = mlpq_fast.FastModel
else:
    CLS = mlpq.Model


def one(path):
    try:
        m = mlpq.load(path, CLS)
    except ValueError as e:
        return "refused " + str(e)
    except Exception as e:
        return "crash " + type(e).__name__ + " " + str(e)
    try:
        x, y = m.predict([-60.0] * m.d)
    except Exception as e:
        return "crash " + type(e).__name__ + " " + str(e)
    return "accepted " + str(x) + " " + str(y)


for p in sys.argv[1:]:
    print(one(p))
print("done", len(sys.argv) - 1)
