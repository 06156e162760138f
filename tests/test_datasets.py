"""Real data into the store: the generic CSV (round trip with export-csv, every bad input), ipin2016, rtt6,
the location/split labels, bulk imports in one transaction, and magnetometer calibrations."""

from __future__ import annotations

import csv
import math
import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pytest
from conftest import DATASETS, IPIN, RTT, needs_ipin, needs_rtt
from store_helpers import make_fingerprint, make_record

from magfuse import cli, datasets
from magfuse.datasets import generic, ipin2016, rtt6
from magfuse.datasets.reading import DatasetError
from magfuse.errors import CalibrationError
from magfuse.records import MagReading, PointRecord, RssiReading, from_fingerprint
from magfuse.store import DuplicatePointError, FingerprintError, Store
from magfuse.storefile import StoreError

SHA = "ab" * 32
ROOT = DATASETS  # conftest's: $MAGFUSE_DATASETS, else ../shared/datasets beside this checkout


def test_the_tests_find_the_datasets_where_the_package_does():
    assert datasets.DATASETS_ENV == "MAGFUSE_DATASETS"
    assert IPIN == ROOT / ipin2016.FOLDER and RTT == ROOT / rtt6.FOLDER


@pytest.fixture
def main(monkeypatch):
    """magfuse.cli.main with the store and import verbs wired in (and only them)."""
    monkeypatch.setattr(cli, "_VERB_MODULES", ("magfuse.plan", "magfuse.datasets"))
    return cli.main


def dump(db: Path) -> list[str]:
    """Every row of every table of a store, to show that a failed command left it untouched."""
    conn = sqlite3.connect(db)
    try:
        return list(conn.iterdump())
    finally:
        conn.close()


def write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def same(a: np.ndarray, b: np.ndarray) -> bool:
    return np.array_equal(a, b, equal_nan=True)


@pytest.fixture
def survey_db(tmp_path) -> Path:
    """A collected-style survey: unheard and unreported anchors, no magnetometer, all samples overflowed."""
    db = tmp_path / "survey.sqlite"
    with Store.open(db) as st:
        sid = st.create_or_resume_survey("lab-1", SHA, [1, 2, 3, 4])
        for seq, kw in [
            (0, {}),
            (1, {"unheard": (2,)}),
            (2, {"with_mag": False, "omitted": (1,)}),
            (3, {"overflow_samples": 10}),
            (4, {}),
            (1000, {}),
        ]:
            st.add_point(sid, make_record(seq, (1, 2, 3, 4), **kw))
    return db


# ------------------------------------------------------------------------------------- generic CSV


def assert_same_values(a, b) -> None:
    """The values a per-point CSV carries are equal in two SurveyTables."""
    assert a.anchor_ids == b.anchor_ids
    assert a.seq.tolist() == b.seq.tolist() and a.kind.tolist() == b.kind.tolist()
    assert same(a.xy, b.xy) and same(a.heading_deg, b.heading_deg)
    assert same(a.rssi_mean, b.rssi_mean) and ((a.rssi_n > 0) == (b.rssi_n > 0)).all()
    assert same(a.mag_ut, b.mag_ut) and (a.has_mag == b.has_mag).all()
    assert a.location.tolist() == b.location.tolist() and (a.has_location == b.has_location).all()
    assert a.split.tolist() == b.split.tolist()


def test_generic_round_trips_export_csv(survey_db, tmp_path, main):
    out, again = tmp_path / "lab.csv", tmp_path / "again.csv"
    db2 = tmp_path / "imported.sqlite"
    assert main(["export-csv", "--db", str(survey_db), "--out", str(out)]) == 0
    assert main(["import", "--format", "generic", "--db", str(db2), "--survey", "lab-1", str(out)]) == 0
    with Store.open(survey_db, create=False) as st:
        a = st.load_survey("lab-1")
    with Store.open(db2, create=False) as st:
        b = st.load_survey("lab-1")
    assert_same_values(a, b)
    assert not b.has_location.any() and b.location.tolist() == [f"p{s}" for s in b.seq]
    assert main(["export-csv", "--db", str(db2), "--out", str(again)]) == 0
    assert again.read_bytes() == out.read_bytes()


def test_generic_round_trips_location_and_split_labels(tmp_path, main):
    db, db2 = tmp_path / "a.sqlite", tmp_path / "b.sqlite"
    with Store.open(db) as st:
        sid = st.create_or_resume_survey("s", SHA, [1, 2])
        for seq in range(5):
            st.add_point(
                sid,
                make_record(
                    seq,
                    (1, 2),
                    location="spot A" if seq in (0, 3) else None,
                    split="train" if seq < 3 else None,
                ),
            )
        generic.write(st.load_survey("s"), tmp_path / "a.csv")
    header = (tmp_path / "a.csv").read_text().splitlines()[0]
    assert header.endswith(",bx,by,bz,location,split")
    assert (
        main(["import", "--format", "generic", "--db", str(db2), "--survey", "s", str(tmp_path / "a.csv")])
        == 0
    )
    with Store.open(db, create=False) as st:
        a = st.load_survey("s")
    with Store.open(db2, create=False) as st:
        b = st.load_survey("s")
        assert b.location.tolist() == ["spot A", "p1", "p2", "spot A", "p4"]
        generic.write(st.load_survey("s"), tmp_path / "b.csv")
    assert_same_values(a, b)
    assert b.split.tolist() == ["train", "train", "train", "", ""]
    assert (tmp_path / "b.csv").read_bytes() == (tmp_path / "a.csv").read_bytes()


def test_generic_rows_at_one_place_are_one_location_and_sentinels_are_not_heard(tmp_path, main, capsys):
    src = write(
        tmp_path / "fp.csv",
        "# a comment line\n"
        "X, Y ,rssi_7,rssi_3,Bx,By,Bz,kind\n"
        "0.6,0.6,-61,-100,21.0,-3.5,-43.25,\n"
        "\n"
        "0.6,0.6,,-80,,,,test\n"
        "1.2,0.6,-58.5,-100,20.5,-3.0,-42.0,grid\n",
    )
    db = tmp_path / "fp.sqlite"
    args = ["import", "--format", "generic", "--db", str(db), "--survey", "fp", "--missing", "-100", str(src)]
    assert main(args) == 0
    assert "3 points; 2 locations" in capsys.readouterr().out
    with Store.open(db, create=False) as st:
        t = st.load_survey("fp")
    assert t.anchor_ids == (7, 3) and t.seq.tolist() == [0, 1, 2]
    assert t.kind.tolist() == ["grid", "test", "grid"]
    assert same(t.rssi_mean, np.array([[-61, np.nan], [np.nan, -80], [-58.5, np.nan]]))
    assert t.rssi_n.tolist() == [[1, 0], [0, 1], [1, 0]]
    assert np.isnan(t.rssi_spread).all()  # a row's spread is unknown, never made up
    assert t.has_mag.tolist() == [True, False, True] and t.mag_ut[0].tolist() == [21.0, -3.5, -43.25]
    assert t.mag_gain.tolist() == [-1, -1, -1]  # not an HMC5883L
    assert t.location[0] == t.location[1] == "xy:0.6,0.6" and t.location[2] == "p2"
    assert t.split.tolist() == ["", "", ""]


GOOD_HEADER = "seq,x,y,rssi_1,rssi_2,bx,by,bz\n"
BAD_INPUTS = {
    "nan rssi": (
        GOOD_HEADER + "0,0,0,-60,-70,1,2,3\n1,0.2,0,NaN,-70,1,2,3\n",
        "line 3, column 4 'rssi_1'",
        "NaN",
    ),
    "nan x": (GOOD_HEADER + "0,nan,0,-60,-70,1,2,3\n", "line 2, column 2 'x'", "finite"),
    "inf field": (GOOD_HEADER + "0,0,0,-60,-70,1,inf,3\n", "line 2, column 7 'by'", "finite"),
    "text in rssi": (
        GOOD_HEADER + "0,0,0,-60,abc,1,2,3\n",
        "line 2, column 5 'rssi_2'",
        "'abc' is not a number",
    ),
    "text in y": (GOOD_HEADER + "0,0,1.2.3,-60,-70,1,2,3\n", "line 2, column 3 'y'", "not a number"),
    "empty x": (GOOD_HEADER + "0,,0,-60,-70,1,2,3\n", "line 2, column 2 'x'", "empty"),
    "no x column": ("seq,y,rssi_1\n0,0,-60\n", "line 1", "no 'x' column"),
    "no y column": ("x,rssi_1\n0,-60\n", "line 1", "no 'y' column"),
    "no rssi column": ("x,y,bx,by,bz\n0,0,1,2,3\n", "line 1", "no rssi_<anchor id> column"),
    "short row": (
        GOOD_HEADER + "0,0,0,-60,-70,1,2,3\n1,0,0,-60,-70,1,2\n",
        "line 3",
        "7 cells but the header has 8",
    ),
    "long row": (GOOD_HEADER + "0,0,0,-60,-70,1,2,3,4\n", "line 2", "9 cells but the header has 8"),
    "half a field": (GOOD_HEADER + "0,0,0,-60,-70,1,,3\n", "line 2, column 7 'by'", "other field components"),
    "partial field columns": ("x,y,rssi_1,bx,by\n0,0,-60,1,2\n", "line 1", "not all of bx, by, bz"),
    "unknown column": ("x,y,rssi_1,rssi-2\n0,0,-60,-70\n", "line 1, column 4 'rssi-2'", "unknown column"),
    "anchor twice": ("x,y,rssi_1,rssi_01\n0,0,-60,-70\n", "column 4 'rssi_01'", "two rssi columns"),
    "no header": ("0,0,-60\n1,0,-70\n", "line 1", "header is missing"),
    "seq twice": (
        GOOD_HEADER + "4,0,0,-60,-70,1,2,3\n4,1,0,-60,-70,1,2,3\n",
        "line 3, column 1 'seq'",
        "line 2",
    ),
    "seq not whole": (GOOD_HEADER + "1.5,0,0,-60,-70,1,2,3\n", "line 2, column 1 'seq'", "whole number"),
    "bad kind": ("x,y,rssi_1,kind\n0,0,-60,train\n", "line 2, column 4 'kind'", "neither grid nor test"),
    "header only": (GOOD_HEADER, "fp.csv", "no data rows"),
    "empty file": ("", "fp.csv", "empty"),
}


@pytest.mark.parametrize("case", list(BAD_INPUTS))
def test_generic_bad_input_is_one_sentence_exit_2_and_nothing_written(
    case, survey_db, tmp_path, main, capsys
):
    text, where, what = BAD_INPUTS[case]
    src = write(tmp_path / "fp.csv", text)
    before = dump(survey_db)
    fresh = tmp_path / "fresh.sqlite"
    for db in (survey_db, fresh):
        assert main(["import", "--format", "generic", "--db", str(db), "--survey", "new", str(src)]) == 2
        err = capsys.readouterr().err
        assert err.startswith("magfuse: error: ") and err.count("\n") == 1, err
        assert where in err and what in err, err
    assert dump(survey_db) == before
    assert not fresh.exists() and not list(tmp_path.glob("fresh.sqlite*"))


def test_import_refuses_a_survey_name_in_use_and_keeps_the_store(survey_db, tmp_path, main, capsys):
    src = write(tmp_path / "fp.csv", "x,y,rssi_1\n0,0,-60\n")
    before = dump(survey_db)
    assert main(["import", "--format", "generic", "--db", str(survey_db), "--survey", "lab-1", str(src)]) == 2
    assert "already holds a survey named 'lab-1'" in capsys.readouterr().err
    assert dump(survey_db) == before


def test_a_failed_store_write_removes_the_store_it_created(tmp_path, main, capsys, monkeypatch):
    src = write(tmp_path / "fp.csv", "x,y,rssi_1\n0,0,-60\n")

    def fail(self, *args, **kw):
        raise StoreError(f"cannot write survey 'new' to {self.path}: disk I/O error")

    monkeypatch.setattr(Store, "import_survey", fail)
    db = tmp_path / "new.sqlite"
    assert main(["import", "--format", "generic", "--db", str(db), "--survey", "new", str(src)]) == 2
    assert "disk I/O error" in capsys.readouterr().err
    assert not list(tmp_path.glob("new.sqlite*"))


def test_import_options_and_missing_sources_are_user_errors(tmp_path, main, capsys, monkeypatch):
    monkeypatch.delenv(datasets.DATASETS_ENV, raising=False)
    db = tmp_path / "x.sqlite"
    cases = [
        (
            ["--format", "ipin2016"],
            "Give its folder as SOURCE, or the folder holding the datasets with --root",
        ),
        (["--format", "generic", str(tmp_path / "none.csv")], "there is no CSV file"),
        (["--format", "generic"], "needs the CSV file"),
        (["--format", "generic", "--scenario", "Laboratory", "a.csv"], "--scenario applies to --format rtt6"),
        (["--format", "ipin2016", "--root", str(tmp_path / "nowhere")], "does not exist"),
        (["--format", "rtt6", "--scenario", "Laboratory", str(tmp_path / "nowhere")], "does not exist"),
        (["--format", "rtt6"], "needs --scenario"),
    ]
    for args, message in cases:
        assert main(["import", "--db", str(db), "--survey", "s", *args]) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, (args, err)
    monkeypatch.setenv(datasets.DATASETS_ENV, str(tmp_path / "elsewhere"))
    assert datasets.default_root() == tmp_path / "elsewhere"
    assert main(["import", "--db", str(db), "--survey", "s", "--format", "ipin2016"]) == 2
    err = capsys.readouterr().err
    assert "elsewhere" in err and f"${datasets.DATASETS_ENV}" in err
    assert not db.exists()


# -------------------------------------------------------------------- labels, bulk import in the store


def test_location_and_split_are_stored_and_loaded(tmp_path):
    with Store.open(tmp_path / "s.sqlite") as st:
        sid = st.create_or_resume_survey("s", SHA, [1])
        for seq, loc, split in [(0, None, None), (1, "p3", "m1"), (2, "p3", "m2"), (3, None, "m1")]:
            fp = make_fingerprint(seq, (1,))
            st.add_point(sid, from_fingerprint(fp, seq, "grid", 0.0, seq, location=loc, split=split))
        with pytest.raises(ValueError, match="location"):
            from_fingerprint(make_fingerprint(9, (1,)), 9, "grid", 0.0, 0.0, location="")
        t = st.load_survey("s")
    # the made-up label of seq 3 would be "p3", which is a stored label: every made-up one is prefixed
    assert t.location.tolist() == ["_p0", "p3", "p3", "_p3"]
    assert t.has_location.tolist() == [False, True, True, False]
    assert t.split.tolist() == ["", "m1", "m2", "m1"]
    assert len(set(t.location)) == 3


def test_import_survey_is_one_transaction(tmp_path):
    pts = [
        PointRecord(i, "grid", float(i), 0.0, rssi=(RssiReading(1, 1, -60.0),), location=f"L{i // 2}")
        for i in range(5)
    ]
    with Store.open(tmp_path / "s.sqlite") as st:
        with pytest.raises(DuplicatePointError):
            st.import_survey("dup", SHA, [1, 2], [*pts, pts[0]])
        bad = PointRecord(7, "grid", 0, 0, rssi=(RssiReading(9, 1, -50.0),))
        with pytest.raises(FingerprintError, match="point 7: anchor 9 is not one of the survey's anchors"):
            st.import_survey("bad", SHA, [1, 2], [*pts, bad])
        with pytest.raises(ValueError, match="finite"):  # a record is checked when it is made
            st.import_survey("nan", SHA, [1], [PointRecord(0, "grid", 0, math.nan)])
        assert st.surveys() == []  # no half survey, not even the survey row
        sid = st.import_survey("ok", SHA, [1, 2], pts, source="test")
        with pytest.raises(StoreError, match="already holds a survey named 'ok'"):
            st.import_survey("ok", SHA, [1, 2], pts)
        with pytest.raises(DuplicatePointError):
            st.add_points(sid, [PointRecord(10, "grid", 0, 0), pts[1]])
        assert st.add_points(sid, [PointRecord(10, "test", 1.5, 2.5, mag=MagReading(4, (1, 2, 3)))]) == 1
        t = st.load_survey("ok")
    assert t.seq.tolist() == [0, 1, 2, 3, 4, 10] and t.meta.source == "test"
    assert t.location.tolist() == ["L0", "L0", "L1", "L1", "L2", "p10"]
    assert t.rssi_n[:, 0].tolist() == [1] * 5 + [0] and np.isnan(t.rssi_mean[:, 1]).all()
    assert t.mag_ut[5].tolist() == [1, 2, 3] and t.mag_n[5] == 4 and np.isnan(t.mag_spread_ut[5]).all()


# ------------------------------------------------------------------------------------- calibrations


def test_calibrations_add_and_list_newest_first(tmp_path):
    A = np.array([[1.1, 0.02, 0.0], [0.02, 0.95, 0.01], [0.0, 0.01, 1.03]])
    b = np.array([12.5, -3.25, 40.0])
    with Store.open(tmp_path / "s.sqlite") as st:
        c1 = st.add_calibration(
            "board-a",
            A,
            b,
            {"rms_ut": np.float64(0.41), "n": np.int64(600)},
            created_utc="2025-01-01T00:00:00.000Z",
        )
        c2 = st.add_calibration("board-b", np.eye(3), [0, 0, 0], {}, created_utc="2025-01-02T00:00:00.000Z")
        c3 = st.add_calibration("board-a", 2 * np.eye(3), b.tolist(), {"note": "after the motor swap"})
        for bad_args, message in [
            (("board-a", np.ones((3, 3)), b, {}), "singular"),
            (("board-a", np.eye(2), b, {}), "3x3"),
            (("board-a", A, [1, 2], {}), "3x3"),
            (("board-a", A, [1, 2, math.nan], {}), "finite"),
            (("board-a", A, b, {"x": object()}), "not JSON"),
            (("board-a", A, b, {"x": math.inf}), "not JSON"),
            (("", A, b, {}), "board id"),
        ]:
            with pytest.raises(CalibrationError, match=message):
                st.add_calibration(*bad_args)
        every = st.calibrations()
        mine = st.calibrations("board-a")
        assert st.calibrations("board-z") == []
    assert [c.id for c in every] == [c3, c2, c1] and [c.id for c in mine] == [c3, c1]
    c = mine[1]
    assert c.board_id == "board-a" and c.created_utc == "2025-01-01T00:00:00.000Z"
    assert c.A.tolist() == A.tolist() and c.b.tolist() == b.tolist()  # exact, not approximately
    assert np.allclose(c.A_inv @ A, np.eye(3))
    assert c.quality == {"rms_ut": 0.41, "n": 600}
    true_field = np.array([[20.0, -5.0, -40.0], [1.0, 2.0, 3.0]])
    assert np.allclose(c.apply(true_field @ A.T + b), true_field)  # undoes eq. 1, B = A m + b


# ------------------------------------------------------------------------------------------ ipin2016


def raw_ipin(campaign: int):
    wifi = np.loadtxt(IPIN / f"measure{campaign}_smartphone_wifi.csv", delimiter=",")
    windows = np.loadtxt(IPIN / f"measure{campaign}_timestamp_id.csv", delimiter=",", dtype=np.int64)
    sens = "measure1_smartphone_sens.csv" if campaign == 1 else "measure2_phone_sens.csv"
    sensors = np.genfromtxt(IPIN / sens, delimiter=",", skip_header=1)
    return wifi, windows, sensors


@needs_ipin
def test_ipin2016_import_counts_locations_and_anchors(tmp_path, main):
    db = tmp_path / "ipin.sqlite"
    assert (
        main(["import", "--format", "ipin2016", "--db", str(db), "--survey", "ipin2016", "--root", str(ROOT)])
        == 0
    )
    with Store.open(db, create=False) as st:
        t = st.load_survey("ipin2016")
    m1, m2 = t.split == "m1", t.split == "m2"
    # 315 places in each campaign; 10 of campaign 2 fall in a gap of its magnetometer log and are left out
    assert m1.sum() == 315 and m2.sum() == 305 and len(t) == 620
    assert t.has_mag.all() and (t.kind == "grid").all()  # grid unless --test-split says otherwise
    # one location per place, shared by both campaigns
    assert set(t.location[m2]) < set(t.location[m1]) and len(set(t.location)) == 315
    assert t.has_location.all()
    places = {int(s) for s in t.seq[m1]}
    gap = {7, 8, 10, 11, 13, 14, 17, 18, 21, 22}
    assert {int(s) - ipin2016.M2_SEQ for s in t.seq[m2]} == places - gap
    assert all(f"m2 place {p}," in t.meta.notes + "," for p in gap)
    assert not places & {0, 1, 23, 33, 74, 103, 183, 264, 273, 320}
    # place_id == PointsMapping.ID: place 2 is ID 2 at (1.2, 0.6)
    i = int(np.flatnonzero(t.seq == 2)[0])
    assert t.xy[i].tolist() == [1.2, 0.6] and t.location[i] == "place2"
    # anchors: the 8 APs detected at most kept places of campaign 1, never chosen on campaign 2
    wifi1, win1, sens1 = raw_ipin(1)
    kept = np.isin(wifi1[:, 0], sorted(places))
    counts = (wifi1[kept, 1:] != -100).sum(axis=0)
    expected = [int(j) + 1 for j in np.lexsort((np.arange(127), -counts))[:8]]
    assert list(t.anchor_ids) == expected == [107, 106, 104, 124, 125, 105, 97, 112]
    wifi2 = raw_ipin(2)[0]
    assert 112 not in np.argsort(-(wifi2[:, 1:] != -100).sum(axis=0), kind="stable")[:8] + 1
    # -100 is not heard; other values are stored as they are
    row = wifi1[wifi1[:, 0] == 2][0, 1:]
    want = [np.nan if row[a - 1] == -100 else row[a - 1] for a in t.anchor_ids]
    assert same(t.rssi_mean[i], np.array(want))
    # the magnetometer: mean of the sensor rows inside the place's windows, ~31 of them (DATASET.md)
    a, d, _ = win1[win1[:, 2] == 2][0]
    inside = (sens1[:, 0] >= a) & (sens1[:, 0] <= d)
    assert t.mag_n[i] == inside.sum()
    assert np.allclose(t.mag_ut[i], sens1[inside, 4:7].mean(axis=0))
    assert np.median(t.mag_n[m1]) == 31 and np.median(t.mag_n[m2]) == 31
    # the imported survey round-trips the generic CSV too
    out, db2 = tmp_path / "ipin.csv", tmp_path / "again.sqlite"
    assert main(["export-csv", "--db", str(db), "--out", str(out)]) == 0
    assert main(["import", "--format", "generic", "--db", str(db2), "--survey", "again", str(out)]) == 0
    with Store.open(db2, create=False) as st:
        assert_same_values(t, st.load_survey("again"))


@needs_ipin
def test_ipin2016_cross_campaign_knn_matches_the_dataset_sanity_number(tmp_path):
    r = datasets.import_ipin2016(
        IPIN, tmp_path / "ipin.sqlite", "all", aps=127, test_split=["m2"], keep_without_mag=True
    )
    assert r.n_points == 630
    with Store.open(tmp_path / "ipin.sqlite", create=False) as st:
        t = st.load_survey("all")
    x = np.nan_to_num(t.rssi_mean, nan=-100.0)
    train, test = t.split == "m1", t.split == "m2"
    assert (t.kind[train] == "grid").all() and (t.kind[test] == "test").all()
    assert train.sum() == test.sum() == 315 and (~t.has_mag).sum() == 10  # kept, with no field reading
    d = ((x[test][:, None, :] - x[train][None, :, :]) ** 2).sum(axis=-1)
    pred = t.xy[train][np.argsort(d, axis=1)[:, :3]].mean(axis=1)
    err = np.hypot(*(pred - t.xy[test]).T).mean()
    assert 1.8 < err < 2.2  # DATASET.md: Wi-Fi kNN(3), m1 -> m2, mean error ~ 2.0 m (2.01 m)


# ---------------------------------------------------------------------------------------------- rtt6


def lab_rows(path: Path) -> list[list[str]]:
    with open(path, newline="", encoding="utf-8-sig") as f:
        return list(csv.reader(f))


@needs_rtt
def test_rtt6_laboratory_import(tmp_path, main):
    db = tmp_path / "rtt.sqlite"
    args = ["import", "--format", "rtt6", "--db", str(db), "--survey", "lab", "--scenario", "laboratory"]
    args += ["--root", str(ROOT)]
    assert main([*args, "--every", "10"]) == 0
    with Store.open(db, create=False) as st:
        t = st.load_survey("lab")
    # anchors: the used APs with the AP_idx positions; AP3 and AP4 are dummies at (0, 0) and measured nothing
    assert t.anchor_ids == (1, 2, 5, 6, 7, 8)
    assert t.anchor_xyz[:, :2].tolist() == [
        [0.495, 15.47],
        [0.495, 20.607],
        [18.135, 20.607],
        [17.359, 14.603],
        [22.874, 19.093],
        [10.325, 21.827],
    ]
    assert sorted(set(t.split)) == [f"c{c}-u{u}" for c in range(1, 6) for u in (1, 2)]
    total = sum(len(lab_rows(f)) - 1 for f in sorted((RTT / "Laboratory").glob("*/*.csv")))
    assert total == 10380
    assert abs(len(t) - total / 10) <= 10
    # one raw row against its point: seq = circle * 10**6 + phone * 10**5 + row
    rows = lab_rows(RTT / "Laboratory" / "2" / "224.csv")
    h = rows[0]
    raw = rows[1 + 30]
    i = int(np.flatnonzero(t.seq == 2_000_000 + 2 * 100_000 + 30)[0])
    assert t.xy[i].tolist() == [
        float(raw[h.index("M1 Ground Truth_x")]),
        float(raw[h.index("M1 Ground Truth_y")]),
    ]
    assert t.mag_ut[i].tolist() == [float(raw[h.index(c)]) for c in ("MagX", "MagY", "MagZ")]
    rss = [float(raw[h.index(f"AP{k} RSS (dBm)")]) for k in t.anchor_ids]
    assert same(t.rssi_mean[i], np.array([np.nan if v == 0 else v for v in rss]))  # 0 = no measurement
    assert t.split[i] == "c2-u2" and t.kind[i] == "grid"
    assert (t.rssi_n <= 1).all() and (np.isnan(t.rssi_mean) == (t.rssi_n == 0)).all()
    assert np.isnan(t.rssi_mean).any()
    # locations: the 1 m tile of the ground truth
    assert t.location.tolist() == [f"tile{math.floor(x)},{math.floor(y)}" for x, y in t.xy]
    tiles = np.floor(t.xy).astype(int)
    for loc in set(t.location):
        assert len({tuple(v) for v in tiles[t.location == loc]}) == 1
    assert len(set(t.location)) < len(t) / 10  # circles and phones revisit the same spots
    assert "True Distance columns are not read" in t.meta.notes


@needs_rtt
def test_rtt6_reads_no_true_distance_column(tmp_path):
    src = RTT / "Laboratory"
    header = lab_rows(src / "1" / "113.csv")[0]
    cols = rtt6.columns(header, [1, 2, 3, 4, 5, 6, 7, 8], "113.csv")
    picked = [header[i] for i in cols.indexes()]
    assert not [c for c in picked if "True Distance" in c or "RTT" in c]
    assert set(picked) == {f"AP{k} RSS (dBm)" for k in range(1, 9)} | {
        "MagX",
        "MagY",
        "MagZ",
        "M1 Ground Truth_x",
        "M1 Ground Truth_y",
        "user",
    }
    # a copy of circle 1 with every True Distance cell scrambled imports to the very same survey
    scen = tmp_path / "rtt" / "Laboratory"
    (scen / "1").mkdir(parents=True)
    shutil.copy(src / "AP_idx_Laboratory.csv", scen)
    scrambled = tmp_path / "scrambled" / "Laboratory"
    (scrambled / "1").mkdir(parents=True)
    shutil.copy(src / "AP_idx_Laboratory.csv", scrambled)
    for name in ("113.csv", "124.csv"):
        rows = lab_rows(src / "1" / name)[:301]
        with open(scen / "1" / name, "w", newline="") as f:
            csv.writer(f).writerows(rows)
        td = [j for j, c in enumerate(rows[0]) if "True Distance" in c]
        assert len(td) == 8
        for r in rows[1:]:
            for j in td:
                r[j] = "not a number"
        with open(scrambled / "1" / name, "w", newline="") as f:
            csv.writer(f).writerows(rows)
    a = rtt6.read(tmp_path / "rtt", "Laboratory", every=3)
    b = rtt6.read(tmp_path / "scrambled", "Laboratory", every=3)
    assert len(a.points) == 200 and a.points == b.points and a.anchors == b.anchors


@needs_rtt
def test_rtt6_subsampling_and_the_string_ground_truth(tmp_path):
    lab = rtt6.read(RTT, "Laboratory", max_rows=7, every=2)
    assert len(lab.points) == 10 * 7
    assert [p.seq for p in lab.points[:3]] == [1_100_000, 1_100_002, 1_100_004]
    if (RTT / "Conference Room").is_dir():
        conf = rtt6.read(RTT, "conference-room", max_rows=3)  # "[x, y]" strings, 8 used APs
        assert [a["id"] for a in conf.anchors] == list(range(1, 9))
        raw = lab_rows(RTT / "Conference Room" / "1" / "113.csv")[1]
        assert (conf.points[0].x, conf.points[0].y) == (21.9101, 13.464457) and raw[
            -1
        ] == "[21.9101, 13.464457]"
    with pytest.raises(DatasetError, match="no rtt6 scenario 'Office'"):
        rtt6.read(RTT, "Office")
