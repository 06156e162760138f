"""The Wi-Fi scans of a survey in the store (docs/store.md, "Scans"): one scan per point, its access points.

    rows = scan_rows(scan, floor=0)             # checked before anything is written (StoreError)
    insert(conn, point_id, rows)                # inside the point's own transaction
    t = read_scans(conn, survey_id, name)       # ScanTable: every scanned point, an (N, K) dBm matrix

A scan is stored with the point it was taken at, in the point's transaction (Store.add_point(...,
scan=...)), so a killed collector leaves a point with its scan or neither. A store of schema 1 or 2 is
migrated to 3 (storefile.migrate) before its first scan is written. ScanTable's fields are the ones
magfuse.learn.scan.ScanData takes (`ScanData(**table.fields())`); the store itself knows no learning.
"""

from __future__ import annotations

import sqlite3
from dataclasses import dataclass

import numpy as np

from magfuse.storefile import StoreError

CHANNEL_MAX = 14
MAX_APS = 255  # a SCAN's n_seen is a u8


@dataclass
class ScanTable:
    """The scanned points of one survey, in seq order; rssi NaN where a scan did not hear the AP."""

    name: str
    seq: np.ndarray  # (N,) the points' plan seqs
    xy: np.ndarray  # (N, 2) m
    floor: np.ndarray  # (N,) int
    location: np.ndarray  # (N,) str: the point's location label, else its floor and seq
    kind: np.ndarray  # (N,) "grid" or "test"
    t_ms: np.ndarray  # (N,) how long each scan took on the node
    n_seen: np.ndarray  # (N,) APs each scan heard (its SCAN frame carries at most the 29 strongest)
    rssi: np.ndarray  # (N, K) dBm
    bssids: np.ndarray  # (K,) "aa:bb:cc:dd:ee:ff", sorted
    channel: np.ndarray  # (K,) each AP's channel (the one it was heard on most)

    def __len__(self) -> int:
        return len(self.seq)

    def fields(self) -> dict:
        """The keyword arguments of magfuse.learn.scan.ScanData."""
        return {
            "name": self.name,
            "xy": self.xy,
            "floor": self.floor,
            "location": self.location,
            "rssi": self.rssi,
            "bssids": self.bssids,
            "channel": self.channel,
            "kind": self.kind,
        }


def bssid_text(b: bytes) -> str:
    return ":".join(f"{v:02x}" for v in b)


def scan_rows(scan: dict, floor: int) -> tuple[tuple, list[tuple]]:
    """(scans row, scan_aps rows) of one unpacked SCAN (wirescan.unpack_scan) taken on floor; StoreError
    naming what is wrong, before anything is written."""
    if isinstance(floor, bool) or not isinstance(floor, int) or floor < 0:
        raise StoreError(f"a scan's floor is a whole number 0 or more, not {floor!r}")
    aps = scan["aps"]
    n_seen, t_ms = scan["n_seen"], scan["t_ms"]
    if not (0 <= len(aps) <= n_seen <= MAX_APS) or not 0 <= t_ms < 2**32:
        raise StoreError(f"a scan of {len(aps)} APs of {n_seen} seen in {t_ms} ms cannot be stored")
    rows, seen = [], set()
    for bssid, channel, dbm in aps:
        text = bssid_text(bytes(bssid))
        if len(bssid) != 6 or text in seen or not 1 <= channel <= CHANNEL_MAX or not -128 <= dbm <= 127:
            raise StoreError(f"a scan's AP {text} (channel {channel}, {dbm} dBm) cannot be stored")
        seen.add(text)
        rows.append((text, int(channel), int(dbm)))
    return (int(floor), int(t_ms), int(n_seen)), rows


def insert(conn: sqlite3.Connection, point_id: int, rows: tuple[tuple, list[tuple]]) -> None:
    """Write one point's scan inside the caller's transaction."""
    head, aps = rows
    conn.execute("INSERT INTO scans (point_id, floor, t_ms, n_seen) VALUES (?, ?, ?, ?)", (point_id, *head))
    conn.executemany(
        "INSERT INTO scan_aps (point_id, bssid, channel, dbm) VALUES (?, ?, ?, ?)",
        [(point_id, *r) for r in aps],
    )


def has_scans(conn: sqlite3.Connection) -> bool:
    return conn.execute("SELECT 1 FROM sqlite_master WHERE name = 'scans'").fetchone() is not None


def read_scans(conn: sqlite3.Connection, survey_id: int, name: str) -> ScanTable:
    """Every scanned point of the survey (an older store without scan tables has none)."""
    pts = []
    if has_scans(conn):
        pts = conn.execute(
            "SELECT p.id, p.seq, p.x, p.y, s.floor, p.location, p.kind, s.t_ms, s.n_seen FROM points p"
            " JOIN scans s ON s.point_id = p.id WHERE p.survey_id = ? ORDER BY p.seq",
            (survey_id,),
        ).fetchall()
    row = {p[0]: i for i, p in enumerate(pts)}
    aps = []
    if pts:
        aps = conn.execute(
            "SELECT a.point_id, a.bssid, a.channel, a.dbm FROM scan_aps a JOIN points p ON p.id = a.point_id"
            " WHERE p.survey_id = ?",
            (survey_id,),
        ).fetchall()
    bssids = sorted({a[1] for a in aps})
    col = {b: j for j, b in enumerate(bssids)}
    rssi = np.full((len(pts), len(bssids)), np.nan)
    votes: dict[str, dict[int, int]] = {b: {} for b in bssids}
    for pid, bssid, channel, dbm in aps:
        rssi[row[pid], col[bssid]] = dbm
        votes[bssid][channel] = votes[bssid].get(channel, 0) + 1
    channel = [max(sorted(votes[b]), key=lambda c: votes[b][c]) for b in bssids]
    return ScanTable(
        name=name,
        seq=np.array([p[1] for p in pts], dtype=np.int64),
        xy=np.array([p[2:4] for p in pts], dtype=float).reshape(-1, 2),
        floor=np.array([p[4] for p in pts], dtype=np.int64),
        location=np.array([p[5] if p[5] is not None else f"f{p[4]}:{p[1]}" for p in pts], dtype=str),
        kind=np.array([p[6] for p in pts], dtype=str),
        t_ms=np.array([p[7] for p in pts], dtype=np.int64),
        n_seen=np.array([p[8] for p in pts], dtype=np.int64),
        rssi=rssi,
        bssids=np.array(bssids, dtype=str),
        channel=np.array(channel, dtype=np.int64),
    )
