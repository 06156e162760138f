"""The fingerprint store's file: one SQLite file, its schema, its version, how it is opened and written.

    conn = connect(path, create=True)            # a checked, prepared connection (StoreError otherwise)
    with transaction(conn, path, "point 12"):    # BEGIN IMMEDIATE ... COMMIT, or ROLLBACK on any error
        conn.execute("INSERT ...")

The schema (docs/store.md, "Tables") is created in a fresh file; its version is the database's PRAGMA
user_version and its application_id marks the file as a magfuse store, so a foreign file or another
version is refused with one sentence. A version-1 store (before drives) or version-2 store (before
scans) is read as it is; the first drive or scan written into it migrates it to version 3 in one
transaction (`migrate`: version 2 only adds the drive tables, version 3 the scan tables, so every older
row stays as it was). Every connection has foreign keys on, the WAL journal (a reader never
blocks the collector) and synchronous=FULL (a committed point survives a power cut). magfuse.store builds
the surveys, points and calibrations on it.
"""

from __future__ import annotations

import sqlite3
from datetime import UTC, datetime
from pathlib import Path
from urllib.parse import quote

from magfuse.checks import folder_writable, writable_folder
from magfuse.errors import UserError

SCHEMA_VERSION = 3
# 1: before drives (no drive tables), 2: before scans (no scan tables); migrated by the first drive or scan
READABLE_VERSIONS = (1, 2, 3)
APPLICATION_ID = 0x4D474653  # "MGFS" in the SQLite header: this file is a magfuse fingerprint store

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

# Version 2: a drive's raw samples with the robot's pose at each (docs/store.md, "Drives").
_DRIVE_SCHEMA = (
    """CREATE TABLE drive_segments (
        survey_id INTEGER NOT NULL REFERENCES surveys(id) ON DELETE CASCADE,
        segment INTEGER NOT NULL CHECK (segment >= 0),
        started_utc TEXT NOT NULL,
        path_t0_s REAL NOT NULL CHECK (path_t0_s >= 0),
        path_t_s REAL NOT NULL CHECK (path_t_s >= path_t0_s),
        distance_m REAL NOT NULL CHECK (distance_m >= 0),
        clock_offset_s REAL,
        clock_spread_s REAL,
        batches INTEGER NOT NULL CHECK (batches >= 0),
        batches_lost INTEGER NOT NULL CHECK (batches_lost >= 0),
        beacons_missed INTEGER NOT NULL CHECK (beacons_missed >= 0),
        gain_code INTEGER CHECK (gain_code BETWEEN 0 AND 7),
        frame TEXT NOT NULL CHECK (frame IN ('site', 'local')),
        PRIMARY KEY (survey_id, segment)
    ) WITHOUT ROWID""",
    """CREATE TABLE drive_rssi (
        survey_id INTEGER NOT NULL,
        segment INTEGER NOT NULL,
        tick INTEGER NOT NULL CHECK (tick >= 0),
        t_s REAL NOT NULL,
        anchor_id INTEGER NOT NULL,
        dbm INTEGER NOT NULL CHECK (dbm BETWEEN -128 AND 127),
        x REAL NOT NULL,
        y REAL NOT NULL,
        heading_deg REAL NOT NULL,
        FOREIGN KEY (survey_id, segment) REFERENCES drive_segments(survey_id, segment) ON DELETE CASCADE
    )""",
    "CREATE INDEX drive_rssi_segment ON drive_rssi (survey_id, segment)",
    """CREATE TABLE drive_mag (
        survey_id INTEGER NOT NULL,
        segment INTEGER NOT NULL,
        tick INTEGER NOT NULL CHECK (tick >= 0),
        t_s REAL NOT NULL,
        cx INTEGER NOT NULL,
        cy INTEGER NOT NULL,
        cz INTEGER NOT NULL,
        x REAL NOT NULL,
        y REAL NOT NULL,
        heading_deg REAL NOT NULL,
        FOREIGN KEY (survey_id, segment) REFERENCES drive_segments(survey_id, segment) ON DELETE CASCADE
    )""",
    "CREATE INDEX drive_mag_segment ON drive_mag (survey_id, segment)",
)


# Version 3: the Wi-Fi scan taken at a point, its access points (docs/store.md, "Scans").
_SCAN_SCHEMA = (
    """CREATE TABLE scans (
        point_id INTEGER PRIMARY KEY REFERENCES points(id) ON DELETE CASCADE,
        floor INTEGER NOT NULL CHECK (floor >= 0),
        t_ms INTEGER NOT NULL CHECK (t_ms >= 0),
        n_seen INTEGER NOT NULL CHECK (n_seen >= 0)
    )""",
    """CREATE TABLE scan_aps (
        point_id INTEGER NOT NULL REFERENCES scans(point_id) ON DELETE CASCADE,
        bssid TEXT NOT NULL CHECK (length(bssid) = 17),
        channel INTEGER NOT NULL CHECK (channel BETWEEN 1 AND 14),
        dbm INTEGER NOT NULL CHECK (dbm BETWEEN -128 AND 127),
        PRIMARY KEY (point_id, bssid)
    ) WITHOUT ROWID""",
)


class StoreError(UserError):
    """A store that cannot be opened or written as asked; one sentence naming the file."""


class SchemaVersionError(StoreError):
    """The database was written by another version of the store schema."""


def utc_now() -> str:
    """Now as the store writes times: ISO 8601 UTC with milliseconds, e.g. 2025-01-31T12:00:00.123Z."""
    return datetime.now(UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


class transaction:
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


def check_writable(path: Path) -> None:
    """StoreError unless a store can be created or written at path: not a folder, and its folder exists
    and takes new files (SQLite's WAL makes path-wal and path-shm beside it)."""
    if path.is_dir():
        raise StoreError(f"store {path} is a folder, not a file")
    try:
        writable_folder(path.parent, f"store {path}")
    except UserError as exc:
        raise StoreError(str(exc)) from None


def damaged(path: Path, exc: sqlite3.DatabaseError) -> StoreError | None:
    """The one sentence for an SQLite error that says the file is corrupt or read-only; None for others."""
    name = getattr(exc, "sqlite_errorname", "")
    if name == "SQLITE_CORRUPT" or "malformed" in str(exc):
        return StoreError(f"store {path} is corrupt ({exc}); restore it from a copy or collect it again")
    if name == "SQLITE_READONLY" or "readonly" in str(exc):
        return StoreError(f"store {path} cannot be written: it is read-only ({exc})")
    return None


def connect(path: Path, create: bool) -> sqlite3.Connection:
    """A connection to the store at path, checked (a magfuse store of SCHEMA_VERSION, no corrupt page) and
    prepared; with create, a missing or empty file gets the schema. A store whose folder takes no new file
    (a read-only mount) is opened read-only (immutable) when create is False, refused when it is True.
    StoreError naming the file otherwise."""
    if not create and not path.exists():
        raise StoreError(f"there is no store {path}")
    if path.is_dir():
        raise StoreError(f"store {path} is a folder, not a file")
    if create:
        check_writable(path)
    read_only = not create and not folder_writable(path.parent)
    try:
        # isolation_level=None: the store issues BEGIN/COMMIT itself, one transaction per point. Where the
        # folder takes no new file (a read-only mount) the WAL's shared-memory file cannot be made:
        # immutable reads without it.
        target = f"file:{quote(str(path.resolve()))}?immutable=1" if read_only else path
        conn = sqlite3.connect(target, isolation_level=None, timeout=10.0, uri=read_only)
    except sqlite3.Error as exc:
        raise StoreError(f"cannot open store {path}: {exc}") from exc
    try:
        _prepare(conn, path, create, read_only)
    except BaseException:
        conn.close()
        raise
    return conn


def _prepare(conn: sqlite3.Connection, path: Path, create: bool, read_only: bool = False) -> None:
    try:
        app_id = conn.execute("PRAGMA application_id").fetchone()[0]
        version = conn.execute("PRAGMA user_version").fetchone()[0]
        n_tables = conn.execute("SELECT count(*) FROM sqlite_master").fetchone()[0]
    except sqlite3.DatabaseError as exc:
        known = damaged(path, exc)
        if known is not None:
            raise known from exc
        raise StoreError(f"{path} is not a magfuse store (not an SQLite database: {exc})") from exc
    fresh = app_id == 0 and version == 0 and n_tables == 0
    if not fresh:
        if app_id != APPLICATION_ID:
            raise StoreError(f"{path} is an SQLite database but not a magfuse store")
        if version not in READABLE_VERSIONS:
            raise SchemaVersionError(
                f"{path} was written by store schema {version}; this magfuse reads "
                + ", ".join(str(v) for v in READABLE_VERSIONS[:-1])
                + f" and {READABLE_VERSIONS[-1]}"
            )
    elif not create:
        raise StoreError(f"{path} is an empty file, not a magfuse store")
    if not fresh:
        # every page read once (quick_check, O(size): 32 ms for a 1428-point, 1.8 MB survey): a corrupt
        # page is named here, not met as sqlite3.DatabaseError in the middle of a verb
        try:
            problems = [r[0] for r in conn.execute("PRAGMA quick_check(1)")]
        except sqlite3.DatabaseError as exc:
            problems = [str(exc)]
        if problems != ["ok"]:
            first = " ".join(" ".join(problems[:1]).split())  # SQLite's report may span lines
            raise StoreError(f"store {path} is corrupt ({first}); restore it from a copy or collect it again")
    if read_only:
        conn.execute("PRAGMA query_only = ON")
        return
    conn.execute("PRAGMA foreign_keys = ON")
    # WAL: a reader (export, training) never blocks the collector, and a commit is one append to the log.
    mode = conn.execute("PRAGMA journal_mode = WAL").fetchone()[0]
    if mode.lower() != "wal" and str(path) != ":memory:":
        raise StoreError(f"cannot put store {path} in WAL mode (the file system gave '{mode}')")
    # FULL: a committed point survives a power cut too, not only a killed process; one fsync per point.
    conn.execute("PRAGMA synchronous = FULL")
    if fresh:
        with transaction(conn, path, "the schema"):
            # re-check under the write lock: another process may have created the schema meanwhile
            if conn.execute("SELECT count(*) FROM sqlite_master").fetchone()[0] == 0:
                for stmt in _SCHEMA + _DRIVE_SCHEMA + _SCAN_SCHEMA:
                    conn.execute(stmt)
                from magfuse import __version__

                conn.executemany(
                    "INSERT INTO meta (key, value) VALUES (?, ?)",
                    [("created_by", f"magfuse {__version__}"), ("created_utc", utc_now())],
                )
                conn.execute(f"PRAGMA application_id = {APPLICATION_ID}")
                conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")


def schema_version(conn: sqlite3.Connection) -> int:
    return conn.execute("PRAGMA user_version").fetchone()[0]


def migrate(conn: sqlite3.Connection, path: Path) -> None:
    """Bring a version-1 or -2 store to SCHEMA_VERSION in one transaction (its rows untouched: version 2
    adds the drive tables, version 3 the scan tables); a store already there is left as it is."""
    with transaction(conn, path, "the schema migration"):
        version = schema_version(conn)  # re-checked under the write lock: another process may have done it
        for old, stmts in ((1, _DRIVE_SCHEMA), (2, _SCAN_SCHEMA)):
            if version != old:
                continue
            for stmt in stmts:
                conn.execute(stmt)
            conn.execute(
                f"INSERT OR REPLACE INTO meta (key, value) VALUES ('migrated_{old}_to_{old + 1}_utc', ?)",
                (utc_now(),),
            )
            version = old + 1
        conn.execute(f"PRAGMA user_version = {version}")
