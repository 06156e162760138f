"""The Bayesian baseline of paper 004 (BYS): a Gaussian per location and feature, the posterior over locations.

    model = make("bayes", ctx).fit(X, Y)        # or Bayes(tau=0.1, seed=0)
    P = model.predict(X)                       # the posterior-weighted position (N, 2)
    P, C = model.posterior(X)                  # and the posterior's covariance of the position (N, 2, 2)

Each training location (the rows that share a position) gets a mean fingerprint and a per-feature variance;
a query's log likelihood at a location is the sum of the features' Gaussian log densities, the prior is
uniform over the locations, and the estimate is the posterior mean of their positions. docs/baselines.md
says why Gaussians and not histograms, and what the bandwidth tau stands for. Registers itself in
magfuse.learn.registry (magfuse.learn.baseline.register_baseline).
"""

from __future__ import annotations

import numpy as np

from magfuse.learn.baseline import Baseline, kfolds, mean_error, register_baseline

__all__ = ["Bayes"]

#: Cells of a (query, location, feature) block the likelihood is computed in at once (about 16 MB of floats).
_BLOCK_CELLS = 2_000_000


def _locations(X: np.ndarray, Y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(positions (L, 2), the location index of each row): rows at one position (to 1 mm) are one location."""
    key = np.round(Y * 1000.0).astype(np.int64)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    return Y[first], inverse.reshape(-1)


@register_baseline
class Bayes(Baseline):
    """Paper 004's Bayesian method: per-location Gaussians over the features, a posterior over locations.

    A location's variance per feature is its rows' own variance (where it has two or more), shrunk towards
    the pooled within-location variance with `prior_rows` pseudo-rows, plus tau^2: the spread of a
    fingerprint taken between surveyed places around the nearest one's mean. tau (in the scaled units of X)
    is picked by k-fold CV over TAU_GRID unless given. With one row per location (magfuse's averaged
    surveys) the within part is zero and the method is a Gaussian-kernel posterior with bandwidth tau.
    """

    name = "bayes"
    TAU_GRID = (0.02, 0.05, 0.1, 0.2, 0.4)

    def __init__(self, tau: float | None = None, prior_rows: float = 4.0, cv_folds: int = 5, seed: int = 0):
        super().__init__(seed)
        if tau is not None and not tau > 0:
            raise ValueError(f"tau must be > 0 (scaled units of X), not {tau!r}")
        self.tau = None if tau is None else float(tau)
        self.prior_rows, self.cv_folds = float(prior_rows), int(cv_folds)

    # ------------------------------------------------------------------------------------------ model

    def _gaussians(self, X: np.ndarray, Y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(positions (L, 2), means (L, F), within-location variances (L, F)) of the rows X, Y."""
        pos, loc = _locations(X, Y)
        n = np.bincount(loc, minlength=len(pos)).astype(float)
        mu = np.zeros((len(pos), X.shape[1]))
        np.add.at(mu, loc, X)
        mu /= n[:, None]
        ss = np.zeros_like(mu)
        np.add.at(ss, loc, (X - mu[loc]) ** 2)
        dof = n - 1.0
        pooled = ss.sum(axis=0) / dof.sum() if dof.sum() > 0 else np.zeros(X.shape[1])
        var = (ss + self.prior_rows * pooled) / (dof + self.prior_rows)[:, None]
        return pos, mu, var

    @staticmethod
    def _posterior(X: np.ndarray, mu: np.ndarray, var: np.ndarray) -> np.ndarray:
        """p(location | x) for every row of X, (N, L), uniform prior; computed in blocks of queries."""
        inv, log_det = 1.0 / var, np.log(var).sum(axis=1)
        block = max(1, _BLOCK_CELLS // max(1, mu.size))
        out = np.empty((len(X), len(mu)))
        for s in range(0, len(X), block):
            d = X[s : s + block, None, :] - mu[None, :, :]
            ll = -0.5 * (np.einsum("nlf,lf->nl", d * d, inv) + log_det[None, :])
            ll -= ll.max(axis=1, keepdims=True)
            w = np.exp(ll)
            out[s : s + block] = w / w.sum(axis=1, keepdims=True)
        return out

    def _estimate(self, X, pos, mu, var, tau) -> np.ndarray:
        return self._posterior(X, mu, var + tau * tau) @ pos

    def _pick_tau(self, X: np.ndarray, Y: np.ndarray) -> float:
        if self.tau is not None:
            return self.tau
        scores = {t: 0.0 for t in self.TAU_GRID}
        for tr, va in kfolds(len(X), self.cv_folds, self.seed):
            pos, mu, var = self._gaussians(X[tr], Y[tr])
            for t in self.TAU_GRID:
                scores[t] += mean_error(self._estimate(X[va], pos, mu, var, t), Y[va]) * len(va) / len(X)
        self.chosen_["cv_error_m"] = {str(t): round(s, 4) for t, s in scores.items()}
        return min(self.TAU_GRID, key=lambda t: (scores[t], t))

    def _fit(self, X, Y):
        tau = self._pick_tau(X, Y)
        self.pos_, self.mu_, within = self._gaussians(X, Y)
        self.var_ = within + tau * tau
        self.chosen_.update(tau=tau, locations=len(self.pos_))

    def _predict(self, X):
        return self._posterior(X, self.mu_, self.var_) @ self.pos_

    def posterior(self, X) -> tuple[np.ndarray, np.ndarray]:
        """(posterior mean positions (N, 2), the posterior covariance of the position (N, 2, 2) m^2)."""
        P = self.predict(X)
        W = self._posterior(np.asarray(X, dtype=float), self.mu_, self.var_)
        d = self.pos_[None, :, :] - P[:, None, :]
        return P, np.einsum("nl,nli,nlj->nij", W, d, d)

    def _settings(self):
        return {
            "seed": self.seed,
            "likelihood": "independent Gaussian per location and feature",
            "prior": "uniform over training locations",
            "estimate": "posterior mean of the locations' positions",
            "tau": self.tau if self.tau is not None else f"cv over {list(self.TAU_GRID)}",
            "prior_rows": self.prior_rows,
            "cv_folds": self.cv_folds,
        }
