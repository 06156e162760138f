"""The simulated robot driving a path in board time, and its wheel odometry (the world server's DRIVE, ODOM).

    d = Drive(path, start_ms=120_000, odometry=Odometry(0.02, 2.0), seed=3)
    x, y, heading = d.pose(t_ms)          # where the robot is at board time t_ms (held at the path's ends)
    dx, dy, dtheta = d.odometry(t_ms)      # what its encoders report since the previous call, plan frame

The world server (magfuse.sim.boardsim) puts the robot where the drive says at each beacon's arrival time
and each magnetometer read, so a moving node's windows hold samples from along the path. The odometry is
magfuse.sim.trajectory.Odometry's robot-frame increments, dead-reckoned with the odometry's own heading (it
starts true and drifts), so the displacement the robot reports carries the scale error and the drift, as
wheel encoders' do.

Line protocol (docs/simulator.md): `DRIVE scale_error drift_deg_per_min seed t x y heading_deg ...` (the
keyframes, seconds from the start, metres, degrees) answers `OK start_ms`, the board time the drive began;
`ODOM` answers `O dx dy dtheta t_ms`, the odometry since the previous ODOM (or the start) up to t_ms.
"""

from __future__ import annotations

import numpy as np

from magfuse.sim.trajectory import Odometry, Trajectory


class Drive:
    def __init__(self, path: Trajectory, start_ms: float, odometry: Odometry, seed: int = 0):
        self.path, self.start_ms, self.model, self.seed = path, float(start_ms), odometry, seed
        self.last_s = 0.0
        self.heading = float(path.heading[0])  # the odometry's own heading estimate
        self.calls = 0

    def pose(self, t_ms: float) -> tuple[float, float, float]:
        xy, h = self.path.pose_at((t_ms - self.start_ms) / 1000.0)
        return float(xy[0, 0]), float(xy[0, 1]), float(h[0])

    def measure(self, world, survey_t_s: float) -> None:
        """Render the world along the path's keyframes once (mean RSSI, the sensor's field): state()
        interpolates between them, so a driving robot costs the server no per-beacon physics."""
        p = self.path
        self.mean = world.mean_rssi(p.xy, p.heading, survey_t_s)
        self.field = world.field_sensor(p.xy, p.heading)

    def state(self, t_ms: float) -> tuple[np.ndarray, np.ndarray]:
        """(mean RSSI (A,), sensor field (3,)) at board time t_ms, linear between keyframes."""
        t = np.clip((t_ms - self.start_ms) / 1000.0, 0.0, self.path.duration_s)
        k = int(min(np.searchsorted(self.path.t_s, t, side="right"), len(self.path.t_s) - 1))
        k0 = max(k - 1, 0)
        span = self.path.t_s[k] - self.path.t_s[k0]
        u = 0.0 if span <= 0 else (t - self.path.t_s[k0]) / span
        return (1 - u) * self.mean[k0] + u * self.mean[k], (1 - u) * self.field[k0] + u * self.field[k]

    def odometry(self, t_ms: float) -> tuple[float, float, float]:
        """(dx, dy, dtheta) in the plan frame since the previous call, as the robot's odometry has it."""
        t = max(self.last_s, (t_ms - self.start_ms) / 1000.0)
        self.calls += 1
        inc = self.model.increments(self.path, [self.last_s, t], seed=self.seed * 100_003 + self.calls)[1]
        self.last_s = t
        c, s = np.cos(self.heading), np.sin(self.heading)
        dx, dy = c * inc[0] - s * inc[1], s * inc[0] + c * inc[1]
        self.heading += float(inc[2])
        return float(dx), float(dy), float(inc[2])

    @classmethod
    def parse(cls, args: list[str], start_ms: float) -> Drive:
        """A drive from DRIVE's arguments (see the module docstring); ValueError for a malformed one."""
        scale, drift, seed = float(args[0]), float(args[1]), int(args[2])
        vals = np.array([float(v) for v in args[3:]])
        if len(vals) < 8 or len(vals) % 4 or not np.isfinite(vals).all():
            raise ValueError("DRIVE takes at least two keyframes of t x y heading_deg")
        k = vals.reshape(-1, 4)
        if np.any(np.diff(k[:, 0]) <= 0) or k[0, 0] != 0:
            raise ValueError("DRIVE keyframes start at t = 0 and go forward in time")
        s = np.r_[0.0, np.cumsum(np.hypot(*np.diff(k[:, 1:3], axis=0).T))]
        path = Trajectory("drive", k[:, 0], k[:, 1:3], np.unwrap(np.radians(k[:, 3])), s)
        return cls(path, start_ms, Odometry(scale, drift), seed)
