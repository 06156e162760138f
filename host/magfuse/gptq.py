"""The rounding of an int8 output layer of one plane (mlp-cells' P = 1, docs/model-format.md, "Arithmetic").

    hi, b = one_plane(w, scale, z, b)   # w (C, H) on activations z (N, H); hi int8, b the bias to store

Rounding each weight to its row's nearest step treats the H rounding errors of a row as independent, while
the activations they multiply are not: the merged members of mlp-cells learn overlapping features. GPTQ
(Frantar et al. 2022, "GPTQ"; Hassibi and Stork's optimal brain surgeon) rounds a row column by column and
moves each rounding error onto the columns not yet rounded through the inverse covariance of the
activations, so that the row's output on activations like z changes as little as possible; the row's bias
(int32, so free) then takes the error's mean. The activations come from no data: `box_activations` draws
inputs uniformly from the training range the bundle's scaler holds (seeded, so the export is reproducible).
On the cells heads mlp-auto chooses on lab, lab-day and lab-200 (tools/bench_infer.py --datasets), the int8
model's distance from the float model over their 1408 training rows fell from 1.20, 1.59 and 0.99 cm to
0.63, 0.88 and 0.62 cm at the 95th percentile; the artifact's format and size are unchanged.
"""

from __future__ import annotations

import numpy as np

CAL_ROWS = 4096  # inputs drawn from the training box
CAL_SEED = 0
DAMP = 0.01  # added to the covariance's diagonal, in units of its mean diagonal: a neuron that barely moves


def box_activations(m, n: int = CAL_ROWS, seed: int = CAL_SEED) -> np.ndarray:
    """The last hidden layer's float activations (n, H_L) of n inputs drawn uniformly from the training range
    of each raw input (m.in_lo .. m.in_hi: what the scaler maps onto [-1, 1]); m, an export.FloatMLP."""
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(m.in_lo, dtype=float), np.asarray(m.in_hi, dtype=float)
    return m.hidden(rng.uniform(lo, hi, (n, len(lo))))


def round_rows(w: np.ndarray, scale: np.ndarray, cov: np.ndarray, damp: float = DAMP) -> np.ndarray:
    """GPTQ: the int8 steps (C, H) of each row of w at its scale (C,), column by column, each column's
    rounding error carried onto the later columns through the upper Cholesky factor of the inverse of cov
    (H, H, the activations' covariance), clipped to +-127."""
    hess = cov + damp * max(float(np.mean(np.diag(cov))), 1e-12) * np.eye(len(cov))
    u = np.linalg.cholesky(np.linalg.inv(hess)).T
    rest = np.array(w, dtype=float)
    q = np.zeros(rest.shape)
    for j in range(rest.shape[1]):
        q[:, j] = np.clip(np.round(rest[:, j] / scale), -127, 127)
        err = (rest[:, j] - q[:, j] * scale) / u[j, j]
        rest[:, j + 1 :] -= np.outer(err, u[j, j + 1 :])
    return q.astype(np.int8)


def one_plane(w: np.ndarray, scale: np.ndarray, z: np.ndarray, b: np.ndarray, free=None):
    """(hi, bias) of an output layer w (C, H) stored as one int8 plane at per-row scale (C,), on activations
    like z (N, H) in the units the board multiplies: hi the int8 steps, bias b less the mean of what rounding
    moved (its units). free (C,) bool: the rows GPTQ may round (default all); the others (a row whose scale
    was raised for its bias) are rounded to their nearest step, their bias kept."""
    free = np.ones(len(w), dtype=bool) if free is None else np.asarray(free, dtype=bool)
    hi = np.clip(np.round(w / scale[:, None]), -127, 127).astype(np.int8)
    bias = np.array(b, dtype=float)
    if free.any():
        mu = z.mean(axis=0)
        cov = (z - mu).T @ (z - mu) / len(z)
        hi[free] = round_rows(w[free], scale[free], cov)
        bias[free] -= (hi[free] * scale[free, None] - w[free]) @ mu
    return hi, bias
