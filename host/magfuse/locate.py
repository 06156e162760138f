"""The node's positioning estimate in numpy: the twin of firmware/lib/locate.py (magfuse.fw.locate).

    fix = estimate(rssi, times, mag_counts, model, now_ms, horizon_ms, gain, cal=(M, b), heading_deg=90)
    # None, or (x_m, y_m, (cov_xx, cov_xy, cov_yy), flags, anchors_missing)

Written from the averaging rule (docs/protocol.md) rather than from the firmware's integer code: per anchor
the beacons heard at most horizon_ms before now (board ticks, wrapping at 2**30), their mean rounded to
0.1 dB halves away from zero; the valid magnetometer samples (no axis at OVERFLOW) in nT, corrected
m = M (B - b), turned by the heading, averaged and rounded to whole nT; then magfuse.features and the
model. tests/test_locate.py holds it to the firmware's answers on tests/vectors/locate.json (within 1 mm:
the firmware's exact integer calibration and this float one may round a mean 1 nT apart).
"""

from __future__ import annotations

import numpy as np

from magfuse.features import features_from_arrays
from magfuse.fw import wirepos
from magfuse.fw.hmc5883l import GAIN_LSB_PER_GAUSS, NT_PER_GAUSS, OVERFLOW


def _round_half_away(v: np.ndarray) -> np.ndarray:
    return np.sign(v) * np.floor(np.abs(v) + 0.5)


def estimate(
    rssi: list,
    times: list,
    mag_counts: np.ndarray,
    model,
    now_ms: int,
    horizon_ms: int,
    gain: int | None,
    n: int,
    cal=None,
    heading_deg: float | None = None,
    heading_stale: bool = False,
):
    """See the module docstring. rssi, times: per anchor (model order) the window's dBm values and arrival
    ticks; mag_counts (k, 3); model: an mlpq.Model (feature_set, floor_dbm, cov, predict); n the window
    length; cal (M 3x3, b 3 uT)."""
    flags, missing, means = 0, 0, []
    for r, t in zip(rssi, times, strict=True):
        r, t = np.asarray(r, dtype=float), np.asarray(t, dtype=np.int64)
        keep = np.array([wirepos.ticks_diff(now_ms, int(v)) <= horizon_ms for v in t], dtype=bool)
        r = r[keep] if len(r) else r
        if not len(r):
            flags |= wirepos.FLAG_ANCHOR_MISSING
            missing += 1
            means.append(np.nan)
            continue
        if len(r) < n:
            flags |= wirepos.FLAG_WINDOW_FILLING
        means.append(_round_half_away(10 * r.mean()) / 10)
    mag_ut = None
    uses_mag = model.feature_set != "rssi"
    c = np.asarray(mag_counts, dtype=float).reshape(-1, 3)
    if uses_mag and gain is not None and len(c):
        if heading_stale and model.feature_set.endswith("bxbybz"):
            flags |= wirepos.FLAG_HEADING_STALE
        valid = c[~(c == OVERFLOW).any(axis=1)]
        if len(valid):
            nt = valid * NT_PER_GAUSS / GAIN_LSB_PER_GAUSS[gain]
            if cal is not None:
                m, b = np.asarray(cal[0], dtype=float).reshape(3, 3), np.asarray(cal[1], dtype=float)
                nt = (nt - b * 1000.0) @ m.T
                if heading_deg is not None:
                    a = np.radians(heading_deg)
                    rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
                    nt = nt @ rz.T
            mag_ut = _round_half_away(nt.mean(axis=0)) / 1000.0
        if len(c) < n:
            flags |= wirepos.FLAG_WINDOW_FILLING
    if uses_mag and mag_ut is None:
        return None
    x = features_from_arrays(
        np.array([means]), None if mag_ut is None else mag_ut[None, :], model.feature_set, model.floor_dbm
    )[0]
    px, py = model.predict([float(v) for v in x])
    grow = 1.0 + missing
    cov = tuple(float(v) * grow for v in model.cov)
    return px, py, cov, flags, missing
