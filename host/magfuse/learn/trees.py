"""The tree ensembles of paper 001 (Table 2): random forest, AdaBoost.R2 and gradient boosting.

Each registers itself in magfuse.learn.registry (magfuse.learn.baseline.register_baseline); their settings
and how they differ from the paper are in docs/baselines.md.
"""

from __future__ import annotations

from sklearn.ensemble import AdaBoostRegressor, GradientBoostingRegressor, RandomForestRegressor
from sklearn.multioutput import MultiOutputRegressor
from sklearn.tree import DecisionTreeRegressor

from magfuse.learn.baseline import Baseline, register_baseline

__all__ = ["AdaBoost", "GradientBoosting", "RandomForest"]


@register_baseline
class RandomForest(Baseline):
    """Random forest, paper 001 Table 2: 10 trees, all features, unlimited depth, min 5 samples to split."""

    name = "rf"

    def __init__(self, seed: int = 0):
        super().__init__(seed)

    def _fit(self, X, Y):
        self.model_ = RandomForestRegressor(
            n_estimators=10,
            max_features=None,  # pyright: ignore[reportArgumentType]  (sklearn is untyped: "float" from its default)
            max_depth=None,
            min_samples_split=5,
            random_state=self.seed,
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


@register_baseline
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


@register_baseline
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
