"""The extreme learning machines of paper 004: ELM (eq. 8-12) and its online sequential form, OS-ELM.

Each registers itself in magfuse.learn.registry (magfuse.learn.baseline.register_baseline); docs/baselines.md
says why the two agree to rounding on the same data.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import cho_factor, cho_solve

from magfuse.learn.baseline import Baseline, kfolds, mean_error, register_baseline

__all__ = ["ELM", "OSELM"]


def _sigmoid(Z: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * Z))


@register_baseline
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
        folds = kfolds(len(X), self.cv_folds, self.seed)
        for h in grid:
            W, b = self._hidden_layer(X.shape[1], h)
            H = _sigmoid(X @ W + b)
            for tr, va in folds:
                scores[h] += mean_error(H[va] @ self._solve(H[tr], Y[tr]), Y[va]) * len(va) / len(X)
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


@register_baseline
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
