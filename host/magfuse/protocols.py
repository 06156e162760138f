"""Evaluation protocols and metrics (Sarcevic et al. 2023, eq. 4-7), written so that train and test never
share a location: repeated scans of one place are one location, and a split that would put a location on
both sides is refused.

Protocols (`--protocol`):
  all-grid       train on every grid point, test on the same points (the paper's "training data" error)
  every-second   train on every second grid point in survey order, test on the others (paper, room)
  grid-test      train on the grid, test on the off-grid test points (paper, lab)
  blocks[:S[:K]] K-fold cross-validation over S x S metre tiles (default 2 m, 5 folds): every location of a
                 tile is tested by the one model that never saw the tile
  split:A:B      a dataset's own split labels: train on label(s) A, test on B ("+" joins labels)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from magfuse.errors import UserError


@dataclass
class Split:
    train: np.ndarray  # row indices
    test: np.ndarray


@dataclass
class Protocol:
    name: str
    description: str
    splits: list[Split]
    training_error: bool = False  # test rows are training rows (the "all-grid" protocol)

    @property
    def test_rows(self) -> np.ndarray:
        return np.concatenate([s.test for s in self.splits])


def make_protocol(
    spec: str,
    kind: np.ndarray,
    xy: np.ndarray,
    location: np.ndarray,
    split: np.ndarray | None = None,
    seed: int = 0,
) -> Protocol:
    """The splits of a protocol over a survey's rows (kind, xy, location and split label per row)."""
    kind = np.asarray(kind)
    location = np.asarray(location)
    grid = np.flatnonzero(kind == "grid")
    name, _, rest = spec.partition(":")
    if name == "all-grid":
        p = Protocol(
            spec,
            "train on all grid points, test on the same points (training error)",
            [Split(grid, grid)],
            training_error=True,
        )
    elif name == "every-second":
        p = Protocol(
            spec,
            "train on every second grid point (survey order), test on the others",
            [Split(grid[0::2], grid[1::2])],
        )
    elif name == "grid-test":
        test = np.flatnonzero(kind == "test")
        p = Protocol(spec, "train on the grid, test on the off-grid test points", [Split(grid, test)])
    elif name == "blocks":
        size, _, folds = rest.partition(":")
        p = _blocks(spec, xy, location, float(size or 2.0), int(folds or 5), seed)
    elif name == "split":
        a, _, b = rest.partition(":")
        if split is None or not a or not b:
            raise UserError("protocol split:A:B needs a survey with split labels, e.g. split:m1:m2")
        train = np.flatnonzero(np.isin(split, a.split("+")))
        test = np.flatnonzero(np.isin(split, b.split("+")))
        # Same place in both campaigns: keep it out of training, so the test is location-disjoint.
        train = train[~np.isin(location[train], location[test])]
        p = Protocol(
            spec,
            f"train on split {a}, test on split {b}, locations in both dropped from training",
            [Split(train, test)],
        )
    else:
        raise UserError(
            f"unknown protocol '{spec}' (known: all-grid, every-second, grid-test, blocks[:SIZE[:FOLDS]], split:A:B)"
        )
    for s in p.splits:
        if len(s.train) < 3 or len(s.test) < 1:
            raise UserError(
                f"protocol {spec} leaves {len(s.train)} training and {len(s.test)} test points; "
                "the survey is too small for it"
            )
        if not p.training_error:
            shared = np.intersect1d(location[s.train], location[s.test])
            if len(shared):
                raise UserError(f"protocol {spec} would put location {shared[0]} in both train and test")
    return p


def _blocks(spec, xy, location, size, folds, seed) -> Protocol:
    if size <= 0 or folds < 2:
        raise UserError(f"protocol {spec}: the tile size must be positive and the folds at least 2")
    locs, inv = np.unique(location, return_inverse=True)
    centre = np.zeros((len(locs), 2))
    np.add.at(centre, inv, xy)
    centre /= np.bincount(inv)[:, None]
    tiles = np.floor(centre / size).astype(int)
    tile_ids, tile_of_loc = np.unique(tiles, axis=0, return_inverse=True)
    order = np.random.default_rng([seed, 70]).permutation(len(tile_ids))
    fold_of_tile = np.empty(len(tile_ids), dtype=int)
    fold_of_tile[order] = np.arange(len(tile_ids)) % folds
    fold_of_row = fold_of_tile[tile_of_loc.ravel()][inv]
    splits = [Split(np.flatnonzero(fold_of_row != f), np.flatnonzero(fold_of_row == f)) for f in range(folds)]
    return Protocol(spec, f"{folds}-fold cross-validation over {size:g} m tiles (seed {seed})", splits)


def errors_m(pred: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """E_i of eq. 5: the Euclidean error of each point."""
    return np.hypot(pred[:, 0] - truth[:, 0], pred[:, 1] - truth[:, 1])


def metrics(err: np.ndarray) -> dict:
    """MAE (eq. 4), STD (eq. 6, with M - 1), RMSE (eq. 7), median and p90 of the errors, in metres."""
    e = np.asarray(err, dtype=float)
    return {
        "n": int(len(e)),
        "mae": float(e.mean()),
        "std": float(e.std(ddof=1)) if len(e) > 1 else 0.0,
        "rmse": float(np.sqrt(np.mean(e**2))),
        "median": float(np.median(e)),
        "p90": float(np.percentile(e, 90)),
    }
