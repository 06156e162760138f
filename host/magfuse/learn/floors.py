"""Floors: the floor of a scan first, then its position by that floor's model (docs/scan.md).

    pos = FloorPositioner("wknn", ctx_of).fit(X, Y, floor)   # ctx_of(rows) -> the Context of those rows
    xy, floor = pos.predict(X)

The floor classifier is scikit-learn's random forest (FLOOR_TREES trees, seeded) over the same scaled
features as the position; each floor's position model is the named registry method fitted on that
floor's training rows alone, so x and y never mix two floors' fingerprints. A site of one floor has one
model and the classifier always answers that floor. (Seed 001 regresses z after x and y instead; a floor
is a class here because a robot is on one floor, never between two.)
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from magfuse.errors import UserError
from magfuse.learn.registry import Context

FLOOR_TREES = 100
MIN_FLOOR_ROWS = 3  # the fewest training rows a floor needs for a model of its own


class FloorClassifier:
    """The floor of each row of X (scaled features): a seeded random forest; one floor: always it."""

    def __init__(self, seed: int = 0, n_estimators: int = FLOOR_TREES):
        self.seed, self.n_estimators = int(seed), int(n_estimators)
        self.floors_: np.ndarray | None = None
        self.model_ = None

    def fit(self, X, floor) -> FloorClassifier:
        from sklearn.ensemble import RandomForestClassifier

        floor = np.asarray(floor, dtype=int)
        self.floors_ = np.unique(floor)
        self.model_ = None
        if len(self.floors_) > 1:
            self.model_ = RandomForestClassifier(n_estimators=self.n_estimators, random_state=self.seed).fit(
                np.asarray(X, dtype=float), floor
            )
        return self

    def predict(self, X) -> np.ndarray:
        if self.floors_ is None:
            raise UserError("the floor classifier is not trained; fit it first")
        if self.model_ is None:
            return np.full(len(X), self.floors_[0], dtype=int)
        return np.asarray(self.model_.predict(np.asarray(X, dtype=float)), dtype=int)


class FloorPositioner:
    """A floor classifier, then per floor the named method's position model (magfuse.learn.methods.fit)."""

    def __init__(self, method: str, ctx_of: Callable[[np.ndarray], Context], seed: int = 0):
        self.method, self.ctx_of, self.seed = method, ctx_of, int(seed)
        self.classifier_ = FloorClassifier(seed)
        self.models_: dict[int, Any] = {}
        self.infos_: dict[int, dict] = {}

    def fit(self, X, Y, floor) -> FloorPositioner:
        """Fit on training rows X (scaled), Y (metres), floor (int per row)."""
        from magfuse.learn import methods

        X, Y, floor = np.asarray(X, dtype=float), np.asarray(Y, dtype=float), np.asarray(floor, dtype=int)
        self.classifier_.fit(X, floor)
        self.models_, self.infos_ = {}, {}
        for f in np.unique(floor):
            rows = np.flatnonzero(floor == f)
            if len(rows) < MIN_FLOOR_ROWS:
                raise UserError(
                    f"floor {f} has {len(rows)} training scans, fewer than the {MIN_FLOOR_ROWS} a floor's "
                    "position model needs"
                )
            model, info = methods.fit(self.method, self.ctx_of(rows), X[rows], Y[rows])
            self.models_[int(f)], self.infos_[int(f)] = model, info
        return self

    def predict(self, X) -> tuple[np.ndarray, np.ndarray]:
        """(positions (N, 2) metres, floors (N,)): each row's floor, then its position by that floor's model."""
        X = np.asarray(X, dtype=float)
        floor = self.classifier_.predict(X)
        xy = np.zeros((len(X), 2))
        for f, model in self.models_.items():
            rows = np.flatnonzero(floor == f)
            if len(rows):
                xy[rows] = model.predict(X[rows])
        return xy, floor
