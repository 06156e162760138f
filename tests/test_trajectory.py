"""Simulated robot paths (magfuse.sim.trajectory): obstacles, the speed profile, odometry, moving fixes."""

import numpy as np
import pytest

from magfuse.sim import World, load_scenario
from magfuse.sim import trajectory as tj


@pytest.fixture(scope="module")
def lab():
    return load_scenario("lab")


def _dense(path: tj.Trajectory) -> np.ndarray:
    """The path every centimetre, keyframes and the straight lines between them."""
    out = [path.xy[:1]]
    for a, b in zip(path.xy[:-1], path.xy[1:], strict=True):
        n = max(2, int(np.ceil(np.hypot(*(b - a)) / 0.01)) + 1)
        out.append(a + np.linspace(0, 1, n)[1:, None] * (b - a))
    return np.vstack(out)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_walk_keeps_clear_of_obstacles_and_walls(lab, seed):
    path = tj.random_walk(lab, seed, duration_s=60.0, speed_mps=0.5)
    assert path.duration_s == pytest.approx(60.0, abs=tj.STEP_S)
    dense = _dense(path)
    assert tj.drivable(lab, dense).all()
    m = lab.survey.grid_margin_m
    assert dense.min() >= m - 1e-9 and dense[:, 0].max() <= lab.width_m - m + 1e-9
    for ob in lab.obstacles:
        if ob.blocks_grid and not ob.is_wall:
            assert not ob.contains(dense[:, 0], dense[:, 1], lab.survey.clearance_m - 1e-6).any(), ob.name
    # It goes somewhere: 0.5 m/s cruise with braking for the turns.
    assert 0.6 * 30.0 < path.length_m() <= 30.0 + 1e-6


def test_speed_profile_cruises_brakes_for_turns_and_stays_in_range(lab):
    # An L: 4 m east, then a right-angle turn north.
    path = tj.waypoints(lab, [(1.0, 1.5), (5.0, 1.5), (5.0, 2.2)], speed_mps=1.0)
    v = path.speed()[:-1]  # the last step ends where the path does
    assert v.min() >= tj.V_MIN - 1e-9 and v.max() <= 1.0 + 1e-9
    assert v.max() == pytest.approx(1.0)
    # At the corner the robot has slowed down: below the cruise speed, within the accel bound.
    at_corner = np.argmin(np.hypot(*(path.xy[1:] - (5.0, 1.5)).T))
    assert v[at_corner] < 0.7
    assert np.abs(np.diff(v)).max() <= 1.1 * tj.ACCEL * tj.STEP_S  # braking is capped at the step starts
    # The heading follows the direction of travel: east on the first leg, north at the end.
    assert path.heading[len(path.heading) // 4] == pytest.approx(0.0, abs=1e-6)
    assert path.heading[-1] == pytest.approx(np.pi / 2, abs=np.radians(1))
    with pytest.raises(ValueError, match="cruise speed"):
        tj.drive("too fast", [(0, 0), (1, 0)], speed_mps=1.5)


def test_waypoints_route_around_a_blocking_obstacle(lab):
    # Straight across the linear rail (x 2..9, y 2.4..3.2) is blocked: the route goes around it.
    a, b = (5.0, 1.8), (5.0, 3.8)
    assert not tj.drivable(lab, np.linspace(a, b, 50)).all()
    path = tj.waypoints(lab, [a, b])
    assert tj.drivable(lab, _dense(path)).all()
    assert path.length_m() > 4.0  # not the 2 m straight line
    with pytest.raises(ValueError, match="not drivable"):
        tj.waypoints(lab, [a, (5.0, 2.8)])


def test_lawnmower_sweeps_rows_both_ways(lab):
    path = tj.lawnmower(lab, spacing_m=2.0)
    assert tj.drivable(lab, _dense(path)).all()
    # Rows at y = 0.22, 2.22, 4.22, 6.22 (the margin and the planner's safety): each is visited, and the
    # sweep turns back at the ends.
    for y in (0.22, 2.22, 4.22, 6.22):
        assert np.any(np.abs(path.xy[:, 1] - y) < 1e-6)
    forward = np.cos(path.heading) > 0.9
    assert forward.any() and (np.cos(path.heading) < -0.9).any()


def test_odometry_scale_error_and_heading_drift(lab):
    path = tj.random_walk(lab, 4, duration_s=120.0, speed_mps=0.5)
    times = np.arange(0.0, path.duration_s, 0.5)
    exact = tj.Odometry(0.0, 0.0, 0.0, 0.0).increments(path, times)
    xy0, h0 = path.pose_at(times[:1])
    xy, h = tj.dead_reckon(exact, xy0[0], float(h0[0]))
    true_xy, true_h = path.pose_at(times)
    # Without errors, dead reckoning retraces the path (its chords between the times).
    assert np.hypot(*(xy - true_xy).T).max() < 1e-9
    assert np.abs(h - true_h).max() < 1e-9
    odo = tj.Odometry(scale_error=0.03, drift_deg_per_min=2.0, noise_frac=0.01, noise_deg=0.2)
    inc = odo.increments(path, times, seed=1)
    dist = np.hypot(inc[:, 0], inc[:, 1]).sum()
    assert dist / np.hypot(exact[:, 0], exact[:, 1]).sum() == pytest.approx(1.03, abs=0.005)
    # The heading's error per increment: the drift's 2 deg/min over 0.5 s plus white noise of 0.2 deg.
    err = np.degrees(inc[1:, 2] - exact[1:, 2])
    assert err.mean() == pytest.approx(2.0 / 120, abs=0.03)
    assert err.std() == pytest.approx(0.2, rel=0.15)
    # Without the noise, the drift alone: 2 deg/min, 4 degrees over the two minutes.
    quiet = tj.Odometry(0.03, 2.0, 0.0, 0.0).increments(path, times)
    drift = np.degrees(quiet[:, 2].sum() - exact[:, 2].sum())
    assert drift == pytest.approx(2.0 * (times[-1] - times[0]) / 60.0)
    # Different seeds, different noise; the same seed, the same increments.
    assert not np.allclose(inc, odo.increments(path, times, seed=2))
    assert np.array_equal(inc, odo.increments(path, times, seed=1))


def test_kidnapped_robot_jumps_the_distance_asked(lab):
    path = tj.random_walk(lab, 5, duration_s=60.0)
    k, jump = tj.kidnapped(lab, path, 30.0, 5.0, seed=1)
    assert k.duration_s == pytest.approx(path.duration_s, abs=2 * tj.STEP_S)
    assert np.hypot(*(k.xy[jump] - k.xy[jump - 1])) == pytest.approx(5.0, rel=0.06)
    assert tj.drivable(lab, k.xy).all()
    assert np.array_equal(k.xy[:jump], path.until(30.0).xy)


def test_fixes_sample_along_the_path(lab):
    world = World(lab, seed=0)
    # Standing still: the fixes average what the world gives at that point.
    still = tj.Trajectory(
        "still", np.array([0.0, 20.0]), np.array([[6.0, 1.6]] * 2), np.zeros(2), np.zeros(2)
    )
    f = tj.render_fixes(world, still, rate_hz=2.0, seed=1)
    assert len(f.t_s) == 38 and f.t_s[0] == pytest.approx(1.5)
    mean = world.mean_rssi(np.array([[6.0, 1.6]]), 0.0)[0]
    assert np.abs(np.nanmean(f.rssi, axis=0) - mean).max() < 1.5
    field = (world.field_sensor(np.array([[6.0, 1.6]]), 0.0)[0] - lab.robot.hard_iron_ut) @ np.linalg.inv(
        np.array(lab.robot.soft_iron)
    ).T
    assert np.abs(f.mag_calibrated_ut.mean(axis=0) - field).max() < 0.1
    # Driving at 1 m/s: a fix's field is the mean over the last 10 samples (0.67 s of path), not the field
    # where the robot is at the fix's time.
    path = tj.waypoints(lab, [(1.0, 1.5), (10.0, 1.5)], speed_mps=1.0)
    f = tj.render_fixes(world, path, rate_hz=2.0, seed=1)
    i = len(f.t_s) // 2
    at_fix = world.field_sensor(f.xy[i : i + 1], f.heading[i : i + 1])[0]
    tm_xy, tm_h = path.pose_at(f.t_s[i] - np.arange(10) / tj.MAG_RATE_HZ)
    along = world.field_sensor(tm_xy, tm_h).mean(axis=0)
    assert np.abs(f.mag_ut[i] - along).max() < np.abs(f.mag_ut[i] - at_fix).max()
    assert np.array_equal(f.xy, path.pose_at(f.t_s)[0])  # ground truth per fix: where it was at t
