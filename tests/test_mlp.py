"""The paper's MLP: Levenberg-Marquardt as MATLAB's trainlm, the hidden x restarts sweep, sklearn solvers
(magfuse.learn.mlp, .lm, .sweep, .sklearn_mlp)."""

from __future__ import annotations

import functools
import json

import numpy as np
import pytest

from magfuse.errors import UserError
from magfuse.learn import lm
from magfuse.learn.bundle import model_from_dict
from magfuse.learn.lm import LMMLP
from magfuse.learn.mlp import scale_targets, split_rows, unscale_targets
from magfuse.learn.sklearn_mlp import SklearnMLP
from magfuse.learn.sweep import sweep


def teacher(X, seed=3, hidden=3):
    """A known small tanh network mapping X (N, 2) to positions in metres (x in 0..12 m, y in 0..6 m)."""
    rng = np.random.default_rng(seed)
    W1, b1 = rng.normal(0, 1.5, (hidden, X.shape[1])), rng.normal(0, 0.5, hidden)
    W2, b2 = rng.normal(0, 1.0, (2, hidden)), np.array([6.0, 3.0])
    return np.tanh(X @ W1.T + b1) @ W2.T * np.array([3.0, 1.5]) + b2


def noisy_data(n=120, f=3, seed=0):
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1, 1, (n, f))
    return X, teacher(X[:, :2]) + rng.normal(0, 0.8, (n, 2))


def test_jacobian_products_equal_a_finite_difference_jacobian():
    rng = np.random.default_rng(1)
    N, F, H = 25, 3, 4
    X1 = np.column_stack([rng.uniform(-1, 1, (N, F)), np.ones(N)])
    T = rng.uniform(-1, 1, (N, 2))
    w = rng.standard_normal(H * (F + 1) + 2 * (H + 1))

    def residuals(v):  # outputs stacked: all rows of x, then all rows of y
        HF = H * (F + 1)
        W2a = v[HF:].reshape(2, H + 1)
        return (np.tanh(X1 @ v[:HF].reshape(H, -1).T) @ W2a[:, :H].T + W2a[:, H] - T).ravel(order="F")

    step = np.eye(len(w)) * 1e-6
    J = np.column_stack([(residuals(w + d) - residuals(w - d)) / 2e-6 for d in step])
    G, g, E = lm._jacobian_products(w, X1, T, H)
    np.testing.assert_allclose(np.triu(G), np.triu(J.T @ J), atol=1e-7)  # the triangle LAPACK reads
    np.testing.assert_allclose(g, J.T @ residuals(w), atol=1e-7)
    np.testing.assert_allclose(E.ravel(order="F"), residuals(w), atol=1e-12)


def test_lm_learns_a_known_tanh_network_to_near_zero_error():
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 1, (300, 2))
    Y = teacher(X)
    model = LMMLP(hidden=5, seed=0).fit(X, Y)
    fresh = rng.uniform(-1, 1, (500, 2))
    rms = np.sqrt(np.mean((model.predict(fresh) - teacher(fresh)) ** 2))
    rms_const = np.sqrt(np.mean((Y.mean(axis=0) - teacher(fresh)) ** 2))
    # Threshold: 1 mm RMS on unseen points of a map spanning metres, and 1000x better than the mean.
    assert rms < 1e-3, (rms, model.history["stop"])
    assert rms < 1e-3 * rms_const
    assert model.history["stop"] in ("min_grad", "mu_max", "goal")  # converged, not stopped early


def test_lm_fits_a_noiseless_plane():
    rng = np.random.default_rng(2)
    X = rng.uniform(-1, 1, (200, 4))
    Y = X @ np.array([[2.0, -1.0], [0.5, 3.0], [0.0, 0.0], [-1.0, 1.0]]) + np.array([5.0, 4.0])
    model = LMMLP(hidden=2, seed=1, max_epochs=1000).fit(X, Y)  # tanh approaches a plane without end
    err = np.abs(model.predict(X) - Y).max()
    assert err < 1e-3 < np.abs(Y - Y.mean(axis=0)).max() / 1000  # under 1 mm, 1000x below the spread


def test_lm_is_deterministic_for_a_seed():
    X, Y = noisy_data()
    a, b = LMMLP(8, seed=4).fit(X, Y), LMMLP(8, seed=4).fit(X, Y)
    assert np.array_equal(a.predict(X), b.predict(X))
    assert a.history["train_mse"] == b.history["train_mse"] and a.history["stop"] == b.history["stop"]
    assert not np.array_equal(a.predict(X), LMMLP(8, seed=5).fit(X, Y).predict(X))


def test_early_stopping_stops_on_validation_failures_and_keeps_the_best_epoch():
    X, Y = noisy_data(n=80, f=4)
    model = LMMLP(hidden=30, seed=0, max_fail=6).fit(X, Y)  # 30 neurons on 56 noisy rows: overfits
    h = model.history
    assert h["stop"] == "max_fail"
    best = h["best_epoch"]
    assert h["epochs"] == best + 6 and len(h["val_mse"]) == h["epochs"] + 1
    assert all(v >= h["val_mse"][best] for v in h["val_mse"][best + 1 :])
    assert h["train_mse"][-1] < h["train_mse"][best]  # training kept improving while validation did not
    _, va = model.split_
    lo, hi = model.y_lo, model.y_hi
    val_mse_now = np.mean(
        (scale_targets(model.predict(X[va], clip=False), lo, hi) - scale_targets(Y[va], lo, hi)) ** 2
    )
    assert val_mse_now == pytest.approx(h["best_val_mse"], rel=1e-9)  # the kept weights are the best epoch's


def test_split_is_70_30_and_groups_keep_a_location_on_one_side():
    tr, va = split_rows(100, 0.3, seed=0)
    assert len(va) == 30 and len(tr) == 70 and np.array_equal(np.sort(np.r_[tr, va]), np.arange(100))
    X, Y = noisy_data(n=120)
    groups = np.repeat(np.arange(30), 4)  # 30 locations scanned 4 times each
    model = LMMLP(4, seed=7, max_epochs=5).fit(X, Y, groups=groups)
    tr, va = model.split_
    assert not set(groups[tr]) & set(groups[va])
    assert len(set(groups[va])) == 9 and len(va) == 36  # round(0.3 * 30) whole locations
    assert not np.array_equal(split_rows(120, 0.3, 1, groups)[1], va)  # the split follows the seed


def test_sweep_chooses_by_validation_and_never_sees_test_data():
    X, Y = noisy_data(n=90)
    res = sweep(X, Y, hidden=[1, 3, 6], restarts=3, seed=2, n_jobs=1, keep_models=True)
    val = res.column("val_mse")
    assert len(res.rows) == 9 and list(res.column("hidden")) == [1, 1, 1, 3, 3, 3, 6, 6, 6]
    assert res.best is res.models[int(np.argmin(val))] and res.best_row["val_mse"] == val.min()
    for row, m in zip(res.rows, res.models, strict=True):  # the table is each model's own validation error
        assert row["val_mse"] == m.history["best_val_mse"] and row["epochs"] == m.history["epochs"]
    # Test data made to favour the worst-validated model: its test error is zero, and the sweep (which is
    # only ever given X, Y and groups) still picks the validation argmin.
    worst = int(np.argmax(val))
    X_test = np.random.default_rng(9).uniform(-1, 1, (50, 3))
    Y_test = res.models[worst].predict(X_test)
    test_err = [np.mean((m.predict(X_test) - Y_test) ** 2) for m in res.models]
    assert int(np.argmin(test_err)) == worst != int(np.argmin(val))
    # one shared validation split for the sweep, the same table whatever the number of workers
    assert len({tuple(m.split_[1]) for m in res.models}) == 1
    again = sweep(X, Y, hidden=[1, 3, 6], restarts=3, seed=2, n_jobs=2)
    assert [r["val_mse"] for r in again.rows] == list(val)
    h, curve = res.by_hidden("val_mae_m")
    assert list(h) == [1, 3, 6] and curve.shape == (3,)


def test_round_trip_through_json_gives_identical_predictions():
    X, Y = noisy_data()
    for model in (LMMLP(6, seed=1).fit(X, Y), SklearnMLP(6, solver="lbfgs", seed=1, max_iter=30).fit(X, Y)):
        d = json.loads(json.dumps(model.to_dict()))
        back = model_from_dict(d)
        assert type(back) is type(model) and back.params() == model.params()
        assert np.array_equal(back.predict(X), model.predict(X))
        assert d["training"]["stop"] == model.history["stop"]


@pytest.mark.slow
def test_sklearn_solvers_share_the_interface_and_the_sweep():
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 1, (200, 2))
    Y = teacher(X)
    const = np.mean(np.hypot(*(Y - Y.mean(axis=0)).T))
    for solver, lr, within in (("lbfgs", 1e-3, 0.01), ("adam", 0.01, 0.3)):  # MAE vs the constant's
        m = SklearnMLP(8, solver=solver, seed=0, max_iter=400, learning_rate_init=lr).fit(X, Y)
        assert m.name == f"mlp-{solver}" and json.dumps(m.params())
        assert np.mean(np.hypot(*(m.predict(X) - Y).T)) < within * const
        lo, hi = m.y_lo, m.y_hi  # our numpy forward is sklearn's own
        np.testing.assert_allclose(
            m.predict(X, clip=False), unscale_targets(m.estimator_.predict(X), lo, hi), atol=1e-12
        )
    adam = SklearnMLP(20, solver="adam", seed=0, max_fail=5, learning_rate_init=0.05).fit(*noisy_data(60))
    assert adam.history["stop"] == "max_fail" and adam.history["epochs"] == adam.history["best_epoch"] + 6
    res = sweep(X, Y, hidden=[2, 4], restarts=2, n_jobs=1, make=functools.partial(SklearnMLP, max_iter=100))
    assert res.best.name == "mlp-lbfgs" and res.best_row["val_mse"] == res.column("val_mse").min()


@pytest.mark.parametrize(
    "call",
    [
        lambda: LMMLP(0),
        lambda: LMMLP(3, seed=-1),
        lambda: LMMLP(3).fit(np.zeros((10, 2)), np.zeros((10, 3))),
        lambda: LMMLP(3).fit(np.full((10, 2), np.nan), np.zeros((10, 2))),
        lambda: LMMLP(3).fit(np.zeros((1, 2)), np.zeros((1, 2))),
        lambda: LMMLP(3).fit(np.zeros((10, 2)), np.zeros((10, 2)), groups=np.zeros(10)),
        lambda: LMMLP(3).predict(np.zeros((2, 2))),
        lambda: SklearnMLP(3, solver="sgd"),
        lambda: model_from_dict({"format": "other"}),
        lambda: sweep(np.zeros((10, 2)), np.zeros((10, 2)), hidden=[]),
    ],
)
def test_user_errors_are_one_sentence(call):
    with pytest.raises(UserError):
        call()


def _deep_lm(act="relu"):
    """A trained one-layer LMMLP given two deeper hidden layers (magfuse.learn.network's layout) by hand."""
    X, Y = noisy_data(n=60)
    m = LMMLP(6, seed=0).fit(X, Y)
    rng = np.random.default_rng(2)
    m.deep = [
        (rng.normal(0, 0.5, (5, 6)), rng.normal(0, 0.1, 5)),
        (rng.normal(0, 0.5, (4, 5)), rng.normal(0, 0.1, 4)),
    ]
    m.activation = act
    m.W2 = rng.normal(0, 0.5, (2, 4))
    return m, X


@pytest.mark.parametrize("act", ["tanh", "relu"])
def test_a_deep_network_round_trips_through_the_bundle_format(act):
    from magfuse.learn.network import record_ranges

    m, X = _deep_lm(act)
    record_ranges(m, X)
    d = json.loads(json.dumps(m.to_dict()))
    assert d["activation"] == act and [len(layer["b"]) for layer in d["deep"]] == [5, 4]
    back = model_from_dict(d)
    assert np.array_equal(back.predict(X), m.predict(X))
    assert [len(a) for a in back.act_max] == [6, 5, 4]
    h = np.tanh(X @ m.W1.T + m.b1) if act == "tanh" else np.maximum(X @ m.W1.T + m.b1, 0)
    for w, b in m.deep:
        h = np.tanh(h @ w.T + b) if act == "tanh" else np.maximum(h @ w.T + b, 0)
    np.testing.assert_allclose(m.predict(X, clip=False), unscale_targets(h @ m.W2.T + m.b2, m.y_lo, m.y_hi))


@pytest.mark.parametrize(
    ("change", "fragment"),
    [
        (lambda d: d.update(activation="sigmoid"), "unknown activation"),
        (lambda d: d["deep"][1].update(W=[[0.0] * 4] * 4), "do not chain"),
        (lambda d: d.update(W2=[[0.0] * 5] * 2), "output layer does not take"),
        (lambda d: d.update(deep=d["deep"] * 3), "at most 5"),
        (lambda d: d.update(act_max=[[1.0]]), "act_max"),
    ],
)
def test_a_malformed_deep_network_is_refused_with_one_sentence(change, fragment):
    m, _ = _deep_lm()
    d = m.to_dict()
    change(d)
    with pytest.raises(UserError, match=fragment):
        model_from_dict(d)


def test_predictions_are_clipped_to_the_training_box_plus_the_margin():
    from magfuse.learn.mlp import BOUND_MARGIN_M

    X, Y = noisy_data(n=60)
    m = LMMLP(6, seed=0).fit(X, Y)
    m.W2 = m.W2 * 50  # outputs far outside the surveyed area
    p = m.predict(X)
    assert (p >= Y.min(axis=0) - BOUND_MARGIN_M - 1e-12).all() and (
        p <= Y.max(axis=0) + BOUND_MARGIN_M + 1e-12
    ).all()
    assert not np.array_equal(p, m.predict(X, clip=False))
