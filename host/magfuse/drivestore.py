"""A drive in the store (schema version 2, docs/store.md "Drives"): its raw samples, each with the robot's pose
then, written one STREAM batch per transaction, and read back as magfuse.mapping.drive.DriveSamples.

    seg = begin_segment(conn, path, survey_id, path_t0_s=0.0, frame="site", gain_code=1)
    add_batch(conn, path, survey_id, seg, rssi_rows, mag_rows, progress)    # one transaction
    segments(conn, survey_id)                                              # [DriveSegment], oldest first
    read_drive(conn, info, anchor_xyz, calibration=None)                   # a DriveSamples

A survey driven in several runs (a resumed drive) has one segment per run. magfuse.store.Store offers these
as methods; this module holds their SQL.
"""

from __future__ import annotations

import sqlite3
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from magfuse.fw import hmc5883l
from magfuse.mapping.drive import DriveSamples
from magfuse.storefile import migrate, schema_version, transaction, utc_now

PROGRESS = (
    "path_t_s",
    "distance_m",
    "clock_offset_s",
    "clock_spread_s",
    "batches",
    "batches_lost",
    "beacons_missed",
)


@dataclass(frozen=True)
class DriveSegment:
    """One run of a drive (a row of drive_segments)."""

    segment: int
    started_utc: str
    path_t0_s: float
    path_t_s: float
    distance_m: float
    clock_offset_s: float | None
    clock_spread_s: float | None
    batches: int
    batches_lost: int
    beacons_missed: int
    gain_code: int | None
    frame: str
    n_rssi: int
    n_mag: int


def begin_segment(
    conn: sqlite3.Connection, path: Path, survey_id: int, path_t0_s: float, frame: str, gain_code: int | None
) -> int:
    """A new segment of the survey's drive, starting at plan time path_t0_s; migrates a version-1 store."""
    if schema_version(conn) == 1:
        migrate(conn, path)
    with transaction(conn, path, "the drive"):
        row = conn.execute(
            "SELECT max(segment) FROM drive_segments WHERE survey_id = ?", (survey_id,)
        ).fetchone()
        seg = 0 if row[0] is None else row[0] + 1
        conn.execute(
            "INSERT INTO drive_segments (survey_id, segment, started_utc, path_t0_s, path_t_s, distance_m,"
            " batches, batches_lost, beacons_missed, gain_code, frame) VALUES (?, ?, ?, ?, ?, 0, 0, 0, 0, ?, ?)",
            (survey_id, seg, utc_now(), float(path_t0_s), float(path_t0_s), gain_code, frame),
        )
    return seg


def add_batch(
    conn: sqlite3.Connection,
    path: Path,
    survey_id: int,
    segment: int,
    rssi: list[tuple],
    mag: list[tuple],
    progress: dict,
) -> None:
    """One batch's samples and the segment's progress after it, in one transaction (all or nothing).

    rssi rows: (tick, t_s, anchor_id, dbm, x, y, heading_deg); mag rows: (tick, t_s, cx, cy, cz, x, y,
    heading_deg); progress: the PROGRESS fields."""
    key = (survey_id, segment)
    with transaction(conn, path, "a drive batch"):
        conn.executemany(
            "INSERT INTO drive_rssi (survey_id, segment, tick, t_s, anchor_id, dbm, x, y, heading_deg)"
            " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
            [key + tuple(r) for r in rssi],
        )
        conn.executemany(
            "INSERT INTO drive_mag (survey_id, segment, tick, t_s, cx, cy, cz, x, y, heading_deg)"
            " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            [key + tuple(r) for r in mag],
        )
        sets = ", ".join(f"{k} = ?" for k in PROGRESS)
        conn.execute(
            f"UPDATE drive_segments SET {sets} WHERE survey_id = ? AND segment = ?",
            [progress[k] for k in PROGRESS] + list(key),
        )


def segments(conn: sqlite3.Connection, survey_id: int) -> list[DriveSegment]:
    """The survey's drive segments, oldest first (none in a version-1 store)."""
    if schema_version(conn) == 1:
        return []
    rows = conn.execute(
        "SELECT segment, started_utc, path_t0_s, path_t_s, distance_m, clock_offset_s, clock_spread_s,"
        " batches, batches_lost, beacons_missed, gain_code, frame,"
        " (SELECT count(*) FROM drive_rssi r WHERE r.survey_id = s.survey_id AND r.segment = s.segment),"
        " (SELECT count(*) FROM drive_mag m WHERE m.survey_id = s.survey_id AND m.segment = s.segment)"
        " FROM drive_segments s WHERE survey_id = ? ORDER BY segment",
        (survey_id,),
    ).fetchall()
    return [DriveSegment(*r) for r in rows]


def read_drive(
    conn: sqlite3.Connection, survey_id: int, anchor_ids, anchor_xyz, source: str, calibration=None
) -> DriveSamples:
    """The survey's drive as a DriveSamples (times from its first sample, every segment in order).

    Magnetometer counts become uT by the segment's gain (hmc5883l.counts_to_ut), a reading with an axis at
    the overflow code a NaN row; with calibration (a magfuse.store.Calibration of the node) each reading is
    corrected, m = A^-1 (B - b), and marked calibrated."""
    segs = segments(conn, survey_id)
    q = "SELECT {} FROM {} WHERE survey_id = ? ORDER BY segment, rowid"
    r = np.array(
        conn.execute(
            q.format("t_s, x, y, heading_deg, anchor_id, dbm", "drive_rssi"), (survey_id,)
        ).fetchall(),
        dtype=float,
    ).reshape(-1, 6)
    m = np.array(
        conn.execute(
            q.format("t_s, x, y, heading_deg, cx, cy, cz, segment", "drive_mag"), (survey_id,)
        ).fetchall(),
        dtype=float,
    ).reshape(-1, 8)
    gains = {s.segment: s.gain_code for s in segs}
    frames = {s.frame for s in segs}
    t_first = min([a[0, 0] for a in (r, m) if len(a)], default=0.0)
    ut = np.full((len(m), 3), np.nan)
    gain = None
    for seg, g in gains.items():
        sel = m[:, 7] == seg
        if g is None or not sel.any():
            continue
        gain = g
        counts = m[sel, 4:7]
        vals = counts / hmc5883l.GAIN_LSB_PER_GAUSS[g] * hmc5883l.UT_PER_GAUSS
        vals[(counts == hmc5883l.OVERFLOW).any(axis=1)] = np.nan
        ut[sel] = vals
    if calibration is not None:
        ut = calibration.apply(ut)
    return DriveSamples(
        anchor_ids=tuple(anchor_ids),
        anchor_xyz=anchor_xyz,
        rssi_t_s=r[:, 0] - t_first,
        rssi_xy=r[:, 1:3],
        rssi_heading_deg=r[:, 3],
        rssi_anchor=r[:, 4].astype(np.int64),
        rssi_dbm=r[:, 5].astype(np.int64),
        mag_t_s=m[:, 0] - t_first,
        mag_xy=m[:, 1:3],
        mag_heading_deg=m[:, 3],
        mag_ut=ut,
        mag_calibrated=np.full(len(m), calibration is not None),
        mag_world_frame=np.zeros(len(m), dtype=bool),
        gain_code=gain,
        frame="local" if frames == {"local"} else "site",
        source=source,
    )
