"""The multi-wall model (magfuse.mapping.walls): fitted to a map of its own law, it gives the law back."""

import numpy as np

from magfuse.mapping.binning import CellMap
from magfuse.mapping.walls import crossings, fit_walls

BOXES = ((2.0, 1.0, 3.0, 5.0), (6.0, 3.0, 6.5, 7.0))  # two obstacles on a 10 x 8 m floor
ANCHORS = np.array([[0.1, 0.1, 0.05], [9.9, 0.1, 0.05], [9.9, 7.9, 0.05], [0.1, 7.9, 0.05]])
P0, N, LOSS = np.array([-40.0, -42.0, -38.0, -41.0]), np.array([2.0, 2.4, 1.8, 2.2]), np.array([9.0, 14.0])


def _map(noise_db: float, seed: int = 0) -> CellMap:
    """A map of 0.25 m cells whose RSSI is the multi-wall law plus seeded white noise."""
    ij = np.stack(np.meshgrid(np.arange(40), np.arange(32), indexing="ij"), -1).reshape(-1, 2)
    xy = (ij + 0.5) * 0.25
    rng = np.random.default_rng(seed)
    rssi = np.column_stack(
        [
            P0[a]
            - 10 * N[a] * np.log10(np.maximum(np.hypot(*(xy - ANCHORS[a, :2]).T), 0.1))
            - crossings(xy, ANCHORS[a], BOXES).astype(float) @ LOSS
            for a in range(4)
        ]
    ) + rng.normal(0.0, noise_db, (len(xy), 4))
    c, a = len(xy), 4
    return CellMap(
        0.25, "bin", None, "world", (1, 2, 3, 4), ANCHORS, ij, rssi, np.full((c, a), 5),
        np.full((c, a), 3.0), np.zeros((c, 3)), np.full(c, 5), np.zeros((c, 3)), np.zeros(c, bool), True,
        np.zeros(c), np.zeros(c, np.int64),
    )  # fmt: skip


def test_crossings_see_the_boxes_between_a_point_and_the_transmitter():
    xy = np.array([[1.0, 3.0], [4.0, 3.0], [4.0, 0.5]])
    hit = crossings(xy, np.array([5.0, 3.0, 0.0]), BOXES)
    assert hit[:, 0].tolist() == [True, False, False] and not hit[:, 1].any()
    # a transmitter standing inside a box does not send through it
    assert not crossings(xy, np.array([2.5, 3.0, 0.0]), BOXES)[:, 0].any()


def test_fit_gives_back_the_law_and_locate_finds_a_moved_anchor():
    model = fit_walls(_map(noise_db=2.0), BOXES, node_z=0.05)
    np.testing.assert_allclose(model.loss_db, LOSS, atol=0.5)
    np.testing.assert_allclose(model.n, N, atol=0.1)
    assert abs(model.rms_db - 2.0) < 0.2
    # anchor 1 moved to (4.5, 6.0): its RSSI over a part of the floor (x 0-3 m) alone locates it
    pos = np.array([4.5, 6.0, 0.05])
    xy = np.stack(np.meshgrid(np.arange(0.2, 3.0, 0.25), np.arange(0.2, 7.8, 0.25)), -1).reshape(-1, 2)
    rssi = model.predict(xy, 0, pos, p0=-45.0) + np.random.default_rng(1).normal(0.0, 2.0, len(xy))
    found, p0 = model.locate(xy, rssi, 0, 0.05, (0.0, 0.0, 10.0, 8.0))
    assert np.hypot(*(found[:2] - pos[:2])) < 0.5 and abs(p0 + 45.0) < 1.5


def test_crossings_agree_with_the_simulators_walls_on_random_paths():
    from magfuse.sim.radio import segment_crosses_box

    rng = np.random.default_rng(5)
    xy = rng.uniform(0.0, 10.0, (2000, 2))
    pos = np.array([4.0, 2.5, 0.0])
    for box in BOXES + ((4.0, 0.0, 4.0, 8.0),):  # a thin wall along y through the transmitter's x too
        want = segment_crosses_box(xy[:, 0], xy[:, 1], pos[0], pos[1], *box)
        got = crossings(xy, pos, (box,))[:, 0]
        inside = box[0] <= pos[0] <= box[2] and box[1] <= pos[1] <= box[3]
        assert (got == (want & (not inside))).all()
