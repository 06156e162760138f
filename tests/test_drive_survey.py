"""A survey while driving (issue 17, part 1): the node's STREAM mode through the real firmware under the unix
ports, the clock offset across the ticks wrap, samples paired with poses, the store's drive tables, their
migration from schema 1, resume, and a collector killed with SIGKILL.

Seeds: world seed 3 (lab) and 5 (room); the clock test's delays are drawn with numpy seed 17.
"""

from __future__ import annotations

import os
import signal
import sqlite3
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import require_micropython32
from store_helpers import make_record

from magfuse.cli import main
from magfuse.clocksync import ClockOffset, TickUnwrapper
from magfuse.drivecollect import collect_drive, lawnmower_drive, pose_at
from magfuse.fw import wire, wirestream
from magfuse.plan import load_drive_plan, write_drive_plan
from magfuse.sim import load_scenario
from magfuse.sim.boardsim import SimBoard
from magfuse.store import Store
from magfuse.storefile import _SCHEMA, APPLICATION_ID, StoreError

PERIOD = 1 << 30

# ------------------------------------------------------------------------------------------ the codec


def test_a_stream_batch_round_trips_and_its_limits_are_refused():
    msg = {
        "batch": 3,
        "t0_ms": PERIOD - 2,
        "missed": 1,
        "gain": 1,
        "rssi": [(0, 1, -40), (-5, 2, -91), (wirestream.DT_LIMIT, 255, -128)],
        "mag": [(7, 215, -38, -431), (-wirestream.DT_LIMIT, -4096, 2047, -2048)],
    }
    p = wirestream.pack_stream(msg)
    assert len(p) == wirestream.HEAD_SIZE + 3 * 4 + 2 * 8
    back = wirestream.unpack_stream(p)
    assert back == {**msg, "rssi": [tuple(r) for r in msg["rssi"]], "mag": [tuple(m) for m in msg["mag"]]}
    # the frame carries the bytes as they are, like POSITION
    t, seq, payload = wire.decode(wire.encode(wire.STREAM, 9, p)[:-1])
    assert (t, seq, payload) == (wire.STREAM, 9, p)
    for bad in (p[:-1], p + b"\x00", p[:10]):
        with pytest.raises(ValueError):
            wirestream.unpack_stream(bad)
    with pytest.raises(ValueError):
        wirestream.pack_stream({**msg, "t0_ms": PERIOD})
    with pytest.raises(ValueError):
        wirestream.pack_stream({**msg, "rssi": [(wirestream.DT_LIMIT + 1, 1, -40)]})
    with pytest.raises(ValueError):
        wirestream.pack_stream({**msg, "rssi": [(0, 1, -40)] * (wirestream.MAX_RSSI + 1)})
    assert wirestream.unpack_command(wirestream.pack_command({"period_ms": 0})) == {"period_ms": 0}
    for period in (1, wirestream.PERIOD_MIN_MS - 1, wirestream.PERIOD_MAX_MS + 1):
        with pytest.raises(ValueError, match="period_ms"):
            wirestream.unpack_command(wirestream.pack_command({"period_ms": period}))
    with pytest.raises(ValueError):
        wirestream.unpack_command(b"\x01")
    # the board's packer and the host's agree on the largest batch, which fits the protocol
    assert wirestream.MAX_SIZE <= wire.MAX_PAYLOAD


_BATCH_SCRIPT = """
import wirestream
b = wirestream.Batch()
for k in range(2):
    b.start(5 + k, 1073741822, 3, 1)
    for i in range(wirestream.MAX_RSSI):
        b.add_rssi(i - 60, 1 + i % 5, -30 - i % 90)
    for i in range(wirestream.MAX_MAG):
        b.add_mag(2 * i - 40, (i * 101 - 2000, -4096 + i, 2047 - i))
    print(b.full(), b.add_rssi(0, 1, -40), b.add_mag(0, (1, 2, 3)))
    print(bytes(b.payload(7)).hex())
"""


def _expected_batches():
    out = []
    for k in range(2):
        rssi = [(i - 60, 1 + i % 5, -30 - i % 90) for i in range(wirestream.MAX_RSSI)]
        mag = [(2 * i - 40, i * 101 - 2000, -4096 + i, 2047 - i) for i in range(wirestream.MAX_MAG)]
        p = wirestream.pack_stream(
            {"batch": 5 + k, "t0_ms": PERIOD - 2, "missed": 7, "gain": 1, "rssi": rssi, "mag": mag}
        )
        out += ["True False False", p.hex()]
    return out


def test_the_boards_batches_are_the_hosts_bytes_on_both_unix_ports(run_micropython, run_micropython32):
    want = _expected_batches()
    for run in (run_micropython, run_micropython32):
        proc = run(_BATCH_SCRIPT)
        assert proc.returncode == 0, proc.stderr
        out = proc.stdout.decode() if isinstance(proc.stdout, bytes) else proc.stdout
        assert out.split() == " ".join(want).split()


# ------------------------------------------------------------------------------------------ the clock


def test_the_clock_offset_is_found_across_the_ticks_wrap():
    rng = np.random.default_rng(17)
    true_offset = 1_765_000_123.456  # host time (Unix s) minus board time counted from the first tick
    start = PERIOD - 4000  # the board's clock wraps 4 s into the stream
    board_ms = np.arange(0, 120_000, 200)  # a batch every 200 ms for two minutes
    ticks = (start + board_ms) % PERIOD
    assert ticks.min() < 1000 and ticks.max() > PERIOD - 5000  # the wrap is in the stream
    delay = 0.002 + rng.exponential(0.015, len(board_ms))  # each batch arrives 2 ms or more after
    est = ClockOffset()
    for k, ms, d in zip(ticks, board_ms, delay, strict=True):
        est.observe(true_offset + ms / 1000.0 + d, int(k))
    # the estimate is the offset plus the smallest delay; float64 resolves 0.24 us at 1.8e9 s
    assert est.offset_s - true_offset == pytest.approx(delay.min(), abs=1e-6)
    assert 0.002 <= est.offset_s - true_offset < 0.0021
    assert est.spread_s == pytest.approx(np.median(delay) - delay.min(), abs=1e-6)
    # a tick after the wrap is put on the host's clock with that offset
    late = int((start + 100_000) % PERIOD)
    assert late < start
    assert est.host_time(late) == pytest.approx(true_offset + 100.0 + delay.min(), abs=1e-6)


def test_ticks_unwrap_forwards_and_backwards_across_the_wrap():
    u = TickUnwrapper()
    assert [u(t) for t in (PERIOD - 10, PERIOD - 1, 5, 2, PERIOD - 3, 40)] == [0, 9, 15, 12, 7, 50]


def test_the_pose_between_two_poses_is_interpolated_with_the_heading_unwrapped():
    table = np.array([[10.0, 0.0, 0.0, 350.0], [11.0, 1.0, 2.0, 10.0], [12.0, 1.0, 4.0, 10.0]])
    p = pose_at(table, np.array([10.5, 11.5, 9.0, 13.0]))
    assert p[0] == pytest.approx([0.5, 1.0, 0.0])  # 350 -> 10 goes through 0, not through 180
    assert p[1] == pytest.approx([1.0, 3.0, 10.0])
    assert p[2] == pytest.approx([0.0, 0.0, 350.0]) and p[3] == pytest.approx([1.0, 4.0, 10.0])


# ------------------------------------------------------------------------------------ the store file


def _v1_store(path):
    """A schema-1 store as magfuse wrote it before drives: schema 1's tables, user_version 1."""
    c = sqlite3.connect(path)
    for stmt in _SCHEMA:
        c.execute(stmt)
    c.execute(
        "INSERT INTO meta VALUES ('created_by', 'magfuse 0.1.0'), ('created_utc', '2026-01-01T00:00:00.000Z')"
    )
    c.execute(f"PRAGMA application_id = {APPLICATION_ID}")
    c.execute("PRAGMA user_version = 1")
    c.commit()
    c.close()


def test_a_version_1_store_stays_readable_and_its_first_drive_migrates_it(tmp_path):
    db = tmp_path / "old.sqlite"
    _v1_store(db)
    with Store.open(db) as st:  # a v1 store takes points as before, and is not migrated by them
        sid = st.create_or_resume_survey("grid", "0" * 64, [1, 2, 3, 4])
        st.add_point(sid, make_record(0))
        st.add_point(sid, make_record(1))
        before = st.load_survey("grid", samples=True)
        assert st.drive_segments("grid") == []
    assert sqlite3.connect(db).execute("PRAGMA user_version").fetchone()[0] == 1
    with Store.open(db) as st:
        did = st.create_or_resume_survey("drive", "1" * 64, [1, 2])
        seg = st.begin_drive_segment(did, 0.0, "site", 1)
        st.add_drive_batch(
            did,
            seg,
            [(100, 5.0, 1, -60, 1.0, 2.0, 90.0)],
            [(101, 5.001, 10, -20, -400, 1.0, 2.0, 90.0)],
            {
                "path_t_s": 1.0,
                "distance_m": 0.5,
                "clock_offset_s": 4.9,
                "clock_spread_s": 0.01,
                "batches": 1,
                "batches_lost": 0,
                "beacons_missed": 0,
            },
        )
        after = st.load_survey("grid", samples=True)
        d = st.load_drive("drive")
    raw = sqlite3.connect(db)
    assert raw.execute("PRAGMA user_version").fetchone()[0] == 3  # to the newest: the scan tables too
    assert {"migrated_1_to_2_utc", "migrated_2_to_3_utc"} <= set(
        dict(raw.execute("SELECT key, value FROM meta"))
    )
    raw.close()
    for name in ("xy", "rssi_mean", "rssi_samples", "mag_ut", "mag_counts", "seq"):
        np.testing.assert_array_equal(getattr(before, name), getattr(after, name))
    assert (d.n_rssi, d.n_mag, d.rssi_dbm.tolist(), d.rssi_xy.tolist()) == (1, 1, [-60], [[1.0, 2.0]])
    assert d.mag_ut[0] == pytest.approx(np.array([10, -20, -400]) / 1090 * 100)  # gain 1: 1090 LSB/G


def test_a_batch_that_fails_leaves_nothing_of_itself(tmp_path):
    db = tmp_path / "s.sqlite"
    with Store.open(db) as st:
        sid = st.create_or_resume_survey("drive", "1" * 64, [1])
        seg = st.begin_drive_segment(sid, 0.0, "site", 1)
        good = {
            "path_t_s": 1.0,
            "distance_m": 0.5,
            "clock_offset_s": 0.0,
            "clock_spread_s": 0.0,
            "batches": 1,
            "batches_lost": 0,
            "beacons_missed": 0,
        }
        with pytest.raises(sqlite3.IntegrityError):  # the second row breaks a CHECK: all rolled back
            st.add_drive_batch(sid, seg, [(1, 0.1, 1, -60, 0, 0, 0), (2, 0.2, 1, 300, 0, 0, 0)], [], good)
        assert st.drive_segments("drive")[0].n_rssi == 0
        assert st.drive_segments("drive")[0].batches == 0


# ------------------------------------------------------------------------ through the real firmware


def _drops_while_streaming(world, run):
    """run() with the world's ESP-NOW ring watched: (its result, the ring's drops for want of room after the
    node's last drain (STREAM's start) as (world time ms, beacons dropped)). An idle node's ring fills and
    drops: before STREAM, and after STREAM 0."""
    events = []
    fill, drain = world._fill, world.drain

    def watched_fill(upto_ms):
        before = world.rx_dropped
        fill(upto_ms)
        if world.rx_dropped != before:
            events.append((upto_ms, world.rx_dropped - before))

    def watched_drain(now_ms):
        events.append("drain")
        return drain(now_ms)

    world._fill, world.drain = watched_fill, watched_drain
    try:
        result = run()
    finally:
        world._fill, world.drain = fill, drain
    last = max(i for i, e in enumerate(events) if e == "drain")
    return result, events[last + 1 :]


def _drive(board, folder, scn, seconds):
    """collect_drive of folder/drive.csv into folder/s.sqlite for `seconds` of robot time."""
    return collect_drive(
        board.port,
        folder / "drive.csv",
        folder / "s.sqlite",
        robot=board.robot_url,
        scenario=scn,
        progress=False,
        max_robot_s=seconds,
    )


def _drive_on(interpreter, tmp_path, seed=3):
    scn = load_scenario("lab")
    plan = lawnmower_drive(scn, 1.0, 1.0)
    write_drive_plan(tmp_path / "drive.csv", plan)
    db = tmp_path / "s.sqlite"
    with SimBoard(scn, seed=seed, interpreter=interpreter) as board:

        def run():
            return _drive(board, tmp_path, scn, 6.0)

        summary, drops = _drops_while_streaming(board.server, run)
        with Store.open(db, create=False) as st:
            ticks = st._conn.execute("SELECT tick, t_s FROM drive_rssi").fetchall()
            drive = st.load_drive("drive")
            segs = st.drive_segments("drive")
        truth = [(tick, board.ticks_at(round(t * 1000))) for tick, t in ticks]
    # the simulated robot's poses are on the world's clock: a stored t_s is world time, s
    span = (1000 * min(t for _, t in ticks), 1000 * max(t for _, t in ticks))
    return scn, plan, summary, drops, drive, segs, truth, span


# the 64-bit pip port runs the firmware about 2.5 times slower than the 32-bit one (18 s here against 7.5 s):
# slow; the resume test below streams through it in the quick tier
@pytest.mark.parametrize("port", [pytest.param("64", marks=pytest.mark.slow), "32"])
def test_a_streaming_survey_through_the_firmware_loses_no_sample(port, tmp_path):
    if port == "32":
        require_micropython32()
    scn, plan, s, drops, drive, segs, truth, (lo, hi) = _drive_on(port, tmp_path)
    t0, t1 = drive.rssi_t_s.min(), drive.rssi_t_s.max()
    first = segs[0]
    # the stream: batches in order, none lost, no corrupt frame, and no beacon dropped by a full ring while
    # the node streamed (the ring of an idle node fills and drops before STREAM and after STREAM 0)
    assert s.batches >= 25 and s.batches_lost == 0 and s.frames_bad == 0
    assert sum(n for t, n in drops if t <= hi) == 0, drops
    # every sample stored, with a pose on the plan: about 50 Hz of each of the lab's anchors, and 75 Hz
    # magnetometer readings less what the loop's own work costs the board
    secs = t1 - t0
    assert s.rssi == drive.n_rssi and s.mag == drive.n_mag
    assert drive.n_rssi / secs > 0.6 * 50 * len(scn.anchors)
    assert drive.n_mag / secs > 40
    assert set(np.unique(drive.rssi_anchor)) <= set(scn.anchor_ids)
    inside = (drive.rssi_xy >= 0).all(axis=1) & (drive.rssi_xy[:, 0] <= scn.width_m)
    assert inside.all()
    # the clock: each sample's time, put on the world's clock by the estimated offset, is the tick it was
    assert all(abs(wrap_diff(k, want)) <= 25 for k, want in truth)
    assert first.clock_offset_s is not None and first.clock_spread_s is not None
    # a partial drive: the plan time reached and the distance along the plan
    assert 3.0 < first.path_t_s < 8.0
    assert first.distance_m == pytest.approx(float(np.interp(first.path_t_s, plan.t_s, plan.distance_m())))
    assert not drive.mag_calibrated.any() and np.isfinite(drive.mag_ut).all()
    # the stored drive is the mapping's drive form: it bins into cells (docs/mapping.md)
    from magfuse.mapping.binning import bin_samples

    cells = bin_samples(drive, 0.4)
    assert len(cells.ij) >= 5 and np.isfinite(cells.mag_ut).all() and (cells.rssi_n.sum(axis=1) > 0).all()


def wrap_diff(a, b):
    half = PERIOD >> 1
    return ((a - b + half) % PERIOD) - half


def test_a_resumed_drive_goes_on_where_the_last_batch_reached(tmp_path):
    scn = load_scenario("room")
    write_drive_plan(tmp_path / "drive.csv", lawnmower_drive(scn, 1.0, 1.0))
    db = tmp_path / "s.sqlite"
    with SimBoard(scn, seed=5, interpreter="64") as board:
        runs = [_drive(board, tmp_path, scn, 3.0) for _ in range(2)]
    with Store.open(db, create=False) as st:
        segs = st.drive_segments("drive")
        drive = st.load_drive("drive")
    assert [g.segment for g in segs] == [0, 1]
    assert segs[1].path_t0_s == segs[0].path_t_s > 1.0
    assert runs[1].resumed_at_s == segs[0].path_t_s and runs[1].line().count("resumed at") == 1
    assert segs[1].path_t_s > segs[1].path_t0_s + 1.0
    assert drive.n_rssi == segs[0].n_rssi + segs[1].n_rssi == runs[0].rssi + runs[1].rssi
    # the second run starts where the first one's robot was
    r0 = drive.rssi_t_s[: segs[0].n_rssi]
    last0 = drive.rssi_xy[: segs[0].n_rssi][np.argmax(r0)]
    first1 = drive.rssi_xy[segs[0].n_rssi :][0]
    assert np.hypot(*(last0 - first1)) < 0.5


def test_collect_takes_one_of_plan_and_drive_and_a_robot_that_reports_poses(tmp_path, capsys):
    base = ["collect", "--port", "/dev/null", "--db", str(tmp_path / "s.sqlite")]
    assert main([*base, "--plan", "p.csv", "--drive", "d.csv"]) == 2
    assert "one of --plan" in capsys.readouterr().err
    assert main([*base]) == 2
    assert "one of --plan" in capsys.readouterr().err
    assert main([*base, "--drive", "d.csv"]) == 2
    assert "needs --robot" in capsys.readouterr().err
    assert main([*base, "--drive", "d.csv", "--robot", "sim://127.0.0.1:9", "--period-ms", "20"]) == 2
    assert "--period-ms must be a whole number 50..2000" in capsys.readouterr().err
    assert main([*base, "--drive", str(tmp_path / "d.csv"), "--robot", "pose:-"]) == 2
    err = capsys.readouterr().err
    assert "drive plan" in err and "does not exist" in err
    assert not list(tmp_path.iterdir())


def test_a_lawnmower_over_a_box_keeps_to_it():
    """The follow-up drive map check proposes (a box) is a lawnmower of that part of the floor alone."""
    scn = load_scenario("lab")
    whole, part = lawnmower_drive(scn, 0.5, 0.5), lawnmower_drive(scn, 0.5, 0.5, (7.7, 5.5, 12.0, 8.0))
    # its lanes within the box; a leg routed round an obstacle may leave it by less than a lane spacing
    assert part.xy[:, 0].min() >= 7.7 - 0.5 and part.xy[:, 1].min() >= 5.5 - 0.5
    assert np.median(part.xy[:, 0]) > 7.7 and np.median(part.xy[:, 1]) > 5.5
    assert part.duration_s < 0.25 * whole.duration_s and part.sha256 != whole.sha256


def test_a_lawnmower_plan_reads_back_as_written_and_its_options_are_checked(tmp_path):
    scn = load_scenario("room")
    plan = lawnmower_drive(scn, 0.8, 0.5)
    assert (
        write_drive_plan(tmp_path / "d.csv", plan)
        == plan.sha256
        == load_drive_plan(tmp_path / "d.csv").sha256
    )
    assert lawnmower_drive(scn, 0.8, 0.5).sha256 == plan.sha256  # the same options: the same plan (resume)
    assert plan.t_s[0] == 0 and np.all(np.diff(plan.t_s) > 0)
    speed = np.diff(plan.distance_m()) / np.diff(plan.t_s)
    assert speed.max() == pytest.approx(0.5, rel=0.01)
    assert len(np.unique(np.round(plan.xy[:, 1], 3))) >= 3  # lanes 0.8 m apart over the room's 3.6 m
    back = plan.after(10.0)
    assert back[0, 0] == 0 and back[-1, 0] == pytest.approx(plan.duration_s - 10.0)
    base = [
        "collect",
        "--port",
        "/dev/null",
        "--db",
        str(tmp_path / "s.sqlite"),
        "--robot",
        "sim://127.0.0.1:9",
    ]
    assert main([*base, "--drive", "lawnmower", "--scenario", "room", "--spacing", "0"]) == 2
    assert main([*base, "--drive", "lawnmower"]) == 2


@pytest.mark.slow
def test_a_killed_drive_loses_no_committed_batch_and_resumes(tmp_path):
    scn = load_scenario("room")
    plan = lawnmower_drive(scn, 1.2, 1.0)
    write_drive_plan(tmp_path / "drive.csv", plan)
    db = tmp_path / "s.sqlite"
    with SimBoard(scn, seed=5, interpreter="64") as board:
        cmd = [
            sys.executable,
            "-m",
            "magfuse",
            "collect",
            "--port",
            board.port,
            "--drive",
            str(tmp_path / "drive.csv"),
            "--db",
            str(db),
            "--robot",
            board.robot_url,
            "--scenario",
            "room",
            "--no-progress",
        ]
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        deadline, batches = time.monotonic() + 60, 0
        while time.monotonic() < deadline and batches < 10:
            time.sleep(0.05)
            try:
                with Store.open(db, create=False) as st:
                    segs = st.drive_segments("drive") if st.surveys() else []
                    batches = segs[0].batches if segs else 0
            except StoreError:
                pass
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        with Store.open(db, create=False) as st:
            killed = st.drive_segments("drive")[0]
        assert 10 <= killed.batches and killed.path_t_s < plan.duration_s - 1, "killed mid-drive"
        rerun = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
        assert rerun.returncode == 0, rerun.stderr
        assert f"resumed at {killed.path_t_s:.1f} s" in rerun.stdout
        again = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
        assert "nothing to drive" in again.stdout
    with Store.open(db, create=False) as st:
        segs = st.drive_segments("drive")
        drive = st.load_drive("drive")
    # every committed batch of the killed run is there, as it was when the run died
    assert (segs[0].batches, segs[0].n_rssi, segs[0].n_mag) == (killed.batches, killed.n_rssi, killed.n_mag)
    assert segs[1].path_t0_s == killed.path_t_s
    assert segs[1].path_t_s == pytest.approx(plan.duration_s, abs=0.5)
    assert segs[0].batches_lost == segs[1].batches_lost == 0
    assert drive.n_rssi == segs[0].n_rssi + segs[1].n_rssi


def test_a_robots_own_pose_stream_pairs_each_sample_with_the_pose_at_its_moment(tmp_path):
    """pose:FILE: t,x,y,heading lines on the host's clock; STREAM batches as the node sends them (ticks
    across the wrap), received 3..20 ms after their newest beacon; each sample gets the pose at its time."""
    from magfuse.drivecollect import DriveSummary, StreamPoses, _Pairing

    t_host0 = 1_800_000_000.0  # the robot's and the host's clock, s
    lines = [f"{t_host0 + k * 0.1!r},{k * 0.1!r},1.0,{(350 + k) % 360}" for k in range(101)]  # 10 s at 1 m/s
    (tmp_path / "poses.txt").write_text("\n".join(lines) + "\n")
    poses = StreamPoses(str(tmp_path / "poses.txt"), 0.0)
    poses.start()
    while not poses.poses.ended:
        time.sleep(0.01)
    tick0 = PERIOD - 1500  # board tick at host time t_host0 + 0.5 s; the wrap comes 1.5 s later
    rows: list = []
    s = DriveSummary()
    pair = _Pairing(lambda r, m: rows.append((r, m)), s, 0.4)
    rng = np.random.default_rng(17)
    for b in range(60):  # a batch every 200 ms for 12 s: the last 2 s are after the robot's last pose
        t0 = (tick0 + 200 * b) % PERIOD
        msg = {
            "batch": b,
            "t0_ms": t0,
            "missed": 0,
            "gain": 1,
            "rssi": [(dt, 1 + dt % 3, -50) for dt in range(0, 200, 20)],
            "mag": [(dt, 1, 2, 3) for dt in range(5, 200, 40)],
        }
        received = t_host0 + 0.5 + (200 * b + 180) / 1000 + 0.003 + rng.exponential(0.01)
        pair.arrive(msg, received)
    pair.flush(poses, final=True)
    assert s.batches_lost == 0 and s.batches == 60
    # board time counts from the first tick observed (batch 0's newest beacon, tick0 + 180 ms)
    assert pair.clock.offset_s == pytest.approx(t_host0 + 0.5 + 0.18 + 0.003, abs=0.002)
    stored = [r for batch in rows for r in batch[0]]
    # the samples after the robot's last pose (10 s) are counted, not stored; the estimate's 3 ms delay is
    # within the 5 ms grid of the samples' ticks
    dts = [dt for dt in range(0, 200, 20)] + [dt for dt in range(5, 200, 40)]
    late = sum(0.5 + (200 * b + dt) / 1000 > 10.0 - 0.004 for b in range(60) for dt in dts)
    assert s.unpaired == late and s.rssi + s.mag + late == 60 * len(dts)
    for tick, t_s, _aid, _dbm, x, y, h in stored:
        true_t = t_host0 + 0.5 + wrap_diff(tick, tick0) / 1000
        assert t_s == pytest.approx(true_t, abs=0.006)
        assert x == pytest.approx(true_t - t_host0, abs=0.007) and y == 1.0
        assert (h - (350 + 10 * (true_t - t_host0))) % 360 == pytest.approx(0, abs=0.1)
