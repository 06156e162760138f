"""A scan-only survey store written from the simulated building's scans (magfuse.sim.scan.scan_survey):
what `magfuse collect --scan-only` stores, point by point through Store.add_point, without the node's
real scan time (about a second a scan).

>>> data = write_scan_store(path, "office-3f", seed=0, spacing_m=3.0)   # the ScanData that was stored
"""

from __future__ import annotations

import numpy as np

from magfuse.records import PointRecord
from magfuse.sim.building import bssid_bytes
from magfuse.sim.scan import scan_survey
from magfuse.store import Store


def write_scan_store(path, scenario: str, seed: int, spacing_m: float, survey: str = "scans"):
    """Store every scan of scan_survey(scenario, seed, spacing_m) as one point of survey `survey` (no
    anchors), each with its floor and location; returns the simulator's ScanData."""
    data = scan_survey(scenario, seed, spacing_m)
    with Store.open(path) as st:
        sid = st.create_or_resume_survey(survey, "0" * 64, [])
        for i in range(len(data)):
            heard = np.flatnonzero(np.isfinite(data.rssi[i]))
            aps = [
                (bssid_bytes(str(data.bssids[j])), int(data.channel[j]), int(data.rssi[i, j])) for j in heard
            ]
            x, y = data.xy[i]
            rec = PointRecord(i, str(data.kind[i]), float(x), float(y), location=str(data.location[i]))
            st.add_point(
                sid, rec, scan={"aps": aps, "n_seen": len(aps), "t_ms": 700}, floor=int(data.floor[i])
            )
    return data
