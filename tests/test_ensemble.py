"""magfuse's MLP (mlp-lm-ens): the sweep's best networks, each on its own split, merged into one network."""

from __future__ import annotations

import numpy as np
import pytest

from magfuse.learn.ensemble import best_k, merge, validation_residuals
from magfuse.learn.lm import LMMLP
from magfuse.learn.sweep import sweep


def data(n=150, seed=0):
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1, 1, (n, 3))
    Y = np.column_stack([6 + 4 * np.tanh(1.5 * X[:, 0] - X[:, 1]), 3 + 2 * np.sin(2 * X[:, 1])])
    return X, Y + rng.normal(0, 0.2, (n, 2))


@pytest.fixture(scope="module")
def own_split_sweep():
    X, Y = data()
    res = sweep(X, Y, hidden=(2, 4, 6), restarts=3, seed=0, n_jobs=1, keep_models=True, shared_split=False)
    return X, Y, res


def test_the_merged_network_predicts_the_mean_of_its_members(own_split_sweep):
    X, _, res = own_split_sweep
    members = res.models[:4]
    merged = merge(members)
    assert merged.hidden == sum(m.hidden for m in members)
    np.testing.assert_allclose(
        merged.predict(X), np.mean([m.predict(X) for m in members], axis=0), atol=1e-12
    )


def test_networks_trained_on_other_targets_are_not_merged(own_split_sweep):
    X, Y, res = own_split_sweep
    other = LMMLP(2, seed=0).fit(X, Y * 2)
    with pytest.raises(ValueError, match="different targets"):
        merge([res.models[0], other])


def test_the_ensemble_takes_the_lowest_validation_errors_and_learns_from_every_row(own_split_sweep):
    X, _, res = own_split_sweep
    ens = best_k(res, 5)
    chosen = sorted(res.rows, key=lambda r: r["val_mse"])[:5]
    assert ens.history["members"] == [r["hidden"] for r in chosen]
    held_out_by_all = set(range(len(X)))
    for m in ens.members_:
        held_out_by_all &= set(m.split_[1].tolist())
    assert len({tuple(m.split_[1]) for m in ens.members_}) == 5  # five different held-out parts
    assert len(held_out_by_all) < 0.02 * len(X)  # about 0.3 ** 5 of the rows


def test_ensemble_validation_residuals_use_only_the_members_that_held_a_row_out(own_split_sweep):
    X, Y, res = own_split_sweep
    ens = best_k(res, 3)
    rows, resid = validation_residuals(ens, X, Y)
    r = int(rows[0])
    held = [m for m in ens.members_ if r in set(m.split_[1].tolist())]
    assert held
    want = np.mean([m.predict(X[r : r + 1])[0] for m in held], axis=0) - Y[r]
    np.testing.assert_allclose(resid[0], want, atol=1e-12)
    learned_by_all = set(range(len(X))) - set().union(*(set(m.split_[1].tolist()) for m in ens.members_))
    assert not learned_by_all & set(rows.tolist())  # a row every member trained on is no validation row
    single = res.models[0]
    rows1, resid1 = validation_residuals(single, X, Y)
    np.testing.assert_array_equal(rows1, single.split_[1])
    np.testing.assert_allclose(resid1, single.predict(X[rows1]) - Y[rows1])
