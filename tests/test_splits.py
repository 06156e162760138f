"""Protocols never put one location on both sides; metrics are the paper's equations."""

from __future__ import annotations

import numpy as np
import pytest

from magfuse.errors import UserError
from magfuse.learn.metrics import errors_m, metrics
from magfuse.learn.splits import make_splits


def test_metrics_equal_hand_computed_values():
    pred = np.array([[3.0, 0.0], [0.0, 4.0], [6.0, 8.0]])
    truth = np.zeros((3, 2))
    e = errors_m(pred, truth)
    np.testing.assert_allclose(e, [3.0, 4.0, 10.0])
    m = metrics(e)
    assert m["mae"] == pytest.approx(17 / 3)  # eq. 4
    assert m["std"] == pytest.approx(
        np.sqrt(((3 - 17 / 3) ** 2 + (4 - 17 / 3) ** 2 + (10 - 17 / 3) ** 2) / 2)
    )
    assert m["rmse"] == pytest.approx(np.sqrt((9 + 16 + 100) / 3))  # eq. 7
    assert m["median"] == 4.0 and m["p90"] == pytest.approx(8.8)


def _repeated_scans(n_loc=60, scans=4, seed=0):
    rng = np.random.default_rng(seed)
    centres = rng.uniform(0, 12, (n_loc, 2))
    xy = np.repeat(centres, scans, axis=0) + rng.normal(0, 0.01, (n_loc * scans, 2))
    location = np.repeat([f"L{i}" for i in range(n_loc)], scans)
    split = np.tile(["m1", "m2", "m1", "m2"], n_loc)
    kind = np.array(["grid"] * len(xy))
    return kind, xy, location, split


def test_blocks_keep_every_location_on_one_side():
    kind, xy, location, _ = _repeated_scans()
    p = make_splits("blocks:2:5", kind, xy, location)
    assert len(p.splits) == 5
    tested = np.concatenate([s.test for s in p.splits])
    assert sorted(tested) == list(range(len(xy)))  # every row tested exactly once
    for s in p.splits:
        assert not set(location[s.train]) & set(location[s.test])


def test_a_dataset_split_drops_shared_locations_from_training():
    kind, xy, location, split = _repeated_scans()
    split[: 30 * 4] = "m1"  # locations L0..L29 were only surveyed in campaign 1, L30..L59 in both
    p = make_splits("split:m1:m2", kind, xy, location, split)
    s = p.splits[0]
    assert len(s.test) == 60 and set(location[s.train]) == {f"L{i}" for i in range(30)}
    assert not set(location[s.train]) & set(location[s.test])


def test_every_second_and_grid_test_are_the_papers():
    kind = np.array(["grid"] * 10 + ["test"] * 3)
    xy = np.column_stack([np.arange(13.0), np.zeros(13)])
    loc = np.array([f"p{i}" for i in range(13)])
    s = make_splits("every-second", kind, xy, loc).splits[0]
    assert s.train.tolist() == [0, 2, 4, 6, 8] and s.test.tolist() == [1, 3, 5, 7, 9]
    s = make_splits("grid-test", kind, xy, loc).splits[0]
    assert s.train.tolist() == list(range(10)) and s.test.tolist() == [10, 11, 12]


def test_a_split_sharing_a_location_or_too_small_is_refused():
    kind = np.array(["grid"] * 6 + ["test"] * 2)
    xy = np.zeros((8, 2))
    loc = np.array(["a", "b", "c", "d", "e", "f", "a", "g"])  # test row 6 repeats grid location "a"
    with pytest.raises(UserError, match="location a in both train and test"):
        make_splits("grid-test", kind, xy, loc)
    with pytest.raises(UserError, match="too small"):
        make_splits("grid-test", np.array(["grid", "grid", "test"]), xy[:3], np.array(["a", "b", "c"]))
    with pytest.raises(UserError, match="unknown split"):
        make_splits("half", kind, xy, loc)


def test_blocks_take_an_origin_and_a_fold_seed_and_never_train_on_test_points():
    kind, xy, location, _ = _repeated_scans()
    base = make_splits("blocks:3:4", kind, xy, location, seed=0)
    # the tiles start at the origin: shifted by a whole tile they are the same tiles, by half one they differ
    same = make_splits("blocks:3:4", kind, xy, location, seed=0, origin=(3.0, -6.0))
    moved = make_splits("blocks:3:4", kind, xy, location, seed=0, origin=(1.5, 1.5))

    def tiles(p):
        return sorted(tuple(sorted(set(location[s.test]))) for s in p.splits)

    assert tiles(same) == tiles(base) and tiles(moved) != tiles(base)
    assert "from (1.5, 1.5)" in moved.description
    # the fold seed deals the tiles alone: another seed for the models, the same folds
    other = make_splits("blocks:3:4", kind, xy, location, seed=9, fold_seed=0)
    assert all(np.array_equal(a.test, b.test) for a, b in zip(base.splits, other.splits, strict=True))
    assert tiles(make_splits("blocks:3:4", kind, xy, location, seed=0, fold_seed=1)) != tiles(base)
    # rows of kind "test" are tested in their tile's fold and never trained on
    kind = kind.copy()
    kind[::5] = "test"
    p = make_splits("blocks:3:4", kind, xy, location, seed=0)
    assert sorted(p.test_rows) == list(range(len(xy)))
    assert all((kind[s.train] == "grid").all() for s in p.splits)
    with pytest.raises(UserError, match="blocks takes blocks"):
        make_splits("blocks:x", kind, xy, location)
