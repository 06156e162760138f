"""A simulated building's Wi-Fi survey: one scan of its access points at every plan point of every floor.

    >>> d = scan_survey("office-3f", seed=0, spacing_m=2.0)   # magfuse.learn.scan.ScanData
    >>> d.rssi.shape, d.floors                                # (scans, APs), array([0, 1, 2])

Each scan is what the mobile node's SCAN reports there (docs/protocol.md, "Scans"): the APs its scan heard
(the weak ones missed below the sensitivity, and at random near it: magfuse.sim.aps), their dBm as the
ESP32 gives them, at most wirescan.MAX_APS of them, the strongest. The grid is the scenario's plan at the
given spacing on every floor (kind "grid"), then its off-grid test points on every floor (kind "test"),
each point its own location (its floor in the name), so a split by location keeps a point on one side.
"""

from __future__ import annotations

import numpy as np

from magfuse.fw import wirescan
from magfuse.sim.aps import APRadio
from magfuse.sim.building import bssid_bytes
from magfuse.sim.scenario import load_scenario


def scan_survey(scenario_name: str, seed: int, spacing_m: float, scans_per_point: int = 1):
    """Scan every grid point (spacing_m apart) and test point of every floor of a building scenario,
    scans_per_point times each; returns magfuse.learn.scan.ScanData (NaN = not heard). Seeded: the same
    scenario, seed and spacing give the same scans."""
    from magfuse.learn.scan import ScanData  # the learning side's format; the simulator only fills it

    scn = load_scenario(scenario_name)
    if scn.building is None:
        raise ValueError(
            f"scenario {scn.name} has no building: give one with [[access_points]] (office, office-3f)"
        )
    if not (spacing_m > 0):
        raise ValueError(f"spacing_m must be positive, got {spacing_m}")
    radio = APRadio(scn, seed)
    rng = np.random.default_rng([seed, 71])
    grid, test = scn.grid_points(spacing_m), scn.test_points()
    xy, floor, kind = [], [], []
    for f in range(scn.building.floors):
        for pts, k in ((grid, "grid"), (test, "test")):
            xy.append(np.repeat(pts, scans_per_point, axis=0))
            floor.append(np.full(len(pts) * scans_per_point, f))
            kind.append(np.full(len(pts) * scans_per_point, k))
    xy, floor, kind = np.concatenate(xy), np.concatenate(floor), np.concatenate(kind)
    rssi = np.full((len(xy), len(radio.bssids)), np.nan)
    for f in range(scn.building.floors):
        rows = np.flatnonzero(floor == f)
        rssi[rows] = keep_reported(radio.scan(radio.mean_rssi(xy[rows], f), rng), radio)
    location = np.array([f"f{f}:{x:.3f},{y:.3f}" for (x, y), f in zip(xy, floor, strict=True)])
    return ScanData(
        name=f"{scn.name} (seed {seed}, {spacing_m:g} m)",
        xy=xy,
        floor=floor,
        location=location,
        rssi=rssi,
        bssids=np.array(radio.bssids),
        channel=radio.channel,
        kind=kind,
    )


def keep_reported(scans: np.ndarray, radio: APRadio) -> np.ndarray:
    """The scans (N, K) with only what a SCAN frame carries: the wirescan.MAX_APS strongest heard in each
    (wirescan.strongest, the node's own rule), NaN for the rest."""
    out = np.full(scans.shape, np.nan)
    raw = [bssid_bytes(b) for b in radio.bssids]
    for i, row in enumerate(scans):
        heard = np.flatnonzero(~np.isnan(row))
        if len(heard) <= wirescan.MAX_APS:
            out[i, heard] = row[heard]
            continue
        recs = wirescan.strongest([(raw[j], int(radio.channel[j]), int(row[j]), j) for j in heard])
        for rec in recs:
            out[i, rec[3]] = row[rec[3]]
    return out
