"""A simulated fleet: N robots moving round simple loops, each fix the FINGERPRINT its mobile node would send.

    fleet = Fleet(load_scenario("lab"), n=10, seed=0)
    xy = fleet.positions(t_s)            # (N, 2) where every robot is at time t_s
    fps = fleet.fingerprints(t_s)        # N FINGERPRINT dicts, as firmware/lib/sampling builds them

Robot i drives a rectangle inset from the walls (a different inset per robot, so the loops nest), at
speed_m_s, starting a fraction i/N of the way round, keeping the survey's heading (the paper's setting; the
model is trained at that heading). Its node measures at its position at t_s through the world (World.survey:
beacons per anchor, HMC5883L counts, the slow drift at t_s) and builds the message with the firmware's own
sampling.anchor_record and mag_record, calibrated with the robot's true iron as after `magfuse calibrate`.
The loops are rectangles, not planned paths: where an obstacle stands across one the robot drives through it.
"""

from __future__ import annotations

import numpy as np

from magfuse.fw import sampling
from magfuse.sim.scenario import Scenario
from magfuse.sim.world import World


class Fleet:
    def __init__(self, scn: Scenario, n: int, seed: int = 0, speed_m_s: float = 0.4, samples: int = 10):
        if n < 1:
            raise ValueError("a fleet has at least one robot")
        self.scenario, self.n, self.speed, self.samples = scn, n, float(speed_m_s), int(samples)
        self.world = World(scn, seed)
        self.rng = np.random.default_rng([seed, 70])
        margin = scn.survey.grid_margin_m
        room = min(scn.width_m, scn.depth_m) / 2 - margin
        self.insets = margin + room * (0.15 + 0.7 * (np.arange(n) % 4) / 4)
        self.phase = np.arange(n) / n
        self.point_seq = np.zeros(n, dtype=np.int64)
        r = scn.robot
        m_inv = np.linalg.inv(np.array(r.soft_iron, dtype=float))
        self.cal = sampling.calibration([float(v) for v in m_inv.ravel()], [float(v) for v in r.hard_iron_ut])

    def positions(self, t_s: float) -> np.ndarray:
        """Where each robot is at t_s: (N, 2) metres."""
        scn = self.scenario
        out = np.empty((self.n, 2))
        for i, inset in enumerate(self.insets):
            w, d = scn.width_m - 2 * inset, scn.depth_m - 2 * inset
            perimeter = 2 * (w + d)
            s = (self.phase[i] * perimeter + self.speed * t_s) % perimeter
            if s < w:
                out[i] = (inset + s, inset)
            elif s < w + d:
                out[i] = (inset + w, inset + s - w)
            elif s < 2 * w + d:
                out[i] = (inset + w - (s - w - d), inset + d)
            else:
                out[i] = (inset, inset + d - (s - 2 * w - d))
        return out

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
