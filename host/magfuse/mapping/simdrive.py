"""Drives and test fixes from the world simulator: what a moving node samples along a simulated path.

    from magfuse.sim import World, load_scenario
    world = World(load_scenario("lab"), seed=0)
    path = drive_path(world.scenario, "lawnmower", spacing_m=0.5, speed_mps=0.5)
    drive = simulate_drive(world, path, seed=1)                  # a DriveSamples in the site frame
    case = densification_case("lab", world_seed=0, seed=0)       # for magfuse.mapping.evaluate

simulate_drive samples the world at the node's own rates while the robot drives the path
(magfuse.sim.trajectory, docs/simulator.md "Trajectories"): each anchor's beacons at the scenario's
beacon_rate_hz with a random phase, each one's RSSI drawn (noise, integer dBm, loss near sensitivity) where
the robot was when it arrived, and the HMC5883L at 15 Hz (trajectory.MAG_RATE_HZ), each reading of the
field where the robot was then, with the robot's iron, noise, gain and 12-bit counts. With calibrated the
readings carry the robot's true iron removed (m = A^-1 (B - b)), as from a node that was calibrated before
the drive; without, they are as read.

This is a composition module (docs/architecture.md, "Import direction"): the one module of
magfuse.mapping that imports the simulator, so the rest of the package knows nothing of it.
"""

from __future__ import annotations

import numpy as np

from magfuse.mapping.densify import floor_cells
from magfuse.mapping.drive import DriveSamples
from magfuse.mapping.evaluate import DensificationCase
from magfuse.mapping.walls import plan_boxes
from magfuse.sim import magnetic as mag
from magfuse.sim import trajectory as tj
from magfuse.sim.scenario import Scenario, load_scenario
from magfuse.sim.world import World

PATTERNS = ("lawnmower", "coverage", "random")
COVERAGE_STEP_M = 0.05  # coverage(): where along a lane the drivable stretches are looked for


def drive_path(
    scn: Scenario,
    pattern: str = "lawnmower",
    spacing_m: float = 1.0,
    speed_mps: float = 0.5,
    seed: int = 0,
    duration_s: float = 600.0,
    box: tuple | None = None,
) -> tj.Trajectory:
    """A lawnmower over the whole floor (lanes spacing_m apart), its every drivable stretch (coverage), or
    a seeded random walk of duration_s; box (x0, y0, x1, y1): the lawnmower or coverage of that part of the
    floor alone (a follow-up drive, magfuse.mapping.followup)."""
    if pattern == "lawnmower":
        return tj.lawnmower(scn, spacing_m, speed_mps, box=box)
    if pattern == "coverage":
        return coverage(scn, spacing_m, speed_mps, box=box)
    if pattern == "random":
        return tj.random_walk(scn, seed, duration_s, speed_mps)
    raise ValueError(f"a drive pattern is one of {PATTERNS}, not {pattern!r}")


def coverage(scn: Scenario, spacing_m: float = 0.2, speed_mps: float = 0.5, box: tuple | None = None):
    """Lanes along x at most spacing_m apart, spread evenly from the floor's (or box's) first drivable y to
    its last, each lane's every drivable stretch driven end to end, alternately left to right and back,
    the legs between stretches routed around what blocks them (trajectory.waypoints). Where
    trajectory.lawnmower drives a lane from its first drivable point to its last and goes round an
    obstacle by the shortest route (so the stretches between obstacles are left out), this covers them."""
    m = scn.survey.grid_margin_m + tj.SAFETY_M
    x0, y0, x1, y1 = box if box is not None else (0.0, 0.0, scn.width_m, scn.depth_m)
    lo, hi = max(m, y0 + m), min(scn.depth_m - m, y1 - m)
    lanes = np.linspace(lo, hi, int(np.ceil((hi - lo) / spacing_m - 1e-9)) + 1) if hi > lo else [lo]
    xs = np.arange(max(m, x0 + m), min(scn.width_m - m, x1 - m) + 1e-9, COVERAGE_STEP_M)
    pts = []
    for k, y in enumerate(lanes):
        ok = tj.drivable(scn, np.column_stack([xs, np.full(len(xs), y)]), tj.SAFETY_M)
        edges = np.flatnonzero(np.diff(np.r_[0, ok.astype(np.int8), 0]))  # each run's start, end + 1
        runs = [(xs[a], xs[b - 1]) for a, b in zip(edges[::2], edges[1::2], strict=True)]
        for a, b in runs if k % 2 == 0 else [(b, a) for a, b in runs[::-1]]:
            pts += [(a, y)] if a == b else [(a, y), (b, y)]
    return tj.waypoints(scn, pts, speed_mps, "coverage")


def simulate_drive(
    world: World, path: tj.Trajectory, seed: int = 0, calibrated: bool = True, survey_t0_s: float = 0.0
) -> DriveSamples:
    """Every sample a node takes while the robot drives path (see the module docstring)."""
    scn = world.scenario
    rng = np.random.default_rng([world.seed, seed, 90])
    period = 1.0 / scn.survey.beacon_rate_hz
    z = scn.robot.sensor_height_m
    cols = {k: [] for k in ("t", "xy", "h", "a", "dbm")}
    for a, anchor in enumerate(scn.anchors):
        tb = rng.uniform(0.0, period) + np.arange(0.0, path.duration_s, period)
        xy, h = path.pose_at(tb)
        b = world.radio.beacons(world.radio.mean_rssi(xy, h, survey_t0_s + tb, z)[:, a], 1, rng)[:, 0]
        heard = ~np.isnan(b)
        for key, v in zip(cols, (tb, xy, h, np.full(len(tb), anchor.id), b), strict=True):
            cols[key].append(v[heard])
    order = np.argsort(np.concatenate(cols["t"]), kind="stable")
    rssi = {k: np.concatenate(v)[order] for k, v in cols.items()}
    tm = rng.uniform(0.0, 1.0 / tj.MAG_RATE_HZ) + np.arange(0.0, path.duration_s, 1.0 / tj.MAG_RATE_HZ)
    mxy, mh = path.pose_at(tm)
    gain = scn.sensor.gain_code
    ut = mag.counts_to_ut(mag.hmc_counts(world.field_sensor(mxy, mh), gain, scn.sensor.noise_ut, rng), gain)
    if calibrated:
        r = scn.robot
        ut = (ut - np.array(r.hard_iron_ut)) @ np.linalg.inv(np.array(r.soft_iron)).T
    m = len(tm)
    return DriveSamples(
        anchor_ids=scn.anchor_ids,
        anchor_xyz=np.array([[a.x, a.y, a.z] for a in scn.anchors]),
        rssi_t_s=rssi["t"],
        rssi_xy=rssi["xy"],
        rssi_heading_deg=np.degrees(rssi["h"]),
        rssi_anchor=rssi["a"],
        rssi_dbm=rssi["dbm"],
        mag_t_s=tm,
        mag_xy=mxy,
        mag_heading_deg=np.degrees(mh),
        mag_ut=ut,
        mag_calibrated=np.full(m, calibrated),
        mag_world_frame=np.zeros(m, dtype=bool),
        gain_code=gain,
        frame="site",
        source=f"sim:{scn.name} world seed {world.seed}, {path.name} ({path.length_m():.0f} m, "
        f"{path.duration_s:.0f} s), sample seed {seed}",
    )


def scenario_drive(
    scn: Scenario,
    world_seed: int = 0,
    pattern: str = "lawnmower",
    spacing_m: float = 1.0,
    speed_mps: float = 0.5,
    seed: int = 0,
    duration_s: float = 600.0,
) -> DriveSamples:
    """drive_path then simulate_drive in the world of scn and world_seed."""
    path = drive_path(scn, pattern, spacing_m, speed_mps, seed, duration_s)
    return simulate_drive(World(scn, world_seed), path, seed)


def densification_case(
    scenario: str | Scenario = "lab",
    world_seed: int = 0,
    seed: int = 0,
    hole_frac: float = 0.3,
    where: str = "corner",
    spacing_m: float = 0.5,
    speed_mps: float = 0.5,
    cell_m: float = 0.3,
    n_test: int = 100,
) -> DensificationCase:
    """A drive of the whole floor whose samples inside one contiguous area (hole_frac of the floor's
    rectangle) are dropped, as if the robot never went there, and n_test stationary fixes at random
    reachable points inside that area, measured after the drive (10 samples each, a random heading,
    calibrated, in the world frame). where: "corner" (a block of the plan's aspect at x, y = 0) or
    "middle" (a strip across the floor's full depth, centred in x)."""
    scn = load_scenario(scenario) if isinstance(scenario, str) else scenario
    world = World(scn, world_seed)
    w, d = scn.width_m, scn.depth_m
    if where == "corner":
        k = np.sqrt(hole_frac)
        hole = (0.0, 0.0, w * k, d * k)
    elif where == "middle":
        hole = (w * (0.5 - hole_frac / 2), 0.0, w * (0.5 + hole_frac / 2), d)
    else:
        raise ValueError(f"the undriven area is 'corner' or 'middle', not {where!r}")

    def inside(xy):
        xy = np.atleast_2d(xy)
        return (xy[:, 0] >= hole[0]) & (xy[:, 0] < hole[2]) & (xy[:, 1] >= hole[1]) & (xy[:, 1] < hole[3])

    path = drive_path(scn, "lawnmower", spacing_m, speed_mps)
    full = simulate_drive(world, path, seed)
    drive = full.where(lambda xy: ~inside(xy))
    rng = np.random.default_rng([world_seed, seed, 95])
    pts = np.empty((0, 2))
    while len(pts) < n_test:
        c = rng.uniform((hole[0], hole[1]), (hole[2], hole[3]), (4 * n_test, 2))
        pts = np.vstack([pts, c[scn.reachable(c)]])
    pts = pts[:n_test]
    heading = rng.uniform(0.0, 2 * np.pi, n_test)
    t_after = path.duration_s + 60.0 + np.arange(n_test) * scn.survey.seconds_per_point
    fx = world.survey(pts, kind="test", heading=heading, t_s=t_after, rng=rng)
    cells = floor_cells(scn, cell_m)
    cell_centres = (cells + 0.5) * cell_m
    return DensificationCase(
        name=f"{scn.name}: {100 * hole_frac:.0f} % never driven ({where}), world seed {world_seed}, seed {seed}",
        drive=drive,
        cell_m=cell_m,
        floor_ij=cells,
        hole_ij=cells[inside(cell_centres)],
        test_xy=pts,
        test_rssi=fx.mean_rssi(),
        test_mag=mag.to_world(fx.mag_calibrated_ut(), heading),
        full_drive=full,
        obstacles=plan_boxes(scn),
    )


__all__ = ["PATTERNS", "coverage", "densification_case", "drive_path", "scenario_drive", "simulate_drive"]
