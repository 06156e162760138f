"""The node's tracking filters (firmware/lib/track.py): one answer under CPython, both MicroPython ports
(plain and viper inference) and the host's numpy twin (magfuse.track), on tests/vectors/track.json; what
they do for a moving robot (fewer large errors than the fixes alone, a kidnapped robot found again); the
artifact's tracking section (docs/model-format.md, "Tracking")."""

from __future__ import annotations

import json
import struct
import sys
from binascii import crc32

import numpy as np
import pytest
from conftest import ROOT, VECTORS

from magfuse import track as twin
from magfuse.errors import UserError
from magfuse.fw import mlpq, trackgrid, wirepos

sys.path.insert(0, str(ROOT / "tools"))
import gen_track_vectors  # noqa: E402

DATA = json.loads((VECTORS / "track.json").read_text())
CHECK = ROOT / "tests" / "mpy" / "check_track_vectors.py"
CELLS = bytes.fromhex(DATA["models"]["cells"])
POSITION = bytes.fromhex(DATA["models"]["position"])


def _cases(kind):
    return [c for c in DATA["cases"] if c["kind"] == kind]


def test_the_vectors_are_current():
    assert gen_track_vectors.build() == DATA, "run python tools/gen_track_vectors.py"


def test_the_vectors_cover_restarts_outliers_and_odometry():
    for kind in ("grid", "kalman"):
        flags = [s[3] for c in _cases(kind) for s in c["expected"]]
        assert all(f & wirepos.FLAG_FILTERED for f in flags)
        assert any(f & wirepos.FLAG_OUTLIER for f in flags), kind
        restarts = [
            i for c in _cases(kind) for i, s in enumerate(c["expected"]) if s[3] & wirepos.FLAG_REINIT
        ]
        assert any(i > 0 for i in restarts), f"{kind}: no restart after the first fix"
        odo = [s["odo"] is not None for c in _cases(kind) for s in c["steps"]]
        assert any(odo) and not all(odo)
    assert any(s["dt"] > 1 for c in _cases("grid") for s in c["steps"])  # the sampled Gaussian spread


@pytest.mark.parametrize("port", ["64", "32"])
def test_micropython_gives_the_same_tracks(port, run_micropython, request):
    if port == "32":
        proc = request.getfixturevalue("run_micropython32")(CHECK, str(VECTORS / "track.json"))
    else:
        proc = run_micropython(CHECK, str(VECTORS / "track.json"))
    out = proc.stdout.decode()
    assert proc.returncode == 0, out + proc.stderr.decode()
    assert f"{2 * len(DATA['cases'])} passed, 0 failed" in out


def _twin_run(case):
    cells = mlpq.Model(CELLS)
    f = twin.filter_for(mlpq.Model(POSITION) if case["kind"] == "kalman" else cells)
    out = []
    for s in case["steps"]:
        if case["kind"] == "kalman":
            out.append(f.step(s["z"], s["r"], s["dt"], s["odo"]))
            continue
        if case["kind"] == "model":
            cells.predict(s["vec"])
            logits = np.asarray(cells.cell_logits())
        else:
            logits = s["logits"]
        out.append(f.step(logits, s["dt"], s["odo"]))
    return out


def test_the_numpy_twin_gives_the_same_tracks():
    for case in DATA["cases"]:
        got = _twin_run(case)
        for g, w in zip(got, case["expected"], strict=True):
            assert g[3] == w[3], (case["kind"], g, w)
            vals = [g[0], g[1], *g[2]]
            want = [w[0], w[1], *w[2]]
            if case["kind"] == "kalman":
                assert vals == pytest.approx(want, rel=1e-9, abs=1e-12)
            else:
                assert vals == want  # the grid filter's integers, bit for bit


def _single_shot(logits, cen):
    p = 2.0 ** ((np.asarray(logits) - max(logits)) / 1024)
    return (p @ cen) / p.sum()


def _errors(case, raw):
    truth = np.array(case["truth"])
    filt = np.hypot(*(np.array([s[:2] for s in case["expected"]]) - truth).T)
    return np.hypot(*(raw - truth).T), filt


def test_the_grid_filter_rejects_fingerprints_that_repeat_elsewhere():
    """Where a fix's likelihood peaks at another cell (the vectors' repeats, 3 m and more off), the filtered
    position stays with the robot (but for a restart, which takes its fix alone)."""
    m = mlpq.Model(CELLS)
    g = m.grid
    cen = np.array(
        [(g[0] + g[2] * m.centroids[2 * o], g[1] + g[3] * m.centroids[2 * o + 1]) for o in range(m.c)]
    )
    far = 0
    for case in _cases("grid")[1:]:  # not the kidnapped one: there a far fix is the truth
        fix, filt = _errors(case, np.array([_single_shot(s["logits"], cen) for s in case["steps"]]))
        restart = np.array([bool(e[3] & wirepos.FLAG_REINIT) for e in case["expected"]])
        jumps = (fix > 3.0) & ~restart  # a restart takes the fix alone, by design
        far += int(jumps.sum())
        assert (filt[jumps] < 2.0).all(), (fix[jumps], filt[jumps])
    assert far >= 3


def test_the_kalman_filter_beats_the_fixes_of_a_moving_robot():
    for case in _cases("kalman"):
        fix, filt = _errors(case, np.array([s["z"] for s in case["steps"]]))
        assert np.median(filt) < 0.7 * np.median(fix) and np.percentile(filt, 90) < np.percentile(fix, 90)


def test_a_kidnapped_robot_is_found_again_within_reinit_after_fixes():
    n = DATA["params"]["reinit_after"]
    for case in (_cases("grid")[0], _cases("kalman")[0]):
        truth = np.array(case["truth"])
        kid = int(np.argmax(np.hypot(*np.diff(truth, axis=0).T))) + 1  # the 5 m jump
        err = np.hypot(*(np.array([s[:2] for s in case["expected"]]) - truth).T)
        assert err[kid] > 3.0  # the filter still believes the old place ...
        back = [i for i in range(kid, len(err)) if case["expected"][i][3] & wirepos.FLAG_REINIT]
        assert back and back[0] - kid < n + 1, (case["kind"], back)  # ... until reinit_after outliers
        assert err[back[0] :].max() < 2.5, case["kind"]


def test_the_artifact_carries_the_bundle_track_parameters():
    m = mlpq.Model(CELLS)
    want = DATA["params"]
    names = ("temperature", "v_max_mps", "q", "gate", "odo_sigma_frac", "reinit_after")
    got = dict(zip(names, m.track[:6], strict=True))
    assert got == pytest.approx(want, rel=1e-6)
    assert m.track[6] == pytest.approx(gen_track_vectors.CELL_M) and m.track[7] * m.track[8] >= m.c
    assert mlpq.Model(POSITION).track[6:] == [0, 0, 0]


def _recrc(b: bytes) -> bytes:
    return b[:-4] + struct.pack("<I", crc32(b[:-4]) & 0xFFFFFFFF)


@pytest.mark.parametrize(
    "at, value, message",
    [
        (0, struct.pack("<f", -1.0), "tracking parameters out of range"),  # temperature
        (20, b"\x00", "tracking parameters out of range"),  # reinit_after
        (25, struct.pack("<HH", 40, 40), "cell grid the tracking filter cannot take"),  # 1600 squares
        (25, struct.pack("<HH", 1, 1), "a cell outside its grid"),
    ],
)
def test_a_damaged_tracking_section_is_refused(at, value, message):
    c = mlpq.Model(CELLS).c
    start = len(CELLS) - 4 - (mlpq.TRACK_BYTES + 8 + 2 * c)
    bad = bytearray(CELLS)
    bad[start + at : start + at + len(value)] = value
    with pytest.raises(ValueError, match=message):
        mlpq.Model(_recrc(bytes(bad)))


def test_track_parameters_from_a_bundle_are_checked():
    assert twin.TrackParams.from_dict(None) == twin.TrackParams()
    assert twin.TrackParams.from_dict({"q": 0.1, "fitted": "how"}).q == 0.1
    with pytest.raises(UserError, match="unknown keys: speed"):
        twin.TrackParams.from_dict({"speed": 1})
    with pytest.raises(UserError, match="out of range"):
        twin.TrackParams.from_dict({"temperature": 0})


def test_cells_that_share_a_square_are_refused_for_the_grid():
    with pytest.raises(UserError, match="one grid square"):
        twin.GridSpec.from_cells([[0.1, 0.1], [0.4, 0.3]], 1.0)
    spec = twin.GridSpec.from_cells([[0.5, 0.5], [2.5, 1.5]], 1.0)
    assert (spec.nx, spec.ny, spec.lattice.tolist()) == (3, 2, [0, 5])
    assert spec.centres_cm.tolist() == [[50, 50], [250, 150]]


def test_the_grid_filter_moves_with_odometry_smaller_than_a_cell():
    """Odometry of a fifth of a cell per fix moves the posterior (the kernel's shift interpolates between
    two lattice offsets), so ten fixes of a flat likelihood carry it two cells."""
    cen = np.array([[0.5 + i, 0.5] for i in range(8)])
    f = trackgrid.GridFilter(
        (
            1.0,
            8,
            1,
            twin.GridSpec.from_cells(cen, 1.0).lattice.tolist(),
            [int(v) for v in (cen * 100).ravel()],
        ),
        (1.0, 1.0, 0.0, 13.8, 0.0, 3),
    )
    peaked = [0 if i == 2 else -20000 for i in range(8)]
    x0 = f.step(peaked, 0.5)[0]
    for _ in range(10):
        x = f.step([0] * 8, 0.5, (0.2, 0.0))[0]
    assert x0 == pytest.approx(2.5) and x == pytest.approx(4.5, abs=0.05)
