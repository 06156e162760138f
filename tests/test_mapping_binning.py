"""From a drive's samples to a survey (magfuse.mapping.drive, .binning, `magfuse map bin`)."""

import numpy as np
import pytest

from magfuse import cli
from magfuse.learn.dataset import Dataset
from magfuse.mapping.binning import bin_samples, to_records
from magfuse.mapping.drive import DriveError, DriveSamples
from magfuse.store import Store


def _drive(**over) -> DriveSamples:
    """Two anchors; samples in cell (0, 0) and (1, 0) of 0.2 m cells (one RSSI sample near their border, one
    overflowed reading), and one cell (2, 0) with RSSI but no magnetometer reading."""
    kw = dict(
        anchor_ids=(7, 9),
        anchor_xyz=[[0.0, 0.0, 0.0], [np.nan, np.nan, np.nan]],
        rssi_t_s=[0.0, 0.1, 0.2, 0.3, 0.4, 0.5],
        rssi_xy=[[0.05, 0.05], [0.15, 0.1], [0.1, 0.1], [0.25, 0.1], [0.21, 0.1], [0.5, 0.1]],
        rssi_heading_deg=[350.0, 10.0, 0.0, 90.0, 90.0, 90.0],
        rssi_anchor=[7, 7, 9, 7, 7, 9],
        rssi_dbm=[-50, -54, -70, -60, -62, -80],
        mag_t_s=[0.05, 0.15, 0.3, 0.35],
        mag_xy=[[0.1, 0.1], [0.1, 0.1], [0.3, 0.1], [0.3, 0.1]],
        mag_heading_deg=[0.0, 90.0, 90.0, 90.0],
        mag_ut=[[20.0, 0.0, -40.0], [0.0, -20.0, -40.0], [np.nan, np.nan, np.nan], [1.0, 2.0, 3.0]],
        mag_calibrated=[True, True, True, True],
        mag_world_frame=[False, False, False, False],
        gain_code=1,
        source="hand-made",
    )
    kw.update(over)
    return DriveSamples(**kw)


def test_bins_average_each_anchor_and_the_field_per_cell():
    cm = bin_samples(_drive(), 0.2, "bin", frame="sensor")
    assert cm.ij.tolist() == [[0, 0], [1, 0]]
    assert cm.xy.tolist() == [[0.1, 0.1], [0.3, 0.1]]
    assert cm.rssi_mean[0].tolist() == [-52.0, -70.0] and cm.rssi_n[0].tolist() == [2, 1]
    assert cm.rssi_spread[0, 0] == pytest.approx(np.std([-50, -54], ddof=1))
    assert cm.rssi_mean[1, 0] == -61.0 and np.isnan(cm.rssi_mean[1, 1]) and cm.rssi_n[1, 1] == 0
    assert cm.mag_ut[0].tolist() == [10.0, -10.0, -40.0] and cm.mag_n.tolist() == [2, 1]
    assert cm.mag_ut[1].tolist() == [1.0, 2.0, 3.0] and cm.mag_overflow.tolist() == [False, True]
    h = np.radians([350.0, 10.0, 0.0, 0.0, 90.0])  # the circular mean of the cell's five samples
    assert cm.heading_deg[0] == pytest.approx(np.degrees(np.arctan2(np.sin(h).sum(), np.cos(h).sum())))
    assert cm.t_ms.tolist() == [200, 100]  # cell (2, 0), with no magnetometer reading, is not kept


def test_the_world_frame_turns_each_reading_by_its_own_heading():
    cm = bin_samples(_drive(), 0.2, "bin", frame="world")
    # (20, 0) at heading 0 and (0, -20) at heading 90 are the same plan-frame vector (20, 0)
    assert cm.mag_ut[0] == pytest.approx([20.0, 0.0, -40.0]) and cm.mag_spread_ut[0] == pytest.approx(
        [0, 0, 0]
    )
    with pytest.raises(DriveError, match="uncalibrated"):
        bin_samples(_drive(mag_calibrated=[True, False, True, True]), 0.2, frame="world")


def test_the_distance_mean_filter_takes_every_sample_within_its_radius():
    cm = bin_samples(_drive(), 0.2, "distance-mean", radius_m=0.12, frame="sensor")
    # around (0.1, 0.1): the four samples of cell (0, 0) and the one at (0.21, 0.1); around (0.3, 0.1):
    # (0.25, 0.1) and (0.21, 0.1)
    assert cm.rssi_mean[0, 0] == pytest.approx(np.mean([-50, -54, -62]))
    assert cm.rssi_mean[1, 0] == pytest.approx(-61.0) and cm.rssi_n[1].tolist() == [2, 0]
    assert cm.mag_ut[0] == pytest.approx([10.0, -10.0, -40.0])  # (0.3, 0.1) is 0.2 m away
    assert cm.radius_m == 0.12


def test_a_survey_every_verb_reads(tmp_path):
    recs = to_records(bin_samples(_drive(), 0.2, frame="world", min_samples=1))
    assert recs[1].mag.mean_ut == pytest.approx((-2.0, 1.0, 3.0))  # (1, 2) at heading 90
    assert [r.seq for r in recs] == [0, 1] and recs[0].mag.world_frame and recs[0].mag.calibrated
    assert recs[0].rssi[0].n_heard == 2 and recs[1].rssi[1].n_heard == 0
    with Store.open(tmp_path / "s.sqlite") as st:
        sid = st.import_survey("m", "0" * 64, [{"id": 7}, {"id": 9}], recs)
        t = st.load_survey(sid)
    assert t.rssi_mean[0].tolist() == [-52.0, -70.0] and t.heading_deg[1] == pytest.approx(90.0)
    assert bool(t.mag_world_frame[0]) and bool(t.mag_overflow[1]) and t.has_mag.all()
    assert bin_samples(_drive(), 0.2, min_samples=5).ij.tolist() == [[0, 0]]  # 5 samples; (1, 0) has 4


def test_a_drive_file_round_trips_and_a_foreign_file_is_refused(tmp_path):
    d = _drive()
    d.save(tmp_path / "d.npz")
    back = DriveSamples.load(tmp_path / "d.npz")
    assert back.anchor_ids == d.anchor_ids and back.gain_code == 1 and back.source == "hand-made"
    np.testing.assert_array_equal(back.mag_ut, d.mag_ut)
    np.testing.assert_array_equal(back.rssi_dbm, d.rssi_dbm)
    (tmp_path / "x.npz").write_text("not a drive")
    with pytest.raises(DriveError, match="is not a drive file"):
        DriveSamples.load(tmp_path / "x.npz")
    with pytest.raises(ValueError, match="anchor 3"):
        _drive(rssi_anchor=[7, 7, 3, 7, 7, 9])
    with pytest.raises(ValueError, match="mag_heading_deg has 3 values for 4 samples"):
        _drive(mag_heading_deg=[0.0, 0.0, 0.0])


def test_the_verb_offers_the_simulated_patterns():
    from magfuse.mapping import cli as map_cli
    from magfuse.mapping import simdrive

    assert map_cli.PATTERNS == simdrive.PATTERNS


def test_map_bin_from_the_simulator_makes_a_survey_train_and_export_take(tmp_path, capsys):
    db = tmp_path / "s.sqlite"
    argv = ["map", "bin", "--db", str(db), "--survey", "room-drive", "--from-sim", "room", "--spacing", "0.6"]
    assert cli.main([*argv, "--speed", "0.8", "--cell", "0.3", "--save-drive", str(tmp_path / "d.npz")]) == 0
    assert "room-drive:" in capsys.readouterr().out
    d = DriveSamples.load(tmp_path / "d.npz")
    assert d.n_rssi > 1000 and d.n_mag > 100 and d.frame == "site"
    data = Dataset.from_store(db, "room-drive")
    assert len(data.xy) > 50 and data.mag is not None and not np.isnan(data.mag).any()
    with Store.open(db, create=False) as st:
        info = st.survey_info("room-drive")
    assert info.notes.startswith("frame: site\nmap: rule bin, cell 0.3 m, magnetic frame world")
    model = tmp_path / "m.json"
    train = ["train", "--db", str(db), "--split", "every-second", "--method", "mlp-lm", "--hidden", "4"]
    assert cli.main([*train, "--restarts", "1", "--out", str(model)]) == 0
    assert (
        cli.main(["export", "--model", str(model), "--format", "int8", "--out", str(tmp_path / "m.bin")]) == 0
    )
    # the same drive again, into a second survey with the distance-mean filter and IDW densification
    again = ["map", "bin", "--db", str(db), "--survey", "dense", "--drive", str(tmp_path / "d.npz")]
    assert cli.main([*again, "--rule", "distance-mean", "--densify", "idw", "--scenario", "room"]) == 0
    assert "more predicted by idw" in capsys.readouterr().out
    with Store.open(db, create=False) as st:
        t = st.load_survey("dense")
    assert set(t.split) == {"measured", "idw"} and (t.split == "idw").sum() > 0
    assert len(t) > len(data.xy)


@pytest.mark.parametrize(
    "extra, says",
    [
        (["--cell", "0.5"], "--cell must be 0.1..0.4 m"),
        (["--speed", "3"], "--speed must be a finite number in 0.2..1"),
        (["--radius", "0"], "--radius must be"),
        (["--min-samples", "0"], "--min-samples must be a whole number"),
        (["--control", "c.csv"], "a simulated drive is in the site frame"),
    ],
)
def test_map_bin_refuses_bad_input_in_one_sentence_and_writes_nothing(tmp_path, capsys, extra, says):
    argv = ["map", "bin", "--db", str(tmp_path / "s.sqlite"), "--survey", "x", "--from-sim", "room", *extra]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert says in err and err.count("\n") == 1
    assert list(tmp_path.iterdir()) == []


def test_map_bin_refuses_a_survey_name_taken_and_a_site_drive_with_control_points(tmp_path, capsys):
    db = tmp_path / "s.sqlite"
    _drive().save(tmp_path / "d.npz")
    base = ["map", "bin", "--db", str(db), "--drive", str(tmp_path / "d.npz")]
    assert cli.main([*base, "--survey", "a", "--frame", "sensor"]) == 0
    assert cli.main([*base, "--survey", "a", "--frame", "sensor"]) == 2
    assert "already holds a survey named 'a'" in capsys.readouterr().err
    ctl = tmp_path / "c.csv"
    ctl.write_text("local_x,local_y,site_x,site_y\n0,0,1,1\n1,0,2,1\n")
    assert cli.main([*base, "--survey", "b", "--frame", "sensor", "--control", str(ctl)]) == 2
    assert "in the site frame already" in capsys.readouterr().err
    with Store.open(db, create=False) as st:
        assert [s.name for s in st.surveys()] == ["a"]


def test_a_local_drive_is_binned_in_the_site_frame_its_control_points_give(tmp_path, capsys):
    _drive(frame="local").save(tmp_path / "d.npz")
    ctl = tmp_path / "c.csv"  # site = local turned by 90 degrees, then shifted by (5, 1)
    ctl.write_text("local_x,local_y,site_x,site_y\n0,0,5,1\n2,0,5,3\n0,2,3,1\n")
    db = tmp_path / "s.sqlite"
    argv = ["map", "bin", "--db", str(db), "--survey", "s", "--drive", str(tmp_path / "d.npz")]
    assert cli.main([*argv, "--control", str(ctl), "--cell", "0.1"]) == 0
    assert "rotation 90.0000 deg" in capsys.readouterr().out
    with Store.open(db, create=False) as st:
        t = st.load_survey("s")
    assert t.meta.notes.startswith("frame: site (from local by helmert scale=1.0")
    # local (0.1, 0.1) .. (0.5, 0.1) lie at site x = 5 - 0.1 = 4.9, y = 1.1 .. 1.5 (cell centres)
    assert np.all((t.xy[:, 0] > 4.8) & (t.xy[:, 0] < 5.0)) and t.xy[:, 1].min() > 1.0
