"""The compass's displacement (firmware/lib/trackcompass.py): v dt along the heading the calibrated
sensor-frame field gives, in integers; the same integers under CPython and both MicroPython unix ports,
none allocated per step; its heap on the 32-bit port from the compiled tree. And magfuse.compasstrack: the
heading of a field the simulator's sensor frame reads, the displacements of a track, and a filter fed them
on a synthetic drive (fixes with errors correlated over metres, as the fingerprints' are) beating the same
filter without them."""

from __future__ import annotations

import json
import math
import subprocess

import numpy as np
import pytest
from conftest import ROOT

from magfuse import compasstrack as ct
from magfuse.fw import trackcompass
from magfuse.learn import tracks as tk
from magfuse.sim import magnetic as mag

SCRIPT = ROOT / "tests" / "mpy" / "track_compass.py"
# measured on the 32-bit port, compiled, beside mlpq, sampling and track (the node's own heap account, with
# the filter loaded: magfuse.fw.trackheap, tests/test_filter_heap.py)
CODE_BYTES, STATE_BYTES = 1584, 176


def _cases() -> list:
    """[rc, rs, v_mm_s, still_nt, [[mx, my, mz, dt_ms], ...]]: random references, speeds, thresholds and
    fields (some beyond the halving's bound, some changing by less than the threshold), intervals beyond
    MAX_DT_MS and negative; no field at all; the extremes."""
    rng = np.random.default_rng(16)
    out = []
    for k in range(12):
        a = rng.uniform(-np.pi, np.pi)
        steps = []
        m = rng.normal(0, 1, 3) * 20000
        for i in range(8):
            m = m + rng.normal(0, 1, 3) * (150 if i % 3 else 3000)
            big = 15 if k % 4 == 0 else 1
            steps.append([int(m[0] * big), int(m[1] * big), int(m[2] * big), int(rng.integers(-100, 15000))])
        rc, rs = round(math.cos(a) * 16384), round(math.sin(a) * 16384)
        out.append([rc, rs, int(rng.integers(0, 1500)), int(rng.integers(0, 600)), steps])
    return out + [
        [16384, 0, 500, 300, [[0, 0, 100, 500], [0, 0, 40000, 500]]],
        [
            0,
            16384,
            16383,
            16383,
            [[-(1 << 24), (1 << 24) - 1, 1 << 24, 10000], [1 << 24, 0, -(1 << 24), 500]],
        ],
        [-16384, 0, 1000, 0, [[1, 0, 0, 500], [1, 0, 0, 500]]],
    ]


def _host(cases):
    got = []
    for rc, rs, v, still, steps in cases:
        c = trackcompass.Compass(rc, rs, v, still)
        for mx, my, mz, dt in steps:
            state = c.run(mx, my, mz, dt)
            got.append([c.out[0], c.out[1], c.out[2], state])
    return got


def test_the_displacement_is_v_dt_along_the_compass_heading():
    rng = np.random.default_rng(3)
    for _ in range(500):
        ref, h = rng.uniform(-np.pi, np.pi, 2)
        v, dt = float(rng.uniform(0.05, 1.5)), int(rng.integers(100, 10000))
        size = float(rng.uniform(5000, 200000))  # nT: a weak field to one the halving must bring down
        c = trackcompass.Compass(*ct.integers(ref, v))
        mx, my = round(size * math.cos(ref - h)), round(size * math.sin(ref - h))
        assert c.run(mx, my, 0, dt) == trackcompass.MOVING
        want = round(v * 1000) * dt / 1000 * np.array([math.cos(h), math.sin(h)])  # mm, at its mm/s
        assert np.hypot(c.out[0] - want[0], c.out[1] - want[1]) <= 2 + 0.001 * v * dt, (ref, h, v, dt)


def test_no_field_no_displacement_and_the_interval_bounded():
    c = trackcompass.Compass(16384, 0, 1000)
    assert c.run(0, 0, 30000, 500) == trackcompass.NO_FIELD and list(c.out) == [0, 0, 0]
    c.run(-20000, 0, 0, 60000)  # the field against the reference: heading pi, at most MAX_DT_MS of it
    assert list(c.out) == [-trackcompass.MAX_DT_MS, 0, trackcompass.MOVING]
    c.run(20000, 0, 0, -5)
    assert list(c.out) == [0, 0, trackcompass.MOVING]


def test_a_robot_at_rest_is_not_moved():
    """Below the threshold of field change since the previous fix the robot stands: no displacement; the
    first fix of a track (after reset) has no previous field; a change on any axis counts."""
    c = trackcompass.Compass(16384, 0, 500, 300)
    assert c.run(20000, 0, -40000, 500) == trackcompass.MOVING  # the first: nothing to compare with
    assert c.run(20100, 100, -40100, 500) == trackcompass.STILL and list(c.out) == [0, 0, trackcompass.STILL]
    assert c.run(20100, 100, -40500, 500) == trackcompass.MOVING and c.out[0] == 250
    c.reset()
    assert c.run(20100, 100, -40500, 500) == trackcompass.MOVING
    # the host's displacements: the same rule, the threshold in uT
    tr = tk.Tracks.from_labels(["a"] * 3, [0.0, 0.5, 1.0])
    d = ct.displacements(np.array([[20.0, 0, -40], [20.05, 0, -40], [20.5, 0, -40]]), tr, 0.0, 0.5, 0.3)
    assert np.allclose(d, [[0, 0], [0, 0], [0.25, 0]])


def test_the_still_threshold_is_the_spread_of_a_robot_at_rest():
    rng = np.random.default_rng(2)
    samples = 25.0 + rng.normal(0, 0.2, (400, 10, 3))
    assert ct.still_ut(samples) == pytest.approx(ct.STILL_SIGMAS * 0.2 * math.sqrt(0.2), rel=0.03)
    # two windows' means of a robot at rest differ by less than it in about 95 % of fixes
    a, b = samples[:, :, :].mean(axis=1), (25.0 + rng.normal(0, 0.2, (400, 10, 3))).mean(axis=1)
    assert 0.9 < np.mean(np.linalg.norm(a - b, axis=1) < ct.still_ut(samples)) < 0.99


@pytest.mark.parametrize("port", ["64", "32"])
def test_micropython_gives_the_same_displacements_and_allocates_nothing(
    port, tmp_path, run_micropython, request
):
    cases = _cases()
    (tmp_path / "cases.json").write_text(json.dumps(cases))
    run = request.getfixturevalue("run_micropython32") if port == "32" else run_micropython
    p = run(SCRIPT, str(tmp_path / "cases.json"))
    out = p.stdout.decode()
    assert p.returncode == 0, out + p.stderr.decode()
    lines = dict(line.split(" ", 1) for line in out.splitlines())
    assert json.loads(lines["out"]) == _host(cases)
    assert lines["run"] == "bytes/step 0.0", out  # 31-bit small ints on the 32-bit port, as the ESP32's


def test_its_heap_on_the_32bit_port(tmp_path):
    """What the node would hold for it (the compiled module's code, the Compass), measured beside the
    modules positioning loads: the figures docs/model-format.md quotes."""
    from conftest import require_micropython32

    from magfuse.sim import boardsim

    require_micropython32()
    cmd, arch, _ = boardsim.interpreter("32")
    fw = boardsim.compiled_firmware(arch)
    (tmp_path / "cases.json").write_text(json.dumps(_cases()[:2]))
    p = subprocess.run(
        [*cmd, str(SCRIPT), str(tmp_path / "cases.json")],
        capture_output=True,
        text=True,
        env={"MICROPYPATH": f"{fw / 'lib'}:{fw}"},
        timeout=60,
    )
    assert p.returncode == 0, p.stdout + p.stderr
    words = p.stdout.split()
    code, state = int(words[1]), int(words[3])
    assert abs(code - CODE_BYTES) <= 16 and state == STATE_BYTES, (code, state)


def test_the_compass_heading_of_the_sensor_frame_field():
    """The simulator's sensor frame (magnetic.to_body) of one plan-frame field at many headings: the
    compass gives the heading back, and the displacements point along it."""
    rng = np.random.default_rng(5)
    field = mag.earth_field_plan(48.0, 60.0, 3.0, 40.0)
    ref = ct.reference_rad(field[None, :])
    h = rng.uniform(-np.pi, np.pi, 50)
    body = mag.to_body(np.broadcast_to(field, (50, 3)), h)
    assert np.allclose(ct.heading_rad(body, ref), ct.wrap(h), atol=1e-9)
    tr = tk.Tracks.from_labels(["a"] * 50, 0.5 * np.arange(50))
    d = ct.displacements(body, tr, ref, 0.4)
    assert np.all(d[0] == 0)
    assert np.allclose(np.hypot(*d[1:].T), 0.2, atol=0.002)
    assert np.allclose(ct.wrap(np.arctan2(d[1:, 1], d[1:, 0]) - h[1:]), 0, atol=0.02)


class _Fixes:
    """A position model whose fix is its input's first two columns (the synthetic fixes below)."""

    def predict(self, z):
        return np.asarray(z)[:, :2]


def _drive(seed: int, n: int = 240):
    """A robot at 0.5 m/s turning slowly, fixes at 2 Hz whose error wanders over metres (a random walk
    pulled back to 0, about 0.6 m rms), and the sensor-frame field of a compass 5 degrees rms off."""
    rng = np.random.default_rng(seed)
    h = np.cumsum(rng.normal(0, 0.15, n))
    xy = np.cumsum(0.25 * np.column_stack([np.cos(h), np.sin(h)]), axis=0)
    e = np.zeros((n, 2))
    for i in range(1, n):
        e[i] = 0.95 * e[i - 1] + rng.normal(0, 0.19, 2)
    field = mag.earth_field_plan(48.0, 60.0, 3.0, 40.0)
    body = mag.to_body(np.broadcast_to(field, (n, 3)), h + np.radians(5) * rng.normal(size=n))
    return xy + e, xy, body


def test_a_filter_fed_the_compass_beats_the_filter_without_it():
    field = mag.earth_field_plan(48.0, 60.0, 3.0, 40.0)
    ref = ct.reference_rad(field[None, :])
    head = tk.Head.of(_Fixes(), (0.36, 0.0, 0.36))

    def stack(seeds):
        parts = [_drive(s) for s in seeds]
        z, xy, body = (np.vstack([p[k] for p in parts]) for k in range(3))
        labels = np.concatenate([[f"t{s}"] * len(p[0]) for s, p in zip(seeds, parts, strict=True)])
        t = np.concatenate([0.5 * np.arange(len(p[0])) for p in parts])
        return z, xy, body, tk.Tracks.from_labels(labels, t)

    z, xy, body, tr = stack([1, 2])
    zt, xyt, bodyt, te = stack([10, 11, 12])
    plain, _ = tk.fit_params(head, z, xy, None, z, xy, tr)
    p, v, _ = ct.fit(head, z, xy, None, z, xy, tr, body, ref)
    assert abs(v - 0.5) < 0.01  # the training tracks' speed
    without = tk.evaluate(head, plain, zt, xyt, te)
    fed = tk.evaluate(head, p, zt, xyt, te, odo=ct.displacements(bodyt, te, ref, v))
    assert fed.filtered["median"] < 0.85 * without.filtered["median"], (fed.filtered, without.filtered)
    assert fed.filtered["p90"] <= fed.per_fix["p90"]
