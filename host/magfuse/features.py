"""Feature matrices for training and evaluation: the firmware's definition (magfuse.fw.features), in numpy.

    X = features_from_arrays(rssi_mean, mag_ut, "rssi+bxbybz")   # (N, F) raw inputs
    scaler = MinMax.fit(X[train])                                  # training points only
    Z = scaler.transform(X)

`tests/test_features.py` holds this vectorised version equal to the firmware's per-vector code, so the board
builds exactly the inputs the host trained on.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from magfuse.errors import UserError
from magfuse.fw import features as fw

FEATURE_SETS = fw.SETS
FLOOR_DBM = fw.FLOOR_DBM
LABELS = {
    "rssi": "RSSI",
    "bxbybz": "Bx, By, Bz",
    "bxy_bz": "Bxy, Bz",
    "bxyz": "Bxyz",
    "rssi+bxbybz": "RSSI, Bx, By, Bz",
    "rssi+bxy_bz": "RSSI, Bxy, Bz",
    "rssi+bxyz": "RSSI, Bxyz",
}


def parse_feature_set(name: str) -> tuple[bool, str]:
    try:
        return fw.parse(name)
    except ValueError as exc:
        raise UserError(str(exc)) from None


def features_from_arrays(
    rssi: np.ndarray | None, mag: np.ndarray | None, fset: str, floor_dbm: float = FLOOR_DBM
) -> np.ndarray:
    """Raw inputs (N, F): rssi (N, A) dBm with NaN for not heard, mag (N, 3) uT (NaN rows: no reading)."""
    uses_rssi, part = parse_feature_set(fset)
    cols = []
    if uses_rssi:
        if rssi is None:
            raise UserError(f"feature set '{fset}' needs RSSI, and there is none")
        cols.append(np.where(np.isnan(rssi), floor_dbm, rssi))
    if part:
        if mag is None or np.isnan(mag).any():
            rows = 0 if rssi is None else len(rssi)
            missing = rows if mag is None else int(np.isnan(mag).any(axis=1).sum())
            raise UserError(
                f"feature set '{fset}' needs magnetometer data, and {missing} points have none; "
                "choose 'rssi' or survey with a magnetometer"
            )
        bx, by, bz = mag[:, 0], mag[:, 1], mag[:, 2]
        if part == "bxbybz":
            cols.append(np.column_stack([bx, by, bz]))
        elif part == "bxy_bz":
            cols.append(np.column_stack([np.hypot(bx, by), bz]))
        else:
            cols.append(np.linalg.norm(mag, axis=1)[:, None])
    return np.column_stack(cols).astype(float)


def features_from_table(table, fset: str, floor_dbm: float = FLOOR_DBM) -> np.ndarray:
    """Raw inputs of a stored survey (magfuse.store.SurveyTable)."""
    return features_from_arrays(table.rssi_mean, table.mag_ut, fset, floor_dbm)


@dataclass
class MinMax:
    """Min-max scaling to [-1, 1] (MATLAB's mapminmax), constants fitted on training rows only."""

    lo: np.ndarray
    hi: np.ndarray

    @classmethod
    def fit(cls, x: np.ndarray) -> MinMax:
        return cls(x.min(axis=0), x.max(axis=0))

    def transform(self, x: np.ndarray) -> np.ndarray:
        span = self.hi - self.lo
        safe = np.where(span > 0, span, 1.0)
        return np.where(span > 0, 2.0 * (x - self.lo) / safe - 1.0, 0.0)

    def to_dict(self) -> dict:
        return {"lo": self.lo.tolist(), "hi": self.hi.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> MinMax:
        return cls(np.asarray(d["lo"], dtype=float), np.asarray(d["hi"], dtype=float))
