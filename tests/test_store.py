"""The fingerprint store: round trips, missing values, one transaction per point, versions, CSV export."""

from __future__ import annotations

import csv
import math
import os
import signal
import sqlite3
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from store_helpers import make_fingerprint, make_record, plan_xy

from magfuse import cli
from magfuse.datasets import generic
from magfuse.fw import sampling
from magfuse.records import PointRecord, RssiReading, from_fingerprint
from magfuse.store import DuplicatePointError, FingerprintError, Store, SurveyMismatchError
from magfuse.storefile import SCHEMA_VERSION, SchemaVersionError, StoreError

SHA = "ab" * 32
OTHER_SHA = "cd" * 32
ANCHORS = (1, 2, 3, 4)
TESTS = Path(__file__).resolve().parent


@pytest.fixture
def main(monkeypatch):
    """magfuse.cli.main with this task's verbs wired in (and only them, so other verbs cannot interfere)."""
    monkeypatch.setattr(cli, "_VERB_MODULES", ("magfuse.plan", "magfuse.datasets"))
    return cli.main


def add(st: Store, sid: int, seq: int, fp=None, anchors=ANCHORS, **kw):
    return st.add_point(sid, make_record(seq, anchors, fp, **kw))


def check_point(t, i: int, fp: dict, anchors=ANCHORS) -> None:
    """Row i of a SurveyTable (loaded with samples) holds exactly what fingerprint fp said."""
    by_id = {a["id"]: a for a in fp["anchors"]}
    for j, aid in enumerate(anchors):
        a = by_id.get(aid)
        if a is None or a["n"] == 0:
            assert t.rssi_n[i, j] == 0
            assert math.isnan(t.rssi_mean[i, j]) and math.isnan(t.rssi_spread[i, j])
            assert np.isnan(t.rssi_samples[i, j]).all()
        else:
            assert t.rssi_n[i, j] == a["n"]
            assert t.rssi_mean[i, j] == a["mean_ddbm"] / 10
            assert t.rssi_spread[i, j] == a["spread_ddb"] / 10
            got = t.rssi_samples[i, j]
            assert got[: a["n"]].tolist() == a["samples"] and np.isnan(got[a["n"] :]).all()
    m = fp["mag"]
    if m is None:
        assert not t.has_mag[i] and np.isnan(t.mag_ut[i]).all() and t.mag_gain[i] == -1
        assert np.isnan(t.mag_counts[i]).all()
        return
    assert t.mag_n[i] == m["n"] and t.mag_gain[i] == m["gain"]
    assert bool(t.mag_overflow[i]) == m["overflow"] and bool(t.mag_calibrated[i]) == m["calibrated"]
    assert bool(t.mag_world_frame[i]) == m["world_frame"]
    if m["mean_nt"] is None:
        assert not t.has_mag[i] and np.isnan(t.mag_ut[i]).all()
    else:
        assert t.has_mag[i]
        assert t.mag_ut[i].tolist() == [v / 1000 for v in m["mean_nt"]]
        assert t.mag_spread_ut[i].tolist() == [v / 1000 for v in m["spread_nt"]]
    k = len(m["raw"])
    assert t.mag_counts[i, :k].astype(int).tolist() == [list(r) for r in m["raw"]]
    assert np.isnan(t.mag_counts[i, k:]).all()


@pytest.fixture
def store(tmp_path):
    with Store.open(tmp_path / "survey.sqlite") as st:
        yield st


# ------------------------------------------------------------------------------------------ round trip


def test_round_trip_points_and_samples(store):
    sid = store.create_or_resume_survey(
        "lab-1",
        SHA,
        [{"id": a, "x": a, "y": 2 * a, "z": 0.035} for a in ANCHORS],
        plan_name="lab-plan",
        source="sim:lab seed 0",
        board_id="AA:BB",
        fw_version="0.1.0",
        protocol_version=1,
        site="lab",
        notes="n",
    )
    fps = {
        seq: make_fingerprint(
            seq,
            ANCHORS,
            unheard=(3,) if seq == 4 else (),
            with_mag=seq != 5,
            overflow_samples=10 if seq == 6 else (2 if seq == 7 else 0),
        )
        for seq in (3, 0, 1, 2, 4, 5, 6, 7, 1000)
    }
    for seq, fp in fps.items():
        add(store, sid, seq, fp)
    t = store.load_survey("lab-1", samples=True)
    assert t.seq.tolist() == sorted(fps)
    assert t.anchor_ids == ANCHORS
    assert t.anchor_xyz.tolist() == [[a, 2 * a, 0.035] for a in ANCHORS]
    for i, seq in enumerate(t.seq):
        x, y, h = plan_xy(int(seq))
        assert t.xy[i].tolist() == [x, y]
        assert math.isnan(t.heading_deg[i]) if h is None else t.heading_deg[i] == h
        assert t.kind[i] == ("test" if seq >= 1000 else "grid")
        assert t.t_ms[i] == fps[int(seq)]["t_ms"]
        check_point(t, i, fps[int(seq)])
    info = t.meta
    assert (
        info.name,
        info.plan_name,
        info.source,
        info.board_id,
        info.fw_version,
        info.protocol_version,
        info.site,
        info.notes,
        info.n_points,
    ) == ("lab-1", "lab-plan", "sim:lab seed 0", "AA:BB", "0.1.0", 1, "lab", "n", len(fps))
    assert store.load_survey(info.id).seq.tolist() == t.seq.tolist()  # by id as well as by name
    assert store.load_survey("lab-1").rssi_samples is None  # samples only on request


def test_missing_anchor_is_null_never_a_made_up_value(store):
    sid = store.create_or_resume_survey("s", SHA, ANCHORS)
    add(store, sid, 0, unheard=(2,), omitted=(4,))
    rows = store._conn.execute("SELECT anchor_id, n_heard, mean_dbm, spread_db FROM rssi ORDER BY anchor_id")
    rows = {r[0]: r[1:] for r in rows}
    assert rows[2] == (0, None, None) and rows[4] == (0, None, None)  # reported unheard, and not reported
    assert rows[1][1] is not None and rows[3][1] is not None
    assert (
        store._conn.execute("SELECT count(*) FROM rssi_samples WHERE anchor_id IN (2, 4)").fetchone()[0] == 0
    )
    t = store.load_survey("s")
    assert np.isnan(t.rssi_mean[0, [1, 3]]).all() and np.isfinite(t.rssi_mean[0, [0, 2]]).all()
    assert t.rssi_n[0, 1] == 0 and t.rssi_n[0, 3] == 0


def test_a_simulated_survey_round_trips(store):
    from magfuse.sim import World, load_scenario

    w = World(load_scenario("lab"), seed=0)
    xy = w.grid_points()[::200]
    s = w.survey(xy)
    sid = store.create_or_resume_survey("sim", SHA, w.scenario.anchors, source="sim:lab seed 0")
    means = np.full((len(xy), len(s.anchor_ids)), np.nan)
    for i, (x, y) in enumerate(xy):
        anchors = []  # the statistics a node would send: the firmware's averaging rule (sampling)
        for j, aid in enumerate(s.anchor_ids):
            heard = s.rssi[i, j][~np.isnan(s.rssi[i, j])].astype(int).tolist()
            anchors.append(sampling.anchor_record(aid, heard))
            if heard:
                means[i, j] = anchors[-1]["mean_ddbm"] / 10
        raw = [tuple(int(v) for v in r) for r in s.mag_counts[i]]
        fp = {"point_seq": i, "t_ms": 0, "anchors": anchors, "mag": sampling.mag_record(raw, s.gain_code)}
        store.add_point(sid, from_fingerprint(fp, i, "grid", x, y))
    t = store.load_survey("sim", samples=True)
    assert t.anchor_ids == w.scenario.anchor_ids
    assert t.anchor_xyz.tolist() == [[a.x, a.y, a.z] for a in w.scenario.anchors]
    assert np.array_equal(t.xy, xy)
    np.testing.assert_allclose(t.rssi_mean, means, atol=1e-9)  # NaN where unheard
    np.testing.assert_allclose(means, np.round(s.mean_rssi() * 10) / 10, atol=0.1 + 1e-9)  # the sim's mean
    assert np.array_equal(t.mag_counts, s.mag_counts)


fingerprints = st.builds(
    lambda seq, unheard, omitted, mag, ovf, n: make_fingerprint(
        seq, ANCHORS, unheard=unheard, omitted=omitted, with_mag=mag, n=n, overflow_samples=min(ovf, n)
    ),
    st.integers(0, 10_000),
    st.sets(st.sampled_from(ANCHORS)),
    st.sets(st.sampled_from(ANCHORS)),
    st.booleans(),
    st.integers(0, 12),
    st.integers(1, 12),
)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(fingerprints, min_size=1, max_size=6))
def test_any_fingerprint_round_trips(fps):
    with tempfile.TemporaryDirectory() as d, Store.open(Path(d) / "s.sqlite") as store:
        sid = store.create_or_resume_survey("h", SHA, ANCHORS)
        for seq, fp in enumerate(fps):
            add(store, sid, seq, fp)
        t = store.load_survey(sid, samples=True)
        for i, fp in enumerate(fps):
            check_point(t, i, fp)


def test_empty_survey_loads_as_empty_arrays(store):
    store.create_or_resume_survey("e", SHA, ANCHORS)
    t = store.load_survey("e", samples=True)
    assert len(t) == 0 and t.xy.shape == (0, 2) and t.rssi_mean.shape == (0, 4) and t.mag_ut.shape == (0, 3)


# ---------------------------------------------------------------------------------- refusals and resume


def test_duplicate_seq_is_refused_and_the_first_point_kept(store):
    sid = store.create_or_resume_survey("s", SHA, ANCHORS)
    add(store, sid, 0)
    with pytest.raises(DuplicatePointError, match="already holds point seq 0") as err:
        add(store, sid, 0, make_fingerprint(99, ANCHORS))
    assert (err.value.survey_id, err.value.seq) == (sid, 0)
    t = store.load_survey(sid, samples=True)
    assert len(t) == 1
    check_point(t, 0, make_fingerprint(0, ANCHORS))
    for table in ("points", "rssi", "rssi_samples", "mag", "mag_samples"):
        n = store._conn.execute(f"SELECT count(*) FROM {table}").fetchone()[0]
        assert n == {"points": 1, "rssi": 4, "mag": 1}.get(table, n)


def test_a_point_naming_an_anchor_the_survey_lacks_is_refused_and_nothing_stored(store):
    # the wire guarantees the rest of a FINGERPRINT (test_wire.py); only the survey knows its anchors
    sid = store.create_or_resume_survey("s", SHA, ANCHORS)
    fp = make_fingerprint(0, ANCHORS)
    fp["anchors"][0].update(id=9)
    with pytest.raises(FingerprintError, match="anchor 9 is not one of the survey's anchors"):
        add(store, sid, 0, fp)
    twice = PointRecord(0, "grid", 0, 0, rssi=(RssiReading(1, 1, -60.0), RssiReading(1, 1, -61.0)))
    with pytest.raises(FingerprintError, match="anchor 1 appears twice"):
        store.add_point(sid, twice)
    assert store.done_seqs(sid) == set()
    assert store._conn.execute("SELECT count(*) FROM rssi").fetchone()[0] == 0


def test_point_arguments_are_checked(store):
    store.create_or_resume_survey("s", SHA, ANCHORS)
    fp = make_fingerprint(0)
    with pytest.raises(ValueError, match="kind"):
        from_fingerprint(fp, 0, "walk", 0, 0)
    with pytest.raises(ValueError, match="finite"):
        from_fingerprint(fp, 0, "grid", float("nan"), 0)
    with pytest.raises(ValueError, match=">= 0"):
        from_fingerprint(fp, -1, "grid", 0, 0)
    with pytest.raises(StoreError, match="no survey with id 99"):
        store.add_point(99, from_fingerprint(fp, 0, "grid", 0, 0))


def test_same_name_and_plan_resumes_the_survey(tmp_path):
    path = tmp_path / "s.sqlite"
    with Store.open(path) as st:
        sid = st.create_or_resume_survey("lab-1", SHA, ANCHORS, source="/dev/ttyUSB0", board_id="AA")
        add(st, sid, 0)
        add(st, sid, 1)
    with Store.open(path, create=False) as st:
        assert st.create_or_resume_survey("lab-1", SHA, ANCHORS, source="/dev/ttyUSB1", board_id="AA") == sid
        assert st.done_seqs(sid) == {0, 1}
        add(st, sid, 2)
        assert st.survey_info("lab-1").source == "/dev/ttyUSB0"  # first meta kept
        other = st.create_or_resume_survey("lab-2", OTHER_SHA, ANCHORS)
        assert other != sid and st.done_seqs(other) == set()
        assert [s.name for s in st.surveys()] == ["lab-1", "lab-2"]
        assert [s.n_points for s in st.surveys()] == [3, 0]


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"plan_sha256": OTHER_SHA}, "follows another plan"),
        ({"anchors": (1, 2, 3)}, "was begun with anchors"),
        ({"anchors": (2, 1, 3, 4)}, "was begun with anchors"),
        ({"anchors": [{"id": 1, "x": 5.0}, 2, 3, 4]}, "at other positions"),
        ({"board_id": "BB"}, "was begun with board AA"),
    ],
)
def test_resuming_with_other_plan_anchors_or_board_is_refused(store, kwargs, message):
    store.create_or_resume_survey("lab-1", SHA, [{"id": 1, "x": 0.05}, 2, 3, 4], board_id="AA")
    args = {"plan_sha256": SHA, "anchors": ANCHORS, "board_id": "AA", **kwargs}
    with pytest.raises(SurveyMismatchError, match=message):
        store.create_or_resume_survey("lab-1", args.pop("plan_sha256"), args.pop("anchors"), **args)
    assert len(store.surveys()) == 1


def test_survey_lookup_errors_name_the_choices(store):
    store.create_or_resume_survey("a", SHA, ANCHORS)
    with pytest.raises(StoreError, match="has no survey named 'b'; it holds a"):
        store.load_survey("b")
    with pytest.raises(TypeError, match="unknown survey fields"):
        store.create_or_resume_survey("c", SHA, ANCHORS, colour="red")


# ------------------------------------------------------------------------------------ the file itself


def test_wal_mode_foreign_keys_and_version_are_set(tmp_path):
    path = tmp_path / "s.sqlite"
    with Store.open(path) as st:
        assert st.journal_mode() == "wal"
        assert st._conn.execute("PRAGMA foreign_keys").fetchone()[0] == 1
    raw = sqlite3.connect(path)
    assert raw.execute("PRAGMA journal_mode").fetchone()[0] == "wal"  # persistent in the file
    assert raw.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
    assert dict(raw.execute("SELECT key, value FROM meta"))["created_by"].startswith("magfuse ")
    raw.close()


def test_other_schema_version_is_refused_clearly(tmp_path, main, capsys):
    path = tmp_path / "s.sqlite"
    Store.open(path).close()
    raw = sqlite3.connect(path)
    raw.execute("PRAGMA user_version = 4")
    raw.close()
    with pytest.raises(SchemaVersionError) as err:
        Store.open(path)
    assert str(err.value) == f"{path} was written by store schema 4; this magfuse reads 1, 2 and 3"
    assert main(["export-csv", "--db", str(path), "--out", str(tmp_path / "o.csv")]) == 2
    assert "was written by store schema 4; this magfuse reads 1, 2 and 3" in capsys.readouterr().err
    assert not (tmp_path / "o.csv").exists()


def test_foreign_files_are_refused(tmp_path):
    other = tmp_path / "other.sqlite"
    raw = sqlite3.connect(other)
    raw.execute("CREATE TABLE t (a)")
    raw.commit()
    raw.close()
    with pytest.raises(StoreError, match="an SQLite database but not a magfuse store"):
        Store.open(other)
    text = tmp_path / "notes.txt"
    text.write_text("hello, this is not a database at all, not even close; " * 20)
    with pytest.raises(StoreError, match="not an SQLite database"):
        Store.open(text)
    with pytest.raises(StoreError, match="there is no store"):
        Store.open(tmp_path / "absent.sqlite", create=False)
    assert not (tmp_path / "absent.sqlite").exists()
    with pytest.raises(StoreError, match="does not exist"):
        Store.open(tmp_path / "no" / "such.sqlite")


# ------------------------------------------------------------------------------- one transaction per point

CHILD = textwrap.dedent("""
    import sys, time
    sys.path.insert(0, sys.argv[3])
    from store_helpers import make_fingerprint, plan_xy
    from magfuse.records import from_fingerprint
    from magfuse.store import Store

    path, mode, stop = sys.argv[1], sys.argv[2], int(sys.argv[4])

    class HangInsidePoint:
        # forwards to the connection, but stops for good after writing a point's last rows, uncommitted
        def __init__(self, conn):
            self._c = conn
        def __getattr__(self, name):
            return getattr(self._c, name)
        def executemany(self, sql, rows):
            result = self._c.executemany(sql, rows)
            if "mag_samples" in sql:
                print("inside", flush=True)
                time.sleep(120)
            return result

    st = Store.open(path)
    sid = st.create_or_resume_survey("kill", "ab" * 32, (1, 2, 3, 4))
    done = st.done_seqs(sid)
    for seq in range(stop):
        if seq in done:
            continue
        if mode == "hang" and len(done) + 5 == seq:
            st._conn = HangInsidePoint(st._conn)
        x, y, h = plan_xy(seq)
        fp = make_fingerprint(seq, unheard=(seq % 5,), with_mag=seq % 7 != 3)
        st.add_point(sid, from_fingerprint(fp, seq, "grid", x, y, h))
        print(seq, flush=True)
""")


def run_child(path: Path, mode: str, stop: int = 100_000, kill_after: int | None = None, rng=None):
    """Run the writer; with kill_after, SIGKILL it (in hang mode: once it is inside a transaction)."""
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(path), mode, str(TESTS), str(stop)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    printed = []
    try:
        for line in proc.stdout:
            line = line.strip()
            if line == "inside":
                proc.send_signal(signal.SIGKILL)
                break
            printed.append(int(line))
            if kill_after is not None and mode == "loop" and len(printed) >= kill_after:
                time.sleep(rng.uniform(0, 0.01))  # land anywhere, usually inside a point's transaction
                proc.send_signal(signal.SIGKILL)
                break
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return proc.returncode, printed, proc.stderr.read()


def assert_consistent(path: Path) -> set[int]:
    """Every stored point is complete and exactly what was sent; nothing dangles. Returns the stored seqs."""
    raw = sqlite3.connect(path)
    assert raw.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    raw.execute("PRAGMA foreign_keys = ON")
    assert raw.execute("PRAGMA foreign_key_check").fetchall() == []
    raw.close()
    with Store.open(path, create=False) as st:
        t = st.load_survey("kill", samples=True)
        for i, seq in enumerate(t.seq.tolist()):
            check_point(t, i, make_fingerprint(seq, unheard=(seq % 5,), with_mag=seq % 7 != 3))
        assert st._conn.execute("SELECT count(*) FROM rssi").fetchone()[0] == 4 * len(t)
        return set(t.seq.tolist())


def test_killed_mid_point_leaves_no_partial_point(tmp_path):
    path = tmp_path / "kill.sqlite"
    code, printed, err = run_child(path, "hang", kill_after=0)
    assert code == -signal.SIGKILL, err
    assert printed == [0, 1, 2, 3, 4]
    assert assert_consistent(path) == {0, 1, 2, 3, 4}  # point 5 had all its rows written, uncommitted: absent


def test_killed_survey_keeps_committed_points_and_resumes(tmp_path):
    path = tmp_path / "kill.sqlite"
    rng = np.random.default_rng(1)
    stored: set[int] = set()
    for _ in range(3):
        code, printed, err = run_child(path, "loop", kill_after=20, rng=rng)
        assert code == -signal.SIGKILL, err
        now = assert_consistent(path)
        assert set(printed) <= now  # printed after its commit: it survived the kill
        assert stored < now  # each run resumed and added points
        assert now == set(range(len(now)))  # in plan order, without a gap
        stored = now
    code, printed, err = run_child(path, "loop", stop=len(stored) + 30)
    assert code == 0, err
    assert printed == list(range(len(stored), len(stored) + 30))  # resumed where the store left off
    assert assert_consistent(path) == set(range(len(stored) + 30))
    with Store.open(path, create=False) as st:
        sid = st.create_or_resume_survey("kill", SHA, ANCHORS)
        with pytest.raises(DuplicatePointError):
            add(st, sid, 0)


# -------------------------------------------------------------------------------------------- CSV export


def read_csv(path: Path) -> list[list[str]]:
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.reader(f))


def cell(v) -> float | None:
    return None if v == "" else float(v)


@pytest.fixture
def db(tmp_path):
    path = tmp_path / "survey.sqlite"
    with Store.open(path) as st:
        sid = st.create_or_resume_survey("lab-1", SHA, ANCHORS)
        add(st, sid, 0)
        add(st, sid, 1, unheard=(2,))
        add(st, sid, 2, with_mag=False, omitted=(1,))
        add(st, sid, 3, overflow_samples=10)
        add(st, sid, 1000)
    return path


def test_export_csv_points_match_the_store(db, tmp_path, main, capsys):
    out = tmp_path / "survey.csv"
    assert main(["export-csv", "--db", str(db), "--out", str(out)]) == 0
    assert "wrote" in capsys.readouterr().out
    rows = read_csv(out)
    assert rows[0] == [
        "seq",
        "kind",
        "x",
        "y",
        "heading_deg",
        "rssi_1",
        "rssi_2",
        "rssi_3",
        "rssi_4",
        "bx",
        "by",
        "bz",
    ]
    with Store.open(db, create=False) as st:
        t = st.load_survey("lab-1")
    assert len(rows) == 1 + len(t)
    for i, r in enumerate(rows[1:]):
        assert int(r[0]) == t.seq[i] and r[1] == t.kind[i]
        assert [float(r[2]), float(r[3])] == t.xy[i].tolist()
        assert cell(r[4]) == (None if np.isnan(t.heading_deg[i]) else t.heading_deg[i])
        for got, want in zip(r[5:9], t.rssi_mean[i], strict=True):
            assert cell(got) == (None if np.isnan(want) else want)
        for got, want in zip(r[9:12], t.mag_ut[i], strict=True):
            assert cell(got) == (None if np.isnan(want) else want)
    by_seq = {int(r[0]): r for r in rows[1:]}
    assert by_seq[1][6] == ""  # anchor 2 not heard at seq 1
    assert by_seq[2][5] == "" and by_seq[2][9:12] == ["", "", ""]  # anchor 1 not reported, no magnetometer
    assert by_seq[3][9:12] == ["", "", ""]  # every magnetometer sample overflowed: no mean
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_export_csv_samples_match_the_store(db, tmp_path, main):
    out = tmp_path / "samples.csv"
    assert main(["export-csv", "--db", str(db), "--survey", "lab-1", "--out", str(out), "--samples"]) == 0
    rows = read_csv(out)
    assert rows[0] == [
        "seq",
        "kind",
        "x",
        "y",
        "heading_deg",
        "sample",
        "rssi_1",
        "rssi_2",
        "rssi_3",
        "rssi_4",
        "gain",
        "mx",
        "my",
        "mz",
    ]
    with Store.open(db, create=False) as st:
        t = st.load_survey("lab-1", samples=True)
    for i, seq in enumerate(t.seq.tolist()):
        fp = make_fingerprint(
            seq,
            ANCHORS,
            unheard=(2,) if seq == 1 else (),
            with_mag=seq != 2,
            omitted=(1,) if seq == 2 else (),
            overflow_samples=10 if seq == 3 else 0,
        )
        mine = [r for r in rows[1:] if int(r[0]) == seq]
        by_id = {a["id"]: a["samples"] for a in fp["anchors"]}
        raw = fp["mag"]["raw"] if fp["mag"] else []
        assert len(mine) == max([len(s) for s in by_id.values()] + [len(raw), 1])
        for k, r in enumerate(mine):
            assert int(r[5]) == k and r[1] == t.kind[i]
            for j, aid in enumerate(ANCHORS):
                s = by_id.get(aid, [])
                assert r[6 + j] == (str(s[k]) if k < len(s) else "")
            assert r[10] == ("1" if fp["mag"] else "")
            assert r[11:14] == ([str(v) for v in raw[k]] if k < len(raw) else ["", "", ""])
    assert any(r[12] == "-4096" for r in rows[1:])  # overflow counts exported as the chip reports them


def test_export_csv_error_leaves_no_file(db, tmp_path, main, monkeypatch):
    out = tmp_path / "survey.csv"
    real = generic._point_rows

    def failing(*args):
        for k, r in enumerate(real(*args)):
            if k == 3:
                raise OSError(28, "No space left on device")
            yield r

    monkeypatch.setattr(generic, "_point_rows", failing)
    with pytest.raises(OSError):
        main(["export-csv", "--db", str(db), "--out", str(out)])
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
    assert not out.exists()
    out.write_text("an earlier export\n")
    with pytest.raises(OSError):
        main(["export-csv", "--db", str(db), "--out", str(out)])
    assert out.read_text() == "an earlier export\n"  # untouched
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


@pytest.mark.parametrize(
    "args, message",
    [
        (["--survey", "nope"], "has no survey named 'nope'; it holds lab-1"),
        (["--db", "absent.sqlite"], "there is no store"),
        (["--out", "no/such/folder/x.csv"], "does not exist"),
    ],
)
def test_export_csv_user_errors_exit_2(db, tmp_path, main, capsys, monkeypatch, args, message):
    monkeypatch.chdir(tmp_path)
    argv = {"--db": str(db), "--out": "x.csv"}
    for flag, value in zip(args[::2], args[1::2], strict=True):
        argv[flag] = value
    assert main(["export-csv", *[a for kv in argv.items() for a in kv]]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "x.csv").exists()
    assert not [p for p in tmp_path.rglob("*.tmp")]


def test_export_csv_asks_which_survey_when_there_are_several(db, tmp_path, main, capsys):
    with Store.open(db) as st:
        st.create_or_resume_survey("lab-2", OTHER_SHA, ANCHORS)
    assert main(["export-csv", "--db", str(db), "--out", str(tmp_path / "x.csv")]) == 2
    assert "holds 2 surveys (lab-1, lab-2); choose one with --survey" in capsys.readouterr().err


def test_export_is_readable_while_a_writer_holds_the_store(db, tmp_path):
    with Store.open(db) as writer:
        writer._conn.execute("BEGIN IMMEDIATE")  # a collector in the middle of a point
        with Store.open(db, create=False) as reader:
            assert generic.write(reader.load_survey("lab-1"), tmp_path / "x.csv") == 5
        writer._conn.execute("ROLLBACK")
    assert os.path.getsize(tmp_path / "x.csv") > 0
