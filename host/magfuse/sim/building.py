"""A building's Wi-Fi as a scenario file gives it: its floors and access points (docs/scenarios.md,
"Buildings"); magfuse.sim.aps is how a station's scan hears them.

A scenario with a `[building]` table and `[[access_points]]` (scenario schema 2) stands for a building whose
every floor has the scenario's plan (its walls and obstacles), one above the other. Mean RSSI of access
point k at a receiver on floor f, plan position r (dB):

    P(r) = P_tx,k - L_1m - 10 n log10(d / 1 m) - sum(L_wall crossed) - L_floors(|f - f_k|) + S_k,f(r)

with d the 3D distance (floor_height_m per floor), the walls those the plan's direct path crosses (the same
materials as the anchors' radio, materials.py), L_floors ITU-R P.1238's floor penetration for offices at
2.4 GHz, L_f = first_floor_loss_db + (n - 1) further_floor_loss_db for n floors between (15 and 4 dB), and
S a Gaussian shadowing field per AP and receiving floor (radio.gaussian_field). A scan adds white noise
per AP (the probe response's fast fading), rounds to integer dBm as the ESP32 reports, never hears an AP
below the sensitivity and hears one above it with a chance 1 - exp(-margin / detect_edge_db), times one
less the chance its probe response is lost. It takes its real time: every channel scanned (1..11,
ESP-IDF's default country) dwells active_dwell_ms (ESP-IDF's default active scan, at most 120 ms per
channel), less when the channel answers early; an AP on channel 12 or 13 is never found.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

CHANNELS = tuple(range(1, 12))  # what an ESP32 scans by default: ESP-IDF's default country "01", 1..11
AP_CHANNEL_MAX = 13  # an AP may sit on 12 or 13 (Europe): the default scan never finds it there
_BSSID = re.compile(r"^[0-9a-f]{2}(:[0-9a-f]{2}){5}$")


@dataclass(frozen=True)
class AccessPoint:
    bssid: str  # "aa:bb:cc:dd:ee:ff", lower case
    channel: int  # 1..13 (only 1..11 are scanned)
    x: float
    y: float
    floor: int
    z: float  # height above its floor, m
    tx_power_dbm: float  # EIRP


@dataclass(frozen=True)
class Building:
    floors: int
    floor_height_m: float
    first_floor_loss_db: float
    further_floor_loss_db: float
    ap_loss_at_1m_db: float  # EIRP minus this is the mean RSSI at 1 m (free space at 2.4 GHz: 40 dB)
    ap_path_loss_exponent: float
    shadowing_sigma_db: float
    shadowing_decorrelation_m: float
    scan_noise_sigma_db: float
    sensitivity_dbm: float
    detect_edge_db: float  # width of the logistic edge of detection at the sensitivity
    probe_loss: float  # chance an AP well above the sensitivity is still missed (a lost probe response)
    active_dwell_ms: float  # the longest a scan stays on one channel
    min_dwell_ms: float  # the shortest (a channel whose APs answered at once)
    access_points: tuple[AccessPoint, ...]

    def floor_loss(self, n_floors: np.ndarray) -> np.ndarray:
        """ITU-R P.1238 floor penetration loss for n floors between (0 for the same floor)."""
        n = np.asarray(n_floors, dtype=float)
        return np.where(n > 0, self.first_floor_loss_db + (n - 1) * self.further_floor_loss_db, 0.0)


def parse_building(data: dict, source: str, fields, inside, width: float, depth: float) -> Building | None:
    """The [building] table and [[access_points]] of a scenario (schema 2), or None when it has neither.

    fields(where, table) reads one table (scenario._Fields), inside(f, key, v, hi) checks a coordinate."""
    if "building" not in data and "access_points" not in data:
        return None
    f = fields("building", data.get("building"))
    floors = f.get("floors", int, 1, lo=1, hi=64)
    b = dict(
        floors=floors,
        floor_height_m=f.get("floor_height_m", float, 3.5, positive=True),
        first_floor_loss_db=f.get("first_floor_loss_db", float, 15.0, nonneg=True),
        further_floor_loss_db=f.get("further_floor_loss_db", float, 4.0, nonneg=True),
        ap_loss_at_1m_db=f.get("ap_loss_at_1m_db", float, 40.0, positive=True),
        ap_path_loss_exponent=f.get("ap_path_loss_exponent", float, 2.2, lo=1.0, hi=6.0),
        shadowing_sigma_db=f.get("shadowing_sigma_db", float, 4.0, nonneg=True),
        shadowing_decorrelation_m=f.get("shadowing_decorrelation_m", float, 3.0, positive=True),
        scan_noise_sigma_db=f.get("scan_noise_sigma_db", float, 2.5, nonneg=True),
        sensitivity_dbm=f.get("sensitivity_dbm", float, -95.0, hi=0.0),
        detect_edge_db=f.get("detect_edge_db", float, 1.5, positive=True),
        probe_loss=f.get("probe_loss", float, 0.03, lo=0.0, hi=0.9),
        active_dwell_ms=f.get("active_dwell_ms", float, 120.0, positive=True, hi=1500.0),
        min_dwell_ms=f.get("min_dwell_ms", float, 60.0, nonneg=True, hi=1500.0),
    )
    if b["min_dwell_ms"] > b["active_dwell_ms"]:
        raise f.err("min_dwell_ms", "must not exceed active_dwell_ms")
    f.done()
    raw = data.get("access_points", [])
    if not isinstance(raw, list) or not raw:
        raise f.err("floors", "needs at least one [[access_points]] entry in its building")
    aps: list[AccessPoint] = []
    for i, t in enumerate(raw):
        g = fields(f"access_points[{i}]", t)
        bssid = g.get("bssid", str).lower()
        if not _BSSID.match(bssid):
            raise g.err("bssid", f"must be six hex bytes as aa:bb:cc:dd:ee:ff, got {bssid!r}")
        ap = AccessPoint(
            bssid=bssid,
            channel=g.get("channel", int, lo=1, hi=AP_CHANNEL_MAX),
            x=g.get("x", float),
            y=g.get("y", float),
            floor=g.get("floor", int, 0, lo=0, hi=floors - 1),
            z=g.get("z", float, 2.5, nonneg=True),
            tx_power_dbm=g.get("tx_power_dbm", float, 17.0, lo=-10.0, hi=30.0),
        )
        g.done()
        inside(g, "x", ap.x, width)
        inside(g, "y", ap.y, depth)
        if any(a.bssid == ap.bssid for a in aps):
            raise g.err("bssid", f"= {ap.bssid} is used by another access point")
        aps.append(ap)
    return Building(access_points=tuple(aps), **b)


def bssid_bytes(bssid: str) -> bytes:
    return bytes.fromhex(bssid.replace(":", ""))
