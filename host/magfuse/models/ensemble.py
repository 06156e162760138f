"""magfuse's MLP: the average of the sweep's best networks, merged into one wider network.

The paper keeps the single network with the lowest validation error out of hidden sizes x restarts; the
others are thrown away. Averaging the k best (by the same validation error, never test data) cuts the
variance that LM's restarts leave, and costs nothing at export: k one-hidden-layer networks trained on the
same targets average into one network whose hidden layer is theirs side by side and whose output weights
are theirs divided by k (the target de-scaling is affine and shared), so the board runs one MLP.
"""

from __future__ import annotations

import numpy as np

from magfuse.models import mlp


def merge(models: list) -> mlp.LMMLP:
    """One network equal to the mean of `models` (same inputs, same training targets)."""
    first = models[0]
    for m in models[1:]:
        if not (np.array_equal(m.y_lo, first.y_lo) and np.array_equal(m.y_hi, first.y_hi)):
            raise ValueError("networks trained on different targets cannot be merged")
    k = len(models)
    out = mlp.LMMLP(sum(m.hidden for m in models), seed=first.seed)
    out._set_weights(
        np.vstack([m.W1 for m in models]),
        np.concatenate([m.b1 for m in models]),
        np.hstack([m.W2 for m in models]) / k,
        np.mean([m.b2 for m in models], axis=0),
    )
    out.y_lo, out.y_hi = first.y_lo, first.y_hi
    out.split_ = first.split_
    out.history = {
        "stop": f"mean of the {k} networks with the lowest validation error",
        "members": [int(m.hidden) for m in models],
    }
    return out


def best_k(result, k: int = 5) -> mlp.LMMLP:
    """Merge the k networks of a sweep (run with keep_models=True) that have the lowest validation MSE."""
    order = sorted(range(len(result.rows)), key=lambda i: result.rows[i]["val_mse"])
    return merge([result.models[i] for i in order[:k]])
