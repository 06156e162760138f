"""The 6-scenario RTT/RSS/magnetometer dataset (haiyaoyu), one scenario, read in place.

    data = rtt6.read(folder, "Laboratory", every=5)   # Imported: one PointRecord per sample (a scan)
    rtt6.scenarios(folder)                            # the scenario folders

Only the columns rtt6.columns() picks are read: the "APk True Distance (m)" columns are computed from the
ground truth, a leak, and are never read. docs/datasets.md, "rtt6", says how samples, anchors, splits and
locations are mapped.
"""

from __future__ import annotations

import ast
import math
import os
import re
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from magfuse.datasets.reading import DatasetError, Imported, csv_rows, number
from magfuse.records import MagReading, PointRecord, RssiReading

FOLDER = "rtt_rss_mag_6scenarios"  # the dataset's folder under the datasets root
NO_MEASUREMENT = 0.0  # RSS 0 dBm means "no measurement from this AP in this sample"
PLACEHOLDER_XY = (10000.0, 10000.0)  # AP position of an unused AP (Shopping Mall)
FILES = {"13": 1, "24": 2}  # <circle>13.csv is phone M1 (user 1), <circle>24.csv phone M2 (user 2)
ROWS_PER_FILE = 100_000  # seq = circle * 10**6 + file user * 10**5 + row index


@dataclass(frozen=True)
class Columns:
    """The columns of an rtt6 sample file that the importer reads, by index; nothing else is read."""

    rss: dict[int, int]  # AP number -> index of "APk RSS (dBm)"
    mag: tuple[int, int, int]  # MagX, MagY, MagZ
    gt: tuple[int, ...]  # (i,) for the string "[x, y]" layout, (ix, iy) for the numeric one
    user: int | None  # the "user" column, where there is one

    def indexes(self) -> list[int]:
        return [*self.rss.values(), *self.mag, *self.gt, *([] if self.user is None else [self.user])]


def columns(header: list[str], ap_numbers, where: str) -> Columns:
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
    cols = Columns(rss, mag, gt, names.index("user") if "user" in names else None)
    assert not any("True Distance" in names[i] for i in cols.indexes())  # never the ground-truth leak
    return cols


def scenarios(folder: str | os.PathLike) -> list[str]:
    """The scenario folders of the rtt6 dataset."""
    return sorted(
        p.name for p in Path(folder).iterdir() if p.is_dir() and (p / f"AP_idx_{p.name}.csv").is_file()
    )


def _scenario_dir(folder: Path, scenario: str) -> Path:
    def key(s: str) -> str:
        return re.sub(r"[\s_-]+", "", s).lower()

    found = [s for s in scenarios(folder) if key(s) == key(scenario)]
    if not found:
        known = ", ".join(scenarios(folder)) or "none"
        raise DatasetError(f"{folder} has no rtt6 scenario '{scenario}' (it has: {known})")
    return folder / found[0]


def _aps(path: Path) -> dict[int, tuple[float, float]]:
    aps = {}
    for line, cells in csv_rows(path):
        name = cells[0].strip()
        if line == 1 and not name.upper().startswith("AP"):
            continue  # the header ",x,y"
        m = re.fullmatch(r"AP(\d+)", name, re.IGNORECASE)
        if not m or len(cells) != 3:
            raise DatasetError(f"{path}, line {line}: expected APk,x,y, found '{','.join(cells)}'")
        aps[int(m.group(1))] = (
            number(cells[1], f"{path}, line {line}, column 2 'x'"),
            number(cells[2], f"{path}, line {line}, column 3 'y'"),
        )
    if not aps:
        raise DatasetError(f"{path} lists no AP")
    return aps


def _ground_truth(cells: list[str], cols: Columns, where) -> tuple[float, float]:
    if len(cols.gt) == 2:
        return number(cells[cols.gt[0]], where(cols.gt[0])), number(cells[cols.gt[1]], where(cols.gt[1]))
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


def read(
    folder: str | os.PathLike,
    scenario: str,
    every: int = 1,
    max_rows: int | None = None,
    tile: float = 1.0,
    test_split: tuple[str, ...] = (),
    walks: dict | None = None,
) -> Imported:
    """One scenario of the rtt6 dataset: one point per sample (a single scan), docs/datasets.md.

    Anchors are the scenario's APs that measured anything (AP_idx positions); RSS 0 = not heard. Every
    `every`-th sample of each file is kept, at most max_rows per file. split = "c<circle>-u<user>";
    location = the tile of the ground truth on a `tile`-metre grid. walks, a dict, is filled with
    {seq: (walk, t seconds)} (read_walks()).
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
    ap_xy = _aps(sdir / f"AP_idx_{name}.csv")
    files = []
    for circle_dir in sorted(
        (p for p in sdir.iterdir() if p.is_dir() and p.name.isdigit()), key=lambda p: int(p.name)
    ):
        for suffix, file_user in FILES.items():
            f = circle_dir / f"{circle_dir.name}{suffix}.csv"
            if f.is_file():
                files.append((int(circle_dir.name), file_user, f))
    if not files:
        raise DatasetError(f"{sdir} holds no sample file <circle>/<circle>13.csv or <circle>24.csv")
    heard = Counter()
    samples = []  # (seq, user, x, y, {ap: rss}, (mx, my, mz)) of the kept rows
    for circle, file_user, f in files:
        rows = csv_rows(f)
        try:
            _, header = next(rows)
        except StopIteration:
            raise DatasetError(f"{f} is empty") from None
        cols = columns(header, sorted(ap_xy), f"{f}, line 1")
        names = [h.strip() for h in header]
        stamp = next((j for j, n in enumerate(names) if re.fullmatch(r"M[12] Time Stamp \(ms\)", n)), None)
        if walks is not None and stamp is None:
            raise DatasetError(f"{f}, line 1: the header has no time stamp column (M1 Time Stamp (ms))")
        kept = 0
        last_t = -math.inf
        for i, (line, cells) in enumerate(rows):

            def where(j: int, line=line, f=f, names=names) -> str:
                return f"{f}, line {line}, column {j + 1} '{names[j]}'"

            if len(cells) != len(names):
                raise DatasetError(
                    f"{f}, line {line}: the row has {len(cells)} cells but the header {len(names)}"
                )
            rss = {k: number(cells[j], where(j)) for k, j in cols.rss.items()}
            for k, v in rss.items():
                heard[k] += v != NO_MEASUREMENT
            if i % every or (max_rows is not None and kept >= max_rows):
                continue  # still read above: an AP is unused only if it measured nothing in any row
            if i >= ROWS_PER_FILE:
                raise DatasetError(f"{f} has more than {ROWS_PER_FILE} rows, more than a seq can number")
            kept += 1
            mag = tuple(number(cells[j], where(j)) for j in cols.mag)
            x, y = _ground_truth(cells, cols, where)
            user = file_user
            if cols.user is not None:
                u = number(cells[cols.user], where(cols.user))
                if u not in (1, 2):
                    raise DatasetError(
                        f"{where(cols.user)}: user {cells[cols.user].strip()} is neither 1 nor 2"
                    )
                user = int(u)
            seq = circle * 1_000_000 + file_user * ROWS_PER_FILE + i
            samples.append((seq, f"c{circle}-u{user}", x, y, rss, mag))
            if walks is not None and stamp is not None:
                t = number(cells[stamp], where(stamp)) / 1000.0
                if t <= last_t:
                    raise DatasetError(
                        f"{where(stamp)}: the time stamp {cells[stamp].strip()} ms is not after the "
                        "previous row's (a walk's rows come in time order)"
                    )
                last_t = t
                walks[seq] = (f"c{circle}-u{user}", t)
    used = [k for k in sorted(ap_xy) if heard[k]]
    if not used:
        raise DatasetError(f"{sdir}: no AP measured anything (every RSS is 0)")
    points = []
    for seq, split, x, y, rss, mag in samples:
        got = {k: v for k, v in rss.items() if k in used and v != NO_MEASUREMENT}
        points.append(
            PointRecord(
                seq=seq,
                kind="test" if split in test_split else "grid",
                x=x,
                y=y,
                # a single scan: one reading per heard AP (its integer dBm, where it is one), spread 0
                rssi=tuple(
                    RssiReading(k, 1, v, 0.0, (int(v),) if v == int(v) else ()) for k, v in got.items()
                ),
                mag=MagReading(1, mag, (0.0, 0.0, 0.0)),
                location=tile_label(x, y, tile),
                split=split,
            )
        )
    anchors = []
    for k in used:
        xy = ap_xy[k]
        placeholder = xy == PLACEHOLDER_XY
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


def read_walks(folder: str | os.PathLike, scenario: str, **kw) -> tuple[Imported, dict]:
    """read() and its walks: {seq: (walk, t)} of every kept sample, walk = "c<circle>-u<user>" (one
    file: one phone walking the loop), t its time stamp in seconds since the walk began. A walk's seqs
    increase with t."""
    walks: dict = {}
    return read(folder, scenario, walks=walks, **kw), walks


def tile_label(x: float, y: float, size: float = 1.0) -> str:
    """The location label of the size-metre tile holding (x, y): "tile<ix>,<iy>", ix = floor(x / size)."""
    return f"tile{math.floor(x / size)},{math.floor(y / size)}"
