"""The paper's MLP trained by Levenberg-Marquardt exactly as MATLAB's trainlm (Sarcevic et al. 2023, Table 1).

    >>> from magfuse.learn.lm import LMMLP
    >>> model = LMMLP(hidden=20, seed=0).fit(X, Y)             # X scaled to [-1, 1], Y in metres
    >>> model.predict(X[:3]), model.history["stop"]            # (3, 2) metres, e.g. "max_fail"

The network, its format and the 70/30 split are magfuse.learn.mlp's; this module is the trainer: at most
6000 epochs, 20 validation failures, minimum gradient 1e-7, goal 0, the weights of the best validation
epoch kept.

Why LMMLP trains ~1000 networks in minutes, not the paper's hours:
  * The two outputs share the hidden layer, so J^T J needs no (2N x P) Jacobian. With d = 1 - tanh^2 and
    z_n = d_n (x) [x_n, 1] (N x H(F+1)), the first-layer block is (Z^T Z) o (W2^T W2 (x) 1): one BLAS
    dsyrk over N rows instead of a product over 2N rows, half the flops; the output blocks are A^T A and
    (A^T Z) scaled by W2 rows, and the two outputs' cross block is zero by construction.
  * J^T J is built once per epoch into preallocated buffers (only the triangle LAPACK reads) and reused for
    every mu trial of that epoch; each trial is one copy, one Cholesky (cho_factor, no pivoting, no
    finiteness scan) and a forward pass, and a failed factorisation counts as a failed trial.
  * float64 numpy throughout, no Python loop over samples; the only loops are epochs and mu trials.
  * magfuse.learn.sweep runs fits on every core with joblib (one BLAS thread per worker), largest networks
    first so the workers finish together.
tools/bench_train.py measures the sweep's time against scikit-learn's lbfgs and adam solvers.
"""

from __future__ import annotations

import math
import time

import numpy as np
from numpy.lib.stride_tricks import as_strided
from scipy.linalg import LinAlgError, cho_factor, cho_solve
from scipy.linalg.blas import dsyrk  # pyright: ignore[reportAttributeAccessIssue]

from magfuse.errors import UserError
from magfuse.learn.mlp import MLP

__all__ = ["LMMLP", "MU_MIN"]

MU_MIN = 1e-20  # trainlm's floor on mu after a successful step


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


class LMMLP(MLP):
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
        mix: int = 0,
        mix_noise: float = 0.02,
        mix_neighbours: int = 30,
        mix_drop: float = 0.0,
        mix_drop_cols: int = 0,
    ):
        super().__init__(hidden, seed, val_frac)
        if mix < 0 or mix_noise < 0 or mix_neighbours < 1 or not 0 <= mix_drop < 1 or mix_drop_cols < 0:
            raise UserError(
                "LM's virtual rows need mix >= 0, mix_noise >= 0, mix_neighbours >= 1, 0 <= mix_drop < 1 and "
                "mix_drop_cols >= 0"
            )
        # virtual rows per training row, interpolated between spatial neighbours, jittered, anchors dropped
        # from the first mix_drop_cols inputs (magfuse.learn.augment)
        self.mix, self.mix_noise, self.mix_neighbours = int(mix), float(mix_noise), int(mix_neighbours)
        self.mix_drop, self.mix_drop_cols = float(mix_drop), int(mix_drop_cols)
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
        # a plain network's dict as before
        mix = ("mix", "mix_noise", "mix_neighbours", "mix_drop", "mix_drop_cols") if self.mix else ()
        return {k: getattr(self, k) for k in (*keys, "mu_max", "goal", *mix)}

    def fit(self, X, Y, groups=None, split_seed: int | None = None) -> LMMLP:
        """Train on X (N, F) scaled to [-1, 1] and Y (N, 2) metres; groups keep a location on one side."""
        t0 = time.perf_counter()
        X, T, tr, va = self._start_fit(X, Y, groups, split_seed)
        W1, b1, W2, b2 = _nguyen_widrow(X, self.hidden, np.random.default_rng(self.seed))
        w = np.concatenate([np.column_stack([W1, b1]).ravel(), np.column_stack([W2, b2]).ravel()])
        X1 = np.column_stack([X, np.ones(len(X))])
        Xt, Tt = X1[tr], T[tr]
        if self.mix:  # virtual rows between the training part's places; the validation rows stay as surveyed
            from magfuse.learn.augment import interpolated

            Xt, Tt = interpolated(
                Xt,
                Tt,
                np.asarray(Y, dtype=float)[tr],
                self.mix,
                self.mix_noise,
                self.mix_neighbours,
                self.seed,
                self.mix_drop,
                self.mix_drop_cols,
            )
        w, hist = self._train(w, Xt, Tt, X1[va], T[va])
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
