"""What every baseline shares (docs/baselines.md): the Baseline class, the checks of X and Y, the internal
cross-validation helpers, and how a baseline enters the method registry.

    @register_baseline                     # registers "knn", made from a Context (from_context)
    class KNN(Baseline):
        name = "knn"
        context = ("seed",)                # what its constructor takes of CONTEXT_KEYS
        def _fit(self, X, Y): ...
        def _predict(self, X): ...

Every model takes X of shape (N, F), already min-max scaled to [-1, 1] by the caller, and Y of shape (N, 2),
positions in metres. What a baseline needs beyond X and Y (which columns are RSSI or magnetic, where the
anchors stand) is given at construction; the registry's factory (from_context) derives it from the Context
(magfuse.learn.registry) and passes each baseline the keys it names in `context`.

Every hyperparameter picked by internal cross-validation is picked on the training data passed to `fit`
only, with folds drawn from `seed`; every random draw (folds, trees, hidden layers, GP restarts) comes from
`seed`, so one seed gives one model.

The baselines, one module per family: magfuse.learn.neighbours (centroid, knn, wknn), .trees (rf, adaboost,
gb), .kernels (svr, kelm), .elm (elm, oselm), .radiomap (gp_knn, pathloss_knn), .wqs (wqs), .bayes
(bayes).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Sequence
from functools import partial
from typing import Any, TypeVar

import numpy as np
from sklearn.model_selection import KFold

from magfuse.errors import UserError
from magfuse.features import features_from_arrays, parse_feature_set
from magfuse.learn.registry import Context, register

__all__ = [
    "CONTEXT_KEYS",
    "Baseline",
    "MissingContextError",
    "as_cols",
    "cv_rows",
    "from_context",
    "kfolds",
    "mean_error",
    "register_baseline",
]

#: What the registry's factory gives a baseline (from_context); each takes the keys it names in `context`.
CONTEXT_KEYS = ("seed", "rssi_cols", "mag_cols", "anchor_xy")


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


def mean_error(P: np.ndarray, Y: np.ndarray) -> float:
    """Mean Euclidean position error (m): the score every internal CV minimises."""
    return float(np.mean(np.linalg.norm(P - Y, axis=1)))


def kfolds(n: int, n_splits: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Shuffled k-fold (train, validation) row indices of n rows, folds drawn from seed (at most n folds)."""
    return list(KFold(n_splits=min(n_splits, n), shuffle=True, random_state=seed).split(np.arange(n)))


def cv_rows(n: int, max_points: int, seed: int) -> np.ndarray:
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


def as_cols(cols: Sequence[int] | None) -> list[int] | None:
    return None if cols is None else [int(c) for c in cols]


class Baseline(ABC):
    """Shared plumbing: `fit` validates and calls `_fit`; `predict` checks the model was fitted."""

    name = "baseline"
    #: what this baseline's constructor takes of the registry's context (CONTEXT_KEYS)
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


B = TypeVar("B", bound=type[Baseline])


def from_context(cls: type[Baseline], ctx: Context) -> Baseline:
    """A fresh `cls` given what it takes of CONTEXT_KEYS: the seed, the columns of X that are RSSI and
    magnetic (from the feature set and the survey's anchors), the anchors' positions."""
    d = ctx.dataset
    if d is None:
        raise UserError(f"the baseline {cls.name} needs the survey (its anchors and feature widths)")
    uses_rssi, _part = parse_feature_set(ctx.fset)
    n_rssi = len(d.anchor_ids) if uses_rssi else 0
    width = features_from_arrays(
        d.rssi[:1] if d.rssi is not None else None, d.mag[:1] if d.mag is not None else None, ctx.fset
    ).shape[1]
    context = {
        "rssi_cols": list(range(n_rssi)),
        "mag_cols": list(range(n_rssi, width)),
        "anchor_xy": d.anchor_xy,
        "seed": ctx.seed,
    }
    return cls(**{k: context[k] for k in cls.context if k in context})


def register_baseline(cls: B) -> B:
    """Class decorator: enter the baseline in the method registry under cls.name (kind "baseline"), made
    from a Context by from_context."""
    register(cls.name, partial(from_context, cls), "baseline")
    return cls
