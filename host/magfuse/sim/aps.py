"""The building's access points as a station's scan hears them (the model: magfuse.sim.building).

>>> ap = APRadio(load_scenario("office"), seed=0)
>>> mean = ap.mean_rssi(xy, floor=0)            # (N, K) dBm, noise-free
>>> rssi = ap.scan(mean, rng)                    # one scan per row: integer dBm, NaN = missed
>>> ms = ap.scan_ms(rssi, rng)                   # how long each scan took
"""

from __future__ import annotations

import numpy as np

from magfuse.sim.building import CHANNELS, Building
from magfuse.sim.radio import bilinear, distance, gaussian_field, wall_loss

_LATTICE_M = 0.5  # the APs' shadowing lattice: a building-scale field, decorrelating over metres
_PAD_M = 1.0


class APRadio:
    """The building's access points as one seed makes them: mean RSSI anywhere, scans that miss and wait."""

    def __init__(self, scn, seed: int):
        if scn.building is None:
            raise ValueError(f"scenario {scn.name} has no building access points")
        self.scn = scn
        self.b: Building = scn.building
        aps = self.b.access_points
        self.pos = np.array([[a.x, a.y, a.floor * self.b.floor_height_m + a.z] for a in aps])
        self.ap_floor = np.array([a.floor for a in aps])
        self.power = np.array([a.tx_power_dbm for a in aps])
        self.channel = np.array([a.channel for a in aps])
        self.bssids = tuple(a.bssid for a in aps)
        self._seed = seed
        self._shadow: dict[int, list[np.ndarray]] = {}

    def _fields(self, floor: int) -> list[np.ndarray]:
        """Each AP's shadowing field as seen from one floor (drawn on first use, seeded per AP and floor)."""
        if floor not in self._shadow:
            nx = int(np.ceil((self.scn.width_m + 2 * _PAD_M) / _LATTICE_M)) + 1
            ny = int(np.ceil((self.scn.depth_m + 2 * _PAD_M) / _LATTICE_M)) + 1
            b = self.b
            self._shadow[floor] = [
                gaussian_field(
                    (nx, ny),
                    _LATTICE_M,
                    b.shadowing_sigma_db,
                    b.shadowing_decorrelation_m,
                    np.random.default_rng([self._seed, 70, k, floor]),
                )
                for k in range(len(self.bssids))
            ]
        return self._shadow[floor]

    def mean_rssi(self, xy, floor: int) -> np.ndarray:
        """Noise-free RSSI (dBm) of every AP at points of one floor, at the robot's sensor height, (N, K)."""
        xy = np.atleast_2d(np.asarray(xy, dtype=float))
        b = self.b
        z = floor * b.floor_height_m + self.scn.robot.sensor_height_m
        d = distance(xy, z, self.pos)
        shadow = np.stack(
            [bilinear(s, -_PAD_M, _LATTICE_M, xy[:, 0], xy[:, 1]) for s in self._fields(floor)], 1
        )
        return (
            self.power[None, :]
            - b.ap_loss_at_1m_db
            - 10 * b.ap_path_loss_exponent * np.log10(d)
            - wall_loss(self.scn.obstacles, xy, self.pos)
            - b.floor_loss(np.abs(self.ap_floor - floor))[None, :]
            + shadow
        )

    def scan(self, mean: np.ndarray, rng) -> np.ndarray:
        """One scan per row of mean (N, K): integer dBm, NaN for an AP the scan missed."""
        b = self.b
        s = mean + rng.normal(0.0, b.scan_noise_sigma_db, mean.shape)
        # Never below the sensitivity; above it, found with a chance rising over detect_edge_db to the
        # probe responses' own loss (0.63 one edge above, 0.95 three).
        margin = np.maximum(s - b.sensitivity_dbm, 0.0)
        p = (1.0 - b.probe_loss) * (1.0 - np.exp(-margin / b.detect_edge_db))
        heard = (rng.random(s.shape) < p) & np.isin(self.channel, CHANNELS)[None, :]  # 12, 13: not scanned
        return np.where(heard, np.clip(np.round(s), -127, 0), np.nan)

    def scan_ms(self, heard: np.ndarray, rng) -> np.ndarray:
        """How long each scan took (ms), from which channels answered: a channel with an AP heard dwells
        min_dwell_ms to active_dwell_ms, a silent one the whole active_dwell_ms; (N,) for heard (N, K)."""
        b = self.b
        answered = np.stack([(~np.isnan(heard[:, self.channel == c])).any(axis=1) for c in CHANNELS], 1)
        early = rng.uniform(b.min_dwell_ms, b.active_dwell_ms, answered.shape)
        return np.where(answered, early, b.active_dwell_ms).sum(axis=1)


DEFAULT_DWELL_MS = 120.0  # ESP-IDF's default active scan time per channel: a site without a building's APs


def scan_at(radio: APRadio | None, xy, floor: int, rng) -> tuple[list[tuple[bytes, int, int]], float]:
    """One scan where the robot stands: ([(bssid, channel, rssi)] of the APs heard, in the building's order;
    the scan's time in ms). radio None (a scenario without a building) hears nothing, every channel silent."""
    if radio is None:
        return [], DEFAULT_DWELL_MS * len(CHANNELS)
    row = radio.scan(radio.mean_rssi(np.asarray([xy], dtype=float), floor), rng)
    ms = float(radio.scan_ms(row, rng)[0])
    heard = np.flatnonzero(~np.isnan(row[0]))
    recs = [
        (bytes.fromhex(radio.bssids[k].replace(":", "")), int(radio.channel[k]), int(row[0, k]))
        for k in heard
    ]
    return recs, ms
