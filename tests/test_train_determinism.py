"""The same survey, method and seed train the same model: bundles equal byte for byte, whatever the workers.

The models come from seeded draws only (initial weights, splits, folds, check tiles); model selection and
early stopping count epochs and validation failures, never wall time; and joblib's workers each run one
seeded fit, so the result does not depend on how many there are or on which finishes first. What a fit
reports of its time stays out of the bundle (magfuse.learn.bundle.zero_times).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from magfuse.learn.bundle import load_bundle, save_bundle
from magfuse.learn.dataset import Dataset
from magfuse.learn.registry import Sweep
from magfuse.learn.splits import make_splits
from magfuse.sim import World, load_scenario
from magfuse.train import train


@pytest.fixture(scope="module")
def room():
    d = Dataset.from_sim(World(load_scenario("room"), seed=0).paper_survey())
    return d, make_splits("every-second", d.kind, d.xy, d.location, d.split, seed=0)


@pytest.mark.parametrize(
    "method",
    ["mlp-lm-ens", "mlp-deep", pytest.param("mlp-auto", marks=pytest.mark.slow)],  # auto: minutes
)
def test_training_twice_writes_the_same_bundle(room, tmp_path, method):
    d, plan = room
    paths = []
    for n_jobs in (-1, 1):  # on joblib's workers, then in this process (with BLAS's own threads)
        t = train(d, "rssi+bxy_bz", method, plan, seed=3, sweep=Sweep((4, 6), 2, n_jobs=n_jobs))
        paths.append(tmp_path / f"{len(paths)}.json")
        save_bundle(paths[-1], t.bundle)
    first = paths[0].read_bytes()
    assert all(p.read_bytes() == first for p in paths[1:])
    b = json.loads(first)
    assert b["report"]["seed"] == 3 and "test" in b["report"]
    if method == "mlp-auto":  # the times it measured are in the fit's info, not in the bundle
        assert set(b["report"]["candidates_seconds"].values()) == {0.0} and any(
            t.info["candidates_seconds"].values()
        )
    # another seed, another model: the check can fail
    other = train(d, "rssi+bxy_bz", method, plan, seed=4, sweep=Sweep((4, 6), 2)).bundle
    assert json.dumps(other["model"]) != json.dumps(b["model"])
    _, model, scaler = load_bundle(paths[0])
    x = d.features("rssi+bxy_bz")[plan.splits[0].test]
    assert np.isfinite(model.predict(scaler.transform(x))).all()
