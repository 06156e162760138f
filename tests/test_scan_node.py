"""Scan mode end to end: the unmodified firmware under the unix port on a simulated board in the simulated
building, over its pty; `magfuse collect --scan` into the store and back out as learning's ScanData; a
killed scan survey resumes (docs/protocol.md "Scans", docs/store.md "Scans")."""

from __future__ import annotations

import functools
import os
import signal
import subprocess
import time

import numpy as np
import pytest
from conftest import collect_cmd

from magfuse.collect import collect
from magfuse.errors import UserError
from magfuse.fw import wire, wirescan
from magfuse.learn.scan import ScanData
from magfuse.link import BoardLink, BoardRefused
from magfuse.plan import grid_plan, write_plan
from magfuse.sim import load_scenario
from magfuse.sim.boardsim import SimBoard
from magfuse.store import Store
from magfuse.storefile import StoreError


def _scan(link: BoardLink, seq: int) -> dict:
    data = wirescan.pack_command(seq)
    return wirescan.unpack_scan(link.command({"cmd": wirescan.CMD_SCAN, "data": data}, wire.SCAN, 10.0))


@pytest.fixture(scope="module")
def building(tmp_path_factory):
    """A node in the three-storey office: a six-point survey with --scan --floor 2 (which puts the
    simulated robot on floor 2: the world starts it on 0), then the link free."""
    tmp = tmp_path_factory.mktemp("office")
    scn = load_scenario("office-3f")
    write_plan(tmp / "plan.csv", grid_plan(scn)[::120][:6])
    with SimBoard(scn, seed=3) as board:
        assert board.server.floor == 0
        summary = collect(
            board.port,
            tmp / "plan.csv",
            tmp / "s.sqlite",
            "f2",
            board.robot_url,
            progress=False,
            scan=True,
            floor=2,
        )
        world_scans = list(board.server.scans)
        yield board, summary, world_scans, tmp / "s.sqlite"


def test_a_scan_answers_with_the_aps_the_world_heard_there(building):
    board, *_ = building
    srv = board.server
    with BoardLink(board.port) as link:
        link.hello()
        for floor, (x, y) in ((0, (12.0, 5.0)), (2, (31.0, 15.0))):
            srv.handle(f"FLOOR {floor}")
            srv.handle(f"POSE {x} {y} 0")
            deaf = srv.scan_deaf
            got = _scan(link, 1000 + floor)
            end, at_floor, at, heard = srv.scans[-1]
            assert (at_floor, at) == (floor, (x, y))
            assert got["scan_seq"] == 1000 + floor and got["n_seen"] == len(heard) > wirescan.MAX_APS // 2
            assert got["aps"] == wirescan.strongest(heard)  # what the world heard, the strongest 29
            assert got["t_ms"] >= 60 * 11  # the scan's real time: 11 channels, 60..120 ms each
            assert srv.scan_deaf > deaf  # the anchors' beacons sent meanwhile went unheard
            own = [a for a in got["aps"][:5] if a[0][3] == floor]
            assert len(own) >= 3  # the strongest APs are the robot's own floor's (bssid byte 3: floor)
        status = link.status()["counters"]
        assert status["scans"] >= 2 and status.get("radio_errors", 0) == 0
        srv.handle("FLOOR 0")
        srv.handle("POSE 14.0 9.0 0")
        fp = link.sample(7)  # ESP-NOW beside the scans: the anchor beside the robot is heard again after
        assert {a["id"]: a["n"] for a in fp["anchors"]}[2] == 10


def test_a_scan_with_a_bad_argument_is_refused_and_the_node_goes_on(building):
    board, *_ = building
    with BoardLink(board.port) as link:
        link.hello()
        with pytest.raises(BoardRefused) as err:
            link.request({"cmd": wirescan.CMD_SCAN, "data": b"\x01\x02"}, what="SCAN")
        assert err.value.code == wire.BAD_ARGUMENT and "4 bytes" in str(err.value)
        assert _scan(link, 5)["scan_seq"] == 5


def test_a_failed_scan_is_counted_said_and_answered_empty(building):
    board, *_ = building
    with BoardLink(board.port) as link:
        link.hello()
        before = link.status()["counters"].get("radio_errors", 0)
        board.server.handle("FLOOR 7")  # no such floor: the world refuses the scan, the HAL raises OSError
        try:
            got = _scan(link, 11)
        finally:
            board.server.handle("FLOOR 0")
        assert got["n_seen"] == 0 and got["aps"] == []
        assert link.status()["counters"]["radio_errors"] == before + 1
        assert any(t.startswith("Wi-Fi scan failed") for t in link.logs)
        assert _scan(link, 12)["n_seen"] > 0  # and the next one hears the building again


def test_collect_scan_stores_each_points_scan_and_learning_reads_it_back(building):
    _, summary, world_scans, db = building
    assert summary.collected == summary.scans == 6
    assert "6 Wi-Fi scans" in summary.line()
    with Store.open(db, create=False) as st:
        t = st.load_scans("f2")
        points = st.load_survey("f2")
    assert len(t) == 6 and t.seq.tolist() == points.seq.tolist() and (t.floor == 2).all()
    np.testing.assert_array_equal(t.xy, points.xy)
    for i, (_, floor, _, heard) in enumerate(world_scans[:6]):
        kept = wirescan.strongest(heard)
        assert t.n_seen[i] == len(heard) and floor == 2
        stored = {b: v for b, v in zip(t.bssids, t.rssi[i], strict=True) if not np.isnan(v)}
        assert stored == {":".join(f"{v:02x}" for v in b): r for b, _, r in kept}
    d = ScanData(**t.fields())
    assert d.rssi.shape == (6, len(t.bssids)) and set(d.channel.tolist()) <= {1, 6, 11}


def test_a_scan_only_survey_stores_positions_and_scans_and_takes_no_sample(tmp_path):
    """--scan-only in the three-storey office on floor 1, the node configured for the building's anchors: no
    SAMPLE is sent (none waits for them), each point is its position and its scan, the survey has no
    anchors, learning reads the scans back (docs/store.md "Scans"), and another floor is refused."""
    scn = load_scenario("office-3f")
    write_plan(tmp_path / "plan.csv", grid_plan(scn)[::150][:4])
    db = tmp_path / "s.sqlite"
    with SimBoard(scn, seed=4) as board:
        run = functools.partial(
            collect,
            board.port,
            tmp_path / "plan.csv",
            db,
            "f1",
            board.robot_url,
            progress=False,
            scan_only=True,
        )
        s = run(floor=1)
        world_scans, delivered = list(board.server.scans), board.server.delivered
        with pytest.raises(UserError, match="floor 1, not --floor 2: another floor is a survey of its own"):
            run(floor=2)
        with BoardLink(board.port) as link:
            link.hello()
            counters = link.status()["counters"]
    assert s.collected == s.scans == 4 and s.board_ms == [] and "no anchors sampled" in s.line()
    assert counters["scans"] == 4 and delivered == 0  # no SAMPLE: not one beacon read
    assert [f for _, f, _, _ in world_scans] == [1] * 4
    with Store.open(db, create=False) as st:
        t = st.load_scans("f1")
        pts = st.load_survey("f1")
        c = st._conn
        assert c.execute("SELECT count(*) FROM anchors").fetchone()[0] == 0
        assert c.execute("SELECT count(*) FROM rssi").fetchone()[0] == 0
        assert c.execute("SELECT count(*) FROM mag").fetchone()[0] == 0
        t_ms = [r[0] for r in c.execute("SELECT t_ms FROM points ORDER BY seq")]
    assert t.seq.tolist() == pts.seq.tolist() and (t.floor == 1).all() and (t.n_seen > 0).all()
    assert t_ms == t.t_ms.tolist()  # the point took its scan's time
    np.testing.assert_array_equal(t.xy, pts.xy)
    assert ScanData(**t.fields()).rssi.shape[0] == 4


def test_only_a_collected_survey_may_have_no_anchors(tmp_path):
    """A survey of scans alone is begun by the collector; an import of no anchors is still refused."""
    sha = "0" * 64
    with Store.open(tmp_path / "s.sqlite") as st:
        sid = st.create_or_resume_survey("scans", sha, [])
        assert st.create_or_resume_survey("scans", sha, []) == sid  # resumed, not made twice
        with pytest.raises(StoreError, match="needs at least one anchor"):
            st.import_survey("imported", sha, [], [])


def test_a_scan_survey_that_hears_no_anchor_says_scan_only_would_not_wait(tmp_path):
    """A node configured for anchors the building does not have: --scan works, every SAMPLE waits out its
    timeout (a short one here), and the summary names --scan-only."""
    scn = load_scenario("office")
    write_plan(tmp_path / "plan.csv", grid_plan(scn)[::100][:2])
    with SimBoard(scn, seed=5, config={"anchors": [201, 202]}) as board:
        s = collect(
            board.port,
            tmp_path / "plan.csv",
            tmp_path / "s.sqlite",
            None,
            board.robot_url,
            timeout_ms=300,
            progress=False,
            scan=True,
        )
    assert s.collected == s.scans == 2 and s.heard == 0 and min(s.board_ms) >= 300
    assert "--scan-only takes the scans alone" in s.line()


def _stored(db) -> int:
    try:  # the collector may be between creating the file and writing its schema
        with Store.open(db, create=False) as st:
            return len(st.done_seqs(st.surveys()[0].id)) if st.surveys() else 0
    except StoreError:
        return 0


@pytest.mark.slow
def test_a_killed_scan_survey_resumes_every_point_with_its_scan(tmp_path):
    scn = load_scenario("office")
    write_plan(tmp_path / "plan.csv", grid_plan(scn)[::40][:16])
    db = tmp_path / "s.sqlite"
    with SimBoard(scn, seed=2) as board:
        cmd = collect_cmd(board, tmp_path / "plan.csv", db, "--scan")
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        deadline = time.monotonic() + 90
        stored = 0
        while time.monotonic() < deadline and stored < 4:
            time.sleep(0.05)
            stored = _stored(db)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        assert 4 <= stored < 16, "the collector should have been killed mid-survey"
        with Store.open(db, create=False) as st:  # every point stored has its scan: one transaction each
            assert len(st.load_scans("plan")) == len(st.done_seqs(st.surveys()[0].id))
        rerun = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
        assert rerun.returncode == 0, rerun.stderr
        assert "already stored" in rerun.stdout and "Wi-Fi scans" in rerun.stdout
    with Store.open(db, create=False) as st:
        t = st.load_scans("plan")
        assert sorted(t.seq.tolist()) == sorted(st.load_survey("plan").seq.tolist())
    assert len(t) == 16 and (t.n_seen > 0).all()


def test_a_node_holding_the_largest_model_the_board_takes_still_scans():
    """SCAN's code and the scan's list, loaded beside a model of the board's whole model budget (a cells
    head of 40 cells, as many hidden neurons as export lets on), on the simulated board's heap."""
    from test_board_limits import _cells_artifact

    from magfuse.export import board_fit
    from magfuse.positioning import upload_model

    best = None
    for h in range(5, 200, 5):
        art = _cells_artifact(h, 40)
        if board_fit(art)[0] > board_fit(art)[1]:
            break
        best = art
    assert best is not None
    with SimBoard("office-3f", seed=0, config={"anchors": [1, 2, 3, 4, 5]}) as board:
        with BoardLink(board.port) as link:
            link.hello()
            upload_model(link, best)
            for i in range(5):
                assert _scan(link, i)["n_seen"] > 0
            c = link.status()["counters"]
    assert c["scans"] == 5 and c.get("exc_memoryerror", 0) == 0 and c["model_loaded"] == 1
