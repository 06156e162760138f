#!/usr/bin/env python3
"""Write tests/vectors/locate.json: positioning windows and what the node's estimate makes of them.

Each case is a window state (per anchor the beacons in arrival order with their ticks, the magnetometer's
raw counts), the board's clock, horizon and calibration, and an int8 model; the expected fix comes from the
firmware's own locate module under CPython. tests/test_locate.py checks the same vectors under the
MicroPython unix ports (plain and viper inference) and against the host's numpy twin (magfuse.locate).
Usage: python tools/gen_locate_vectors.py [--check]
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import vectorfile

from magfuse.export import FloatMLP, int8_artifact
from magfuse.fw import hmc5883l, locate, mlpq, sampling, wirepos

OUT = Path(__file__).resolve().parents[1] / "tests" / "vectors" / "locate.json"
ANCHORS = [1, 2, 3, 4, 5]
N = 10
PERIOD = wirepos.TICKS_PERIOD


def _model(rng, fset: str, cells: int) -> bytes:
    """A seeded random network over the room's input range: the position head, or cells cells."""
    mag_w = {"rssi": 0, "rssi+bxbybz": 3, "rssi+bxy_bz": 2}[fset]
    lo = np.r_[np.full(5, -100.0), [-40.0, -40.0, -60.0][:mag_w]]
    hi = np.r_[np.full(5, -25.0), [40.0, 40.0, 0.0][:mag_w]]
    if fset == "rssi+bxy_bz":
        lo[5:], hi[5:] = [0.0, -60.0], [60.0, 0.0]
    d, h = len(lo), 12
    w1, b1 = rng.normal(0, 0.7, (h, d)), rng.normal(0, 0.3, h)
    cov = np.array([0.3, 0.02, 0.25])
    if not cells:
        w2, b2 = rng.normal(0, 0.4, (2, h)), rng.normal(0, 0.1, 2)
        fm = FloatMLP(
            fset, ANCHORS, -100.0, lo, hi, w1, b1, w2, b2, np.array([0.2, 0.2]), np.array([6.4, 3.4]), cov
        )
    else:
        w2, b2 = rng.normal(0, 1.5, (cells, h)), rng.normal(0, 0.5, cells)
        cent = rng.uniform([0.2, 0.2], [6.4, 3.4], (cells, 2))
        fm = FloatMLP(fset, ANCHORS, -100.0, lo, hi, w1, b1, w2, b2, -np.ones(2), np.ones(2), cov, cent)
    return int8_artifact(fm)


def _case(rng, model_name: str, now: int, **kw) -> dict:
    """One window state: beacons at 20 ms per anchor up to now (ticks wrap), some anchors sparse or old."""
    beacons = []
    for a in ANCHORS:
        k = int(rng.integers(0, 16)) if kw.get("sparse") else 14
        age0 = 3000 if a == kw.get("old_anchor") else 0  # every beacon of this one is past the horizon
        for j in range(k):
            t = (now - age0 - 20 * (k - 1 - j)) % PERIOD
            beacons.append([a, int(np.clip(round(rng.normal(-60 - 4 * a, 3)), -127, 0)), t])
    order = rng.permutation(len(beacons)) if kw.get("shuffle") else np.arange(len(beacons))
    beacons = [beacons[i] for i in order]  # interleaved anchors, each anchor's in time order
    beacons.sort(key=lambda b: (b[2] - now + PERIOD // 2) % PERIOD)
    n_mag = kw.get("n_mag", 12)
    field = np.array([180.0, -120.0, -470.0])
    mag = [[int(v) for v in np.round(field + rng.normal(0, 3, 3))] for _ in range(n_mag)]
    if kw.get("overflow"):
        mag[0][2] = hmc5883l.OVERFLOW
    case = {
        "model": model_name,
        "now": now,
        "horizon_ms": 1500,
        "gain": 1,
        "beacons": beacons,
        "mag": mag,
        "cal": kw.get("cal"),
        "heading_cdeg": kw.get("heading_cdeg"),
        "heading_stale": bool(kw.get("stale")),
    }
    return case


def run_case(case: dict, models: dict, cls=None):
    """The firmware's fix for one case (a tuple, or None), with the model class cls (mlpq.Model)."""
    win = locate.Windows(ANCHORS, N)
    for a, r, t in case["beacons"]:
        win.add_beacon(a, r, t)
    for m in case["mag"]:
        win.add_mag(m)
    cal = None if case["cal"] is None else sampling.calibration(case["cal"][0], case["cal"][1])
    rot = None if case["heading_cdeg"] is None else sampling.cos_sin_cdeg(case["heading_cdeg"])
    model = (cls or mlpq.Model)(bytes.fromhex(models[case["model"]]))

    def diff(a, b):
        return wirepos.ticks_diff(a, b)

    return locate.estimate(
        win, model, case["now"], case["horizon_ms"], diff, case["gain"], cal, rot, case["heading_stale"]
    )


def _plain(fix):
    if fix is None:
        return None
    x, y, cov, flags, missing = fix
    return [x, y, list(cov), flags, missing]


def build() -> dict:
    rng = np.random.default_rng(20261217)
    models = {
        "pos_bxbybz": _model(rng, "rssi+bxbybz", 0).hex(),
        "cells_bxy_bz": _model(rng, "rssi+bxy_bz", 9).hex(),
        "pos_rssi": _model(rng, "rssi", 0).hex(),
    }
    cal = [[1.02, 0.01, 0.0, -0.02, 0.97, 0.01, 0.0, 0.02, 1.01], [12.5, -8.0, 4.0]]
    cases = [
        _case(rng, "pos_bxbybz", 123456),
        _case(rng, "pos_bxbybz", 150, shuffle=True),  # the window spans the 2**30 wrap
        _case(rng, "pos_bxbybz", 99000, sparse=True, n_mag=4),
        _case(rng, "pos_bxbybz", 5000, old_anchor=3, overflow=True),
        _case(rng, "pos_bxbybz", 77777, cal=cal, heading_cdeg=9000),
        _case(rng, "pos_bxbybz", 77777, cal=cal, heading_cdeg=31450, stale=True),
        _case(rng, "cells_bxy_bz", PERIOD - 40, cal=cal),
        _case(rng, "cells_bxy_bz", 60000, sparse=True),
        _case(rng, "pos_rssi", 42, old_anchor=1),
        _case(rng, "pos_bxbybz", 31000, n_mag=0),  # no field: no fix
    ]
    for c in cases:
        c["expected"] = _plain(run_case(c, models))
    return {"anchors": ANCHORS, "n": N, "models": models, "cases": cases}


if __name__ == "__main__":
    sys.exit(vectorfile.main(OUT, build, sys.argv[1:]))
