"""The RBF kernel baselines: SVR per axis (paper 001, C and gamma tuned) and kernel ELM (paper 004).

Each registers itself in magfuse.learn.registry (magfuse.learn.baseline.register_baseline); their grids
and how they differ from the papers are in docs/baselines.md.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import cho_factor, cho_solve, eigh
from sklearn.svm import SVR

from magfuse.learn.baseline import Baseline, cv_rows, kfolds, mean_error, register_baseline

__all__ = ["KernelELM", "SVRPerAxis"]


@register_baseline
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
        rows = cv_rows(len(X), self.max_cv_points, self.seed)
        Xc, Yc = X[rows], Y[rows]
        folds = kfolds(len(rows), self.cv_folds, self.seed)
        self.models_ = []
        for axis in range(2):
            best = (Cs[0], gammas[0])
            if len(Cs) * len(gammas) > 1:
                scores = {}
                for C in Cs:
                    for g in gammas:
                        err = 0.0
                        for tr, va in folds:
                            m = SVR(kernel="rbf", C=C, gamma=g, epsilon=0.1, tol=1e-3).fit(  # pyright: ignore[reportArgumentType]
                                Xc[tr], Yc[tr, axis]
                            )
                            err += float(np.abs(m.predict(Xc[va]) - Yc[va, axis]).sum())
                        scores[(C, g)] = err / len(rows)
                best = min(scores, key=lambda cg: (scores[cg], cg[0], cg[1]))
            self.chosen_["xy"[axis]] = {"C": best[0], "gamma": best[1]}
            self.models_.append(
                # sklearn is untyped: pyright takes gamma's type from its default, "scale"
                SVR(kernel="rbf", C=best[0], gamma=best[1], epsilon=0.1, tol=1e-3).fit(X, Y[:, axis])  # pyright: ignore[reportArgumentType]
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


@register_baseline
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
            rows = cv_rows(len(X), self.max_cv_points, self.seed)
            Xc, Yc = X[rows], Y[rows]
            D = _sqdist(Xc, Xc)
            scores = {(c, g): 0.0 for c in Cs for g in gammas}
            for tr, va in kfolds(len(rows), self.cv_folds, self.seed):
                mu = Yc[tr].mean(axis=0)
                for g in gammas:
                    lam, V = eigh(np.exp(-g * D[np.ix_(tr, tr)]))
                    VtT = V.T @ (Yc[tr] - mu)
                    Kva_V = np.exp(-g * D[np.ix_(va, tr)]) @ V
                    for c in Cs:
                        P = Kva_V @ (VtT / (np.maximum(lam, 0.0) + 1.0 / c)[:, None]) + mu
                        scores[(c, g)] += mean_error(P, Yc[va]) * len(va) / len(rows)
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
