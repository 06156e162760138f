"""Survey plans: the ordered list of points a survey visits, as a small CSV (docs/store.md, "Plans").

    >>> pts = grid_plan(load_scenario("lab"), with_test=True)     # 1408 grid + 20 test points
    >>> sha = write_plan("plan.csv", pts)
    >>> plan = load_plan("plan.csv")
    >>> len(plan.points), plan.sha256 == sha
    (1428, True)

A plan file is `seq,kind,x,y[,heading_deg]` with that header; blank lines and lines starting with `#` are
skipped. Its identity (`sha256`) is the hash of its canonical text, which is exactly what `write_plan`
writes, so `sha256sum plan.csv` of a written plan matches and a reformatted copy of a plan (other number
formatting, CRLF, comments) is still the same plan.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import io
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from magfuse.checks import U32_MAX, finite, output_file
from magfuse.errors import UserError

if TYPE_CHECKING:
    from magfuse.sim.scenario import Scenario

KINDS = ("grid", "test")
SEQ_MAX = U32_MAX  # a point's seq travels as the wire's u32 point_seq
HEADING_LIMIT_DEG = 360.0  # headings in -360..360, as the link sends them (BoardLink.set_heading)
MAX_POINTS = 100_000  # a plan grid larger than this is refused (a 0.2 s point each: 5.6 hours)
COLUMNS = ("seq", "kind", "x", "y")
HEADING_COLUMN = "heading_deg"
_HEADER_HINT = "seq,kind,x,y[,heading_deg]"


@dataclass(frozen=True)
class PlanPoint:
    """One point to survey: seq is its index in the plan; heading_deg is None when the plan gives none."""

    seq: int
    kind: str
    x: float
    y: float
    heading_deg: float | None = None


class Plan(NamedTuple):
    """A validated plan: its points in survey order and the sha256 of its canonical text."""

    points: list[PlanPoint]
    sha256: str


class PlanError(UserError):
    """A plan file that cannot be used; the message names the file, the line and the problem."""


# ------------------------------------------------------------------------------------------- reading


def load_plan(path: str | os.PathLike) -> Plan:
    """Read and validate a plan CSV; every problem is a PlanError naming the line."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise PlanError(f"plan {path} does not exist") from None
    except OSError as exc:
        raise PlanError(f"cannot read plan {path}: {exc.strerror or exc}") from None
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise PlanError(f"plan {path} is not UTF-8 text (byte {exc.start})") from None
    return parse_plan(text, source=str(path))


def parse_plan(text: str, source: str = "plan") -> Plan:
    """Validate plan text (see load_plan); source names the file in messages."""
    reader = csv.reader(io.StringIO(text, newline=""))
    header: list[str] | None = None
    points: list[PlanPoint] = []
    seen: dict[int, int] = {}  # seq -> line it was first used on
    try:
        for row in reader:
            line = reader.line_num
            if not row or all(not c.strip() for c in row) or row[0].lstrip().startswith("#"):
                continue
            cells = [c.strip() for c in row]
            if header is None:
                header = _check_header(cells, source, line)
                continue
            point = _parse_row(cells, header, source, line)
            if point.seq in seen:
                raise PlanError(
                    f"{source} line {line}: seq {point.seq} is already used on line {seen[point.seq]}"
                )
            seen[point.seq] = line
            points.append(point)
    except csv.Error as exc:
        raise PlanError(f"{source} line {reader.line_num}: not valid CSV ({exc})") from None
    if header is None:
        raise PlanError(f"{source} is empty; a plan starts with the header line {_HEADER_HINT}")
    if not points:
        raise PlanError(f"{source} has a header but no points")
    return Plan(points, plan_sha256(points))


def _check_header(cells: list[str], source: str, line: int) -> list[str]:
    names = [c.lower() for c in cells]
    if names in (list(COLUMNS), [*COLUMNS, HEADING_COLUMN]):
        return names
    found = ",".join(cells)
    if names and names[0] not in COLUMNS and _is_int(names[0]):
        raise PlanError(f"{source} line {line}: the header is missing; a plan starts with {_HEADER_HINT}")
    raise PlanError(f"{source} line {line}: the header must be {_HEADER_HINT}, found '{found}'")


def _parse_row(cells: list[str], header: list[str], source: str, line: int) -> PlanPoint:
    where = f"{source} line {line}"
    if len(cells) != len(header):
        raise PlanError(f"{where}: expected {len(header)} columns ({','.join(header)}), found {len(cells)}")
    seq_text, kind, x_text, y_text = cells[:4]
    if not _is_int(seq_text):
        raise PlanError(f"{where}: seq '{seq_text}' is not a whole number")
    seq = int(seq_text)
    if seq < 0:
        raise PlanError(f"{where}: seq {seq} is negative")
    if seq > SEQ_MAX:
        raise PlanError(f"{where}: seq {seq} is above {SEQ_MAX}, the largest the wire's point_seq holds")
    if kind not in KINDS:
        raise PlanError(f"{where}: kind '{kind}' is neither grid nor test")
    x = _number(x_text, "x", where)
    y = _number(y_text, "y", where)
    heading = None
    if len(cells) == 5 and cells[4] != "":
        heading = _number(cells[4], "heading_deg", where)
        if abs(heading) > HEADING_LIMIT_DEG:
            raise PlanError(f"{where}: heading_deg {cells[4]} is outside -360..360 degrees")
    return PlanPoint(seq, kind, x, y, heading)


def _is_int(text: str) -> bool:
    body = text[1:] if text[:1] in "+-" else text
    return body.isascii() and body.isdigit()


def _number(text: str, name: str, where: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise PlanError(f"{where}: {name} '{text}' is not a number") from None
    if not math.isfinite(value):
        raise PlanError(f"{where}: {name} is {text}; it must be a finite number")
    return value


# ------------------------------------------------------------------------------------------- writing


def plan_text(points: list[PlanPoint]) -> str:
    """The canonical text of a plan: LF lines, shortest round-trip floats, heading column only if used."""
    with_heading = any(p.heading_deg is not None for p in points)
    lines = [",".join([*COLUMNS, HEADING_COLUMN] if with_heading else COLUMNS)]
    for p in points:
        cells = [str(int(p.seq)), p.kind, _fmt(p.x), _fmt(p.y)]
        if with_heading:
            cells.append("" if p.heading_deg is None else _fmt(p.heading_deg))
        lines.append(",".join(cells))
    return "\n".join(lines) + "\n"


def plan_sha256(points: list[PlanPoint]) -> str:
    """The plan's identity: sha256 (hex) of its canonical text."""
    return hashlib.sha256(plan_text(points).encode("utf-8")).hexdigest()


def write_plan(path: str | os.PathLike, points: list[PlanPoint]) -> str:
    """Write points as a plan file, atomically; returns the plan's sha256."""
    from magfuse.atomic import atomic_write

    text = plan_text(points)
    with atomic_write(path, newline="") as f:
        f.write(text)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _fmt(v: float) -> str:
    v = float(v)
    return repr(0.0 if v == 0 else v)  # no "-0.0"


def grid_plan(
    scenario: Scenario, step_m: float | None = None, with_test: bool = False, heading_deg: float | None = None
) -> list[PlanPoint]:
    """A scenario's reachable grid in survey order (then its random test points), seq from 0.

    The grid and the test points depend on the scenario only (its test_points_seed), not on a world seed.
    """
    if step_m is not None and not (math.isfinite(step_m) and step_m > 0):
        raise UserError(f"the grid step must be a positive number of metres, not {step_m}")
    step = step_m or scenario.survey.grid_step_m
    bound = (scenario.width_m / step + 1) * (scenario.depth_m / step + 1)
    if bound > MAX_POINTS:
        raise UserError(
            f"a {step:g} m step gives scenario {scenario.name} up to {bound:.3g} grid points; a plan holds at "
            f"most {MAX_POINTS} (take a larger --step)"
        )
    grid = scenario.grid_points(step_m)
    if len(grid) == 0:
        raise UserError(f"scenario {scenario.name} has no reachable grid point at step {step_m} m")
    rows = [("grid", x, y) for x, y in grid]
    if with_test:
        rows += [("test", round(float(x), 6), round(float(y), 6)) for x, y in scenario.test_points()]
    return [PlanPoint(i, kind, float(x), float(y), heading_deg) for i, (kind, x, y) in enumerate(rows)]


# ------------------------------------------------------------------------------------- drive plans

DRIVE_COLUMNS = ("t_s", "x", "y", "heading_deg")


class DrivePlan(NamedTuple):
    """A path to drive: keyframes (t_s from 0, increasing; x, y m; heading_deg), and its sha256."""

    t_s: np.ndarray
    xy: np.ndarray
    heading_deg: np.ndarray
    sha256: str

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1])

    def distance_m(self) -> np.ndarray:
        """The distance driven at each keyframe, m."""
        return np.r_[0.0, np.cumsum(np.hypot(*np.diff(self.xy, axis=0).T))]

    def keyframes(self) -> np.ndarray:
        """(K, 4) rows of t_s, x, y, heading_deg."""
        return np.column_stack([self.t_s, self.xy, self.heading_deg])

    def after(self, t0_s: float) -> np.ndarray:
        """The keyframes from plan time t0_s on, shifted to start at 0: where a resumed drive goes."""
        k = self.keyframes()
        if t0_s <= 0:
            return k
        first = [np.interp(t0_s, k[:, 0], k[:, j]) for j in range(4)]
        rest = k[k[:, 0] > t0_s + 1e-6]
        out = np.vstack([first, rest]) if len(rest) else np.array([first, [t0_s + 1.0, *first[1:]]])
        out[:, 0] -= t0_s
        return out


def drive_plan_text(t_s, xy, heading_deg) -> str:
    """The canonical text of a drive plan: its identity is the sha256 of this text."""
    lines = [",".join(DRIVE_COLUMNS)]
    for t, (x, y), h in zip(t_s, xy, heading_deg, strict=True):
        lines.append(",".join(_fmt(round(float(v), 6)) for v in (t, x, y, h)))
    return "\n".join(lines) + "\n"


def write_drive_plan(path: str | os.PathLike, plan: DrivePlan) -> str:
    """Write a drive plan, atomically; returns its sha256."""
    from magfuse.atomic import atomic_write

    text = drive_plan_text(plan.t_s, plan.xy, plan.heading_deg)
    with atomic_write(path, newline="") as f:
        f.write(text)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def load_drive_plan(path: str | os.PathLike) -> DrivePlan:
    """Read and check a drive plan CSV (`t_s,x,y,heading_deg`); a PlanError naming the line otherwise."""
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8-sig")
    except FileNotFoundError:
        raise PlanError(f"drive plan {path} does not exist") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise PlanError(f"cannot read drive plan {path}: {getattr(exc, 'strerror', None) or exc}") from None
    return parse_drive_plan(text, str(path))


def parse_drive_plan(text: str, source: str = "drive plan") -> DrivePlan:
    rows, header = [], None
    for line, raw in enumerate(text.splitlines(), 1):
        cells = [c.strip() for c in raw.split(",")]
        if not raw.strip() or raw.lstrip().startswith("#"):
            continue
        if header is None:
            if tuple(cells) != DRIVE_COLUMNS:
                raise PlanError(f"{source} line {line}: the header must be {','.join(DRIVE_COLUMNS)}")
            header = cells
            continue
        if len(cells) != 4:
            raise PlanError(f"{source} line {line}: expected 4 values ({','.join(DRIVE_COLUMNS)})")
        rows.append(
            [_number(c, n, f"{source} line {line}") for c, n in zip(cells, DRIVE_COLUMNS, strict=True)]
        )
    if len(rows) < 2:
        raise PlanError(f"{source} holds {len(rows)} keyframes; a drive needs at least two")
    k = np.array(rows)
    if k[0, 0] != 0 or np.any(np.diff(k[:, 0]) <= 0):
        raise PlanError(f"{source}: t_s starts at 0 and increases from keyframe to keyframe")
    canon = drive_plan_text(k[:, 0], k[:, 1:3], k[:, 3])
    return DrivePlan(k[:, 0], k[:, 1:3], k[:, 3], hashlib.sha256(canon.encode("utf-8")).hexdigest())


# ----------------------------------------------------------------------------------------------- CLI


def register(sub) -> None:
    p = sub.add_parser("plan", help="survey plans: write a scenario's grid, check a plan file")
    verbs = p.add_subparsers(dest="plan_verb", metavar="PLANVERB")
    verbs.required = True

    g = verbs.add_parser(
        "grid",
        help="write a scenario's reachable survey grid (and its test points) as a plan CSV",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Example:\n  magfuse plan grid --scenario lab --step 0.2 --with-test --out lab-plan.csv",
    )
    g.add_argument("--scenario", required=True, help="room, lab, or a scenario .toml file")
    g.add_argument("--step", type=float, default=None, help="grid step in metres (default: the scenario's)")
    g.add_argument("--with-test", action="store_true", help="append the scenario's random test points")
    g.add_argument(
        "--heading",
        type=float,
        default=None,
        metavar="DEG",
        help="fill the heading_deg column with this robot heading (default: no heading column)",
    )
    g.add_argument("--out", required=True, type=Path, help="the plan CSV to write")
    g.set_defaults(func=_grid)

    c = verbs.add_parser(
        "check",
        help="validate a plan CSV and print its size and sha256",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Example:\n  magfuse plan check lab-plan.csv",
    )
    c.add_argument("plan", type=Path, help="the plan CSV")
    c.set_defaults(func=_check)


def _grid(args) -> int:
    from magfuse.sim.scenario import load_scenario

    if args.heading is not None:
        finite("--heading", args.heading, -HEADING_LIMIT_DEG, HEADING_LIMIT_DEG, " degrees")
    output_file(args.out)
    scn = load_scenario(args.scenario)
    points = grid_plan(scn, args.step, args.with_test, args.heading)
    sha = write_plan(args.out, points)
    print(f"wrote {args.out}: {_summary(points)} of scenario {scn.name}, sha256 {sha}")
    return 0


def _check(args) -> int:
    plan = load_plan(args.plan)
    print(f"{args.plan}: {_summary(plan.points)}, sha256 {plan.sha256}")
    return 0


def _summary(points: list[PlanPoint]) -> str:
    n_test = sum(p.kind == "test" for p in points)
    return f"{len(points)} points ({len(points) - n_test} grid, {n_test} test)"
