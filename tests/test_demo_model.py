"""The model `magfuse demo` deploys (magfuse.demo.train_for_node): trained with the field map's filter fitted
on the demo's training walks, or, where train refuses the field map, that one sentence and the model without
it, its filter fitted on the same walks; the walks held at the survey's heading (magfuse.sim.trackscsv.write
with hold_deg) and read back by train. The simulated room of tests/test_train_compass.py (world seed 0,
every second grid point surveyed at heading 90 into the plan frame; walk seeds 1000..)."""

from __future__ import annotations

import numpy as np
import pytest
from test_train_compass import HEADING_DEG, data  # noqa: F401 (the module's fixture)

from magfuse import demo
from magfuse.export import board_fit, from_bundle, int8_artifact
from magfuse.fw import mlpq, trackfieldpart
from magfuse.learn.dataset import Dataset
from magfuse.learn.registry import Sweep
from magfuse.learn.splits import make_splits
from magfuse.sim import World, load_scenario, trackscsv
from magfuse.tracking import read_with_headings


@pytest.fixture(scope="module")
def held(data):  # noqa: F811
    """(the room's Dataset, its every-second plan, the demo's walks: 2 of 20 s held at the survey's heading)."""
    tmp, db, _ = data
    walks = tmp / "held.csv"
    n = trackscsv.write(
        walks, World(load_scenario("room"), 0), 2, 1000, 20.0, 0.5, "grid", hold_deg=HEADING_DEG
    )
    d = Dataset.from_store(db, "room")
    assert n > 40
    return d, make_splits("every-second", d.kind, d.xy, d.location, d.split, 0), walks


def _artifact(t) -> bytes:
    return int8_artifact(from_bundle(t.bundle, t.model, t.scaler))


def test_the_walks_hold_the_survey_s_heading_as_the_robot_reports_it(held):
    """Every row's heading_deg is the held heading with the scenario's reported-heading error (1 deg sigma),
    and its field is in the plan frame: the world's at that point within the sensor's noise."""
    _, _, walks = held
    d, tracks, heading = read_with_headings(walks)
    assert len(list(tracks.groups())) == 2 and (d.kind == "grid").all()
    assert np.all(np.abs(heading - HEADING_DEG) < 5.0) and np.std(heading) > 0.1
    truth = World(load_scenario("room"), 0).field_world(d.xy)
    assert np.median(np.abs(np.asarray(d.mag) - truth)) < 1.0


def test_where_the_field_map_does_not_fit_the_demo_says_so_and_deploys_the_kalman_filter(held, monkeypatch):
    """Where train refuses the field map (here its filter leaves a 12000-byte budget, monkeypatched for the
    field map's check alone, less than a quarter for the model): train's one sentence, then the position
    model without the field map, its Kalman filter fitted on the same walks."""
    monkeypatch.setattr("magfuse.train.board_budget", lambda board: 12000)
    d, plan, walks = held
    said: list[str] = []
    t = demo.train_for_node(d, "rssi+bxbybz", "mlp-lm", plan, 0, Sweep((6,), 1), walks, out=said.append)
    assert len(said) == 1 and said[0].startswith("  no field map: the field map's filter on a ")
    assert "(the coarsest it takes)" in said[0] and said[0].endswith("; mlp-lm without it instead")
    assert "field" not in t.bundle["track"]
    assert "the training tracks" in t.bundle["report"]["track_fitted"]
    art = _artifact(t)
    assert mlpq.Model(art).version < trackfieldpart.VERSION and demo.filter_name(art) == "Kalman filter"


def test_where_the_field_map_fits_the_demo_deploys_it(held):
    """On esp32-generic the room's field map filter fits beside a model: nothing is said, the bundle carries
    the field map fitted on the walks, and the artifact is version 10, within the board's budget, which the
    node filters with its field map filter."""
    d, plan, walks = held
    said: list[str] = []
    t = demo.train_for_node(d, "rssi+bxbybz", "mlp-lm", plan, 0, Sweep((6,), 1), walks, out=said.append)
    assert said == [] and "field" in t.bundle["track"]
    assert t.bundle["report"]["track_fitted"].startswith("field map: field_sigma_ut from the training walks")
    art = _artifact(t)
    assert mlpq.Model(art).version == trackfieldpart.VERSION and demo.filter_name(art) == "field map filter"
    resident, budget = board_fit(art)
    assert resident <= budget
