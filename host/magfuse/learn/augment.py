"""Virtual fingerprints between surveyed places: the training rows of magfuse's MLP (method mlp-mix) grown
by interpolation between spatial neighbours.

    >>> from magfuse.learn.augment import interpolated
    >>> Xa, Ta = interpolated(X, T, positions, copies=3, noise=0.02, neighbours=30, seed=0)

Why: a survey samples the floor at points, and a location-disjoint test asks for the places between and
beyond them (the real datasets' held-out 3 m tiles). A network fitted on the points alone is free to do
anything between them. Each virtual row here is a surveyed row mixed with one of its `neighbours` nearest
surveyed rows by position, with one weight lam ~ U(0, 1) for the inputs and the targets alike (a straight
line through signal space between two places stands for the places between them: RSSI and the field vary
smoothly over short distances), plus Gaussian noise of `noise` (in the scaled input units, [-1, 1]) on the
inputs that vary, and with probability `drop` an anchor's RSSI set to the weakest the survey heard (an anchor
not heard at test time, a frame lost). The network then learns a map that is also right between the
surveyed places, and that no single anchor carries alone.

Only the rows given are mixed, so a fit that holds rows out for early stopping (magfuse.learn.lm) mixes its
training part alone and its validation rows stay surveyed rows it never saw. tools/bench_accuracy.py
measures mlp-mix beside mlp-lm-ens, the same sweep and ensemble without the virtual rows.
"""

from __future__ import annotations

import numpy as np

__all__ = ["interpolated"]


def interpolated(
    X: np.ndarray,
    T: np.ndarray,
    positions: np.ndarray,
    copies: int,
    noise: float,
    neighbours: int,
    seed: int,
    drop: float = 0.0,
    drop_cols: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """(X, T) with `copies` virtual rows per row after the rows themselves: row i mixed with a random one of
    its `neighbours` nearest other rows by `positions` (N, 2) metres, lam * row_i + (1 - lam) * row_j on
    inputs X and targets T alike, N(0, noise^2) added to the inputs that vary in X, and each of the first
    `drop_cols` inputs (the anchors' RSSI) of a virtual row set with probability `drop` to -1, the weakest
    the survey heard (an anchor not heard at test time)."""
    from scipy.spatial import cKDTree  # pyright: ignore[reportAttributeAccessIssue]

    X, T, positions = (
        np.asarray(X, dtype=float),
        np.asarray(T, dtype=float),
        np.asarray(positions, dtype=float),
    )
    n = len(X)
    k = min(int(neighbours), n - 1)
    if copies < 1 or k < 1:
        return X, T
    rng = np.random.default_rng(seed)
    near = cKDTree(positions).query(positions, k + 1)[1][:, 1:]  # (N, k): the nearest others, not itself
    varies = np.ptp(X, axis=0) > 0
    xs, ts = [X], [T]
    for _ in range(int(copies)):
        j = near[np.arange(n), rng.integers(0, k, n)]
        lam = rng.random((n, 1))
        x = lam * X + (1 - lam) * X[j]
        x[:, varies] += noise * rng.standard_normal((n, int(varies.sum())))
        if drop > 0 and drop_cols > 0:
            gone = rng.random((n, drop_cols)) < drop
            x[:, :drop_cols][gone] = -1.0
        xs.append(x)
        ts.append(lam * T + (1 - lam) * T[j])
    return np.vstack(xs), np.vstack(ts)
