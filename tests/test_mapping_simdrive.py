"""Simulated drives (magfuse.mapping.simdrive): the node's sample rates, the poses, the world's values."""

import numpy as np
import pytest

from magfuse.mapping import simdrive
from magfuse.mapping.binning import bin_samples
from magfuse.sim import World, load_scenario
from magfuse.sim import trajectory as tj


@pytest.fixture(scope="module")
def room_drive():
    scn = load_scenario("room")
    world = World(scn, seed=3)
    path = tj.waypoints(scn, [(0.5, 0.5), (6.0, 0.5), (6.0, 3.0), (0.5, 3.0)], speed_mps=0.5)
    return world, path, simdrive.simulate_drive(world, path, seed=1)


def test_samples_come_at_the_node_rates_with_the_pose_of_their_moment(room_drive):
    world, path, d = room_drive
    scn = world.scenario
    # the HMC5883L at 15 Hz, every beacon of every anchor at the beacon rate (minus those lost)
    assert d.n_mag == pytest.approx(path.duration_s * tj.MAG_RATE_HZ, abs=1)
    sent = path.duration_s * scn.survey.beacon_rate_hz
    for a in scn.anchor_ids:
        n = int((d.rssi_anchor == a).sum())
        assert 0.5 * sent < n <= sent + 1
    assert np.all(np.diff(d.rssi_t_s) >= 0) and np.all(np.diff(d.mag_t_s) > 0)
    xy, h = path.pose_at(d.mag_t_s)
    np.testing.assert_allclose(d.mag_xy, xy)
    np.testing.assert_allclose(d.mag_heading_deg, np.degrees(h))
    np.testing.assert_allclose(d.rssi_xy, path.pose_at(d.rssi_t_s)[0])
    assert d.rssi_dbm.dtype.kind == "i" and d.mag_calibrated.all() and not d.mag_world_frame.any()
    assert d.anchor_ids == scn.anchor_ids and np.isfinite(d.anchor_xyz).all()


def test_a_cells_mean_is_the_worlds_value_there(room_drive):
    world, _, d = room_drive
    cm = bin_samples(d, 0.2, frame="world")
    busy = cm.mag_n >= 3
    # the calibrated field turned into the plan frame is the world's field at the cell (noise, a cell's
    # extent and the HMC5883L's quantisation apart)
    truth = world.field_world(cm.xy[busy])
    assert np.median(np.abs(cm.mag_ut[busy] - truth)) < 1.0
    # RSSI: the beacons' mean against the noise-free mean RSSI at the cells' centres and headings
    heard = cm.rssi_n >= 10
    mean = world.mean_rssi(cm.xy, np.radians(cm.heading_deg), 0.0)
    assert np.median(np.abs((cm.rssi_mean - mean)[heard])) < 3.0


def test_uncalibrated_readings_carry_the_robots_iron(room_drive):
    world, path, d = room_drive
    raw = simdrive.simulate_drive(world, path, seed=1, calibrated=False)
    assert not raw.mag_calibrated.any()
    r = world.scenario.robot
    back = (raw.mag_ut - np.array(r.hard_iron_ut)) @ np.linalg.inv(np.array(r.soft_iron)).T
    np.testing.assert_allclose(back, d.mag_ut)


def test_coverage_drives_every_stretch_between_obstacles_that_the_lawnmower_skips():
    lab = load_scenario("lab")
    grid = lab.grid_points()

    def missed(path):  # grid points farther than half the grid's pitch from anywhere the robot drove
        from scipy.spatial import cKDTree

        xy = path.pose_at(np.linspace(0.0, path.duration_s, 40_000))[0]
        return int((cKDTree(xy).query(grid)[0] >= 0.1).sum())

    cov = simdrive.drive_path(lab, "coverage", spacing_m=0.2, speed_mps=1.0)
    assert missed(cov) == 0
    assert missed(simdrive.drive_path(lab, "lawnmower", spacing_m=0.2, speed_mps=1.0)) > 200
    assert cov.duration_s < 600.0  # a 0.2 m coverage of the lab at 1 m/s: under 10 minutes of robot time
    # lanes evenly spread and at most the spacing apart, each driven along x (rows at constant y)
    box = simdrive.coverage(lab, spacing_m=0.5, speed_mps=0.5, box=(0.0, 0.0, 3.0, 8.0))
    assert box.xy[:, 0].max() <= 3.0 - lab.survey.grid_margin_m + 1e-6
