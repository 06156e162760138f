"""The baselines magfuse must beat, all behind the one small interface the MLP shares (docs/baselines.md).

    from magfuse.learn.baselines import BASELINES, make_baseline
    model = make_baseline("wknn", seed=0, rssi_cols=[0, 1, 2, 3, 4], mag_cols=[5, 6, 7], anchor_xy=None)
    model.fit(X_train, Y_train).predict(X_test)          # (N, 2) positions in metres
    model.name, model.params()                           # "wknn", a JSON-serialisable dict

Every model takes X of shape (N, F), already min-max scaled to [-1, 1] by the caller, and Y of shape (N, 2),
positions in metres. Context a baseline needs beyond X and Y (which columns are RSSI or magnetic, where the
anchors stand) is given at construction; `make_baseline(name, **context)` passes each factory the whole
context and each takes what it needs, so an evaluation script can build every baseline the same way
(magfuse.learn.registry registers each of them as a method, beside the MLPs).

Every hyperparameter picked by internal cross-validation is picked on the training data passed to `fit`
only, with folds drawn from `seed`; every random draw (folds, trees, hidden layers, GP restarts) comes from
`seed`, so one seed gives one model.
"""

from __future__ import annotations

import math
import warnings
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from scipy.linalg import cho_factor, cho_solve, eigh
from scipy.spatial import cKDTree
from sklearn.ensemble import AdaBoostRegressor, GradientBoostingRegressor, RandomForestRegressor
from sklearn.exceptions import ConvergenceWarning
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import ConstantKernel, Matern, WhiteKernel
from sklearn.model_selection import KFold
from sklearn.multioutput import MultiOutputRegressor
from sklearn.neighbors import KNeighborsRegressor
from sklearn.svm import SVR
from sklearn.tree import DecisionTreeRegressor

from magfuse.errors import UserError

__all__ = [
    "BASELINES",
    "CONTEXT_KEYS",
    "AdaBoost",
    "Baseline",
    "Centroid",
    "ELM",
    "GPRadioMapKNN",
    "GradientBoosting",
    "KNN",
    "KernelELM",
    "MissingContextError",
    "OSELM",
    "PathLossKNN",
    "RandomForest",
    "SVRPerAxis",
    "WKNN",
    "WQS",
    "fit_log_distance",
    "make_baseline",
]

#: The context keys a factory understands; `make_baseline` rejects any other key (a typo is an error).
CONTEXT_KEYS = ("seed", "rssi_cols", "mag_cols", "anchor_xy", "height_diff")


class MissingContextError(UserError, ValueError):
    """A baseline needs context (e.g. anchor positions) that was not given. Both a UserError and a ValueError."""


# ---------------------------------------------------------------------------------------------- helpers


def _as_x(X: Any, n_features: int | None = None) -> np.ndarray:
    X = np.asarray(X, dtype=float)
    if X.ndim != 2:
        raise ValueError(f"X must be 2-D (N, F), got shape {X.shape}")
    if not np.all(np.isfinite(X)):
        raise ValueError("X contains NaN or inf (e.g. an anchor not heard): impute or drop before fitting")
    if n_features is not None and X.shape[1] != n_features:
        raise ValueError(f"X has {X.shape[1]} columns, the model was fitted on {n_features}")
    return X


def _as_xy(X: Any, Y: Any) -> tuple[np.ndarray, np.ndarray]:
    X = _as_x(X)
    Y = np.asarray(Y, dtype=float)
    if Y.ndim != 2 or Y.shape[1] != 2:
        raise ValueError(f"Y must be (N, 2) positions in metres, got shape {Y.shape}")
    if len(X) != len(Y):
        raise ValueError(f"X has {len(X)} rows, Y has {len(Y)}")
    if not np.all(np.isfinite(Y)):
        raise ValueError("Y contains NaN or inf")
    if len(X) < 2:
        raise ValueError("need at least 2 training points")
    return X, Y


def _mean_error(P: np.ndarray, Y: np.ndarray) -> float:
    """Mean Euclidean position error (m): the score every internal CV minimises."""
    return float(np.mean(np.linalg.norm(P - Y, axis=1)))


def _folds(n: int, n_splits: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    return list(KFold(n_splits=min(n_splits, n), shuffle=True, random_state=seed).split(np.arange(n)))


def _cv_rows(n: int, max_points: int, seed: int) -> np.ndarray:
    """The training rows a costly CV runs on: all of them, or a seeded random subset of `max_points`."""
    if n <= max_points:
        return np.arange(n)
    return np.sort(np.random.default_rng(seed).choice(n, max_points, replace=False))


def _jsonable(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return _jsonable(v.tolist())
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.floating):
        return float(v)
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def _cols(cols: Sequence[int] | None) -> list[int] | None:
    return None if cols is None else [int(c) for c in cols]


class Baseline(ABC):
    """Shared plumbing: `fit` validates and calls `_fit`; `predict` checks the model was fitted."""

    name = "baseline"
    #: the context keys this baseline's constructor takes (see CONTEXT_KEYS)
    context: tuple[str, ...] = ("seed",)

    def __init__(self, seed: int = 0):
        self.seed = int(seed)
        self.n_features_: int | None = None
        self.chosen_: dict[str, Any] = {}

    def fit(self, X: Any, Y: Any) -> Baseline:
        X, Y = _as_xy(X, Y)
        self.n_features_ = X.shape[1]
        self.chosen_ = {}
        self._fit(X, Y)
        return self

    def predict(self, X: Any) -> np.ndarray:
        if self.n_features_ is None:
            raise RuntimeError(f"{self.name}: call fit() before predict()")
        P = np.asarray(self._predict(_as_x(X, self.n_features_)), dtype=float)
        return P.reshape(-1, 2)

    def params(self) -> dict:
        """Settings, plus what internal CV chose (under "chosen", empty before fit); JSON-serialisable."""
        return _jsonable({"name": self.name, **self._settings(), "chosen": dict(self.chosen_)})

    @abstractmethod
    def _fit(self, X: np.ndarray, Y: np.ndarray) -> None: ...

    @abstractmethod
    def _predict(self, X: np.ndarray) -> np.ndarray: ...

    def _settings(self) -> dict:
        return {"seed": self.seed}

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self._settings()})"


# ---------------------------------------------------------------------------------- trivial reference


class Centroid(Baseline):
    """Predicts the mean training position everywhere: the floor every real model must clear."""

    name = "centroid"

    def _fit(self, X, Y):
        self.centre_ = Y.mean(axis=0)

    def _predict(self, X):
        return np.repeat(self.centre_[None, :], len(X), axis=0)


# ------------------------------------------------------------------------------------ nearest neighbours


class KNN(Baseline):
    """k-nearest neighbours, paper 001 Table 2: k = 5, Euclidean, uniform weights."""

    name = "knn"

    def __init__(self, k: int = 5, seed: int = 0):
        super().__init__(seed)
        self.k = int(k)

    def _fit(self, X, Y):
        self.model_ = KNeighborsRegressor(n_neighbors=min(self.k, len(X)), weights="uniform").fit(X, Y)

    def _predict(self, X):
        return self.model_.predict(X)

    def _settings(self):
        return {"seed": self.seed, "k": self.k, "metric": "euclidean", "weights": "uniform"}


class WKNN(Baseline):
    """Weighted kNN: weights 1/d; k picked by k-fold CV on the training set (mean Euclidean error)."""

    name = "wknn"
    K_GRID = (1, 2, 3, 4, 5, 6, 8, 10, 12)

    def __init__(self, k: int | None = None, cv_folds: int = 5, seed: int = 0):
        super().__init__(seed)
        self.k = None if k is None else int(k)
        self.cv_folds = int(cv_folds)

    def _fit(self, X, Y):
        k = self.k
        if k is None:
            grid = [g for g in self.K_GRID if g < len(X) * (1 - 1 / self.cv_folds)] or [1]
            scores = {g: 0.0 for g in grid}
            for tr, va in _folds(len(X), self.cv_folds, self.seed):
                for g in grid:
                    m = KNeighborsRegressor(n_neighbors=g, weights="distance").fit(X[tr], Y[tr])
                    scores[g] += _mean_error(m.predict(X[va]), Y[va]) * len(va) / len(X)
            k = min(grid, key=lambda g: (scores[g], g))
            self.chosen_["cv_error_m"] = {str(g): round(s, 4) for g, s in scores.items()}
        self.chosen_["k"] = k
        self.model_ = KNeighborsRegressor(n_neighbors=min(k, len(X)), weights="distance").fit(X, Y)

    def _predict(self, X):
        return self.model_.predict(X)

    def _settings(self):
        return {
            "seed": self.seed,
            "k": self.k if self.k is not None else f"cv over {list(self.K_GRID)}",
            "cv_folds": self.cv_folds,
            "weights": "1/d",
        }


# ---------------------------------------------------------------------------- trees (paper 001 Table 2)


class RandomForest(Baseline):
    """Random forest, paper 001 Table 2: 10 trees, all features, unlimited depth, min 5 samples to split."""

    name = "rf"

    def __init__(self, seed: int = 0):
        super().__init__(seed)

    def _fit(self, X, Y):
        self.model_ = RandomForestRegressor(
            n_estimators=10, max_features=None, max_depth=None, min_samples_split=5, random_state=self.seed
        ).fit(X, Y)

    def _predict(self, X):
        return self.model_.predict(X)

    def _settings(self):
        return {
            "seed": self.seed,
            "n_estimators": 10,
            "max_features": None,
            "max_depth": None,
            "min_samples_split": 5,
            "multi_output": "native",
        }


class AdaBoost(Baseline):
    """AdaBoost.R2, paper 001 Table 2: 50 estimators, tree base learner, linear loss; one model per axis."""

    name = "adaboost"

    def __init__(self, max_depth: int | None = None, seed: int = 0):
        super().__init__(seed)
        self.max_depth = max_depth

    def _fit(self, X, Y):
        base = DecisionTreeRegressor(max_depth=self.max_depth, random_state=self.seed)
        ada = AdaBoostRegressor(
            estimator=base, n_estimators=50, learning_rate=1.0, loss="linear", random_state=self.seed
        )
        self.model_ = MultiOutputRegressor(ada).fit(X, Y)

    def _predict(self, X):
        return self.model_.predict(X)

    def _settings(self):
        return {
            "seed": self.seed,
            "n_estimators": 50,
            "learning_rate": 1.0,
            "loss": "linear",
            "estimator": f"DecisionTreeRegressor(max_depth={self.max_depth})",
            "multi_output": "one model per axis",
        }


class GradientBoosting(Baseline):
    """Gradient boosting, paper 001 Table 2: 100 trees, rate 0.1, depth 3, subsample 1, min split 2; per axis."""

    name = "gb"

    def __init__(self, seed: int = 0):
        super().__init__(seed)

    def _fit(self, X, Y):
        gb = GradientBoostingRegressor(
            n_estimators=100,
            learning_rate=0.1,
            max_depth=3,
            subsample=1.0,
            min_samples_split=2,
            random_state=self.seed,
        )
        self.model_ = MultiOutputRegressor(gb).fit(X, Y)

    def _predict(self, X):
        return self.model_.predict(X)

    def _settings(self):
        return {
            "seed": self.seed,
            "n_estimators": 100,
            "learning_rate": 0.1,
            "max_depth": 3,
            "subsample": 1.0,
            "min_samples_split": 2,
            "loss": "squared_error",
            "multi_output": "one model per axis",
        }


# --------------------------------------------------------------------------------------------- kernels


class SVRPerAxis(Baseline):
    """RBF epsilon-SVR, one per axis; epsilon 0.1 m (paper 001); C and gamma by CV per axis.

    The grid holds paper 001's setting (C = 1, gamma = 'auto' = 1/F) and larger C / other widths around it.
    Above `max_cv_points` training rows the CV runs on a seeded random subset of them; the final fit uses all.
    """

    name = "svr"
    C_GRID = (1.0, 10.0, 100.0)
    GAMMA_FACTORS = (0.5, 1.0, 2.0, 4.0, 8.0)  # times 1/F ('auto')

    def __init__(
        self,
        C: float | None = None,
        gamma: float | None = None,
        cv_folds: int = 3,
        max_cv_points: int = 1500,
        seed: int = 0,
    ):
        super().__init__(seed)
        self.C, self.gamma, self.cv_folds, self.max_cv_points = C, gamma, int(cv_folds), int(max_cv_points)

    def _fit(self, X, Y):
        auto = 1.0 / X.shape[1]
        Cs = self.C_GRID if self.C is None else (float(self.C),)
        gammas = tuple(f * auto for f in self.GAMMA_FACTORS) if self.gamma is None else (float(self.gamma),)
        rows = _cv_rows(len(X), self.max_cv_points, self.seed)
        Xc, Yc = X[rows], Y[rows]
        folds = _folds(len(rows), self.cv_folds, self.seed)
        self.models_ = []
        for axis in range(2):
            best = (Cs[0], gammas[0])
            if len(Cs) * len(gammas) > 1:
                scores = {}
                for C in Cs:
                    for g in gammas:
                        err = 0.0
                        for tr, va in folds:
                            m = SVR(kernel="rbf", C=C, gamma=g, epsilon=0.1, tol=1e-3).fit(
                                Xc[tr], Yc[tr, axis]
                            )
                            err += float(np.abs(m.predict(Xc[va]) - Yc[va, axis]).sum())
                        scores[(C, g)] = err / len(rows)
                best = min(scores, key=lambda cg: (scores[cg], cg[0], cg[1]))
            self.chosen_["xy"[axis]] = {"C": best[0], "gamma": best[1]}
            self.models_.append(
                SVR(kernel="rbf", C=best[0], gamma=best[1], epsilon=0.1, tol=1e-3).fit(X, Y[:, axis])
            )

    def _predict(self, X):
        return np.column_stack([m.predict(X) for m in self.models_])

    def _settings(self):
        return {
            "seed": self.seed,
            "kernel": "rbf",
            "epsilon_m": 0.1,
            "tol": 1e-3,
            "C": self.C if self.C is not None else f"cv over {list(self.C_GRID)}",
            "gamma": self.gamma if self.gamma is not None else f"cv over {list(self.GAMMA_FACTORS)} x 1/F",
            "cv_folds": self.cv_folds,
            "max_cv_points": self.max_cv_points,
        }


def _sqdist(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    d = (A * A).sum(1)[:, None] + (B * B).sum(1)[None, :] - 2.0 * A @ B.T
    return np.maximum(d, 0.0)


class KernelELM(Baseline):
    """Kernel ELM with an RBF kernel, paper 004 eq. 14-16: beta = (I/C + K)^-1 T, f(x) = K(x, X) beta.

    K(x, y) = exp(-gamma |x - y|^2). C and gamma are picked by k-fold CV on the training data (an eigen-
    decomposition per fold and gamma makes every C on the grid cheap). T is centred on the training mean
    position (the mean is added back), the one departure from eq. 16: it acts as the output bias. Above
    `max_cv_points` training rows the CV runs on a seeded random subset of them; the final fit uses all.
    """

    name = "kelm"
    C_GRID = (1.0, 10.0, 1e2, 1e3, 1e4, 1e5)
    GAMMA_FACTORS = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0, 16.0)  # times 1/F

    def __init__(
        self,
        C: float | None = None,
        gamma: float | None = None,
        cv_folds: int = 5,
        max_cv_points: int = 1500,
        seed: int = 0,
    ):
        super().__init__(seed)
        self.C, self.gamma, self.cv_folds, self.max_cv_points = C, gamma, int(cv_folds), int(max_cv_points)

    def _fit(self, X, Y):
        Cs = self.C_GRID if self.C is None else (float(self.C),)
        base = 1.0 / X.shape[1]
        gammas = tuple(f * base for f in self.GAMMA_FACTORS) if self.gamma is None else (float(self.gamma),)
        C, gamma = Cs[0], gammas[0]
        if len(Cs) * len(gammas) > 1:
            rows = _cv_rows(len(X), self.max_cv_points, self.seed)
            Xc, Yc = X[rows], Y[rows]
            D = _sqdist(Xc, Xc)
            scores = {(c, g): 0.0 for c in Cs for g in gammas}
            for tr, va in _folds(len(rows), self.cv_folds, self.seed):
                mu = Yc[tr].mean(axis=0)
                for g in gammas:
                    lam, V = eigh(np.exp(-g * D[np.ix_(tr, tr)]))
                    VtT = V.T @ (Yc[tr] - mu)
                    Kva_V = np.exp(-g * D[np.ix_(va, tr)]) @ V
                    for c in Cs:
                        P = Kva_V @ (VtT / (np.maximum(lam, 0.0) + 1.0 / c)[:, None]) + mu
                        scores[(c, g)] += _mean_error(P, Yc[va]) * len(va) / len(rows)
            C, gamma = min(scores, key=lambda cg: (scores[cg], cg[0], cg[1]))
        self.chosen_.update(C=C, gamma=gamma)
        self.X_, self.mu_, self.gamma_ = X.copy(), Y.mean(axis=0), gamma
        K = np.exp(-gamma * _sqdist(X, X))
        K[np.diag_indices_from(K)] += 1.0 / C
        self.beta_ = cho_solve(cho_factor(K, lower=True), Y - self.mu_)

    def _predict(self, X):
        return np.exp(-self.gamma_ * _sqdist(X, self.X_)) @ self.beta_ + self.mu_

    def _settings(self):
        return {
            "seed": self.seed,
            "kernel": "rbf exp(-gamma |x-y|^2)",
            "C": self.C if self.C is not None else f"cv over {list(self.C_GRID)}",
            "gamma": self.gamma if self.gamma is not None else f"cv over {list(self.GAMMA_FACTORS)} x 1/F",
            "cv_folds": self.cv_folds,
            "max_cv_points": self.max_cv_points,
            "target_centring": True,
        }


# ------------------------------------------------------------------------------------------- ELM family


def _sigmoid(Z: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * Z))


class ELM(Baseline):
    """Extreme learning machine (paper 004 eq. 8-12): random sigmoid hidden layer, least-squares output.

    Input weights and biases ~ U(-1, 1) from `seed`. The output weights solve the least-squares problem with
    a tiny ridge (H'H + ridge I) beta = H'T, which is H^+ T of eq. 12 made numerically safe. The hidden size
    is picked by k-fold CV on the training data unless given.
    """

    name = "elm"
    HIDDEN_GRID = (25, 50, 100, 200, 400)

    def __init__(self, n_hidden: int | None = None, ridge: float = 1e-6, cv_folds: int = 5, seed: int = 0):
        super().__init__(seed)
        self.n_hidden = None if n_hidden is None else int(n_hidden)
        self.ridge, self.cv_folds = float(ridge), int(cv_folds)

    def _hidden_layer(self, n_features: int, n_hidden: int) -> tuple[np.ndarray, np.ndarray]:
        rng = np.random.default_rng(self.seed)
        W = rng.uniform(-1.0, 1.0, size=(n_features, n_hidden))
        b = rng.uniform(-1.0, 1.0, size=n_hidden)
        return W, b

    def _solve(self, H: np.ndarray, T: np.ndarray) -> np.ndarray:
        A = H.T @ H
        A[np.diag_indices_from(A)] += self.ridge
        return cho_solve(cho_factor(A, lower=True), H.T @ T)

    def _pick_hidden(self, X: np.ndarray, Y: np.ndarray) -> int:
        if self.n_hidden is not None:
            return self.n_hidden
        n_train = int(len(X) * (1 - 1 / self.cv_folds))
        grid = [h for h in self.HIDDEN_GRID if h <= n_train] or [max(1, n_train)]
        scores = {h: 0.0 for h in grid}
        folds = _folds(len(X), self.cv_folds, self.seed)
        for h in grid:
            W, b = self._hidden_layer(X.shape[1], h)
            H = _sigmoid(X @ W + b)
            for tr, va in folds:
                scores[h] += _mean_error(H[va] @ self._solve(H[tr], Y[tr]), Y[va]) * len(va) / len(X)
        self.chosen_["cv_error_m"] = {str(h): round(s, 4) for h, s in scores.items()}
        return min(grid, key=lambda h: (scores[h], h))

    def _fit(self, X, Y):
        h = self._pick_hidden(X, Y)
        self.chosen_["n_hidden"] = h
        self.W_, self.b_ = self._hidden_layer(X.shape[1], h)
        self.beta_ = self._solve(_sigmoid(X @ self.W_ + self.b_), Y)

    def _predict(self, X):
        return _sigmoid(X @ self.W_ + self.b_) @ self.beta_

    def _settings(self):
        return {
            "seed": self.seed,
            "activation": "sigmoid",
            "init": "W, b ~ U(-1, 1)",
            "n_hidden": self.n_hidden if self.n_hidden is not None else f"cv over {list(self.HIDDEN_GRID)}",
            "ridge": self.ridge,
            "cv_folds": self.cv_folds,
        }


class OSELM(ELM):
    """Online sequential ELM: an initial batch, then chunks in the order given, by recursive least squares.

    P0 = (H0'H0 + ridge I)^-1, beta0 = P0 H0'T0; per chunk (H, T):
    P <- P - P H' (I + H P H')^-1 H P,  beta <- beta + P H' (T - H beta).
    With the same seed, hidden size and ridge this equals batch ELM on the same data (up to rounding). The
    hidden size is picked by the same CV as ELM (batch solves: the fits are identical), then the final model
    is learned sequentially.
    """

    name = "oselm"

    def __init__(
        self,
        n_hidden: int | None = None,
        ridge: float = 1e-6,
        n_init: int | None = None,
        chunk_size: int = 20,
        cv_folds: int = 5,
        seed: int = 0,
    ):
        super().__init__(n_hidden=n_hidden, ridge=ridge, cv_folds=cv_folds, seed=seed)
        self.n_init = None if n_init is None else int(n_init)
        self.chunk_size = int(chunk_size)

    def _fit(self, X, Y):
        h = self._pick_hidden(X, Y)
        self.W_, self.b_ = self._hidden_layer(X.shape[1], h)
        H = _sigmoid(X @ self.W_ + self.b_)
        n0 = min(len(X), self.n_init if self.n_init is not None else max(h, 50))
        A = H[:n0].T @ H[:n0]
        A[np.diag_indices_from(A)] += self.ridge
        P = cho_solve(cho_factor(A, lower=True), np.eye(h))
        beta = P @ H[:n0].T @ Y[:n0]
        n_chunks = 0
        for start in range(n0, len(X), self.chunk_size):
            Hk, Tk = H[start : start + self.chunk_size], Y[start : start + self.chunk_size]
            PHt = P @ Hk.T
            S = np.eye(len(Hk)) + Hk @ PHt
            P = P - PHt @ np.linalg.solve(S, PHt.T)
            P = 0.5 * (P + P.T)
            beta = beta + P @ Hk.T @ (Tk - Hk @ beta)
            n_chunks += 1
        self.beta_ = beta
        self.chosen_.update(n_hidden=h, n_init=n0, n_chunks=n_chunks)

    def _settings(self):
        s = super()._settings()
        s.update(
            n_init=self.n_init if self.n_init is not None else "max(n_hidden, 50)", chunk_size=self.chunk_size
        )
        return s


# ------------------------------------------------------------------------------ radio maps (paper 003)


def _map_grid(Y: np.ndarray, step: float, max_gap: float) -> np.ndarray:
    """Grid points at `step` over the training positions' bounding box, within `max_gap` of a training point."""
    lo, hi = Y.min(axis=0), Y.max(axis=0)
    xs = lo[0] + step * np.arange(int(np.floor((hi[0] - lo[0]) / step + 1e-9)) + 1)
    ys = lo[1] + step * np.arange(int(np.floor((hi[1] - lo[1]) / step + 1e-9)) + 1)
    G = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1).reshape(-1, 2)
    d, _ = cKDTree(Y).query(G)
    return G[d <= max_gap]


class _RadioMapKNN(Baseline):
    """A dense synthetic radio map (grid positions -> expected signals), then weighted kNN in signal space."""

    def __init__(self, grid_step: float = 0.2, max_gap: float = 1.0, k: int = 4, seed: int = 0):
        super().__init__(seed)
        self.grid_step, self.max_gap, self.k = float(grid_step), float(max_gap), int(k)

    @abstractmethod
    def _build_map(self, X: np.ndarray, Y: np.ndarray, G: np.ndarray) -> tuple[np.ndarray, list[int]]: ...

    def _fit(self, X, Y):
        G = _map_grid(Y, self.grid_step, self.max_gap)
        M, self.map_cols_ = self._build_map(X, Y, G)
        self.grid_, self.map_ = G, M
        self.chosen_["grid_points"] = len(G)
        self.matcher_ = KNeighborsRegressor(n_neighbors=min(self.k, len(G)), weights="distance").fit(M, G)

    def _predict(self, X):
        return self.matcher_.predict(X[:, self.map_cols_])

    def _settings(self):
        return {
            "seed": self.seed,
            "grid_step_m": self.grid_step,
            "max_gap_m": self.max_gap,
            "k": self.k,
            "match_weights": "1/d",
        }


class GPRadioMapKNN(_RadioMapKNN):
    """Paper 003: one GP per signal column over position, kernel c * Matern(l, nu) + white noise, then kNN.

    Hyperparameters (c, l, noise) maximise the log marginal likelihood on the training data; nu is chosen
    from NU_GRID the same way. Above `max_opt_points` training points the hyperparameters are optimised on a
    seeded random subset and the GP is then conditioned on every point. By default every column is mapped
    (RSSI and magnetic alike); `cols` restricts it.
    """

    name = "gp_knn"
    NU_GRID = (0.5, 1.5, 2.5)

    def __init__(
        self,
        cols: Sequence[int] | None = None,
        nu: float | None = None,
        grid_step: float = 0.2,
        max_gap: float = 1.0,
        k: int = 4,
        max_opt_points: int = 300,
        seed: int = 0,
    ):
        super().__init__(grid_step=grid_step, max_gap=max_gap, k=k, seed=seed)
        self.cols = _cols(cols)
        self.nu = nu
        self.max_opt_points = int(max_opt_points)

    def _gp(
        self, nu: float, optimizer: str | None = "fmin_l_bfgs_b", kernel=None
    ) -> GaussianProcessRegressor:
        if kernel is None:
            kernel = ConstantKernel(1.0, (1e-3, 1e3)) * Matern(1.0, (0.05, 50.0), nu=nu) + WhiteKernel(
                0.1, (1e-6, 10.0)
            )
        return GaussianProcessRegressor(
            kernel=kernel,
            normalize_y=True,
            optimizer=optimizer,
            n_restarts_optimizer=0,
            random_state=self.seed,
        )

    def _build_map(self, X, Y, G):
        cols = list(range(X.shape[1])) if self.cols is None else self.cols
        rng = np.random.default_rng(self.seed)
        opt = np.arange(len(X))
        if len(X) > self.max_opt_points:
            opt = np.sort(rng.choice(len(X), self.max_opt_points, replace=False))
        nus = self.NU_GRID if self.nu is None else (float(self.nu),)
        M = np.empty((len(G), len(cols)))
        kernels = {}
        for j, c in enumerate(cols):
            best = None
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ConvergenceWarning)
                for nu in nus:
                    gp = self._gp(nu).fit(Y[opt], X[opt, c])
                    lml = gp.log_marginal_likelihood_value_
                    if best is None or lml > best[0]:
                        best = (lml, nu, gp)
                assert best is not None
                _, nu, gp = best
                if len(opt) < len(X):
                    gp = self._gp(nu, optimizer=None, kernel=gp.kernel_).fit(Y, X[:, c])
            M[:, j] = gp.predict(G)
            kernels[str(c)] = {"nu": nu, "kernel": str(gp.kernel_)}
        self.chosen_["gp"] = kernels
        return M, cols

    def _settings(self):
        s = super()._settings()
        s.update(
            cols=self.cols if self.cols is not None else "all",
            kernel="ConstantKernel * Matern(nu) + WhiteKernel, normalize_y",
            nu=self.nu if self.nu is not None else f"max LML over {list(self.NU_GRID)}",
            max_opt_points=self.max_opt_points,
        )
        return s


def fit_log_distance(
    d: np.ndarray, rssi: np.ndarray, d0: float = 1.0, p0: float | None = None
) -> tuple[float, float]:
    """Least-squares fit of P(d) = P0 - 10 n log10(d / d0); returns (P0, n). With `p0` given, fits n only."""
    x = -10.0 * np.log10(np.asarray(d, dtype=float) / d0)
    y = np.asarray(rssi, dtype=float)
    if p0 is not None:
        return float(p0), float(np.dot(x, y - p0) / np.dot(x, x))
    A = np.column_stack([np.ones_like(x), x])
    (P0, n), *_ = np.linalg.lstsq(A, y, rcond=None)
    return float(P0), float(n)


class PathLossKNN(_RadioMapKNN):
    """Paper 003: log-distance path loss P0 - 10 n log10(d / 1 m) fitted per anchor, a synthetic map, kNN.

    Needs the anchor positions (`anchor_xy`, one (x, y) in metres per RSSI column, in the same order as
    `rssi_cols`) and raises MissingContextError without them. Only RSSI columns are used. P0 and n are fitted
    by least squares in the units of the given columns (dBm if unscaled; the caller's min-max scaling is
    affine, so the model keeps its form). `height_diff` is the anchor-to-node height difference (m) for a 3D
    distance; distances are floored at `d_min`.
    """

    name = "pathloss_knn"
    context = ("seed", "rssi_cols", "anchor_xy", "height_diff")

    def __init__(
        self,
        anchor_xy: Any = None,
        rssi_cols: Sequence[int] | None = None,
        height_diff: float | None = 0.0,
        p0: Sequence[float] | None = None,
        d0: float = 1.0,
        d_min: float = 0.1,
        grid_step: float = 0.2,
        max_gap: float = 1.0,
        k: int = 4,
        seed: int = 0,
    ):
        super().__init__(grid_step=grid_step, max_gap=max_gap, k=k, seed=seed)
        if anchor_xy is None:
            raise MissingContextError(
                "pathloss_knn needs the anchor positions: pass anchor_xy, one (x, y) in metres per RSSI column; "
                "it will not guess where the anchors are"
            )
        A = np.asarray(anchor_xy, dtype=float)
        if A.ndim != 2 or A.shape[1] != 2 or len(A) == 0:
            raise MissingContextError(f"anchor_xy must be (A, 2) positions in metres, got shape {A.shape}")
        if not np.all(np.isfinite(A)):
            unknown = [i for i in range(len(A)) if not np.all(np.isfinite(A[i]))]
            raise MissingContextError(
                f"pathloss_knn needs every anchor's position; anchor(s) {unknown} have none (NaN)"
            )
        self.rssi_cols = _cols(rssi_cols)
        if self.rssi_cols is not None and not self.rssi_cols:
            raise MissingContextError(
                "pathloss_knn needs RSSI columns; this feature set has none (rssi_cols=[])"
            )
        if self.rssi_cols is not None and len(self.rssi_cols) != len(A):
            raise MissingContextError(
                f"anchor_xy has {len(A)} anchors but rssi_cols names {len(self.rssi_cols)} columns; "
                "give one anchor position per RSSI column, in the same order"
            )
        self.anchor_xy = A
        self.height_diff = float(height_diff or 0.0)
        self.p0 = None if p0 is None else [float(v) for v in p0]
        self.d0, self.d_min = float(d0), float(d_min)

    def _distances(self, P: np.ndarray) -> np.ndarray:
        dxy = np.linalg.norm(P[:, None, :] - self.anchor_xy[None, :, :], axis=2)
        return np.maximum(np.sqrt(dxy**2 + self.height_diff**2), self.d_min)

    def _build_map(self, X, Y, G):
        cols = self.rssi_cols if self.rssi_cols is not None else list(range(X.shape[1]))
        if len(cols) != len(self.anchor_xy):
            raise MissingContextError(
                f"X has {X.shape[1]} columns and no rssi_cols were given, but there are {len(self.anchor_xy)} "
                "anchors: pass rssi_cols (one column per anchor, in anchor order)"
            )
        D, DG = self._distances(Y), self._distances(G)
        fits = [
            fit_log_distance(D[:, a], X[:, c], self.d0, None if self.p0 is None else self.p0[a])
            for a, c in enumerate(cols)
        ]
        self.p0_ = np.array([f[0] for f in fits])
        self.n_ = np.array([f[1] for f in fits])
        self.chosen_.update(P0=self.p0_, n=self.n_)
        M = self.p0_[None, :] - 10.0 * self.n_[None, :] * np.log10(DG / self.d0)
        return M, cols

    def _settings(self):
        s = super()._settings()
        s.update(
            anchor_xy=self.anchor_xy,
            rssi_cols=self.rssi_cols if self.rssi_cols is not None else "all",
            height_diff_m=self.height_diff,
            p0=self.p0 if self.p0 is not None else "fitted",
            d0_m=self.d0,
            d_min_m=self.d_min,
        )
        return s


# ------------------------------------------------------------------------------------- WQS (paper 002)


class WQS(Baseline):
    """Weight Quick Selection, paper 002 Algorithm 1: per-type thresholds vote, three best points combined.

    For a query, each reference point j gets w_j = the number of features i with |x_i - ref_ji| < delta of
    the feature's signal type (RSSI, magnetic, other). The three points with the largest w (ties broken by the
    smaller sum of |x_i - ref_ji| / delta_i, which the paper leaves open) are combined as printed:
    P = ((w1 + w2) P1 + (w2 + w3) P2 + (w1 + w3) P3) / (2 (w1 + w2 + w3)); equal weights if all are 0.
    The paper's deltas are in raw units (WiFi 5 dBm, magnetic 100); X here is scaled to [-1, 1], so each
    type's delta is picked by k-fold CV on the training data from DELTA_GRID unless given (on a seeded random
    subset of `max_cv_points` training rows when there are more).
    """

    name = "wqs"
    context = ("seed", "rssi_cols", "mag_cols")
    DELTA_GRID = (0.05, 0.1, 0.2, 0.4, 0.8)

    def __init__(
        self,
        rssi_cols: Sequence[int] | None = None,
        mag_cols: Sequence[int] | None = None,
        deltas: dict[str, float] | None = None,
        cv_folds: int = 5,
        max_cv_points: int = 1500,
        seed: int = 0,
    ):
        super().__init__(seed)
        self.rssi_cols, self.mag_cols = _cols(rssi_cols), _cols(mag_cols)
        overlap = set(self.rssi_cols or ()) & set(self.mag_cols or ())
        if overlap:
            raise ValueError(f"columns {sorted(overlap)} are in both rssi_cols and mag_cols")
        self.deltas = None if deltas is None else {str(k): float(v) for k, v in deltas.items()}
        self.cv_folds, self.max_cv_points = int(cv_folds), int(max_cv_points)

    def _groups(self, n_features: int) -> dict[str, list[int]]:
        rssi, mag = self.rssi_cols or [], self.mag_cols or []
        for c in rssi + mag:
            if not 0 <= c < n_features:
                raise ValueError(f"column {c} is out of range for X with {n_features} columns")
        other = [c for c in range(n_features) if c not in set(rssi) | set(mag)]
        groups = {"rssi": rssi, "mag": mag, "other": other}
        return {g: cols for g, cols in groups.items() if cols}

    @staticmethod
    def _combine(Yref: np.ndarray, absdiff: np.ndarray, delta_vec: np.ndarray) -> np.ndarray:
        """absdiff: (Q, R, F) |x - ref|; returns (Q, 2) WQS positions."""
        ratio = absdiff / delta_vec
        w = (ratio < 1.0).sum(axis=2).astype(float)
        l1 = ratio.sum(axis=2)
        key = w - l1 / (l1.max(axis=1, keepdims=True) + 1.0)  # ties in w broken by smaller l1, stays in w
        top = np.argpartition(-key, 2, axis=1)[:, :3] if key.shape[1] > 3 else np.argsort(-key, axis=1)
        order = np.argsort(-np.take_along_axis(key, top, axis=1), axis=1, kind="stable")
        top = np.take_along_axis(top, order, axis=1)
        if top.shape[1] < 3:
            top = np.concatenate([top, np.repeat(top[:, -1:], 3 - top.shape[1], axis=1)], axis=1)
        w1, w2, w3 = (np.take_along_axis(w, top[:, i : i + 1], axis=1)[:, 0] for i in range(3))
        P1, P2, P3 = (Yref[top[:, i]] for i in range(3))
        total = 2.0 * (w1 + w2 + w3)
        out = ((w1 + w2)[:, None] * P1 + (w2 + w3)[:, None] * P2 + (w1 + w3)[:, None] * P3) / np.where(
            total > 0, total, 1.0
        )[:, None]
        zero = total == 0
        out[zero] = (P1[zero] + P2[zero] + P3[zero]) / 3.0
        return out

    @staticmethod
    def _chunks(n_query: int, ref_size: int) -> range:
        """Query-row chunk starts so one (chunk, R, F) array stays near 2 M floats (16 MB)."""
        return range(0, n_query, max(1, min(512, int(2e6 // max(1, ref_size)))))

    def _predict_with(self, Xref, Yref, Xq, delta_vec) -> np.ndarray:
        out = np.empty((len(Xq), 2))
        starts = self._chunks(len(Xq), Xref.size)
        for s in starts:
            sl = slice(s, s + starts.step)
            out[sl] = self._combine(Yref, np.abs(Xq[sl, None, :] - Xref[None, :, :]), delta_vec)
        return out

    def _delta_vec(
        self, groups: dict[str, list[int]], deltas: dict[str, float], n_features: int
    ) -> np.ndarray:
        v = np.empty(n_features)
        for g, cols in groups.items():
            v[cols] = deltas[g]
        return v

    def _fit(self, X, Y):
        groups = self._groups(X.shape[1])
        if self.deltas is not None:
            missing = [g for g in groups if g not in self.deltas]
            if missing:
                raise ValueError(f"deltas lacks a threshold for signal type(s) {missing}")
            deltas = {g: self.deltas[g] for g in groups}
        else:
            names = list(groups)
            combos = [{}]
            for g in names:
                combos = [{**c, g: d} for c in combos for d in self.DELTA_GRID]
            vecs = [self._delta_vec(groups, c, X.shape[1]) for c in combos]
            rows = _cv_rows(len(X), self.max_cv_points, self.seed)
            Xc, Yc = X[rows], Y[rows]
            scores = np.zeros(len(combos))
            for tr, va in _folds(len(rows), self.cv_folds, self.seed):
                starts = self._chunks(len(va), Xc[tr].size)
                for s in starts:
                    q = va[s : s + starts.step]
                    ad = np.abs(Xc[q][:, None, :] - Xc[tr][None, :, :])
                    for i, v in enumerate(vecs):
                        err = np.linalg.norm(self._combine(Yc[tr], ad, v) - Yc[q], axis=1)
                        scores[i] += err.sum() / len(rows)
            best = min(range(len(combos)), key=lambda i: (float(scores[i]), i))
            deltas = combos[best]
            self.chosen_["cv_error_m"] = round(scores[best], 4)
        self.chosen_["deltas"] = deltas
        self.chosen_["groups"] = groups
        self.delta_vec_ = self._delta_vec(groups, deltas, X.shape[1])
        self.X_, self.Y_ = X.copy(), Y.copy()

    def _predict(self, X):
        return self._predict_with(self.X_, self.Y_, X, self.delta_vec_)

    def _settings(self):
        return {
            "seed": self.seed,
            "rssi_cols": self.rssi_cols,
            "mag_cols": self.mag_cols,
            "deltas": self.deltas if self.deltas is not None else f"cv over {list(self.DELTA_GRID)} per type",
            "cv_folds": self.cv_folds,
            "max_cv_points": self.max_cv_points,
            "top": 3,
        }


# ------------------------------------------------------------------------------------------- registry


def _factory(cls: type[Baseline]) -> Callable[..., Baseline]:
    keys = cls.context

    def make(**context: Any) -> Baseline:
        return cls(**{k: context[k] for k in keys if k in context})

    make.__name__ = f"make_{cls.name}"
    make.__doc__ = f"{cls.__name__} from a context dict (uses {', '.join(keys)}; ignores the rest)."
    return make


#: name -> factory(**context) -> a fresh, unfitted baseline. Context keys: CONTEXT_KEYS.
BASELINES: dict[str, Callable[..., Baseline]] = {
    cls.name: _factory(cls)
    for cls in (
        Centroid,
        KNN,
        WKNN,
        RandomForest,
        AdaBoost,
        GradientBoosting,
        SVRPerAxis,
        KernelELM,
        ELM,
        OSELM,
        GPRadioMapKNN,
        PathLossKNN,
        WQS,
    )
}


def make_baseline(name: str, **context: Any) -> Baseline:
    """A fresh baseline by registry name. Unknown names or context keys raise ValueError.

    `pathloss_knn` raises MissingContextError (a UserError and a ValueError) when `anchor_xy` is missing.
    """
    if name not in BASELINES:
        raise ValueError(f"unknown baseline {name!r}; known: {', '.join(BASELINES)}")
    unknown = sorted(set(context) - set(CONTEXT_KEYS))
    if unknown:
        raise ValueError(f"unknown context key(s) {unknown}; known: {', '.join(CONTEXT_KEYS)}")
    return BASELINES[name](**context)
