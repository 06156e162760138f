"""A node that never stops (issue #15): bad commands answered BAD_ARGUMENT while it keeps positioning,
hardware faults injected by the simulated hardware layer (firmware/hal/simfaults.py) survived and reported
in STATUS, a reset and a watchdog reset that come back, a stored model that cannot load.

Every board here is the real firmware on the simulated board's default port (the 32-bit one at the
ESP32_GENERIC heap where present). Seeds: the world 1, the fault plans' own seeds as written.
"""

from __future__ import annotations

import json
import time

import pytest

from magfuse.cli import main
from magfuse.export import FloatMLP, int8_artifact
from magfuse.features import MinMax
from magfuse.fw import wire, wirepos, wireposhost
from magfuse.learn.dataset import Dataset
from magfuse.learn.lm import LMMLP
from magfuse.link import BoardLink, BoardRefused, NoAnswer
from magfuse.plan import grid_plan, write_plan
from magfuse.positioning import position_mode, positions, upload_model
from magfuse.robot import RobotClient
from magfuse.sim import World, load_scenario
from magfuse.sim.boardsim import SimBoard
from magfuse.store import Store

# SET_CONFIG payloads a node must refuse: the thirteen first, then more of the same kinds.
BAD_CONFIGS = [
    "5",
    "null",
    '{"anchors":5}',
    '{"anchors":[1,1,2,3,4]}',
    '{"anchors":[300]}',
    json.dumps({"anchors": list(range(1, 18))}),
    '{"anchors":"12345"}',
    '{"samples":"x"}',
    '{"samples":-1}',
    '{"anchor_timeout_ms":"x"}',
    "[300]",
    '"12345"',
    '{"colour":"red"}',
    '{"samples":0}',
    '{"samples":65}',
    '{"samples":2.5}',
    '{"samples":true}',
    '{"anchor_timeout_ms":-5}',
    '{"anchor_timeout_ms":1e9}',
    '{"anchors":[]}',
    '{"anchors":[1.5,2,3,4,5]}',
    '{"anchors":[1,2,3,4,null]}',
    "not json at all",
    "",
]


@pytest.fixture(scope="module")
def model():
    """A small RSSI-only int8 model of the room (8 hidden neurons), trained on the simulated grid."""
    d = Dataset.from_sim(World(load_scenario("room"), seed=0).paper_survey())
    x = d.features("rssi")
    sc = MinMax.fit(x)
    m = LMMLP(8, seed=0).fit(sc.transform(x), d.xy)
    return int8_artifact(FloatMLP.from_model(m, sc, "rssi", [1, 2, 3, 4, 5], cov=[0.25, 0.0, 0.2]))


def take(link, n, timeout_s=10.0):
    got = [p for _, p in zip(range(n), positions(link, timeout_s), strict=False)]
    assert len(got) == n, f"{len(got)} positions of {n}"
    return got


def wait_for(link, pred, timeout_s):
    """The first message (type, msg) for which pred holds, within timeout_s; None if none came."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        for mtype, _seq, msg in link.messages(0.5):
            if pred(mtype, msg):
                return mtype, msg
    return None


def test_bad_arguments_are_refused_while_the_node_keeps_positioning(model):
    with SimBoard("room", seed=1) as sim:
        RobotClient(sim.robot_url).move(2.0, 1.8)
        with BoardLink(sim.port) as link:
            link.hello()
            upload_model(link, model)
            position_mode(link, 5.0)
            first = take(link, 2)
            for text in BAD_CONFIGS:
                with pytest.raises(BoardRefused) as e:
                    link.request({"cmd": wire.CMD_SET_CONFIG, "json": text})
                assert e.value.code == wire.BAD_ARGUMENT, (text, str(e.value))
                assert "\n" not in str(e.value) and "SET_CONFIG" in str(e.value), text
            # Anchors the model does not take: refused by the model, the configuration unchanged.
            with pytest.raises(BoardRefused) as e:
                link.request({"cmd": wire.CMD_SET_CONFIG, "json": '{"anchors":[1,2,3,4]}'})
            assert e.value.code == wire.MODEL_MISMATCH
            # Other commands' ranges (docs/protocol.md, the table of fields).
            for msg in (
                {"cmd": wire.CMD_MAG_STREAM, "n": 3, "interval_ms": 5000},
                {
                    "cmd": wirepos.CMD_POSITION_MODE,
                    "data": wireposhost.pack_command(
                        wirepos.CMD_POSITION_MODE, {"rate_dhz": 600, "text": True}
                    ),
                },
                {"cmd": wirepos.CMD_MODEL_BEGIN, "data": b"\x01"},
            ):
                with pytest.raises(BoardRefused) as e:
                    link.request(msg)
                assert e.value.code == wire.BAD_ARGUMENT, msg
            later = take(link, 3)
            assert later[0]["seq"] > first[-1]["seq"]  # the same positioning run, never restarted
            status = link.status()
            assert status["counters"]["bad_arguments"] == len(BAD_CONFIGS) + 3
            assert status["counters"]["positioning"] == 1 and status["counters"]["boots"] == 1
            link.request({"cmd": wire.CMD_SET_CONFIG, "json": '{"samples": 8, "anchor_timeout_ms": 2000}'})
            take(link, 2)
            position_mode(link, 0)


def test_a_survey_completes_through_i2c_errors_and_a_magnetometer_outage(tmp_path):
    """1 % of I2C transfers fail (bursts of 2) and the magnetometer does not answer for 5 s of the survey:
    `magfuse collect` completes every point, and the node reports what it met."""
    scn = load_scenario("room")
    points = grid_plan(scn)[::20][:14]
    write_plan(tmp_path / "plan.csv", points)
    faults = {"seed": 5, "i2c_error_rate": 0.01, "i2c_burst": 2, "mag_outages": [[4000, 5000]]}
    with SimBoard(scn, seed=1, faults=faults) as sim:
        argv = ["collect", "--port", sim.port, "--plan", str(tmp_path / "plan.csv")]
        argv += ["--db", str(tmp_path / "s.sqlite"), "--robot", sim.robot_url, "--no-progress"]
        assert main(argv) == 0
        with BoardLink(sim.port) as link:
            c = link.status()["counters"]
        injected = dict(sim.server.faults)
    with Store.open(tmp_path / "s.sqlite", create=False) as st:
        t = st.load_survey("plan")
    assert len(t) == len(points)
    assert injected.get("mag_outage", 0) > 0 and injected.get("i2c_error", 0) > 0
    assert c["mag_outages"] >= 1 and c["i2c_errors"] >= injected["i2c_error"]
    assert c["boots"] == 1 and c["restarts"] == 0  # nothing escaped to main.py


@pytest.mark.slow
def test_positioning_runs_through_i2c_errors_and_an_outage_and_reports_them(model):
    faults = {"seed": 7, "i2c_error_rate": 0.01, "mag_outages": [[9000, 5000]]}
    with SimBoard("room", seed=1, faults=faults) as sim:
        RobotClient(sim.robot_url).move(2.0, 1.8)
        with BoardLink(sim.port) as link:
            link.hello()
            upload_model(link, model)
            position_mode(link, 10.0)
            # Until the node says the magnetometer is back, and then some: positions all along (the model
            # is RSSI-only, so the outage costs none).
            got = []
            end = time.monotonic() + 120
            while time.monotonic() < end and not any("answers again" in s for s in link.logs):
                got += take(link, 5)
            got += take(link, 5)
            status = link.status()
        injected = dict(sim.server.faults)
    assert any("not answering" in s for s in link.logs) and any("answers again" in s for s in link.logs)
    seqs = [p["seq"] for p in got]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
    c = status["counters"]
    assert c["mag_outages"] == 1 and c["i2c_errors"] >= injected["i2c_error"] + 1
    assert c["positioning"] == 1 and c["boots"] == 1


def test_a_reset_mid_positioning_comes_back_positioning(model):
    with SimBoard("room", seed=1, faults={"resets_at_ms": [20000]}) as sim:
        RobotClient(sim.robot_url).move(2.0, 1.8)
        with BoardLink(sim.port) as link:
            link.hello()
            upload_model(link, model)
            position_mode(link, 10.0)
            before = take(link, 3)
            # The reset: the node says HELLO again by itself (board time reaches 20 s).
            assert wait_for(link, lambda t, m: t == wire.HELLO, 60) is not None
            after = take(link, 5, timeout_s=15)  # no command sent: positioning resumed from position.json
            status = link.status()
            lines = list(sim.server.robot_uart_lines)
        assert sim.server.faults.get("reset") == 1
    assert after[0]["seq"] < before[-1]["seq"]  # a new run: the count starts again at boot
    assert any("positioning resumed" in s for s in link.logs)
    assert status["counters"]["boots"] == 2 and status["counters"]["positioning"] == 1
    assert sum(1 for s in lines if s.startswith("$MFPOS")) >= len(before) + len(after)


def test_a_hung_transfer_is_ended_by_the_watchdog(tmp_path):
    """An I2C transfer that never returns (board time 3 s): only the watchdog ends it; the node boots again."""
    with SimBoard("room", seed=1, faults={"i2c_hangs_at_ms": [3000]}) as sim:
        robot = RobotClient(sim.robot_url)
        with BoardLink(sim.port) as link:
            link.hello()
            for point in range(20):
                robot.move(1.0 + 0.1 * point, 1.5)  # a second of board time per move
                try:
                    link.sample(point, timeout_ms=1000)
                except NoAnswer:
                    break  # the SAMPLE that hung
            time.sleep(2)  # the new boot (its HELLO went by while the SAMPLE was awaited)
            c = link.status()["counters"]
            assert link.sample(99)["mag"]["n"] == 10  # and it works
    assert sim.server.faults == {"i2c_hang": 1}
    assert c["resets_watchdog"] == 1 and c["boots"] == 2


def test_a_stored_model_that_cannot_load_leaves_the_node_up_saying_why(tmp_path):
    (tmp_path / "model.mfq").write_bytes(b"MFQ\x01" + bytes(60))
    settings = {"rate_dhz": 20, "text": True, "fingerprints": False, "filter": False}
    (tmp_path / "position.json").write_text(json.dumps(settings))
    with SimBoard("room", seed=1, workdir=tmp_path) as sim:
        with BoardLink(sim.port) as link:
            link.hello()  # perhaps the boot's HELLO, whose LOGs opening the port may have cut
            link.hello()  # a HELLO asked for: its LOGs follow it
            status = link.status()
            fp = link.sample(1)
    assert any("stored model not used: not a magfuse model artifact" in s for s in link.logs), link.logs
    c = status["counters"]
    assert c["model_load_failures"] == 1 and c["model_loaded"] == 0 and c["positioning"] == 0
    assert "stored model not used" in status["note"]
    assert [a["n"] for a in fp["anchors"]] == [10] * 5


def test_radio_errors_are_counted_and_the_node_and_the_anchor_go_on(tmp_path):
    with SimBoard("room", seed=1, faults={"seed": 2, "espnow_recv_error_rate": 0.05}) as sim:
        with BoardLink(sim.port) as link:
            link.hello()
            fps = [link.sample(i) for i in range(3)]
            c = link.status()["counters"]
        injected = sim.server.faults["espnow_recv"]
    assert all([a["n"] for a in fp["anchors"]] == [10] * 5 for fp in fps)
    assert c["radio_errors"] == injected > 0
    with SimBoard("room", seed=1, role="anchor", faults={"seed": 3, "espnow_send_error_rate": 0.2}) as sim:
        with BoardLink(sim.port) as link:
            logs = wait_for(link, lambda t, m: t == wire.LOG and "ESP_ERR_ESPNOW_NO_MEM" in m["text"], 20)
            sent = sim.server.beacons_sent
            time.sleep(1.0)
            assert sim.server.beacons_sent > sent  # still beaconing
    assert logs is not None and logs[1]["level"] == wire.LOG_ERROR


def _load(name, path):
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_sensor_whose_rdy_never_clears_still_gives_distinct_readings(run_micropython):
    from conftest import ROOT

    from magfuse.fw import hmc5883l

    rdy = _load("hmc_rdy_check", ROOT / "tests" / "mpy" / "hmc_rdy_check.py")
    model = _load("hmc5883l_model", ROOT / "firmware" / "hal" / "hmc5883l_model.py")
    rdy.check(hmc5883l, model)
    rdy.check(hmc5883l, model, sticky=False)
    # Without the gate (a driver that trusts RDY alone), the sticky chip gives one measurement many times.
    orig = hmc5883l.HMC5883L._period_passed
    try:
        hmc5883l.HMC5883L._period_passed = lambda self: True
        with pytest.raises(AssertionError):
            rdy.check(hmc5883l, model)
    finally:
        hmc5883l.HMC5883L._period_passed = orig
    proc = run_micropython(
        ROOT / "tests" / "mpy" / "hmc_rdy_check.py", extra_path=(ROOT / "firmware" / "hal",)
    )
    assert proc.returncode == 0 and proc.stdout.decode().strip() == "ok", proc.stdout + proc.stderr
