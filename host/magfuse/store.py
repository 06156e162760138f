"""The fingerprint store: one SQLite file holds surveys, their points and every raw sample (docs/store.md).

    >>> with Store.open("survey.sqlite") as st:
    ...     sid = st.create_or_resume_survey("lab-1", plan.sha256, scn.anchors, plan_name="lab-plan",
    ...                                      source="sim:lab seed 0")
    ...     for p in plan.points:
    ...         if p.seq not in st.done_seqs(sid):
    ...             st.add_point(sid, p.seq, p.kind, p.x, p.y, p.heading_deg, fingerprint)
    >>> table = Store.open("survey.sqlite", create=False).load_survey("lab-1")
    >>> table.rssi_mean.shape, table.mag_ut.shape          # (N, A) dBm and (N, 3) uT, NaN where missing

Each point is stored in one transaction (WAL journal, synchronous=FULL), so a point is either complete or
absent, even if the process is killed or the power fails; a re-run asks done_seqs() and carries on. The
schema's version is the database's PRAGMA user_version; any other version is refused with a clear message.

Points of a third-party dataset (phone scans, no wire message) go in through import_survey / add_points
as ImportedPoint records, a whole survey in one transaction; magnetometer calibrations of a board are kept
in the calibrations table (add_calibration, calibrations).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import numbers
import os
import sqlite3
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from magfuse.errors import UserError

SCHEMA_VERSION = 1
APPLICATION_ID = 0x4D474653  # "MGFS" in the SQLite header: this file is a magfuse fingerprint store
KINDS = ("grid", "test")
MAG_OVERFLOW = -4096  # HMC5883L data register value on ADC over/underflow (datasheet, "Data Output X")
META_FIELDS = ("source", "board_id", "fw_version", "protocol_version", "plan_name", "site", "notes")

_SCHEMA = (
    """CREATE TABLE meta (
        key TEXT PRIMARY KEY,
        value TEXT NOT NULL
    ) WITHOUT ROWID""",
    """CREATE TABLE surveys (
        id INTEGER PRIMARY KEY,
        name TEXT NOT NULL UNIQUE,
        created_utc TEXT NOT NULL,
        plan_sha256 TEXT NOT NULL,
        plan_name TEXT,
        source TEXT,
        site TEXT,
        board_id TEXT,
        fw_version TEXT,
        protocol_version INTEGER,
        notes TEXT
    )""",
    """CREATE TABLE anchors (
        survey_id INTEGER NOT NULL REFERENCES surveys(id) ON DELETE CASCADE,
        anchor_id INTEGER NOT NULL,
        ordinal INTEGER NOT NULL,
        x REAL,
        y REAL,
        z REAL,
        PRIMARY KEY (survey_id, anchor_id),
        UNIQUE (survey_id, ordinal)
    ) WITHOUT ROWID""",
    """CREATE TABLE points (
        id INTEGER PRIMARY KEY,
        survey_id INTEGER NOT NULL REFERENCES surveys(id) ON DELETE CASCADE,
        seq INTEGER NOT NULL CHECK (seq >= 0),
        kind TEXT NOT NULL CHECK (kind IN ('grid', 'test')),
        x REAL NOT NULL,
        y REAL NOT NULL,
        heading_deg REAL,
        collected_utc TEXT NOT NULL,
        t_ms INTEGER NOT NULL,
        node_seq INTEGER NOT NULL,
        location TEXT CHECK (location IS NULL OR length(location) > 0),
        split TEXT CHECK (split IS NULL OR length(split) > 0),
        UNIQUE (survey_id, seq)
    )""",
    """CREATE TABLE rssi (
        point_id INTEGER NOT NULL REFERENCES points(id) ON DELETE CASCADE,
        anchor_id INTEGER NOT NULL,
        n_heard INTEGER NOT NULL CHECK (n_heard >= 0),
        mean_dbm REAL,
        spread_db REAL,
        PRIMARY KEY (point_id, anchor_id),
        CHECK ((n_heard = 0) = (mean_dbm IS NULL)),
        CHECK (n_heard > 0 OR spread_db IS NULL)
    ) WITHOUT ROWID""",
    """CREATE TABLE rssi_samples (
        point_id INTEGER NOT NULL,
        anchor_id INTEGER NOT NULL,
        idx INTEGER NOT NULL CHECK (idx >= 0),
        dbm INTEGER NOT NULL,
        PRIMARY KEY (point_id, anchor_id, idx),
        FOREIGN KEY (point_id, anchor_id) REFERENCES rssi(point_id, anchor_id) ON DELETE CASCADE
    ) WITHOUT ROWID""",
    """CREATE TABLE mag (
        point_id INTEGER PRIMARY KEY REFERENCES points(id) ON DELETE CASCADE,
        n_valid INTEGER NOT NULL CHECK (n_valid >= 0),
        gain_code INTEGER CHECK (gain_code BETWEEN 0 AND 7),
        bx_ut REAL,
        by_ut REAL,
        bz_ut REAL,
        sx_ut REAL,
        sy_ut REAL,
        sz_ut REAL,
        overflow INTEGER NOT NULL CHECK (overflow IN (0, 1)),
        calibrated INTEGER NOT NULL CHECK (calibrated IN (0, 1)),
        world_frame INTEGER NOT NULL CHECK (world_frame IN (0, 1)),
        CHECK ((n_valid = 0) = (bx_ut IS NULL)),
        CHECK ((bx_ut IS NULL) = (by_ut IS NULL) AND (bx_ut IS NULL) = (bz_ut IS NULL)),
        CHECK (bx_ut IS NOT NULL OR sx_ut IS NULL),
        CHECK ((sx_ut IS NULL) = (sy_ut IS NULL) AND (sx_ut IS NULL) = (sz_ut IS NULL))
    )""",
    """CREATE TABLE mag_samples (
        point_id INTEGER NOT NULL REFERENCES mag(point_id) ON DELETE CASCADE,
        idx INTEGER NOT NULL CHECK (idx >= 0),
        x INTEGER NOT NULL,
        y INTEGER NOT NULL,
        z INTEGER NOT NULL,
        PRIMARY KEY (point_id, idx)
    ) WITHOUT ROWID""",
    """CREATE TABLE calibrations (
        id INTEGER PRIMARY KEY,
        board_id TEXT NOT NULL CHECK (length(board_id) > 0),
        created_utc TEXT NOT NULL,
        soft_iron TEXT NOT NULL,
        hard_iron_ut TEXT NOT NULL,
        soft_iron_inv TEXT NOT NULL,
        quality TEXT NOT NULL
    )""",
    "CREATE INDEX calibrations_board ON calibrations (board_id, created_utc)",
)


# ---------------------------------------------------------------------------------------- exceptions


class StoreError(UserError):
    """A store that cannot be opened or written as asked; one sentence naming the file."""


class SchemaVersionError(StoreError):
    """The database was written by another version of the store schema."""


class SurveyMismatchError(StoreError):
    """Resuming a survey with another plan, other anchors or another board than it was begun with."""


class DuplicatePointError(StoreError):
    """This survey already holds a point with that seq; a point is never stored twice."""

    def __init__(self, message: str, survey_id: int, seq: int):
        super().__init__(message)
        self.survey_id = survey_id
        self.seq = seq


class FingerprintError(StoreError):
    """A FINGERPRINT that is not self-consistent (counts, samples, means) or names an unknown anchor."""


class CalibrationError(StoreError):
    """A magnetometer calibration that cannot be stored: wrong shapes, non-finite values, a singular A."""


# ------------------------------------------------------------------------------------------- records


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
class ImportedPoint:
    """A point of a third-party dataset, in store units (dBm, dB, uT), for import_survey and add_points.

    Unlike a FINGERPRINT it carries no wire rounding, no HMC5883L gain and no raw counts: a phone's
    magnetometer is stored as its mean (and spread, when known) with gain_code NULL. rssi_dbm holds the
    anchors that were heard; every other anchor of the survey is stored as not heard. Each heard anchor
    counts rssi_n readings, or len(rssi_samples[id]) when its integer dBm readings are given.
    """

    seq: int
    kind: str
    x: float
    y: float
    heading_deg: float | None = None
    rssi_dbm: Mapping[int, float] = field(default_factory=dict)  # anchor id -> mean dBm, heard ones only
    rssi_n: int = 1  # readings behind each mean when rssi_samples does not list them
    rssi_spread_db: Mapping[int, float] | None = None  # anchor id -> spread, dB; None: unknown (NULL)
    rssi_samples: Mapping[int, Sequence[int]] | None = None  # anchor id -> integer dBm readings
    mag_ut: tuple[float, float, float] | None = None  # mean field, uT; None: no magnetometer reading
    mag_n: int = 1  # readings behind mag_ut
    mag_spread_ut: tuple[float, float, float] | None = None  # None: unknown (NULL)
    t_ms: int = 0  # how long the point was sampled, ms (0: a single scan, or unknown)
    location: str | None = None
    split: str | None = None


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
        self._conn = _connect(self.path, create)

    @classmethod
    def open(cls, path: str | os.PathLike, create: bool = True) -> Store:
        """Open (and with create, make) the store at path; a foreign or other-version file is refused."""
        return cls(path, create)

    def close(self) -> None:
        self._conn.close()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def journal_mode(self) -> str:
        return self._conn.execute("PRAGMA journal_mode").fetchone()[0]

    # ------------------------------------------------------------------------------------- surveys

    def create_or_resume_survey(self, name: str, plan_sha256: str, anchors: Iterable, **meta) -> int:
        """The id of survey `name`: created if new, resumed if it exists with the same plan and anchors.

        anchors: anchor ids, or objects/mappings with id and optionally x, y, z (e.g. scenario.anchors).
        meta: any of META_FIELDS. A different plan, anchor list or board_id under an existing name is a
        SurveyMismatchError; other meta of an existing survey is kept as first written.
        """
        rows = _survey_rows(name, plan_sha256, anchors, meta)
        c = self._conn
        with _transaction(c, self.path):
            old = c.execute(
                "SELECT id, plan_sha256, board_id FROM surveys WHERE name = ?", (name,)
            ).fetchone()
            if old is not None:
                sid, old_sha, old_board = old
                self._check_resume(name, sid, old_sha, old_board, plan_sha256, rows, meta.get("board_id"))
                return sid
            return _insert_survey(c, name, plan_sha256, rows, meta)

    def import_survey(
        self, name: str, plan_sha256: str, anchors: Iterable, points: Iterable[ImportedPoint], **meta
    ) -> int:
        """Create survey `name` with all its points (ImportedPoint) in ONE transaction; returns its id.

        For datasets rather than live surveys: every point is checked before anything is written, and a
        failure (a bad point, a killed process) leaves no trace of the survey. A survey of that name that
        already exists is a StoreError; nothing is merged into it.
        """
        rows = _survey_rows(name, plan_sha256, anchors, meta)
        anchor_ids = [r[0] for r in rows]
        decoded = _decode_imported(points, anchor_ids)
        c = self._conn
        with _transaction(c, self.path, f"survey '{name}'"):
            if c.execute("SELECT 1 FROM surveys WHERE name = ?", (name,)).fetchone():
                raise StoreError(
                    f"{self.path} already holds a survey named '{name}'; import under another --survey name"
                )
            sid = _insert_survey(c, name, plan_sha256, rows, meta)
            self._insert_imported(sid, decoded)
        return sid

    def add_points(self, survey_id: int, points: Iterable[ImportedPoint]) -> int:
        """Store many ImportedPoints in one transaction (all or none); returns how many were stored.

        DuplicatePointError if any seq is stored already or repeats; the survey is then unchanged.
        """
        anchor_ids = self._anchor_ids(survey_id)
        decoded = _decode_imported(points, anchor_ids)
        with _transaction(self._conn, self.path, f"points of survey {survey_id}"):
            self._insert_imported(survey_id, decoded)
        return len(decoded)

    def _insert_imported(self, sid: int, decoded: list[_Imported]) -> None:
        """Insert checked points inside the caller's transaction."""
        c = self._conn
        seqs = [d.point[0] for d in decoded]
        have = self.done_seqs(sid)
        seen: set[int] = set()
        for seq in seqs:
            if seq in have or seq in seen:
                raise DuplicatePointError(
                    f"survey {sid} in {self.path} already holds point seq {seq}; it is not stored twice",
                    sid,
                    seq,
                )
            seen.add(seq)
        when = _utc_now()
        next_id = (c.execute("SELECT coalesce(max(id), 0) FROM points").fetchone()[0]) + 1
        pts, rssi, samples, mag = [], [], [], []
        for pid, d in enumerate(decoded, start=next_id):
            pts.append((pid, sid, *d.point[:5], when, *d.point[5:]))
            rssi += [(pid, *r) for r in d.rssi]
            samples += [(pid, *r) for r in d.rssi_samples]
            if d.mag is not None:
                mag.append((pid, *d.mag))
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
            " calibrated, world_frame) VALUES (?, ?, NULL, ?, ?, ?, ?, ?, ?, 0, 0, 0)",
            mag,
        )

    def _anchor_ids(self, survey_id: int) -> list[int]:
        ids = [
            a
            for (a,) in self._conn.execute(
                "SELECT anchor_id FROM anchors WHERE survey_id = ? ORDER BY ordinal", (survey_id,)
            )
        ]
        if not ids:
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

    # -------------------------------------------------------------------------------------- points

    def done_seqs(self, survey_id: int) -> set[int]:
        """The plan seqs this survey already holds (each one complete)."""
        return {s for (s,) in self._conn.execute("SELECT seq FROM points WHERE survey_id = ?", (survey_id,))}

    def add_point(
        self,
        survey_id: int,
        seq: int,
        kind: str,
        x: float,
        y: float,
        heading_deg: float | None,
        fingerprint: Mapping,
        *,
        collected_utc: str | None = None,
        location: str | None = None,
        split: str | None = None,
    ) -> int:
        """Store one surveyed point and all its samples in one transaction; returns the point's row id.

        fingerprint is the decoded FINGERPRINT message (docs/store.md, "What add_point takes"). Anchors of
        the survey that the fingerprint omits are stored as not heard. DuplicatePointError if seq is
        already stored, FingerprintError if the fingerprint is inconsistent; neither stores anything.
        location: a label shared by repeated scans of one physical location (None: the point is its own
        location); split: the dataset's own split label, if any.
        """
        seq = _int(seq, "seq", ValueError)
        if seq < 0:
            raise ValueError(f"seq must be >= 0, not {seq}")
        if kind not in KINDS:
            raise ValueError(f"kind must be grid or test, not {kind!r}")
        x, y = _finite(x, "x"), _finite(y, "y")
        heading = None if heading_deg is None else _finite(heading_deg, "heading_deg")
        location, split = _label(location, "location", ValueError), _label(split, "split", ValueError)
        c = self._conn
        anchor_ids = self._anchor_ids(survey_id)
        fp = _decode_fingerprint(fingerprint, anchor_ids, seq)
        when = collected_utc or _utc_now()
        with _transaction(c, self.path, f"point {seq}"):
            if c.execute("SELECT 1 FROM points WHERE survey_id = ? AND seq = ?", (survey_id, seq)).fetchone():
                raise DuplicatePointError(
                    f"survey {survey_id} in {self.path} already holds point seq {seq}; it is not stored twice",
                    survey_id,
                    seq,
                )
            pid = _rowid(
                c.execute(
                    "INSERT INTO points (survey_id, seq, kind, x, y, heading_deg, collected_utc, t_ms, node_seq,"
                    " location, split) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    (survey_id, seq, kind, x, y, heading, when, fp.t_ms, fp.node_seq, location, split),
                )
            )
            c.executemany(
                "INSERT INTO rssi (point_id, anchor_id, n_heard, mean_dbm, spread_db) VALUES (?, ?, ?, ?, ?)",
                [(pid, *r) for r in fp.rssi],
            )
            c.executemany(
                "INSERT INTO rssi_samples (point_id, anchor_id, idx, dbm) VALUES (?, ?, ?, ?)",
                [(pid, *r) for r in fp.rssi_samples],
            )
            if fp.mag is not None:
                c.execute(
                    "INSERT INTO mag (point_id, n_valid, gain_code, bx_ut, by_ut, bz_ut, sx_ut, sy_ut,"
                    " sz_ut, overflow, calibrated, world_frame) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    (pid, *fp.mag),
                )
                c.executemany(
                    "INSERT INTO mag_samples (point_id, idx, x, y, z) VALUES (?, ?, ?, ?, ?)",
                    [(pid, *r) for r in fp.mag_samples],
                )
        return pid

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

    # -------------------------------------------------------------------------------------- export

    def export_csv(self, survey: int | str, out: str | os.PathLike, samples: bool = False) -> int:
        """Write the survey as CSV (docs/store.md, "CSV export"), atomically; returns the rows written."""
        from magfuse.atomic import atomic_write

        t = self.load_survey(survey, samples=samples)
        with atomic_write(out, newline="") as f:
            w = csv.writer(f, lineterminator="\n")
            rows = _sample_rows(t) if samples else _point_rows(t)
            w.writerow(next(rows))  # the header
            count = 0
            for r in rows:
                w.writerow(r)
                count += 1
        return count

    # -------------------------------------------------------------------------------- calibrations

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
        with _transaction(self._conn, self.path, f"the calibration of board {board_id}"):
            cur = self._conn.execute(
                "INSERT INTO calibrations (board_id, created_utc, soft_iron, hard_iron_ut, soft_iron_inv,"
                " quality) VALUES (?, ?, ?, ?, ?, ?)",
                (board_id, created_utc or _utc_now(), *(json.dumps(v.tolist()) for v in (a, off, a_inv)), q),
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


# ------------------------------------------------------------------------------------------- CSV rows


def _cell(v) -> str:
    """A CSV cell: empty for a missing value, shortest round-trip text for a float."""
    if v is None:
        return ""
    if isinstance(v, (float, np.floating)):
        return "" if math.isnan(v) else repr(float(v))
    return str(v)


def _label_columns(t: SurveyTable) -> tuple[bool, bool]:
    """Whether the CSV has a location and a split column: only when some point has a stored label."""
    return bool(t.has_location.any()), bool((t.split != "").any())


def _label_cells(t: SurveyTable, i: int, with_location: bool, with_split: bool) -> list[str]:
    cells = [str(t.location[i]) if t.has_location[i] else ""] if with_location else []
    return cells + ([str(t.split[i])] if with_split else [])


def _point_rows(t: SurveyTable):
    wl, ws = _label_columns(t)
    labels = ["location"] * wl + ["split"] * ws
    yield [
        "seq",
        "kind",
        "x",
        "y",
        "heading_deg",
        *(f"rssi_{a}" for a in t.anchor_ids),
        "bx",
        "by",
        "bz",
        *labels,
    ]
    for i in range(len(t)):
        yield [
            _cell(int(t.seq[i])),
            str(t.kind[i]),
            _cell(t.xy[i, 0]),
            _cell(t.xy[i, 1]),
            _cell(t.heading_deg[i]),
            *(_cell(v) for v in t.rssi_mean[i]),
            *(_cell(v) for v in t.mag_ut[i]),
            *_label_cells(t, i, wl, ws),
        ]


def _sample_rows(t: SurveyTable):
    assert t.rssi_samples is not None and t.mag_counts is not None
    wl, ws = _label_columns(t)
    yield [
        "seq",
        "kind",
        "x",
        "y",
        "heading_deg",
        "sample",
        *(f"rssi_{a}" for a in t.anchor_ids),
        "gain",
        "mx",
        "my",
        "mz",
        *(["location"] * wl + ["split"] * ws),
    ]
    for i in range(len(t)):
        k_rssi = int(t.rssi_n[i].max(initial=0))
        k_mag = int((~np.isnan(t.mag_counts[i, :, 0])).sum())
        gain = "" if t.mag_gain[i] < 0 else str(int(t.mag_gain[i]))
        head = [
            _cell(int(t.seq[i])),
            str(t.kind[i]),
            _cell(t.xy[i, 0]),
            _cell(t.xy[i, 1]),
            _cell(t.heading_deg[i]),
        ]
        for k in range(max(k_rssi, k_mag, 1)):
            rssi = [
                _int_cell(t.rssi_samples[i, j, k]) if k < t.rssi_samples.shape[2] else ""
                for j in range(len(t.anchor_ids))
            ]
            counts = [_int_cell(v) for v in t.mag_counts[i, k]] if k < k_mag else ["", "", ""]
            yield [*head, str(k), *rssi, gain, *counts, *_label_cells(t, i, wl, ws)]


def _int_cell(v) -> str:
    return "" if math.isnan(v) else str(int(v))


# ------------------------------------------------------------------------------- fingerprint decoding


@dataclass
class _Decoded:
    node_seq: int
    t_ms: int
    rssi: list[tuple]  # (anchor_id, n_heard, mean_dbm | None, spread_db | None), in survey anchor order
    rssi_samples: list[tuple]  # (anchor_id, idx, dbm)
    mag: tuple | None  # the mag row after point_id
    mag_samples: list[tuple]  # (idx, x, y, z)


def _decode_fingerprint(fp: Mapping, anchor_ids: list[int], seq: int) -> _Decoded:
    """Check a decoded FINGERPRINT and turn it into rows; wire units (0.1 dB, nT) become dBm, dB and uT."""
    where = f"fingerprint for point {seq}"

    def bad(msg: str):
        return FingerprintError(f"{where}: {msg}")

    if not isinstance(fp, Mapping):
        raise bad(f"expected a mapping, got {type(fp).__name__}")
    for key in ("point_seq", "t_ms", "anchors", "mag"):
        if key not in fp:
            raise bad(f"'{key}' is missing")
    node_seq = _int(fp["point_seq"], "point_seq", bad)
    t_ms = _int(fp["t_ms"], "t_ms", bad)
    by_id: dict[int, tuple] = {}
    samples: list[tuple] = []
    for a in fp["anchors"]:
        aid = _int(_get(a, "id", bad), "anchor id", bad)
        if aid not in anchor_ids:
            raise bad(f"anchor {aid} is not one of the survey's anchors {anchor_ids}")
        if aid in by_id:
            raise bad(f"anchor {aid} appears twice")
        n = _int(_get(a, "n", bad), f"anchor {aid} n", bad)
        dbm = [_int(s, f"anchor {aid} sample", bad) for s in _get(a, "samples", bad)]
        mean = _get(a, "mean_ddbm", bad)
        spread = a.get("spread_ddb")
        if n < 0 or n != len(dbm):
            raise bad(f"anchor {aid} has n = {n} but {len(dbm)} samples")
        if (n == 0) != (mean is None):
            raise bad(f"anchor {aid} has n = {n} and mean_ddbm {mean}; a mean exists exactly when n > 0")
        if n == 0:
            by_id[aid] = (aid, 0, None, None)
        else:
            if spread is None:
                raise bad(f"anchor {aid} was heard but has no spread_ddb")
            by_id[aid] = (
                aid,
                n,
                _int(mean, f"anchor {aid} mean_ddbm", bad) / 10,
                _int(spread, f"anchor {aid} spread_ddb", bad) / 10,
            )
            samples += [(aid, i, v) for i, v in enumerate(dbm)]
    # an anchor of the survey that the node did not report was not heard: n = 0, no mean, no made-up value
    rssi = [by_id.get(aid, (aid, 0, None, None)) for aid in anchor_ids]
    mag_row, mag_samples = None, []
    m = fp["mag"]
    if m is not None:
        if not isinstance(m, Mapping):
            raise bad(f"mag must be a mapping or None, got {type(m).__name__}")
        nv = _int(_get(m, "n", bad), "mag n", bad)
        gain = _int(_get(m, "gain", bad), "mag gain", bad)
        if not 0 <= gain <= 7:
            raise bad(f"mag gain code {gain} is outside 0..7 (HMC5883L CRB GN bits)")
        raw = [
            tuple(_int(v, "mag raw count", bad) for v in _vec3(s, "mag raw sample", bad))
            for s in _get(m, "raw", bad)
        ]
        if nv < 0 or nv > len(raw):
            raise bad(f"mag n = {nv} but only {len(raw)} raw samples")
        mean = _get(m, "mean_nt", bad)
        if (nv == 0) != (mean is None):
            raise bad(f"mag has n = {nv} and mean_nt {mean}; a mean exists exactly when n > 0")
        if mean is None:
            mean_ut = spread_ut = (None, None, None)
        else:
            mean_ut = tuple(_int(v, "mag mean_nt", bad) / 1000 for v in _vec3(mean, "mag mean_nt", bad))
            spread_ut = tuple(
                _int(v, "mag spread_nt", bad) / 1000
                for v in _vec3(_get(m, "spread_nt", bad), "mag spread_nt", bad)
            )
        flags = tuple(
            _flag(_get(m, k, bad), f"mag {k}", bad) for k in ("overflow", "calibrated", "world_frame")
        )
        mag_row = (nv, gain, *mean_ut, *spread_ut, *flags)
        mag_samples = [(i, *s) for i, s in enumerate(raw)]
    return _Decoded(node_seq, t_ms, rssi, samples, mag_row, mag_samples)


@dataclass
class _Imported:
    point: tuple  # (seq, kind, x, y, heading_deg, t_ms, node_seq, location, split)
    rssi: list[tuple]  # (anchor_id, n_heard, mean_dbm | None, spread_db | None), in survey anchor order
    rssi_samples: list[tuple]  # (anchor_id, idx, dbm)
    mag: tuple | None  # (n_valid, bx, by, bz, sx, sy, sz) in uT, spreads None when unknown


def _decode_imported(points: Iterable[ImportedPoint], anchor_ids: list[int]) -> list[_Imported]:
    """Check every ImportedPoint and turn it into rows; the first problem is a FingerprintError."""
    known = set(anchor_ids)
    out = []
    for p in points:
        if not isinstance(p, ImportedPoint):
            raise TypeError(
                f"add_points and import_survey take ImportedPoint records, not {type(p).__name__}"
            )
        seq = p.seq

        def bad(msg: str, seq=seq):
            return FingerprintError(f"imported point {seq}: {msg}")

        seq = _int(seq, "seq", bad)
        if seq < 0:
            raise bad("seq must be >= 0")
        if p.kind not in KINDS:
            raise bad(f"kind must be grid or test, not {p.kind!r}")
        x, y = _finite_or(p.x, "x", bad), _finite_or(p.y, "y", bad)
        heading = None if p.heading_deg is None else _finite_or(p.heading_deg, "heading_deg", bad)
        t_ms = _int(p.t_ms, "t_ms", bad)
        if t_ms < 0:
            raise bad(f"t_ms must be >= 0, not {t_ms}")
        n_default = _int(p.rssi_n, "rssi_n", bad)
        if n_default < 1:
            raise bad(f"rssi_n must be >= 1, not {n_default}")
        heard = {}
        for aid, mean in p.rssi_dbm.items():
            aid = _int(aid, "anchor id", bad)
            if aid not in known:
                raise bad(f"anchor {aid} is not one of the survey's anchors {anchor_ids}")
            heard[aid] = _finite_or(mean, f"anchor {aid} mean RSSI", bad)
        spreads = {}
        for aid, v in (p.rssi_spread_db or {}).items():
            if aid not in heard:
                raise bad(f"anchor {aid} has a spread but no mean RSSI")
            spreads[aid] = _finite_or(v, f"anchor {aid} spread", bad)
            if spreads[aid] < 0:
                raise bad(f"anchor {aid} has a negative spread {v}")
        samples, counts = [], {}
        for aid, dbm in (p.rssi_samples or {}).items():
            if aid not in heard:
                raise bad(f"anchor {aid} has samples but no mean RSSI")
            vals = [_int(v, f"anchor {aid} sample", bad) for v in dbm]
            if not vals:
                raise bad(f"anchor {aid} was heard but its sample list is empty")
            counts[aid] = len(vals)
            samples += [(aid, i, v) for i, v in enumerate(vals)]
        rssi = [
            (aid, counts.get(aid, n_default), heard[aid], spreads.get(aid))
            if aid in heard
            else (aid, 0, None, None)
            for aid in anchor_ids
        ]
        mag = None
        if p.mag_ut is not None:
            mean = tuple(_finite_or(v, "mag_ut", bad) for v in _vec3(p.mag_ut, "mag_ut", bad))
            nv = _int(p.mag_n, "mag_n", bad)
            if nv < 1:
                raise bad(f"mag_n must be >= 1 with a mean field, not {nv}")
            if p.mag_spread_ut is None:
                spread: tuple = (None, None, None)
            else:
                spread = tuple(
                    _finite_or(v, "mag_spread_ut", bad) for v in _vec3(p.mag_spread_ut, "mag_spread_ut", bad)
                )
                if min(spread) < 0:
                    raise bad(f"mag_spread_ut must not be negative, not {p.mag_spread_ut}")
            mag = (nv, *mean, *spread)
        elif p.mag_spread_ut is not None:
            raise bad("mag_spread_ut is given without mag_ut")
        location = _label(p.location, "location", bad)
        split = _label(p.split, "split", bad)
        out.append(_Imported((seq, p.kind, x, y, heading, t_ms, seq, location, split), rssi, samples, mag))
    return out


def _label(v, what: str, bad):
    """A location or split label: None, or a non-empty string."""
    if v is None:
        return None
    if not isinstance(v, str) or not v.strip():
        raise bad(f"{what} must be a non-empty string or None, not {v!r}")
    return v


def _finite_or(v, what: str, bad) -> float:
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise bad(f"{what} must be a number, not {v!r}") from None
    if not math.isfinite(f):
        raise bad(f"{what} must be finite, not {v!r}")
    return f


def _get(m, key, bad):
    if not isinstance(m, Mapping):
        raise bad(f"expected a mapping with '{key}', got {type(m).__name__}")
    if key not in m:
        raise bad(f"'{key}' is missing")
    return m[key]


def _int(v, what: str, bad) -> int:
    if isinstance(v, bool) or not isinstance(v, numbers.Integral):
        raise bad(f"{what} must be an integer, not {v!r}")
    return int(v)


def _flag(v, what: str, bad) -> int:
    if isinstance(v, (bool, np.bool_)) or (isinstance(v, numbers.Integral) and v in (0, 1)):
        return int(bool(v))
    raise bad(f"{what} must be true or false, not {v!r}")


def _vec3(v, what: str, bad) -> tuple:
    try:
        t = tuple(v)
    except TypeError:
        raise bad(f"{what} must be (x, y, z), not {v!r}") from None
    if len(t) != 3:
        raise bad(f"{what} must have 3 components, not {len(t)}")
    return t


def _finite(v, what: str) -> float:
    f = float(v)
    if not math.isfinite(f):
        raise ValueError(f"{what} must be finite, not {v!r}")
    return f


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


def _survey_rows(name, plan_sha256, anchors: Iterable, meta: Mapping) -> list[tuple]:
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
    if not rows:
        raise StoreError(f"survey '{name}' needs at least one anchor")
    if len(set(ids)) != len(ids):
        raise StoreError(f"survey '{name}' lists an anchor twice: {ids}")
    return rows


def _insert_survey(c: sqlite3.Connection, name: str, plan_sha256: str, rows: list[tuple], meta) -> int:
    """Insert a survey row and its anchors inside the caller's transaction; returns the survey id."""
    cur = c.execute(
        "INSERT INTO surveys (name, created_utc, plan_sha256, plan_name, source, site, board_id,"
        " fw_version, protocol_version, notes) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
        (
            name,
            _utc_now(),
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


def _utc_now() -> str:
    return datetime.now(UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


# ------------------------------------------------------------------------------------- connection


class _transaction:
    """BEGIN IMMEDIATE ... COMMIT, or ROLLBACK on any exception; SQLite write errors become StoreError."""

    def __init__(self, conn: sqlite3.Connection, path: Path, what: str = "the survey"):
        self.conn, self.path, self.what = conn, path, what

    def __enter__(self):
        try:
            self.conn.execute("BEGIN IMMEDIATE")
        except sqlite3.OperationalError as exc:
            raise StoreError(f"cannot write {self.what} to {self.path}: {exc}") from exc
        return self.conn

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            try:
                self.conn.execute("COMMIT")
                return False
            except sqlite3.Error as err:
                if self.conn.in_transaction:
                    self.conn.execute("ROLLBACK")
                raise StoreError(f"cannot write {self.what} to {self.path}: {err}") from err
        if self.conn.in_transaction:
            self.conn.execute("ROLLBACK")
        if isinstance(exc, sqlite3.OperationalError):
            raise StoreError(f"cannot write {self.what} to {self.path}: {exc}") from exc
        return False


def _connect(path: Path, create: bool) -> sqlite3.Connection:
    if not create and not path.exists():
        raise StoreError(f"there is no store {path}")
    if path.is_dir():
        raise StoreError(f"store {path} is a folder, not a file")
    if create and not path.parent.is_dir():
        raise StoreError(f"cannot create store {path}: the folder {path.parent} does not exist")
    try:
        # isolation_level=None: the store issues BEGIN/COMMIT itself, one transaction per point.
        conn = sqlite3.connect(path, isolation_level=None, timeout=10.0)
    except sqlite3.Error as exc:
        raise StoreError(f"cannot open store {path}: {exc}") from exc
    try:
        _prepare(conn, path, create)
    except BaseException:
        conn.close()
        raise
    return conn


def _prepare(conn: sqlite3.Connection, path: Path, create: bool) -> None:
    try:
        app_id = conn.execute("PRAGMA application_id").fetchone()[0]
        version = conn.execute("PRAGMA user_version").fetchone()[0]
        n_tables = conn.execute("SELECT count(*) FROM sqlite_master").fetchone()[0]
    except sqlite3.DatabaseError as exc:
        raise StoreError(f"{path} is not a magfuse store (not an SQLite database: {exc})") from exc
    fresh = app_id == 0 and version == 0 and n_tables == 0
    if not fresh:
        if app_id != APPLICATION_ID:
            raise StoreError(f"{path} is an SQLite database but not a magfuse store")
        if version != SCHEMA_VERSION:
            raise SchemaVersionError(
                f"{path} was written by store schema {version}; this magfuse reads {SCHEMA_VERSION}"
            )
    elif not create:
        raise StoreError(f"{path} is an empty file, not a magfuse store")
    conn.execute("PRAGMA foreign_keys = ON")
    # WAL: a reader (export, training) never blocks the collector, and a commit is one append to the log.
    mode = conn.execute("PRAGMA journal_mode = WAL").fetchone()[0]
    if mode.lower() != "wal" and str(path) != ":memory:":
        raise StoreError(f"cannot put store {path} in WAL mode (the file system gave '{mode}')")
    # FULL: a committed point survives a power cut too, not only a killed process; one fsync per point.
    conn.execute("PRAGMA synchronous = FULL")
    if fresh:
        with _transaction(conn, path, "the schema"):
            # re-check under the write lock: another process may have created the schema meanwhile
            if conn.execute("SELECT count(*) FROM sqlite_master").fetchone()[0] == 0:
                for stmt in _SCHEMA:
                    conn.execute(stmt)
                from magfuse import __version__

                conn.executemany(
                    "INSERT INTO meta (key, value) VALUES (?, ?)",
                    [("created_by", f"magfuse {__version__}"), ("created_utc", _utc_now())],
                )
                conn.execute(f"PRAGMA application_id = {APPLICATION_ID}")
                conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")


# ----------------------------------------------------------------------------------------------- CLI


def register(sub) -> None:
    p = sub.add_parser(
        "export-csv",
        help="write a stored survey as CSV: one row per point, or one per raw sample",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Examples:\n  magfuse export-csv --db survey.sqlite --out survey.csv\n"
        "  magfuse export-csv --db survey.sqlite --survey lab-1 --samples --out samples.csv\n\n"
        "An empty rssi_<id> cell means the anchor was not heard; empty bx,by,bz mean no magnetometer\n"
        "reading. The format is documented in docs/store.md.",
    )
    p.add_argument("--db", required=True, type=Path, help="the fingerprint store (SQLite file)")
    p.add_argument("--survey", default=None, help="survey name (needed when the store holds several)")
    p.add_argument("--out", required=True, type=Path, help="the CSV file to write")
    p.add_argument("--samples", action="store_true", help="one row per raw sample instead of per point")
    p.set_defaults(func=_export_csv)


def _export_csv(args) -> int:
    with Store.open(args.db, create=False) as st:
        survey = args.survey
        if survey is None:
            names = [s.name for s in st.surveys()]
            if not names:
                raise StoreError(f"{args.db} holds no survey yet")
            if len(names) > 1:
                raise StoreError(
                    f"{args.db} holds {len(names)} surveys ({', '.join(names)}); choose one with --survey"
                )
            survey = names[0]
        rows = st.export_csv(survey, args.out, samples=args.samples)
    what = "sample rows" if args.samples else "points"
    print(f"wrote {args.out}: {rows} {what} of survey {survey}")
    return 0
