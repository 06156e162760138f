"""A simulated fleet: N robots driving around the floor, each fix the FINGERPRINT its mobile node would send.

    fleet = Fleet(load_scenario("lab"), n=10, seed=0)
    xy = fleet.positions(t_s)            # (N, 2) where every robot is at time t_s
    fps = fleet.fingerprints(t_s)        # N FINGERPRINT dicts, as firmware/lib/sampling builds them

Robot i drives a random walk around the obstacles (magfuse.sim.trajectory.random_walk, seed [seed, i]: legs
to random drivable goals, routed round the obstacles, braking for turns) for duration_s, then stands at its
last point; it keeps the survey's heading all along (a holonomic robot, Trajectory.holding: the model is
trained at that heading). Its node measures where it is at t_s through the world (World.survey: beacons
per anchor, HMC5883L counts, the slow drift at t_s) and builds the message with the firmware's own
sampling.anchor_record and mag_record, calibrated with the robot's true iron as after `magfuse calibrate`.
The fixes are taken standing at t_s (a moving node's samples spread along its path: trajectory.render_fixes).
"""

from __future__ import annotations

import numpy as np

from magfuse.fw import sampling
from magfuse.sim import trajectory
from magfuse.sim.scenario import Scenario
from magfuse.sim.world import World


class Fleet:
    def __init__(
        self,
        scn: Scenario,
        n: int,
        seed: int = 0,
        speed_m_s: float = 0.4,
        samples: int = 10,
        duration_s: float = 60.0,
    ):
        if n < 1:
            raise ValueError("a fleet has at least one robot")
        self.scenario, self.n, self.samples = scn, n, int(samples)
        self.world = World(scn, seed)
        self.rng = np.random.default_rng([seed, 70])
        heading = scn.robot.heading_deg
        self.paths = [
            trajectory.random_walk(scn, seed * 1000 + i, duration_s, speed_m_s).holding(heading)
            for i in range(n)
        ]
        self.point_seq = np.zeros(n, dtype=np.int64)
        r = scn.robot
        m_inv = np.linalg.inv(np.array(r.soft_iron, dtype=float))
        self.cal = sampling.calibration([float(v) for v in m_inv.ravel()], [float(v) for v in r.hard_iron_ut])

    def positions(self, t_s: float) -> np.ndarray:
        """Where each robot is at t_s: (N, 2) metres."""
        return np.array([p.pose_at([t_s])[0][0] for p in self.paths])

    def fingerprints(self, t_s: float, which=None) -> list[dict]:
        """The FINGERPRINT of every robot (or of the indices `which`) measured at t_s; point_seq counts each
        robot's fixes from 0."""
        idx = np.arange(self.n) if which is None else np.asarray(which, dtype=int)
        xy = self.positions(t_s)[idx]
        s = self.world.survey(xy, t_s=np.full(len(idx), t_s), n=self.samples, rng=self.rng)
        ids = self.scenario.anchor_ids
        t_ms = int(round(1000 * self.samples / self.scenario.survey.beacon_rate_hz))
        out = []
        for k, i in enumerate(idx):
            anchors = [
                sampling.anchor_record(a, [int(v) for v in s.rssi[k, j] if not np.isnan(v)])
                for j, a in enumerate(ids)
            ]
            raw = [(int(c[0]), int(c[1]), int(c[2])) for c in s.mag_counts[k]]
            seq = int(self.point_seq[i])
            self.point_seq[i] = (seq + 1) & 0xFFFFFFFF
            fp = {"point_seq": seq, "t_ms": t_ms, "anchors": anchors}
            fp["mag"] = sampling.mag_record(raw, s.gain_code, self.cal)
            out.append(fp)
        return out
