"""`magfuse train --tracks --field-map`: the position head's field map fitted from training data only
(magfuse.fieldtrain: the training rows' field on the finest lattice the board holds, fieldmatch.fit on the training tracks), its
filter's heap reserved in the board's budget, shipped by export as artifact version 10. The simulated room
of tests/test_train_compass.py (world seed 0, every second grid point; walks seeds 1000..)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import test_train_compass as tc
from test_train_compass import FAST, data  # noqa: F401 (the module's fixture)

from magfuse import cli, fieldtrain
from magfuse import fieldmatch as fm
from magfuse.errors import UserError
from magfuse.fw import mlpq, trackfieldpart, trackheap
from magfuse.learn import budget
from magfuse.learn.dataset import Dataset
from magfuse.learn.registry import Sweep
from magfuse.learn.splits import make_splits
from magfuse.train import train


def test_the_room_s_field_map_trains_and_exports_within_the_board_s_heap(data, tmp_path):  # noqa: F811
    """On esp32-generic: train --field-map writes a bundle with the field map's part on the room's 0.2 m
    lattice, and export writes version 10 within the board's model budget (export.board_fit)."""
    from magfuse.export import board_fit

    _, db, walks = data
    out, art = tmp_path / "m.json", tmp_path / "m.mfq"
    argv = ["train", "--db", str(db), *FAST, "--tracks", str(walks), "--field-map", "--out", str(out)]
    assert cli.main(argv) == 0
    assert json.loads(out.read_text())["track"]["field"]["h_m"] == 0.2
    assert cli.main(["export", "--model", str(out), "--format", "int8", "--out", str(art)]) == 0
    m = mlpq.Model(art.read_bytes())
    assert m.version == trackfieldpart.VERSION
    resident, budget_bytes = board_fit(art.read_bytes())
    assert resident <= budget_bytes


@pytest.mark.parametrize(("scenario", "h_m"), [("room", 0.2), ("lab", 0.4)])
def test_the_lattice_is_the_finest_that_leaves_the_model_a_quarter_of_the_budget(scenario, h_m):
    """The room's floor takes the survey grid's 0.2 m; the lab's (12 x 8 m) filter at 0.2 m or 0.3 m would
    leave the model less than a quarter of esp32-generic's budget, so it takes 0.4 m."""
    from magfuse.sim import load_scenario

    scn = load_scenario(scenario)
    b = budget.board_budget("esp32-generic")
    n_anchors = len(scn.anchor_ids)
    lat = fieldtrain.lattice(scn.grid_points(), b, n_anchors + 3, n_anchors, "rssi+bxbybz")
    assert lat.h == h_m
    need = trackheap.field_bytes(lat.nx, lat.ny, lat.size)
    assert b - need >= b // 4
    for finer in (h for h in fieldtrain.H_CHOICES if h < h_m):
        f = fm.Lattice.around(scn.grid_points(), finer, fieldtrain.REACH_M)
        assert b - trackheap.field_bytes(f.nx, f.ny, f.size) < b // 4


def test_a_filter_that_leaves_the_model_too_little_is_refused_in_one_sentence(
    data,  # noqa: F811
    tmp_path,
    capsys,
    monkeypatch,
):
    """Where even the coarsest lattice's filter leaves the model less than a quarter of the budget: refused
    before any fit, exit 2, nothing written."""
    _, db, walks = data
    monkeypatch.setattr("magfuse.train.board_budget", lambda board: 12000)
    out = tmp_path / "m.json"
    argv = ["train", "--db", str(db), *FAST, "--tracks", str(walks), "--field-map", "--out", str(out)]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert "(the coarsest it takes)" in err and "the board's model budget is 12000 bytes" in err
    assert err.count("\n") == 1 and not out.exists()


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--field-map"], "--field-map is fitted on training tracks: give them with --tracks walks.csv"),
        (["--field-map", "--tracks", "W", "--compass"], "--field-map and --compass are not fitted together"),
        (["--scans", "--field-map"], "a scan model cannot match the field map"),
    ],
)
def test_bad_field_map_options_are_one_sentence_and_exit_2(data, tmp_path, capsys, extra, message):  # noqa: F811
    tc.test_bad_compass_options_are_one_sentence_and_exit_2(data, tmp_path, capsys, extra, message)


def test_a_survey_without_a_field_is_refused():
    rows = np.arange(3)

    class NoField:
        mag = np.full((3, 3), np.nan)
        xy = np.zeros((3, 2))

    with pytest.raises(UserError, match="needs the survey's field at every training point"):
        fieldtrain.survey_map(NoField(), rows, 20480, 8, 5, "rssi+bxbybz")


def test_train_fits_the_field_map_on_training_data_and_reserves_its_heap(data, monkeypatch):  # noqa: F811
    """With a larger board budget (monkeypatched: the lattice then the finest, 0.2 m), the
    bundle's track["field"] is the map of the training rows' field (the test half never read), its
    sigma the training tracks' residuals against it (fieldmatch.field_sigma, Bx and By dropped after a
    turn), the method's budget smaller by the field filter's heap beyond the Kalman filter's, and export
    writes version 10 with the map as the node reads it."""
    from magfuse.export import FloatMLP, int8_artifact
    from magfuse.learn import methods

    _, db, walks = data
    big = 65536
    monkeypatch.setattr(budget, "board_budget", lambda board: big)
    monkeypatch.setattr("magfuse.train.board_budget", lambda board: big)
    budgets = []  # the budget each fit was given: methods.fit wrapped
    fit = methods.fit
    monkeypatch.setattr(methods, "fit", lambda *a: budgets.append(budget.model_budget(a[1])) or fit(*a))
    d = Dataset.from_store(db, "room")
    plan = make_splits("every-second", d.kind, d.xy, d.location, d.split, 0)
    rows = plan.splits[0].train
    t = train(d, "rssi+bxbybz", "mlp-lm", plan, 0, Sweep((6,), 1), tracks=walks, field_map=True)
    lat, fmap = fieldtrain.survey_map(d, rows, big, 8, len(d.anchor_ids), "rssi+bxbybz")
    assert budgets == [big - budget.field_reserve(lat.nx, lat.ny, lat.size)]
    assert budget.field_reserve(lat.nx, lat.ny, lat.size) == trackheap.field_bytes(
        lat.nx, lat.ny, lat.size
    ) - trackheap.filter_bytes(mlpq.HEAD_POSITION, 2, 0)
    tr = t.bundle["track"]
    sec = tr["field"]
    back, fp = fm.from_section(json.loads(json.dumps(sec)))
    assert np.allclose(back.field, fm.from_section(fm.section(fmap, fp))[0].field)
    held_out = np.setdiff1d(np.arange(len(d.xy)), rows)
    assert len(held_out) and not np.allclose(fmap.at(d.xy[held_out]), d.mag[held_out], atol=1e-6)
    assert "field map: field_sigma_ut from the training walks" in t.bundle["report"]["track_fitted"]
    assert 0 < fp.field_sigma_ut[2] < 5 and tr["temperature"] in (0.125, 0.25, 0.5, 1.0)
    fmlp = FloatMLP.from_model(
        t.model, t.scaler, "rssi+bxbybz", d.anchor_ids, cov=t.bundle["report"]["error_cov_m2"], track=tr
    )
    m = mlpq.Model(int8_artifact(fmlp))
    assert m.version == trackfieldpart.VERSION and m.track[11][3:5] == (lat.nx, lat.ny)
    assert len(m.track[11][6]) == 3 * lat.size


def test_mlp_auto_with_the_field_map_considers_the_position_head_alone(data):  # noqa: F811
    """The field map's filter is the position head's: mlp-auto, trained with it, scores no cells candidate
    (which train would then have to refuse) and chooses a position head."""
    _, db, walks = data
    d = Dataset.from_store(db, "room")
    plan = make_splits("every-second", d.kind, d.xy, d.location, d.split, 0)
    t = train(d, "rssi+bxbybz", "mlp-auto", plan, 0, Sweep((4,), 1), tracks=walks, field_map=True)
    assert t.info["candidates_mae_m"] and not any("mlp-cells" in k for k in t.info["candidates_mae_m"])
    assert t.info["chosen"] == "mlp-lm-ens" and "field" in t.bundle["track"]


def test_the_walks_odometry_fits_the_filter_of_a_robot_that_sends_it(data, tmp_path):  # noqa: F811
    """sim-tracks --odometry writes odo_dx, odo_dy (each track's first row 0), generic.read_odometry reads
    them back, and train --field-map fits the filter with them (its report says so); walks with odometry
    on some training rows only are refused in one sentence."""
    from magfuse.datasets import generic

    _, db, _ = data
    walks = tmp_path / "odo.csv"
    argv = ["sim-tracks", "--scenario", "room", "--walks", "2", "--duration", "20", "--odometry", "0.02,2"]
    assert cli.main([*argv, "--out", str(walks)]) == 0
    header = walks.read_text().splitlines()[0].split(",")
    assert header[-2:] == ["odo_dx", "odo_dy"]
    odo = generic.read_odometry(walks)
    assert odo is not None and not np.isnan(odo).any() and np.allclose(odo[0], 0.0)
    step = np.hypot(*odo[1:].T)
    assert 0.05 < np.median(step) < 0.5  # about 0.5 m/s at 2 Hz
    d = Dataset.from_store(db, "room")
    plan = make_splits("every-second", d.kind, d.xy, d.location, d.split, 0)
    t = train(d, "rssi+bxbybz", "mlp-lm", plan, 0, Sweep((6,), 1), tracks=walks, field_map=True)
    assert "with the training walks' odometry" in t.bundle["report"]["track_fitted"]
    lines = walks.read_text().splitlines()
    cells = lines[5].split(",")
    lines[5] = ",".join(cells[:-2] + ["", ""])
    holes = tmp_path / "holes.csv"
    holes.write_text("\n".join(lines) + "\n")
    with pytest.raises(UserError, match="odometry .* on some training rows and not on others"):
        train(d, "rssi+bxbybz", "mlp-lm", plan, 0, Sweep((6,), 1), tracks=holes, field_map=True)
    lines[5] = ",".join(cells[:-1] + [""])
    holes.write_text("\n".join(lines) + "\n")
    with pytest.raises(UserError, match="has one of odo_dx, odo_dy and not the other"):
        generic.read_odometry(holes)
