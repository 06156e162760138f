"""magfuse's MLP: the average of the sweep's best networks, merged into one wider network.

The paper keeps the single network with the lowest validation error out of hidden sizes x restarts; the
others are thrown away, and the 30% of the training points held out for early stopping never train any of
them. magfuse's MLP (method mlp-lm-ens) runs the same sweep with a fresh 70/30 split per fit, as MATLAB's
dividerand does, and averages the k networks with the lowest validation error (never test data): averaging
cuts the variance LM's restarts leave, and the members' different held-out parts mean the ensemble learns
from every training point (docs/accuracy.md has its current figures beside the single best network's).
It costs nothing at export: k one-hidden-layer networks trained on the
same targets average into one network whose hidden layer is theirs side by side and whose output weights
are theirs divided by k (the target de-scaling is affine and shared), so the board runs one MLP.
"""

from __future__ import annotations

import numpy as np

from magfuse.learn.lm import LMMLP
from magfuse.learn.sweep import SweepResult


def merge(models: list) -> LMMLP:
    """One network equal to the mean of `models` (same inputs, same training targets)."""
    first = models[0]
    for m in models[1:]:
        if not (np.array_equal(m.y_lo, first.y_lo) and np.array_equal(m.y_hi, first.y_hi)):
            raise ValueError("networks trained on different targets cannot be merged")
    k = len(models)
    # the members' training settings (their virtual rows among them), the width theirs side by side
    out = LMMLP(**{**first.params(), "hidden": sum(m.hidden for m in models)})
    out._set_weights(
        np.vstack([m.W1 for m in models]),
        np.concatenate([m.b1 for m in models]),
        np.hstack([m.W2 for m in models]) / k,
        np.mean([m.b2 for m in models], axis=0),
    )
    out.y_lo, out.y_hi = first.y_lo, first.y_hi
    out.split_ = first.split_
    out.members_ = list(models)  # in memory only (a bundle stores the merged network)
    out.history = {
        "stop": f"mean of the {k} networks with the lowest validation error",
        "members": [int(m.hidden) for m in models],
    }
    return out


def best_k(result: SweepResult, k: int = 5) -> LMMLP:
    """Merge the k networks of a sweep (run with keep_models=True) that have the lowest validation MSE."""
    if result.models is None:
        raise ValueError("best_k needs the sweep's models: run it with keep_models=True")
    order = sorted(range(len(result.rows)), key=lambda i: result.rows[i]["val_mse"])
    return merge([result.models[i] for i in order[:k]])


def validation_residuals(model, X, Y) -> tuple[np.ndarray, np.ndarray] | None:
    """(rows, prediction - truth) on training rows the model did not learn from: a single network's own
    validation rows, or for a merged ensemble each row predicted by the members that held it out (out of
    bag), or for mlp-cells its out-of-fold predictions; None for a model that held nothing out (a baseline).
    X, Y are the training rows the model was fitted on."""
    oof = getattr(model, "out_of_fold_", None)
    if oof is not None:
        return np.arange(len(Y)), oof - Y
    members = getattr(model, "members_", None)
    if not members:
        if getattr(model, "split_", None) is None:
            return None
        val = model.split_[1]
        return val, model.predict(X[val]) - Y[val]
    total = np.zeros((len(X), 2))
    count = np.zeros(len(X))
    for m in members:
        val = m.split_[1]
        total[val] += m.predict(X[val])
        count[val] += 1
    rows = np.flatnonzero(count)
    return rows, total[rows] / count[rows, None] - Y[rows]
