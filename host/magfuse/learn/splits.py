"""Evaluation splits: which rows train and which test, written so that train and test never share a
location: repeated scans of one place are one location, and a split that would put a location on both sides
is refused. (The errors and their statistics are magfuse.learn.metrics.)

    plan = make_splits("grid-test", d.kind, d.xy, d.location, d.split, seed=0)
    for s in plan.splits: ...                       # s.train, s.test: row indices

Splits (`--split`):
  all-grid       train on every grid point, test on the same points (the paper's "training data" error)
  every-second   train on every second grid point in survey order, test on the others (paper, room)
  grid-test      train on the grid, test on the off-grid test points (paper, lab)
  blocks[:S[:K]] K-fold cross-validation over S x S metre tiles (default 2 m, 5 folds): every location of a
                 tile is tested by the one model that never saw the tile; the tiles are laid from `origin`
                 (default the corner (0, 0)) and dealt to folds by `fold_seed` (default the seed). Rows of
                 kind "test" (off-grid check points) are tested in their tile's fold and never trained on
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
class SplitPlan:
    """A named way to split a survey: one Split, or one per fold of a cross-validation."""

    name: str
    description: str
    splits: list[Split]
    training_error: bool = False  # test rows are training rows (the "all-grid" split)

    @property
    def test_rows(self) -> np.ndarray:
        return np.concatenate([s.test for s in self.splits])


def make_splits(
    spec: str,
    kind: np.ndarray,
    xy: np.ndarray,
    location: np.ndarray,
    split: np.ndarray | None = None,
    seed: int = 0,
    origin: tuple[float, float] = (0.0, 0.0),
    fold_seed: int | None = None,
) -> SplitPlan:
    """The splits a spec names over a survey's rows (kind, xy, location and split label per row); origin
    and fold_seed place the tiles of blocks and deal them to folds (fold_seed None: seed)."""
    kind = np.asarray(kind)
    location = np.asarray(location)
    grid = np.flatnonzero(kind == "grid")
    name, _, rest = spec.partition(":")
    if name == "all-grid":
        p = SplitPlan(
            spec,
            "train on all grid points, test on the same points (training error)",
            [Split(grid, grid)],
            training_error=True,
        )
    elif name == "every-second":
        p = SplitPlan(
            spec,
            "train on every second grid point (survey order), test on the others",
            [Split(grid[0::2], grid[1::2])],
        )
    elif name == "grid-test":
        test = np.flatnonzero(kind == "test")
        p = SplitPlan(spec, "train on the grid, test on the off-grid test points", [Split(grid, test)])
    elif name == "blocks":
        size, _, folds = rest.partition(":")
        try:
            size_m, k = float(size or 2.0), int(folds or 5)
        except ValueError:
            raise UserError(
                f"the split {spec}: blocks takes blocks[:SIZE[:FOLDS]], e.g. blocks:3:5"
            ) from None
        p = _blocks(spec, kind, xy, location, size_m, k, seed if fold_seed is None else fold_seed, origin)
    elif name == "split":
        a, _, b = rest.partition(":")
        if split is None or not a or not b:
            raise UserError("the split split:A:B needs a survey with split labels, e.g. split:m1:m2")
        train = np.flatnonzero(np.isin(split, a.split("+")))
        test = np.flatnonzero(np.isin(split, b.split("+")))
        # Same place in both campaigns: keep it out of training, so the test is location-disjoint.
        train = train[~np.isin(location[train], location[test])]
        p = SplitPlan(
            spec,
            f"train on split {a}, test on split {b}, locations in both dropped from training",
            [Split(train, test)],
        )
    else:
        raise UserError(
            f"unknown split '{spec}' (known: all-grid, every-second, grid-test, blocks[:SIZE[:FOLDS]], split:A:B)"
        )
    for s in p.splits:
        if len(s.train) < 3 or len(s.test) < 1:
            raise UserError(
                f"the split {spec} leaves {len(s.train)} training and {len(s.test)} test points; "
                "the survey is too small for it"
            )
        if not p.training_error:
            shared = np.intersect1d(location[s.train], location[s.test])
            if len(shared):
                raise UserError(f"the split {spec} would put location {shared[0]} in both train and test")
    return p


def _blocks(spec, kind, xy, location, size, folds, seed, origin) -> SplitPlan:
    if not size > 0 or folds < 2:
        raise UserError(f"the split {spec}: the tile size must be positive and the folds at least 2")
    locs, inv = np.unique(location, return_inverse=True)
    centre = np.zeros((len(locs), 2))
    np.add.at(centre, inv, xy)
    centre /= np.bincount(inv)[:, None]
    tiles = np.floor((centre - np.asarray(origin, dtype=float)) / size).astype(int)
    tile_ids, tile_of_loc = np.unique(tiles, axis=0, return_inverse=True)
    order = np.random.default_rng([seed, 70]).permutation(len(tile_ids))
    fold_of_tile = np.empty(len(tile_ids), dtype=int)
    fold_of_tile[order] = np.arange(len(tile_ids)) % folds
    fold_of_row = fold_of_tile[tile_of_loc.ravel()][inv]
    trainable = np.asarray(kind) != "test"  # off-grid check points are tested, never trained on
    splits = [
        Split(np.flatnonzero((fold_of_row != f) & trainable), np.flatnonzero(fold_of_row == f))
        for f in range(folds)
    ]
    at = "" if tuple(origin) == (0.0, 0.0) else f" from ({origin[0]:g}, {origin[1]:g})"
    return SplitPlan(
        spec, f"{folds}-fold cross-validation over {size:g} m tiles{at} (fold seed {seed})", splits
    )
