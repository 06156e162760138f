"""Argument checks the verbs share, each refusing a bad value with one sentence (a UserError) before a verb
creates, opens or sends anything.

    n = checks.whole("--samples", args.samples, 1, 64)            # a whole number in a range
    rate = checks.finite("--rate", args.rate, 0.0, 1000.0)         # a finite number in a range
    checks.output_file(args.out, "--out")                          # a file that can be written there
    checks.seed(args.seed)                                         # 0 .. 2^32 - 1
    box = checks.box("--box", "0,0,3,8", floor=(0, 0, 12, 8))       # a part of the floor, x0,y0,x1,y1 m

The numeric bounds of the stored and sent formats live here too: SQLite's 64-bit integers, the board's
u8 anchor ids, the wire's u32 sequence numbers.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

from magfuse.errors import UserError

SQLITE_INT_MAX = 2**63 - 1  # SQLite INTEGER: a signed 64-bit integer
U32_MAX = 2**32 - 1  # the wire's point_seq and POSITION seq
ANCHOR_ID_MAX = 255  # anchor ids travel as one byte (wire, board.json, the int8 artifact)
SEED_MAX = 2**32 - 1


def whole(name: str, value: int, lo: int, hi: int | None = None) -> int:
    """value if it is a whole number in lo..hi (hi None: no upper bound), else a UserError naming name."""
    if isinstance(value, bool) or not isinstance(value, int) or value < lo or (hi is not None and value > hi):
        span = f"{lo}..{hi}" if hi is not None else f"at least {lo}"
        raise UserError(f"{name} must be a whole number {span}, not {value!r}")
    return value


def finite(
    name: str, value: float, lo: float | None = None, hi: float | None = None, unit: str = ""
) -> float:
    """value if it is a finite number in [lo, hi] (either bound None: open), else a UserError naming name."""
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    ok = ok and (lo is None or value >= lo) and (hi is None or value <= hi)
    if not ok:
        if lo is not None and hi is not None:
            span = f" in {lo:g}..{hi:g}"
        elif lo is not None:
            span = f" of at least {lo:g}"
        elif hi is not None:
            span = f" of at most {hi:g}"
        else:
            span = ""
        raise UserError(f"{name} must be a finite number{span}{unit}, not {value!r}")
    return float(value)


def positive(name: str, value: float, unit: str = "") -> float:
    """value if it is a finite number > 0, else a UserError naming name."""
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, float))
        or not (math.isfinite(value) and value > 0)
    ):
        raise UserError(f"{name} must be a finite number above 0{unit}, not {value!r}")
    return float(value)


def seed(value: int, name: str = "--seed") -> int:
    """A seed: a whole number 0 .. 2^32 - 1."""
    return whole(name, value, 0, SEED_MAX)


def box(name: str, text: str, floor: tuple | None = None) -> tuple:
    """(x0, y0, x1, y1) in metres from "x0,y0,x1,y1" with x0 < x1 and y0 < y1, overlapping floor (x0, y0, x1,
    y1) where given, else a UserError naming name."""
    try:
        v = [float(s) for s in text.split(",")]
    except ValueError:
        v = []
    if len(v) != 4 or not all(math.isfinite(x) for x in v) or not (v[0] < v[2] and v[1] < v[3]):
        raise UserError(f"{name} is x0,y0,x1,y1 in metres with x0 < x1 and y0 < y1, not {text!r}")
    if floor is not None and not (
        v[0] < floor[2] and floor[0] < v[2] and v[1] < floor[3] and floor[1] < v[3]
    ):
        raise UserError(
            f"{name} {text} lies outside the floor (x {floor[0]:g}-{floor[2]:g} m, y {floor[1]:g}-{floor[3]:g} m)"
        )
    return tuple(v)


def anchor_id(value, where: str) -> int:
    """An anchor id: a whole number 0..255 (one byte on the wire and in the int8 artifact)."""
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= ANCHOR_ID_MAX:
        raise UserError(f"{where}: an anchor id is a whole number 0..{ANCHOR_ID_MAX}, not {value!r}")
    return value


def read_only_fs(folder: Path) -> bool:
    """Whether folder lies on a file system mounted read-only."""
    try:
        return bool(os.statvfs(folder).f_flag & os.ST_RDONLY)
    except OSError:
        return False


def folder_writable(folder: Path) -> bool:
    """Whether new files can be made in folder (not a read-only mount, write permission)."""
    return folder.is_dir() and not read_only_fs(folder) and os.access(folder, os.W_OK | os.X_OK)


def writable_folder(folder: Path, what: str) -> None:
    """A UserError unless files can be created in folder: it exists, is a folder, is writable."""
    if not folder.is_dir():
        raise UserError(f"cannot write {what}: the folder {folder} does not exist")
    if read_only_fs(folder):
        raise UserError(f"cannot write {what}: the folder {folder} is on a read-only file system")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise UserError(f"cannot write {what}: the folder {folder} is not writable")


def output_file(path: str | os.PathLike, flag: str = "--out") -> Path:
    """A file a verb will write (atomically, magfuse.atomic): checked before the verb does any work."""
    path = Path(path)
    if path.is_dir():
        raise UserError(f"cannot write {path} ({flag}): it is a folder")
    writable_folder(path.parent, f"{path} ({flag})")
    return path


def output_folder(path: str | os.PathLike, flag: str = "--out") -> Path:
    """A folder a verb will create (with its parents) or write into: not a file, not read-only."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise UserError(f"cannot write into {path} ({flag}): it is a file, not a folder")
    existing = path
    while not existing.exists():
        existing = existing.parent
    if not existing.is_dir():
        raise UserError(f"cannot create {path} ({flag}): {existing} is a file, not a folder")
    writable_folder(existing, f"into {path} ({flag})")
    return path
