"""The baselines that answer with training positions themselves: the centroid floor, kNN and weighted kNN.

centroid predicts the mean training position everywhere, the floor every method must clear; knn is paper
001's (Table 2); wknn the standard weighted-kNN fingerprinting baseline (docs/baselines.md). Each registers
itself in magfuse.learn.registry (magfuse.learn.baseline.register_baseline).
"""

from __future__ import annotations

import numpy as np
from sklearn.neighbors import KNeighborsRegressor

from magfuse.learn.baseline import Baseline, kfolds, mean_error, register_baseline

__all__ = ["KNN", "WKNN", "Centroid"]


@register_baseline
class Centroid(Baseline):
    """Predicts the mean training position everywhere: the floor every real model must clear."""

    name = "centroid"

    def _fit(self, X, Y):
        self.centre_ = Y.mean(axis=0)

    def _predict(self, X):
        return np.repeat(self.centre_[None, :], len(X), axis=0)


@register_baseline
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


@register_baseline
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
            for tr, va in kfolds(len(X), self.cv_folds, self.seed):
                for g in grid:
                    m = KNeighborsRegressor(n_neighbors=g, weights="distance").fit(X[tr], Y[tr])
                    scores[g] += mean_error(m.predict(X[va]), Y[va]) * len(va) / len(X)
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
