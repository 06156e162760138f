"""From a drive's samples to fingerprints per cell, and those cells as the points of a new survey.

    cm = bin_samples(drive, cell_m=0.2, rule="bin")                       # seed 003: square bins, averaged
    cm = bin_samples(drive, cell_m=0.2, rule="distance-mean", radius_m=0.3)  # seed 002, eq. 1
    records = to_records(cm)                                              # PointRecords, seq 0.. in cell order

Cells are the squares [i c, (i + 1) c) x [j c, (j + 1) c) of side c = cell_m (0.1..0.4 m) on the drive's
frame, each represented by its centre ((i + 0.5) c, (j + 0.5) c).

- rule "bin" (seed 003, Kolakowski et al., section 5): every sample belongs to the cell its pose lies in,
  and a cell's fingerprint is the mean of its samples.
- rule "distance-mean" (seed 002, Tang et al., eq. 1): the reference points are the centres of the visited
  cells, and a reference point's fingerprint is the mean of every sample taken within radius_m of it
  (default: the cell's size), so neighbouring windows share samples and a sparse cell borrows from around.

Either way each anchor is averaged over the beacons heard from it (not heard in the cell: NaN, as the store
has it), with the sample standard deviation as its spread; the magnetometer over its valid readings, in the
sensor frame as read (frame "sensor") or each reading turned into the plan frame by its own heading first
(frame "world", firmware/lib/sampling.py's w = Rz(heading) m: a drive passes a cell at many headings, so
this is the frame in which its field averages to one vector). The heading kept is the circular mean of the
samples' headings. Cells with fewer than min_samples samples (RSSI and magnetometer together) are dropped,
and so are cells without a valid magnetometer reading when the drive has a magnetometer (the node reads
it at 15 Hz, its beacons arrive faster), so that every feature set can train on the survey.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from magfuse.errors import UserError
from magfuse.mapping.drive import DriveSamples
from magfuse.records import MagReading, PointRecord, RssiReading

RULES = ("bin", "distance-mean")
MAG_FRAMES = ("sensor", "world")
CELL_MIN_M, CELL_MAX_M = 0.1, 0.4


@dataclass
class CellMap:
    """Fingerprints per cell: one row per cell, one column per anchor (anchor_ids order)."""

    cell_m: float
    rule: str
    radius_m: float | None
    frame: str  # "sensor" or "world": the frame of mag_ut
    anchor_ids: tuple[int, ...]
    anchor_xyz: np.ndarray  # (A, 3) m, NaN where unknown
    ij: np.ndarray  # (C, 2) int cell indices
    rssi_mean: np.ndarray  # (C, A) dBm, NaN where not heard
    rssi_n: np.ndarray  # (C, A) beacons averaged
    rssi_spread: np.ndarray  # (C, A) dB, NaN where not heard
    mag_ut: np.ndarray  # (C, 3) uT, NaN where no valid reading
    mag_n: np.ndarray  # (C,) valid readings averaged
    mag_spread_ut: np.ndarray  # (C, 3)
    mag_overflow: np.ndarray  # (C,) bool: some reading of the cell overflowed
    mag_calibrated: bool
    heading_deg: np.ndarray  # (C,) circular mean, 0..360, NaN where no sample has one
    t_ms: np.ndarray  # (C,) int: the time between the cell's first and last sample
    predicted: np.ndarray = field(default_factory=lambda: np.array([], dtype=str))  # (C,) "" or a method
    gain_code: int | None = None

    def __post_init__(self):
        if len(self.predicted) != len(self.ij):
            self.predicted = np.full(len(self.ij), "", dtype=object)

    def __len__(self) -> int:
        return len(self.ij)

    @property
    def xy(self) -> np.ndarray:
        """(C, 2) the cell centres, m."""
        return np.round((self.ij + 0.5) * self.cell_m, 6)

    @property
    def measured(self) -> np.ndarray:
        """(C,) bool: the cell's fingerprint was measured, not predicted by densification."""
        return self.predicted == ""


def cell_index(xy: np.ndarray, cell_m: float) -> np.ndarray:
    """(K, 2) int: the cell each position lies in."""
    return np.floor(np.asarray(xy, dtype=float) / cell_m + 1e-9).astype(np.int64)


def check_cell(cell_m: float) -> float:
    """cell_m if it is within CELL_MIN_M..CELL_MAX_M, else one sentence."""
    if not (isinstance(cell_m, (int, float)) and CELL_MIN_M - 1e-12 <= cell_m <= CELL_MAX_M + 1e-12):
        raise UserError(f"--cell must be {CELL_MIN_M:g}..{CELL_MAX_M:g} m, not {cell_m!r}")
    return float(cell_m)


def bin_samples(
    drive: DriveSamples,
    cell_m: float = 0.2,
    rule: str = "bin",
    radius_m: float | None = None,
    frame: str = "sensor",
    min_samples: int = 1,
) -> CellMap:
    """The drive's fingerprints per cell by `rule` (see the module docstring)."""
    cell_m = check_cell(cell_m)
    if rule not in RULES:
        raise UserError(f"--rule must be one of {', '.join(RULES)}, not {rule!r}")
    if frame not in MAG_FRAMES:
        raise UserError(f"--frame must be one of {', '.join(MAG_FRAMES)}, not {frame!r}")
    if radius_m is not None and not (np.isfinite(radius_m) and 0 < radius_m <= 5.0):
        raise UserError(f"--radius must be a distance above 0 and at most 5 m, not {radius_m!r}")
    if drive.n_rssi + drive.n_mag == 0:
        raise UserError("the drive holds no samples; there is nothing to bin")
    mag = drive.mag_world_ut() if frame == "world" else drive.mag_ut
    if drive.n_mag and drive.mag_world_frame.all():
        frame = "world"  # the node turned every reading already
    xy = np.vstack([drive.rssi_xy, drive.mag_xy])
    ij_all = cell_index(xy, cell_m)
    cells, cell_of = np.unique(ij_all, axis=0, return_inverse=True)
    cell_of = cell_of.reshape(-1)
    if rule == "bin":
        ref, sample = cell_of, np.arange(len(xy))
    else:
        from scipy.spatial import cKDTree  # pyright: ignore[reportAttributeAccessIssue]

        r = cell_m if radius_m is None else float(radius_m)
        near = cKDTree(xy).query_ball_point((cells + 0.5) * cell_m, r)
        ref = np.repeat(np.arange(len(cells)), [len(n) for n in near])
        sample = np.concatenate([np.asarray(n, dtype=np.int64) for n in near]) if len(ref) else ref
    n_cells = len(cells)
    count = np.bincount(ref, minlength=n_cells)
    keep = count >= max(1, int(min_samples))
    n_r = drive.n_rssi
    is_rssi = sample < n_r
    # RSSI, per (cell, anchor)
    a_of = {a: k for k, a in enumerate(drive.anchor_ids)}
    col = np.array([a_of[int(a)] for a in drive.rssi_anchor], dtype=np.int64)
    n_a = len(drive.anchor_ids)
    rs = sample[is_rssi]
    r_mean, r_n, r_spread = _moments(ref[is_rssi] * n_a + col[rs], drive.rssi_dbm[rs], n_cells * n_a)
    # the magnetometer, per cell, over its valid readings
    ms = sample[~is_rssi] - n_r
    mref = ref[~is_rssi]
    valid = ~np.isnan(mag[ms]).any(axis=1)
    m_stats = [_moments(mref[valid], mag[ms[valid], k], n_cells) for k in range(3)]
    m_n = m_stats[0][1]
    overflow = np.bincount(mref[~valid], minlength=n_cells) > 0
    if drive.n_mag:
        keep &= m_n > 0  # every cell then has a field, so every feature set trains on the survey
    # heading and time span over all the cell's samples
    head = np.radians(np.r_[drive.rssi_heading_deg, drive.mag_heading_deg])[sample]
    hs = np.bincount(ref, weights=np.sin(head), minlength=n_cells)
    hc = np.bincount(ref, weights=np.cos(head), minlength=n_cells)
    heading = np.where(count > 0, np.degrees(np.arctan2(hs, hc)) % 360.0, np.nan)
    t = np.r_[drive.rssi_t_s, drive.mag_t_s][sample]
    t_hi = np.full(n_cells, -np.inf)
    t_lo = np.full(n_cells, np.inf)
    np.maximum.at(t_hi, ref, t)
    np.minimum.at(t_lo, ref, t)
    span = np.where(count > 0, np.round((t_hi - t_lo) * 1000.0), 0).astype(np.int64)
    calibrated = bool(
        frame == "world" or (drive.n_mag and (drive.mag_calibrated | drive.mag_world_frame).all())
    )
    return CellMap(
        cell_m=cell_m,
        rule=rule,
        radius_m=(cell_m if radius_m is None else float(radius_m)) if rule == "distance-mean" else None,
        frame=frame,
        anchor_ids=drive.anchor_ids,
        anchor_xyz=drive.anchor_xyz,
        ij=cells[keep],
        rssi_mean=r_mean.reshape(n_cells, n_a)[keep],
        rssi_n=r_n.reshape(n_cells, n_a)[keep],
        rssi_spread=r_spread.reshape(n_cells, n_a)[keep],
        mag_ut=np.column_stack([s[0] for s in m_stats])[keep],
        mag_n=m_n[keep],
        mag_spread_ut=np.column_stack([s[2] for s in m_stats])[keep],
        mag_overflow=overflow[keep],
        mag_calibrated=calibrated,
        heading_deg=heading[keep],
        t_ms=span[keep],
        gain_code=drive.gain_code,
    )


def _moments(ref: np.ndarray, val: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(mean, count, sample std) of val grouped by ref (0..n-1); NaN mean and spread where a group is empty,
    spread 0 for a group of one."""
    val = np.asarray(val, dtype=float)
    cnt = np.bincount(ref, minlength=n)
    s = np.bincount(ref, weights=val, minlength=n)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(cnt > 0, s / cnt, np.nan)
        dev = np.bincount(ref, weights=(val - mean[ref]) ** 2, minlength=n) if len(ref) else np.zeros(n)
        spread = np.where(cnt > 1, np.sqrt(dev / np.maximum(cnt - 1, 1)), np.where(cnt == 1, 0.0, np.nan))
    return mean, cnt.astype(np.int64), spread


def to_records(cm: CellMap, kind: str = "grid") -> list[PointRecord]:
    """The cells as PointRecords, seq 0.. in cell order (x, then y), at the cell centres.

    A measured cell keeps its counts and spreads. A predicted cell (densification) has each predicted anchor
    as heard once (n_heard 1, spread unknown), the magnetometer likewise, no heading, t_ms 0, and its
    split label is the method that predicted it; measured cells of such a map are labelled "measured"
    (docs/mapping.md, "The survey a map makes")."""
    out = []
    labelled = bool((~cm.measured).any())
    for k in range(len(cm)):
        pred = bool(cm.predicted[k])
        rssi = []
        for a, aid in enumerate(cm.anchor_ids):
            mean = cm.rssi_mean[k, a]
            if np.isnan(mean):
                rssi.append(RssiReading(aid, 0, None))
            elif pred:
                rssi.append(RssiReading(aid, 1, float(mean)))
            else:
                rssi.append(RssiReading(aid, int(cm.rssi_n[k, a]), float(mean), float(cm.rssi_spread[k, a])))
        mag = None
        if not np.isnan(cm.mag_ut[k]).any():
            mean3 = tuple(float(v) for v in cm.mag_ut[k])
            spread3 = None if pred else tuple(float(v) for v in cm.mag_spread_ut[k])
            mag = MagReading(
                1 if pred else int(cm.mag_n[k]),
                mean3,
                spread3,
                None if pred else cm.gain_code,
                overflow=bool(cm.mag_overflow[k]),
                calibrated=cm.mag_calibrated,
                world_frame=cm.frame == "world",
            )
        h = cm.heading_deg[k]
        out.append(
            PointRecord(
                k,
                kind,
                float(cm.xy[k, 0]),
                float(cm.xy[k, 1]),
                None if pred or np.isnan(h) else float(h),
                tuple(rssi),
                mag,
                t_ms=0 if pred else int(cm.t_ms[k]),
                split=(str(cm.predicted[k]) or "measured") if labelled else None,
            )
        )
    return out
