"""End to end: the real firmware under the unix port, a pty serial line, the collector, the SQLite store."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import collect_cmd

from magfuse.cli import main
from magfuse.collect import collect
from magfuse.fw import wire
from magfuse.plan import grid_plan, write_plan
from magfuse.sim import load_scenario
from magfuse.sim import magnetic as mag
from magfuse.sim.boardsim import SimBoard
from magfuse.sim.serialbridge import PtyBridge
from magfuse.store import Store
from magfuse.storefile import StoreError


@pytest.fixture(scope="module")
def room_survey(tmp_path_factory):
    """A 36-point room survey collected through the firmware, and the world that produced it."""
    tmp = tmp_path_factory.mktemp("room")
    scn = load_scenario("room").without_visit_scatter()  # compared with the world at the commanded poses
    points = grid_plan(scn)[::12][:36]
    write_plan(tmp / "plan.csv", points)
    with SimBoard(scn, seed=4) as board:
        summary = collect(
            board.port,
            tmp / "plan.csv",
            tmp / "s.sqlite",
            "room",
            board.robot_url,
            scenario=scn,
            progress=False,
        )
        world = board.server.world
    with Store.open(tmp / "s.sqlite", create=False) as st:
        table = st.load_survey("room", samples=True)
    return summary, table, world, scn


def test_a_survey_through_the_serial_link_stores_what_the_world_holds(room_survey):
    summary, t, world, scn = room_survey
    assert summary.collected == len(t) == 36 and summary.frames_bad == 0
    times = np.arange(len(t)) * scn.survey.seconds_per_point  # the survey clock: one step per move
    truth = world.mean_rssi(t.xy, None, times)
    # 10 beacons of 1.5 dB noise, rounded to 1 dBm each: the mean sits within about 1.5 dB of the truth.
    err = t.rssi_mean - truth
    assert np.nanmax(np.abs(err)) < 2.0 and abs(np.nanmean(err)) < 0.3
    counts_ut = world.field_sensor(t.xy)  # the robot's iron included: the firmware reports raw counts
    assert np.max(np.abs(t.mag_ut - counts_ut)) < 0.3


def test_every_point_averages_exactly_ten_samples(room_survey):
    _, t, _, _ = room_survey
    assert (t.rssi_n == 10).all()  # the room is small: every anchor heard ten times
    assert (t.mag_n == 10).all()
    np.testing.assert_allclose(np.nanmean(t.rssi_samples, axis=2), t.rssi_mean, atol=0.051)


def test_an_anchor_that_is_not_there_is_reported_missing(tmp_path):
    scn = load_scenario("room")
    write_plan(tmp_path / "plan.csv", grid_plan(scn)[:3])
    cfg = {"anchors": [1, 2, 3, 4, 5, 9]}  # anchor 9 does not exist in the world
    with SimBoard(scn, seed=0, config=cfg) as board:
        collect(
            board.port,
            tmp_path / "plan.csv",
            tmp_path / "s.sqlite",
            "r",
            board.robot_url,
            timeout_ms=800,
            progress=False,
        )
    with Store.open(tmp_path / "s.sqlite", create=False) as st:
        t = st.load_survey("r")
    j = t.anchor_ids.index(9)
    assert (t.rssi_n[:, j] == 0).all() and np.isnan(t.rssi_mean[:, j]).all()
    assert np.isfinite(np.delete(t.rssi_mean, j, axis=1)).all()


@pytest.mark.slow
def test_a_killed_collector_resumes_without_losing_or_repeating_a_point(tmp_path):
    scn = load_scenario("lab")
    points = grid_plan(scn)[:40]
    write_plan(tmp_path / "plan.csv", points)
    db = tmp_path / "s.sqlite"
    with SimBoard(scn, seed=1) as board:
        cmd = collect_cmd(board, tmp_path / "plan.csv", db)
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        deadline = time.monotonic() + 60
        stored = 0
        while time.monotonic() < deadline and stored < 8:
            time.sleep(0.05)
            try:  # the collector may be between creating the file and writing its schema
                with Store.open(db, create=False) as st:
                    stored = len(st.done_seqs(st.surveys()[0].id)) if st.surveys() else 0
            except StoreError:
                pass
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        assert 8 <= stored < 40, "the collector should have been killed mid-survey"
        rerun = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        assert rerun.returncode == 0, rerun.stderr
        assert "already stored" in rerun.stdout
    with Store.open(db, create=False) as st:
        t = st.load_survey("plan")
    assert sorted(t.seq.tolist()) == list(range(40))
    assert np.isfinite(t.mag_ut).all()


def test_a_port_that_does_not_exist_is_one_sentence_and_the_store_untouched(tmp_path, capsys):
    write_plan(tmp_path / "plan.csv", grid_plan(load_scenario("room"))[:3])
    rc = main(
        [
            "collect",
            "--port",
            str(tmp_path / "ttyNONE"),
            "--plan",
            str(tmp_path / "plan.csv"),
            "--db",
            str(tmp_path / "s.sqlite"),
            "--no-progress",
        ]
    )
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("magfuse: error: cannot open serial port") and "\n" not in err
    assert not (tmp_path / "s.sqlite").exists()


def test_a_board_that_never_says_hello(tmp_path, capsys, monkeypatch):
    from functools import partialmethod

    from magfuse.link import BoardLink

    monkeypatch.setattr(BoardLink, "hello", partialmethod(BoardLink.hello, 1.0))  # not the user's 5 s
    write_plan(tmp_path / "plan.csv", grid_plan(load_scenario("room"))[:3])
    silent = [sys.executable, "-c", "import sys; sys.stdin.buffer.read()"]
    with PtyBridge(silent) as b:
        rc = main(
            [
                "collect",
                "--port",
                b.port,
                "--plan",
                str(tmp_path / "plan.csv"),
                "--db",
                str(tmp_path / "s.sqlite"),
                "--no-progress",
            ]
        )
    assert rc == 2
    assert "no board said HELLO" in capsys.readouterr().err
    assert not (tmp_path / "s.sqlite").exists()


def test_a_board_of_another_protocol_version_is_refused(tmp_path, capsys):
    write_plan(tmp_path / "plan.csv", grid_plan(load_scenario("room"))[:3])
    hello = wire.pack(
        wire.HELLO, {"fw_version": "future", "role": "mobile", "board_id": 7, "mac": b"\x02" * 6}
    )
    frame = wire.frame_bytes(wire.HELLO, 0, hello, version=wire.VERSION + 1)
    # The fake board answers once the host has written (opening the port flushes what came before, as on
    # a real line), then stays silent.
    script = (
        "import sys, time\nsys.stdin.buffer.read(1)\n"
        f"sys.stdout.buffer.write({frame!r}); sys.stdout.flush(); time.sleep(10)"
    )
    with PtyBridge([sys.executable, "-c", script]) as b:
        rc = main(
            [
                "collect",
                "--port",
                b.port,
                "--plan",
                str(tmp_path / "plan.csv"),
                "--db",
                str(tmp_path / "s.sqlite"),
                "--no-progress",
            ]
        )
    assert rc == 2
    err = capsys.readouterr().err
    assert "version" in err and str(wire.VERSION + 1) in err
    assert not (tmp_path / "s.sqlite").exists()


def test_a_plan_with_bad_rows_is_refused_before_anything_is_opened(tmp_path, capsys):
    (tmp_path / "plan.csv").write_text("seq,kind,x,y\n0,grid,0.2,0.2\n1,grid,zero,0.4\n")
    rc = main(
        [
            "collect",
            "--port",
            "/dev/null-port",
            "--plan",
            str(tmp_path / "plan.csv"),
            "--db",
            str(tmp_path / "s.sqlite"),
            "--no-progress",
        ]
    )
    assert rc == 2
    assert "line 3" in capsys.readouterr().err
    assert not (tmp_path / "s.sqlite").exists()


def test_a_robot_reporting_its_own_pose_is_stored_where_it_says(tmp_path):
    scn = load_scenario("room")
    points = grid_plan(scn)[:4]
    write_plan(tmp_path / "plan.csv", points)
    reported = [(p.x + 0.013, p.y - 0.021) for p in points]  # the robot's own localisation, not the plan
    (tmp_path / "poses.txt").write_text("".join(f"{x:.3f},{y:.3f}\n" for x, y in reported))
    with SimBoard(scn, seed=2) as board:
        collect(
            board.port,
            tmp_path / "plan.csv",
            tmp_path / "s.sqlite",
            "r",
            f"pose:{tmp_path / 'poses.txt'}",
            progress=False,
        )
    with Store.open(tmp_path / "s.sqlite", create=False) as st:
        t = st.load_survey("r")
    np.testing.assert_allclose(t.xy, np.round(reported, 3))


def test_a_pose_stream_that_ends_early_is_one_sentence(tmp_path, capsys):
    scn = load_scenario("room")
    write_plan(tmp_path / "plan.csv", grid_plan(scn)[:3])
    (tmp_path / "poses.txt").write_text("0.2,0.2\n")
    with SimBoard(scn, seed=2) as board:
        rc = main(
            [
                "collect",
                "--port",
                board.port,
                "--plan",
                str(tmp_path / "plan.csv"),
                "--db",
                str(tmp_path / "s.sqlite"),
                "--robot",
                f"pose:{tmp_path / 'poses.txt'}",
                "--no-progress",
            ]
        )
    assert rc == 2
    assert "ended after 1 poses" in capsys.readouterr().err


def test_a_rerun_with_nothing_left_says_so_instead_of_printing_nan():
    from magfuse.collect import Summary

    assert Summary(skipped=40).line() == "nothing to collect: all 40 points of the plan are already stored"
    assert "nan" not in Summary(collected=1, heard=5, anchor_slots=5, board_ms=[1300], wall_s=0.1).line()


def test_a_calibrated_node_is_told_each_points_heading_and_stores_the_plans_frame(tmp_path, capsys):
    from dataclasses import replace

    from magfuse.link import BoardLink

    scn = load_scenario("lab").without_visit_scatter()
    headings = [0.0, 90.0, 200.0, 300.0, None]  # the last point gives none: the node must not keep 300
    points = [replace(p, heading_deg=h) for p, h in zip(grid_plan(scn)[::50][:5], headings, strict=True)]
    write_plan(tmp_path / "plan.csv", points)
    with SimBoard(scn, seed=3) as board:
        with BoardLink(board.port) as link:  # the scenario's own iron: the corrected field is the true one
            link.hello()
            link.set_calibration(np.linalg.inv(np.array(scn.robot.soft_iron)), scn.robot.hard_iron_ut)
        collect(
            board.port, tmp_path / "plan.csv", tmp_path / "s.sqlite", "h", board.robot_url, progress=False
        )
        world = board.server.world
    assert "note:" not in capsys.readouterr().err
    with Store.open(tmp_path / "s.sqlite", create=False) as st:
        t = st.load_survey("h")
    assert t.mag_calibrated.all() and list(t.mag_world_frame) == [True] * 4 + [False]
    truth = world.field_world(t.xy[:4])  # the plan's frame, whatever way the robot faced
    assert np.abs(t.mag_ut[:4] - truth).max() < 0.5
    # the robot still faces 300 degrees there, and the field stays in its frame
    body = mag.to_body(world.field_world(t.xy[4:]), np.radians(300.0))[0]
    assert (
        np.abs(t.mag_ut[4] - body).max() < 0.5
        and np.abs(t.mag_ut[4] - world.field_world(t.xy[4:])[0]).max() > 5
    )


def test_an_uncalibrated_node_keeps_the_sensor_frame_and_says_so_once(tmp_path, capsys):
    from dataclasses import replace

    scn = load_scenario("room")
    points = [replace(p, heading_deg=45.0 * i) for i, p in enumerate(grid_plan(scn)[:3])]
    write_plan(tmp_path / "plan.csv", points)
    with SimBoard(scn, seed=3) as board:
        s = collect(
            board.port, tmp_path / "plan.csv", tmp_path / "s.sqlite", "u", board.robot_url, progress=False
        )
    assert s.collected == 3
    assert capsys.readouterr().err.count("note: the node has no magnetometer calibration") == 1
    with Store.open(tmp_path / "s.sqlite", create=False) as st:
        t = st.load_survey("u")
    assert not t.mag_world_frame.any() and not t.mag_calibrated.any()
    np.testing.assert_allclose(t.heading_deg, [0.0, 45.0, 90.0])
