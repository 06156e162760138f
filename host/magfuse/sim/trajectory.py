"""Continuous robot paths through a scenario, the robot's odometry along them, and the fixes a node takes.

    >>> from magfuse.sim import World, load_scenario
    >>> from magfuse.sim import trajectory as tj
    >>> scn = load_scenario("lab")
    >>> path = tj.random_walk(scn, seed=3, duration_s=60.0, speed_mps=0.5)   # around the obstacles
    >>> path.pose_at([0.0, 10.0])                     # (xy (2, 2) m, heading (2,) rad) at those times
    >>> odo = tj.Odometry(scale_error=0.02, drift_deg_per_min=2.0).increments(path, times, seed=1)
    >>> fixes = tj.render_fixes(World(scn, 0), path, rate_hz=2.0, seed=5)    # per-fix RSSI and field

A path is a list of keyframes (time, x, y, heading) a fixed step apart, driven along straight legs between
waypoints, at a speed that brakes for each turn (a bounded deceleration, the corner speed falling with the
turn angle, never below 0.2 m/s) and accelerates again; the heading follows the direction of travel at a
bounded turn rate. Legs between waypoints go around obstacles: the shortest path on a 10 cm lattice of
drivable points (scipy's Dijkstra), shortened wherever a straight line stays drivable. Drivable is
clear of every blocking obstacle by clearance_m (as Scenario.reachable) and the survey's grid margin from
the walls, so a path never leaves the surveyed floor. Generators: `waypoints`, `lawnmower`, `random_walk`.

`render_fixes` is what a moving node measures (docs/simulator.md, "Trajectories"): the anchors' beacons
arrive at `beacon_rate_hz` with a random phase, each one's RSSI drawn where the robot was when it arrived;
the HMC5883L samples at 15 Hz, each sample where the robot was then; a fix at time t averages the last
`samples` beacons of each anchor no older than `anchor_timeout_s` and the last `samples` field samples, as
firmware/positioning.py does. So a window's samples are spread along the path, not taken at one point.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from magfuse.sim import magnetic as mag
from magfuse.sim.radio import segment_crosses_box
from magfuse.sim.scenario import Scenario

STEP_S = 0.05  # keyframe spacing
V_MIN, V_MAX = 0.2, 1.0  # the speed profile's range, m/s
ACCEL = 0.5  # m/s^2, braking and accelerating
TURN_RATE = np.radians(120.0)  # rad/s, the heading's bound rate
LATTICE_M = 0.1
SAFETY_M = 0.02  # routes keep this much more than the clearance: the chords between keyframes cut corners
MAG_RATE_HZ = 15.0  # the HMC5883L's default output rate (firmware/lib/hmc5883l.py RATE_15HZ)


@dataclass(frozen=True)
class Trajectory:
    """A driven path: keyframes STEP_S apart; pose_at() interpolates between them."""

    name: str
    t_s: np.ndarray  # (K,) from 0
    xy: np.ndarray  # (K, 2) m
    heading: np.ndarray  # (K,) rad, unwrapped (continuous)
    s_m: np.ndarray  # (K,) arc length driven, m

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1])

    def pose_at(self, t) -> tuple[np.ndarray, np.ndarray]:
        """(xy (N, 2), heading (N,)) at times t (s), linear between keyframes, held at the ends."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        x = np.interp(t, self.t_s, self.xy[:, 0])
        y = np.interp(t, self.t_s, self.xy[:, 1])
        return np.column_stack([x, y]), np.interp(t, self.t_s, self.heading)

    def speed(self) -> np.ndarray:
        """(K-1,) m/s along the path between keyframes."""
        return np.diff(self.s_m) / np.diff(self.t_s)

    def length_m(self) -> float:
        return float(self.s_m[-1] - self.s_m[0])

    def shifted(self, t0_s: float, dxy=(0.0, 0.0)) -> Trajectory:
        """The same path from t0_s on (time restarting at 0), moved by dxy: a kidnapped robot's second leg."""
        k = self.t_s >= t0_s
        return Trajectory(
            self.name, self.t_s[k] - t0_s, self.xy[k] + np.asarray(dxy), self.heading[k], self.s_m[k]
        )

    def holding(self, heading_deg: float) -> Trajectory:
        """The same path driven at a constant heading (a holonomic robot, as the survey keeps its heading)."""
        return Trajectory(
            self.name, self.t_s, self.xy, np.full(len(self.t_s), np.radians(heading_deg)), self.s_m
        )

    def until(self, t1_s: float) -> Trajectory:
        """The path's first t1_s seconds."""
        k = self.t_s <= t1_s + 1e-9
        return Trajectory(self.name, self.t_s[k], self.xy[k], self.heading[k], self.s_m[k])


# ------------------------------------------------------------------------------------------ the floor


def drivable(scn: Scenario, xy, extra_m: float = 0.0) -> np.ndarray:
    """Where the robot may drive: the survey's grid margin from the plan's edges, clearance_m from every
    blocking obstacle (as Scenario.reachable) and from any wall segment; extra_m more of each (the planner
    keeps SAFETY_M more)."""
    xy = np.atleast_2d(np.asarray(xy, dtype=float))
    m = scn.survey.grid_margin_m + extra_m
    c = scn.survey.clearance_m + extra_m
    x, y = xy[:, 0], xy[:, 1]
    ok = (x >= m - 1e-9) & (x <= scn.width_m - m + 1e-9) & (y >= m - 1e-9) & (y <= scn.depth_m - m + 1e-9)
    for ob in scn.obstacles:
        if ob.is_wall:
            ok &= _segment_distance(xy, (ob.x0, ob.y0), (ob.x1, ob.y1)) > c
        elif ob.blocks_grid:
            ok &= ~ob.contains(x, y, c)
    return ok


def _segment_distance(p: np.ndarray, a, b) -> np.ndarray:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    ab = b - a
    u = np.clip(((p - a) @ ab) / float(ab @ ab), 0.0, 1.0)
    return np.hypot(*(p - (a + u[:, None] * ab)).T)


class _Lattice:
    """The drivable points of a LATTICE_M lattice and the graph of their 8-neighbour moves."""

    def __init__(self, scn: Scenario):
        from scipy.sparse import coo_matrix

        self.scn = scn
        xs = np.arange(0.0, scn.width_m + 1e-9, LATTICE_M)
        ys = np.arange(0.0, scn.depth_m + 1e-9, LATTICE_M)
        xx, yy = np.meshgrid(xs, ys, indexing="ij")
        pts = np.column_stack([xx.ravel(), yy.ravel()])
        ok = drivable(scn, pts, SAFETY_M)
        self.pts = pts[ok]
        if not len(self.pts):
            raise ValueError(f"{scn.name} has no drivable floor")
        index = np.full(len(pts), -1)
        index[ok] = np.arange(ok.sum())
        index = index.reshape(xx.shape)
        rows, cols, w = [], [], []
        ni, nj = index.shape
        for di, dj in ((1, 0), (0, 1), (1, 1), (1, -1)):
            j0, j1 = max(0, -dj), nj - max(0, dj)
            a = index[: ni - di, j0:j1]
            b = index[di:, j0 + dj : j1 + dj]
            both = (a >= 0) & (b >= 0)
            # a move whose midpoint is not drivable would cut an obstacle's corner
            mid = 0.5 * (self.pts[np.maximum(a, 0)] + self.pts[np.maximum(b, 0)])
            both &= drivable(scn, mid.reshape(-1, 2), SAFETY_M).reshape(a.shape)
            rows.append(a[both])
            cols.append(b[both])
            w.append(np.full(both.sum(), LATTICE_M * np.hypot(di, dj)))
        r, c, ww = np.concatenate(rows), np.concatenate(cols), np.concatenate(w)
        n = len(self.pts)
        self.graph = coo_matrix((np.r_[ww, ww], (np.r_[r, c], np.r_[c, r])), shape=(n, n)).tocsr()

    def nearest(self, p) -> int:
        return int(np.argmin(np.hypot(*(self.pts - np.asarray(p, dtype=float)).T)))

    def route(self, a, b) -> np.ndarray:
        """Drivable polyline from a to b (both drivable): the lattice's shortest path, straightened."""
        from scipy.sparse.csgraph import dijkstra

        i, j = self.nearest(a), self.nearest(b)
        _, pred = dijkstra(self.graph, indices=i, return_predecessors=True)
        if j != i and pred[j] < 0:
            raise ValueError(f"no drivable path from {tuple(a)} to {tuple(b)}")
        chain = [j]
        while chain[-1] != i:
            chain.append(int(pred[chain[-1]]))
        pts = np.vstack([a, self.pts[chain[::-1]][1:-1], b]) if len(chain) > 2 else np.vstack([a, b])
        return self._straighten(pts)

    def _straighten(self, pts: np.ndarray) -> np.ndarray:
        out, k = [pts[0]], 0
        while k < len(pts) - 1:
            far = k + 1
            for m in range(len(pts) - 1, k + 1, -1):
                if self.clear(pts[k], pts[m]):
                    far = m
                    break
            out.append(pts[far])
            k = far
        return np.array(out)

    def clear(self, a, b) -> bool:
        """Is the straight segment a-b drivable: exactly against the (grown) boxes, sampled for walls."""
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        c = self.scn.survey.clearance_m + SAFETY_M
        for ob in self.scn.obstacles:
            if ob.blocks_grid and not ob.is_wall:
                box = (ob.x0 - c, ob.y0 - c, ob.x1 + c, ob.y1 + c)
                if segment_crosses_box(a[0], a[1], b[0], b[1], *box):
                    return False
        n = max(2, int(np.ceil(np.hypot(*(b - a)) / 0.01)) + 1)
        u = np.linspace(0.0, 1.0, n)[:, None]
        return bool(drivable(self.scn, a + u * (b - a), SAFETY_M).all())


# ------------------------------------------------------------------------------------------ driving


def drive(name: str, polyline, speed_mps: float = 0.5, heading0: float | None = None) -> Trajectory:
    """Drive a polyline at cruise speed_mps (V_MIN..V_MAX), braking for turns, as keyframes STEP_S apart."""
    if not V_MIN <= speed_mps <= V_MAX:
        raise ValueError(f"cruise speed must be within {V_MIN}..{V_MAX} m/s, not {speed_mps}")
    p = np.asarray(polyline, dtype=float)
    keep = np.r_[True, np.hypot(*np.diff(p, axis=0).T) > 1e-9]
    p = p[keep]
    seg = np.diff(p, axis=0)
    seg_len = np.hypot(*seg.T)
    s_corner = np.cumsum(seg_len)  # arc length at the end of each leg
    total = float(s_corner[-1])
    # Corner speed: cruise for a straight continuation, V_MIN for a reversal; 0 at the end of the path.
    d = np.arctan2(seg[:, 1], seg[:, 0])
    turn = np.abs(np.angle(np.exp(1j * np.diff(d))))
    v_corner = np.r_[np.maximum(V_MIN, speed_mps * (1.0 - turn / np.pi)), V_MIN]
    s_grid = np.arange(0.0, total + 1e-9, 0.01)
    # The speed cap at each arc length: reachable from every corner ahead with the braking bound.
    cap = np.full(len(s_grid), speed_mps)
    for sc, vc in zip(s_corner, v_corner, strict=True):
        ahead = s_grid <= sc
        cap[ahead] = np.minimum(cap[ahead], np.sqrt(vc**2 + 2 * ACCEL * (sc - s_grid[ahead])))
    t, s, v = [0.0], [0.0], V_MIN
    while s[-1] < total - 1e-6:
        v_cap = float(np.interp(s[-1], s_grid, cap))
        v = max(V_MIN, min(v + ACCEL * STEP_S, v_cap))
        s.append(min(total, s[-1] + v * STEP_S))
        t.append(t[-1] + STEP_S)
    s_arr = np.array(s)
    s_knots = np.r_[0.0, s_corner]
    xy = np.column_stack([np.interp(s_arr, s_knots, p[:, 0]), np.interp(s_arr, s_knots, p[:, 1])])
    direction = np.unwrap(d[np.minimum(np.searchsorted(s_corner, s_arr, side="right"), len(d) - 1)])
    heading = np.empty(len(s_arr))
    heading[0] = direction[0] if heading0 is None else heading0
    for k in range(1, len(s_arr)):
        want = heading[k - 1] + np.angle(np.exp(1j * (direction[k] - heading[k - 1])))
        step = np.clip(want - heading[k - 1], -TURN_RATE * STEP_S, TURN_RATE * STEP_S)
        heading[k] = heading[k - 1] + step
    return Trajectory(name, np.array(t), xy, heading, s_arr)


def waypoints(scn: Scenario, points, speed_mps: float = 0.5, name: str = "waypoints") -> Trajectory:
    """Drive through the given waypoints in order, each leg routed around obstacles."""
    pts = np.atleast_2d(np.asarray(points, dtype=float))
    bad = ~drivable(scn, pts)
    if bad.any():
        raise ValueError(f"waypoint {tuple(pts[np.argmax(bad)])} is not drivable in {scn.name}")
    lat = _Lattice(scn)
    legs = [lat.route(a, b) for a, b in zip(pts[:-1], pts[1:], strict=True)]
    poly = np.vstack([legs[0]] + [leg[1:] for leg in legs[1:]])
    return drive(name, poly, speed_mps)


def lawnmower(
    scn: Scenario, spacing_m: float = 1.0, speed_mps: float = 0.5, box: tuple | None = None
) -> Trajectory:
    """Rows along x, spacing_m apart, alternately left to right and back; each row's drivable stretches
    joined around what blocks it. box (x0, y0, x1, y1): cover only that part of the floor."""
    m = scn.survey.grid_margin_m + SAFETY_M
    x0, y0, x1, y1 = box if box is not None else (0.0, 0.0, scn.width_m, scn.depth_m)
    pts = []
    for k, y in enumerate(np.arange(max(m, y0 + m), min(scn.depth_m - m, y1 - m) + 1e-9, spacing_m)):
        xs = np.arange(max(m, x0 + m), min(scn.width_m - m, x1 - m) + 1e-9, LATTICE_M)
        ok = drivable(scn, np.column_stack([xs, np.full(len(xs), y)]), SAFETY_M)
        if not ok.any():
            continue
        row = [xs[ok][0], xs[ok][-1]]
        pts += [(x, y) for x in (row if k % 2 == 0 else row[::-1])]
    if len(pts) < 2:
        raise ValueError(
            f"no drivable lane {spacing_m:g} m apart lies in x {x0:g}-{x1:g} m, y {y0:g}-{y1:g} m"
        )
    return waypoints(scn, pts, speed_mps, "lawnmower")


def random_walk(
    scn: Scenario,
    seed: int,
    duration_s: float = 60.0,
    speed_mps: float = 0.5,
    min_leg_m: float = 2.0,
    start=None,
) -> Trajectory:
    """Drive to random drivable goals (at least min_leg_m away) around the obstacles until duration_s, from
    start (a drivable point) or a random one."""
    rng = np.random.default_rng([seed, 60])
    lat = _Lattice(scn)
    here = lat.pts[rng.integers(len(lat.pts))] if start is None else np.asarray(start, dtype=float)
    poly = [here]
    length = 0.0
    while length < duration_s * speed_mps * 1.3 + 2.0:
        goal = lat.pts[rng.integers(len(lat.pts))]
        if np.hypot(*(goal - here)) < min_leg_m:
            continue
        leg = lat.route(here, goal)
        poly += list(leg[1:])
        length += float(np.hypot(*np.diff(leg, axis=0).T).sum())
        here = goal
    return drive(f"random walk {seed}", np.array(poly), speed_mps).until(duration_s)


def kidnapped(scn: Scenario, path: Trajectory, at_s: float, distance_m: float = 5.0, seed: int = 0):
    """path until at_s, then the robot lifted and put down distance_m (+-5 %) away at a drivable point and
    driven on (a random walk) for the rest of path's duration: (the trajectory, the index of its first
    keyframe after the jump). Its odometry sees nothing of the lift."""
    rng = np.random.default_rng([seed, 65])
    first = path.until(at_s)
    here = first.xy[-1]
    lat = _Lattice(scn)
    d = np.hypot(*(lat.pts - here).T)
    near = np.flatnonzero(np.abs(d - distance_m) <= 0.05 * distance_m)
    if not len(near):
        raise ValueError(f"no drivable point {distance_m} m from {tuple(here)} in {scn.name}")
    there = lat.pts[near[rng.integers(len(near))]]
    rest = random_walk(scn, seed, path.duration_s - at_s - STEP_S, float(path.speed().max()), start=there)
    t = np.r_[first.t_s, first.t_s[-1] + STEP_S + rest.t_s]
    traj = Trajectory(
        f"{path.name}, kidnapped at {at_s:g} s",
        t,
        np.vstack([first.xy, rest.xy]),
        np.r_[first.heading, rest.heading],
        np.r_[first.s_m, first.s_m[-1] + rest.s_m],
    )
    return traj, len(first.t_s)


# ------------------------------------------------------------------------------------------ odometry


@dataclass(frozen=True)
class Odometry:
    """Wheel-encoder odometry: each increment's distance scaled by (1 + scale_error), its heading change
    off by drift_deg_per_min times the interval (a gyro bias), plus white noise (noise_frac of the distance
    along and across, noise_deg per increment)."""

    scale_error: float = 0.02
    drift_deg_per_min: float = 2.0
    noise_frac: float = 0.01
    noise_deg: float = 0.2

    def increments(self, path: Trajectory, times, seed: int = 0) -> np.ndarray:
        """(N, 3): what the robot reports between consecutive times (the first row since times[0] is
        zero): dx forward, dy left (m, in the robot's frame at the start of the interval), dtheta (rad)."""
        rng = np.random.default_rng([seed, 70])
        xy, h = path.pose_at(times)
        d = np.diff(xy, axis=0)
        c, s = np.cos(h[:-1]), np.sin(h[:-1])
        fwd, left = c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]
        dist = np.hypot(fwd, left)
        k = 1.0 + self.scale_error
        fwd = k * fwd + rng.normal(0.0, 1.0, len(fwd)) * self.noise_frac * dist
        left = k * left + rng.normal(0.0, 1.0, len(left)) * self.noise_frac * dist
        dt = np.diff(np.asarray(times, dtype=float))
        dth = np.diff(h) + np.radians(
            self.drift_deg_per_min / 60.0 * dt + rng.normal(0, self.noise_deg, len(dt))
        )
        return np.vstack([np.zeros((1, 3)), np.column_stack([fwd, left, dth])])

    def steps(self, path: Trajectory, times, xy0, heading0: float, seed: int = 0) -> np.ndarray:
        """(N, 2): the robot's odometry at each of times as SET_ODOMETRY carries it, its plan-frame
        displacement since the previous time (the first row zero): the increments dead-reckoned from the
        pose (xy0, heading0)."""
        dr, _ = dead_reckon(self.increments(path, times, seed=seed), xy0, heading0)
        return np.vstack([[0.0, 0.0], np.diff(dr, axis=0)])


def dead_reckon(inc: np.ndarray, xy0, heading0: float) -> tuple[np.ndarray, np.ndarray]:
    """Integrate robot-frame increments (Odometry.increments) from a start pose: (xy (N, 2), heading (N,))."""
    xy = [np.asarray(xy0, dtype=float)]
    h = [float(heading0)]
    for fwd, left, dth in inc[1:]:
        c, s = np.cos(h[-1]), np.sin(h[-1])
        xy.append(xy[-1] + (c * fwd - s * left, s * fwd + c * left))
        h.append(h[-1] + dth)
    return np.array(xy), np.array(h)


# ------------------------------------------------------------------------------------- what the node sees


@dataclass
class Fixes:
    """What a moving node averaged for each fix, and where the robot truly was at the fix's time."""

    t_s: np.ndarray  # (N,) fix times on the path's clock
    xy: np.ndarray  # (N, 2) ground truth at t_s
    heading: np.ndarray  # (N,) rad, ground truth
    rssi: np.ndarray  # (N, A) dBm, mean of the window's beacons, NaN where none
    mag_ut: np.ndarray  # (N, 3) body frame, uT, as the HMC5883L reads it (robot iron included)
    mag_calibrated_ut: np.ndarray  # (N, 3) the same with the robot's true iron removed


def render_fixes(
    world,
    path: Trajectory,
    rate_hz: float = 2.0,
    seed: int = 0,
    samples: int | None = None,
    anchor_timeout_s: float = 1.5,
    survey_t0_s: float = 0.0,
) -> Fixes:
    """The fixes a node positioning at rate_hz takes while the robot drives path (see the module docstring).

    survey_t0_s places the drive on the survey's clock (the radio's slow drift); the first fix comes when
    the windows have filled (one anchor timeout in)."""
    scn = world.scenario
    n = samples or scn.survey.samples_per_point
    rng = np.random.default_rng([world.seed, seed, 80])
    period = 1.0 / scn.survey.beacon_rate_hz
    fix_t = np.arange(anchor_timeout_s, path.duration_s + 1e-9, 1.0 / rate_hz)
    z = scn.robot.sensor_height_m
    rssi = np.full((len(fix_t), len(scn.anchors)), np.nan)
    for a in range(len(scn.anchors)):
        tb = rng.uniform(0.0, period) + np.arange(0.0, path.duration_s, period)
        xy, h = path.pose_at(tb)
        mean = world.radio.mean_rssi(xy, h, survey_t0_s + tb, z)[:, a]
        b = world.radio.beacons(mean, 1, rng)[:, 0]
        heard = ~np.isnan(b)
        tb, b = tb[heard], b[heard]
        for i, t in enumerate(fix_t):
            k = np.searchsorted(tb, t, side="right")
            win = b[max(0, k - n) : k][tb[max(0, k - n) : k] > t - anchor_timeout_s]
            if len(win):
                rssi[i, a] = win.mean()
    tm = rng.uniform(0.0, 1.0 / MAG_RATE_HZ) + np.arange(0.0, path.duration_s, 1.0 / MAG_RATE_HZ)
    xy, h = path.pose_at(tm)
    field = world.field_sensor(xy, h)
    counts = mag.hmc_counts(field, scn.sensor.gain_code, scn.sensor.noise_ut, rng)
    ut = mag.counts_to_ut(counts, scn.sensor.gain_code)
    idx = np.searchsorted(tm, fix_t, side="right")
    mag_ut = np.array([np.nanmean(ut[max(0, k - n) : k], axis=0) for k in idx])
    r = scn.robot
    calibrated = (mag_ut - np.array(r.hard_iron_ut)) @ np.linalg.inv(np.array(r.soft_iron)).T
    gxy, gh = path.pose_at(fix_t)
    return Fixes(fix_t, gxy, gh, rssi, mag_ut, calibrated)
