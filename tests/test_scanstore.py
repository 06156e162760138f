"""Scans in the store (docs/store.md, "Scans"): schema 3, a point and its scan in one transaction, an
older store migrated by its first scan, bad scans refused before anything is written."""

from __future__ import annotations

import sqlite3

import numpy as np
import pytest
from store_helpers import make_record

from magfuse.store import Store
from magfuse.storefile import _DRIVE_SCHEMA, _SCHEMA, APPLICATION_ID, SCHEMA_VERSION, StoreError

AP = bytes.fromhex("0a4d46000001")


def _scan(aps, n_seen=None, t_ms=1200):
    return {"scan_seq": 0, "t_ms": t_ms, "n_seen": len(aps) if n_seen is None else n_seen, "aps": aps}


def _v2_store(path):
    """A schema-2 store as magfuse wrote it before scans: the point and drive tables, user_version 2."""
    c = sqlite3.connect(path)
    for stmt in _SCHEMA + _DRIVE_SCHEMA:
        c.execute(stmt)
    c.execute("INSERT INTO meta VALUES ('created_by', 'magfuse 0.1.0')")
    c.execute(f"PRAGMA application_id = {APPLICATION_ID}")
    c.execute("PRAGMA user_version = 2")
    c.commit()
    c.close()


def test_a_point_and_its_scan_read_back_as_an_ap_matrix(tmp_path):
    with Store.open(tmp_path / "s.sqlite") as st:
        assert SCHEMA_VERSION == 3
        sid = st.create_or_resume_survey("f1", "0" * 64, [1, 2, 3, 4])
        b2 = bytes.fromhex("0a4d46000002")
        st.add_point(sid, make_record(0), scan=_scan([(AP, 6, -48), (b2, 11, -71)], n_seen=40), floor=1)
        st.add_point(sid, make_record(1), scan=_scan([(b2, 1, -60)]), floor=1)
        st.add_point(sid, make_record(2))  # a point without a scan has no scan row
        t = st.load_scans("f1")
    assert t.seq.tolist() == [0, 1] and t.floor.tolist() == [1, 1] and t.n_seen.tolist() == [40, 1]
    assert t.bssids.tolist() == ["0a:4d:46:00:00:01", "0a:4d:46:00:00:02"]
    np.testing.assert_array_equal(t.rssi, [[-48, -71], [np.nan, -60]])
    assert t.channel.tolist() == [6, 1]  # a tie of channels: the lowest (1 once, 11 once)
    assert t.location.tolist() == ["f1:0", "f1:1"] and t.t_ms.tolist() == [1200, 1200]


@pytest.mark.parametrize(
    "scan, floor, why",
    [
        (_scan([(AP, 6, -48), (AP, 6, -50)]), 0, "cannot be stored"),
        (_scan([(AP, 15, -48)]), 0, "cannot be stored"),
        (_scan([(AP[:5], 6, -48)]), 0, "cannot be stored"),
        (_scan([(AP, 6, -48)], n_seen=0), 0, "cannot be stored"),
        (_scan([]), -1, "floor"),
        (_scan([]), True, "floor"),
    ],
)
def test_a_bad_scan_stores_neither_it_nor_its_point(tmp_path, scan, floor, why):
    with Store.open(tmp_path / "s.sqlite") as st:
        sid = st.create_or_resume_survey("f1", "0" * 64, [1, 2, 3, 4])
        with pytest.raises(StoreError, match=why):
            st.add_point(sid, make_record(0), scan=scan, floor=floor)
        assert st.done_seqs(sid) == set() and len(st.load_scans("f1")) == 0


def test_a_version_2_store_is_read_as_it_is_and_its_first_scan_migrates_it(tmp_path):
    db = tmp_path / "old.sqlite"
    _v2_store(db)
    with Store.open(db) as st:
        sid = st.create_or_resume_survey("grid", "0" * 64, [1, 2, 3, 4])
        st.add_point(sid, make_record(0))
        assert len(st.load_scans("grid")) == 0  # no scan tables yet: no scans
        before = st.load_survey("grid", samples=True)
    assert sqlite3.connect(db).execute("PRAGMA user_version").fetchone()[0] == 2  # points alone: no migration
    with Store.open(db) as st:
        st.add_point(sid, make_record(1), scan=_scan([(AP, 6, -48)]), floor=0)
        after = st.load_survey("grid", samples=True)
        assert st.load_scans("grid").seq.tolist() == [1]
    raw = sqlite3.connect(db)
    assert raw.execute("PRAGMA user_version").fetchone()[0] == 3
    assert "migrated_2_to_3_utc" in dict(raw.execute("SELECT key, value FROM meta"))
    raw.close()
    np.testing.assert_array_equal(before.rssi_mean[0], after.rssi_mean[0])
    np.testing.assert_array_equal(before.mag_counts[0], after.mag_counts[0])
