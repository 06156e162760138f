"""magfuse's MLP (mlp-cells): a softmax over floor cells, members on a location-disjoint k-fold split."""

from __future__ import annotations

import numpy as np
import pytest

from magfuse.errors import UserError
from magfuse.learn.cells import CellMLP, cells_of, point_spacing
from magfuse.learn.ensemble import validation_residuals


def _field(n_side=12, repeats=2, seed=0):
    """A 2.2 m x 2.2 m grid at 0.2 m, each point scanned `repeats` times, with smooth fingerprints."""
    rng = np.random.default_rng(seed)
    g = np.arange(n_side) * 0.2
    xy = np.array([(x, y) for x in g for y in g])
    loc = np.repeat(np.arange(len(xy)), repeats)
    xy = xy[loc]
    f = np.column_stack(
        [np.sin(2 * xy[:, 0]), np.cos(2 * xy[:, 1]), np.sin(xy.sum(1)), xy[:, 0] * xy[:, 1] / 5]
    )
    return f + rng.normal(0, 0.01, f.shape), xy, loc


def test_cells_and_centroids_by_hand():
    Y = np.array([[0.1, 0.1], [0.3, 0.1], [1.1, 0.2], [1.3, 0.4], [0.2, 1.5]])
    label, cent = cells_of(Y, 1.0)
    assert len(cent) == 3
    assert label[0] == label[1] and label[2] == label[3] and len({label[0], label[2], label[4]}) == 3
    np.testing.assert_allclose(cent[label[0]], [0.2, 0.1])
    np.testing.assert_allclose(cent[label[2]], [1.2, 0.3])
    np.testing.assert_allclose(cent[label[4]], [0.2, 1.5])
    assert point_spacing(np.array([[0, 0], [0, 0], [0.5, 0], [2, 0]])) == pytest.approx(0.5)
    # a track sampled every 1 cm, cut into 1 m tiles: the spacing of the tiles, not of the samples
    track = np.column_stack([np.arange(0, 10, 0.01), np.zeros(1000)])
    assert point_spacing(track) == pytest.approx(0.01)
    assert point_spacing(track, groups=np.floor(track[:, 0])) == pytest.approx(1.0)


@pytest.mark.slow
def test_it_locates_a_smooth_field_within_a_cell():
    X, Y, loc = _field()
    m = CellMLP(hidden=10, members=3, seed=0, n_jobs=1).fit(X, Y, groups=loc)
    assert m.cell_m == pytest.approx(0.8)  # 4 x the 0.2 m spacing
    assert len(m.centroids) == 9  # 2.2 m at 0.8 m: 3 x 3 cells
    assert m.W1.shape == (30, 4) and m.W2.shape == (9, 30)  # three members side by side
    err = np.hypot(*(m.predict(X) - Y).T)
    assert err.mean() < 0.3


@pytest.mark.slow
def test_out_of_fold_rows_never_shared_a_location_with_their_member():
    X, Y, loc = _field()
    m = CellMLP(hidden=6, members=4, seed=1, n_jobs=1).fit(X, Y, groups=loc)
    held = np.concatenate(m.folds_)
    assert sorted(held) == list(range(len(X)))  # every row held out exactly once
    for rows in m.folds_:
        others = np.setdiff1d(np.arange(len(X)), rows)
        assert not set(loc[rows]) & set(loc[others])  # a location's repeated scans stay on one side
    rows, res = validation_residuals(m, X, Y)
    assert len(rows) == len(X)
    np.testing.assert_allclose(res, m.out_of_fold_ - Y)
    # held-out locations are predicted worse than the merged network predicts its own training rows
    assert np.hypot(*res.T).mean() > np.hypot(*(m.predict(X) - Y).T).mean()


@pytest.mark.slow
def test_one_seed_gives_one_model_and_the_dict_round_trips():
    X, Y, loc = _field(n_side=8)
    a = CellMLP(hidden=5, members=2, seed=3, n_jobs=1).fit(X, Y, groups=loc)
    b = CellMLP(hidden=5, members=2, seed=3, n_jobs=2).fit(X, Y, groups=loc)
    np.testing.assert_array_equal(a.W1, b.W1)
    c = CellMLP.from_dict(a.to_dict())
    np.testing.assert_array_equal(c.predict(X), a.predict(X))


@pytest.mark.parametrize(
    ("Y", "groups", "message"),
    [
        (np.zeros((10, 2)), np.arange(10), "single location"),
        (np.array([[0.0, 0.0], [0.1, 0.0], [0.2, 0.0]] * 4), [0, 1, 2] * 4, "at least 5 training locations"),
    ],
)
def test_too_little_data_is_one_clear_error(Y, groups, message):
    X = np.random.default_rng(0).normal(size=(len(Y), 3))
    with pytest.raises(UserError, match=message):
        CellMLP(members=5, n_jobs=1).fit(X, Y, groups=np.asarray(groups))


def test_a_tampered_dict_is_refused():
    X, Y, loc = _field(n_side=6)
    d = CellMLP(hidden=3, members=2, n_jobs=1).fit(X, Y, groups=loc).to_dict()
    d["centroids"] = d["centroids"][:-1]
    with pytest.raises(UserError, match="do not match"):
        CellMLP.from_dict(d)


@pytest.mark.slow
def test_the_merged_network_shrinks_to_fit_the_boards_heap():
    from magfuse.fw import mlpq

    X, Y, loc = _field()
    big = CellMLP(hidden=10, members=3, seed=0, n_jobs=1, max_bytes=10**6).fit(X, Y, groups=loc)
    assert big.history["member_hidden"] == 10 and "bytes" in big.history["board_fit"]
    from magfuse.learn.budget import tracking_bytes

    need = mlpq.resident_bytes(4, 30, mlpq.HEAD_CELLS, len(big.centroids), 769, 4, 11, out_planes=1)
    need += tracking_bytes(big.centroids, big.cell_m)  # the model's grid filter counts with it
    small = CellMLP(hidden=10, members=3, min_hidden=4, seed=0, n_jobs=1, max_bytes=need - 200).fit(X, Y, loc)
    h = small.history["member_hidden"]
    assert 4 <= h < 10 and small.W1.shape == (3 * h, 4) and "shrunk from 3 x 10" in small.history["board_fit"]
    got = mlpq.resident_bytes(4, 3 * h, mlpq.HEAD_CELLS, len(small.centroids), 769, 4, 11, out_planes=1)
    assert got + tracking_bytes(small.centroids, small.cell_m) <= need - 200
    from magfuse.learn.cells import DoesNotFit

    with pytest.raises(DoesNotFit, match="fits 3000 bytes of board heap"):
        CellMLP(hidden=10, members=3, seed=0, n_jobs=1, max_bytes=3000).fit(X, Y, groups=loc)
