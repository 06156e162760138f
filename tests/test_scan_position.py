"""The node positions itself from the building's Wi-Fi scans (docs/scan.md "Positioning on the node from
scans", docs/model-format.md version 8): the scan inputs of scanfeatvec held to the host's ScanEncoder
under CPython and both MicroPython ports; the version-8 artifact (its AP table, its checks, version 7 still
read); the export of a scan bundle and its refusals; a scan model on a simulated node of the office (world
seed 2) positioning from its scans, its POSITIONs held to the host's int8 and float models on the very
scans (the SCAN frames the fingerprints flag sends); its heap on the 32-bit port at k = 7 and 24 APs; and,
slow, the whole way from `magfuse collect --scan-only` through the firmware to POSITION frames."""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
from binascii import crc32

import numpy as np
import pytest
from conftest import ROOT, require_micropython32
from scan_store_helpers import write_scan_store

from magfuse.cli import main
from magfuse.export import FloatMLP, board_fit, from_bundle, int8_artifact, int8_predict
from magfuse.fw import boardprofile, mlpq, scanfeatvec, trackheap, wire, wireposhost, wirescan
from magfuse.learn.budget import SCAN_CODE_BYTES
from magfuse.learn.bundle import read_bundle, save_bundle
from magfuse.learn.scanbundle import scan_vector
from magfuse.link import BoardLink, BoardRefused
from magfuse.positioning import position_mode, upload_model
from magfuse.robot import RobotClient
from magfuse.scanexport import load_scan_model
from magfuse.sim import load_scenario
from magfuse.sim.aps import APRadio
from magfuse.sim.boardsim import SimBoard

VECTORS = ROOT / "tests" / "vectors" / "scanfeat.json"
CHECK = ROOT / "tests" / "mpy" / "check_scanfeat_vectors.py"
OFFICE_APS = APRadio(load_scenario("office"), 0)  # the office's BSSIDs and channels (the world's layout)


# ------------------------------------------------------------------------------ the inputs of a scan


def _cpython_lines() -> list[str]:
    env = dict(os.environ, PYTHONPATH=str(ROOT / "firmware" / "lib"))
    p = subprocess.run([sys.executable, str(CHECK), str(VECTORS)], env=env, capture_output=True, timeout=60)
    assert p.returncode == 0, p.stdout.decode() + p.stderr.decode()
    return p.stdout.decode().splitlines()


def test_the_scan_inputs_match_the_hosts_encoder_under_cpython_and_both_micropython_ports(
    run_micropython, run_micropython32
):
    doc = json.loads(VECTORS.read_text())
    want = _cpython_lines()
    assert want[-1] == "failed 0" and len(want) == 1 + len(doc["scans"]) * len(doc["cases"])
    for run in (run_micropython, run_micropython32):
        got = run(CHECK, str(VECTORS))
        assert got.returncode == 0, got.stdout.decode() + got.stderr.decode()
        assert got.stdout.decode().splitlines() == want
    # the vectors cover what the rule is about: a table AP beyond the 29 strongest, a scan of none of them
    assert max(len(s) for s in doc["scans"]) > wirescan.MAX_APS
    assert len(doc["cases"][0]["aps"]) in doc["cases"][0]["missing"]
    gen = subprocess.run(
        [sys.executable, str(ROOT / "tools" / "gen_scanfeat_vectors.py"), "--check"],
        capture_output=True,
        timeout=120,
    )
    assert gen.returncode == 0, gen.stderr.decode()  # the file is what the generator writes today


def test_the_nodes_cap_and_channel_range_are_the_scan_frames():
    """scanfeatvec keeps wirescan's two numbers without importing it (its code would stay beside the model)."""
    assert (scanfeatvec.MAX_APS, scanfeatvec.CHANNEL_MAX) == (wirescan.MAX_APS, wirescan.CHANNEL_MAX)


def test_a_damaged_check_script_would_fail(tmp_path):
    """The vector check can fail: one expected input moved by 1 dB is a FAIL line and exit status 1."""
    doc = json.loads(VECTORS.read_text())
    doc["cases"][1]["expected"][0][0] += 1.0
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    env = dict(os.environ, PYTHONPATH=str(ROOT / "firmware" / "lib"))
    p = subprocess.run([sys.executable, str(CHECK), str(bad)], env=env, capture_output=True, timeout=60)
    assert p.returncode == 1 and "scan:rci 0 FAIL inputs" in p.stdout.decode()


# -------------------------------------------------------------------------------- the artifact, v8


def _scan_float(k: int, h: int, fset: str = "scan:dbm", seed: int = 0, cells: int = 0) -> FloatMLP:
    """A seeded random scan model over the office's first k APs: the position head, or a cells head."""
    rng = np.random.default_rng(seed)
    d = k * (2 if fset == "scan:rci" else 1)
    x = np.column_stack(
        [rng.uniform(-95, -40, (50, k))] + ([rng.choice([0.0, 6.0], (50, k))] if d > k else [])
    )
    lo, hi = x.min(0), x.max(0)
    w1, b1 = rng.normal(0, 0.5, (h, d)), rng.normal(0, 0.3, h)
    cov = np.array([0.5, 0.0, 0.5])
    if cells:
        cent = rng.uniform(0, 30, (cells, 2))
        m = FloatMLP(fset, [], -100.0, lo, hi, w1, b1, rng.normal(0, 1.5, (cells, h)),
                     rng.normal(0, 0.5, cells), -np.ones(2), np.ones(2), cov, cent, 1)  # fmt: skip
    else:
        m = FloatMLP(fset, [], -100.0, lo, hi, w1, b1, rng.normal(0, 0.3, (2, h)), rng.normal(0, 0.1, 2),
                     np.zeros(2), np.array([40.0, 20.0]), cov)  # fmt: skip
    m.aps = [(OFFICE_APS.bssids[i], int(OFFICE_APS.channel[i])) for i in range(k)]
    return m


def _recrc(b: bytes) -> bytes:
    return b[:-4] + struct.pack("<I", crc32(b[:-4]) & 0xFFFFFFFF)


def _table_at(m: FloatMLP) -> int:
    """Where the AP table's entries start in m's artifact (after n_aps)."""
    return 4 + 1 + 1 + len(m.feature_set) + 1 + len(m.anchor_ids) + 1


def test_a_scan_model_is_a_version_8_artifact_with_its_ap_table_and_anchor_models_stay_version_7():
    for fset in mlpq.SCAN_SETS:
        fm = _scan_float(7, 10, fset)
        art = int8_artifact(fm)
        m = mlpq.Model(art)
        assert (m.version, m.feature_set, m.anchor_ids) == (mlpq.VERSION_SCAN, fset, [])
        table = b"".join(bytes.fromhex(b.replace(":", "")) + bytes([ch]) for b, ch in fm.aps)
        assert m.aps == table and m.d == 7 * (1 + mlpq.SCAN_SETS.index(fset))
        m.check([1, 2, 3], has_mag=False)  # the board's anchors and magnetometer do not matter to it
        rng = np.random.default_rng(1)
        x = np.column_stack(
            [rng.uniform(-97, -35, (30, 7))] + ([rng.choice([0.0, 6.0], (30, 7))] if m.d > 7 else [])
        )
        assert np.abs(int8_predict(art, x) - fm.predict(x)).max() < 0.02  # int8 against float, metres
        assert mlpq.header(art)["n_aps"] == 7
    anchor = _scan_float(5, 8)
    anchor.feature_set, anchor.anchor_ids, anchor.aps = "rssi", [1, 2, 3, 4, 5], None
    a = mlpq.Model(int8_artifact(anchor))
    assert a.version == mlpq.VERSION == 7 and a.aps is None  # unchanged bytes: version-7 firmware takes it
    bad = bytearray(int8_artifact(_scan_float(7, 10)))
    bad[4] = 11
    with pytest.raises(ValueError, match=r"^model artifact version 11; this firmware reads 7 to 10$"):
        mlpq.Model(_recrc(bytes(bad)))


def test_the_int8_vectors_hold_scan_models_of_both_heads():
    """tests/vectors/mlpq.json (tools/gen_mlpq_vectors.py), which tests/test_export.py checks bit for bit on
    the plain and viper paths of both unix ports, holds version-8 artifacts of both heads and both sets."""
    data = json.loads((ROOT / "tests" / "vectors" / "mlpq.json").read_text())
    got = {}
    for name in ("scan-dbm-position", "scan-rci-cells"):
        m = mlpq.Model(bytes.fromhex(data[name]["artifact_hex"]))
        got[name] = (m.version, m.feature_set, m.head, len(m.aps) // mlpq.AP_BYTES, m.d)
    assert got == {
        "scan-dbm-position": (8, "scan:dbm", mlpq.HEAD_POSITION, 7, 7),
        "scan-rci-cells": (8, "scan:rci", mlpq.HEAD_CELLS, 5, 10),
    }


def _patched(fm: FloatMLP, edit) -> bytes:
    art = bytearray(int8_artifact(fm))
    edit(art, _table_at(fm))
    return _recrc(bytes(art))


def _same_ap(art, at):
    art[at + 7 : at + 13] = art[at : at + 6]


def _channel_0(art, at):
    art[at + 6] = 0


BAD_TABLES = [
    ("an AP listed twice", _same_ap, "lists an AP twice"),
    ("a channel of 0", _channel_0, "an AP on channel 0"),
]


@pytest.mark.parametrize("what, edit, match", BAD_TABLES, ids=[b[0] for b in BAD_TABLES])
def test_a_damaged_ap_table_is_refused_by_host_and_both_micropython_ports(
    what, edit, match, tmp_path, run_micropython, run_micropython32
):
    art = _patched(_scan_float(7, 10), edit)
    with pytest.raises(ValueError, match=match):
        mlpq.Model(art)
    (tmp_path / "bad.mfq").write_bytes(art)
    script = f"import mlpq\ntry:\n    mlpq.load({str(tmp_path / 'bad.mfq')!r})\nexcept ValueError as e:\n    print(e)\n"
    for run in (run_micropython, run_micropython32):  # the loader the node runs, reading the file in blocks
        p = run(script)
        assert match in p.stdout.decode(), p.stdout.decode() + p.stderr.decode()


def test_a_scan_table_of_another_width_or_beside_anchors_is_refused():
    fm = _scan_float(7, 10)
    fm.aps = fm.aps[:6]  # six APs for seven inputs
    with pytest.raises(ValueError, match=r"7 inputs; feature set 'scan:dbm' over 6 APs takes 6"):
        mlpq.Model(int8_artifact(fm))
    fm = _scan_float(7, 10)
    fm.anchor_ids = [1]
    with pytest.raises(ValueError, match="lists anchors or no AP"):
        mlpq.Model(int8_artifact(fm))
    fm = _scan_float(7, 10)
    fm.feature_set = "scan:sfe"
    with pytest.raises(ValueError, match=r"unknown feature set 'scan:sfe' \(known: scan:dbm, scan:rci\)"):
        mlpq.Model(int8_artifact(fm))


# ------------------------------------------------------------------------------ export of a bundle


@pytest.fixture(scope="module")
def office(tmp_path_factory):
    """A scan survey store of the office at 4 m (the simulator's scans, world seed 2), and an MLP trained
    on it by `magfuse train --scans` over the 7 APs of highest permutation importance (dBm, seed 0), exported by `magfuse export`."""
    tmp = tmp_path_factory.mktemp("scanpos")
    data = write_scan_store(tmp / "s.sqlite", "office", seed=2, spacing_m=4.0)
    argv = ["train", "--scans", "--db", str(tmp / "s.sqlite"), "--scan-features", "dbm", "--aps", "pfi:7"]
    argv += ["--method", "mlp-lm", "--hidden", "6,10", "--restarts", "2", "--out", str(tmp / "model.json")]
    assert main(argv) == 0
    assert (
        main(["export", "--model", str(tmp / "model.json"), "--format", "int8", "--out", str(tmp / "m.mfq")])
        == 0
    )
    return tmp, data


def _bundle_with(tmp, name: str, edit) -> str:
    b = read_bundle(tmp / "model.json")
    edit(b)
    save_bundle(tmp / name, b)
    return str(tmp / name)


def _multi_floor(b):
    b["scan"]["floors"] = {"floors": [0, 1], "classifier": {}, "models": [b["model"], b["model"]]}


def _sfe(b):
    b["scan"]["set"] = "sfe"


def _no_mac(b):
    b["scan"]["bssids"][0] = "ap001"


EXPORT_REFUSALS = [
    ("several floors", _multi_floor, "a model of several floors runs in the positioning service"),
    ("the sfe set", _sfe, "the board computes the scan sets dbm, rci, not 'sfe'"),
    ("an AP without a MAC", _no_mac, "the AP 'ap001' is not named by its MAC"),
]


@pytest.mark.parametrize("what, edit, said", EXPORT_REFUSALS, ids=[r[0] for r in EXPORT_REFUSALS])
def test_export_refuses_in_one_sentence_what_the_board_cannot_run(office, what, edit, said, capsys):
    tmp, _ = office
    path = _bundle_with(tmp, what.replace(" ", "_") + ".json", edit)
    out = tmp / (what.replace(" ", "_") + ".mfq")
    assert main(["export", "--model", path, "--format", "int8", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and said in err[0], err
    assert not out.exists()


def test_export_refuses_a_scan_model_that_does_not_fit_beside_its_filter_and_code(office, capsys):
    """The office's bundle with a 300-neuron hidden layer (random weights): the model alone is within the
    budget (20480 bytes), with its filter and its scans' code it is not; export says so in one sentence,
    writes nothing."""
    tmp, _ = office
    rng = np.random.default_rng(3)
    h = 300

    def widen(b):
        m = b["model"]
        m["W1"], m["b1"] = rng.normal(0, 0.3, (h, 7)).tolist(), rng.normal(0, 0.1, h).tolist()
        m["W2"], m["hidden"], m["params"]["hidden"] = rng.normal(0, 0.1, (2, h)).tolist(), h, h
        m.pop("act_max", None)

    path, out = _bundle_with(tmp, "wide.json", widen), tmp / "wide.mfq"
    assert main(["export", "--model", path, "--format", "int8", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "with its tracking filter and its scans' code would hold" in err[0], err
    assert not out.exists()
    held = int(err[0].split("would hold ")[1].split()[0])
    beside = trackheap.filter_bytes(mlpq.HEAD_POSITION, 2, 0) + SCAN_CODE_BYTES
    assert held - beside < boardprofile.get()["model_budget_bytes"] < held  # alone it would fit


def test_the_exported_scan_model_is_the_bundles_mlp_on_the_hosts_encoder(office):
    tmp, data = office
    b, model, scaler = load_scan_model(tmp / "model.json")
    fm = from_bundle(b, model, scaler)
    art = (tmp / "m.mfq").read_bytes()
    m = mlpq.Model(art)
    assert m.feature_set == "scan:dbm" and len(m.aps) == 7 * mlpq.AP_BYTES
    assert [(b_, ch) for b_, ch in fm.aps] == list(
        zip(b["scan"]["bssids"], b["scan"]["channels"], strict=True)
    )
    enc_x = np.array([scan_vector(_encoder(b), _scan_of(data, i)) for i in range(len(data))])
    node_x = np.array(
        [scanfeatvec.vector(m.feature_set, m.aps, _records(data, i))[0] for i in range(len(data))]
    )
    np.testing.assert_array_equal(node_x, enc_x)  # the node's inputs of each scan are the encoder's
    assert np.abs(int8_predict(art, node_x) - fm.predict(enc_x)).max() < 0.05
    resident, budget = board_fit(art)
    assert resident == mlpq.resident_bytes(**mlpq.header(art)) + trackheap.of_model(m) + SCAN_CODE_BYTES
    assert resident <= budget


def _encoder(b):
    from magfuse.learn.scanfeat import ScanEncoder

    s = b["scan"]
    return ScanEncoder(s["set"], np.array(s["bssids"]), np.array(s["channels"]), s["not_heard"])


def _records(data, i) -> list[tuple[bytes, int, int]]:
    from magfuse.sim.building import bssid_bytes

    heard = np.flatnonzero(np.isfinite(data.rssi[i]))
    return [(bssid_bytes(str(data.bssids[j])), int(data.channel[j]), int(data.rssi[i, j])) for j in heard]


def _scan_of(data, i) -> dict:
    return {"aps": _records(data, i)}


# ------------------------------------------------------------------------------ on a simulated node

TEST_POINTS = 6  # of the office's off-grid test points, 2 fixes each


def _fixes(link: BoardLink, robot: RobotClient, points, **mode) -> list[tuple[tuple, dict, dict]]:
    """At each point: POSITION_MODE at 5 Hz with the fingerprints flag, two (point, POSITION, its SCAN)."""
    out = []
    for x, y in points:
        robot.move(float(x), float(y))
        position_mode(link, 5.0, fingerprints=True, **mode)
        scans: dict[int, dict] = {}
        got = 0
        for mtype, _seq, msg in link.messages(10.0):
            if mtype == wire.SCAN:
                s = wirescan.unpack_scan(msg)
                scans[s["scan_seq"]] = s
            elif mtype == wire.POSITION:
                p = wireposhost.unpack_position(msg)
                out.append(((float(x), float(y)), p, scans.pop(p["seq"])))  # its scan came first
                got += 1
                if got == 2:
                    break
        position_mode(link, 0)
        assert got == 2, (x, y, got)
    return out


def _held_to_the_host(fixes, art: bytes, fm: FloatMLP, enc) -> np.ndarray:
    """Each fix against the host on the very scan it came from (its SCAN frame): the int8 reference to the
    millimetre a POSITION carries, the float model within quantisation; returns the errors (m)."""
    node = np.array([[p["x_m"], p["y_m"]] for _, p, _ in fixes])
    x = np.array([scan_vector(enc, s) for _, _, s in fixes])
    assert np.abs(node - int8_predict(art, x)).max() <= 0.0006  # int32 millimetres, rounded
    assert np.abs(node - fm.predict(x)).max() < 0.05
    return np.hypot(*(node - np.array([xy for xy, _, _ in fixes])).T)


def test_a_scan_model_positions_the_node_from_its_scans(office):
    """The office's scan model uploaded to a node of the office (no anchor heard matters): each fix a scan
    (its real time apart on the board's clock), POSITION frames and $MFPOS lines, the host's int8 and float
    models give the same on the scans the node sent, errors within the office, the filter works on it, and
    a SCAN command while positioning is refused BUSY (and answered when not, the model positioning on after)."""
    tmp, data = office
    art = (tmp / "m.mfq").read_bytes()
    b, model, scaler = load_scan_model(tmp / "model.json")
    fm, enc = from_bundle(b, model, scaler), _encoder(b)
    scn = load_scenario("office")
    points = scn.test_points()[:TEST_POINTS]
    with SimBoard(scn, seed=2) as board:
        robot = RobotClient(board.robot_url)
        with BoardLink(board.port) as link:
            link.hello()
            upload_model(link, art)
            fixes = _fixes(link, robot, points)
            position_mode(link, 5.0)
            with pytest.raises(BoardRefused, match="SCAN refused: the node is positioning") as refused:
                link.request({"cmd": wirescan.CMD_SCAN, "data": wirescan.pack_command(1)}, 10.0, what="SCAN")
            assert refused.value.code == wire.BUSY
            position_mode(link, 0)
            got = link.command({"cmd": wirescan.CMD_SCAN, "data": wirescan.pack_command(7)}, wire.SCAN, 10.0)
            assert wirescan.unpack_scan(got)["scan_seq"] == 7  # a SCAN beside a scan model, which goes on:
            filtered = _fixes(link, robot, scn.test_points()[:2], filter=True)
            counters = link.status()["counters"]
        lines = list(board.server.robot_uart_lines)
    err = _held_to_the_host(fixes, art, fm, enc)
    # a sane range: well under a guess of the survey's centre at every point, never off the building
    guess = np.hypot(*(np.repeat(points, 2, axis=0) - data.xy[data.kind == "grid"].mean(axis=0)).T)
    assert err.mean() < 0.75 * guess.mean() and err.max() < np.hypot(scn.width_m, scn.depth_m), (err, guess)
    period = boardprofile.get()["ticks_period_ms"]  # the board's ticks wrap (the simulated one's soon)
    for (_, p, _), (_, q, s) in zip(fixes[::2], fixes[1::2], strict=True):
        assert s["t_ms"] >= 11 * 60 and (q["t_ms"] - p["t_ms"]) % period >= s["t_ms"]  # a scan per fix
        assert p["cov"] == pytest.approx(b["report"]["error_cov_m2"], rel=1e-6)
    assert all(p["flags"] & 16 for _, p, _ in filtered)  # FLAG_FILTERED: the Kalman filter took them
    assert counters["scans"] >= 2 * TEST_POINTS + 4 and counters.get("radio_errors", 0) == 0
    assert sum(line.startswith("$MFPOS,") for line in lines) >= 2 * TEST_POINTS


def test_a_node_reset_mid_positioning_comes_back_positioning_from_its_stored_scan_model(office):
    """A reset at board time 30 s while the office's scan model positions: the node boots, loads the stored
    scan model (with its fixes' code) and resumes from position.json, no command sent."""
    import time

    from magfuse.positioning import positions

    tmp, _ = office
    with SimBoard(load_scenario("office"), seed=2, faults={"resets_at_ms": [30000]}) as board:
        RobotClient(board.robot_url).move(12.0, 9.0)
        with BoardLink(board.port) as link:
            link.hello()
            upload_model(link, (tmp / "m.mfq").read_bytes())
            position_mode(link, 1.0)
            before = [p for _, p in zip(range(2), positions(link, 10.0), strict=False)]
            end, hello = time.monotonic() + 60, False
            while time.monotonic() < end and not hello:
                hello = any(t == wire.HELLO for t, _s, _m in link.messages(0.5))
            after = [p for _, p in zip(range(2), positions(link, 15.0), strict=False)]
            status = link.status()
        assert board.server.faults.get("reset") == 1
    assert len(before) == 2 and hello and len(after) == 2
    assert after[0]["seq"] < before[-1]["seq"]  # a new run: the count starts again at boot
    assert any("positioning resumed" in t for t in link.logs)
    assert status["counters"]["boots"] == 2 and status["counters"]["scans"] >= 2


# ---------------------------------------------------------------------------- the node's heap, 32-bit


def _node_heap(tmp_path, upload: bytes, big: bytes, fixes: int) -> tuple[dict, dict, int]:
    """tests/mpy/node_heap.py on the 32-bit port at the board's heap, from the compiled firmware tree,
    against a world server of the office (world seed 1): `upload` taken, positioned with for `fixes` fixes
    (one scan each), `big` refused, positioned again. ({phase: (allocated, answer)}, {run: (heaps, fixes)},
    the scans the world made)."""
    from magfuse.fw import boardcfg
    from magfuse.sim import boardsim

    require_micropython32()
    cmd, arch, _ = boardsim.interpreter("32")
    sb = SimBoard("office", seed=1)
    srv, addr = sb.server.serve()
    try:
        (tmp_path / "board.json").write_text(boardcfg.dumps(boardcfg.validate(sb.board_config())))
        (tmp_path / "upload.mfq").write_bytes(upload)
        (tmp_path / "big.mfq").write_bytes(big)
        fw = boardsim.compiled_firmware(arch)
        env = dict(os.environ, MICROPYPATH=f"{fw / 'lib'}:{fw}", MAGFUSE_SIM=addr)
        p = subprocess.run(
            [*cmd, str(ROOT / "tests" / "mpy" / "node_heap.py"), str(fixes)],
            capture_output=True,
            env=env,
            cwd=tmp_path,
            stdin=subprocess.DEVNULL,
            timeout=120,
        )
    finally:
        srv.shutdown()
        srv.server_close()
    assert p.returncode == 0, (p.stdout + p.stderr).decode()[-2000:]
    phases, runs = {}, {}
    for line in p.stdout.decode().splitlines():
        f = line.split(" ", 5)
        if f[0] == "phase":
            phases[f[1]] = (int(f[2]), f[5])
        elif f[0] == "heaps":  # heaps NAME H1 H2 H3 H4 fixes N
            f = line.split()
            runs[f[1]] = ([int(v) for v in f[2:6]], int(f[7]))
    return phases, runs, len(sb.server.scans)


@pytest.fixture(scope="module")
def anchor_baseline(tmp_path_factory):
    """What the node holds after its fixes with an anchor model of the office's anchors (10 hidden, its
    filter on) beyond the model's own resident_bytes: the filter and what the fixes interned, the part a
    scan model shares, measured in the same run as the scan models' (node_heap.py, 32-bit port)."""
    from magfuse.sim.boardsim import SimBoard as _Sim

    fm = _scan_float(4, 10)
    fm.feature_set, fm.anchor_ids, fm.aps = (
        "rssi",
        list(_Sim("office", seed=1).board_config()["anchors"]),
        None,
    )
    art = int8_artifact(fm)
    phases, runs, _ = _node_heap(tmp_path_factory.mktemp("anchor"), art, _big(), 8)
    return runs["fixes"][0][-1] - phases["boot"][0] - mlpq.resident_bytes(**mlpq.header(art))


def _big() -> bytes:
    return int8_artifact(_scan_float(24, 300, "scan:rci"))


@pytest.mark.slow
@pytest.mark.parametrize("k, hidden", [(7, 10), (24, 20)])
def test_a_scan_model_of_k_aps_fits_the_boards_heap_as_board_fit_says(tmp_path, anchor_baseline, k, hidden):
    """On the 32-bit port at the board's heap: the node takes a scan model of k APs, positions from its
    scans with the filter (8 fixes, the heap the same after each quarter of them), refuses a scan model the
    heap cannot hold, and positions again. What it holds after its fixes beyond the model and what an
    anchor model's fixes hold beside theirs is its scans' code, SCAN_CODE_BYTES within 512 bytes and never
    more; and board_fit's figure covers all it holds."""
    art = int8_artifact(_scan_float(k, hidden))
    resident, budget = board_fit(art)
    assert resident <= budget < board_fit(_big())[0]
    phases, runs, scans = _node_heap(tmp_path, art, _big(), 8)
    for name in ("uploaded", "filter_on", "off", "filter_again", "off_again"):
        assert phases[name][1] == "ACK", (name, phases)
    assert phases["refused"][1] == "ERROR the model does not fit this board's heap; previous model kept"
    for name, (heaps, n) in runs.items():
        assert n == 8 and max(heaps) == min(heaps), (name, heaps, n)
    assert scans == 16  # one scan a fix, no more
    held = runs["fixes"][0][-1] - phases["boot"][0]
    code = held - mlpq.resident_bytes(**mlpq.header(art)) - anchor_baseline
    assert SCAN_CODE_BYTES - 512 <= code <= SCAN_CODE_BYTES, (code, held, anchor_baseline)
    assert held <= resident, (held, resident)


@pytest.mark.parametrize(
    "k, hidden, fset, cells", [(7, 10, "scan:dbm", 0), (24, 20, "scan:rci", 0), (7, 8, "scan:dbm", 20)]
)
def test_resident_bytes_holds_for_scan_models_on_the_32_bit_port(tmp_path, k, hidden, fset, cells):
    """mlpq.resident_bytes of a scan model (its AP table and the attribute it steps) against the loaded
    model on the 32-bit port, plain and fast path, both heads: never under, at most 96 bytes over."""
    from magfuse.sim.boardsim import compiled_firmware

    path = tmp_path / "scan.mfq"
    anchor = tmp_path / "anchor.mfq"  # loaded first: what a node's first load interns is not the model's
    path.write_bytes(int8_artifact(_scan_float(k, hidden, fset, cells=cells)))
    anchor.write_bytes(int8_artifact(_scan_float(k, hidden, fset, cells=cells)))
    lib = compiled_firmware("x86") / "lib"
    p = subprocess.run(
        [require_micropython32(), "-X", f"heapsize={boardprofile.get()['heap_bytes']}",
         str(ROOT / "tests" / "mpy" / "model_heap.py"), str(anchor), str(path)],
        env=dict(os.environ, MICROPYPATH=str(lib)), capture_output=True, timeout=120,
    )  # fmt: skip
    assert p.returncode == 0, p.stdout.decode() + p.stderr.decode()
    rows = [line.split() for line in p.stdout.decode().splitlines() if line.startswith(str(path))]
    assert [r[1] for r in rows] == ["plain", "fast"]
    for _, kind, resident, *_ in rows:
        hd = mlpq.header(path.read_bytes())
        want = mlpq.resident_bytes(**hd, fast=kind == "fast")
        assert 0 <= want - int(resident) <= 96, (kind, resident, want)


# ------------------------------------------------------------------------------------- end to end


@pytest.mark.slow
def test_from_a_scan_only_survey_through_the_firmware_to_positions_on_the_node(tmp_path, capsys):
    """The whole way on one simulated node of the office (world seed 2): `magfuse collect --scan-only` at
    4 m through the firmware's SCAN, `magfuse train --scans` (pfi:7 APs, dBm, mlp-lm, seed 0), `magfuse
    export --format int8`, `magfuse upload-model`, then POSITION frames at six test points, held to the
    host's int8 and float models on the scans the node sent, and within the office."""
    from magfuse.learn.scan import ScanData
    from magfuse.plan import grid_plan, write_plan

    scn = load_scenario("office")
    write_plan(tmp_path / "plan.csv", grid_plan(scn, 4.0))
    db, model, mfq = tmp_path / "s.sqlite", tmp_path / "model.json", tmp_path / "m.mfq"
    with SimBoard(scn, seed=2) as board:
        argv = ["collect", "--port", board.port, "--plan", str(tmp_path / "plan.csv"), "--db", str(db)]
        assert main([*argv, "--survey", "f0", "--robot", board.robot_url, "--scan-only"]) == 0
        argv = ["train", "--scans", "--db", str(db), "--scan-features", "dbm", "--aps", "pfi:7"]
        argv += ["--split", "all-grid", "--method", "mlp-lm", "--hidden", "6,10", "--restarts", "2"]
        assert main([*argv, "--out", str(model)]) == 0
        assert main(["export", "--model", str(model), "--format", "int8", "--out", str(mfq)]) == 0
        assert main(["upload-model", "--port", board.port, "--model", str(mfq), "--rate", "0"]) == 0
        said = capsys.readouterr().out
        assert "48 Wi-Fi scans" in said and "7 inputs (scan:dbm)" in said, said
        points = scn.test_points()[:TEST_POINTS]
        with BoardLink(board.port) as link:
            link.hello()
            fixes = _fixes(link, RobotClient(board.robot_url), points)
    b, m, scaler = load_scan_model(model)
    err = _held_to_the_host(fixes, mfq.read_bytes(), from_bundle(b, m, scaler), _encoder(b))
    train = ScanData.from_store(db, "f0")
    guess = np.hypot(*(np.repeat(points, 2, axis=0) - train.xy.mean(axis=0)).T)
    assert err.mean() < 0.75 * guess.mean() and err.max() < np.hypot(scn.width_m, scn.depth_m), (err, guess)


@pytest.mark.parametrize("k, fset", [(7, "scan:dbm"), (24, "scan:dbm"), (24, "scan:rci")])
def test_scan_reserve_is_what_a_scan_model_holds_beyond_the_anchor_model_training_counts(k, fset):
    """Training counts a scan model as an anchor model of its APs (context_of: the feature set "rssi", one
    anchor per AP) less budget.scan_reserve off the budget; the two add up to what export's board_fit says
    the board holds, so what mlp-auto and mlp-cells choose is what export takes."""
    from magfuse.learn.budget import scan_reserve, tracking_bytes

    art = int8_artifact(_scan_float(k, 10, fset))
    d = k * (2 if fset == "scan:rci" else 1)
    counted = mlpq.resident_bytes(d, 10, mlpq.HEAD_POSITION, 2, 769, k, len("rssi")) + tracking_bytes()
    assert counted + scan_reserve(k, fset) == board_fit(art)[0]


def _fits_as_anchor_model_alone(k: int) -> int:
    """The fewest hidden neurons (in steps of 5) whose model of k APs' dBm fits the board's budget as an anchor
    model of k anchors, but not beside a scan model's AP table and code (budget.scan_reserve)."""
    from magfuse.learn.budget import board_budget, scan_reserve, tracking_bytes

    budget = board_budget("esp32-generic")
    for h in range(5, 1000, 5):
        counted = mlpq.resident_bytes(k, h, mlpq.HEAD_POSITION, 2, 769, k, len("rssi")) + tracking_bytes()
        if counted <= budget < counted + scan_reserve(k, "scan:dbm"):
            return h
    raise AssertionError("no hidden count fits as an anchor model alone")


def test_mlp_auto_on_every_ap_chooses_a_model_export_takes(office, capsys):
    """On all 24 APs of the office `train --scans --method mlp-auto` chooses a model `magfuse export`
    writes; a sweep of one hidden count alone whose model fits the budget as an anchor model, not beside a
    scan model's AP table and code, is refused in one sentence that says why, and nothing is written."""
    tmp, _ = office
    model, art = tmp / "auto.json", tmp / "auto.mfq"
    argv = ["train", "--scans", "--db", str(tmp / "s.sqlite"), "--scan-features", "dbm", "--aps", "all"]
    argv += ["--method", "mlp-auto", "--restarts", "1", "--hidden"]
    assert main(argv + ["10", "--out", str(model)]) == 0
    assert main(["export", "--model", str(model), "--format", "int8", "--out", str(art)]) == 0, (
        capsys.readouterr().err
    )
    resident, budget = board_fit(art.read_bytes())
    assert resident <= budget
    assert main(argv + [str(_fits_as_anchor_model_alone(24)), "--out", str(tmp / "none.json")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "less the" in err[0] and "a scan model holds beside it" in err[0], err
    assert not (tmp / "none.json").exists()
