"""mlp-deep: several hidden ReLU layers trained by Adam, as wide as the board allows, exported to int8."""

from __future__ import annotations

import numpy as np
import pytest

from magfuse.export import board_fit, from_bundle, int8_artifact, int8_predict
from magfuse.learn.budget import board_budget, resident_bytes
from magfuse.learn.dataset import Dataset
from magfuse.learn.mlp_methods import DEEP
from magfuse.learn.registry import Sweep
from magfuse.learn.sklearn_mlp import SklearnMLP
from magfuse.learn.splits import make_splits
from magfuse.sim import World, load_scenario
from magfuse.train import train


@pytest.fixture(scope="module")
def room():
    d = Dataset.from_sim(World(load_scenario("room"), seed=0).paper_survey())
    return d, make_splits("every-second", d.kind, d.xy, d.location, d.split, seed=0)


def test_deep_network_fits_the_board_and_exports_to_int8(room):
    d, plan = room
    t = train(d, "rssi+bxy_bz", "mlp-deep", plan, seed=0, sweep=Sweep((4,), 1))
    m = t.model
    assert isinstance(m, SklearnMLP) and m.activation == "relu" and len(m.deep) == DEEP["layers"] - 1
    width = len(m.b1)
    assert [len(b) for _, b in m.deep] == [width] * (DEEP["layers"] - 1) and width <= DEEP["width"]
    assert t.info["architecture"] == f"{DEEP['layers']} relu hidden layers of {width}"
    # the network learned something: better than predicting the training mean everywhere
    test = plan.splits[0].test
    x = d.features("rssi+bxy_bz")[test]
    err = np.hypot(*(m.predict(t.scaler.transform(x)) - d.xy[test]).T)
    assert err.mean() < np.hypot(*(d.xy[test] - d.xy[t.train_rows].mean(axis=0)).T).mean() * 0.7
    art = int8_artifact(from_bundle(t.bundle, m, t.scaler))
    resident, budget = board_fit(art)
    assert budget == board_budget("esp32-generic") and resident <= budget
    assert resident_bytes(m, len(d.anchor_ids), "rssi+bxy_bz") >= resident - 64  # the sizing's estimate
    q = np.hypot(*(int8_predict(art, x) - from_bundle(t.bundle, m, t.scaler).predict(x)).T)
    assert np.percentile(q, 95) <= 0.02  # int8 against float: at most 2 cm at the 95th percentile


def test_deep_networks_of_other_shapes_keep_their_layers(room):
    d, plan = room
    rows = plan.splits[0].train
    raw = d.features("rssi")[rows]
    X = (raw - raw.min(0)) / np.ptp(raw, axis=0) * 2 - 1
    net = SklearnMLP(6, solver="adam", layers=3, activation="tanh", max_iter=30, seed=1).fit(X, d.xy[rows])
    assert [w.shape for w, _ in net.deep] == [(6, 6), (6, 6)] and net.W2.shape == (2, 6)
    assert [len(a) for a in net.act_max] == [6, 6, 6] and all((a <= 1).all() for a in net.act_max)
    again = SklearnMLP.from_dict(net.to_dict())
    np.testing.assert_array_equal(again.predict(X), net.predict(X))
    with pytest.raises(Exception, match="1 to 5 hidden layers of tanh or relu"):
        SklearnMLP(6, layers=6)
