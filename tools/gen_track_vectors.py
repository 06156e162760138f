#!/usr/bin/env python3
"""Write tests/vectors/track.json: tracks of fixes and what the node's tracking filters make of them.

Two int8 models (seeded random networks over the room's input range, as tools/gen_locate_vectors.py makes
them): a cells head whose 14 cells lie on a 1.5 m grid of a 9 x 6 m floor, and a position head. Each case
is a track, one step per fix:
  grid:    the cells' integer logits (a likelihood peaked near a simulated robot, seeded noise), dt, odometry;
  kalman:  the fix, its covariance, dt, odometry;
  model:   raw feature vectors through the cells model (its cell_logits) and its grid filter;
  compass: raw feature vectors through either model fed to the node's Tracker with the compass (the
           models' version-9 copies, their artifact's compass part), the fix's field (nT, the sensor
           frame of a robot turning as it walks, a stop, a fix without a field) and now and then a
           SET_ODOMETRY, which wins;
with a kidnap (the robot moved 5 m without odometry), outliers, steps with and without odometry. And the
position head's field-map filter (trackfield.FieldFilter, "field_filter": its spec as
magfuse.fieldmatch.node_spec makes it from a synthetic map on a 6 x 4 m floor at 0.2 m, "field_cases":
walks whose steps are run()'s integers, the fix and its plan-frame field, Bz alone on a turn, none now and
then; the expected its out). The expected outputs come from the firmware's own modules under CPython. tests/test_track.py checks them
against the numpy twin (magfuse.track) and, through tests/mpy/check_track_vectors.py, under both MicroPython
unix ports (plain and viper inference).
Usage: python tools/gen_track_vectors.py [--check]
"""

from __future__ import annotations

import sys
from array import array
from dataclasses import replace
from pathlib import Path

import numpy as np
import vectorfile

from magfuse.export import FloatMLP, int8_artifact
from magfuse.fw import mlpq, track, trackcompass, trackfield
from magfuse.track import logits_from_logits

OUT = Path(__file__).resolve().parents[1] / "tests" / "vectors" / "track.json"
ANCHORS = [1, 2, 3, 4, 5]
CELL_M = 1.5
PARAMS = {
    "temperature": 0.8,
    "v_max_mps": 1.2,
    "q": 0.04,
    "gate": 13.8,
    "odo_sigma_frac": 0.03,
    "reinit_after": 3,
}
COMPASS = {"ref_rad": 0.9, "v_mps": 0.5, "still_ut": 0.25}  # the compass models' part
FIELD_SPEC = ((0.3, 0.35, 0.25), 0.5)  # the field filter's sigma (uT) and temperature
FIELD_UT = (22.0, -38.0)  # the horizontal field's strength and the vertical one, uT


def _models(rng) -> tuple[bytes, bytes, bytes, bytes, FloatMLP]:
    """The cells and the position model, then each again with the compass's part (version 9); the position
    model's FloatMLP (field_models())."""
    lo, hi = np.r_[np.full(5, -100.0), [0.0, -60.0]], np.r_[np.full(5, -25.0), [60.0, 0.0]]
    d, h = len(lo), 12
    cov = np.array([0.3, 0.02, 0.25])
    cells = [(ix, iy) for ix in range(6) for iy in range(4) if rng.random() < 0.6]
    cent = np.array(
        [((ix + rng.uniform(0.2, 0.8)) * CELL_M, (iy + rng.uniform(0.2, 0.8)) * CELL_M) for ix, iy in cells]
    )
    w1, b1 = rng.normal(0, 0.7, (h, d)), rng.normal(0, 0.3, h)
    w2, b2 = rng.normal(0, 1.5, (len(cent), h)), rng.normal(0, 0.5, len(cent))
    fm = FloatMLP("rssi+bxy_bz", ANCHORS, -100.0, lo, hi, w1, b1, w2, b2, -np.ones(2), np.ones(2), cov, cent)
    fm.out_planes, fm.cell_m, fm.track = 1, CELL_M, PARAMS
    cells_art = int8_artifact(fm)
    fm.track = {**PARAMS, "compass": COMPASS}
    cells_compass = int8_artifact(fm)
    w1, b1 = rng.normal(0, 0.7, (h, d)), rng.normal(0, 0.3, h)
    w2, b2 = rng.normal(0, 0.4, (2, h)), rng.normal(0, 0.1, 2)
    fm = FloatMLP(
        "rssi+bxy_bz",
        ANCHORS,
        -100.0,
        lo,
        hi,
        w1,
        b1,
        w2,
        b2,
        np.array([0.2, 0.2]),
        np.array([8.8, 5.8]),
        cov,
    )
    fm.track = PARAMS
    pos_art = int8_artifact(fm)
    fm.track = {**PARAMS, "compass": COMPASS}
    pos_compass = int8_artifact(fm)
    return cells_art, pos_art, cells_compass, pos_compass, fm


def _walk(rng, n: int, kidnap: int | None):
    """A robot's positions on the 9 x 6 m floor (0.5 m/s at 2 Hz, turning), moved 5 m at step kidnap."""
    p, heading, out = np.array([1.5, 1.5]), 0.3, []
    for i in range(n):
        heading += rng.normal(0, 0.3)
        step = 0.25 * np.array([np.cos(heading), np.sin(heading)])
        if not (0.3 < p[0] + step[0] < 8.7 and 0.3 < p[1] + step[1] < 5.7):
            heading += np.pi
            step = -step
        p = p + step
        if i == kidnap:
            p = np.array([p[0] + 5.0 if p[0] < 4.0 else p[0] - 5.0, p[1]])
        out.append(p.copy())
    return np.array(out)


def _odo(rng, walk: np.ndarray, i: int, every: int):
    """The odometry of step i (2 % scale error, seeded), on every every-th step; None otherwise (and at 0)."""
    if not every or i == 0 or i % every:
        return None
    d = (walk[i] - walk[i - 1]) * 1.02 + rng.normal(0, 0.005, 2)
    return [float(d[0]), float(d[1])]


def _grid_case(rng, cent: np.ndarray, n: int, odo_every: int, kidnap=None, dt=0.5) -> dict:
    walk = _walk(rng, n, kidnap)
    steps = []
    for i, p in enumerate(walk):
        dist2 = ((cent - p) ** 2).sum(axis=1)
        z = -dist2 / 0.8 + rng.normal(0, 1.0, len(cent))
        if rng.random() < 0.15:  # a fingerprint that repeats elsewhere: the likelihood peaks at a random cell
            z[rng.integers(len(cent))] = z.max() + 3
        odo = None if kidnap == i else _odo(rng, walk, i, odo_every)
        steps.append({"logits": logits_from_logits(z).tolist(), "dt": dt, "odo": odo})
    return {"kind": "grid", "truth": walk.round(4).tolist(), "steps": steps}


def _kalman_case(rng, n: int, odo_every: int, kidnap=None) -> dict:
    walk = _walk(rng, n, kidnap)
    steps = []
    for i, p in enumerate(walk):
        r = [0.16, 0.02, 0.12]
        z = p + rng.multivariate_normal([0, 0], [[r[0], r[1]], [r[1], r[2]]])
        if rng.random() < 0.1:
            z = z + rng.normal(0, 3.0, 2)  # an outlier
        dt = float(rng.choice([0.4, 0.5, 0.6]))
        odo = None if kidnap == i else _odo(rng, walk, i, odo_every)
        steps.append({"z": [float(z[0]), float(z[1])], "r": r, "dt": dt, "odo": odo})
    return {"kind": "kalman", "truth": walk.round(4).tolist(), "steps": steps}


def _model_case(rng, n: int) -> dict:
    """Raw feature vectors (RSSI, Bxy, Bz) through the cells model's inference, then its filter."""
    vecs = np.column_stack([rng.uniform(-95, -30, (n, 5)), rng.uniform(5, 55, n), rng.uniform(-55, -5, n)])
    steps = [{"vec": [round(float(v), 1) for v in row], "dt": 0.5, "odo": None} for row in vecs]
    return {"kind": "model", "steps": steps}


def _compass_case(rng, model: str, n: int) -> dict:
    """A robot walking (turning, a stop of 6 fixes at n // 3), its node's field in the sensor frame (nT:
    the plan's field at COMPASS's reference turned by the heading, with noise), raw feature vectors, a
    SET_ODOMETRY on every 7th fix, no field at one fix."""
    walk = _walk(rng, n, None)
    steps, heading = [], 0.3
    for i in range(n):
        if n // 3 <= i < n // 3 + 6:
            walk[i] = walk[n // 3 - 1]  # at rest
        elif i:
            d = walk[i] - walk[i - 1]
            heading = float(np.arctan2(d[1], d[0]))
        a = COMPASS["ref_rad"] - heading  # the field's direction in the sensor frame
        b = FIELD_UT[0] * np.array([np.cos(a), np.sin(a)]) + rng.normal(0, 0.05, 2)
        mag = [int(round(1000 * b[0])), int(round(1000 * b[1])), int(round(1000 * FIELD_UT[1]))]
        vec = np.r_[rng.uniform(-95, -30, 5), rng.uniform(5, 55), rng.uniform(-55, -5)]
        odo = _odo(rng, walk, i, 7)
        steps.append(
            {
                "vec": [round(float(v), 1) for v in vec],
                "mag": None if i == n - 5 else mag,
                "dt_ms": 500,
                "odo": odo,
            }
        )
    return {"kind": "compass", "model": model, "truth": walk.round(4).tolist(), "steps": steps}


def run_compass(case: dict, models: dict, cls=None) -> list:
    """The node's side (track.Tracker with trackcompass.Compass.give, as positioning feeds it) on a compass
    case: [x, y, [cxx, cxy, cyy], flags] per step."""
    m = (cls or mlpq.Model)(bytes.fromhex(models[case["model"]]))
    t = track.Tracker()
    t.prepare(m)
    c = trackcompass.of_model(m)
    now, out = 0, []
    for s in case["steps"]:
        now += s["dt_ms"]
        if s["odo"] is not None:
            t.odometry(s["odo"][0], s["odo"][1])
        c.give(t, s["mag"], now, _diff)
        x, y = m.predict(s["vec"])
        got = t.fix(m, x, y, (m.cov[0], m.cov[1], m.cov[2]), now, _diff)
        out.append([got[0], got[1], list(got[2]), got[3]])
    return out


def _diff(a, b):
    return a - b


def field_ut(xy: np.ndarray) -> np.ndarray:
    """A static plan-frame field varying over decimetres (uT)."""
    x, y = xy[:, 0], xy[:, 1]
    return np.column_stack(
        [
            20 + 2 * np.sin(3.1 * x) * np.cos(2.3 * y),
            5 + 2 * np.cos(2.7 * x + 1.1 * y),
            -40 + 1.5 * np.sin(1.9 * x - 2.9 * y),
        ]
    )


def _field_filter() -> tuple[dict, object]:
    """The field filter's spec on a 6 x 4 m floor at 0.2 m (a 1 x 1 m obstacle in it), as JSON, and the map."""
    from magfuse import fieldmatch as fm

    xs, ys = np.meshgrid(np.arange(0.1, 6.0, 0.2), np.arange(0.1, 4.0, 0.2))
    survey = np.column_stack([xs.ravel(), ys.ravel()])
    survey = survey[
        ~((survey[:, 0] > 2.0) & (survey[:, 0] < 3.0) & (survey[:, 1] > 1.0) & (survey[:, 1] < 2.0))
    ]
    lat = fm.Lattice.around(survey, 0.2, 0.2)
    fmap = fm.FieldMap.from_survey(lat, survey, field_ut(survey))
    p = fm.MatchParams(temperature=0.5, field_temperature=FIELD_SPEC[1], field_sigma_ut=FIELD_SPEC[0], q=0.01)
    fmap, fp = fm.from_section(fm.section(fmap, p))  # as a bundle's track["field"] gives it to export
    p = replace(p, field_sigma_ut=fp.field_sigma_ut, field_temperature=fp.field_temperature)
    spec = list(fm.node_spec(fmap, p))
    spec[5], spec[6] = bytes(spec[5]).hex(), list(spec[6])
    spec[7:10] = [list(v) for v in spec[7:10]]
    return {"spec": spec, "params": list(fm.node_params(p)), "cov": [0.12, 0.01, 0.1]}, fmap


def _field_case(rng, fmap, n: int, odo_every: int, kidnap=None, dt_ms=500) -> dict:
    """A walk through the field filter's floor: each fix 0.35 m off the truth (now and then 3 m), its
    field the map's at the truth with 0.2 uT of noise (nT), Bz alone on some (a turn), none on a few;
    odometry (mm) every odo_every-th step."""
    walk = _walk(rng, n, kidnap) * np.array([6.0 / 9.0, 4.0 / 6.0])
    field = fmap.at(walk) + rng.normal(0, 0.2, (n, 3))
    steps = []
    for i, p in enumerate(walk):
        z = p + rng.normal(0, 0.35, 2)
        if rng.random() < 0.1:
            z = z + rng.normal(0, 3.0, 2)
        u = rng.random()
        use = 0 if u < 0.05 else 1 if u < 0.25 else 3
        b = [0, 0, 0] if use == 0 else [int(round(1000 * v)) for v in field[i]]
        odo = None if kidnap == i else _odo(rng, walk, i, odo_every)
        steps.append(
            {
                "m": [int(round(1000 * z[0])), int(round(1000 * z[1])), *b, use],
                "dt_ms": dt_ms,
                "odo_mm": None if odo is None else [int(round(1000 * odo[0])), int(round(1000 * odo[1]))],
            }
        )
    return {"kind": "field", "truth": walk.round(4).tolist(), "steps": steps}


def field_filter(filt: dict):
    """The node's field filter (magfuse.fw.trackfield under CPython) of a case's filter spec."""
    s = list(filt["spec"])
    s[5], s[6] = bytes.fromhex(s[5]), array("b", s[6])
    return trackfield.FieldFilter(tuple(s), tuple(filt["params"]), tuple(filt["cov"]))


def field_models(fm: FloatMLP, fmap) -> tuple[bytes, bytes]:
    """The position model with the field map's part (version 10: the field filter's spec), then with the
    compass's part too."""
    from magfuse import fieldmatch

    spec = FIELD_SPEC
    sec = fieldmatch.section(fmap, fieldmatch.MatchParams(field_sigma_ut=spec[0], field_temperature=spec[1]))
    fm.track = {**PARAMS, "field": sec}
    with_field = int8_artifact(fm)
    fm.track = {**PARAMS, "field": sec, "compass": COMPASS}
    return with_field, int8_artifact(fm)


def run_field(case: dict, filt: dict) -> list:
    """The field filter's run() on a field case: its out (x_mm, y_mm, vxx, vxy, vyy, flags) per step."""
    f, out = field_filter(filt), []
    for s in case["steps"]:
        o = s["odo_mm"]
        f.run(array("i", s["m"]), s["dt_ms"], *(o if o else (0, 0)), o is not None)
        out.append(list(f.out))
    return out


def run_case(case: dict, models: dict, cls=None) -> list:
    """The firmware's outputs for one case (a list of [x, y, [cxx, cxy, cyy], flags] per step)."""
    if case["kind"] == "compass":
        return run_compass(case, models, cls)
    cells = (cls or mlpq.Model)(bytes.fromhex(models["cells"]))
    if case["kind"] == "kalman":
        f = track.for_model((cls or mlpq.Model)(bytes.fromhex(models["position"])))
    else:
        f = track.for_model(cells)
    out = []
    for s in case["steps"]:
        odo = None if s["odo"] is None else (s["odo"][0], s["odo"][1])
        if case["kind"] == "kalman":
            got = f.step((s["z"][0], s["z"][1]), (s["r"][0], s["r"][1], s["r"][2]), s["dt"], odo)
        else:
            if case["kind"] == "model":
                cells.predict(s["vec"])
                logits = cells.cell_logits()
            else:
                logits = s["logits"]
            got = f.step(logits, s["dt"], odo)
        out.append([got[0], got[1], list(got[2]), got[3]])
    return out


def build() -> dict:
    rng = np.random.default_rng(20261218)
    cells_art, pos_art, cells_compass, pos_compass, pos_fm = _models(rng)
    models = {"cells": cells_art.hex(), "position": pos_art.hex()}
    m = mlpq.Model(cells_art)
    g = m.grid
    cen = np.array(
        [(g[0] + g[2] * m.centroids[2 * o], g[1] + g[3] * m.centroids[2 * o + 1]) for o in range(m.c)]
    )
    cases = [
        _grid_case(rng, cen, 40, 0, kidnap=25),  # no odometry; kidnapped
        _grid_case(rng, cen, 30, 1),  # odometry every step
        _grid_case(rng, cen, 30, 3, dt=1.5),  # odometry now and then, a slow rate (the Gaussian spread)
        _kalman_case(rng, 40, 0, kidnap=20),
        _kalman_case(rng, 30, 1),
        _model_case(rng, 12),
    ]
    models["cells_compass"], models["position_compass"] = cells_compass.hex(), pos_compass.hex()
    crng = np.random.default_rng(16)  # its own seed: the cases above keep theirs
    cases += [_compass_case(crng, "cells_compass", 30), _compass_case(crng, "position_compass", 30)]
    for c in cases:
        c["expected"] = run_case(c, models)
    filt, fmap = _field_filter()
    models["position_field"], models["position_field_compass"] = (a.hex() for a in field_models(pos_fm, fmap))
    frng = np.random.default_rng(1616)  # its own seed: the cases above keep theirs
    field = [
        _field_case(frng, fmap, 40, 0, kidnap=25),  # no odometry; kidnapped
        _field_case(frng, fmap, 30, 1),  # odometry every step
        _field_case(frng, fmap, 20, 3, dt_ms=1500),  # now and then, a slow rate
    ]
    for c in field:
        c["expected"] = run_field(c, filt)
    return {"params": PARAMS, "models": models, "cases": cases, "field_filter": filt, "field_cases": field}


if __name__ == "__main__":
    sys.exit(vectorfile.main(OUT, build, sys.argv[1:]))
