"""Scans of a building's access points as learning sees them: one row per scan, one column per AP.

    d = ScanData.from_ipin2016(folder)              # the IPIN 2016 Wi-Fi scans, both campaigns
    d = ScanData.from_store("survey.sqlite", "f0")  # a survey collected with magfuse collect --scan
    d = magfuse.sim.scan.scan_survey("...", seed=0, spacing_m=1.0)   # a simulated building
    d.rssi[i, j]                                     # dBm of AP d.bssids[j] in scan i, NaN = not heard

The features built from them (seed 001's RCI and SFE), AP selection and floors are magfuse.learn.scanfeat
and magfuse.learn.floors; docs/scan.md says how.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field, replace

import numpy as np

from magfuse.errors import UserError

UNKNOWN_CHANNEL = 0  # an AP whose channel the data does not say (ipin2016)


@dataclass
class ScanData:
    """AP scans with positions: row i is one scan at xy[i] on floor[i] at the named location."""

    name: str
    xy: np.ndarray  # (N, 2) metres
    floor: np.ndarray  # (N,) int, 0 on a one-floor site
    location: np.ndarray  # (N,) str: repeated scans of one place share it (splits keep it on one side)
    rssi: np.ndarray  # (N, K) dBm, NaN = not heard in that scan
    bssids: np.ndarray  # (K,) str, one per AP column
    channel: np.ndarray  # (K,) int, the AP's Wi-Fi channel, UNKNOWN_CHANNEL where the data has none
    split: np.ndarray | None = None  # (N,) str: a dataset's own split labels (ipin2016: m1, m2)
    # (N,) str: "grid" or "test" (off-grid check points, never trained on); not given: all grid
    kind: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=str))

    def __post_init__(self) -> None:
        self.xy = np.asarray(self.xy, dtype=float).reshape(-1, 2)
        n = len(self.xy)
        self.floor = np.asarray(self.floor, dtype=int).reshape(n)
        self.location = np.asarray(self.location, dtype=str).reshape(n)
        self.rssi = np.asarray(self.rssi, dtype=float).reshape(n, -1)
        k = self.rssi.shape[1]
        self.bssids = np.asarray(self.bssids, dtype=str).reshape(k)
        self.channel = np.asarray(self.channel, dtype=int).reshape(k)
        if self.kind is None or len(self.kind) == 0:  # None accepted as "not given"
            self.kind = np.full(n, "grid")
        self.kind = np.asarray(self.kind, dtype=str).reshape(n)
        if self.split is not None:
            self.split = np.asarray(self.split, dtype=str).reshape(n)
        if len(set(self.bssids.tolist())) != k:
            raise UserError(f"the scan data {self.name} names an AP twice among its {k} BSSIDs")

    def __len__(self) -> int:
        return len(self.xy)

    @property
    def floors(self) -> np.ndarray:
        """The distinct floors, ascending."""
        return np.unique(self.floor)

    def rows(self, idx) -> ScanData:
        """The scans at the given row indices (every AP column kept)."""
        idx = np.asarray(idx)
        return replace(
            self,
            xy=self.xy[idx],
            floor=self.floor[idx],
            location=self.location[idx],
            rssi=self.rssi[idx],
            split=None if self.split is None else self.split[idx],
            kind=self.kind[idx],
        )

    def with_aps(self, bssids) -> ScanData:
        """The same scans with only the named APs' columns, in the order given."""
        index = {b: j for j, b in enumerate(self.bssids.tolist())}
        missing = [b for b in bssids if b not in index]
        if missing:
            raise UserError(f"the scan data {self.name} has no AP {missing[0]}")
        cols = [index[b] for b in bssids]
        return replace(self, rssi=self.rssi[:, cols], bssids=self.bssids[cols], channel=self.channel[cols])

    @classmethod
    def from_store(cls, db: str | os.PathLike, survey: str) -> ScanData:
        """The Wi-Fi scans of a stored survey (`magfuse collect --scan`, docs/store.md "Scans"); one
        sentence where the survey has none."""
        from magfuse.store import Store

        with Store.open(db, create=False) as st:
            table = st.load_scans(survey)
        if not len(table):
            raise UserError(
                f"survey {survey} of {db} has no Wi-Fi scans; collect it with magfuse collect --scan"
            )
        return cls(**table.fields())

    @classmethod
    def from_ipin2016(cls, folder: str | os.PathLike) -> ScanData:
        """Both campaigns of the IPIN 2016 dataset: one scan per place and campaign, all 127 AP columns
        (the data names them by column only: bssids ap001..ap127; channels unknown), one floor; the
        location is the place (both campaigns' scans of a place share it), split m1 / m2."""
        from magfuse.datasets import ipin2016

        scans = ipin2016.wifi_scans(folder)
        rssi = np.array([row for _, _, _, row in scans], dtype=float)
        rssi[rssi == ipin2016.NOT_DETECTED] = np.nan
        return cls(
            name="ipin2016",
            xy=np.array([xy for _, _, xy, _ in scans], dtype=float),
            floor=np.zeros(len(scans), dtype=int),
            location=np.array([f"place{p}" for _, p, _, _ in scans]),
            rssi=rssi,
            bssids=np.array([f"ap{j:03d}" for j in range(1, ipin2016.APS + 1)]),
            channel=np.full(ipin2016.APS, UNKNOWN_CHANNEL),
            split=np.array([f"m{c}" for c, _, _, _ in scans]),
        )
