"""`magfuse train --tracks --compass`: the node's compass fitted from training data (magfuse.compasstrain,
magfuse.compasstrack.fit), its heap reserved in the board's budget, shipped by `magfuse export` (artifact
version 9); `magfuse sim-tracks` writes the training walks. World seed 0, walk seeds 1000.., survey every
second grid point of the simulated room (its test half never read)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from magfuse import cli
from magfuse import compasstrack as ct
from magfuse.compasstrain import survey_part
from magfuse.fw import mlpq, sampling, trackcompass, trackheap
from magfuse.learn import budget
from magfuse.learn.dataset import Dataset
from magfuse.learn.registry import Context
from magfuse.learn.splits import make_splits
from magfuse.learn.tracks import Head
from magfuse.records import from_fingerprint
from magfuse.sim import World, load_scenario
from magfuse.store import Store
from magfuse.tracking import training_tracks
from magfuse.train import train

HEADING_DEG = 90.0  # the survey's heading: the sensor frame is not the plan frame
FAST = ["--method", "mlp-lm", "--hidden", "6", "--restarts", "1", "--split", "every-second"]


def _store(
    db, name: str, world_frame: bool, heading_deg: float = HEADING_DEG, calibrated: bool = True
) -> None:
    """The simulated room's grid surveyed at heading_deg as a calibrated node stores it: the field turned
    into the plan frame by the robot's heading (world_frame) or in the sensor frame with the plan's heading
    (or, not calibrated, the raw field), the raw samples kept (the firmware's own statistics:
    sampling.anchor_record, mag_record)."""
    scn = load_scenario("room")
    world = World(scn, 0)
    xy = world.grid_points()[::2]
    s = world.survey(xy, heading=np.radians(heading_deg))
    m_inv = np.linalg.inv(np.array(scn.robot.soft_iron, dtype=float))
    cal = sampling.calibration([float(v) for v in m_inv.ravel()], [float(v) for v in scn.robot.hard_iron_ut])
    rot = sampling.cos_sin_cdeg(round(100 * heading_deg) % 36000) if world_frame else None
    recs = []
    for i in range(len(s.xy)):
        anchors = [
            sampling.anchor_record(a, [int(v) for v in s.rssi[i, j] if not np.isnan(v)])
            for j, a in enumerate(scn.anchor_ids)
        ]
        raw = [(int(c[0]), int(c[1]), int(c[2])) for c in s.mag_counts[i]]
        fp = {
            "point_seq": i,
            "t_ms": 1000,
            "anchors": anchors,
            "mag": sampling.mag_record(raw, s.gain_code, cal, rot)
            if calibrated
            else sampling.mag_record(raw, s.gain_code),
        }
        recs.append(from_fingerprint(fp, i, "grid", float(xy[i, 0]), float(xy[i, 1]), heading_deg))
    with Store.open(db) as st:
        sid = st.create_or_resume_survey(name, "0" * 64, scn.anchors)
        st.add_points(sid, recs)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("compass")
    db = tmp / "s.sqlite"
    _store(db, "room", world_frame=True)
    walks = tmp / "walks.csv"
    argv = ["sim-tracks", "--scenario", "room", "--walks", "3", "--duration", "30", "--out", str(walks)]
    assert cli.main(argv) == 0
    return tmp, db, walks


def test_sim_tracks_writes_the_columns_the_compass_needs(data):
    _, _, walks = data
    header = walks.read_text().splitlines()[0].split(",")
    assert {"bx", "by", "bz", "heading_deg", "t", "track", "kind"} <= set(header)
    from magfuse.datasets import generic

    imp, tracks = generic.read_tracks(walks)
    assert len({t for t, _ in tracks.values()}) == 3 and all(p.kind == "grid" for p in imp.points)
    assert all(p.heading_deg is not None and p.mag is not None for p in imp.points)


def test_train_fits_the_compass_as_compasstrack_does_and_export_ships_it(data, tmp_path, capsys):
    _, db, walks = data
    out = tmp_path / "m.json"
    argv = ["train", "--db", str(db), *FAST, "--tracks", str(walks), "--compass", "--out", str(out)]
    assert cli.main(argv) == 0
    printed = capsys.readouterr().out
    line = [ln for ln in printed.splitlines() if ln.startswith("compass: ")]
    assert len(line) == 1 and "training points" in line[0] and "raw samples" in line[0]
    b = json.loads(out.read_text())
    c = b["track"]["compass"]
    assert "compass's ref from" in b["report"]["track_fitted"]

    # the same fit by hand, on the same rows: the training rows' field and samples, the training walks
    d = Dataset.from_store(db, "room")
    plan = make_splits("every-second", d.kind, d.xy, d.location, d.split, 0)
    rows = plan.splits[0].train
    with Store.open(db, create=False) as st:
        t = st.load_survey("room", samples=True)
    from magfuse.sim.magnetic import counts_to_ut

    ref = ct.reference_rad(t.mag_ut[rows])  # stored in the plan frame (world_frame)
    still = ct.still_ut(counts_to_ut(t.mag_counts[rows], int(t.mag_gain[0])))
    from magfuse.learn.bundle import load_bundle

    _, model, scaler = load_bundle(out)
    tz, txy, tr, tmag = training_tracks(walks, b, scaler, compass=True)
    assert tmag is not None
    z = scaler.transform(d.features(b["feature_set"])[rows])
    from magfuse.learn.ensemble import validation_residuals

    held = validation_residuals(model, z, d.xy[rows])  # None: the loaded model keeps no held-out part
    head = Head.of(model, b["report"]["error_cov_m2"])
    p, v, _ = ct.fit(head, z, d.xy[rows], held, tz, txy, tr, tmag, ref, still)
    assert c == ct.section(ref, v, still)
    assert v == pytest.approx(ct.mean_speed(txy, tr)) and 0.2 < v < 0.6
    assert 0.05 < c["still_ut"] < 1.0
    # the filter's parameters: a position head's do not depend on the held-out rows (they calibrate a cells
    # head's temperature only), which the loaded model does not keep
    assert held is None and head.spec is None
    assert {k: v for k, v in b["track"].items() if k != "compass"} == p

    art = tmp_path / "m.mfq"
    assert cli.main(["export", "--model", str(out), "--format", "int8", "--out", str(art)]) == 0
    m = mlpq.Model(art.read_bytes())
    assert m.version == trackcompass.VERSION == 9
    assert tuple(m.track[10]) == ct.integers(c["ref_rad"], c["v_mps"], c["still_ut"])

    # evaluate --tracks feeds the bundle's compass to the filter, as the node does without SET_ODOMETRY
    test = tmp_path / "test.csv"
    argv = ["sim-tracks", "--scenario", "room", "--walks", "2", "--duration", "20", "--kind", "test"]
    assert cli.main([*argv, "--walk-seed", "100", "--out", str(test)]) == 0
    capsys.readouterr()
    assert (
        cli.main(["evaluate", "--model", str(out), "--tracks", str(test), "--out", str(tmp_path / "ev")]) == 0
    )
    assert "fed its compass's displacement" in capsys.readouterr().out
    from magfuse.tracking import read

    td, ttr = read(test)
    rows = np.flatnonzero(td.kind == "test")
    tz2 = scaler.transform(td.features(b["feature_set"]))
    heading = np.array([float(r.split(",")[-4]) for r in test.read_text().splitlines()[1:]])
    from magfuse.sim.magnetic import to_body

    odo = ct.displacements(to_body(td.mag, np.radians(heading)), ttr, c["ref_rad"], c["v_mps"], c["still_ut"])
    from magfuse.learn import tracks as tk

    ev = tk.evaluate(head, b["track"], tz2, td.xy, ttr, rows, odo=odo)
    got = json.loads((tmp_path / "ev" / "tracks.json").read_text())
    assert got["filtered"]["mae"] == pytest.approx(ev.filtered["mae"])
    plain = tk.evaluate(head, b["track"], tz2, td.xy, ttr, rows)
    assert plain.filtered["mae"] != pytest.approx(ev.filtered["mae"])


def test_the_sensor_frame_survey_gives_the_same_reference(data, tmp_path):
    """A calibrated node given no heading stores the sensor-frame field: turned by the plan's heading, it
    gives the reference the world-frame survey gives (up to the node's rounding)."""
    _, db, _ = data
    db2 = tmp_path / "sensor.sqlite"
    _store(db2, "room", world_frame=False)
    with Store.open(db, create=False) as st:
        a = st.load_survey("room", samples=True)
    with Store.open(db2, create=False) as st:
        b = st.load_survey("room", samples=True)
    assert b.mag_calibrated.all() and not b.mag_world_frame.any() and a.mag_world_frame.all()
    rows = np.arange(len(a.seq))
    pa, pb = survey_part(a, rows), survey_part(b, rows)
    assert pa.ref_rad == pytest.approx(pb.ref_rad, abs=1e-5) and pa.still_ut == pb.still_ut
    # in the sensor frame, without the heading, it would be 90 degrees off
    assert abs(ct.wrap(ct.reference_rad(b.mag_ut) - pa.ref_rad) + np.pi / 2) < 0.01


def test_the_budget_with_the_compass_is_smaller_by_its_heap(data):
    plain = Context(None, "rssi+bxbybz")
    with_compass = Context(None, "rssi+bxbybz", reserve_bytes=budget.compass_reserve(True))
    gap = budget.model_budget(plain) - budget.model_budget(with_compass)
    assert (
        gap == trackheap.compass_bytes(True) == trackheap.COMPASS_CODE_BYTES + trackheap.COMPASS_STATE_BYTES
    )
    assert budget.compass_reserve(False) == 0


def test_train_reserves_the_compass_in_the_models_budget(data, monkeypatch, tmp_path):
    """train(..., compass=...) fits its method in a Context whose budget is the compass's heap smaller."""
    _, db, walks = data
    from magfuse.learn import methods

    seen = []
    real = methods.fit

    def spy(method, ctx, z, y):
        seen.append(budget.model_budget(ctx))
        return real(method, ctx, z, y)

    monkeypatch.setattr(methods, "fit", spy)
    d = Dataset.from_store(db, "room")
    plan = make_splits("every-second", d.kind, d.xy, d.location, d.split, 0)
    with Store.open(db, create=False) as st:
        part = survey_part(st.load_survey("room", samples=True), plan.splits[0].train)
    from magfuse.learn.registry import Sweep

    train(d, "rssi+bxbybz", "mlp-lm", plan, 0, Sweep((4,), 1), tracks=walks)
    train(d, "rssi+bxbybz", "mlp-lm", plan, 0, Sweep((4,), 1), tracks=walks, compass=part)
    assert seen[0] - seen[1] == trackheap.compass_bytes(True)


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--compass"], "--compass is fitted on training tracks: give them with --tracks walks.csv"),
        (["--compass-still", "0.3"], "--compass-still applies to the compass: add --compass"),
        (
            ["--compass", "--tracks", "W", "--compass-still", "99"],
            "--compass-still takes a field change from 0",
        ),
        (["--scans", "--compass"], "not --features, --anchors, --tracks or --compass"),
    ],
)
def test_bad_compass_options_are_one_sentence_and_exit_2(data, tmp_path, capsys, extra, message):
    _, db, walks = data
    extra = [str(walks) if e == "W" else e for e in extra]
    out = tmp_path / "m.json"
    assert cli.main(["train", "--db", str(db), *FAST, *extra, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1 and not out.exists()


def test_tracks_without_heading_and_a_survey_without_samples_are_refused(data, tmp_path, capsys):
    tmp, db, walks = data
    lines = walks.read_text().splitlines()
    col = lines[0].split(",").index("heading_deg")
    cut = [",".join(c for j, c in enumerate(ln.split(",")) if j != col) for ln in lines]
    bare = tmp_path / "bare.csv"
    bare.write_text("\n".join(cut) + "\n")
    out = tmp_path / "m.json"
    argv = ["train", "--db", str(db), *FAST, "--compass", "--out", str(out)]
    assert cli.main([*argv, "--tracks", str(bare)]) == 2
    err = capsys.readouterr().err
    assert "without bx, by, bz or heading_deg" in err and err.count("\n") == 1 and not out.exists()
    # a survey imported from the generic CSV keeps no samples at rest: refused, or told with --compass-still
    csv = tmp_path / "survey.csv"
    with Store.open(db, create=False) as st:
        t = st.load_survey("room")
    rows = ["x,y," + ",".join(f"rssi_{a}" for a in t.anchor_ids) + ",bx,by,bz"]
    for i in range(len(t.seq)):
        rssi = ["" if np.isnan(v) else f"{v:.1f}" for v in t.rssi_mean[i]]
        rows.append(",".join([f"{v:.3f}" for v in t.xy[i]] + rssi + [f"{v:.3f}" for v in t.mag_ut[i]]))
    csv.write_text("\n".join(rows) + "\n")
    db2 = tmp_path / "imp.sqlite"
    assert cli.main(["import", "--format", "generic", "--db", str(db2), "--survey", "room", str(csv)]) == 0
    argv = ["train", "--db", str(db2), *FAST, "--tracks", str(walks), "--compass", "--out", str(out)]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert "keeps no magnetometer samples" in err and "--compass-still UT" in err and not out.exists()
    assert cli.main([*argv, "--compass-still", "0.25"]) == 0
    assert json.loads(out.read_text())["track"]["compass"]["still_ut"] == 0.25


def test_a_raw_uncalibrated_survey_is_refused(tmp_path):
    db = tmp_path / "raw.sqlite"
    _store(db, "raw", world_frame=False, calibrated=False)
    with Store.open(db, create=False) as st:
        t = st.load_survey("raw", samples=True)
    from magfuse.errors import UserError

    with pytest.raises(UserError, match="calibrate the node"):
        survey_part(t, np.arange(len(t.seq)))


def test_a_cells_model_trained_with_the_compass_exports_with_it(data, tmp_path):
    """mlp-cells sizes itself to the budget less the compass's heap: the artifact, its grid filter and its
    compass fit the board (export checks them: board_fit), whatever train chose."""
    _, db, walks = data
    out, art = tmp_path / "c.json", tmp_path / "c.mfq"
    argv = [
        "train",
        "--db",
        str(db),
        "--split",
        "every-second",
        "--method",
        "mlp-cells",
        "--tracks",
        str(walks),
    ]
    assert cli.main([*argv, "--compass", "--out", str(out)]) == 0
    assert cli.main(["export", "--model", str(out), "--format", "int8", "--out", str(art)]) == 0
    from magfuse.export import board_fit

    data_ = art.read_bytes()
    m = mlpq.Model(data_)
    assert m.version == 9 and m.head == mlpq.HEAD_CELLS and m.track[10] is not None
    resident, limit = board_fit(data_)
    assert resident <= limit and trackheap.of_model(m) > trackheap.compass_bytes(True)
