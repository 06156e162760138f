"""The generic fingerprint CSV, both ways: read() imports one, write() is what `magfuse export-csv` writes.

    data = generic.read("fingerprints.csv", missing=-100)    # Imported: anchors, PointRecords, meta
                                                              # (anchor positions: fingerprints.anchors.csv)
    generic.write(store.load_survey("lab-1"), "lab-1.csv")  # one row per point
    generic.write(store.load_survey("lab-1", samples=True), "samples.csv", samples=True)  # per raw sample
    data, tracks = generic.read_tracks("walks.csv")          # and {seq: (track, t)} of the t, track columns

One row per point (one scan of a location): seq, kind, x, y, heading_deg, rssi_<anchor id>..., bx, by, bz
and optionally location, split, t and track (docs/datasets.md, "The generic fingerprint CSV"; docs/store.md,
"CSV export"). An empty rssi_<id> cell means the anchor was not heard, empty bx, by, bz no magnetometer
reading. Numbers are written as Python's shortest round-trip text, so exporting an imported export gives
the same file byte for byte. The per-sample form (write(..., samples=True)) is for audits, not for import.
"""

from __future__ import annotations

import csv
import math
import os
import re
from collections import Counter
from pathlib import Path

import numpy as np

from magfuse.atomic import atomic_write
from magfuse.checks import ANCHOR_ID_MAX, SQLITE_INT_MAX
from magfuse.datasets.reading import NUMBER, DatasetError, Imported, csv_rows, number
from magfuse.plan import KINDS
from magfuse.records import MagReading, PointRecord, RssiReading
from magfuse.store import SurveyTable

# ------------------------------------------------------------------------------------------- reading

COLUMNS = (
    "seq", "kind", "x", "y", "heading_deg", "split", "location", "bx", "by", "bz", "t", "track", "odo_dx", "odo_dy",
)  # fmt: skip
_RSSI_COLUMN = re.compile(r"rssi_(\d+)")


def read(path: str | os.PathLike, missing: float | None = None) -> Imported:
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
    parsed: list[tuple] = []  # (seq, kind, x, y, heading, rssi, mag, split, line, location)
    seq_line: dict[int, int] = {}
    for line, cells in csv_rows(path):
        if cells[0].lstrip().startswith("#"):
            continue
        if header is None:
            header, cols, anchors = _header(cells, path, line)
            continue
        if len(cells) != len(header):
            raise DatasetError(
                f"{path}, line {line}: the row has {len(cells)} cells but the header has {len(header)} columns"
            )
        parsed.append(_row(cells, header, cols, anchors, missing, path, line, seq_line))
    if header is None:
        raise DatasetError(f"{path} is empty; a generic fingerprint CSV starts with a header line")
    if not parsed:
        raise DatasetError(f"{path} has a header but no data rows")
    if "t" in cols or "track" in cols:
        _track_cells(path)  # checked here too, so an import refuses what read_tracks() would
    if "seq" not in cols:
        parsed = [(i, *r[1:]) for i, r in enumerate(parsed)]
    # Without a location column, rows at the same x, y are repeated scans of one location.
    if "location" not in cols:
        at = Counter((r[2], r[3]) for r in parsed)
        parsed = [(*r[:9], f"xy:{_fmt(r[2])},{_fmt(r[3])}" if at[(r[2], r[3])] > 1 else None) for r in parsed]
    points = [  # one reading per heard anchor and per field: a row does not say how many it averages
        PointRecord(
            seq,
            kind,
            x,
            y,
            heading,
            rssi=tuple(RssiReading(aid, 1, v) for aid, v in rssi.items()),
            mag=None if mag is None else MagReading(1, mag),
            split=split,
            location=location,
        )
        for seq, kind, x, y, heading, rssi, mag, split, _line, location in parsed
    ]
    at = side_anchors(path, [aid for aid, _ in anchors])
    return Imported(
        [{"id": aid, **at.get(aid, {"x": None, "y": None, "z": None})} for aid, _ in anchors],
        points,
        {"source": f"generic CSV {path.name}", "plan_name": path.name},
    )


def anchors_path(path: str | os.PathLike) -> Path:
    """The anchors side file of a generic CSV: fingerprints.csv -> fingerprints.anchors.csv beside it."""
    path = Path(path)
    return path.with_name(path.stem + ".anchors.csv")


def side_anchors(path: Path, ids: list[int]) -> dict[int, dict]:
    """{anchor id: {"x", "y", "z"}} of the CSV's anchors side file (anchors_path: columns id, x, y and
    optionally z, metres in the survey's frame), {} where there is none; an anchor it leaves out stays
    without a position. Every problem is a DatasetError naming the line."""
    side = anchors_path(path)
    if not side.exists():
        return {}
    out: dict[int, dict] = {}
    head: list[str] | None = None
    for line, cells in csv_rows(side):
        if cells[0].lstrip().startswith("#"):
            continue
        where = f"{side}, line {line}"
        if head is None:
            head = [c.strip() for c in cells]
            if head[:3] != ["id", "x", "y"] or head[3:] not in ([], ["z"]):
                raise DatasetError(
                    f"{where}: an anchors file's header is id,x,y or id,x,y,z, not {','.join(head)}"
                )
            continue
        if len(cells) != len(head):
            raise DatasetError(
                f"{where}: the row has {len(cells)} cells but the header has {len(head)} columns"
            )
        aid = number(cells[0], where)
        if aid != int(aid) or int(aid) not in ids:
            raise DatasetError(f"{where}: anchor {cells[0].strip()} has no rssi_<id> column in {path.name}")
        if int(aid) in out:
            raise DatasetError(f"{where}: anchor {int(aid)} is given twice")
        xyz = [number(c, where, " (metres)") for c in cells[1:]]
        out[int(aid)] = {"x": xyz[0], "y": xyz[1], "z": xyz[2] if len(xyz) > 2 else None}
    if head is None:
        raise DatasetError(f"{side} is empty; an anchors file starts with the header id,x,y")
    return out


def read_tracks(path: str | os.PathLike, missing: float | None = None) -> tuple[Imported, dict]:
    """read() and the file's tracks: {seq: (track label, t seconds)} for every row with a track label.

    The store does not keep t and track (docs/datasets.md): track evaluation reads them from the CSV."""
    data = read(path, missing)
    cells = _track_cells(Path(path))
    return data, {p.seq: c for p, c in zip(data.points, cells, strict=True) if c is not None}


def read_odometry(path: str | os.PathLike) -> np.ndarray | None:
    """The odo_dx, odo_dy columns of a tracks CSV (docs/datasets.md): per data row the robot's odometry, its
    displacement in the plan frame (m) since the track's previous row, NaN where the cells are empty; None
    without the columns. DatasetError naming the line: one column without the other, a cell that is not a
    finite number, or one of a row's two cells empty."""
    path = Path(path)
    header, at, body = _header_and_rows(path)
    if ("odo_dx" in header) != ("odo_dy" in header):
        raise DatasetError(f"{path}, line {at}: odo_dx and odo_dy come together (the odometry in m)")
    if "odo_dx" not in header:
        return None
    jx, jy = header.index("odo_dx"), header.index("odo_dy")
    out = np.full((len(body), 2), np.nan)
    for i, (line, cells) in enumerate(body):
        a, b = cells[jx].strip(), cells[jy].strip()
        if bool(a) != bool(b):
            raise DatasetError(f"{path}, line {line}: the row has one of odo_dx, odo_dy and not the other")
        if a:
            out[i] = (
                number(a, f"{path}, line {line}, column {jx + 1} 'odo_dx'"),
                number(b, f"{path}, line {line}, column {jy + 1} 'odo_dy'"),
            )
    return out


def _header_and_rows(path: Path) -> tuple[list[str], int, list[tuple[int, list[str]]]]:
    """(the header's column names, lowercased; its line; each data row's (line, cells)), comment lines
    skipped: for the columns read() leaves to others (t, track, odo_dx, odo_dy)."""
    header: list[str] | None = None
    at, body = 0, []
    for line, cells in csv_rows(path):
        if cells[0].lstrip().startswith("#"):
            continue
        if header is None:
            header, at = [c.strip().lower() for c in cells], line
        else:
            body.append((line, cells))
    return header or [], at, body


def _track_cells(path: Path) -> list[tuple[str, float] | None]:
    """(track, t) of each data row (None without a track label), checked: t a finite number, a track
    label needs a t, and the rows of one track come in increasing t."""
    header, at, body = _header_and_rows(path)
    if "track" in header and "t" not in header:
        raise DatasetError(f"{path}, line {at}: a track column needs a t column (seconds)")
    jt = header.index("t") if "t" in header else None
    jk = header.index("track") if "track" in header else None
    out: list[tuple[str, float] | None] = []
    last: dict[str, tuple[float, int]] = {}  # track -> (t, line) of its latest row
    for line, cells in body:
        text = cells[jt].strip() if jt is not None else ""
        t = number(text, f"{path}, line {line}, column {jt + 1} 't'") if text and jt is not None else None
        label = cells[jk].strip() if jk is not None else ""
        if not label:
            out.append(None)
            continue
        if t is None:
            raise DatasetError(f"{path}, line {line}: the row is on track '{label}' but its t cell is empty")
        if label in last and t <= last[label][0]:
            raise DatasetError(
                f"{path}, line {line}, column {(jt or 0) + 1} 't': {text} is not after t = {last[label][0]!r} "
                f"on line {last[label][1]}; the rows of track '{label}' must come in time order"
            )
        last[label] = (t, line)
        out.append((label, t))
    return out


def _header(cells: list[str], path: Path, line: int):
    names = [c.strip().lower() for c in cells]
    cols: dict[str, int] = {}
    anchors: list[tuple[int, int]] = []
    for j, name in enumerate(names):
        where = f"{path}, line {line}, column {j + 1} '{cells[j].strip()}'"
        m = _RSSI_COLUMN.fullmatch(name)
        if m:
            aid = int(m.group(1))
            if aid > ANCHOR_ID_MAX:
                raise DatasetError(f"{where}: anchor id {aid} is not one of 0..{ANCHOR_ID_MAX}")
            if any(a == aid for a, _ in anchors):
                raise DatasetError(f"{where}: anchor {aid} has two rssi columns")
            anchors.append((aid, j))
            continue
        if name not in COLUMNS:
            if not name:
                raise DatasetError(f"{path}, line {line}, column {j + 1}: the header cell is empty")
            if names[0] and NUMBER.fullmatch(names[0]):
                raise DatasetError(
                    f"{path}, line {line}: the header is missing; the first line must name the columns"
                )
            raise DatasetError(
                f"{where}: unknown column; a generic CSV has x, y, rssi_<anchor id> columns and optionally "
                f"{', '.join(c for c in COLUMNS if c not in ('x', 'y'))}"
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


def _row(cells, header, cols, anchors, missing, path, line, seq_line):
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
        if int(t) > SQLITE_INT_MAX:
            raise DatasetError(
                f"{where(cols['seq'])}: seq {t} is above {SQLITE_INT_MAX}, the store's largest"
            )
        seq = int(t)
        if seq in seq_line:
            raise DatasetError(f"{where(cols['seq'])}: seq {seq} was already used on line {seq_line[seq]}")
        seq_line[seq] = line
    kind = cell("kind") or "grid"
    if kind not in KINDS:
        raise DatasetError(f"{where(cols['kind'])}: kind '{kind}' is neither grid nor test")
    x = number(cells[cols["x"]], where(cols["x"]))
    y = number(cells[cols["y"]], where(cols["y"]))
    heading = None
    if cell("heading_deg"):
        heading = number(cells[cols["heading_deg"]], where(cols["heading_deg"]))
    rssi = {}
    hint = " (leave the cell empty when the anchor was not heard)"
    for aid, j in anchors:
        if not cells[j].strip():
            continue
        v = number(cells[j], where(j), hint)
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
            mag = tuple(number(cells[cols[c]], where(cols[c])) for c in ("bx", "by", "bz"))
    split = cell("split") or None
    location = cell("location") or None
    return seq, kind, x, y, heading, rssi, mag, split, line, location


def _fmt(v: float) -> str:
    v = float(v)
    return repr(0.0 if v == 0 else v)


# ------------------------------------------------------------------------------------------- writing


def write(t: SurveyTable, out: str | os.PathLike, samples: bool = False, tracks: dict | None = None) -> int:
    """Write survey t as CSV, atomically; returns the data rows written. samples: one row per raw sample
    (t must then be loaded with samples=True) instead of one per point. tracks ({seq: (track, t)}, as
    read_tracks() gives) adds the t and track columns to a per-point file."""
    with atomic_write(out, newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        out_rows = _sample_rows(t) if samples else _point_rows(t, tracks)
        w.writerow(next(out_rows))  # the header
        count = 0
        for r in out_rows:
            w.writerow(r)
            count += 1
    return count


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


_PLAN_COLUMNS = ["seq", "kind", "x", "y", "heading_deg"]  # the columns every row starts with


def _plan_cells(t: SurveyTable, i: int) -> list[str]:
    return [
        _cell(int(t.seq[i])),
        str(t.kind[i]),
        _cell(t.xy[i, 0]),
        _cell(t.xy[i, 1]),
        _cell(t.heading_deg[i]),
    ]


def _point_rows(t: SurveyTable, tracks: dict | None = None):
    wl, ws = _label_columns(t)
    labels = ["location"] * wl + ["split"] * ws + ["t", "track"] * bool(tracks)
    yield [*_PLAN_COLUMNS, *(f"rssi_{a}" for a in t.anchor_ids), "bx", "by", "bz", *labels]
    for i in range(len(t)):
        on = tracks.get(int(t.seq[i])) if tracks else None
        yield [
            *_plan_cells(t, i),
            *(_cell(v) for v in t.rssi_mean[i]),
            *(_cell(v) for v in t.mag_ut[i]),
            *_label_cells(t, i, wl, ws),
            *([] if not tracks else ["", ""] if on is None else [_cell(float(on[1])), on[0]]),
        ]


def _sample_rows(t: SurveyTable):
    assert t.rssi_samples is not None and t.mag_counts is not None
    wl, ws = _label_columns(t)
    yield [
        *_PLAN_COLUMNS,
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
        head = _plan_cells(t, i)
        for k in range(max(k_rssi, k_mag, 1)):
            rssi = [
                _int_cell(t.rssi_samples[i, j, k]) if k < t.rssi_samples.shape[2] else ""
                for j in range(len(t.anchor_ids))
            ]
            counts = [_int_cell(v) for v in t.mag_counts[i, k]] if k < k_mag else ["", "", ""]
            yield [*head, str(k), *rssi, gain, *counts, *_label_cells(t, i, wl, ws)]


def _int_cell(v) -> str:
    return "" if math.isnan(v) else str(int(v))
