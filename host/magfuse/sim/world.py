"""The simulated world: one scenario, one seed, everything a survey can measure.

    >>> from magfuse.sim import World, load_scenario
    >>> w = World(load_scenario("lab"), seed=0)
    >>> s = w.paper_survey()                     # grid + random test points, 10 samples each
    >>> s.mean_rssi().shape, s.mag_ut().shape     # (1428, 5) and (1428, 3)

Same scenario and seed, same world and same survey. Survey time advances with seconds_per_point, so the
slow radio drift separates the grid survey from the test points measured after it, as over the paper's day.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from magfuse.sim import magnetic as mag
from magfuse.sim.magnetic import MagneticModel
from magfuse.sim.radio import RadioModel
from magfuse.sim.scenario import Scenario

MAX_BEACONS_FACTOR = 3  # the node listens for up to 3x the samples it needs before calling an anchor missing


@dataclass
class SurveyData:
    """A rendered survey: raw samples per point, as the mobile node would take them."""

    scenario: Scenario
    xy: np.ndarray  # (N, 2) true positions, m
    heading: np.ndarray  # (N,) rad
    t_s: np.ndarray  # (N,) seconds since the survey began
    kind: np.ndarray  # (N,) "grid" or "test"
    rssi: np.ndarray  # (N, A, n) integer dBm, NaN where fewer than n beacons were heard
    mag_counts: np.ndarray  # (N, n, 3) HMC5883L counts, -4096 on overflow
    gain_code: int

    @property
    def anchor_ids(self) -> tuple[int, ...]:
        return self.scenario.anchor_ids

    def mean_rssi(self) -> np.ndarray:
        """Average of the samples heard per anchor, (N, A); NaN for an anchor not heard at all."""
        heard = ~np.isnan(self.rssi)
        total = np.where(heard, self.rssi, 0.0).sum(axis=2)
        count = heard.sum(axis=2)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(count > 0, total / count, np.nan)

    def mag_ut(self) -> np.ndarray:
        """Mean of the valid magnetometer samples in the sensor frame, uT, (N, 3); NaN if none valid."""
        ut = mag.counts_to_ut(self.mag_counts, self.gain_code)
        valid = ~np.isnan(ut)
        count = valid.sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(count > 0, np.where(valid, ut, 0.0).sum(axis=1) / count, np.nan)

    def mag_calibrated_ut(self) -> np.ndarray:
        """mag_ut() with the robot's own iron removed using the true A and b, m = A^-1 (B - b).

        The paper calibrates the magnetometer before the survey; this is what a perfect calibration gives.
        """
        r = self.scenario.robot
        return (self.mag_ut() - np.array(r.hard_iron_ut)) @ np.linalg.inv(np.array(r.soft_iron)).T

    def select(self, mask: np.ndarray) -> SurveyData:
        return SurveyData(
            self.scenario,
            self.xy[mask],
            self.heading[mask],
            self.t_s[mask],
            self.kind[mask],
            self.rssi[mask],
            self.mag_counts[mask],
            self.gain_code,
        )


class World:
    """A scenario made concrete for one seed: radio channel, magnetic field, grid and test points."""

    def __init__(self, scn: Scenario, seed: int = 0):
        self.scenario = scn
        self.seed = seed
        self.radio = RadioModel(scn, seed)
        self.magnetic = MagneticModel(scn, seed)

    # ------------------------------------------------------------------------------------- the floor

    def reachable(self, xy: np.ndarray) -> np.ndarray:
        """Points the sensor can be put on (Scenario.reachable)."""
        return self.scenario.reachable(xy)

    def grid_points(self, step_m: float | None = None) -> np.ndarray:
        """The survey grid (Scenario.grid_points); (N, 2)."""
        return self.scenario.grid_points(step_m)

    def test_points(self) -> np.ndarray:
        """The scenario's random off-grid test points (Scenario.test_points); (N, 2)."""
        return self.scenario.test_points()

    # ------------------------------------------------------------------------------------ the physics

    def mean_rssi(self, xy, heading=None, t_s: float | np.ndarray = 0.0) -> np.ndarray:
        """Noise-free RSSI (dBm, float) of every anchor at points, (N, A)."""
        heading = self._heading(heading)
        return self.radio.mean_rssi(xy, heading, t_s, self.scenario.robot.sensor_height_m)

    def field_world(self, xy) -> np.ndarray:
        """True magnetic field at sensor height in the plan frame, uT, (N, 3)."""
        return self.magnetic.field_world(xy, self.scenario.robot.sensor_height_m)

    def field_sensor(self, xy, heading=None, roll=0.0, pitch=0.0) -> np.ndarray:
        """What an ideal sensor reads before noise and quantisation: eq. 1 applied in the body frame, uT.

        heading (yaw), roll and pitch in radians (magnetic.body_to_plan); the robot on the floor is level,
        roll = pitch = 0, and a calibration dance turns the sensor through every attitude.
        """
        r = self.scenario.robot
        b = self.field_world(xy)
        if np.any(roll) or np.any(pitch):
            body = mag.to_body_attitude(b, roll, pitch, self._heading(heading))
        else:
            body = mag.to_body(b, self._heading(heading))
        return mag.apply_iron(body, np.array(r.soft_iron), np.array(r.hard_iron_ut))

    def magnetometer(self, xy, heading=None, n: int = 10, rng=None, gain_code=None) -> np.ndarray:
        """n HMC5883L readings per point, counts, (N, n, 3)."""
        rng = rng if rng is not None else np.random.default_rng([self.seed, 30])
        gain = self.scenario.sensor.gain_code if gain_code is None else gain_code
        b = self.field_sensor(xy, heading)
        return mag.hmc_counts(np.repeat(b[:, None, :], n, axis=1), gain, self.scenario.sensor.noise_ut, rng)

    # ----------------------------------------------------------------------------------- the surveys

    def visit_scatter(self, n: int, rng) -> tuple[np.ndarray, np.ndarray]:
        """Where each of n visits really stands against where it was sent: (dxy (n, 2) m, dheading (n,) rad),
        Gaussian with the robot's placement_sigma_m and heading_sigma_deg (zero when those are zero)."""
        r = self.scenario.robot
        dxy = rng.normal(0.0, 1.0, (n, 2)) * r.placement_sigma_m
        dh = rng.normal(0.0, 1.0, n) * np.radians(r.heading_sigma_deg)
        return dxy, dh

    def survey(self, xy, kind=None, heading=None, t_s=None, n: int | None = None, rng=None) -> SurveyData:
        """Measure at points as the mobile node does: n beacons per anchor, n magnetometer samples.

        The robot stands a little off each commanded point and heading (visit_scatter, its own seeded
        stream); the survey records the commanded ones, as a real survey records its plan."""
        xy = np.atleast_2d(np.asarray(xy, dtype=float))
        sv = self.scenario.survey
        n = n or sv.samples_per_point
        rng = rng if rng is not None else np.random.default_rng([self.seed, 40])
        heading = np.broadcast_to(self._heading(heading), (len(xy),)).astype(float)
        if t_s is None:
            t_s = np.arange(len(xy)) * sv.seconds_per_point
        t_s = np.broadcast_to(np.asarray(t_s, dtype=float), (len(xy),))
        dxy, dh = self.visit_scatter(len(xy), np.random.default_rng([self.seed, 45]))
        mean = self.mean_rssi(xy + dxy, heading + dh, t_s)
        rssi = self.radio.samples(mean, n, rng, MAX_BEACONS_FACTOR * n)
        counts = self.magnetometer(xy + dxy, heading + dh, n, rng)
        kind = np.broadcast_to(np.asarray("grid" if kind is None else kind), (len(xy),))
        return SurveyData(self.scenario, xy, heading, t_s, kind, rssi, counts, self.scenario.sensor.gain_code)

    def paper_survey(self, rng=None) -> SurveyData:
        """The paper's data collection: every grid point in order, then the random test points later."""
        grid, test = self.grid_points(), self.test_points()
        sv = self.scenario.survey
        t_grid = np.arange(len(grid)) * sv.seconds_per_point
        t_test = t_grid[-1] + sv.test_delay_h * 3600 + np.arange(len(test)) * sv.seconds_per_point
        xy = np.concatenate([grid, test])
        kind = np.array(["grid"] * len(grid) + ["test"] * len(test))
        return self.survey(xy, kind=kind, t_s=np.concatenate([t_grid, t_test]), rng=rng)

    def _heading(self, heading):
        if heading is None:
            return np.radians(self.scenario.robot.heading_deg)
        return np.asarray(heading, dtype=float)
