"""The magnetic field on the floor and what the robot's HMC5883L reads of it (docs/simulator.md, "Magnetic").

World field = Earth's field of the site + the fields of magnetic dipoles that stand for ferrous objects
(steel in the floor slab, cabinets, robot cells, rails). Each dipole's moment is induced (along the Earth's
field) plus remanent (a fixed random direction):

    B(r) = mu0 / (4 pi) * (3 r_hat (m . r_hat) - m) / |r|^3

The sensor reads the field in the robot's body frame (x forward, y left, z up), distorted by the robot's own
hard and soft iron, eq. 1 of the paper: B = A m + b. The HMC5883L then adds noise, scales by its gain
(LSB per gauss, datasheet Table 9) and clips to 12 bits, reporting OVERFLOW on overflow.
"""

from __future__ import annotations

import numpy as np

# The HMC5883L's gains (datasheet Table 9), overflow code and units: one home, the board's driver.
from magfuse.fw.hmc5883l import GAIN_LSB_PER_GAUSS, OVERFLOW, UT_PER_GAUSS
from magfuse.sim.scenario import Scenario

MU0_OVER_4PI = 1e-7  # T m / A
ADC_MIN, ADC_MAX = -2048, 2047  # 12-bit output range 0xF800..0x07FF


def earth_field_plan(
    total_ut: float, incl_deg: float, decl_deg: float, plan_x_bearing_deg: float
) -> np.ndarray:
    """Earth's field in the plan frame (x, y on the floor, z up), uT.

    The horizontal component H = F cos(I) points to magnetic north, bearing D east of true north; the plan's
    +x axis has bearing beta and +y has bearing beta - 90 deg (y is x turned anticlockwise seen from above).
    The vertical component is F sin(I), downward for a positive inclination (northern hemisphere).
    """
    i, d, b = np.radians([incl_deg, decl_deg, plan_x_bearing_deg])
    h = total_ut * np.cos(i)
    return np.array([h * np.cos(d - b), h * np.sin(b - d), -total_ut * np.sin(i)])


def dipole_field_ut(
    points: np.ndarray, pos: np.ndarray, moment: np.ndarray, min_r: float = 0.05
) -> np.ndarray:
    """Field (uT) at points (N, 3) of dipoles at pos (D, 3) with moments (D, 3) in A m^2."""
    r = points[:, None, :] - pos[None, :, :]
    dist = np.maximum(np.linalg.norm(r, axis=2), min_r)
    rhat = r / dist[..., None]
    mdotr = np.einsum("ndk,dk->nd", rhat, moment)
    b = (3 * rhat * mdotr[..., None] - moment[None, :, :]) / dist[..., None] ** 3
    return MU0_OVER_4PI * 1e6 * b.sum(axis=1)


def to_body(b_world: np.ndarray, heading_rad) -> np.ndarray:
    """Rotate plan-frame vectors (N, 3) into the body frame of a robot with heading theta (anticlockwise from x)."""
    c, s = np.cos(heading_rad), np.sin(heading_rad)
    bx, by, bz = b_world[..., 0], b_world[..., 1], b_world[..., 2]
    return np.stack([c * bx + s * by, -s * bx + c * by, bz], axis=-1)


def to_world(b_body: np.ndarray, heading_rad) -> np.ndarray:
    """The inverse of to_body(): body-frame vectors (N, 3) of a level robot at heading theta, in the plan frame.

    Heading 90 deg maps body (1, 0, z) to plan (0, 1, z): the robot faces +y, so its forward axis is +y.
    """
    c, s = np.cos(heading_rad), np.sin(heading_rad)
    bx, by, bz = b_body[..., 0], b_body[..., 1], b_body[..., 2]
    return np.stack([c * bx - s * by, s * bx + c * by, bz], axis=-1)


def body_to_plan(roll_rad, pitch_rad, yaw_rad) -> np.ndarray:
    """The rotation (..., 3, 3) taking body-frame vectors into the plan frame: R = Rz(yaw) Ry(pitch) Rx(roll).

    Intrinsic z-y'-x'' (yaw, pitch, roll) angles, each a right-handed rotation about the body's own axis
    (x forward, y left, z up): yaw turns the robot anticlockwise seen from above (the heading of to_body),
    pitch about the left axis lowers the nose for a positive angle, roll about the forward axis raises the
    left side for a positive angle. With roll = pitch = 0 this is the heading rotation of to_world().
    """
    roll_rad, pitch_rad, yaw_rad = np.broadcast_arrays(
        *(np.asarray(a, dtype=float) for a in (roll_rad, pitch_rad, yaw_rad))
    )
    cr, sr = np.cos(roll_rad), np.sin(roll_rad)
    cp, sp = np.cos(pitch_rad), np.sin(pitch_rad)
    cy, sy = np.cos(yaw_rad), np.sin(yaw_rad)
    r = np.stack(
        [
            np.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], axis=-1),
            np.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], axis=-1),
            np.stack([-sp, cp * sr, cp * cr], axis=-1),
        ],
        axis=-2,
    )
    return r


def to_body_attitude(b_world: np.ndarray, roll_rad, pitch_rad, yaw_rad) -> np.ndarray:
    """Plan-frame vectors (N, 3) into the body frame of a sensor at a full attitude (see body_to_plan)."""
    r = body_to_plan(roll_rad, pitch_rad, yaw_rad)
    # body = R^T plan, for every row; R may be one matrix or one per row.
    return np.einsum("...ji,...j->...i", r, b_world)


def apply_iron(m_body: np.ndarray, soft_iron: np.ndarray, hard_iron_ut: np.ndarray) -> np.ndarray:
    """Eq. 1 of the paper: B = A m + b, for m of shape (..., 3)."""
    return m_body @ np.asarray(soft_iron).T + np.asarray(hard_iron_ut)


def hmc_counts(b_ut: np.ndarray, gain_code: int, noise_ut: float, rng) -> np.ndarray:
    """What the HMC5883L's data registers hold for fields b_ut (..., 3): int16 counts, OVERFLOW on overflow."""
    lsb = GAIN_LSB_PER_GAUSS[gain_code]
    noisy = b_ut + (rng.normal(0.0, noise_ut, np.shape(b_ut)) if noise_ut > 0 else 0.0)
    counts = np.round(noisy / UT_PER_GAUSS * lsb)
    over = (counts < ADC_MIN) | (counts > ADC_MAX)
    return np.where(over, OVERFLOW, counts).astype(np.int16)


def counts_to_ut(counts: np.ndarray, gain_code: int) -> np.ndarray:
    """Counts back to uT; overflowed readings become NaN."""
    c = np.asarray(counts, dtype=float)
    return np.where(c == OVERFLOW, np.nan, c / GAIN_LSB_PER_GAUSS[gain_code] * UT_PER_GAUSS)


class MagneticModel:
    """Deterministic magnetic world of one scenario for one seed."""

    def __init__(self, scn: Scenario, seed: int):
        self.scn = scn
        s = scn.site
        self.earth = earth_field_plan(
            s.total_field_ut, s.inclination_deg, s.declination_deg, s.plan_x_bearing_deg
        )
        e_hat = self.earth / np.linalg.norm(self.earth)
        rng = np.random.default_rng([seed, 10])
        pos, mom = [], []

        mg = scn.magnetics
        if mg.floor_remanent_am2 > 0 or mg.floor_induced_am2 > 0:
            sp = mg.floor_dipole_spacing_m
            # A jittered lattice: a perfect one would print its period onto the grid's fingerprints.
            gx = np.arange(-0.5, scn.width_m + 0.5 + 1e-9, sp)
            gy = np.arange(-0.5, scn.depth_m + 0.5 + 1e-9, sp)
            xx, yy = np.meshgrid(gx, gy, indexing="ij")
            p = np.stack([xx.ravel(), yy.ravel(), np.full(xx.size, -mg.floor_dipole_depth_m)], axis=1)
            p[:, :2] += rng.uniform(-0.35 * sp, 0.35 * sp, (len(p), 2))
            m = mg.floor_induced_am2 * e_hat + mg.floor_remanent_am2 * _random_units(rng, len(p))
            pos.append(p)
            mom.append(m * rng.uniform(0.3, 1.7, (len(p), 1)))

        for ob in scn.obstacles:
            mat = ob.material
            if ob.is_wall or (mat.induced_am2_per_m2 == 0 and mat.remanent_am2_per_m2 == 0):
                continue
            sp = mg.object_dipole_spacing_m
            nx = max(1, int(round((ob.x1 - ob.x0) / sp)))
            ny = max(1, int(round((ob.y1 - ob.y0) / sp)))
            cx = ob.x0 + (np.arange(nx) + 0.5) * (ob.x1 - ob.x0) / nx
            cy = ob.y0 + (np.arange(ny) + 0.5) * (ob.y1 - ob.y0) / ny
            xx, yy = np.meshgrid(cx, cy, indexing="ij")
            k = xx.size
            p = np.stack([xx.ravel(), yy.ravel(), np.full(k, mat.dipole_height_m)], axis=1)
            share = ob.area_m2 / k
            # One remanent direction per object (it was magnetised as a whole), some spread per part.
            rem_dir = _random_units(rng, 1) + 0.5 * _random_units(rng, k)
            rem_dir /= np.linalg.norm(rem_dir, axis=1, keepdims=True)
            m = share * (mat.induced_am2_per_m2 * e_hat + mat.remanent_am2_per_m2 * rem_dir)
            pos.append(p)
            mom.append(m)

        self.dipole_pos = np.concatenate(pos) if pos else np.zeros((0, 3))
        self.dipole_moment = np.concatenate(mom) if mom else np.zeros((0, 3))

    def field_world(self, xy: np.ndarray, z: float) -> np.ndarray:
        """Field in the plan frame at height z above the floor, uT, (N, 3)."""
        xy = np.atleast_2d(np.asarray(xy, dtype=float))
        pts = np.column_stack([xy, np.full(len(xy), z)])
        b = np.broadcast_to(self.earth, pts.shape).copy()
        if len(self.dipole_pos):
            # Chunked so a long path does not build an N x D x 3 array all at once.
            for i in range(0, len(pts), 512):
                b[i : i + 512] += dipole_field_ut(pts[i : i + 512], self.dipole_pos, self.dipole_moment)
        return b


def _random_units(rng, n: int) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)
