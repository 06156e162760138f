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
from magfuse.fw import mlpq, trackgrid, wire, wirepos, wireposhost

sys.path.insert(0, str(ROOT / "tools"))
import gen_track_vectors  # noqa: E402

DATA = json.loads((VECTORS / "track.json").read_text())
CHECK = ROOT / "tests" / "mpy" / "check_track_vectors.py"
ALLOC = ROOT / "tests" / "mpy" / "track_alloc.py"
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


def _on_port(port, script, run_micropython, request) -> str:
    """A tests/mpy script on the track vectors under the 64- or 32-bit unix port: its standard output."""
    if port == "32":
        proc = request.getfixturevalue("run_micropython32")(script, str(VECTORS / "track.json"))
    else:
        proc = run_micropython(script, str(VECTORS / "track.json"))
    out = proc.stdout.decode()
    assert proc.returncode == 0, out + proc.stderr.decode()
    return out


@pytest.mark.parametrize("port", ["64", "32"])
def test_micropython_gives_the_same_tracks(port, run_micropython, request):
    out = _on_port(port, CHECK, run_micropython, request)
    assert f"{2 * len(DATA['cases'])} passed, 0 failed" in out
    # trackfield's run(), exactly: of the vectors' spec and of the two version-10 models' field map part
    assert f"field {3 * len(DATA['field_cases'])} passed, 0 failed" in out


@pytest.mark.parametrize("port", ["64", "32"])
def test_the_filters_allocate_nothing_per_step(port, run_micropython, request):
    """GridFilter.run, KalmanFilter.run and FieldFilter.run, 200 steps each with and without odometry,
    gated and restarted ones among them, with the collector off (tests/mpy/track_alloc.py): gc.mem_alloc()
    does not move (the
    32-bit port's small integers are 31-bit, as the ESP32's). The same measurement sees the floats that
    their step() boxes."""
    got = {}
    for line in _on_port(port, ALLOC, run_micropython, request).splitlines():
        if "bytes/step" in line:
            name, value = line.split(" bytes/step ")
            got[name] = float(value)
        elif "flags seen" in line:
            got[line.rsplit(" ", 1)[0]] = int(line.split()[-1])
    assert got["grid run"] == 0.0 and got["kalman run"] == 0.0 and got["field run"] == 0.0, got
    assert got["grid step"] > 0 and got["kalman step"] > 0, got
    every = wirepos.FLAG_FILTERED | wirepos.FLAG_OUTLIER | wirepos.FLAG_REINIT
    assert got["flags seen"] & every == every and got["kalman flags seen"] & every == every, got
    assert got["field flags seen"] & every == every, got
    assert got["field ends"] == 0.0, got  # its largest lattice, finest map, farthest fix: small integers only


def _twin_compass(case):
    """The host's side of a compass case: magfuse.compasstrack.displacements of the fixes' fields (the
    bundle's compass parameters) as the odometry of the steps without a SET_ODOMETRY, through the twin."""
    from magfuse import compasstrack
    from magfuse.learn import tracks as tk

    model = mlpq.Model(bytes.fromhex(DATA["models"][case["model"]]))
    steps = case["steps"]
    t_s = np.cumsum([s["dt_ms"] for s in steps]) / 1000
    field = np.array([[np.nan] * 3 if s["mag"] is None else s["mag"] for s in steps], dtype=float) / 1000
    p = gen_track_vectors.COMPASS
    disp = compasstrack.displacements(
        field,
        tk.Tracks.from_labels(np.array(["w"] * len(steps)), t_s),
        p["ref_rad"],
        p["v_mps"],
        p["still_ut"],
    )
    f = twin.filter_for(model)
    assert f is not None
    out = []
    for i, s in enumerate(steps):
        x, y = model.predict(s["vec"])
        odo = s["odo"] if s["odo"] is not None else (None if i == 0 else (disp[i, 0], disp[i, 1]))
        dt = 0.0 if i == 0 else s["dt_ms"] / 1000
        if model.head == mlpq.HEAD_CELLS:
            out.append(f.step(np.asarray(model.cell_logits()), dt, odo))
        else:
            out.append(f.step((x, y), tuple(model.cov), dt, odo))
    return out


def _twin_run(case):
    if case["kind"] == "compass":
        return _twin_compass(case)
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


def test_the_compass_cases_move_the_robot_stop_it_and_yield_to_odometry():
    """The compass cases (version-9 models of both heads) hold fixes the compass moved, fixes it held at
    rest, a fix without a field and SET_ODOMETRYs; the compass moved the filter (the same filter fed no
    odometry on those fixes gives other positions)."""
    from magfuse.fw import trackcompass

    cases = _cases("compass")
    assert {c["model"] for c in cases} == {"cells_compass", "position_compass"}
    for c in cases:
        m = mlpq.Model(bytes.fromhex(DATA["models"][c["model"]]))
        assert m.version == trackcompass.VERSION and m.track[10] is not None
        cp, states = trackcompass.of_model(m), []
        for s in c["steps"]:
            if s["mag"] is not None:
                states.append(cp.run(*s["mag"], s["dt_ms"]))
        assert trackcompass.MOVING in states and trackcompass.STILL in states
        assert any(s["mag"] is None for s in c["steps"]) and any(s["odo"] for s in c["steps"])
        alone = twin.filter_for(m)
        assert alone is not None
        moved = 0
        for i, (s, w) in enumerate(zip(c["steps"], c["expected"], strict=True)):
            x, y = m.predict(s["vec"])
            dt = 0.0 if i == 0 else s["dt_ms"] / 1000
            if m.head == mlpq.HEAD_CELLS:
                g = alone.step(np.asarray(m.cell_logits()), dt, s["odo"])
            else:
                g = alone.step((x, y), tuple(m.cov), dt, s["odo"])
            moved += abs(g[0] - w[0]) + abs(g[1] - w[1]) > 0.01
        assert moved > len(c["steps"]) // 2, moved


def test_the_compass_part_is_version_7_and_eight_bytes_more():
    """A version-9 artifact is its model's version-7 bytes with the version byte 9 and the compass's part
    (rc, rs, v_mm_s, still_nt, i16) after the tracking section, before the CRC; the version-7 one (no
    compass in the bundle) is what it was, and older firmware's reading of its section is unchanged."""
    from magfuse import compasstrack
    from magfuse.fw import trackcompass

    p = gen_track_vectors.COMPASS
    part = struct.pack("<hhhh", *compasstrack.integers(p["ref_rad"], p["v_mps"], p["still_ut"]))
    for plain, name in ((CELLS, "cells_compass"), (POSITION, "position_compass")):
        v9 = bytes.fromhex(DATA["models"][name])
        assert plain[4] == mlpq.VERSION and v9[4] == trackcompass.VERSION
        assert v9[5:-4] == plain[5:-4] + part and len(v9) == len(plain) + trackcompass.PART_BYTES
        assert struct.unpack("<I", v9[-4:])[0] == crc32(v9[:-4]) & 0xFFFFFFFF
        a, b = mlpq.Model(plain), mlpq.Model(v9)
        assert a.track[:10] == b.track[:10] if a.head != mlpq.HEAD_CELLS else a.track[:9] == b.track[:9]
        assert a.track[10] is None and list(b.track[10]) == list(struct.unpack("<hhhh", part))
    with pytest.raises(UserError, match="scan model cannot track with the compass"):
        from magfuse.export import FloatMLP, compass_part

        fm = FloatMLP.__new__(FloatMLP)
        fm.track, fm.aps = {"compass": p}, [("aa:bb:cc:dd:ee:ff", 6)]
        compass_part(fm)


def test_the_numpy_twin_gives_the_same_tracks():
    for case in DATA["cases"]:
        got = _twin_run(case)
        for g, w in zip(got, case["expected"], strict=True):
            assert g[3] == w[3], (case["kind"], g, w)
            assert [g[0], g[1], *g[2]] == [w[0], w[1], *w[2]]  # the filters' integers, bit for bit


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
    assert mlpq.Model(POSITION).track[6:] == [0, 0, 0, None, None, None]  # no lattice, compass, field map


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
    """Odometry of a fifth of a cell per fix moves the posterior (whole squares of the fine lattice, the rest
    kept as its offset), so ten fixes of a flat likelihood carry it two cells; and it does not blur it:
    without process noise and odometry error its spread stays what the first fix gave (a posterior
    interpolated between lattice offsets at every fix would widen by a fraction of a square each time)."""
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
    x0, _, c0, _ = f.step(peaked, 0.5)
    for _ in range(10):
        x, _, c, _ = f.step([0] * 8, 0.5, (0.2, 0.0))
    assert x0 == pytest.approx(2.5) and x == pytest.approx(4.5, abs=0.05)
    assert c[0] == pytest.approx(c0[0], rel=0.02), (c0, c)


@pytest.mark.parametrize(
    "nx, ny, s", [(5, 4, 4), (6, 4, 4), (8, 5, 3), (10, 7, 2), (15, 10, 2), (20, 12, 2), (32, 32, 1)]
)
def test_a_coarse_lattice_splits_finer_than_a_fine_one(nx, ny, s):
    """Up to 4 x 4 within 512 fine squares (a coarse lattice: the 2.4 m cells mlp-cells grows to on the
    lab's budget), 2 x 2 within 1024 (a fine one), else 1 x 1: no lattice takes more heap than 2 x 2 did,
    except the small ones, which stay within 512 squares."""
    assert trackgrid.subdivision(nx, ny) == s
    n = nx * ny * s * s
    assert n <= trackgrid.LATTICE_MAX and (s <= 2 or n <= trackgrid.FINE)


def test_the_finer_squares_place_the_robot_inside_its_cell_from_where_it_crossed_edges():
    """Cells of 2 m along a corridor, a likelihood that says only which cell the robot is in, and exact
    odometry of 0.3 m a fix: each edge the robot crosses tells the filter where it is inside the cell, to
    the fine square's resolution (2 m / 4 here), so after a few edges it is within a few centimetres (split
    2 x 2 the filter stays 0.23 m off, unsplit 0.42 m; an odometry conversion rounded down each fix (1.2 mm)
    drifts it by a centimetre every 8 fixes)."""
    cen = np.array([[1.0 + 2 * i, 1.0] for i in range(8)])
    f = twin.GridFilter(twin.GridSpec.from_cells(cen, 2.0), (1.0, 1.0, 0.0, 13.8, 0.0, 3))
    assert f.s == 4
    x, errs = 1.3, []
    for k in range(40):
        logits = [0 if i == int(x // 2) else -4096 for i in range(8)]
        errs.append(abs(f.step(logits, 0.5, None if k == 0 else (0.3, 0.0))[0] - x))
        x += 0.3
    assert max(errs[20:]) < 0.05, errs


@pytest.mark.parametrize("port", ["64", "32"])
def test_the_grid_filter_allocates_nothing_at_the_ends_of_its_ranges(port, run_micropython, request):
    """The finest squares (0.1 m), the largest parameters an artifact carries and steps of 10 s and 20 m of
    odometry (tests/mpy/track_grid_extremes.py): every intermediate stays a small integer of the 32-bit
    port, so run() allocates nothing."""
    out = _on_port(port, ROOT / "tests" / "mpy" / "track_grid_extremes.py", run_micropython, request)
    assert "squares 8 8" in out and "bytes/step 0.0" in out, out


def _node_track(scenario: str, art: bytes, at, n_fix: int, odo_after: set):
    """On a simulated node: POSITION_MODE with the filter and each fix's FINGERPRINT, SET_ODOMETRY after
    the fixes in odo_after. Returns the events in the order the node sent them: ("fix", POSITION, its
    FINGERPRINT) and ("odo", (dx, dy)) when a SET_ODOMETRY's ACK came."""
    from magfuse.link import BoardLink
    from magfuse.positioning import position_mode, upload_model
    from magfuse.robot import RobotClient
    from magfuse.sim.boardsim import SimBoard

    events, sent, windows = [], {}, {}
    with SimBoard(scenario, seed=1) as board:
        with BoardLink(board.port) as link:
            link.hello()
            upload_model(link, art)
            RobotClient(board.robot_url).move(*at)
            position_mode(link, 2.0, text=False, fingerprints=True, filter=True)
            fixes = 0
            for mtype, _seq, msg in link.messages(10.0):
                if mtype == wire.FINGERPRINT:
                    windows[msg["point_seq"]] = msg
                elif mtype == wire.ACK and msg["ref_seq"] in sent:
                    assert msg["code"] == wire.OK
                    events.append(("odo", sent.pop(msg["ref_seq"])))
                elif mtype == wire.POSITION:
                    p = wireposhost.unpack_position(msg)
                    events.append(("fix", p, windows.pop(p["seq"])))
                    fixes += 1
                    if fixes in odo_after:
                        odo = (0.04 * fixes, -0.03)  # the node cannot tell: the robot stands still
                        data = wireposhost.pack_command(
                            wirepos.CMD_SET_ODOMETRY,
                            {"dx_m": odo[0], "dy_m": odo[1], "dtheta_rad": 0.1, "age_ms": 30},
                        )
                        sent[link.send(wire.COMMAND, {"cmd": wirepos.CMD_SET_ODOMETRY, "data": data})] = odo
                    if fixes == n_fix:
                        break
            position_mode(link, 0)
    return events


def _node_model(scenario: str, cells: bool, compass: bool = False, field: dict | None = None) -> bytes:
    """A seeded random RSSI network for the scenario's anchors: a cells head over its floor in 2 m squares
    (its grid filter), or a position head (its Kalman filter; with field, its field map's filter). The fixes mean nothing; the filtering is
    what is compared."""
    from magfuse.export import FloatMLP, int8_artifact
    from magfuse.sim import load_scenario

    sc = load_scenario(scenario)
    ids = list(sc.anchor_ids)
    rng = np.random.default_rng(7)
    lo, hi = np.full(len(ids), -100.0), np.full(len(ids), -30.0)
    w1, b1 = rng.normal(0, 0.7, (12, len(ids))), rng.normal(0, 0.3, 12)
    cov, params = np.array([0.3, 0.02, 0.25]), dict(DATA["params"])
    if not cells:
        w2, b2 = rng.normal(0, 0.4, (2, 12)), rng.normal(0, 0.1, 2)
        y_hi = np.array([sc.width_m - 0.2, sc.depth_m - 0.2])
        fm = FloatMLP("rssi", ids, -100.0, lo, hi, w1, b1, w2, b2, np.array([0.2, 0.2]), y_hi, cov)
    else:
        nx, ny = int(sc.width_m // 2), int(sc.depth_m // 2)
        cen = np.array([(2 * ix + 1.0, 2 * iy + 1.0) for ix in range(nx) for iy in range(ny)])
        w2, b2 = rng.normal(0, 1.5, (len(cen), 12)), rng.normal(0, 0.5, len(cen))
        fm = FloatMLP("rssi", ids, -100.0, lo, hi, w1, b1, w2, b2, -np.ones(2), np.ones(2), cov, cen, 1, 2.0)
    if compass:  # no still threshold: the robot standing there is moved along its compass heading
        params["compass"] = {"ref_rad": 1.1, "v_mps": 0.4, "still_ut": 0.0}
    if field is not None:  # the field map's part (fieldmatch.section): version 10
        params["field"] = field
    fm.track = params
    return int8_artifact(fm)


@pytest.mark.parametrize(
    "scenario, cells, at, compass",
    [
        ("lab", True, (6.0, 4.0), False),
        ("room", False, (2.0, 1.8), False),
        ("lab", True, (6.0, 4.0), True),
        ("room", False, (2.0, 1.8), True),
    ],
)
def test_the_node_filters_its_fixes_as_the_twin_does(scenario, cells, at, compass):
    """A simulated node with MODE_FILTER and odometry (lab: a cells head and its grid filter; room: a
    position head and its Kalman filter): every POSITION is what the host twin's filter makes of the same
    fixes (recomputed from their FINGERPRINTs by the int8 reference), with the same dt and odometry. With
    the artifact's compass part (version 9) the fixes without a SET_ODOMETRY are moved by the compass's
    displacement of the fix's field (the FINGERPRINT's calibrated sensor-frame mean), those with one by
    it (SET_ODOMETRY wins); and the compass moved the track (the filter without it gives other positions)."""
    from magfuse.fw import features as fwf
    from magfuse.fw import trackcompass

    art = _node_model(scenario, cells, compass)
    events = _node_track(scenario, art, at, 10, {3, 4, 7})
    model = mlpq.Model(art)
    assert (model.version == trackcompass.VERSION) == compass
    f, plain = twin.filter_for(model), twin.filter_for(model)  # plain: the same filter without the compass
    cp = trackcompass.of_model(model) if compass else None
    assert f is not None and plain is not None
    odo, last, n, differ = None, None, 0, 0
    for ev in events:
        if ev[0] == "odo":
            odo = ev[1] if odo is None else (odo[0] + ev[1][0], odo[1] + ev[1][1])
            continue
        _, p, fp = ev
        rssi, mag = fwf.from_fingerprint(fp, model.anchor_ids)
        x, y = model.predict(fwf.vector(model.feature_set, rssi, mag, model.floor_dbm))
        grow = 1.0 + p["missing"]
        cov = (model.cov[0] * grow, model.cov[1] * grow, model.cov[2] * grow)
        dt_ms = 0 if last is None else wirepos.ticks_diff(p["t_ms"], last)
        dt, plain_odo = dt_ms / 1000, odo
        if cp is not None:
            mean = fp["mag"]["mean_nt"]
            cp.run(mean[0], mean[1], mean[2], dt_ms)
            if odo is None and last is not None:
                odo = (cp.out[0] / 1000, cp.out[1] / 1000)
        last = p["t_ms"]
        if model.head == mlpq.HEAD_CELLS:
            got = f.step(np.asarray(model.cell_logits()), dt, odo)
            alone = plain.step(np.asarray(model.cell_logits()), dt, plain_odo)
        else:
            got = f.step((x, y), cov, dt, odo)
            alone = plain.step((x, y), cov, dt, plain_odo)
        differ += abs(got[0] - alone[0]) + abs(got[1] - alone[1]) > 0.01
        odo = None
        n += 1
        assert p["flags"] & wirepos.FLAG_FILTERED and p["flags"] & 0x70 == got[3], (p, got)
        assert (round(got[0] * 1000), round(got[1] * 1000)) == (
            round(p["x_m"] * 1000),
            round(p["y_m"] * 1000),
        )
        assert np.float32(got[2]).tolist() == list(p["cov"]), (got, p)
    assert n == 10 and sum(ev[0] == "odo" for ev in events) == 3
    assert (differ > 0) == compass, differ
