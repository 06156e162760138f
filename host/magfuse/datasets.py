"""Real fingerprint data into the store, so train and evaluate run on it as on a survey (docs/datasets.md).

    magfuse import --format generic --db real.sqlite --survey mine fingerprints.csv
    magfuse import --format ipin2016 --db real.sqlite --survey ipin2016 --aps 8
    magfuse import --format rtt6 --db real.sqlite --survey lab --scenario Laboratory --every 5

Three readers turn a source into anchors and ImportedPoint records, checking everything; only then is the
store opened, and the whole survey is written in one transaction (Store.import_survey), so a bad file, a
clash of names or a killed process leaves the store as it was.

- generic: a documented fingerprint CSV (one row per scan), also what `magfuse export-csv` writes.
- ipin2016: the IPIN 2016 Wi-Fi + magnetometer dataset (Barsocchi et al.), both campaigns, read in place.
- rtt6: the 6-scenario RTT/RSS/magnetometer dataset (haiyaoyu), one scenario, read in place; the "True
  Distance" columns (computed from the ground truth) are never read.

The datasets are found in the folder given as SOURCE, else under --root, else under $MAGFUSE_DATASETS,
else in ../shared/datasets beside the repository.
"""

from __future__ import annotations

import argparse
import ast
import csv
import io
import math
import os
import re
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from magfuse.errors import UserError
from magfuse.plan import PlanPoint, plan_sha256
from magfuse.store import KINDS, ImportedPoint, Store

FORMATS = ("generic", "ipin2016", "rtt6")
DATASETS_ENV = "MAGFUSE_DATASETS"
IPIN_DIR = "ipin2016_wlan_mag"
RTT_DIR = "rtt_rss_mag_6scenarios"
FOLDERS = {"ipin2016": IPIN_DIR, "rtt6": RTT_DIR}

IPIN_NOT_DETECTED = -100  # the dataset's filler for an AP that was not detected
IPIN_APS = 127
IPIN_M2_SEQ = 1000  # seq of a campaign-2 point: 1000 + place id (campaign 1: the place id)
RTT_NO_MEASUREMENT = 0.0  # RSS 0 dBm means "no measurement from this AP in this sample"
RTT_PLACEHOLDER_XY = (10000.0, 10000.0)  # AP position of an unused AP (Shopping Mall)
RTT_FILES = {"13": 1, "24": 2}  # <circle>13.csv is phone M1 (user 1), <circle>24.csv phone M2 (user 2)
RTT_ROWS_PER_FILE = 100_000  # seq = circle * 10**6 + file user * 10**5 + row index


class DatasetError(UserError):
    """A dataset that cannot be imported; one sentence naming the file (and line and column) and the problem."""


@dataclass
class Imported:
    """A dataset read and checked, ready for Store.import_survey."""

    anchors: list[dict]  # {"id", "x", "y", "z"}, None where unknown
    points: list[ImportedPoint]
    meta: dict = field(default_factory=dict)  # source, site, notes

    def summary(self) -> str:
        n_loc = len({p.location if p.location is not None else ("p", p.seq) for p in self.points})
        splits = Counter(p.split for p in self.points if p.split is not None)
        kinds = Counter(p.kind for p in self.points)
        parts = [f"{len(self.points)} points", f"{n_loc} locations", f"{len(self.anchors)} anchors"]
        parts.append(", ".join(f"{k} {kinds[k]}" for k in KINDS if kinds[k]))
        if splits:
            parts.append(f"{len(splits)} splits ({', '.join(f'{s} {n}' for s, n in sorted(splits.items()))})")
        return "; ".join(parts)


# ------------------------------------------------------------------------------------------ locating


def repo_root() -> Path:
    """The repository this package is part of (host/magfuse/datasets.py -> the folder holding host/)."""
    return Path(__file__).resolve().parents[2]


def default_root() -> Path:
    """The folder holding the datasets: $MAGFUSE_DATASETS, else ../shared/datasets beside the repository."""
    env = os.environ.get(DATASETS_ENV)
    if env:
        return Path(env)
    return repo_root().parent / "shared" / "datasets"


def dataset_dir(
    fmt: str, source: str | os.PathLike | None = None, root: str | os.PathLike | None = None
) -> Path:
    """The folder of dataset fmt: source if given, else <root or default_root()>/<its folder name>."""
    if source is not None:
        folder = Path(source)
        where = "as SOURCE"
    else:
        base = Path(root) if root is not None else default_root()
        folder = base / FOLDERS[fmt]
        where = (
            "from --root"
            if root is not None
            else (
                f"from ${DATASETS_ENV}"
                if os.environ.get(DATASETS_ENV)
                else "the default beside the repository"
            )
        )
    if not folder.is_dir():
        raise DatasetError(
            f"the {fmt} dataset folder {folder} ({where}) does not exist; give the folder as SOURCE, "
            f"with --root DIR or in ${DATASETS_ENV}"
        )
    return folder


# --------------------------------------------------------------------------------------- CSV helpers

_NUMBER = re.compile(r"[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?")
_NONFINITE = re.compile(r"[+-]?(nan|inf|infinity)", re.IGNORECASE)


def _read_text(path: Path) -> str:
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise DatasetError(f"there is no file {path}") from None
    except IsADirectoryError:
        raise DatasetError(f"{path} is a folder, not a CSV file") from None
    except OSError as exc:
        raise DatasetError(f"cannot read {path}: {exc.strerror or exc}") from None
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise DatasetError(f"{path} is not UTF-8 text (byte {exc.start})") from None


def _rows(path: Path, delimiter: str = ","):
    """(line number, cells) of each non-blank line of a CSV file."""
    reader = csv.reader(io.StringIO(_read_text(path), newline=""), delimiter=delimiter)
    try:
        for cells in reader:
            if cells:
                yield reader.line_num, cells
    except csv.Error as exc:
        raise DatasetError(f"{path}, line {reader.line_num}: not valid CSV ({exc})") from None


def _num(text: str, where: str, what: str = "") -> float:
    """A finite decimal number from a cell, else a DatasetError naming where (file, line, column)."""
    t = text.strip()
    if _NUMBER.fullmatch(t):
        return float(t)
    if _NONFINITE.fullmatch(t):
        raise DatasetError(f"{where}: '{t}' is not allowed, a value must be a finite number{what}")
    if not t:
        raise DatasetError(f"{where}: the cell is empty but a number is required")
    raise DatasetError(f"{where}: '{t}' is not a number{what}")


def _fmt(v: float) -> str:
    v = float(v)
    return repr(0.0 if v == 0 else v)


def _plan_sha(points: list[ImportedPoint]) -> str:
    """The survey's plan identity: the sha256 of the plan its points would make (docs/store.md, Plans)."""
    return plan_sha256([PlanPoint(p.seq, p.kind, p.x, p.y, p.heading_deg) for p in points])


# ------------------------------------------------------------------------------------------- generic

GENERIC_COLUMNS = ("seq", "kind", "x", "y", "heading_deg", "split", "location", "bx", "by", "bz")
_RSSI_COLUMN = re.compile(r"rssi_(\d+)")


def read_generic(path: str | os.PathLike, missing: float | None = None) -> Imported:
    """A generic fingerprint CSV (docs/datasets.md); every row is one point (one scan of a location).

    An empty rssi_<id> cell means the anchor was not heard; with missing (e.g. -100) that value means the
    same. Every problem is a DatasetError naming the line and column; nothing is half-read.
    """
    path = Path(path)
    if not path.exists():
        raise DatasetError(f"there is no CSV file {path}")
    header: list[str] | None = None
    cols: dict[str, int] = {}
    anchors: list[tuple[int, int]] = []  # (anchor id, column index)
    parsed = []
    seq_line: dict[int, int] = {}
    for line, cells in _rows(path):
        if cells[0].lstrip().startswith("#"):
            continue
        if header is None:
            header, cols, anchors = _generic_header(cells, path, line)
            continue
        if len(cells) != len(header):
            raise DatasetError(
                f"{path}, line {line}: the row has {len(cells)} cells but the header has {len(header)} columns"
            )
        parsed.append(_generic_row(cells, header, cols, anchors, missing, path, line, seq_line))
    if header is None:
        raise DatasetError(f"{path} is empty; a generic fingerprint CSV starts with a header line")
    if not parsed:
        raise DatasetError(f"{path} has a header but no data rows")
    if "seq" not in cols:
        parsed = [(i, *r[1:]) for i, r in enumerate(parsed)]
    # Without a location column, rows at the same x, y are repeated scans of one location.
    if "location" not in cols:
        at = Counter((r[2], r[3]) for r in parsed)
        parsed = [(*r[:9], f"xy:{_fmt(r[2])},{_fmt(r[3])}" if at[(r[2], r[3])] > 1 else None) for r in parsed]
    points = [
        ImportedPoint(seq, kind, x, y, heading, rssi_dbm=rssi, mag_ut=mag, split=split, location=location)
        for seq, kind, x, y, heading, rssi, mag, split, _line, location in parsed
    ]
    return Imported(
        [{"id": aid, "x": None, "y": None, "z": None} for aid, _ in anchors],
        points,
        {"source": f"generic CSV {path.name}", "plan_name": path.name},
    )


def _generic_header(cells: list[str], path: Path, line: int):
    names = [c.strip().lower() for c in cells]
    cols: dict[str, int] = {}
    anchors: list[tuple[int, int]] = []
    for j, name in enumerate(names):
        where = f"{path}, line {line}, column {j + 1} '{cells[j].strip()}'"
        m = _RSSI_COLUMN.fullmatch(name)
        if m:
            aid = int(m.group(1))
            if any(a == aid for a, _ in anchors):
                raise DatasetError(f"{where}: anchor {aid} has two rssi columns")
            anchors.append((aid, j))
            continue
        if name not in GENERIC_COLUMNS:
            if not name:
                raise DatasetError(f"{path}, line {line}, column {j + 1}: the header cell is empty")
            if names[0] and _NUMBER.fullmatch(names[0]):
                raise DatasetError(
                    f"{path}, line {line}: the header is missing; the first line must name the columns"
                )
            raise DatasetError(
                f"{where}: unknown column; a generic CSV has x, y, rssi_<anchor id> columns and optionally "
                f"{', '.join(c for c in GENERIC_COLUMNS if c not in ('x', 'y'))}"
            )
        if name in cols:
            raise DatasetError(f"{where}: the column appears twice")
        cols[name] = j
    for need in ("x", "y"):
        if need not in cols:
            raise DatasetError(f"{path}, line {line}: the header has no '{need}' column (position in metres)")
    if not anchors:
        raise DatasetError(f"{path}, line {line}: the header has no rssi_<anchor id> column")
    mag = [c for c in ("bx", "by", "bz") if c in cols]
    if mag and len(mag) != 3:
        raise DatasetError(f"{path}, line {line}: the header has {', '.join(mag)} but not all of bx, by, bz")
    return names, cols, anchors


def _generic_row(cells, header, cols, anchors, missing, path, line, seq_line):
    def where(j: int) -> str:
        return f"{path}, line {line}, column {j + 1} '{header[j]}'"

    def cell(name: str) -> str | None:
        j = cols.get(name)
        return None if j is None else cells[j].strip()

    seq = None
    if "seq" in cols:
        t = cell("seq")
        if not (t and t.isascii() and t.isdigit()):
            raise DatasetError(f"{where(cols['seq'])}: seq '{t}' is not a whole number >= 0")
        seq = int(t)
        if seq in seq_line:
            raise DatasetError(f"{where(cols['seq'])}: seq {seq} was already used on line {seq_line[seq]}")
        seq_line[seq] = line
    kind = cell("kind") or "grid"
    if kind not in KINDS:
        raise DatasetError(f"{where(cols['kind'])}: kind '{kind}' is neither grid nor test")
    x = _num(cells[cols["x"]], where(cols["x"]))
    y = _num(cells[cols["y"]], where(cols["y"]))
    heading = None
    if cell("heading_deg"):
        heading = _num(cells[cols["heading_deg"]], where(cols["heading_deg"]))
    rssi = {}
    hint = " (leave the cell empty when the anchor was not heard)"
    for aid, j in anchors:
        if not cells[j].strip():
            continue
        v = _num(cells[j], where(j), hint)
        if missing is not None and v == missing:
            continue
        rssi[aid] = v
    mag = None
    if "bx" in cols:
        texts = [cell(c) for c in ("bx", "by", "bz")]
        if any(texts):
            for c, t in zip(("bx", "by", "bz"), texts, strict=True):
                if not t:
                    raise DatasetError(
                        f"{where(cols[c])}: the cell is empty while the other field components are given"
                    )
            mag = tuple(_num(cells[cols[c]], where(cols[c])) for c in ("bx", "by", "bz"))
    split = cell("split") or None
    location = cell("location") or None
    return seq, kind, x, y, heading, rssi, mag, split, line, location


# ------------------------------------------------------------------------------------------ ipin2016


def read_ipin2016(
    folder: str | os.PathLike,
    aps: int = 8,
    ap_ids: list[int] | None = None,
    test_split: tuple[str, ...] = (),
    keep_without_mag: bool = False,
) -> Imported:
    """Both campaigns of the IPIN 2016 dataset, one point per place and campaign (docs/datasets.md).

    place_id == PointsMapping.ID (the dataset's inferred mapping); place 0 (no coordinate), places with
    no time window and places whose Wi-Fi row is all -100 are dropped, and so are places whose windows
    hold no magnetometer reading (10 in campaign 2, a gap in its sensor log) unless keep_without_mag.
    The anchors are the `aps` APs most often detected in campaign 1 (never campaign 2, the test data), or
    ap_ids. The magnetometer is the mean (and sample std) of the phone's readings inside the place's
    [arrival, departure] windows.
    """
    folder = Path(folder)
    names = {
        "map": "PointsMapping.csv",
        1: ("measure1_smartphone_wifi.csv", "measure1_timestamp_id.csv", "measure1_smartphone_sens.csv"),
        2: ("measure2_smartphone_wifi.csv", "measure2_timestamp_id.csv", "measure2_phone_sens.csv"),
    }
    for f in (names["map"], *names[1], *names[2]):
        if not (folder / f).is_file():
            raise DatasetError(f"{folder} is not the ipin2016 dataset: {f} is missing")
    coords = _ipin_points(folder / names["map"])
    campaigns = {}
    for c in (1, 2):
        wifi_f, win_f, sens_f = (folder / f for f in names[c])
        wifi = read_ipin_wifi(wifi_f)
        windows = _ipin_windows(win_f)
        ts, mag = _ipin_sensors(sens_f)
        keep = sorted(
            p for p in wifi if p in coords and p in windows and any(v != IPIN_NOT_DETECTED for v in wifi[p])
        )
        campaigns[c] = (wifi, windows, ts, mag, keep)
    if ap_ids:
        bad = [a for a in ap_ids if not 1 <= a <= IPIN_APS]
        if bad:
            raise DatasetError(
                f"--ap-ids {bad[0]} is not an AP column of the ipin2016 Wi-Fi files (1..{IPIN_APS})"
            )
        if len(set(ap_ids)) != len(ap_ids):
            raise DatasetError(f"--ap-ids lists an AP twice: {ap_ids}")
        chosen = list(ap_ids)
        how = "given with --ap-ids"
    else:
        if not 1 <= aps <= IPIN_APS:
            raise DatasetError(f"--aps must be between 1 and {IPIN_APS}, not {aps}")
        chosen = select_ipin_aps(campaigns[1][0], campaigns[1][4], aps)
        how = f"the {aps} most often detected in campaign 1 (ties: lower column first)"
    points, no_mag = [], []
    for c in (1, 2):
        wifi, windows, ts, mag, keep = campaigns[c]
        split = f"m{c}"
        kind = "test" if split in test_split else "grid"
        for place in keep:
            inside = np.zeros(len(ts), dtype=bool)
            for arrival, departure in windows[place]:
                inside |= (ts >= arrival) & (ts <= departure)
            b = mag[inside]
            mean = spread = None
            if not len(b) and not keep_without_mag:
                no_mag.append(f"{split} place {place}")
                continue
            if len(b):
                mean = tuple(float(v) for v in b.mean(axis=0))
                spread = tuple(float(v) for v in (b.std(axis=0, ddof=1) if len(b) > 1 else np.zeros(3)))
            row = wifi[place]
            points.append(
                ImportedPoint(
                    seq=place if c == 1 else IPIN_M2_SEQ + place,
                    kind=kind,
                    x=coords[place][0],
                    y=coords[place][1],
                    rssi_dbm={a: float(row[a - 1]) for a in chosen if row[a - 1] != IPIN_NOT_DETECTED},
                    mag_ut=mean,
                    mag_n=max(len(b), 1),
                    mag_spread_ut=spread,
                    t_ms=int(sum(d - a for a, d in windows[place])),
                    location=f"place{place}",
                    split=split,
                )
            )
    notes = (
        f"IPIN 2016 (UCI 377, Barsocchi et al. 2016), both campaigns; place_id == PointsMapping.ID; "
        f"anchors = AP columns {chosen}, {how}; -100 = not detected; magnetometer: mean of the phone's "
        f"readings in the place's time windows, phone frame, uT"
        + (f"; left out for want of a magnetometer reading: {', '.join(no_mag)}" if no_mag else "")
        + (f"; kind test = split {','.join(test_split)}" if test_split else "")
    )
    return Imported(
        [{"id": a, "x": None, "y": None, "z": None} for a in chosen],
        points,
        {"source": f"dataset {folder.name} (ipin2016)", "site": "ISTI-CNR Pisa", "notes": notes},
    )


def select_ipin_aps(wifi: dict[int, list[int]], places: list[int], k: int) -> list[int]:
    """The k AP columns (1-based) detected at most of the given places; ties go to the lower column.

    wifi is read_ipin_wifi(<folder>/measure1_smartphone_wifi.csv): place id -> its 127 RSSI values.
    """
    counts = [0] * IPIN_APS
    for p in places:
        for j, v in enumerate(wifi[p]):
            counts[j] += v != IPIN_NOT_DETECTED
    order = sorted(range(IPIN_APS), key=lambda j: (-counts[j], j))
    return [j + 1 for j in order[:k]]


def _ipin_points(path: Path) -> dict[int, tuple[float, float]]:
    coords = {}
    rows = _rows(path, delimiter="\t")
    for line, cells in rows:
        if [c.strip().upper() for c in cells] == ["ID", "X", "Y"]:
            continue  # the header
        if len(cells) != 3:
            raise DatasetError(
                f"{path}, line {line}: expected ID, X, Y separated by tabs, found {len(cells)} cells"
            )
        pid = _num(cells[0], f"{path}, line {line}, column 1 'ID'")
        coords[int(pid)] = (
            _num(cells[1], f"{path}, line {line}, column 2 'X'"),
            _num(cells[2], f"{path}, line {line}, column 3 'Y'"),
        )
    return coords


def read_ipin_wifi(path: str | os.PathLike) -> dict[int, list[int]]:
    """A campaign's Wi-Fi file: place id -> the RSSI (dBm, -100 = not detected) of the 127 APs."""
    path = Path(path)
    wifi = {}
    for line, cells in _rows(path):
        if len(cells) != IPIN_APS + 1:
            raise DatasetError(f"{path}, line {line}: expected {IPIN_APS + 1} cells, found {len(cells)}")
        values = []
        for j, t in enumerate(cells):
            v = _num(t, f"{path}, line {line}, column {j + 1}")
            if v != int(v):
                raise DatasetError(
                    f"{path}, line {line}, column {j + 1}: '{t.strip()}' is not a whole number"
                )
            values.append(int(v))
        place = values[0]
        if place in wifi:
            raise DatasetError(f"{path}, line {line}: place {place} appears twice")
        wifi[place] = values[1:]
    return wifi


def _ipin_windows(path: Path) -> dict[int, list[tuple[int, int]]]:
    windows: dict[int, list[tuple[int, int]]] = {}
    for line, cells in _rows(path):
        if len(cells) != 3:
            raise DatasetError(
                f"{path}, line {line}: expected arrival, departure, place id; found {len(cells)} cells"
            )
        a, d, p = (int(_num(t, f"{path}, line {line}, column {j + 1}")) for j, t in enumerate(cells))
        if d < a:
            raise DatasetError(f"{path}, line {line}: the departure {d} is before the arrival {a}")
        windows.setdefault(p, []).append((a, d))
    return windows


def _ipin_sensors(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Timestamps (ms) and MagneticFieldX/Y/Z (uT) of a phone sensor log."""
    rows = _rows(path)
    try:
        _, header = next(rows)
    except StopIteration:
        raise DatasetError(f"{path} is empty") from None
    names = [h.strip() for h in header]
    want = ("timestamp", "MagneticFieldX", "MagneticFieldY", "MagneticFieldZ")
    missing = [w for w in want if w not in names]
    if missing:
        raise DatasetError(f"{path}, line 1: the header has no '{missing[0]}' column")
    idx = [names.index(w) for w in want]
    ts, mag = [], []
    for line, cells in rows:
        if len(cells) != len(names):
            raise DatasetError(
                f"{path}, line {line}: the row has {len(cells)} cells but the header {len(names)}"
            )
        vals = [_num(cells[j], f"{path}, line {line}, column {j + 1} '{names[j]}'") for j in idx]
        ts.append(vals[0])
        mag.append(vals[1:])
    return np.array(ts, dtype=float), np.array(mag, dtype=float).reshape(-1, 3)


# ---------------------------------------------------------------------------------------------- rtt6


@dataclass(frozen=True)
class RttColumns:
    """The columns of an rtt6 sample file that the importer reads, by index; nothing else is read."""

    rss: dict[int, int]  # AP number -> index of "APk RSS (dBm)"
    mag: tuple[int, int, int]  # MagX, MagY, MagZ
    gt: tuple[int, ...]  # (i,) for the string "[x, y]" layout, (ix, iy) for the numeric one
    user: int | None  # the "user" column, where there is one

    def indexes(self) -> list[int]:
        return [*self.rss.values(), *self.mag, *self.gt, *([] if self.user is None else [self.user])]


def rtt6_columns(header: list[str], ap_numbers, where: str) -> RttColumns:
    """Pick the columns to read from an rtt6 header: RSS of the given APs, MagX/Y/Z, ground truth, user.

    Selected by exact name, so the "APk True Distance (m)" columns (computed from the ground truth) and the
    RTT columns are never read.
    """
    names = [h.strip() for h in header]

    def col(name: str) -> int:
        if name not in names:
            raise DatasetError(f"{where}: the header has no '{name}' column")
        return names.index(name)

    rss = {k: col(f"AP{k} RSS (dBm)") for k in ap_numbers}
    mag = (col("MagX"), col("MagY"), col("MagZ"))
    gt_str = [i for i, n in enumerate(names) if re.fullmatch(r"M[12] Ground Truth", n)]
    gt_x = [i for i, n in enumerate(names) if re.fullmatch(r"M[12] Ground Truth_x", n)]
    gt_y = [i for i, n in enumerate(names) if re.fullmatch(r"M[12] Ground Truth_y", n)]
    if len(gt_x) == 1 and len(gt_y) == 1:
        gt: tuple[int, ...] = (gt_x[0], gt_y[0])
    elif len(gt_str) == 1:
        gt = (gt_str[0],)
    else:
        raise DatasetError(f"{where}: the header has no single ground-truth column (M1 Ground Truth[_x, _y])")
    cols = RttColumns(rss, mag, gt, names.index("user") if "user" in names else None)
    assert not any("True Distance" in names[i] for i in cols.indexes())  # never the ground-truth leak
    return cols


def rtt6_scenarios(folder: str | os.PathLike) -> list[str]:
    """The scenario folders of the rtt6 dataset."""
    return sorted(
        p.name for p in Path(folder).iterdir() if p.is_dir() and (p / f"AP_idx_{p.name}.csv").is_file()
    )


def _scenario_dir(folder: Path, scenario: str) -> Path:
    def key(s: str) -> str:
        return re.sub(r"[\s_-]+", "", s).lower()

    found = [s for s in rtt6_scenarios(folder) if key(s) == key(scenario)]
    if not found:
        known = ", ".join(rtt6_scenarios(folder)) or "none"
        raise DatasetError(f"{folder} has no rtt6 scenario '{scenario}' (it has: {known})")
    return folder / found[0]


def _rtt_aps(path: Path) -> dict[int, tuple[float, float]]:
    aps = {}
    for line, cells in _rows(path):
        name = cells[0].strip()
        if line == 1 and not name.upper().startswith("AP"):
            continue  # the header ",x,y"
        m = re.fullmatch(r"AP(\d+)", name, re.IGNORECASE)
        if not m or len(cells) != 3:
            raise DatasetError(f"{path}, line {line}: expected APk,x,y, found '{','.join(cells)}'")
        aps[int(m.group(1))] = (
            _num(cells[1], f"{path}, line {line}, column 2 'x'"),
            _num(cells[2], f"{path}, line {line}, column 3 'y'"),
        )
    if not aps:
        raise DatasetError(f"{path} lists no AP")
    return aps


def _rtt_gt(cells: list[str], cols: RttColumns, where) -> tuple[float, float]:
    if len(cols.gt) == 2:
        return _num(cells[cols.gt[0]], where(cols.gt[0])), _num(cells[cols.gt[1]], where(cols.gt[1]))
    text = cells[cols.gt[0]].strip()
    try:
        v = ast.literal_eval(text)
    except (ValueError, SyntaxError):
        v = None
    if not (isinstance(v, (list, tuple)) and len(v) == 2 and all(isinstance(c, (int, float)) for c in v)):
        raise DatasetError(f"{where(cols.gt[0])}: the ground truth '{text}' is not \"[x, y]\"")
    if not all(math.isfinite(c) for c in v):
        raise DatasetError(f"{where(cols.gt[0])}: the ground truth '{text}' is not finite")
    return float(v[0]), float(v[1])


def read_rtt6(
    folder: str | os.PathLike,
    scenario: str,
    every: int = 1,
    max_rows: int | None = None,
    tile: float = 1.0,
    test_split: tuple[str, ...] = (),
) -> Imported:
    """One scenario of the rtt6 dataset: one point per sample (a single scan), docs/datasets.md.

    Anchors are the scenario's APs that measured anything (AP_idx positions); RSS 0 = not heard. Every
    `every`-th sample of each file is kept, at most max_rows per file. split = "c<circle>-u<user>";
    location = the tile of the ground truth on a `tile`-metre grid.
    """
    folder = Path(folder)
    if every < 1:
        raise DatasetError(f"--every must be at least 1, not {every}")
    if max_rows is not None and max_rows < 1:
        raise DatasetError(f"--max-rows must be at least 1, not {max_rows}")
    if not (tile > 0 and math.isfinite(tile)):
        raise DatasetError(f"--tile must be a positive number of metres, not {tile}")
    sdir = _scenario_dir(folder, scenario)
    name = sdir.name
    ap_xy = _rtt_aps(sdir / f"AP_idx_{name}.csv")
    files = []
    for circle_dir in sorted(
        (p for p in sdir.iterdir() if p.is_dir() and p.name.isdigit()), key=lambda p: int(p.name)
    ):
        for suffix, file_user in RTT_FILES.items():
            f = circle_dir / f"{circle_dir.name}{suffix}.csv"
            if f.is_file():
                files.append((int(circle_dir.name), file_user, f))
    if not files:
        raise DatasetError(f"{sdir} holds no sample file <circle>/<circle>13.csv or <circle>24.csv")
    heard = Counter()
    samples = []  # (seq, user, x, y, {ap: rss}, (mx, my, mz)) of the kept rows
    for circle, file_user, f in files:
        rows = _rows(f)
        try:
            _, header = next(rows)
        except StopIteration:
            raise DatasetError(f"{f} is empty") from None
        cols = rtt6_columns(header, sorted(ap_xy), f"{f}, line 1")
        names = [h.strip() for h in header]
        kept = 0
        for i, (line, cells) in enumerate(rows):

            def where(j: int, line=line, f=f, names=names) -> str:
                return f"{f}, line {line}, column {j + 1} '{names[j]}'"

            if len(cells) != len(names):
                raise DatasetError(
                    f"{f}, line {line}: the row has {len(cells)} cells but the header {len(names)}"
                )
            rss = {k: _num(cells[j], where(j)) for k, j in cols.rss.items()}
            for k, v in rss.items():
                heard[k] += v != RTT_NO_MEASUREMENT
            if i % every or (max_rows is not None and kept >= max_rows):
                continue  # still read above: an AP is unused only if it measured nothing in any row
            if i >= RTT_ROWS_PER_FILE:
                raise DatasetError(f"{f} has more than {RTT_ROWS_PER_FILE} rows, more than a seq can number")
            kept += 1
            mag = tuple(_num(cells[j], where(j)) for j in cols.mag)
            x, y = _rtt_gt(cells, cols, where)
            user = file_user
            if cols.user is not None:
                u = _num(cells[cols.user], where(cols.user))
                if u not in (1, 2):
                    raise DatasetError(
                        f"{where(cols.user)}: user {cells[cols.user].strip()} is neither 1 nor 2"
                    )
                user = int(u)
            seq = circle * 1_000_000 + file_user * RTT_ROWS_PER_FILE + i
            samples.append((seq, f"c{circle}-u{user}", x, y, rss, mag))
    used = [k for k in sorted(ap_xy) if heard[k]]
    if not used:
        raise DatasetError(f"{sdir}: no AP measured anything (every RSS is 0)")
    points = []
    for seq, split, x, y, rss, mag in samples:
        got = {k: v for k, v in rss.items() if k in used and v != RTT_NO_MEASUREMENT}
        points.append(
            ImportedPoint(
                seq=seq,
                kind="test" if split in test_split else "grid",
                x=x,
                y=y,
                rssi_dbm=got,
                rssi_spread_db=dict.fromkeys(got, 0.0),
                rssi_samples={k: [int(v)] for k, v in got.items() if v == int(v)},
                mag_ut=mag,
                mag_n=1,
                mag_spread_ut=(0.0, 0.0, 0.0),
                location=tile_label(x, y, tile),
                split=split,
            )
        )
    anchors = []
    for k in used:
        xy = ap_xy[k]
        placeholder = xy == RTT_PLACEHOLDER_XY
        anchors.append(
            {"id": k, "x": None if placeholder else xy[0], "y": None if placeholder else xy[1], "z": None}
        )
    unused = [k for k in sorted(ap_xy) if k not in used]
    notes = (
        f"rtt6 scenario {name} (haiyaoyu RTT-Indoor-localization-data-set): RSS of APs {used}"
        + (f" (APs {unused} measured nothing and are left out)" if unused else "")
        + f"; RSS 0 = not heard; one point per sample (every {every}"
        + (f", at most {max_rows} per file" if max_rows else "")
        + f"); magnetometer MagX/Y/Z, phone frame, uT; location = {tile:g} m tile of the ground truth; "
        "the True Distance columns are not read"
        + (f"; kind test = split {','.join(test_split)}" if test_split else "")
    )
    return Imported(
        anchors, points, {"source": f"dataset {folder.name}/{name} (rtt6)", "site": name, "notes": notes}
    )


def tile_label(x: float, y: float, size: float = 1.0) -> str:
    """The location label of the size-metre tile holding (x, y): "tile<ix>,<iy>", ix = floor(x / size)."""
    return f"tile{math.floor(x / size)},{math.floor(y / size)}"


# ------------------------------------------------------------------------------------------ storing


@dataclass(frozen=True)
class ImportResult:
    survey_id: int
    survey: str
    n_points: int
    summary: str
    seconds: float


def store_imported(db: str | os.PathLike, survey: str, data: Imported) -> int:
    """Write a checked dataset as a new survey in one transaction; a store this call created is removed
    again when that fails, so a failed import leaves nothing behind."""
    db = Path(db)
    existed = db.exists()
    try:
        with Store.open(db, create=True) as st:
            return st.import_survey(survey, _plan_sha(data.points), data.anchors, data.points, **data.meta)
    except BaseException:
        if not existed:
            for p in (db, db.with_name(db.name + "-wal"), db.with_name(db.name + "-shm")):
                p.unlink(missing_ok=True)
        raise


def _check_free(db: Path, survey: str) -> None:
    """Fail early, before reading a big dataset, when the store already holds that survey name."""
    if not survey or not survey.strip():
        raise DatasetError("a survey needs a non-empty name (--survey)")
    if db.is_file() and db.stat().st_size > 0:
        with Store.open(db, create=False) as st:
            if survey in {s.name for s in st.surveys()}:
                raise DatasetError(
                    f"{db} already holds a survey named '{survey}'; import under another --survey name"
                )
    elif db.exists() and db.is_dir():
        raise DatasetError(f"store {db} is a folder, not a file")
    elif not db.parent.is_dir():
        raise DatasetError(f"cannot create store {db}: the folder {db.parent} does not exist")


def _import(db, survey: str, read) -> ImportResult:
    db = Path(db)
    t0 = time.perf_counter()
    _check_free(db, survey)
    data = read()
    sid = store_imported(db, survey, data)
    return ImportResult(sid, survey, len(data.points), data.summary(), time.perf_counter() - t0)


def import_generic(path, db, survey: str, missing: float | None = None) -> ImportResult:
    """Import a generic fingerprint CSV as a new survey (docs/datasets.md)."""
    return _import(db, survey, lambda: read_generic(path, missing=missing))


def import_ipin2016(
    folder, db, survey: str, aps: int = 8, ap_ids=None, test_split=(), keep_without_mag: bool = False
) -> ImportResult:
    """Import both campaigns of the IPIN 2016 dataset (in place, from folder) as a new survey."""
    return _import(
        db,
        survey,
        lambda: read_ipin2016(
            folder, aps=aps, ap_ids=ap_ids, test_split=tuple(test_split), keep_without_mag=keep_without_mag
        ),
    )


def import_rtt6(
    folder, db, survey: str, scenario: str, every: int = 1, max_rows=None, tile: float = 1.0, test_split=()
) -> ImportResult:
    """Import one scenario of the rtt6 dataset (in place, from folder) as a new survey."""
    return _import(
        db,
        survey,
        lambda: read_rtt6(
            folder, scenario, every=every, max_rows=max_rows, tile=tile, test_split=tuple(test_split)
        ),
    )


# ----------------------------------------------------------------------------------------------- CLI


def register(sub) -> None:
    p = sub.add_parser(
        "import",
        help="import a real dataset (generic fingerprint CSV, ipin2016, rtt6) into the store as a survey",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Examples:\n"
        "  magfuse import --format generic --db real.sqlite --survey mine fingerprints.csv\n"
        "  magfuse import --format generic --db real.sqlite --survey old --missing -100 old.csv\n"
        "  magfuse import --format ipin2016 --db real.sqlite --survey ipin2016 --aps 8\n"
        "  magfuse import --format rtt6 --db real.sqlite --survey lab --scenario Laboratory --every 5\n\n"
        "ipin2016 and rtt6 are read in place from SOURCE, else from the dataset's folder under --root,\n"
        f"${DATASETS_ENV} or ../shared/datasets beside the repository. Nothing is written unless the whole\n"
        "source is valid; the survey is stored in one transaction. Formats: docs/datasets.md.",
    )
    p.add_argument("--format", required=True, choices=FORMATS, help="the source's format")
    p.add_argument(
        "--db", required=True, type=Path, help="the fingerprint store (SQLite file; created if new)"
    )
    p.add_argument("--survey", required=True, help="name of the new survey")
    p.add_argument("source", nargs="?", default=None, help="the CSV file (generic) or the dataset folder")
    p.add_argument(
        "--root", type=Path, default=None, help=f"folder holding the datasets (else ${DATASETS_ENV})"
    )
    p.add_argument(
        "--missing", type=float, default=None, help="generic: an RSSI value meaning not heard, e.g. -100"
    )
    p.add_argument(
        "--aps", type=int, default=None, help="ipin2016: anchors = the K APs most detected in campaign 1 (8)"
    )
    p.add_argument("--ap-ids", default=None, help="ipin2016: the AP columns to use instead, e.g. 107,106,104")
    p.add_argument(
        "--keep-without-mag",
        action="store_true",
        default=None,
        help="ipin2016: keep the places whose time window holds no magnetometer reading",
    )
    p.add_argument(
        "--scenario", default=None, help="rtt6: the scenario, e.g. Laboratory or 'Conference Room'"
    )
    p.add_argument("--every", type=int, default=None, help="rtt6: keep every N-th sample of each file (1)")
    p.add_argument("--max-rows", type=int, default=None, help="rtt6: keep at most N samples per file")
    p.add_argument("--tile", type=float, default=None, help="rtt6: location tile size, metres (1.0)")
    p.add_argument(
        "--test-split",
        default=None,
        help="ipin2016, rtt6: split labels whose points are stored as kind test, comma-separated, "
        "e.g. m2 (default none: every point is grid)",
    )
    p.set_defaults(func=_run)


_OPTIONS = {
    "missing": ("generic",),
    "aps": ("ipin2016",),
    "ap_ids": ("ipin2016",),
    "keep_without_mag": ("ipin2016",),
    "scenario": ("rtt6",),
    "every": ("rtt6",),
    "max_rows": ("rtt6",),
    "tile": ("rtt6",),
    "test_split": ("ipin2016", "rtt6"),
    "root": ("ipin2016", "rtt6"),
}


def _run(args) -> int:
    for opt, fmts in _OPTIONS.items():
        if getattr(args, opt) is not None and args.format not in fmts:
            flag = "--" + opt.replace("_", "-")
            raise DatasetError(f"{flag} applies to --format {' and '.join(fmts)}, not {args.format}")
    test_split = None
    if args.test_split is not None:
        test_split = tuple(s.strip() for s in args.test_split.split(",") if s.strip())
    if args.format == "generic":
        if args.source is None:
            raise DatasetError("--format generic needs the CSV file to import as SOURCE")
        r = import_generic(args.source, args.db, args.survey, missing=args.missing)
    elif args.format == "ipin2016":
        ap_ids = None
        if args.ap_ids is not None:
            try:
                ap_ids = [int(a) for a in args.ap_ids.split(",")]
            except ValueError:
                raise DatasetError(
                    f"--ap-ids takes AP column numbers like 107,106,104, not {args.ap_ids!r}"
                ) from None
        folder = dataset_dir("ipin2016", args.source, args.root)
        r = import_ipin2016(
            folder,
            args.db,
            args.survey,
            aps=8 if args.aps is None else args.aps,
            ap_ids=ap_ids,
            test_split=test_split or (),
            keep_without_mag=bool(args.keep_without_mag),
        )
    else:
        if args.scenario is None:
            raise DatasetError("--format rtt6 needs --scenario, e.g. --scenario Laboratory")
        folder = dataset_dir("rtt6", args.source, args.root)
        r = import_rtt6(
            folder,
            args.db,
            args.survey,
            scenario=args.scenario,
            every=1 if args.every is None else args.every,
            max_rows=args.max_rows,
            tile=1.0 if args.tile is None else args.tile,
            test_split=test_split or (),
        )
    print(f"imported survey {r.survey} into {args.db}: {r.summary} ({r.seconds:.1f} s)")
    return 0
