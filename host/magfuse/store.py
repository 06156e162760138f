"""The fingerprint store: surveys, their points and every raw sample in one SQLite file (docs/store.md).

    >>> with Store.open("survey.sqlite") as st:
    ...     sid = st.create_or_resume_survey("lab-1", plan.sha256, scn.anchors, plan_name="lab-plan",
    ...                                      source="sim:lab seed 0")
    ...     for p in plan.points:
    ...         if p.seq not in st.done_seqs(sid):
    ...             st.add_point(sid, records.from_fingerprint(fingerprint, p.seq, p.kind, p.x, p.y))
    >>> table = Store.open("survey.sqlite", create=False).load_survey("lab-1")
    >>> table.rssi_mean.shape, table.mag_ut.shape          # (N, A) dBm and (N, 3) uT, NaN where missing

The store takes one input type, magfuse.records.PointRecord, whether the point was measured by a node
(add_point, one transaction per point, so a point is complete or absent even if the process is killed; a
re-run asks done_seqs() and carries on) or read from a dataset (import_survey / add_points, a whole survey
in one transaction). It checks what a record cannot know by itself: that its anchors are the survey's
and its seq is new. Magnetometer calibrations of a board are kept beside the surveys (add_calibration,
calibrations). The file itself (schema, version, WAL, transactions) is magfuse.storefile.
"""

from __future__ import annotations

import json
import math
import numbers
import os
import sqlite3
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from magfuse import drivestore, scanstore
from magfuse.checks import ANCHOR_ID_MAX, SQLITE_INT_MAX
from magfuse.errors import CalibrationError
from magfuse.mapping.drive import DriveSamples
from magfuse.records import PointRecord
from magfuse.storefile import StoreError, connect, damaged, migrate, schema_version, transaction, utc_now

META_FIELDS = ("source", "board_id", "fw_version", "protocol_version", "plan_name", "site", "notes")


# ---------------------------------------------------------------------------------------- exceptions


class SurveyMismatchError(StoreError):
    """Resuming a survey with another plan, other anchors or another board than it was begun with."""


class DuplicatePointError(StoreError):
    """This survey already holds a point with that seq; a point is never stored twice."""

    def __init__(self, message: str, survey_id: int, seq: int):
        super().__init__(message)
        self.survey_id = survey_id
        self.seq = seq


class FingerprintError(StoreError):
    """A point record that names an anchor the survey does not have, or one anchor twice."""


# ------------------------------------------------------------------------------------- what it returns


@dataclass(frozen=True)
class SurveyInfo:
    """One row of surveys, with its anchors (in ordinal order) and its number of stored points."""

    id: int
    name: str
    created_utc: str
    plan_sha256: str
    plan_name: str | None
    source: str | None
    site: str | None
    board_id: str | None
    fw_version: str | None
    protocol_version: int | None
    notes: str | None
    anchor_ids: tuple[int, ...]
    n_points: int


@dataclass
class SurveyTable:
    """A survey as numpy arrays, one row per point in seq order, one column per anchor in anchor_ids order.

    Missing values are NaN, never made up: rssi_mean where an anchor was not heard, mag_ut where the point
    has no magnetometer reading (no sensor, or no valid sample), heading_deg where the plan gave none.
    """

    meta: SurveyInfo
    anchor_ids: tuple[int, ...]
    anchor_xyz: np.ndarray  # (A, 3) m, NaN where unknown
    seq: np.ndarray  # (N,) int64, index in the plan
    kind: np.ndarray  # (N,) str, "grid" or "test"
    xy: np.ndarray  # (N, 2) m
    heading_deg: np.ndarray  # (N,) float, NaN where not given
    t_ms: np.ndarray  # (N,) int64, the node's sampling time for the point
    collected_utc: np.ndarray  # (N,) str, ISO 8601
    rssi_mean: np.ndarray  # (N, A) dBm, NaN where not heard
    rssi_n: np.ndarray  # (N, A) int64, beacons heard
    rssi_spread: np.ndarray  # (N, A) dB, NaN where not heard
    mag_ut: np.ndarray  # (N, 3) uT, NaN where absent
    mag_spread_ut: np.ndarray  # (N, 3) uT, NaN where absent
    has_mag: np.ndarray  # (N,) bool: mag_ut is a measurement
    mag_n: np.ndarray  # (N,) int64 valid magnetometer samples, 0 where none
    mag_gain: np.ndarray  # (N,) int64 HMC5883L gain code, -1 where no magnetometer record
    mag_overflow: np.ndarray  # (N,) bool
    mag_calibrated: np.ndarray  # (N,) bool: the node applied its calibration before averaging
    mag_world_frame: np.ndarray  # (N,) bool: the node rotated the field into the plan frame
    location: np.ndarray  # (N,) str: the physical location; a point stored without one gets "p<seq>"
    has_location: np.ndarray  # (N,) bool: location was stored (False: the made-up per-point label)
    split: np.ndarray  # (N,) str: the dataset's own split label, "" where none
    rssi_samples: np.ndarray | None = field(
        default=None
    )  # (N, A, S) dBm, NaN-padded; load_survey(samples=True)
    mag_counts: np.ndarray | None = field(default=None)  # (N, M, 3) raw counts incl. -4096, NaN-padded

    def __len__(self) -> int:
        return len(self.seq)

    @property
    def name(self) -> str:
        return self.meta.name


@dataclass(frozen=True)
class Calibration:
    """A stored magnetometer calibration of one board: eq. 1, B = A m + b (B measured, m the true field).

    The board corrects a reading with m = A_inv (B - b); apply() does the same on the host.
    """

    id: int
    board_id: str
    created_utc: str
    A: np.ndarray  # (3, 3) soft iron
    b: np.ndarray  # (3,) hard iron, uT
    A_inv: np.ndarray  # (3, 3) the inverse of A, used on the board
    quality: dict

    def apply(self, b_ut) -> np.ndarray:
        """The corrected field m = A_inv (B - b) for readings B of shape (..., 3), uT."""
        return (np.asarray(b_ut, dtype=float) - self.b) @ self.A_inv.T


# --------------------------------------------------------------------------------------------- store


class Store:
    """An open fingerprint store (one SQLite file); use as a context manager or call close()."""

    def __init__(self, path: str | os.PathLike, create: bool = True):
        self.path = Path(path)
        self._conn = connect(self.path, create)

    @classmethod
    def open(cls, path: str | os.PathLike, create: bool = True) -> Store:
        """Open (and with create, make) the store at path; a foreign or other-version file is refused."""
        return cls(path, create)

    def close(self) -> None:
        self._conn.close()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()
        # a page found corrupt, or the file found read-only, while the store was in use: said as such
        if isinstance(exc, sqlite3.DatabaseError):
            known = damaged(self.path, exc)
            if known is not None:
                raise known from exc

    def journal_mode(self) -> str:
        return self._conn.execute("PRAGMA journal_mode").fetchone()[0]

    # ------------------------------------------------------------------------------------- surveys

    def create_or_resume_survey(self, name: str, plan_sha256: str, anchors: Iterable, **meta) -> int:
        """The id of survey `name`: created if new, resumed if it exists with the same plan and anchors.

        anchors: anchor ids, or objects/mappings with id and optionally x, y, z (e.g. scenario.anchors); none
        for a survey of Wi-Fi scans alone (collect --scan-only). meta: any of META_FIELDS. A different plan, anchor list or board_id under an existing name is a
        SurveyMismatchError; other meta of an existing survey is kept as first written.
        """
        rows = _survey_rows(name, plan_sha256, anchors, meta, need_anchor=False)
        c = self._conn
        with transaction(c, self.path):
            old = c.execute(
                "SELECT id, plan_sha256, board_id FROM surveys WHERE name = ?", (name,)
            ).fetchone()
            if old is not None:
                sid, old_sha, old_board = old
                self._check_resume(name, sid, old_sha, old_board, plan_sha256, rows, meta.get("board_id"))
                return sid
            return _insert_survey(c, name, plan_sha256, rows, meta)

    # -------------------------------------------------------------------------------------- points

    def import_survey(
        self, name: str, plan_sha256: str, anchors: Iterable, points: Iterable[PointRecord], **meta
    ) -> int:
        """Create survey `name` with all its points in ONE transaction; returns its id.

        For datasets rather than live surveys: every point is checked before anything is written, and a
        failure (a bad point, a killed process) leaves no trace of the survey. A survey of that name that
        already exists is a StoreError; nothing is merged into it.
        """
        rows = _survey_rows(name, plan_sha256, anchors, meta)
        checked = _point_rows(points, [r[0] for r in rows])
        c = self._conn
        with transaction(c, self.path, f"survey '{name}'"):
            if c.execute("SELECT 1 FROM surveys WHERE name = ?", (name,)).fetchone():
                raise StoreError(
                    f"{self.path} already holds a survey named '{name}'; import under another --survey name"
                )
            sid = _insert_survey(c, name, plan_sha256, rows, meta)
            self._insert(sid, checked)
        return sid

    def add_point(self, survey_id: int, record: PointRecord, scan: dict | None = None, floor: int = 0) -> int:
        """Store one point and all its samples in one transaction; returns the point's row id.

        Anchors of the survey that the record does not report are stored as not heard. DuplicatePointError
        if its seq is already stored, FingerprintError if it names an anchor the survey does not have;
        neither stores anything. With scan (a wirescan.unpack_scan dict), the Wi-Fi scan taken at the
        point on floor goes into the same transaction (scanstore; a store of schema 1 or 2 is migrated to
        3 first).
        """
        checked = _point_rows([record], self._anchor_ids(survey_id))
        scan_rows = scanstore.scan_rows(scan, floor) if scan is not None else None
        if scan_rows is not None and schema_version(self._conn) < 3:
            migrate(self._conn, self.path)
        with transaction(self._conn, self.path, f"point {record.seq}"):
            pid = self._insert(survey_id, checked)
            if scan_rows is not None:
                scanstore.insert(self._conn, pid, scan_rows)
            return pid

    def add_points(self, survey_id: int, points: Iterable[PointRecord]) -> int:
        """Store many points in one transaction (all or none); returns how many were stored.

        DuplicatePointError if any seq is stored already or repeats; the survey is then unchanged.
        """
        checked = _point_rows(points, self._anchor_ids(survey_id))
        with transaction(self._conn, self.path, f"points of survey {survey_id}"):
            self._insert(survey_id, checked)
        return len(checked)

    def _insert(self, sid: int, checked: list[_Rows]) -> int:
        """Insert checked points inside the caller's transaction; returns the first point's row id."""
        c = self._conn
        seen: set[int] = set()
        for d in checked:
            seq = d.point[0]
            if (
                seq in seen
                or c.execute("SELECT 1 FROM points WHERE survey_id = ? AND seq = ?", (sid, seq)).fetchone()
            ):
                raise DuplicatePointError(
                    f"survey {sid} in {self.path} already holds point seq {seq}; it is not stored twice",
                    sid,
                    seq,
                )
            seen.add(seq)
        when = utc_now()
        first = (c.execute("SELECT coalesce(max(id), 0) FROM points").fetchone()[0]) + 1
        pts, rssi, samples, mag, mag_samples = [], [], [], [], []
        for pid, d in enumerate(checked, start=first):
            pts.append((pid, sid, *d.point[:5], when, *d.point[5:]))
            rssi += [(pid, *r) for r in d.rssi]
            samples += [(pid, *r) for r in d.rssi_samples]
            if d.mag is not None:
                mag.append((pid, *d.mag))
                mag_samples += [(pid, *r) for r in d.mag_samples]
        c.executemany(
            "INSERT INTO points (id, survey_id, seq, kind, x, y, heading_deg, collected_utc, t_ms, node_seq,"
            " location, split) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            pts,
        )
        c.executemany(
            "INSERT INTO rssi (point_id, anchor_id, n_heard, mean_dbm, spread_db) VALUES (?, ?, ?, ?, ?)",
            rssi,
        )
        c.executemany("INSERT INTO rssi_samples (point_id, anchor_id, idx, dbm) VALUES (?, ?, ?, ?)", samples)
        c.executemany(
            "INSERT INTO mag (point_id, n_valid, gain_code, bx_ut, by_ut, bz_ut, sx_ut, sy_ut, sz_ut, overflow,"
            " calibrated, world_frame) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            mag,
        )
        c.executemany("INSERT INTO mag_samples (point_id, idx, x, y, z) VALUES (?, ?, ?, ?, ?)", mag_samples)
        return first

    def _anchor_ids(self, survey_id: int) -> list[int]:
        ids = [
            a
            for (a,) in self._conn.execute(
                "SELECT anchor_id FROM anchors WHERE survey_id = ? ORDER BY ordinal", (survey_id,)
            )
        ]
        if not ids and not self._conn.execute("SELECT 1 FROM surveys WHERE id = ?", (survey_id,)).fetchone():
            raise StoreError(f"{self.path} has no survey with id {survey_id}")
        return ids

    def _check_resume(self, name, sid, old_sha, old_board, sha, rows, board) -> None:
        if old_sha != sha:
            raise SurveyMismatchError(
                f"survey '{name}' in {self.path} follows another plan (sha256 {old_sha[:12]}, this one is "
                f"{sha[:12]}); resume it with its own plan or give this plan a new survey name"
            )
        stored = self._conn.execute(
            "SELECT anchor_id, x, y, z FROM anchors WHERE survey_id = ? ORDER BY ordinal", (sid,)
        ).fetchall()
        same = [r[0] for r in stored] == [r[0] for r in rows] and all(
            a is None or b is None or math.isclose(a, b, abs_tol=1e-6)
            for s, r in zip(stored, rows, strict=True)
            for a, b in zip(s[1:], r[1:], strict=True)
        )
        if not same:
            raise SurveyMismatchError(
                f"survey '{name}' in {self.path} was begun with anchors {[r[0] for r in stored]} at other "
                f"positions or in another order than now ({[r[0] for r in rows]}); give it a new survey name"
            )
        if old_board is not None and board is not None and str(board) != old_board:
            raise SurveyMismatchError(
                f"survey '{name}' in {self.path} was begun with board {old_board}, not {board}; "
                "one survey holds the fingerprints of one mobile node"
            )

    def surveys(self) -> list[SurveyInfo]:
        """Every survey in the store, oldest first."""
        ids = [r[0] for r in self._conn.execute("SELECT id FROM surveys ORDER BY id")]
        return [self._info(i) for i in ids]

    def survey_info(self, survey: int | str) -> SurveyInfo:
        """The survey with this id (int) or name (str); StoreError naming the choices if there is none."""
        return self._info(self._survey_id(survey))

    def _survey_id(self, survey: int | str) -> int:
        if isinstance(survey, numbers.Integral) and not isinstance(survey, bool):
            row = self._conn.execute("SELECT id FROM surveys WHERE id = ?", (int(survey),)).fetchone()
            what = f"with id {survey}"
        elif isinstance(survey, str):
            row = self._conn.execute("SELECT id FROM surveys WHERE name = ?", (survey,)).fetchone()
            what = f"named '{survey}'"
        else:
            raise TypeError(f"a survey is an id (int) or a name (str), not {survey!r}")
        if row is None:
            names = [r[0] for r in self._conn.execute("SELECT name FROM surveys ORDER BY id")]
            holds = f"it holds {', '.join(names)}" if names else "it holds no survey"
            raise StoreError(f"{self.path} has no survey {what}; {holds}")
        return row[0]

    def _info(self, sid: int) -> SurveyInfo:
        r = self._conn.execute(
            "SELECT id, name, created_utc, plan_sha256, plan_name, source, site, board_id, fw_version,"
            " protocol_version, notes FROM surveys WHERE id = ?",
            (sid,),
        ).fetchone()
        anchor_ids = tuple(
            a
            for (a,) in self._conn.execute(
                "SELECT anchor_id FROM anchors WHERE survey_id = ? ORDER BY ordinal", (sid,)
            )
        )
        n = self._conn.execute("SELECT count(*) FROM points WHERE survey_id = ?", (sid,)).fetchone()[0]
        return SurveyInfo(*r, anchor_ids=anchor_ids, n_points=n)

    def done_seqs(self, survey_id: int) -> set[int]:
        """The plan seqs this survey already holds (each one complete)."""
        return {s for (s,) in self._conn.execute("SELECT seq FROM points WHERE survey_id = ?", (survey_id,))}

    # ------------------------------------------------------------------------------------- reading

    def load_survey(self, survey: int | str, samples: bool = False) -> SurveyTable:
        """The survey as arrays (see SurveyTable); with samples, also the raw samples, NaN-padded."""
        info = self.survey_info(survey)
        sid, c = info.id, self._conn
        anchors = c.execute(
            "SELECT anchor_id, x, y, z FROM anchors WHERE survey_id = ? ORDER BY ordinal", (sid,)
        ).fetchall()
        col = {a[0]: j for j, a in enumerate(anchors)}
        pts = c.execute(
            "SELECT id, seq, kind, x, y, heading_deg, t_ms, collected_utc, location, split FROM points"
            " WHERE survey_id = ? ORDER BY seq",
            (sid,),
        ).fetchall()
        n, a = len(pts), len(anchors)
        row = {p[0]: i for i, p in enumerate(pts)}
        t = SurveyTable(
            meta=info,
            anchor_ids=info.anchor_ids,
            anchor_xyz=_floats([r[1:] for r in anchors], (a, 3)),
            seq=np.array([p[1] for p in pts], dtype=np.int64),
            kind=np.array([p[2] for p in pts], dtype="<U4"),
            xy=_floats([p[3:5] for p in pts], (n, 2)),
            heading_deg=_floats([p[5] for p in pts], (n,)),
            t_ms=np.array([p[6] for p in pts], dtype=np.int64),
            collected_utc=np.array([p[7] for p in pts], dtype=str),
            rssi_mean=np.full((n, a), np.nan),
            rssi_n=np.zeros((n, a), dtype=np.int64),
            rssi_spread=np.full((n, a), np.nan),
            mag_ut=np.full((n, 3), np.nan),
            mag_spread_ut=np.full((n, 3), np.nan),
            has_mag=np.zeros(n, dtype=bool),
            mag_n=np.zeros(n, dtype=np.int64),
            mag_gain=np.full(n, -1, dtype=np.int64),
            mag_overflow=np.zeros(n, dtype=bool),
            mag_calibrated=np.zeros(n, dtype=bool),
            mag_world_frame=np.zeros(n, dtype=bool),
            location=_locations([p[1] for p in pts], [p[8] for p in pts]),
            has_location=np.array([p[8] is not None for p in pts], dtype=bool),
            split=np.array(["" if p[9] is None else p[9] for p in pts], dtype=str),
        )
        for pid, aid, nh, mean, spread in c.execute(
            "SELECT r.point_id, r.anchor_id, r.n_heard, r.mean_dbm, r.spread_db FROM rssi r"
            " JOIN points p ON p.id = r.point_id WHERE p.survey_id = ?",
            (sid,),
        ):
            i, j = row[pid], col[aid]
            t.rssi_n[i, j] = nh
            if mean is not None:
                t.rssi_mean[i, j] = mean
                t.rssi_spread[i, j] = spread
        for pid, nv, gain, bx, by, bz, sx, sy, sz, ovf, cal, wf in c.execute(
            "SELECT m.point_id, n_valid, gain_code, bx_ut, by_ut, bz_ut, sx_ut, sy_ut, sz_ut, overflow,"
            " calibrated, world_frame FROM mag m JOIN points p ON p.id = m.point_id"
            " WHERE p.survey_id = ?",
            (sid,),
        ):
            i = row[pid]
            t.mag_n[i], t.mag_gain[i] = nv, -1 if gain is None else gain
            t.mag_overflow[i], t.mag_calibrated[i], t.mag_world_frame[i] = bool(ovf), bool(cal), bool(wf)
            if bx is not None:
                t.mag_ut[i] = (bx, by, bz)
                t.mag_spread_ut[i] = (sx, sy, sz)
                t.has_mag[i] = True
        if samples:
            self._load_samples(t, sid, row, col)
        return t

    def load_scans(self, survey: int | str) -> scanstore.ScanTable:
        """The survey's Wi-Fi scans, one row per scanned point (scanstore.read_scans)."""
        info = self.survey_info(survey)
        return scanstore.read_scans(self._conn, info.id, info.name)

    def _load_samples(self, t: SurveyTable, sid: int, row: dict, col: dict) -> None:
        c = self._conn
        rs = c.execute(
            "SELECT s.point_id, s.anchor_id, s.idx, s.dbm FROM rssi_samples s"
            " JOIN points p ON p.id = s.point_id WHERE p.survey_id = ?",
            (sid,),
        ).fetchall()
        ms = c.execute(
            "SELECT s.point_id, s.idx, s.x, s.y, s.z FROM mag_samples s"
            " JOIN points p ON p.id = s.point_id WHERE p.survey_id = ?",
            (sid,),
        ).fetchall()
        s_max = max((r[2] for r in rs), default=-1) + 1
        m_max = max((r[1] for r in ms), default=-1) + 1
        t.rssi_samples = np.full((len(t), len(t.anchor_ids), s_max), np.nan)
        t.mag_counts = np.full((len(t), m_max, 3), np.nan)
        for pid, aid, idx, dbm in rs:
            t.rssi_samples[row[pid], col[aid], idx] = dbm
        for pid, idx, x, y, z in ms:
            t.mag_counts[row[pid], idx] = (x, y, z)

    # -------------------------------------------------------------------------------- calibrations

    # -------------------------------------------------------------------------------------- drives

    def begin_drive_segment(self, survey_id: int, path_t0_s: float, frame: str, gain_code: int | None) -> int:
        """A new run of the survey's drive from plan time path_t0_s (drivestore; a version-1 store is
        migrated to version 2 first)."""
        return drivestore.begin_segment(self._conn, self.path, survey_id, path_t0_s, frame, gain_code)

    def add_drive_batch(self, survey_id: int, segment: int, rssi: list, mag: list, progress: dict) -> None:
        """One STREAM batch's samples with their poses, and the run's progress, in one transaction."""
        drivestore.add_batch(self._conn, self.path, survey_id, segment, rssi, mag, progress)

    def drive_segments(self, survey: int | str) -> list[drivestore.DriveSegment]:
        return drivestore.segments(self._conn, self._survey_id(survey))

    def load_drive(self, survey: int | str, calibration: Calibration | None = None) -> DriveSamples:
        """The survey's drive as magfuse.mapping.drive.DriveSamples (drivestore.read_drive)."""
        info = self.survey_info(survey)
        rows = self._conn.execute(
            "SELECT x, y, z FROM anchors WHERE survey_id = ? ORDER BY ordinal", (info.id,)
        ).fetchall()
        xyz = _floats(rows, (len(rows), 3))
        source = f"store {self.path.name}, survey {info.name}"
        return drivestore.read_drive(self._conn, info.id, info.anchor_ids, xyz, source, calibration)

    def add_calibration(
        self, board_id: str, A, b, quality: Mapping, *, created_utc: str | None = None
    ) -> int:
        """Store a board's magnetometer calibration (eq. 1: B = A m + b, uT); returns its id.

        A is the 3x3 soft-iron matrix, b the hard-iron offset in uT; the inverse of A, which the board
        applies (m = A^-1 (B - b)), is computed and stored with them. quality is any JSON-able mapping
        (fit residuals, sample counts, ...). CalibrationError, and nothing stored, for a non-finite or
        singular A, a b that is not three numbers, or a quality that is not JSON.
        """

        def bad(msg: str):
            return CalibrationError(f"calibration of board {board_id!r}: {msg}")

        if not isinstance(board_id, str) or not board_id.strip():
            raise CalibrationError(f"a calibration needs a non-empty board id, not {board_id!r}")
        try:
            a = np.array(A, dtype=float)
            off = np.array(b, dtype=float)
        except (TypeError, ValueError):
            raise bad("A and b must be numbers") from None
        if a.shape != (3, 3) or off.shape != (3,):
            raise bad(f"A must be 3x3 and b three numbers, not shapes {a.shape} and {off.shape}")
        if not (np.isfinite(a).all() and np.isfinite(off).all()):
            raise bad("A and b must be finite")
        if np.linalg.cond(a) > 1e12:
            raise bad("A is singular, so the board could not invert it")
        a_inv = np.linalg.inv(a)
        if not isinstance(quality, Mapping):
            raise bad(f"quality must be a mapping, not {type(quality).__name__}")
        try:
            q = json.dumps(dict(quality), allow_nan=False, default=_json_default)
        except (TypeError, ValueError) as exc:
            raise bad(f"quality is not JSON ({exc})") from None
        with transaction(self._conn, self.path, f"the calibration of board {board_id}"):
            cur = self._conn.execute(
                "INSERT INTO calibrations (board_id, created_utc, soft_iron, hard_iron_ut, soft_iron_inv,"
                " quality) VALUES (?, ?, ?, ?, ?, ?)",
                (board_id, created_utc or utc_now(), *(json.dumps(v.tolist()) for v in (a, off, a_inv)), q),
            )
            return _rowid(cur)

    def calibrations(self, board_id: str | None = None) -> list[Calibration]:
        """Stored calibrations, newest first (by created_utc, then id); only board_id's when given."""
        sql = (
            "SELECT id, board_id, created_utc, soft_iron, hard_iron_ut, soft_iron_inv, quality"
            " FROM calibrations"
        )
        args: tuple = ()
        if board_id is not None:
            sql += " WHERE board_id = ?"
            args = (board_id,)
        rows = self._conn.execute(sql + " ORDER BY created_utc DESC, id DESC", args).fetchall()
        return [
            Calibration(
                cid,
                board,
                when,
                np.array(json.loads(a)),
                np.array(json.loads(off)),
                np.array(json.loads(a_inv)),
                json.loads(q),
            )
            for cid, board, when, a, off, a_inv, q in rows
        ]


def node_meta(source: str, hello: dict, protocol_version: int, plan_name: str, site: str | None) -> dict:
    """The metadata of a survey a node measures (create_or_resume_survey's meta): where it came from, the
    board's HELLO, the protocol, the plan file and the site."""
    return {
        "source": source,
        "board_id": hello["board_id"],
        "fw_version": hello["fw_version"],
        "protocol_version": protocol_version,
        "plan_name": plan_name,
        "site": site,
    }


# ---------------------------------------------------------------------------------------- point rows


@dataclass
class _Rows:
    """A point record as the rows of its tables (without the point id), in the survey's anchor order."""

    point: tuple  # (seq, kind, x, y, heading_deg, t_ms, node_seq, location, split)
    rssi: list[tuple]  # (anchor_id, n_heard, mean_dbm | None, spread_db | None), every survey anchor
    rssi_samples: list[tuple]  # (anchor_id, idx, dbm)
    mag: tuple | None  # (n_valid, gain_code, bx, by, bz, sx, sy, sz, overflow, calibrated, world_frame)
    mag_samples: list[tuple]  # (idx, x, y, z)


def _point_rows(points: Iterable[PointRecord], anchor_ids: list[int]) -> list[_Rows]:
    """The rows of each record, checked against the survey's anchors (FingerprintError naming the point)."""
    known = set(anchor_ids)
    none3 = (None, None, None)
    out = []
    for p in points:
        if not isinstance(p, PointRecord):
            raise TypeError(f"the store takes PointRecord records, not {type(p).__name__}")
        for what, v in (("seq", p.seq), ("node_seq", p.node_seq), ("t_ms", p.t_ms)):
            if v is not None and v > SQLITE_INT_MAX:
                raise FingerprintError(
                    f"point {p.seq}: {what} {v} is above {SQLITE_INT_MAX}, SQLite's largest integer"
                )
        by_id = {}
        for r in p.rssi:
            if r.anchor_id not in known:
                raise FingerprintError(
                    f"fingerprint for point {p.seq}: anchor {r.anchor_id} is not one of the survey's anchors "
                    f"{anchor_ids}"
                )
            if r.anchor_id in by_id:
                raise FingerprintError(f"fingerprint for point {p.seq}: anchor {r.anchor_id} appears twice")
            by_id[r.anchor_id] = r
        rssi, samples = [], []
        for aid in anchor_ids:  # an anchor not reported was not heard: n = 0, no mean, no made-up value
            r = by_id.get(aid)
            if r is None or not r.n_heard:
                rssi.append((aid, 0, None, None))
            else:
                rssi.append((aid, r.n_heard, r.mean_dbm, r.spread_db))
                samples += [(aid, i, v) for i, v in enumerate(r.samples)]
        m, mag, mag_samples = p.mag, None, []
        if m is not None:
            mean = none3 if m.mean_ut is None else m.mean_ut
            spread = none3 if m.mean_ut is None or m.spread_ut is None else m.spread_ut
            flags = (int(m.overflow), int(m.calibrated), int(m.world_frame))
            mag = (m.n_valid, m.gain_code, *mean, *spread, *flags)
            mag_samples = [(i, *s) for i, s in enumerate(m.raw)]
        node_seq = p.seq if p.node_seq is None else p.node_seq
        point = (p.seq, p.kind, p.x, p.y, p.heading_deg, p.t_ms, node_seq, p.location, p.split)
        out.append(_Rows(point, rssi, samples, mag, mag_samples))
    return out


# ------------------------------------------------------------------------------------------- helpers


def _locations(seqs: list[int], labels: list[str | None]) -> np.ndarray:
    """Location labels with each NULL replaced by "p<seq>", prefixed with "_" until no stored label clashes."""
    given = {v for v in labels if v is not None}
    prefix = "p"
    while any(f"{prefix}{s}" in given for s, v in zip(seqs, labels, strict=True) if v is None):
        prefix = "_" + prefix
    return np.array(
        [f"{prefix}{s}" if v is None else v for s, v in zip(seqs, labels, strict=True)], dtype=str
    )


def _floats(rows, shape) -> np.ndarray:
    """Query values as a float array of shape; NULL (None) becomes NaN."""
    return np.array(rows, dtype=float).reshape(shape) if len(rows) else np.zeros(shape)


def _json_default(o):
    """numpy scalars and arrays in a calibration's quality become plain JSON numbers and lists."""
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"{type(o).__name__} is not JSON serializable")


def _survey_rows(
    name, plan_sha256, anchors: Iterable, meta: Mapping, need_anchor: bool = True
) -> list[tuple]:
    """Check a new survey's name, plan identity, anchors and meta; the anchors as (id, x, y, z) rows."""
    unknown = set(meta) - set(META_FIELDS)
    if unknown:
        raise TypeError(f"unknown survey fields {sorted(unknown)}; known: {', '.join(META_FIELDS)}")
    if not isinstance(name, str) or not name.strip():
        raise StoreError("a survey needs a non-empty name")
    if not (
        isinstance(plan_sha256, str)
        and len(plan_sha256) == 64
        and all(c in "0123456789abcdef" for c in plan_sha256)
    ):
        raise ValueError(f"plan_sha256 must be 64 lower-case hex digits, not {plan_sha256!r}")
    rows = [_anchor_row(a) for a in anchors]
    ids = [r[0] for r in rows]
    if need_anchor and not rows:
        raise StoreError(f"survey '{name}' needs at least one anchor")
    if len(set(ids)) != len(ids):
        raise StoreError(f"survey '{name}' lists an anchor twice: {ids}")
    for aid in ids:
        if not 0 <= aid <= ANCHOR_ID_MAX:
            raise StoreError(f"survey '{name}': anchor id {aid} is not one of 0..{ANCHOR_ID_MAX}")
    return rows


def _insert_survey(c: sqlite3.Connection, name: str, plan_sha256: str, rows: list[tuple], meta) -> int:
    """Insert a survey row and its anchors inside the caller's transaction; returns the survey id."""
    cur = c.execute(
        "INSERT INTO surveys (name, created_utc, plan_sha256, plan_name, source, site, board_id,"
        " fw_version, protocol_version, notes) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
        (
            name,
            utc_now(),
            plan_sha256,
            *(
                meta.get(k)
                for k in (
                    "plan_name",
                    "source",
                    "site",
                    "board_id",
                    "fw_version",
                    "protocol_version",
                    "notes",
                )
            ),
        ),
    )
    sid = _rowid(cur)
    c.executemany(
        "INSERT INTO anchors (survey_id, anchor_id, ordinal, x, y, z) VALUES (?, ?, ?, ?, ?, ?)",
        [(sid, aid, i, x, y, z) for i, (aid, x, y, z) in enumerate(rows)],
    )
    return sid


def _anchor_row(a) -> tuple:
    """(id, x, y, z) of an anchor given as an id, a mapping or an object with id (and x, y, z)."""
    if isinstance(a, numbers.Integral) and not isinstance(a, bool):
        return (int(a), None, None, None)
    values = {k: (a.get(k) if isinstance(a, Mapping) else getattr(a, k, None)) for k in ("id", "x", "y", "z")}
    aid = values["id"]
    if isinstance(aid, bool) or not isinstance(aid, numbers.Integral):
        raise ValueError(f"an anchor needs an integer id, got {a!r}")
    xyz = tuple(None if (v := values[k]) is None else float(v) for k in ("x", "y", "z"))
    return (int(aid), *xyz)


def _rowid(cur: sqlite3.Cursor) -> int:
    assert cur.lastrowid is not None  # set by every INSERT
    return cur.lastrowid
