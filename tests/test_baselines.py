"""The baselines (magfuse.learn.baseline and its families), made through the one method registry, on a
synthetic layout: accuracy floor, paper equations, determinism."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from magfuse.errors import UserError
from magfuse.learn.baseline import CONTEXT_KEYS, Baseline, MissingContextError
from magfuse.learn.dataset import Dataset
from magfuse.learn.elm import ELM, OSELM
from magfuse.learn.kernels import KernelELM
from magfuse.learn.methods import METHODS, make, names
from magfuse.learn.radiomap import GPRadioMapKNN, PathLossKNN, fit_log_distance
from magfuse.learn.registry import Context, PositionModel
from magfuse.learn.wqs import WQS

ANCHORS = np.array([[0.5, 0.5], [9.5, 0.5], [9.5, 5.5], [0.5, 5.5], [5.0, 3.0]])
RSSI_COLS = [0, 1, 2, 3, 4]
MAG_COLS = [5, 6, 7]


def grid_positions(step: float = 0.3) -> np.ndarray:
    xs = np.arange(0.0, 10.0 + 1e-9, step)
    ys = np.arange(0.0, 6.0 + 1e-9, step)
    return np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1).reshape(-1, 2)


def log_distance(P: np.ndarray, p0, n, height_diff: float = 0.0) -> np.ndarray:
    dxy = np.linalg.norm(P[:, None, :] - ANCHORS[None, :, :], axis=2)
    d = np.maximum(np.sqrt(dxy**2 + height_diff**2), 0.1)
    return np.asarray(p0)[None, :] - 10.0 * np.asarray(n)[None, :] * np.log10(d)


def synthetic_layout(seed: int = 0):
    """5 anchors, log-distance RSSI + 2 dB noise and 3 smooth magnetic columns on a 10 x 6 m grid at 0.3 m.

    Every second point trains, the others test; X is min-max scaled to [-1, 1] on the training rows.
    """
    rng = np.random.default_rng(seed)
    P = grid_positions()
    rssi = log_distance(P, [-40.0] * 5, [2.2] * 5) + rng.normal(0.0, 2.0, (len(P), 5))
    x, y = P[:, 0], P[:, 1]
    mag = np.column_stack(
        [
            20 + 3 * np.sin(x / 1.7) + 2 * np.cos(y / 1.3),
            -5 + 2 * np.cos(x / 2.1 + y / 1.1),
            40 + 1.5 * np.sin(x * y / 6),
        ]
    ) + rng.normal(0.0, 0.3, (len(P), 3))
    X = np.column_stack([rssi, mag])
    train = np.arange(len(P)) % 2 == 0
    lo, hi = X[train].min(axis=0), X[train].max(axis=0)
    Xs = 2.0 * (X - lo) / (hi - lo) - 1.0
    return Xs[train], P[train], Xs[~train], P[~train]


# The survey as the registry's baseline factory reads it: 5 anchors (RSSI columns 0-4) and Bx, By, Bz (5-7).
SURVEY = Dataset(
    "synthetic",
    np.zeros((1, 2)),
    np.array(["grid"]),
    np.array(["p0"]),
    np.full((1, 5), -60.0),
    np.zeros((1, 3)),
    ("a1", "a2", "a3", "a4", "a5"),
    ANCHORS,
)
CTX = Context(SURVEY, "rssi+bxbybz", seed=0)
BASELINES = names("baseline")


@pytest.fixture(scope="module", autouse=True)
def one_blas_thread():
    """Small matrices: one BLAS thread is as fast, and far faster when other jobs share the cores."""
    with threadpool_limits(limits=1):
        yield


@pytest.fixture(scope="module")
def layout():
    return synthetic_layout()


@pytest.fixture(scope="module")
def fitted(layout):
    Xtr, Ytr, _, _ = layout
    return {name: make(name, CTX).fit(Xtr, Ytr) for name in BASELINES}


def mean_error(P, Y) -> float:
    return float(np.mean(np.linalg.norm(P - Y, axis=1)))


def test_registry_names_and_interface(fitted):
    assert BASELINES == tuple(n for n, m in METHODS.items() if m.kind == "baseline")
    assert set(BASELINES) == {
        "centroid",
        "knn",
        "wknn",
        "rf",
        "adaboost",
        "gb",
        "svr",
        "kelm",
        "elm",
        "oselm",
        "gp_knn",
        "pathloss_knn",
        "wqs",
        "bayes",
    }
    for name, model in fitted.items():
        assert model.name == name
        assert isinstance(model, PositionModel)
        p = model.params()
        assert p["name"] == name and "seed" in p
        json.dumps(p)  # JSON-serialisable, fitted
        json.dumps(make(name, CTX).params())  # and unfitted
        assert set(type(model).context) <= set(CONTEXT_KEYS)


@pytest.mark.parametrize("name", [n for n in BASELINES if n != "centroid"])
def test_every_baseline_beats_the_training_centroid_widely(layout, fitted, name):
    _, _, Xte, Yte = layout
    floor = mean_error(fitted["centroid"].predict(Xte), Yte)
    assert floor > 2.5
    err = mean_error(fitted[name].predict(Xte), Yte)
    assert fitted[name].predict(Xte).shape == (len(Xte), 2)
    assert err < 0.3 * floor, f"{name}: {err:.2f} m against the centroid's {floor:.2f} m"


def test_path_loss_fit_recovers_p0_and_n_from_noiseless_rssi():
    P = grid_positions()[::2]
    p0 = np.array([-38.0, -41.5, -44.0, -40.0, -36.5])
    n = np.array([1.8, 2.2, 2.6, 3.1, 2.0])
    X = log_distance(P, p0, n, height_diff=0.7)  # raw dBm: the fit is in the units it is given
    model = PathLossKNN(anchor_xy=ANCHORS, rssi_cols=RSSI_COLS, height_diff=0.7).fit(X, P)
    np.testing.assert_allclose(model.p0_, p0, atol=1e-9)
    np.testing.assert_allclose(model.n_, n, atol=1e-9)
    assert model.params()["chosen"]["n"] == pytest.approx(list(n))
    # with the reference power given, only n is fitted, and it is recovered just the same
    d = np.linalg.norm(P - ANCHORS[2], axis=1)
    assert fit_log_distance(d, -44.0 - 26.0 * np.log10(d), p0=-44.0) == pytest.approx((-44.0, 2.6))
    # noiseless data and its own model: matching on the synthetic map lands close to the truth
    assert mean_error(model.predict(X), P) < 0.15


def test_the_registry_gives_each_baseline_its_columns_and_anchors():
    knn, wqs, pathloss = (make(n, CTX) for n in ("knn", "wqs", "pathloss_knn"))
    assert isinstance(knn, Baseline) and knn.params()["seed"] == 0
    assert isinstance(wqs, WQS) and (wqs.rssi_cols, wqs.mag_cols) == (RSSI_COLS, MAG_COLS)
    assert isinstance(pathloss, PathLossKNN) and pathloss.rssi_cols == RSSI_COLS
    np.testing.assert_array_equal(pathloss.anchor_xy, ANCHORS)
    rssi_only = make("wqs", replace(CTX, fset="rssi", seed=3))
    assert isinstance(rssi_only, WQS) and (rssi_only.rssi_cols, rssi_only.mag_cols, rssi_only.seed) == (
        RSSI_COLS,
        [],
        3,
    )
    with pytest.raises(UserError, match="needs the survey"):
        make("knn", replace(CTX, dataset=None))


def test_path_loss_without_anchor_positions_says_so():
    with pytest.raises(MissingContextError, match="anchor positions"):
        make("pathloss_knn", replace(CTX, dataset=replace(SURVEY, anchor_xy=None)))
    with pytest.raises(ValueError):
        make("pathloss_knn", replace(CTX, dataset=replace(SURVEY, anchor_xy=None)))
    with pytest.raises(UserError):
        PathLossKNN(anchor_xy=None)
    nan_anchor = ANCHORS.copy()
    nan_anchor[3] = np.nan
    with pytest.raises(MissingContextError, match=r"\[3\]"):
        PathLossKNN(anchor_xy=nan_anchor, rssi_cols=RSSI_COLS)
    with pytest.raises(MissingContextError, match="one anchor position per RSSI column"):
        PathLossKNN(anchor_xy=ANCHORS[:3], rssi_cols=RSSI_COLS)
    with pytest.raises(MissingContextError, match="none"):
        PathLossKNN(anchor_xy=ANCHORS, rssi_cols=[])


@pytest.mark.parametrize(("n_hidden", "chunk"), [(20, 1), (60, 7), (150, 40)])
def test_os_elm_equals_batch_elm(layout, n_hidden, chunk):
    Xtr, Ytr, Xte, _ = layout
    batch = ELM(n_hidden=n_hidden, seed=3).fit(Xtr, Ytr)
    online = OSELM(n_hidden=n_hidden, chunk_size=chunk, seed=3).fit(Xtr, Ytr)
    assert online.params()["chosen"]["n_chunks"] > 1
    np.testing.assert_allclose(online.predict(Xte), batch.predict(Xte), atol=1e-5)
    np.testing.assert_allclose(online.predict(Xtr), batch.predict(Xtr), atol=1e-5)


def test_kernel_elm_with_tiny_regularisation_interpolates(layout):
    Xtr, Ytr, _, _ = layout
    model = KernelELM(C=1e8, gamma=1.0).fit(Xtr, Ytr)
    assert np.abs(model.predict(Xtr) - Ytr).max() < 1e-3
    # with CV the chosen C and gamma come from the grids and are reported
    cv = make("kelm", CTX)
    chosen = cv.fit(Xtr, Ytr).params()["chosen"]
    assert chosen["C"] in KernelELM.C_GRID
    assert any(chosen["gamma"] == pytest.approx(f / Xtr.shape[1]) for f in KernelELM.GAMMA_FACTORS)


@pytest.mark.slow
def test_same_seed_same_model(layout, fitted):
    Xtr, Ytr, Xte, _ = layout
    for name in BASELINES:
        if name == "gp_knn":
            continue  # the slowest; checked below on two columns
        again = make(name, CTX).fit(Xtr, Ytr)
        np.testing.assert_array_equal(again.predict(Xte), fitted[name].predict(Xte), err_msg=name)
        assert again.params() == fitted[name].params()
    a = GPRadioMapKNN(cols=[0, 5], nu=1.5, seed=4).fit(Xtr, Ytr).predict(Xte)
    b = GPRadioMapKNN(cols=[0, 5], nu=1.5, seed=4).fit(Xtr, Ytr).predict(Xte)
    np.testing.assert_array_equal(a, b)
    other = make("rf", replace(CTX, seed=1)).fit(Xtr, Ytr)
    assert not np.array_equal(other.predict(Xte), fitted["rf"].predict(Xte))


def test_wqs_combines_the_three_best_points_as_paper_002_prints_it():
    ref = np.array([[0.0, 0.0, 0.0], [0.5, 0.5, 0.9], [0.0, 0.9, 0.9], [0.9, 0.9, 0.9]])
    pos = np.array([[0.0, 0.0], [4.0, 0.0], [0.0, 2.0], [9.0, 9.0]])
    model = WQS(rssi_cols=[0, 1], mag_cols=[2], deltas={"rssi": 0.1, "mag": 0.1}).fit(ref, pos)
    # votes for the query (0, 0, 0): ref0 3, ref2 1 (x0), ref1 0 and ref3 0, ref1 nearer (l1 tie-break)
    w1, w2, w3 = 3.0, 1.0, 0.0
    P1, P2, P3 = pos[0], pos[2], pos[1]
    expected = ((w1 + w2) * P1 + (w2 + w3) * P2 + (w1 + w3) * P3) / (2 * (w1 + w2 + w3))
    np.testing.assert_allclose(model.predict(np.zeros((1, 3)))[0], expected)
    with pytest.raises(ValueError, match="both"):
        WQS(rssi_cols=[0, 1], mag_cols=[1])


def test_registry_and_input_errors(layout):
    Xtr, Ytr, _, _ = layout
    with pytest.raises(UserError, match="unknown method 'nope'; known: mlp-lm, .*, mlp-auto, .*knn"):
        make("nope", CTX)
    model = make("knn", CTX)
    with pytest.raises(RuntimeError, match="fit"):
        model.predict(Xtr)
    bad = Xtr.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        model.fit(bad, Ytr)
    with pytest.raises(ValueError, match=r"\(N, 2\)"):
        model.fit(Xtr, Ytr[:, :1])
    model.fit(Xtr, Ytr)
    with pytest.raises(ValueError, match="columns"):
        model.predict(Xtr[:, :3])
