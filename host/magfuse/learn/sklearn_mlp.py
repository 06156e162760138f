"""The paper's MLP trained by scikit-learn's MLPRegressor ("lbfgs" or "adam"): methods mlp-lbfgs and
mlp-adam, the comparison for magfuse.learn.lm's Levenberg-Marquardt, and the deep networks of mlp-deep
(several hidden layers, tanh or ReLU).

    >>> from magfuse.learn.sklearn_mlp import SklearnMLP
    >>> model = SklearnMLP(hidden=20, solver="adam", seed=0).fit(X, Y)   # X scaled to [-1, 1], Y in metres
    >>> deep = SklearnMLP(24, solver="adam", layers=3, activation="relu").fit(X, Y)  # 3 hidden layers of 24

The network, its format and the 70/30 split are magfuse.learn.mlp's, as for LMMLP; the hidden layers after
the first are the model's `deep` (magfuse.learn.network), and after fitting `act_max` holds each hidden
neuron's largest activation on the training inputs (what the int8 export scales ReLU layers by).
"""

from __future__ import annotations

import math
import time
import warnings
from typing import Any, cast

import numpy as np

from magfuse.errors import UserError
from magfuse.learn.mlp import MLP
from magfuse.learn.network import ACTIVATIONS, MAX_HIDDEN_LAYERS, record_ranges

__all__ = ["SklearnMLP"]


class SklearnMLP(MLP):
    """The same network trained by scikit-learn's MLPRegressor ("lbfgs" or "adam"), same interface; `layers`
    hidden layers of `hidden` neurons each, every one with `activation` (tanh by default, as the paper's).

    The split is this model's own seeded 70/30 split (groups honoured), as for LMMLP, so validation errors
    compare across solvers. "adam" stops early as MLPRegressor(early_stopping=True, validation_fraction=0.3)
    does, but on that split: one partial_fit epoch at a time, stop after max_fail epochs without a new best
    validation MSE (sklearn's n_iter_no_change, set to LM's 20), keep the best epoch's weights. "lbfgs" has
    no early stopping in sklearn: it trains on the 70% to convergence (gtol=tol) or max_iter iterations, and
    the 30% only scores it. Targets are scaled to [-1, 1] as for LMMLP; predict runs the same numpy forward.
    """

    def __init__(
        self,
        hidden: int,
        solver: str = "lbfgs",
        seed: int = 0,
        val_frac: float = 0.3,
        max_iter: int | None = None,
        max_fail: int = 20,
        alpha: float = 1e-4,
        learning_rate_init: float = 1e-3,
        tol: float = 1e-7,
        layers: int = 1,
        activation: str = "tanh",
        batch_size: int = 200,
    ):
        super().__init__(hidden, seed, val_frac)
        if solver not in ("lbfgs", "adam"):
            raise UserError(f"the sklearn MLP solver is 'lbfgs' or 'adam', not {solver!r}")
        if activation not in ACTIVATIONS or not 1 <= int(layers) <= MAX_HIDDEN_LAYERS:
            raise UserError(
                f"the sklearn MLP takes 1 to {MAX_HIDDEN_LAYERS} hidden layers of tanh or relu, "
                f"not {layers!r} of {activation!r}"
            )
        self.layers, self.activation, self.batch_size = int(layers), activation, int(batch_size)
        self.deep: list = []  # the hidden layers after the first: (W, b) pairs
        self.solver = solver
        self.name = f"mlp-{solver}"
        self.max_iter = int(max_iter or 2000)  # lbfgs iterations, or adam epochs
        self.max_fail, self.alpha, self.learning_rate_init, self.tol = (
            int(max_fail),
            alpha,
            learning_rate_init,
            tol,
        )

    def params(self) -> dict:
        keys = ("hidden", "solver", "seed", "val_frac", "max_iter", "max_fail", "alpha", "learning_rate_init")
        return {k: getattr(self, k) for k in (*keys, "tol", "layers", "activation", "batch_size")}

    def fit(self, X, Y, groups=None, split_seed: int | None = None) -> SklearnMLP:
        """Train on X (N, F) scaled to [-1, 1] and Y (N, 2) metres; groups keep a location on one side."""
        from sklearn.exceptions import ConvergenceWarning
        from sklearn.neural_network import MLPRegressor

        t0 = time.perf_counter()
        X, T, tr, va = self._start_fit(X, Y, groups, split_seed)
        Xt, Tt, Xv, Tv = X[tr], T[tr], X[va], T[va]
        est = MLPRegressor(
            hidden_layer_sizes=(self.hidden,) * self.layers,
            activation=self.activation,
            batch_size=cast(Any, min(self.batch_size, len(Xt))),  # an int or "auto" (typed as str)
            solver=self.solver,
            alpha=self.alpha,
            learning_rate_init=self.learning_rate_init,
            max_iter=self.max_iter if self.solver == "lbfgs" else self.max_iter + 1,
            tol=self.tol,
            random_state=self.seed,
        )

        def mse(A, B):
            return float(np.mean((est.predict(A) - B) ** 2)) if len(A) else math.nan

        train_mse, val_mse = [], []
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            if self.solver == "lbfgs":
                est.fit(Xt, Tt)
                epochs = best_epoch = int(est.n_iter_)
                stop = "max_iter" if epochs >= self.max_iter else "converged"
                train_mse.append(mse(Xt, Tt))
                val_mse.append(mse(Xv, Tv))
            else:
                best, best_v, best_epoch, fails, stop = None, math.inf, 0, 0, "max_iter"
                for epoch in range(self.max_iter):
                    est.partial_fit(Xt, Tt)
                    train_mse.append(mse(Xt, Tt))
                    val_mse.append(mse(Xv, Tv))
                    if not len(va):
                        continue
                    if val_mse[-1] < best_v:
                        best = ([c.copy() for c in est.coefs_], [b.copy() for b in est.intercepts_])
                        best_v, best_epoch, fails = val_mse[-1], epoch, 0
                    else:
                        fails += 1
                        if fails >= self.max_fail:
                            stop = "max_fail"
                            break
                epochs = len(train_mse)
                if best is not None:
                    est.coefs_, est.intercepts_ = best
                else:
                    best_epoch = epochs - 1
        self._set_weights(est.coefs_[0].T, est.intercepts_[0], est.coefs_[-1].T, est.intercepts_[-1])
        self.deep = [
            (w.T.copy(), b.copy()) for w, b in zip(est.coefs_[1:-1], est.intercepts_[1:-1], strict=True)
        ]
        record_ranges(self, X)
        i = best_epoch if self.solver == "adam" else 0
        self.history = {
            "train_mse": train_mse,
            "val_mse": val_mse,
            "stop": stop,
            "epochs": epochs,
            "best_epoch": best_epoch,
            "best_train_mse": train_mse[i],
            "best_val_mse": val_mse[i] if len(va) else None,
            "n_train": len(tr),
            "n_val": len(va),
            "seconds": time.perf_counter() - t0,
        }
        self.split_ = (tr, va)
        self.estimator_ = est
        return self
