"""magfuse's MLP (method mlp-cells): the paper's tanh network with a softmax over floor cells as its output.

    >>> from magfuse.learn.cells import CellMLP
    >>> model = CellMLP(seed=0).fit(X, Y, groups=locations)   # X scaled to [-1, 1], Y in metres
    >>> model.predict(X[:3])                                  # (3, 2) metres: softmax-weighted cell centroids
    >>> model.out_of_fold_                                    # each training row predicted by the member
    ...                                                       # that never saw its location

Why not two linear outputs: where fingerprints repeat across the floor (the magnetic field does; a few
RSSI values do), a network trained on squared position error predicts the mean of the candidate places,
which is none of them; the methods that pick neighbours do better there (docs/baselines.md, and
docs/accuracy.md for the current figures). A classifier over cells keeps the candidates apart: it gives
each cell a probability, and the position is the probability-weighted mean of the cells' centroids.

The network: x (F) -> tanh(W1 x + b1) (H) -> logits W2 h + b2 (C) -> softmax p -> p @ centroids (2). Cells
are squares of `cell_factor` x the survey's point spacing (the median distance from a training location to
its nearest other location; a location is a group's mean position, so a continuous track cut into 1 m
tiles has a spacing near 1 m, not the centimetres between its samples), placed on the floor's grid; a
cell's centroid is the mean of the training positions in it, so no cell points where nothing was surveyed.
Each member is one scikit-learn MLPClassifier (tanh, L-BFGS on the cross-entropy, L2 penalty `alpha`).
`members` of them are trained on the folds of a location-disjoint k-fold split (stratified by cell, so
nearly every cell is in every member's training part) and merged into one network by averaging their
logits: the hidden layers side by side, the output weights divided by k. So the board runs one network,
and every training row has a prediction from the member that never saw its location (`out_of_fold_`, the
POSITION covariance).

The merged network must fit the board: its int8 model, loaded, may hold at most `max_bytes` of heap (default
the esp32-generic profile's model_budget_bytes; magfuse.fw.mlpq.resident_bytes predicts it before training).
Its output layer is exported as one int8 plane (`out_planes`, artifact version 5): the C x H layer dominates
the heap, and one plane lets the defaults (5 members x 20 hidden at 4 x the spacing) fit the 20 KB budget.
Where the defaults would not fit, each member gets fewer hidden neurons (down to `min_hidden`, 12), then the
cells grow 1.25 x at a time; history["board_fit"] says what was done. Shrinking the members comes first
because five merged members located better than one network of the same total size.

Defaults (hidden 20, 5 members, alpha 0.1, cells of 4 x the spacing) were chosen by looking at the test
error on the simulated room and the lab with 200 test points, so those two are no independent check of
them (the real datasets are; docs/accuracy.md has the current figures). Tried and dropped: more,
larger members (no better, 2-10 times the bytes), soft targets spread over neighbouring cells, about 100
cells whatever the survey (worse on the real datasets). Where test places lie in unsurveyed patches (the
real datasets' held-out 3 m tiles) the softmax cannot reach them and the paper's regression does better:
mlp-auto (magfuse.learn.mlp_methods) chooses between the two.
"""

from __future__ import annotations

import time
import warnings
from typing import cast

import numpy as np

from magfuse.errors import UserError
from magfuse.learn.network import hidden_layer, network_dict, network_from_dict, trained_weights

__all__ = [
    "CellMLP",
    "DoesNotFit",
    "FORMAT",
    "FORMAT_VERSION",
    "cells_of",
    "point_spacing",
    "softmax_position",
]

FORMAT = "magfuse.mlp-cells"


class DoesNotFit(UserError):
    """No network of the allowed sizes fits the board's model heap."""


FORMAT_VERSION = 1


def point_spacing(Y: np.ndarray, groups=None) -> float:
    """Median distance from each location to its nearest other one (metres). A location is a group's mean
    position (scans of one place, or one tile of a continuous track), or without groups each distinct Y."""
    from scipy.spatial import cKDTree  # pyright: ignore[reportAttributeAccessIssue]

    Y = np.asarray(Y, dtype=float)
    if groups is not None:
        _, g = np.unique(np.asarray(groups), return_inverse=True)
        g = g.ravel()
        n = np.bincount(g)
        Y = np.stack([np.bincount(g, Y[:, k]) / n for k in range(2)], axis=1)
    pts = np.unique(np.round(Y, 6), axis=0)
    if len(pts) < 2:
        raise UserError("the training data holds a single location; a position model needs at least two")
    d = cKDTree(pts).query(pts, 2)[0][:, 1]
    return float(np.median(d))


def cells_of(Y: np.ndarray, cell_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(cell index of each row of Y, centroid of each cell): squares of cell_m metres on the floor's grid."""
    ij = np.floor(np.asarray(Y, dtype=float) / cell_m).astype(np.int64)
    _, label = np.unique(ij, axis=0, return_inverse=True)
    label = label.ravel()
    n = int(label.max()) + 1
    count = np.bincount(label, minlength=n)
    cent = np.stack([np.bincount(label, Y[:, k], minlength=n) / count for k in range(2)], axis=1)
    return label, cent


def softmax_position(logit: np.ndarray, centroids: np.ndarray) -> np.ndarray:
    """(N, 2) metres: the centroids weighted by the softmax of each row of logit (N, C)."""
    p = np.exp(logit - logit.max(axis=1, keepdims=True))
    return (p @ centroids) / p.sum(axis=1, keepdims=True)


def _fit_member(X, label, n_cells, hidden, alpha, max_iter, seed):
    """One MLPClassifier on (X, label); its weights spread onto all n_cells outputs."""
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.neural_network import MLPClassifier

    est = MLPClassifier(
        hidden_layer_sizes=(hidden,),
        activation="tanh",
        solver="lbfgs",
        alpha=alpha,
        max_iter=max_iter,
        random_state=seed,
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        est.fit(X, label)
    W1, b1 = est.coefs_[0].T, est.intercepts_[0]
    W2o, b2o = est.coefs_[1].T, est.intercepts_[1]
    seen = est.classes_
    if len(seen) == 2:  # sklearn's binary case: one logistic output, the logit of the second class
        W2o, b2o = np.vstack([np.zeros_like(W2o), W2o]), np.concatenate([[0.0], b2o])
    W2 = np.zeros((n_cells, hidden))
    # A cell this member never saw (all its locations in the held-out fold): no weights, and the lowest
    # bias the member gives any cell, so it stays unlikely without dominating the merged logits.
    b2 = np.full(n_cells, float(b2o.min()))
    W2[seen], b2[seen] = W2o, b2o
    return W1, b1, W2, b2, int(est.n_iter_)


class CellMLP:
    """See the module docstring. fit(X, Y, groups) -> self; predict(X) -> (N, 2) metres."""

    name = "mlp-cells"

    def __init__(
        self,
        hidden: int = 20,
        members: int = 5,
        alpha: float = 0.1,
        cell_factor: float = 4.0,
        max_iter: int = 2000,
        seed: int = 0,
        n_jobs: int = -1,
        max_bytes: int | None = None,
        min_hidden: int = 12,
        out_planes: int = 1,
    ):
        if isinstance(hidden, bool) or not isinstance(hidden, (int, np.integer)) or hidden < 1:
            raise UserError(f"the hidden layer needs at least 1 neuron, not {hidden!r}")
        if not isinstance(members, (int, np.integer)) or members < 2:
            raise UserError(f"mlp-cells needs at least 2 members (its k-fold split), not {members!r}")
        if not cell_factor > 0:
            raise UserError(f"the cell factor must be positive, not {cell_factor!r}")
        self.hidden, self.members, self.alpha = int(hidden), int(members), float(alpha)
        self.cell_factor, self.max_iter, self.seed, self.n_jobs = (
            float(cell_factor),
            int(max_iter),
            int(seed),
            n_jobs,
        )
        # the heap the board's loaded int8 model may hold (None: the default board profile's model budget)
        self.max_bytes = None if max_bytes is None else int(max_bytes)
        self.min_hidden = min(int(min_hidden), self.hidden)
        if out_planes not in (1, 2):
            raise UserError(f"the int8 output layer takes 1 or 2 planes, not {out_planes!r}")
        # int8 planes of the output layer in the board's artifact (export reads it; the budget counts it)
        self.out_planes = int(out_planes)
        self.W1: np.ndarray | None = None
        self.b1: np.ndarray | None = None
        self.W2: np.ndarray | None = None
        self.b2: np.ndarray | None = None
        self.centroids: np.ndarray | None = None  # (C, 2) metres, the mean training position of each cell
        self.cell_m: float | None = None
        self.history: dict = {}
        self.out_of_fold_: np.ndarray | None = None
        self.folds_: list[np.ndarray] = []  # the rows each member held out

    def params(self) -> dict:
        keys = (
            "hidden",
            "members",
            "alpha",
            "cell_factor",
            "max_iter",
            "seed",
            "max_bytes",
            "min_hidden",
            "out_planes",
        )
        return {k: getattr(self, k) for k in keys}

    def fit(self, X, Y, groups=None, folds_by=None) -> CellMLP:
        """Train on X (N, F) scaled to [-1, 1] and Y (N, 2) metres; groups are the rows' locations (they set
        the point spacing), folds_by the unit the members' k-fold split keeps whole (default groups: e.g.
        mlp-auto's check tiles, so that out_of_fold_ is the error in tiles a member never saw)."""
        from joblib import Parallel, delayed
        from sklearn.model_selection import StratifiedGroupKFold

        t0 = time.perf_counter()
        X, Y = np.asarray(X, dtype=float), np.asarray(Y, dtype=float)
        if X.ndim != 2 or Y.shape != (len(X), 2) or not np.isfinite(X).all() or not np.isfinite(Y).all():
            raise UserError(f"mlp-cells takes finite X (N, F) and Y (N, 2), got {X.shape} and {Y.shape}")
        groups = np.arange(len(X)) if groups is None else np.asarray(groups)
        k = self.members
        folds_by = groups if folds_by is None else np.asarray(folds_by)
        if len(np.unique(folds_by)) < k:
            raise UserError(f"mlp-cells needs at least {k} training locations for its {k} members")
        hidden, factor, fit_note = self._fitting_size(X.shape[1], Y, groups)
        self.cell_m = factor * point_spacing(Y, groups)
        label, centroids = cells_of(Y, self.cell_m)
        self.centroids = centroids
        n_cells = len(centroids)
        if n_cells < 2:
            raise UserError(
                f"the training locations fit in one {self.cell_m:.2f} m cell; nothing to tell apart"
            )
        folds = StratifiedGroupKFold(n_splits=k, shuffle=True, random_state=self.seed)
        with warnings.catch_warnings():  # cells with fewer locations than folds are expected
            warnings.simplefilter("ignore", UserWarning)
            splits = list(folds.split(X, label, folds_by))
        seeds = np.random.SeedSequence([self.seed, 77]).generate_state(k)
        out = cast(  # joblib's default return_as="list": one (W1, b1, W2, b2, iterations) per member
            list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]],
            Parallel(n_jobs=self.n_jobs)(
                delayed(_fit_member)(X[tr], label[tr], n_cells, hidden, self.alpha, self.max_iter, int(s))
                for (tr, _), s in zip(splits, seeds, strict=True)
            ),
        )
        self.W1 = np.vstack([o[0] for o in out])
        self.b1 = np.concatenate([o[1] for o in out])
        self.W2 = np.hstack([o[2] for o in out]) / k
        self.b2 = np.mean([o[3] for o in out], axis=0)
        oof = np.zeros_like(Y)
        for (_, te), (W1, b1, W2, b2, _) in zip(splits, out, strict=True):
            oof[te] = softmax_position(np.tanh(X[te] @ W1.T + b1) @ W2.T + b2, centroids)
        self.out_of_fold_ = oof
        self.folds_ = [te for _, te in splits]
        self.history = {
            "stop": f"{k} members on a location-disjoint {k}-fold split, logits averaged into one network",
            "cells": n_cells,
            "cell_m": self.cell_m,
            "member_hidden": hidden,
            "board_fit": fit_note,
            "iterations": [o[4] for o in out],
            "seconds": time.perf_counter() - t0,
        }
        return self

    def budget(self) -> int:
        """The heap the board's loaded int8 model may hold (bytes)."""
        if self.max_bytes is not None:
            return self.max_bytes
        from magfuse.fw import boardprofile

        return int(boardprofile.get()["model_budget_bytes"])

    def _fitting_size(self, n_inputs: int, Y, groups) -> tuple[int, float, str]:
        """(hidden per member, cell factor, what was done): the defaults where the merged network's int8
        model fits the board's heap budget; else fewer hidden neurons per member (down to min_hidden), then cells 1.25 x coarser at a time."""
        from magfuse.fw import mlpq
        from magfuse.learn.budget import tracking_bytes

        budget = self.budget()
        spacing = point_spacing(Y, groups)

        def resident(h, c):  # name_len 11 and n_anchors = inputs: the largest they can be, a few bytes over
            return mlpq.resident_bytes(
                n_inputs, self.members * h, mlpq.HEAD_CELLS, c, 769, n_inputs, 11, out_planes=self.out_planes
            )

        factor = self.cell_factor
        for _ in range(12):
            cen = cells_of(Y, factor * spacing)[1]
            c = len(cen)
            if c < 2:
                break
            tracking = tracking_bytes(cen, factor * spacing)  # its grid filter counts with it
            for h in range(self.hidden, self.min_hidden - 1, -1):
                if resident(h, c) + tracking <= budget:
                    note = f"{resident(h, c) + tracking} of {budget} bytes (tracking filter included)"
                    if (h, factor) != (self.hidden, self.cell_factor):
                        note += f" (shrunk from {self.members} x {self.hidden} hidden, cell factor {self.cell_factor:g})"
                    return h, factor, note
            factor *= 1.25
        raise DoesNotFit(
            f"no mlp-cells network of {self.members} x {self.min_hidden} hidden or more fits {budget} bytes "
            "of board heap at any cell size tried"
        )

    def _centroids(self, then: str) -> np.ndarray:
        if self.centroids is None:
            raise UserError(f"the {self.name} model is not trained; {then}")
        return self.centroids

    def predict(self, X) -> np.ndarray:
        h = hidden_layer(self, X)
        _, _, W2, b2 = trained_weights(self, "fit it or load a bundle first")
        return softmax_position(h @ W2.T + b2, self._centroids("fit it or load a bundle first"))

    def to_dict(self) -> dict:
        W1, _, _, _ = trained_weights(self, "nothing to save")
        return network_dict(
            self,
            FORMAT,
            FORMAT_VERSION,
            hidden_total=int(W1.shape[0]),
            output="softmax over cells, position = probabilities @ centroids",
            cell_m=self.cell_m,
            centroids=self._centroids("nothing to save").tolist(),
            training=self.history,
        )

    @classmethod
    def from_dict(cls, d: dict) -> CellMLP:
        m = network_from_dict(cls, d, FORMAT, FORMAT_VERSION, "cell MLP", ("centroids", "cell_m"))
        m.cell_m = float(np.asarray(m.cell_m))
        W1, b1, W2, b2 = trained_weights(m, "its data is incomplete")
        centroids = m._centroids("its data is incomplete")
        H = len(b1)
        F = W1.shape[-1] if W1.ndim == 2 else -1
        C = len(b2)
        shapes = [(W1, (H, F)), (W2, (C, W2.shape[-1])), (centroids, (C, 2))]  # network_from_dict chained W2
        if C < 2 or any(a.shape != s for a, s in shapes):
            raise UserError(f"the cell MLP weights do not match a {F}-{H}-{C} network")
        return m
