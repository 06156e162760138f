"""What every dataset reader shares: the error it raises, what it returns, and reading CSV cells.

    for line, cells in csv_rows(path):                     # non-blank lines of a CSV file, with numbers
        x = number(cells[0], f"{path}, line {line}, column 1 'x'")

A reader (generic, ipin2016, rtt6) checks its whole source and returns an Imported: the survey's anchors,
its magfuse.records.PointRecord points and its metadata. A problem is a DatasetError naming the file, the
line and the column.
"""

from __future__ import annotations

import csv
import io
import math
import re
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from magfuse.errors import UserError
from magfuse.plan import KINDS, PlanPoint, plan_sha256
from magfuse.records import PointRecord

NUMBER = re.compile(r"[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?")
_NONFINITE = re.compile(r"[+-]?(nan|inf|infinity)", re.IGNORECASE)


class DatasetError(UserError):
    """A dataset that cannot be imported; one sentence naming the file (and line and column) and the problem."""


@dataclass
class Imported:
    """A dataset read and checked, ready for Store.import_survey."""

    anchors: list[dict]  # {"id", "x", "y", "z"}, None where unknown
    points: list[PointRecord]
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

    def plan_sha256(self) -> str:
        """The survey's plan identity: the sha256 of the plan its points make (docs/store.md, Plans)."""
        return plan_sha256([PlanPoint(p.seq, p.kind, p.x, p.y, p.heading_deg) for p in self.points])


def read_text(path: Path) -> str:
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


def csv_rows(path: Path, delimiter: str = ","):
    """(line number, cells) of each non-blank line of a CSV file."""
    reader = csv.reader(io.StringIO(read_text(path), newline=""), delimiter=delimiter)
    try:
        for cells in reader:
            if cells:
                yield reader.line_num, cells
    except csv.Error as exc:
        raise DatasetError(f"{path}, line {reader.line_num}: not valid CSV ({exc})") from None


def number(text: str, where: str, what: str = "") -> float:
    """A finite decimal number from a cell, else a DatasetError naming where (file, line, column)."""
    t = text.strip()
    if NUMBER.fullmatch(t) and math.isfinite(float(t)):
        return float(t)
    if NUMBER.fullmatch(t):
        raise DatasetError(f"{where}: '{t}' is too large, a value must be a finite number{what}")
    if _NONFINITE.fullmatch(t):
        raise DatasetError(f"{where}: '{t}' is not allowed, a value must be a finite number{what}")
    if not t:
        raise DatasetError(f"{where}: the cell is empty but a number is required")
    raise DatasetError(f"{where}: '{t}' is not a number{what}")
