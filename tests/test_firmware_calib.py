"""The board's side of calibration and heading (docs/calibration.md): the integer correction and rotation in
firmware/lib/sampling.py, and the mobile node's SET_CALIBRATION / SET_HEADING / SAMPLE, under CPython and
the MicroPython unix port alike, checked against numpy and against golden values computed by hand."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import FIRMWARE, ROOT
from hypothesis import example, given, settings
from hypothesis import strategies as st

from magfuse.fw import hmc5883l, sampling
from magfuse.sim import magnetic as mag

SCRIPT = ROOT / "tests" / "mpy" / "mobile_calib_check.py"
LAB_A = np.array([[1.06, 0.03, -0.02], [0.03, 0.95, 0.02], [-0.02, 0.02, 1.02]])
LAB_B = [14.0, -9.5, 6.0]
COUNTS = [[320, -150, -470], [322, -149, -468], [319, -152, -471], [321, -151, -469]]
IDENTITY = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]


def f32(v) -> np.ndarray:
    return np.asarray(v, dtype=np.float32).astype(float)


def numpy_stats(counts, gain, m, b, heading_deg=None):
    """The calibrated (world-frame) mean and sample std in nT, in float64 from the float32 M and b."""
    lsb = hmc5883l.GAIN_LSB_PER_GAUSS[gain]
    c = np.asarray(counts, dtype=float)
    c = c[~(c == -4096).any(axis=1)]
    corr = (c * 1e5 / lsb - f32(b) * 1000) @ f32(m).reshape(3, 3).T
    if heading_deg is not None:
        corr = mag.to_world(corr, np.radians(heading_deg))
    return corr.mean(axis=0), corr.std(axis=0, ddof=1)


# ------------------------------------------------------------------------------- golden values by hand


def test_heading_cos_sin_golden_values():
    one = 1 << 30
    assert sampling.cos_sin_cdeg(0) == (one, 0)
    assert sampling.cos_sin_cdeg(9000) == (0, one)
    assert sampling.cos_sin_cdeg(18000) == (-one, 0)
    assert sampling.cos_sin_cdeg(27000) == (0, -one)
    # cos 45 deg = sqrt(2) / 2 = 0.70710678118654752...; times 2**30 = 759250124.99...
    assert sampling.cos_sin_cdeg(4500) == (759250125, 759250125)
    # cos 60 deg = 1/2 exactly, sin 60 deg = sqrt(3) / 2 = 0.8660254037844386...
    assert sampling.cos_sin_cdeg(6000) == (one // 2, 929887697)
    for cdeg in range(0, 36000, 37):
        c, s = sampling.cos_sin_cdeg(cdeg)
        a = math.radians(cdeg / 100)
        assert abs(c - math.cos(a) * one) <= 0.5 + 1e-6 and abs(s - math.sin(a) * one) <= 0.5 + 1e-6
    for bad in (-1, 36000, 65535, 90.0, True):
        with pytest.raises(ValueError):
            sampling.cos_sin_cdeg(bad)


# Gain 1 is 1090 LSB per gauss: 1090 counts are exactly 100000 nT, 545 counts 50000 nT.
# Convention (docs/calibration.md): heading h anticlockwise from the plan's +x seen from above, and
# world = Rz(h) body, so heading 90 deg maps body (1, 0, z) to world (0, 1, z): the robot faces +y.
HAND = [
    ((1090, 0, 545), 0, (100000, 0, 50000)),
    ((1090, 0, 545), 9000, (0, 100000, 50000)),
    ((1090, 0, 545), 18000, (-100000, 0, 50000)),
    ((1090, 0, 545), 27000, (0, -100000, 50000)),
    ((0, 1090, 545), 9000, (-100000, 0, 50000)),
    ((0, 1090, 0), 27000, (100000, 0, 0)),
    ((1090, 0, 0), 4500, (70711, 70711, 0)),  # 100000 cos 45 deg = 70710.68
    ((1090, 1090, -545), 4500, (0, 141421, -50000)),  # (1, 1) turned by 45 deg: sqrt(2) along +y
    ((1090, 0, 0), 3000, (86603, 50000, 0)),  # cos 30 = 0.8660254, sin 30 = 1/2
]


@pytest.mark.parametrize("raw,cdeg,want", HAND, ids=[f"{r}@{c}" for r, c, _ in HAND])
def test_world_frame_rotation_golden_values(raw, cdeg, want):
    cal = sampling.calibration(IDENTITY, [0.0, 0.0, 0.0])
    n, mean, spread, overflow = sampling.mag_stats([raw], 1, cal, sampling.cos_sin_cdeg(cdeg))
    assert (n, mean, spread, overflow) == (1, want, (0, 0, 0), False)
    rec = sampling.mag_record([raw], 1, cal, sampling.cos_sin_cdeg(cdeg))
    assert rec["calibrated"] and rec["world_frame"] and rec["raw"] == [raw]


def test_rotation_is_the_inverse_of_the_simulators_to_body():
    rng = np.random.default_rng(0)
    cal = sampling.calibration(IDENTITY, [0.0, 0.0, 0.0])
    for _ in range(50):
        world = rng.uniform(-60, 60, 3)  # uT
        h = int(rng.integers(0, 36000))
        body = mag.to_body(world[None, :], np.radians(h / 100))[0]
        counts = tuple(int(v) for v in np.round(body / 100 * 1090 * 20))  # gain 1, 20x over range: exact ints
        _, mean, _, _ = sampling.mag_stats([counts], 1, cal, sampling.cos_sin_cdeg(h))
        want = mag.to_world(np.array(counts, dtype=float) * 1e5 / 1090, np.radians(h / 100))
        assert np.abs(np.array(mean) - want).max() <= 0.6 + 1e-6 * np.abs(want).max()
        np.testing.assert_allclose(np.array(mean) / 20 / 1000, world, atol=0.004)  # half a count, rotated


def test_hard_iron_only_moves_the_mean_by_b():
    cal = sampling.calibration(IDENTITY, [14.0, -9.5, 6.0])
    n, mean, spread, _ = sampling.mag_stats([(1090, 0, 0), (1090, 0, 2)], 1, cal)
    # (100000, 0, 91.74) nT minus (14000, -9500, 6000) nT; z spread: 183.49 nT / sqrt(2)
    assert (n, mean, spread) == (2, (86000, 9500, -5908), (0, 0, 130))
    raw = sampling.mag_stats([(1090, 0, 0), (1090, 0, 2)], 1)
    assert raw[2] == spread  # b moves the mean, not the spread


# --------------------------------------------------------------------------------- against numpy


_counts = st.integers(-2048, 2047)


@settings(max_examples=300, deadline=None)
@given(
    st.lists(st.tuples(_counts, _counts, _counts), min_size=2, max_size=64),
    st.integers(0, 7),
    st.lists(st.floats(-0.2, 0.2), min_size=9, max_size=9),
    st.lists(st.floats(-300, 300), min_size=3, max_size=3),
    st.one_of(st.none(), st.integers(0, 35999)),
)
# b's rounding through a turned, skewed M: 1.08 nT off, within its bound, beyond a flat 1 nT
@example(
    [(0, 0, 0)] * 5 + [(0, 0, 1)],
    2,
    [0.0, 0.046875, 0.125, 0.0625, 0.125, 0.0, 0.0, 0.0, 0.0],
    [1.14453125, -0.11847649729713881, 0.0],
    1626,
)
def test_calibrated_stats_match_numpy(raw, gain, dm, b, cdeg):
    m = (np.eye(3).ravel() + np.array(dm)).tolist()
    cal = sampling.calibration(m, b)
    rot = None if cdeg is None else sampling.cos_sin_cdeg(cdeg)
    n, mean, spread, overflow = sampling.mag_stats(raw, gain, cal, rot)
    want_mean, want_std = numpy_stats(raw, gain, m, b, None if cdeg is None else cdeg / 100)
    assert n == len(raw) and not overflow
    # M is held to 2**-20 and b to 1 nT, cos and sin to 2**-30, the result rounded to 1 nT once: b's half
    # nT reaches each output through the rotation and M (the row sums of |R M|), the rounding adds half a nT
    r = np.eye(3) if cdeg is None else mag.to_world(np.eye(3), np.radians(cdeg / 100)).T
    tol = 0.5 + 0.5 * np.abs(r @ np.reshape(m, (3, 3))).sum(axis=1) + 2e-6 * np.abs(want_mean).max()
    assert (np.abs(np.array(mean) - want_mean) <= tol).all()
    assert np.abs(np.array(spread) - want_std).max() <= 1.0 + 2e-6 * np.abs(want_std).max()


def test_calibration_refuses_what_the_board_must_not_apply():
    ok = (np.linalg.inv(LAB_A).ravel().tolist(), LAB_B)
    sampling.calibration(*ok)
    cases = [
        (IDENTITY[:4] + [float("nan")] + IDENTITY[5:], LAB_B, "M[1][1] is not a finite number"),
        (IDENTITY, [0.0, float("inf"), 0.0], "b[1] is not a finite number"),
        ([150.0] + IDENTITY[1:], LAB_B, "M[0][0] = 150.0 is outside -100..100"),
        (IDENTITY, [0.0, 0.0, -1200.0], "b[2] = -1200.0 uT is outside -1000..1000 uT"),
        ([1.0, 2.0, 3.0, 2.0, 4.0, 6.0, 0.0, 0.0, 1.0], LAB_B, "M is singular"),
        ([0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0], LAB_B, "mirrors the field"),
        ([0.05, 0, 0, 0, 0.05, 0, 0, 0, 0.05], LAB_B, "det 0.000125"),
        (IDENTITY[:8], LAB_B, "9 numbers of M and 3 of b"),
        (["1"] + IDENTITY[1:], LAB_B, "M[0][0] is not a number"),
    ]
    for m, b, text in cases:
        with pytest.raises(ValueError, match=text.replace("[", r"\[").replace("]", r"\]")):
            sampling.calibration(m, b)


# ------------------------------------------------------------------------- the mobile node, both ways


def _run(interpreter: str, tmp_path, run_micropython) -> list[str]:
    work = tmp_path / interpreter
    work.mkdir()
    doc = {"m": f32(np.linalg.inv(LAB_A)).ravel().tolist(), "b_ut": LAB_B, "counts": COUNTS}
    (work / "in.json").write_text(json.dumps(doc))
    if interpreter == "micropython":
        proc = run_micropython(SCRIPT, "in.json", cwd=work)
    else:
        env = dict(os.environ, PYTHONPATH=f"{FIRMWARE / 'lib'}{os.pathsep}{FIRMWARE}")
        proc = subprocess.run(
            [sys.executable, str(SCRIPT), "in.json"], env=env, cwd=work, capture_output=True, timeout=60
        )
    assert proc.returncode == 0, proc.stderr.decode() + proc.stdout.decode()
    # calib.json cleared at the end, no leftovers (counters.json: the boot count the node keeps, health.py)
    assert sorted(p.name for p in work.iterdir()) == ["counters.json", "in.json"]
    return proc.stdout.decode().splitlines()


@pytest.fixture(scope="module")
def node_lines(tmp_path_factory):
    from conftest import micropython_binary, micropython_path

    tmp = tmp_path_factory.mktemp("node")

    def run_mp(script, *args, cwd=None):
        env = dict(os.environ, MICROPYPATH=micropython_path())
        return subprocess.run(
            [micropython_binary(), str(script), *args], env=env, cwd=cwd, capture_output=True, timeout=60
        )

    return _run("micropython", tmp, run_mp), _run("cpython", tmp, None)


def test_the_node_behaves_identically_under_micropython_and_cpython(node_lines):
    mp, cp = node_lines
    assert mp == cp
    assert mp[-1] == "done"


def _by_step(lines):
    out: dict[int, list[list[str]]] = {}
    for ln in lines:
        parts = ln.split(" ", 2) if ln.startswith(("err", "log")) else ln.split()
        if parts[0] in ("ack", "err", "log", "fp", "file"):
            out.setdefault(int(parts[1]), []).append(parts)
    return out


def test_the_node_applies_the_calibration_and_the_heading_as_numpy_does(node_lines):
    steps = _by_step(node_lines[0])
    m = f32(np.linalg.inv(LAB_A)).ravel()

    def fp(step):
        (line,) = [p for p in steps[step] if p[0] == "fp"]
        raw = [[int(v) for v in c.split(",")] for c in line[11].split(";")]
        assert len(raw) == int(line[4]) == 8 and all(c in COUNTS for c in raw)
        return line[2], line[3], np.array(line[5:8], int), np.array(line[8:11], int), raw

    for step in (1, 24):
        kind, frame, mean, spread, raw = fp(step)
        assert (kind, frame) == ("raw", "body")
        assert np.abs(mean - np.mean(raw, axis=0) * 1e5 / 1090).max() <= 0.5
        assert np.abs(spread - np.std(raw, axis=0, ddof=1) * 1e5 / 1090).max() <= 0.5
    for step in (8, 11, 14, 15, 20):
        kind, frame, mean, spread, raw = fp(step)
        assert (kind, frame) == ("calibrated", "body"), step
        want_mean, want_std = numpy_stats(raw, 1, m, LAB_B)
        assert np.abs(mean - want_mean).max() <= 1.0 and np.abs(spread - want_std).max() <= 1.0
    for step, h in ((13, 90.0), (17, 45.0), (19, 270.0)):
        kind, frame, mean, spread, raw = fp(step)
        assert (kind, frame) == ("calibrated", "world"), step
        wm, ws = numpy_stats(raw, 1, m, LAB_B, h)
        assert np.abs(mean - wm).max() <= 1.0 and np.abs(spread - ws).max() <= 1.0


def test_the_node_refuses_bad_calibrations_and_headings_without_applying_them(node_lines):
    steps = _by_step(node_lines[0])

    def only(step, kind):  # the boot's "beacons unauthenticated" notice is test_beacon_auth's
        got = [p for p in steps[step] if p[0] == kind and not p[-1].startswith("beacons unauthenticated")]
        assert len(got) == 1, (step, steps[step])
        return got[0]

    assert only(2, "err")[2].startswith("NOT_SUPPORTED no calibration on this board")
    assert only(3, "err")[2] == "BAD_ARGUMENT SET_CALIBRATION refused: M[1][1] is not a finite number"
    assert "M is singular or mirrors the field (det 0.0)" in only(4, "err")[2]
    assert "b[1] = 2000.0 uT is outside -1000..1000 uT" in only(5, "err")[2]
    assert "(det -1.0)" in only(6, "err")[2]
    for step in (0, 3, 6):
        assert only(step, "file")[2] == "absent"  # nothing written for a refused calibration
    assert only(7, "ack") and only(7, "file")[2] == "present"
    assert only(9, "err")[2] == (
        "BAD_ARGUMENT heading 36000 is out of range: SET_HEADING takes 0..35999 centidegrees"
    )
    assert only(10, "err")[2] == (
        "BAD_ARGUMENT heading is stale: measured 2001 ms ago, the node takes headings at most 2000 ms old"
    )
    assert only(11, "fp")[3] == "body"  # the refused headings were never applied
    assert only(13, "fp")[3] == "world"
    # 1500 ms old when sent, 200 ms of sampling, 400 ms idle: too old for the next SAMPLE
    assert only(14, "fp")[3] == "body"
    assert only(14, "log")[2] == (
        "heading expired: 2100 ms old at SAMPLE (limit 2000 ms); this point is in the sensor frame"
    )
    assert "log" not in [p[0] for p in steps[15]] and only(15, "fp")[3] == "body"
    # after a reboot the node reads calib.json: still calibrated; cleared, it reports raw fields again
    assert only(28, "ack") and only(29, "fp")[3] == "body"  # heading 0xFFFF: no heading, sensor frame
    assert only(20, "fp")[2] == "calibrated"
    assert only(23, "ack") and only(23, "file")[2] == "absent"
    # a damaged calib.json is reported at HELLO, and the node runs uncalibrated until it is replaced
    assert only(25, "log")[2] == "calib.json refused (f32 holds 1 bytes, not 48); the node runs uncalibrated"
    assert only(26, "fp")[2] == "raw" and only(27, "file")[2] == "absent"


HEAP_SCRIPT = """
import gc, sampling
cal = sampling.calibration(%r, %r)
raw = [(200 + j, -40 - j, -4096 if j == 5 else -430 + j) for j in range(64)]
gc.collect()
for h in (0, 9000, 12345):
    print(sampling.mag_stats(raw, 1, cal, sampling.cos_sin_cdeg(h)))
print(sampling.mag_stats(raw, 1, cal))
"""


def test_calibrated_world_frame_averaging_fits_a_small_heap(run_micropython):
    # 64 samples corrected and rotated in big integers, in 72 KiB of heap (objects twice their ESP32 size;
    # compiling the HMC5883L driver from source, which sampling imports, peaks at about 67 KiB here, while
    # a board loads it compiled)
    m = f32(np.linalg.inv(LAB_A)).ravel().tolist()
    proc = run_micropython(HEAP_SCRIPT % (m, LAB_B), heapsize="72K")
    assert proc.returncode == 0, proc.stderr.decode()
    cal = sampling.calibration(m, LAB_B)
    raw = [(200 + j, -40 - j, -4096 if j == 5 else -430 + j) for j in range(64)]
    want = [str(sampling.mag_stats(raw, 1, cal, sampling.cos_sin_cdeg(h))) for h in (0, 9000, 12345)]
    assert proc.stdout.decode().split("\n")[:4] == [*want, str(sampling.mag_stats(raw, 1, cal))]
