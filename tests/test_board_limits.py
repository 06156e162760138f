"""The simulated board is no kinder than an ESP32_GENERIC (docs/board-profiles.md).

Each test runs the real firmware on a simulated board (the 32-bit unix port at the board's heap where that
port is found) and checks a limit a real board has: the ESP-NOW receive ring that keeps old beacons, the
2**30 ms ticks wrap, the 256-byte UART receive buffer.
"""

from __future__ import annotations

import contextlib

import numpy as np
import pytest

from magfuse.collect import collect
from magfuse.export import FloatMLP, int8_artifact
from magfuse.features import MinMax
from magfuse.fw import boardprofile, wire
from magfuse.learn.dataset import Dataset
from magfuse.learn.lm import LMMLP
from magfuse.link import BoardLink
from magfuse.plan import grid_plan, write_plan
from magfuse.positioning import chunk_size, position_mode, positions, upload_model
from magfuse.robot import RobotClient
from magfuse.sim import World, load_scenario
from magfuse.sim.boardsim import SimBoard

PERIOD = boardprofile.get()["ticks_period_ms"]


@contextlib.contextmanager
def positioning(artifact: bytes, rate_hz: float, scenario="room", at=(2.0, 1.8), **board):
    """A simulated node (SimBoard options in `board`) with `artifact` uploaded, positioning at rate_hz with
    the robot at `at`; yields the link, and switches positioning off after."""
    with SimBoard(scenario, seed=1, **board) as sim:
        RobotClient(sim.robot_url).move(*at)
        with BoardLink(sim.port) as link:
            link.hello()
            upload_model(link, artifact)
            position_mode(link, rate_hz)
            yield link
            position_mode(link, 0)


@pytest.fixture(scope="module")
def lm_artifact():
    """A small RSSI-only position model of the room (the paper's network)."""
    d = Dataset.from_sim(World(load_scenario("room"), seed=0).paper_survey())
    x = d.features("rssi")
    sc = MinMax.fit(x)
    m = LMMLP(8, seed=0).fit(sc.transform(x), d.xy)
    return int8_artifact(FloatMLP.from_model(m, sc, "rssi", [1, 2, 3, 4, 5], cov=[0.25, 0.0, 0.2]))


def _cells_artifact(hidden: int, cells: int, fset: str = "rssi+bxbybz", cell_m: float = 0.8) -> bytes:
    """A cells model of the lab's anchors and inputs with random weights, for its size and its cost: its
    cells squares of cell_m on the lab's floor (12 x 8 m: at 0.8 m a 15 x 10 lattice), so its grid filter
    counts with it as mlp-cells' does."""
    rng = np.random.default_rng(1)
    nx, ny = round(12 / cell_m), round(8 / cell_m)
    squares = rng.choice(nx * ny, cells, replace=False)
    centroids = (np.column_stack([squares % nx, squares // nx]) + 0.5) * cell_m
    d = 8 if fset == "rssi+bxbybz" else 5
    lo = np.r_[np.full(5, -100.0), [-40.0, -40.0, -60.0]][:d]
    return int8_artifact(
        FloatMLP(
            fset,
            [1, 2, 3, 4, 5],
            -100.0,
            lo,
            lo + 60.0,
            rng.normal(0, 0.7, (hidden, d)),
            rng.normal(0, 0.3, hidden),
            rng.normal(0, 1.0, (cells, hidden)),
            rng.normal(0, 0.3, cells),
            -np.ones(2),
            np.ones(2),
            np.array([0.3, 0.0, 0.3]),
            centroids,
            out_planes=1,  # as mlp-cells exports it
            cell_m=cell_m,
        )
    )


@pytest.fixture(scope="module")
def demo_artifact():
    """The largest model `magfuse export` lets onto the board (the demo's is sized to the same budget): a
    cells head over the lab's 110 cells of 0.8 m with as many hidden neurons as the model heap holds, or,
    where no such model fits beside its grid filter, over fewer, larger cells (as mlp-cells shrinks)."""
    from magfuse.export import board_fit

    for cell_m in (0.8, 1.2, 1.6, 2.4):
        best = None
        cells = min(110, round(12 / cell_m) * round(8 / cell_m))
        for h in range(5, 200, 5):
            art = _cells_artifact(h, cells, cell_m=cell_m)
            resident, budget = board_fit(art)
            if resident > budget:
                break
            best = art
        if best is not None:
            return best
    pytest.fail("no cells model of the lab fits the model budget beside its grid filter")


# ------------------------------------------------------------------------------------- ESP-NOW ring


def test_the_profile_derives_the_espnow_ring_from_the_drivers_rule():
    p = boardprofile.get("esp32-generic")
    assert p["espnow_rxbuf_bytes"] == 2 * (13 + 1470)
    # recv_cb drops a packet when header + MAC + message >= the free space: 37 bytes for a signed beacon
    # (13 + 24), 80 fit.
    assert boardprofile.espnow_capacity(p["espnow_rxbuf_bytes"]) == 80
    assert boardprofile.espnow_capacity(74) == 1 and boardprofile.espnow_capacity(75) == 2
    with pytest.raises(ValueError, match="unknown board profile 'esp8266'"):
        boardprofile.get("esp8266")


def _survey(tmp_path, env):
    scn = load_scenario("lab")
    points = grid_plan(scn)[::150][:6]  # six points a metre or more apart
    plan = tmp_path / "plan.csv"
    write_plan(plan, points)
    with SimBoard(scn, seed=0, env=env) as board:
        collect(board.port, plan, tmp_path / "s.sqlite", "lab", board.robot_url, scenario=scn)
        srv = board.server
        return srv.stale_delivered, srv.delivered, srv.rx_dropped, srv.drained


def test_every_surveyed_beacon_was_heard_after_its_sample_command(tmp_path):
    stale, delivered, dropped, drained = _survey(tmp_path, {})
    assert delivered >= 6 * 5 * 10
    assert stale == 0
    # The node idled between points with its ring full: the drain at each SAMPLE threw those beacons away.
    assert drained > 0 and dropped > 0


def test_without_the_drain_a_survey_reads_the_previous_points_beacons(tmp_path):
    stale, delivered, _, drained = _survey(tmp_path, {"MAGFUSE_SIM_NO_DRAIN": "1"})
    assert drained == 0
    assert stale > 100  # most of each point's first beacons were heard where the robot stood before


# ------------------------------------------------------------------------------------------- heap


def _board32():
    """The simulated board's command and native arch on the 32-bit port (a skip or, under CI, a failure
    where it is absent)."""
    from conftest import require_micropython32

    from magfuse.sim import boardsim

    require_micropython32()
    cmd, arch, _ = boardsim.interpreter("32")
    return cmd, arch


def _harness(tmp_path, script: str, *args: str, files=None, timeout=300) -> str:
    """Run tests/mpy/<script> on the 32-bit port at the board's heap, from the compiled firmware tree, in a
    folder with board.json (and `files`), against a world server of the room; returns its stdout."""
    import os
    import subprocess

    from conftest import ROOT

    from magfuse.fw import boardcfg
    from magfuse.sim import boardsim

    cmd, arch = _board32()
    sb = SimBoard("room", seed=1)
    srv, addr = sb.server.serve()
    try:
        (tmp_path / "board.json").write_text(boardcfg.dumps(boardcfg.validate(sb.board_config())))
        for name, data in (files or {}).items():
            (tmp_path / name).write_bytes(data)
        fw = boardsim.compiled_firmware(arch)
        env = dict(os.environ, MICROPYPATH=f"{fw / 'lib'}:{fw}", MAGFUSE_SIM=addr)
        p = subprocess.run(
            [*cmd, str(ROOT / "tests" / "mpy" / script), *args],
            capture_output=True,
            env=env,
            cwd=tmp_path,
            stdin=subprocess.DEVNULL,
            timeout=timeout,
        )
    finally:
        srv.shutdown()
        srv.server_close()
    assert p.returncode == 0, (p.stdout + p.stderr).decode()[-2000:]
    return p.stdout.decode()


def test_the_simulated_board_gives_the_firmware_the_boards_heap_and_the_profile_says_what_it_holds(tmp_path):
    """The simulated hardware layer's own heap fits its allowance, and the booted firmware's (plus the real
    hardware layer's) fits the profile's firmware_heap_bytes, not far under it."""
    from magfuse.sim import boardsim

    got = {m: int(_harness(tmp_path, "boot_heap.py", m).split()[-1]) for m in ("sim-only", "boot")}
    prof = boardprofile.get()
    assert got["sim-only"] <= boardsim.SIM_HAL_ALLOWANCE_BYTES
    firmware = got["boot"] - got["sim-only"] + prof["hal_heap_bytes"]
    assert prof["firmware_heap_bytes"] - 4096 <= firmware <= prof["firmware_heap_bytes"]


@pytest.mark.slow
def test_ten_thousand_fixes_leave_the_heap_as_they_found_it(tmp_path, demo_artifact):
    out = _harness(
        tmp_path, "positioning_soak.py", "10000", "1000", "500", files={"model.mfq": demo_artifact}
    )
    heaps = [int(v) for v in out.split("heap")[1].split("\n")[0].split()]
    assert len(heaps) == 10 and "fixes 10000" in out
    assert max(heaps) == min(heaps), heaps


def _big_artifact(hidden: int) -> bytes:
    """An RSSI model of the room's anchors with `hidden` neurons (a cells head: as many outputs, so no
    layer has more inputs than the format takes): random weights, for its size alone."""
    rng = np.random.default_rng(0)
    return int8_artifact(
        FloatMLP(
            "rssi",
            [1, 2, 3, 4, 5],
            -100.0,
            np.full(5, -100.0),
            np.full(5, -20.0),
            rng.normal(0, 1, (hidden, 5)),
            rng.normal(0, 1, hidden),
            rng.normal(0, 0.1, (hidden, hidden)),
            np.zeros(hidden),
            -np.ones(2),
            np.ones(2),
            np.zeros(3),
            rng.uniform(0, 3, (hidden, 2)),
        )
    )


def test_a_model_the_heap_cannot_hold_is_refused_and_the_running_one_goes_on(lm_artifact):
    from magfuse.errors import UserError
    from magfuse.export import board_fit
    from magfuse.fw import mlpq

    _board32()
    big = _big_artifact(150)
    resident, budget = board_fit(big)
    assert len(big) <= mlpq.MAX_BYTES and resident > budget + 20000  # export would refuse it
    with positioning(lm_artifact, 5.0) as link:
        with pytest.raises(UserError, match="does not fit this board's heap; previous model kept"):
            upload_model(link, big, validate=False)  # the host would refuse it: the board's own refusal
        got = [p for _, p in zip(range(5), positions(link, 5.0), strict=False)]
        position_mode(link, 0)
        link.hello()  # the node is up and says so
    assert len(got) == 5 and all(0 <= p["x_m"] <= 6.6 and 0 <= p["y_m"] <= 3.6 for p in got)  # in the room


def _position_artifact(hidden: int) -> bytes:
    """A position model of the room's anchors on RSSI, Bx, By, Bz with `hidden` neurons: random weights, for
    its size (its first layer's planes, bias and rescaling grow with it)."""
    rng = np.random.default_rng(0)
    lo = np.r_[np.full(5, -100.0), [-40.0, -40.0, -60.0]]
    return int8_artifact(
        FloatMLP(
            "rssi+bxbybz", [1, 2, 3, 4, 5], -100.0, lo, lo + 60.0, rng.normal(0, 1, (hidden, 8)),
            rng.normal(0, 1, hidden), rng.normal(0, 0.1, (2, hidden)), np.zeros(2), -np.ones(2), np.ones(2),
            np.array([0.3, 0.0, 0.3]),
        )
    )  # fmt: skip


@pytest.fixture(scope="module")
def position_artifact():
    """The largest position model `magfuse export` lets onto the board, its Kalman filter counted."""
    from magfuse.export import board_fit

    best = None
    for h in range(20, 1000, 10):
        art = _position_artifact(h)
        resident, budget = board_fit(art)
        if resident > budget:
            break
        best = art
    assert best is not None
    return best


def _node_heap(tmp_path, artifact: bytes, fixes: int) -> tuple[dict, dict]:
    """tests/mpy/node_heap.py on the 32-bit port at the board's heap with `artifact` uploaded and a refused
    oversized one: {phase: (heap allocated, flash_errors, answer)}, {run: (heaps per quarter, fixes)}."""
    out = _harness(
        tmp_path, "node_heap.py", str(fixes), files={"upload.mfq": artifact, "big.mfq": _big_artifact(150)}
    )
    phases, runs = {}, {}
    for line in out.splitlines():
        f = line.split(" ", 5)
        if f[0] == "phase":
            phases[f[1]] = (int(f[2]), int(f[4]), f[5])
        elif f[0] == "heaps":  # heaps NAME H1 H2 H3 H4 fixes N
            f = line.split()
            runs[f[1]] = ([int(v) for v in f[2:6]], int(f[7]))
    return phases, runs


def _held_beside_its_filter(tmp_path, artifact: bytes, fixes: int) -> None:
    """The node takes the model (its filter made as it loads), positions with the filter for `fixes` fixes
    (the robot's odometry after each) with its heap the same after each quarter of them, stops, refuses a
    model the heap cannot hold, and positions with the filter and stops again; every settings write kept.
    What it holds with the model is what board_fit predicts, not more."""
    from magfuse.export import board_fit

    resident, budget = board_fit(artifact)
    assert resident <= budget
    phases, runs = _node_heap(tmp_path, artifact, fixes)
    for name in ("uploaded", "filter_on", "off", "filter_again", "off_again"):
        assert phases[name][2] == "ACK", (name, phases)
    assert phases["refused"][2] == "ERROR the model does not fit this board's heap; previous model kept"
    assert sorted(runs) == ["fixes", "fixes_again"]
    for name, (heaps, n) in runs.items():
        assert n == fixes and max(heaps) == min(heaps), (name, heaps, n)
    assert phases["off_again"][1] == 0, "positioning settings not kept"
    # the model and its filter, and what the upload's code interned once: board_fit's, within 512 bytes
    # (the filter's code is measured to +-256 bytes: tests/test_filter_heap.py)
    held = phases["filter_on"][0] - phases["boot"][0]
    assert held <= resident + 512, (held, resident)


def test_the_largest_cells_model_filters_beside_its_heap_and_after_a_refused_one(tmp_path, demo_artifact):
    _held_beside_its_filter(tmp_path, demo_artifact, 200)


def test_a_field_map_model_filters_beside_its_heap_and_after_a_refused_one(tmp_path):
    """A version-10 position model with the room's field map (its filter the field filter) on the 32-bit
    port at the board's heap: uploaded, filtering with odometry at a stable heap, a refused model, again."""
    from test_trackfield import _room_field_model

    _held_beside_its_filter(tmp_path, _room_field_model(), 300)


@pytest.mark.slow
@pytest.mark.parametrize("head", ["cells", "position"])
def test_the_largest_models_filter_thousands_of_fixes_with_the_heap_stable(
    tmp_path, head, demo_artifact, position_artifact
):
    _held_beside_its_filter(tmp_path, demo_artifact if head == "cells" else position_artifact, 2000)


# ------------------------------------------------------------------------------------------ ticks


def test_the_simulated_clock_starts_five_minutes_before_the_wrap_by_default(lm_artifact):
    with positioning(lm_artifact, 5.0) as link:
        t = next(positions(link, 5.0))["t_ms"]
    assert PERIOD - 300_000 <= t < PERIOD - 290_000


def _rate(times_ms: np.ndarray) -> float:
    return (len(times_ms) - 1) / (times_ms[-1] - times_ms[0]) * 1000.0


def test_an_anchor_keeps_its_beacon_rate_across_the_ticks_wrap():
    start = PERIOD - 3000  # the wrap comes 3 s of board time after boot
    with SimBoard("room", seed=0, role="anchor", ticks_start_ms=start) as board:
        srv = board.server
        import time

        deadline = time.monotonic() + 60
        while (not srv.send_ms or srv.send_ms[-1] < 7000) and time.monotonic() < deadline:
            time.sleep(0.05)
        sent = np.array(srv.send_ms, dtype=float)
    wrap = PERIOD - start  # board ms since boot at which ticks_ms() wraps
    before = sent[(sent > 500) & (sent < wrap)]
    after = sent[(sent > wrap) & (sent < wrap + 4000)]
    hz = boardprofile.get()  # noqa: F841 - the rate is the board config's, 50 Hz by default
    assert len(before) > 100 and len(after) > 100
    assert _rate(before) == pytest.approx(50.0, rel=0.01)
    assert _rate(after) == pytest.approx(50.0, rel=0.01)


@pytest.mark.slow
def test_a_positioning_node_keeps_its_fix_rate_across_the_ticks_wrap(lm_artifact):
    start = PERIOD - 20_000  # 20 s of fixes before the wrap, 12 s after
    with positioning(lm_artifact, 10.0, ticks_start_ms=start) as link:
        ts = [p["t_ms"] for _, p in zip(range(320), positions(link, 10.0), strict=False)]
    t = np.array(ts, dtype=np.int64)
    wrapped = np.flatnonzero(np.diff(t) < 0)
    assert len(wrapped) == 1, "the fixes did not run across the wrap"
    unwrapped = t + np.where(np.arange(len(t)) > wrapped[0], PERIOD, 0)
    k = wrapped[0] + 1
    before, after = unwrapped[5:k], unwrapped[k : k + 100]
    assert len(before) > 50 and len(after) > 50
    assert _rate(before) == pytest.approx(10.0, rel=0.01)
    assert _rate(after) == pytest.approx(10.0, rel=0.01)


# ------------------------------------------------------------------------------------------ UART


def test_a_model_chunk_frame_fits_the_uart_receive_buffer():
    n = chunk_size(boardprofile.get())
    assert 200 < n < boardprofile.get()["uart_rx_bytes"]
    from magfuse.fw import wirepos, wireposhost

    data = wireposhost.pack_command(wirepos.CMD_MODEL_CHUNK, {"offset": 2**32 - 1, "data": b"\xff" * n})
    frame = wire.encode(wire.COMMAND, 65535, {"cmd": wirepos.CMD_MODEL_CHUNK, "data": data})
    assert len(frame) <= boardprofile.get()["uart_rx_bytes"]


def _stream_upload(link: BoardLink, data: bytes, chunk: int) -> list:
    """An upload without flow control: every MODEL_CHUNK sent at once, back to back, then MODEL_COMMIT;
    returns the ERRORs the board answered (none when every byte arrived)."""
    from binascii import crc32

    from magfuse.fw import wirepos, wireposhost

    def cmd(c, args):
        return {"cmd": c, "data": wireposhost.pack_command(c, args)}

    link.command(cmd(wirepos.CMD_MODEL_BEGIN, {"size": len(data), "crc": crc32(data)}), wire.ACK, 5.0)
    msgs = [
        cmd(wirepos.CMD_MODEL_CHUNK, {"offset": o, "data": data[o : o + chunk]})
        for o in range(0, len(data), chunk)
    ]
    msgs.append(cmd(wirepos.CMD_MODEL_COMMIT, {}))
    # One write of the whole stream: the line is never idle between chunks, however slowly this host runs
    # (chunks sent one by one from a busy host would reach the board spaced out, and it would keep up).
    frames = [wire.encode(wire.COMMAND, (link.seq + i) & 0xFFFF, m) for i, m in enumerate(msgs)]
    link.seq = (link.seq + len(msgs)) & 0xFFFF
    link.port.write(b"".join(frames))
    # HELLO is answered once the node has worked through everything sent before it (the stream's tail
    # may still be on the line): a sync point that does not depend on which frames survived.
    hello = link.send(wire.COMMAND, {"cmd": wire.CMD_HELLO_REQUEST})
    errors = []
    for mtype, _seq, msg in link.messages(30.0):
        if mtype == wire.ERROR:
            errors.append(msg)
        if mtype == wire.ACK and msg["ref_seq"] == hello:
            break
    return errors


def _while_positioning(artifact: bytes, upload) -> dict:
    """Deploy `artifact`, position at the default 2 Hz, then upload it again with `upload(link)` while the
    node positions; what upload returned, and how many fixes came after."""
    with positioning(artifact, 2.0, "lab", (3.0, 2.0)) as link:
        next(positions(link, 10.0))
        got = upload(link)
        after = len([p for _, p in zip(range(3), positions(link, 10.0), strict=False)])
    return {"upload": got, "after": after}


def test_the_demos_model_uploads_on_the_first_try_while_the_node_positions(demo_artifact):
    got = _while_positioning(demo_artifact, lambda link: upload_model(link, demo_artifact))
    stats = got["upload"]
    assert stats["resent"] == 0 and stats["chunk_bytes"] == chunk_size(boardprofile.get())
    assert got["after"] == 3  # the node goes on positioning with the new model


def test_flow_control_is_what_makes_the_upload_work(demo_artifact):
    """The same upload without flow control, every chunk sent at once: the board cannot keep up with the
    line while it handles a chunk or computes a fix, its 256-byte receive buffer overflows, and it
    reports corrupt or out-of-order chunks (and refuses the model at commit)."""
    got = _while_positioning(demo_artifact, lambda link: _stream_upload(link, demo_artifact, 241))
    codes = {e["code"] for e in got["upload"]}
    assert codes & {wire.BAD_FRAME, wire.BAD_ARGUMENT}, got
    assert got["after"] == 3  # the refused upload left the running model in place


def test_a_command_sent_while_the_node_samples_loses_what_overflows_the_uart_buffer():
    """A board reads nothing from its UART while it samples: a frame longer than the 256-byte receive buffer
    sent meanwhile loses its end, so the node never answers it and reports one corrupt frame once the next
    frame's delimiter arrives.

    The simulated board samples for some 200 ms of board time (ten beacons from each anchor at 50 Hz) in
    milliseconds of this host's time, so the world holds the node's radio (WorldServer.paused) from before
    the SAMPLE until the bridge has put the frame on the node's line: the node has acknowledged the SAMPLE
    and waits at its first radio call, inside its sampling, however slowly this host runs. With a larger
    receive buffer the node answers the frame whole, as the next test shows an idle node does."""
    msg = {"cmd": wire.CMD_SET_CONFIG, "json": '{"samples": 10' + " " * 235 + "}"}
    with SimBoard("room", seed=1) as board:
        with BoardLink(board.port) as link:
            link.hello()
            with board.server.paused():
                # The SAMPLE's own ACK (request() awaits the ACK of its seq; the HELLO request's may come
                # after the HELLO the node said at boot, which hello() took).
                link.request({"cmd": wire.CMD_SAMPLE, "n_samples": 10, "timeout_ms": 3000, "point_seq": 1})
                frame = wire.encode(wire.COMMAND, link.seq, msg)
                assert len(frame) > boardprofile.get()["uart_rx_bytes"]
                on_line = board.bridge.to_child() + len(frame)  # every byte before it: answered
                bad = link.send(wire.COMMAND, msg)
                assert board.bridge.wait_to_child(on_line), "the frame never reached the node's line"
            assert any(m[0] == wire.FINGERPRINT for m in link.messages(5.0)), "no FINGERPRINT"
            link.send(wire.COMMAND, {"cmd": wire.CMD_HELLO_REQUEST})
            replies = [(t, m) for t, _s, m in link.messages(2.0) if t in (wire.ACK, wire.ERROR)]
    whole = [m for t, m in replies if t == wire.ACK and m["ref_seq"] == bad]
    assert not whole, f"the node answered the frame whole: {replies}"
    assert [m["code"] for t, m in replies if t == wire.ERROR] == [wire.BAD_FRAME], replies


def test_the_same_command_sent_while_the_node_idles_is_answered():
    with SimBoard("room", seed=1) as board:
        with BoardLink(board.port) as link:
            link.hello()
            link.status()  # answered: the node is past its boot and idles in its main loop
            link.request({"cmd": wire.CMD_SET_CONFIG, "json": '{"samples": 10' + " " * 235 + "}"})
