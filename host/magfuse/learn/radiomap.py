"""The radio-map baselines of paper 003: a dense synthetic map of the signals over the floor, then kNN.

gp_knn maps each column with a Gaussian process over position; pathloss_knn maps RSSI with a log-distance
path-loss model per anchor (fit_log_distance) and needs the anchors' positions. Each registers itself in
magfuse.learn.registry (magfuse.learn.baseline.register_baseline); docs/baselines.md has the details.
"""

from __future__ import annotations

import warnings
from abc import abstractmethod
from collections.abc import Sequence
from typing import Any, cast

import numpy as np
from scipy.spatial import cKDTree  # pyright: ignore[reportAttributeAccessIssue]
from sklearn.exceptions import ConvergenceWarning
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import ConstantKernel, Matern, WhiteKernel
from sklearn.neighbors import KNeighborsRegressor

from magfuse.learn.baseline import Baseline, MissingContextError, as_cols, register_baseline

__all__ = ["GPRadioMapKNN", "PathLossKNN", "fit_log_distance"]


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


@register_baseline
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
        self.cols = as_cols(cols)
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
            optimizer=optimizer,  # pyright: ignore[reportArgumentType]  (sklearn is untyped: "str" from its default)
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
            best: tuple[float, float, GaussianProcessRegressor] | None = None
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ConvergenceWarning)
                for nu in nus:
                    gp = self._gp(nu).fit(Y[opt], X[opt, c])
                    lml = cast(float, gp.log_marginal_likelihood_value_)  # sklearn leaves it untyped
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


@register_baseline
class PathLossKNN(_RadioMapKNN):
    """Paper 003: log-distance path loss P0 - 10 n log10(d / 1 m) fitted per anchor, a synthetic map, kNN.

    Needs the anchor positions (`anchor_xy`, one (x, y) in metres per RSSI column, in the same order as
    `rssi_cols`) and raises MissingContextError without them. Only RSSI columns are used. P0 and n are fitted
    by least squares in the units of the given columns (dBm if unscaled; the caller's min-max scaling is
    affine, so the model keeps its form). `height_diff` is the anchor-to-node height difference (m) for a 3D
    distance; distances are floored at `d_min`.
    """

    name = "pathloss_knn"
    context = ("seed", "rssi_cols", "anchor_xy")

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
        self.rssi_cols = as_cols(rssi_cols)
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
