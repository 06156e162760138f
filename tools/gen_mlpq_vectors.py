#!/usr/bin/env python3
"""Write tests/vectors/mlpq.json: int8 artifacts, raw feature vectors and the int8 reference's outputs.

Artifacts quantised from seeded random networks: the position head (two output planes), the cells head with
one output plane (what mlp-cells exports) and with two ("cells2"); the expected outputs come from the
firmware's own mlpq module under CPython. Tests check the same vectors under the MicroPython unix port (plain and viper).
Usage: python tools/gen_mlpq_vectors.py [--check]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from magfuse.export import FloatMLP, int8_artifact
from magfuse.fw import mlpq

OUT = Path(__file__).resolve().parents[1] / "tests" / "vectors" / "mlpq.json"


def _float_model(rng, x, h: int, n_cells: int, planes: int = 2) -> FloatMLP:
    """A seeded random network on x's range: the position head, or a cells head of n_cells cells."""
    d = x.shape[1]
    w1, b1 = rng.normal(0, 0.6, (h, d)), rng.normal(0, 0.4, h)
    cov = np.array([0.4, 0.05, 0.3])
    common = ("rssi+bxbybz", [1, 2, 3, 4, 5], -100.0, x[:30].min(0), x[:30].max(0), w1, b1)
    if not n_cells:
        lo, hi = np.array([0.2, 0.2]), np.array([11.8, 7.8])
        return FloatMLP(*common, rng.normal(0, 0.3, (2, h)), rng.normal(0, 0.1, 2), lo, hi, cov)
    one = np.ones(2)
    w2, b2 = rng.normal(0, 1.5, (n_cells, h)), rng.normal(0, 0.5, n_cells)
    cent = rng.uniform([0.2, 0.2], [11.8, 7.8], (n_cells, 2))
    return FloatMLP(*common, w2, b2, -one, one, cov, cent, planes)


def build() -> dict:
    rng = np.random.default_rng(20261214)
    x = np.column_stack([np.round(rng.uniform(-97, -35, (40, 5))), rng.normal([8, -14, -43], 9, (40, 3))])
    x[3, 1] = -100.0  # an anchor not heard
    x[7] = x[7] * 1.8  # outside the training range: inputs clamp
    rows = [[round(float(v), 6) for v in r] for r in x]
    out = {}
    for head, h, n_cells, planes in (("position", 24, 0, 2), ("cells", 16, 37, 1), ("cells2", 16, 37, 2)):
        art = int8_artifact(_float_model(rng, x, h, n_cells, planes))
        model = mlpq.Model(art)
        vecs = []
        for r in rows:
            acc = model.outputs(model.hidden(model.quantize(r)))
            vecs.append({"x": r, "acc": acc, "pos": list(model.position(acc))})
        out[head] = {"artifact_hex": art.hex(), "vectors": vecs}
    return out


def main() -> int:
    data = build()
    text = json.dumps(data, indent=1) + "\n"
    if "--check" in sys.argv:
        if OUT.read_text() != text:
            print(f"{OUT.name} differs from what the code produces now; regenerate it")
            return 1
        print(f"{OUT.name} is up to date")
        return 0
    OUT.write_text(text)
    sizes = ", ".join(f"{k} {len(v['artifact_hex']) // 2} bytes" for k, v in data.items())
    print(f"wrote {OUT} (artifacts: {sizes}; {len(data['position']['vectors'])} vectors each)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
