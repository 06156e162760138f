"""Scanned-AP features (seed 001's RCI and SFE), the not-heard and train-only rules, AP selection by
permutation importance, and the floor classifier (docs/scan.md)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import IPIN, needs_ipin

from magfuse.errors import UserError
from magfuse.learn.apselect import most_heard, pfi_select, selection_option
from magfuse.learn.floors import FloorClassifier
from magfuse.learn.registry import Sweep
from magfuse.learn.scan import ScanData
from magfuse.learn.scaneval import fold_aps, run_scan
from magfuse.learn.scanfeat import NOT_HEARD, ScanEncoder
from magfuse.learn.splits import make_splits

NAN = np.nan


def tiny() -> ScanData:
    """Three scans of four APs (channels 1, 6, 6, 11); the last AP is heard only in the third scan."""
    return ScanData(
        name="tiny",
        xy=[[0, 0], [1, 0], [2, 0]],
        floor=[0, 0, 0],
        location=["a", "b", "c"],
        rssi=[
            [-40, -60, NAN, NAN],
            [-50, NAN, -70, NAN],
            [NAN, NAN, NAN, -55],
        ],
        bssids=["aa", "bb", "cc", "dd"],
        channel=[1, 6, 6, 11],
    )


def test_rci_and_sfe_of_a_hand_made_scan_set():
    d = tiny()
    enc = ScanEncoder.fit(d.rows([0, 1]), "rci+sfe")  # dd is never heard in training
    assert enc.bssids.tolist() == ["aa", "bb", "cc"]
    assert enc.names == [
        *("dBm_aa", "dBm_bb", "dBm_cc", "CH_aa", "CH_bb", "CH_cc"),
        *("dB_min", "dB_max", "dB_mean", "dB_std", "AP_min", "AP_max", "n_aps"),
        *("CH_min", "CH_max", "n_channels", "CH_most", "CH_least"),
    ]
    X = enc.transform(d)
    f = NOT_HEARD
    # scan 0: aa -40 (ch 1), bb -60 (ch 6): min -60 (bb, col 1, ch 6), max -40 (aa, col 0, ch 1),
    # mean -50, std 10, 2 APs on 2 channels, each channel once: most and least frequent the lower, 1
    assert X[0].tolist() == [-40, -60, f, 1, 6, 0, -60, -40, -50, 10, 1, 0, 2, 6, 1, 2, 1, 1]
    # scan 1: aa -50 (ch 1), cc -70 (ch 6)
    assert X[1].tolist() == [-50, f, -70, 1, 0, 6, -70, -50, -60, 10, 2, 0, 2, 6, 1, 2, 1, 1]
    # scan 2 heard only dd, which training never heard: as a scan that heard nothing
    assert X[2].tolist() == [f, f, f, 0, 0, 0, f, f, f, 0, -1, -1, 0, 0, 0, 0, 0, 0]


def test_dbm_is_rci_without_its_channels():
    d = tiny()
    enc = ScanEncoder.fit(d, "dbm")
    assert enc.names == ["dBm_aa", "dBm_bb", "dBm_cc", "dBm_dd"]
    f = NOT_HEARD
    assert enc.transform(d).tolist() == [[-40, -60, f, f], [-50, f, -70, f], [f, f, f, -55]]


def test_sfe_channel_counts_and_ties():
    d = ScanData(
        name="t",
        xy=[[0, 0]],
        floor=[0],
        location=["a"],
        rssi=[[-70, -50, -50, -80]],
        bssids=["a", "b", "c", "d"],
        channel=[11, 6, 6, 1],
    )
    X = ScanEncoder.fit(d, "sfe").transform(d)[0]
    # min -80 (d, col 3, ch 1); max -50: a tie of b and c goes to the first column, b (col 1, ch 6);
    # mean -62.5, std sqrt(((7.5)^2 + 12.5^2 * 2 + 17.5^2) / 4); channel 6 twice, 1 and 11 once
    std = np.sqrt((7.5**2 + 2 * 12.5**2 + 17.5**2) / 4)
    assert X.tolist() == pytest.approx([-80, -50, -62.5, std, 3, 1, 4, 1, 6, 3, 6, 1])


def test_train_only_aps_are_not_heard_in_test_and_test_only_aps_ignored():
    train = ScanData("tr", [[0, 0], [1, 1]], [0, 0], ["a", "b"], [[-40, -60], [-45, NAN]], ["x", "y"], [1, 6])
    # the test data lists its APs in another order, lacks y altogether, and hears z that training never did
    test = ScanData("te", [[2, 2]], [0], ["c"], [[-30, -41]], ["z", "x"], [11, 1])
    enc = ScanEncoder.fit(train, "rci+sfe")
    X = enc.transform(test)[0]
    names = enc.names
    assert X[names.index("dBm_x")] == -41 and X[names.index("dBm_y")] == NOT_HEARD
    assert X[names.index("CH_y")] == 0
    # z (-30 dBm, stronger than x) takes no part in the statistics
    assert X[names.index("dB_max")] == -41 and X[names.index("n_aps")] == 1
    assert "dBm_z" not in names


def test_no_channel_columns_where_the_data_has_no_channels():
    d = ScanData("n", [[0, 0]], [0], ["a"], [[-40, -60]], ["x", "y"], [0, 0])
    enc = ScanEncoder.fit(d, "rci+sfe")
    assert enc.names == [
        "dBm_x",
        "dBm_y",
        "dB_min",
        "dB_max",
        "dB_mean",
        "dB_std",
        "AP_min",
        "AP_max",
        "n_aps",
    ]


def test_bad_inputs_are_one_sentence():
    with pytest.raises(UserError, match="unknown scan feature set"):
        ScanEncoder.fit(tiny(), "rssi")
    with pytest.raises(UserError, match="pfi:K"):
        selection_option("pfi:0")
    with pytest.raises(UserError, match="names an AP twice"):
        ScanData("d", [[0, 0]], [0], ["a"], [[-40, -50]], ["x", "x"], [1, 1])


def planted(n_side: int = 12, seed: int = 3) -> ScanData:
    """A 12 x 12 m grid, 10 APs: 'ramp' falls with x (informative), the rest random noise, heard everywhere;
    'rare' heard at few points."""
    rng = np.random.default_rng(seed)
    g = np.arange(n_side, dtype=float)
    xy = np.array([(x, y) for x in g for y in g])
    n = len(xy)
    rssi = rng.uniform(-90, -40, size=(n, 10))
    rssi[:, 4] = -40 - 4.0 * xy[:, 0]  # 'ramp': position along x
    rssi[rng.random(n) > 0.1, 9] = NAN  # 'rare'
    names = [f"ap{j}" for j in range(10)]
    names[4], names[9] = "ramp", "rare"
    return ScanData("planted", xy, np.zeros(n), [f"p{i}" for i in range(n)], rssi, names, [1] * 10)


def test_pfi_picks_the_planted_informative_ap():
    d = planted()
    keep, imp = pfi_select(d, 1, method="rf", seed=0)
    assert keep == ["ramp"]
    assert imp["ramp"] > 1.0 > max(v for b, v in imp.items() if b != "ramp")  # metres of error added
    # most-heard ranks by count alone: 'rare' last, the planted AP no better than noise
    assert most_heard(d, 10)[-1] == "rare"


def test_pfi_chooses_on_training_scans_only():
    d = planted()
    plan = make_splits("blocks:4:3", d.kind, d.xy, d.location, seed=0)
    aps = fold_aps(d, plan, "pfi:2", seed=0)
    assert all(a is not None and "ramp" in a for a in aps)
    r = run_scan(d, "rci", "wknn", plan, seed=0, aps=aps, selection="pfi:2")
    assert [len(a) for a in r.aps] == [2, 2, 2] and sorted(r.rows.tolist()) == list(range(len(d)))


def two_floors(seed: int = 1) -> ScanData:
    """The same 8 x 8 grid on floors 0 and 1; APs 0-2 on floor 0 and 3-5 on floor 1, each heard 20 dB
    weaker through the slab, the far floor's APs often missed."""
    rng = np.random.default_rng(seed)
    g = np.arange(8, dtype=float)
    xy = np.array([(x, y) for x in g for y in g] * 2)
    floor = np.repeat([0, 1], 64)
    ap_xy = np.array([[0, 0], [7, 0], [3, 7]] * 2, dtype=float)
    ap_floor = np.repeat([0, 1], 3)
    dist = np.linalg.norm(xy[:, None, :] - ap_xy[None, :, :], axis=2)
    rssi = -40 - 20 * np.log10(1 + dist) - 20 * (floor[:, None] != ap_floor[None, :])
    rssi = rssi + rng.normal(0, 3, rssi.shape)
    rssi[rssi < -85] = NAN
    loc = [f"f{f}-{x:g},{y:g}" for f, (x, y) in zip(floor, xy, strict=True)]
    return ScanData("two", xy, floor, loc, rssi, [f"ap{j}" for j in range(6)], [1, 6, 11] * 2)


def test_floor_classifier_on_a_synthetic_two_floor_set():
    d = two_floors()
    plan = make_splits("blocks:3:3", d.kind, d.xy, d.location, seed=0)
    r = run_scan(d, "rci", "knn", plan, seed=0, sweep=Sweep((5,), 1))
    assert r.floor_accuracy > 0.95
    assert set(np.unique(r.floor_pred)) == {0, 1}
    # location-disjoint: every test scan's tile (both floors) held out of its model's training
    for s in plan.splits:
        assert not set(d.location[s.train]) & set(d.location[s.test])
    # the classifier alone, trained on floor 0 and 1 rows, is not answering one floor for everything
    clf = FloorClassifier(seed=0).fit(np.nan_to_num(d.rssi, nan=NOT_HEARD), d.floor)
    assert (clf.predict(np.nan_to_num(d.rssi, nan=NOT_HEARD)) == d.floor).all()


def test_one_floor_is_always_that_floor():
    clf = FloorClassifier().fit(np.zeros((3, 2)), [2, 2, 2])
    assert clf.predict(np.ones((4, 2))).tolist() == [2, 2, 2, 2]


@needs_ipin
def test_ipin2016_scans():
    d = ScanData.from_ipin2016(IPIN)
    assert d.rssi.shape == (630, 127) and set(d.split.tolist()) == {"m1", "m2"}
    assert (d.floor == 0).all() and (d.channel == 0).all()
    # -100 (not detected) became NaN; every kept scan heard some AP; both campaigns of a place share it
    assert not (d.rssi == -100).any() and np.isfinite(d.rssi).any(axis=1).all()
    assert len(np.unique(d.location)) == 315


def test_scans_of_a_stored_survey_are_scan_data(tmp_path):
    from magfuse.records import PointRecord
    from magfuse.store import Store

    db = tmp_path / "s.sqlite"
    aa, bb = bytes.fromhex("0a0000000001"), bytes.fromhex("0a0000000002")
    with Store.open(db) as st:
        sid = st.create_or_resume_survey("f1", "0" * 64, [1])
        st.add_point(
            sid, PointRecord(0, "grid", 1.0, 2.0), {"aps": [(aa, 6, -50)], "n_seen": 1, "t_ms": 9}, 1
        )
        scan = {"aps": [(aa, 6, -61), (bb, 11, -70)], "n_seen": 2, "t_ms": 9}
        st.add_point(sid, PointRecord(1, "grid", 3.0, 2.0), scan, 1)
        st.create_or_resume_survey("plain", "1" * 64, [1])
    d = ScanData.from_store(db, "f1")
    assert d.bssids.tolist() == ["0a:00:00:00:00:01", "0a:00:00:00:00:02"] and d.channel.tolist() == [6, 11]
    np.testing.assert_array_equal(d.rssi, [[-50, NAN], [-61, -70]])
    assert d.floor.tolist() == [1, 1] and d.xy.tolist() == [[1, 2], [3, 2]]
    X = ScanEncoder.fit(d, "rci").transform(d)
    assert X.tolist() == [[-50, NOT_HEARD, 6, 0], [-61, -70, 6, 11]]
    with pytest.raises(UserError, match="has no Wi-Fi scans"):
        ScanData.from_store(db, "plain")
