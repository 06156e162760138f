"""The paper's position MLP (Sarcevic et al. 2023, Sec. 2.3.2 and Table 1), trained as MATLAB's trainlm does.

    >>> from magfuse.learn.mlp import LMMLP, SklearnMLP, sweep
    >>> model = LMMLP(hidden=20, seed=0).fit(X, Y)             # X scaled to [-1, 1], Y in metres
    >>> model.predict(X[:3]), model.history["stop"]            # (3, 2) metres, e.g. "max_fail"
    >>> res = sweep(X, Y, hidden=range(1, 101), restarts=10)   # the paper's 1..100 x 10, chosen by validation
    >>> res.best, res.by_hidden("val_mae_m")                   # best model; the curve of Figs. 9 and 11

Network: x (F) -> tanh(W1 x + b1) (H) -> W2 h + b2 (2) on targets min-max scaled to [-1, 1] (mapminmax over
the Y given to fit), unscaled by predict. Training follows Table 1: MSE performance, a seeded random 70/30
train/validation split of the rows given to fit (whole groups to one side when `groups` is given), at most
6000 epochs, 20 validation failures, minimum gradient 1e-7, goal 0; the weights of the best validation
epoch are kept. Errors and MSEs in `history` and in the sweep table are in scaled target units (MATLAB's
perf); the `*_mae_m` columns are in metres (the paper's eq. 4).

Why LMMLP trains ~1000 networks in minutes, not the paper's hours:
  * The two outputs share the hidden layer, so J^T J needs no (2N x P) Jacobian. With d = 1 - tanh^2 and
    z_n = d_n (x) [x_n, 1] (N x H(F+1)), the first-layer block is (Z^T Z) o (W2^T W2 (x) 1): one BLAS
    dsyrk over N rows instead of a product over 2N rows, half the flops; the output blocks are A^T A and
    (A^T Z) scaled by W2 rows, and the two outputs' cross block is zero by construction.
  * J^T J is built once per epoch into preallocated buffers (only the triangle LAPACK reads) and reused for
    every mu trial of that epoch; each trial is one copy, one Cholesky (cho_factor, no pivoting, no
    finiteness scan) and a forward pass, and a failed factorisation counts as a failed trial.
  * float64 numpy throughout, no Python loop over samples; the only loops are epochs and mu trials.
  * sweep() runs fits on every core with joblib (one BLAS thread per worker), largest networks first so
    the workers finish together.
tools/bench_train.py measures the sweep's time against scikit-learn's lbfgs and adam solvers.
"""

from __future__ import annotations

import math
import time
import warnings
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import as_strided
from scipy.linalg import LinAlgError, cho_factor, cho_solve
from scipy.linalg.blas import dsyrk

from magfuse.errors import UserError
from magfuse.learn.network import hidden_layer, network_dict, network_from_dict, require_trained

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "LMMLP",
    "SklearnMLP",
    "SweepResult",
    "split_rows",
    "sweep",
]

FORMAT = "magfuse.mlp"
FORMAT_VERSION = 1
MU_MIN = 1e-20  # trainlm's floor on mu after a successful step


# ---------------------------------------------------------------------------------------------- helpers


def _check_xy(X, Y) -> tuple[np.ndarray, np.ndarray]:
    X = np.asarray(X, dtype=float)
    Y = np.asarray(Y, dtype=float)
    if X.ndim != 2 or Y.ndim != 2 or Y.shape[1] != 2 or len(X) != len(Y):
        raise UserError(
            f"training needs X of shape (N, F) and Y of shape (N, 2), got {X.shape} and {Y.shape}"
        )
    if not (np.isfinite(X).all() and np.isfinite(Y).all()):
        raise UserError("the training inputs or positions contain NaN or inf; fill missing RSSI first")
    return X, Y


def _check_seed(seed) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise UserError(f"a seed is a non-negative integer, not {seed!r}")
    return int(seed)


def _scale(Y, lo, hi):
    span = hi - lo
    return np.where(span > 0, 2.0 * (Y - lo) / np.where(span > 0, span, 1.0) - 1.0, 0.0)


def _unscale(T, lo, hi):
    return lo + (T + 1.0) * (hi - lo) / 2.0


def split_rows(n: int, val_frac: float, seed: int, groups=None) -> tuple[np.ndarray, np.ndarray]:
    """(train, validation) sorted row indices: a seeded random split like MATLAB's dividerand.

    With groups (one label per row, e.g. a location id), whole groups are drawn, so repeated scans of one
    place are never on both sides; the split is then round(val_frac * groups) groups, not rows.
    """
    if not 0.0 <= val_frac < 1.0:
        raise UserError(f"the validation fraction must be in [0, 1), not {val_frac}")
    rng = np.random.default_rng([_check_seed(seed), 7130])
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


def _nguyen_widrow(X, hidden: int, rng) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """W1, b1, W2, b2 as MATLAB's initnw: Nguyen-Widrow for the tansig layer, rands for the linear one.

    The hidden net inputs are spread over tansig's active range [-2, 2] for inputs spanning X's range
    (the rows given to fit, as MATLAB's configure uses); a constant input gets zero weights.
    """
    lo, hi = X.min(axis=0), X.max(axis=0)
    active = hi > lo
    r = int(active.sum())
    W1 = np.zeros((hidden, X.shape[1]))
    b1 = np.zeros(hidden)
    if r:
        mag = 0.7 * hidden ** (1.0 / r)
        d = rng.standard_normal((hidden, r))
        w = mag * d / np.linalg.norm(d, axis=1, keepdims=True)
        b = mag * np.linspace(-1.0, 1.0, hidden) * np.sign(w[:, 0]) if hidden > 1 else np.zeros(1)
        w, b = 2.0 * w, 2.0 * b  # net inputs from [-1, 1] to the active range [-2, 2]
        gain = 2.0 / (hi - lo)[active]  # inputs from [lo, hi] to [-1, 1]
        b1 = w @ (1.0 - hi[active] * gain) + b
        W1[:, active] = w * gain
    return W1, b1, rng.uniform(-1.0, 1.0, (2, hidden)), rng.uniform(-1.0, 1.0, 2)


def _mse(w, X1, T, H: int) -> float:
    HF = H * X1.shape[1]
    W2a = w[HF:].reshape(2, H + 1)
    E = np.tanh(X1 @ w[:HF].reshape(H, -1).T) @ W2a[:, :H].T + W2a[:, H] - T
    return float(np.mean(E * E))


def _residuals(w, X1, T, H: int, b: dict) -> tuple[np.ndarray, np.ndarray]:
    """(J^T e, e) at weights w for residuals e = net(x) - t; leaves tanh and 1 - tanh^2 in b for _jtj."""
    HF = H * X1.shape[1]
    W1a = w[:HF].reshape(H, -1)
    W2a = w[HF:].reshape(2, H + 1)
    A = b["A1"][:, :H]
    np.tanh(np.matmul(X1, W1a.T, out=b["Zh"]), out=A)
    E = b["A1"] @ W2a.T - T
    D = np.subtract(1.0, np.square(A, out=b["D"]), out=b["D"])
    g = b["g"]
    g[:HF] = ((D * (E @ W2a[:, :H])).T @ X1).ravel()
    g[HF:] = (b["A1"].T @ E).T.ravel()
    return g, E


def _jtj(w, X1, H: int, b: dict) -> np.ndarray:
    """J^T J after _residuals at the same w: C-ordered, only its upper triangle is filled and meaningful.

    Its transpose is the F-ordered lower triangle LAPACK reads, so it is factorised without a copy (and
    OpenBLAS factorises the lower triangle faster than the upper).
    """
    N, F1 = X1.shape
    HF = H * F1
    W2 = w[HF:].reshape(2, H + 1)[:, :H]
    A1, G = b["A1"], b["G"]
    Z = np.multiply(b["D"][:, :, None], X1[:, None, :], out=b["Z3"]).reshape(N, HF)
    # First-layer block: both outputs share z_n, so sum_k J_k^T J_k = (Z^T Z) o (W2^T W2 (x) ones(F1, F1)).
    K = dsyrk(1.0, Z.T, beta=0.0, c=b["K"], trans=0, lower=1, overwrite_c=1)  # lower of Z^T Z, F order
    np.multiply(K.T.reshape(H, F1, H, F1), (W2.T @ W2)[:, None, :, None], out=b["G4"])
    Mt = A1.T @ Z  # (H+1, HF): the cross terms of output k are these, scaled by W2[k]
    AA = A1.T @ A1
    for k in range(2):
        o = slice(HF + k * (H + 1), HF + (k + 1) * (H + 1))
        np.multiply(Mt.T, np.repeat(W2[k], F1)[:, None], out=G[:HF, o])
        G[o, o] = AA  # the block between the two outputs stays zero: they share no output weight
    return G


def _jacobian_products(w, X1, T, H: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(J^T J upper triangle, J^T e, e) at w, as trainlm's calcjejj; parameters ordered [W1 b1] then
    [W2 b2], row by row. Sums over rows, not means."""
    b = _lm_buffers(len(X1), X1.shape[1], H)
    g, E = _residuals(w, X1, T, H, b)
    return _jtj(w, X1, H, b), g, E


def _lm_buffers(N: int, F1: int, H: int) -> dict:
    HF = H * F1
    P = HF + 2 * (H + 1)
    G = np.zeros((P, P))
    s0, s1 = G.strides
    return {
        "A1": np.ones((N, H + 1)),
        "Zh": np.empty((N, H)),
        "D": np.empty((N, H)),
        "Z3": np.empty((N, H, F1)),
        "K": np.zeros((HF, HF), order="F"),
        "G": G,
        "G4": as_strided(G, shape=(H, F1, H, F1), strides=(F1 * s0, s0, F1 * s1, s1)),
        "trial": np.empty((P, P)),
        "g": np.empty(P),
    }


# -------------------------------------------------------------------------------------- the estimators


class _MLP(ABC):
    """Weights, prediction and the bundle format shared by LMMLP and SklearnMLP."""

    name = "mlp"

    def __init__(self, hidden: int, seed: int = 0, val_frac: float = 0.3):
        if isinstance(hidden, bool) or not isinstance(hidden, (int, np.integer)) or hidden < 1:
            raise UserError(f"the hidden layer needs at least 1 neuron, not {hidden!r}")
        if not 0.0 <= val_frac < 1.0:
            raise UserError(f"the validation fraction must be in [0, 1), not {val_frac}")
        self.hidden = int(hidden)
        self.seed = _check_seed(seed)
        self.val_frac = float(val_frac)
        self.W1 = self.b1 = self.W2 = self.b2 = self.y_lo = self.y_hi = None
        self.history: dict = {}
        self.split_: tuple[np.ndarray, np.ndarray] | None = None
        self.members_: list | None = (
            None  # an ensemble's networks (magfuse.learn.ensemble.merge), in memory only
        )

    def predict(self, X) -> np.ndarray:
        """Positions (N, 2) in metres for inputs X (N, F) scaled as in training."""
        return _unscale(hidden_layer(self, X) @ self.W2.T + self.b2, self.y_lo, self.y_hi)

    @abstractmethod
    def params(self) -> dict: ...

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
        require_trained(self, "nothing to save")
        return network_dict(
            self,
            FORMAT,
            FORMAT_VERSION,
            hidden=self.hidden,
            output="linear, then unscaled from [-1, 1] to [y_lo, y_hi]",
            y_lo=self.y_lo.tolist(),
            y_hi=self.y_hi.tolist(),
            training=self._summary(),
        )

    @classmethod
    def from_dict(cls, d: dict):
        """The model to_dict() wrote, ready to predict."""
        m = network_from_dict(cls, d, FORMAT, FORMAT_VERSION, "MLP", ("y_lo", "y_hi"))
        H, F = m.hidden, m.W1.shape[-1] if m.W1.ndim == 2 else -1
        shapes = [(m.W1, (H, F)), (m.b1, (H,)), (m.W2, (2, H)), (m.b2, (2,)), (m.y_lo, (2,)), (m.y_hi, (2,))]
        if any(a.shape != s for a, s in shapes):
            raise UserError(f"the MLP weights do not match a {F}-{H}-2 network")
        return m

    def _set_weights(self, W1, b1, W2, b2):
        self.W1, self.b1, self.W2, self.b2 = (np.ascontiguousarray(a, dtype=float) for a in (W1, b1, W2, b2))


class LMMLP(_MLP):
    """One tanh hidden layer, 2 linear outputs, trained by Levenberg-Marquardt exactly as MATLAB's trainlm.

    Each epoch solves (J^T J + mu I) dx = -J^T e (sums over the training rows, targets in [-1, 1]); a step
    that lowers the training MSE is taken and mu *= mu_dec (floor 1e-20), else mu *= mu_inc and the step is
    retried while mu <= mu_max. Stops (history["stop"]): "goal" (MSE <= goal), "max_epochs", "min_grad"
    (||J^T e|| < min_grad), "mu_max", "max_fail" (the validation MSE has not beaten its best for max_fail
    epochs). The weights of the best validation epoch (epoch 0 included) are kept; with val_frac=0 the
    last weights are kept.
    """

    name = "mlp-lm"

    def __init__(
        self,
        hidden: int,
        seed: int = 0,
        max_epochs: int = 6000,
        max_fail: int = 20,
        min_grad: float = 1e-7,
        val_frac: float = 0.3,
        mu: float = 1e-3,
        mu_dec: float = 0.1,
        mu_inc: float = 10.0,
        mu_max: float = 1e10,
        goal: float = 0.0,
    ):
        super().__init__(hidden, seed, val_frac)
        if max_epochs < 0 or max_fail < 1 or not (0 < mu_dec < 1 < mu_inc) or mu <= 0 or mu_max <= 0:
            raise UserError("LM needs max_epochs >= 0, max_fail >= 1, mu > 0 and 0 < mu_dec < 1 < mu_inc")
        self.max_epochs, self.max_fail = int(max_epochs), int(max_fail)
        self.min_grad, self.mu, self.mu_dec, self.mu_inc = (
            float(min_grad),
            float(mu),
            float(mu_dec),
            float(mu_inc),
        )
        self.mu_max, self.goal = float(mu_max), float(goal)

    def params(self) -> dict:
        keys = ("hidden", "seed", "max_epochs", "max_fail", "min_grad", "val_frac", "mu", "mu_dec", "mu_inc")
        return {k: getattr(self, k) for k in (*keys, "mu_max", "goal")}

    def fit(self, X, Y, groups=None, split_seed: int | None = None) -> LMMLP:
        """Train on X (N, F) scaled to [-1, 1] and Y (N, 2) metres; groups keep a location on one side."""
        t0 = time.perf_counter()
        X, Y = _check_xy(X, Y)
        tr, va = split_rows(len(X), self.val_frac, self.seed if split_seed is None else split_seed, groups)
        self.y_lo, self.y_hi = Y.min(axis=0), Y.max(axis=0)
        T = _scale(Y, self.y_lo, self.y_hi)
        W1, b1, W2, b2 = _nguyen_widrow(X, self.hidden, np.random.default_rng(self.seed))
        w = np.concatenate([np.column_stack([W1, b1]).ravel(), np.column_stack([W2, b2]).ravel()])
        X1 = np.column_stack([X, np.ones(len(X))])
        w, hist = self._train(w, X1[tr], T[tr], X1[va], T[va])
        H, F1 = self.hidden, X1.shape[1]
        W1a, W2a = w[: H * F1].reshape(H, F1), w[H * F1 :].reshape(2, H + 1)
        self._set_weights(W1a[:, :-1], W1a[:, -1], W2a[:, :-1], W2a[:, -1])
        hist.update(n_train=len(tr), n_val=len(va), seconds=time.perf_counter() - t0)
        self.history, self.split_ = hist, (tr, va)
        return self

    def _train(self, w, Xt, Tt, Xv, Tv) -> tuple[np.ndarray, dict]:
        H, P = self.hidden, len(w)
        bufs = _lm_buffers(len(Xt), Xt.shape[1], H)
        trial = bufs["trial"]
        has_val = len(Xv) > 0
        mu = self.mu
        train_mse, val_mse, mus = [], [], []
        best_w, best_v, best_epoch, fails = w.copy(), math.inf, 0, 0
        epoch, stop = 0, None
        while True:
            g, E = _residuals(w, Xt, Tt, H, bufs)
            perf = float(np.mean(E * E))
            vperf = _mse(w, Xv, Tv, H) if has_val else math.nan
            train_mse.append(perf)
            val_mse.append(vperf)
            mus.append(mu)
            if has_val:  # MATLAB's trainingValidation: a failure is an epoch that does not beat the best
                if vperf < best_v:
                    best_w[:], best_v, best_epoch, fails = w, vperf, epoch, 0
                elif vperf > best_v:
                    fails += 1
            else:
                best_w[:], best_epoch = w, epoch
            if perf <= self.goal:
                stop = "goal"
            elif epoch >= self.max_epochs:
                stop = "max_epochs"
            elif float(np.sqrt(g @ g)) < self.min_grad:
                stop = "min_grad"
            elif mu > self.mu_max:
                stop = "mu_max"
            elif fails >= self.max_fail:
                stop = "max_fail"
            if stop:
                break
            G = _jtj(w, Xt, H, bufs)  # once per epoch, shared by all its mu trials
            neg_g = -g
            while mu <= self.mu_max:
                np.copyto(trial, G)
                trial.flat[:: P + 1] += mu
                try:  # trial.T is the F-ordered lower triangle: factorised in place, no copy
                    cf = cho_factor(trial.T, lower=True, overwrite_a=True, check_finite=False)
                except LinAlgError:  # not positive definite at this mu: a failed trial, as in trainlm
                    mu *= self.mu_inc
                    continue
                w2 = w + cho_solve(cf, neg_g, check_finite=False)
                if _mse(w2, Xt, Tt, H) < perf:
                    w[:] = w2
                    mu = max(mu * self.mu_dec, MU_MIN)
                    break
                mu *= self.mu_inc
            epoch += 1
        hist = {
            "train_mse": train_mse,
            "val_mse": val_mse,
            "mu": mus,
            "stop": stop,
            "epochs": epoch,
            "best_epoch": best_epoch,
            "best_train_mse": train_mse[best_epoch],
            "best_val_mse": val_mse[best_epoch] if has_val else None,
        }
        return best_w, hist


class SklearnMLP(_MLP):
    """The same network trained by scikit-learn's MLPRegressor (tanh, "lbfgs" or "adam"), same interface.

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
    ):
        super().__init__(hidden, seed, val_frac)
        if solver not in ("lbfgs", "adam"):
            raise UserError(f"the sklearn MLP solver is 'lbfgs' or 'adam', not {solver!r}")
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
        return {k: getattr(self, k) for k in (*keys, "tol")}

    def fit(self, X, Y, groups=None, split_seed: int | None = None) -> SklearnMLP:
        """Train on X (N, F) scaled to [-1, 1] and Y (N, 2) metres; groups keep a location on one side."""
        from sklearn.exceptions import ConvergenceWarning
        from sklearn.neural_network import MLPRegressor

        t0 = time.perf_counter()
        X, Y = _check_xy(X, Y)
        tr, va = split_rows(len(X), self.val_frac, self.seed if split_seed is None else split_seed, groups)
        self.y_lo, self.y_hi = Y.min(axis=0), Y.max(axis=0)
        T = _scale(Y, self.y_lo, self.y_hi)
        Xt, Tt, Xv, Tv = X[tr], T[tr], X[va], T[va]
        est = MLPRegressor(
            hidden_layer_sizes=(self.hidden,),
            activation="tanh",
            solver=self.solver,
            alpha=self.alpha,
            learning_rate_init=self.learning_rate_init,
            max_iter=self.max_iter if self.solver == "lbfgs" else self.max_iter + 1,
            tol=self.tol,
            random_state=self.seed,
        )

        def mse(A, B):
            out = np.tanh(A @ est.coefs_[0] + est.intercepts_[0]) @ est.coefs_[1] + est.intercepts_[1]
            return float(np.mean((out - B) ** 2)) if len(A) else math.nan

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
        self._set_weights(est.coefs_[0].T, est.intercepts_[0], est.coefs_[1].T, est.intercepts_[1])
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


# ------------------------------------------------------------------------------------------------ sweep

COLUMNS = (
    "hidden",
    "restart",
    "seed",
    "val_mse",
    "train_mse",
    "val_mae_m",
    "train_mae_m",
    "epochs",
    "stop",
    "seconds",  # wall time of the fit in its worker
    "cpu_seconds",  # CPU time of the fit: its cost whatever else the machine runs
)


@dataclass
class SweepResult:
    """The sweep's table (one row per fit, COLUMNS) and the model with the lowest validation MSE."""

    best: _MLP
    best_row: dict
    rows: list[dict]
    seed: int
    shared_split: bool
    seconds: float  # wall time of the whole sweep
    models: list | None = None  # every fitted model, in row order, when keep_models=True

    def column(self, name: str) -> np.ndarray:
        return np.array([r[name] for r in self.rows])

    def by_hidden(self, metric: str = "val_mae_m") -> tuple[np.ndarray, np.ndarray]:
        """(hidden sizes, metric of the restart with the lowest validation MSE at each size): Figs. 9/11."""
        sizes = sorted({r["hidden"] for r in self.rows})
        pick = [min((r for r in self.rows if r["hidden"] == h), key=lambda r: r["val_mse"]) for h in sizes]
        return np.array(sizes), np.array([r[metric] for r in pick])


def _child_seed(seed: int, hidden: int, restart: int) -> int:
    return int(np.random.SeedSequence([seed, hidden, restart]).generate_state(1)[0])


def _fit_one(make, hidden, restart, seed, split_seed, X, Y, groups):
    t0, c0 = time.perf_counter(), time.process_time()
    model = make(hidden, seed=seed).fit(X, Y, groups=groups, split_seed=split_seed)
    seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    tr, va = model.split_
    h = model.history

    def mae(rows):
        return float(np.hypot(*(model.predict(X[rows]) - Y[rows]).T).mean()) if len(rows) else math.nan

    best_val = h.get("best_val_mse")
    row = {
        "hidden": hidden,
        "restart": restart,
        "seed": seed,
        "val_mse": math.nan if best_val is None else float(best_val),
        "train_mse": float(h["best_train_mse"]),
        "val_mae_m": mae(va),
        "train_mae_m": mae(tr),
        "epochs": int(h["epochs"]),
        "stop": h["stop"],
        "seconds": seconds,
        "cpu_seconds": cpu,
    }
    return row, model


def sweep(
    X,
    Y,
    hidden: Iterable[int] = range(1, 101),
    restarts: int = 10,
    seed: int = 0,
    n_jobs: int = -1,
    groups=None,
    make: Callable = LMMLP,
    shared_split: bool = True,
    keep_models: bool = False,
) -> SweepResult:
    """Fit make(h, seed=s) for every hidden size h x restart, keep the lowest validation MSE (Sec. 4.1).

    Only training data comes in: the choice is argmin of the models' own validation MSE (their internal
    70/30 split of X), never a test error. shared_split=True draws that split once from `seed` for every
    fit, so validation errors compare like with like and restarts differ only in their initial weights
    (the paper's reason for restarts); False redraws it per fit, as MATLAB's dividerand does on every
    train call. Restart seeds come from SeedSequence([seed, h, r]): the same table for any n_jobs. Ties go
    to the smaller network. make is any picklable callable (a class, functools.partial, a top-level function;
    lambdas work with the default loky backend) whose model has fit(X, Y, groups=, split_seed=).
    """
    from joblib import Parallel, delayed

    X, Y = _check_xy(X, Y)
    seed = _check_seed(seed)
    sizes = [int(h) for h in hidden]
    if not sizes or min(sizes) < 1:
        raise UserError("the sweep needs hidden sizes of at least 1 neuron")
    if restarts < 1:
        raise UserError(f"the sweep needs at least 1 restart, not {restarts}")
    jobs = [(h, r, _child_seed(seed, h, r)) for h in sizes for r in range(restarts)]
    order = sorted(range(len(jobs)), key=lambda i: -jobs[i][0])  # largest first: the workers end together
    split_seed = seed if shared_split else None
    t0 = time.perf_counter()
    out = Parallel(n_jobs=n_jobs)(delayed(_fit_one)(make, *jobs[i], split_seed, X, Y, groups) for i in order)
    seconds = time.perf_counter() - t0
    results = [None] * len(jobs)
    for i, res in zip(order, out, strict=True):
        results[i] = res
    rows = [r for r, _ in results]
    val = np.array([r["val_mse"] for r in rows])
    if not np.isfinite(val).all():
        raise UserError("the sweep chooses by validation error, so the models need val_frac > 0")
    best = int(np.argmin(val))
    return SweepResult(
        best=results[best][1],
        best_row=rows[best],
        rows=rows,
        seed=seed,
        shared_split=shared_split,
        seconds=seconds,
        models=[m for _, m in results] if keep_models else None,
    )
