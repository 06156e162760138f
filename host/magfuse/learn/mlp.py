"""The paper's position MLP (Sarcevic et al. 2023, Sec. 2.3.2 and Table 1): the network, its format and what
its trainers share.

    >>> from magfuse.learn.lm import LMMLP                  # trained as MATLAB's trainlm (magfuse.learn.lm)
    >>> from magfuse.learn.sklearn_mlp import SklearnMLP    # trained by scikit-learn's lbfgs or adam
    >>> from magfuse.learn.sweep import sweep               # hidden sizes x restarts, chosen by validation
    >>> model = LMMLP(hidden=20, seed=0).fit(X, Y)          # X scaled to [-1, 1], Y in metres
    >>> model.predict(X[:3]), model.to_dict()               # (3, 2) metres; the network as JSON data

Network: x (F) -> tanh(W1 x + b1) (H) [-> deeper hidden layers, magfuse.learn.network] -> W2 h + b2 (2) on
targets min-max scaled to [-1, 1] (mapminmax over
the Y given to fit), unscaled by predict. Both trainers follow Table 1's protocol: MSE performance, a seeded
random 70/30 train/validation split of the rows given to fit (split_rows; whole groups to one side when
`groups` is given), the weights of the best validation epoch kept. Errors and MSEs in `history` are in
scaled target units (MATLAB's perf).

This module holds what both trainers share: MLP (the weights, predict, to_dict/from_dict in the format
FORMAT), the checks of their inputs, the target scaling and split_rows.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from magfuse.errors import UserError
from magfuse.learn.network import hidden_layer, network_dict, network_from_dict, trained_weights

__all__ = [
    "BOUND_MARGIN_M",
    "FORMAT",
    "FORMAT_VERSION",
    "MLP",
    "check_seed",
    "check_xy",
    "scale_targets",
    "split_rows",
    "unscale_targets",
]

FORMAT = "magfuse.mlp"
FORMAT_VERSION = 1
# The position head's outputs are clipped to the training targets' box plus this margin each side, on the
# host (predict) and on the board (the int8 artifact carries the box): no fix far outside the surveyed area.
BOUND_MARGIN_M = 0.5


def check_xy(X, Y) -> tuple[np.ndarray, np.ndarray]:
    """X (N, F) and Y (N, 2) as float arrays; one sentence for the wrong shapes or a NaN."""
    X = np.asarray(X, dtype=float)
    Y = np.asarray(Y, dtype=float)
    if X.ndim != 2 or Y.ndim != 2 or Y.shape[1] != 2 or len(X) != len(Y):
        raise UserError(
            f"training needs X of shape (N, F) and Y of shape (N, 2), got {X.shape} and {Y.shape}"
        )
    if not (np.isfinite(X).all() and np.isfinite(Y).all()):
        raise UserError("the training inputs or positions contain NaN or inf; fill missing RSSI first")
    return X, Y


def check_seed(seed) -> int:
    """A seed as an int; one sentence for anything but a non-negative integer."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise UserError(f"a seed is a non-negative integer, not {seed!r}")
    return int(seed)


def scale_targets(Y, lo, hi):
    """Positions Y to [-1, 1] per axis over [lo, hi] (MATLAB's mapminmax); a constant axis maps to 0."""
    span = hi - lo
    return np.where(span > 0, 2.0 * (Y - lo) / np.where(span > 0, span, 1.0) - 1.0, 0.0)


def unscale_targets(T, lo, hi):
    """The inverse of scale_targets: network outputs T in [-1, 1] back to metres."""
    return lo + (T + 1.0) * (hi - lo) / 2.0


def split_rows(n: int, val_frac: float, seed: int, groups=None) -> tuple[np.ndarray, np.ndarray]:
    """(train, validation) sorted row indices: a seeded random split like MATLAB's dividerand.

    With groups (one label per row, e.g. a location id), whole groups are drawn, so repeated scans of one
    place are never on both sides; the split is then round(val_frac * groups) groups, not rows.
    """
    if not 0.0 <= val_frac < 1.0:
        raise UserError(f"the validation fraction must be in [0, 1), not {val_frac}")
    rng = np.random.default_rng([check_seed(seed), 7130])
    if groups is None:
        inv, units = np.arange(n), n
    else:
        groups = np.asarray(groups)
        if groups.shape != (n,):
            raise UserError(f"groups must give one label per row ({n}), got shape {groups.shape}")
        _, inv = np.unique(groups, return_inverse=True)
        inv = inv.ravel()
        units = int(inv.max()) + 1 if n else 0
    n_val = max(1, round(val_frac * units)) if val_frac > 0 else 0
    if units - n_val < 1 or n == 0:
        what = "locations" if groups is not None else "rows"
        raise UserError(f"{units} {what} are too few for a {1 - val_frac:.0%}/{val_frac:.0%} split")
    is_val = np.zeros(units, dtype=bool)
    is_val[rng.permutation(units)[:n_val]] = True
    return np.flatnonzero(~is_val[inv]), np.flatnonzero(is_val[inv])


class MLP(ABC):
    """Weights, prediction and the bundle format shared by LMMLP and SklearnMLP (their fit trains them)."""

    name = "mlp"

    def __init__(self, hidden: int, seed: int = 0, val_frac: float = 0.3):
        if isinstance(hidden, bool) or not isinstance(hidden, (int, np.integer)) or hidden < 1:
            raise UserError(f"the hidden layer needs at least 1 neuron, not {hidden!r}")
        if not 0.0 <= val_frac < 1.0:
            raise UserError(f"the validation fraction must be in [0, 1), not {val_frac}")
        self.hidden = int(hidden)
        self.seed = check_seed(seed)
        self.val_frac = float(val_frac)
        self.W1: np.ndarray | None = None
        self.b1: np.ndarray | None = None
        self.W2: np.ndarray | None = None
        self.b2: np.ndarray | None = None
        self.y_lo: np.ndarray | None = None
        self.y_hi: np.ndarray | None = None
        self.history: dict = {}
        self.split_: tuple[np.ndarray, np.ndarray] | None = None
        self.members_: list | None = (
            None  # an ensemble's networks (magfuse.learn.ensemble.merge), in memory only
        )

    @abstractmethod
    def fit(self, X, Y, groups=None, split_seed: int | None = None) -> MLP: ...

    def predict(self, X, clip: bool = True) -> np.ndarray:
        """Positions (N, 2) in metres for inputs X (N, F) scaled as in training, clipped to the training
        targets' box plus BOUND_MARGIN_M (as the board clips them; clip=False: the network's own output)."""
        h = hidden_layer(self, X)
        _, _, W2, b2 = trained_weights(self, "fit it or load a bundle first")
        y_lo, y_hi = self._target_range()
        out = unscale_targets(h @ W2.T + b2, y_lo, y_hi)
        return np.clip(out, y_lo - BOUND_MARGIN_M, y_hi + BOUND_MARGIN_M) if clip else out

    @abstractmethod
    def params(self) -> dict: ...

    def _start_fit(self, X, Y, groups, split_seed: int | None) -> tuple[np.ndarray, ...]:
        """What every fit starts with: (X checked, Y scaled to [-1, 1] as the targets T, the train rows, the
        validation rows); sets the target range y_lo, y_hi that predict unscales with."""
        X, Y = check_xy(X, Y)
        tr, va = split_rows(len(X), self.val_frac, self.seed if split_seed is None else split_seed, groups)
        self.y_lo, self.y_hi = Y.min(axis=0), Y.max(axis=0)
        return X, scale_targets(Y, self.y_lo, self.y_hi), tr, va

    def _target_range(self) -> tuple[np.ndarray, np.ndarray]:
        if self.y_lo is None or self.y_hi is None:
            raise UserError(f"the {self.name} model is not trained; fit it or load a bundle first")
        return self.y_lo, self.y_hi

    def _summary(self) -> dict:
        h = self.history
        keys = (
            "stop",
            "epochs",
            "best_epoch",
            "best_train_mse",
            "best_val_mse",
            "n_train",
            "n_val",
            "seconds",
        )
        return {k: h.get(k) for k in keys}

    def to_dict(self) -> dict:
        """The trained network as plain JSON data: predict(x) = unscale(W2 tanh(W1 x + b1) + b2)."""
        trained_weights(self, "nothing to save")
        y_lo, y_hi = self._target_range()
        return network_dict(
            self,
            FORMAT,
            FORMAT_VERSION,
            hidden=self.hidden,
            output="linear, then unscaled from [-1, 1] to [y_lo, y_hi]",
            y_lo=y_lo.tolist(),
            y_hi=y_hi.tolist(),
            training=self._summary(),
        )

    @classmethod
    def from_dict(cls, d: dict):
        """The model to_dict() wrote, ready to predict."""
        m = network_from_dict(cls, d, FORMAT, FORMAT_VERSION, "MLP", ("y_lo", "y_hi"))
        W1, b1, W2, b2 = trained_weights(m, "its data is incomplete")
        y_lo, y_hi = m._target_range()
        H, F = len(b1) if b1.ndim == 1 else -1, W1.shape[-1] if W1.ndim == 2 else -1
        last = W2.shape[-1]  # network_from_dict checked that the hidden layers chain into W2
        shapes = [(W1, (H, F)), (b1, (H,)), (W2, (2, last)), (b2, (2,)), (y_lo, (2,)), (y_hi, (2,))]
        if any(a.shape != s for a, s in shapes) or (not m.deep and H != m.hidden):
            raise UserError(f"the MLP weights do not match a {F}-{H}-2 network")
        return m

    def _set_weights(self, W1, b1, W2, b2):
        self.W1, self.b1, self.W2, self.b2 = (np.ascontiguousarray(a, dtype=float) for a in (W1, b1, W2, b2))
