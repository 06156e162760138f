"""`magfuse collect`: walk a survey plan, take a fingerprint at every point, store each in one transaction.

    magfuse plan grid --scenario lab --with-test --out plan.csv
    magfuse sim board --scenario lab                  # prints the serial port and the robot's address
    magfuse collect --port /dev/pts/3 --plan plan.csv --db survey.sqlite --robot sim://127.0.0.1:40123

The robot gets to each point through one of three transports (magfuse.robot): `manual` (the operator
moves the sensor and presses Enter), `sim://HOST:PORT` (the simulated robot is moved through the simulator, never through the board's
link), or `pose:FILE` / `pose:-` (the robot drives itself and reports `x,y[,heading_deg]` lines, one per
plan point, and the reported pose is what is stored). Where a point has a heading (the plan's or the
robot's), the node is told it right before it samples, so a calibrated node stores the field in the plan's
frame (docs/calibration.md, section 6); an uncalibrated one keeps the sensor frame. A FINGERPRINT whose
statistics contradict its own raw samples (magfuse.records.contradiction) is counted and skipped, as a
corrupt frame is, and the summary names each one. Re-running the same command resumes: points already
stored are skipped, and the skipped ones are taken again. Bad input (arguments out of the SAMPLE command's
ranges, a bad plan or store, no such port, no HELLO, another protocol version) is refused before anything
is written: an existing store is checked before the board is opened, and a new one is created only when
the first point is there to go into it.

With --scan, the node also scans the building's Wi-Fi access points at every point (SCAN, docs/protocol.md
"Scans"), after its FINGERPRINT, and the scan is stored with the point in its one transaction (on --floor,
docs/store.md "Scans"); a SCAN that breaks its layout is counted and skipped with its point, as a
contradicting FINGERPRINT is. With --scan and the simulated robot (sim://), the robot is put on --floor
(the world server's FLOOR line) before the first point, so the floor a row is labelled with is the floor its
scan was taken on; a real node is carried to that floor by the operator.

With --scan-only (a building without anchors), the node scans at every point and takes no SAMPLE: the point
has no anchors and no magnetometer, only its position and its scan (docs/store.md "Scans"), and it takes
the scan's time instead of waiting out a SAMPLE's timeout for anchors that are not there.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from magfuse import checks
from magfuse.checks import whole
from magfuse.errors import UserError
from magfuse.fw import wire, wirescan
from magfuse.link import BoardLink, BoardRefused
from magfuse.plan import load_plan
from magfuse.records import Contradiction, PointRecord, from_fingerprint
from magfuse.robot import SimRobot, open_robot
from magfuse.store import Store, node_meta
from magfuse.storefile import check_writable

SAMPLES_MAX = 64  # SAMPLE's n_samples (docs/protocol.md)
TIMEOUT_MAX_MS = 65535  # SAMPLE's timeout_ms, a u16
SCAN_TIMEOUT_S = 10.0  # a scan takes up to 1.3 s on the board (11 channels, at most 120 ms each)
FLOOR_MAX = 255


@dataclass
class Summary:
    collected: int = 0
    skipped: int = 0
    heard: int = 0
    anchor_slots: int = 0
    board_ms: list[int] = field(default_factory=list)
    wall_s: float = 0.0
    frames_bad: int = 0
    contradictions: list[str] = field(default_factory=list)  # FINGERPRINTs skipped: why, one each
    scans: int = 0  # points stored with their Wi-Fi scan (--scan)
    aps_heard: int = 0  # access points those scans heard, in all
    scan_ms: list[int] = field(default_factory=list)  # each scan's time on the board

    def line(self) -> str:
        if not self.collected and not self.contradictions:
            return f"nothing to collect: all {self.skipped} points of the plan are already stored"
        wall = self.wall_s / self.collected if self.collected else float("nan")
        return (
            f"{self.collected} points collected, {self.skipped} already stored; "
            + self._sampled()
            + f"{wall * 1000:.0f} ms per point on the host; "
            f"{self.frames_bad} corrupt frames skipped" + self._scanned() + self._contradicted()
        )

    def _sampled(self) -> str:
        if not self.board_ms:  # --scan-only: no SAMPLE taken
            return "no anchors sampled (--scan-only); "
        heard = f"{self.heard / self.anchor_slots:.1%}" if self.anchor_slots else "none (no anchors)"
        per = sum(self.board_ms) / len(self.board_ms) / 1000
        return f"anchors heard {heard}; {per:.2f} s of sampling per point on the board, "

    def _scanned(self) -> str:
        if not self.scans:
            return ""
        per = sum(self.scan_ms) / len(self.scan_ms) / 1000
        hint = ""
        if self.anchor_slots and not self.heard:  # every SAMPLE waited out its timeout for nothing
            hint = "; no anchor was heard at any point: where the building has none, --scan-only takes the scans alone"
        return (
            f"; {self.scans} Wi-Fi scans, {self.aps_heard / self.scans:.1f} access points heard per scan, "
            f"{per:.2f} s per scan on the board" + hint
        )

    def _contradicted(self) -> str:
        if not self.contradictions:
            return ""
        n = len(self.contradictions)
        return (
            f"; {n} FINGERPRINT{'s' if n > 1 else ''} contradicting {'their' if n > 1 else 'its'} own samples "
            f"skipped, not stored (run the same command again to take those points anew): "
            + "; ".join(self.contradictions)
        )


def collect(
    port: str,
    plan_path: str | Path,
    db: str | Path,
    survey: str | None = None,
    robot: str = "manual",
    n: int = 10,
    timeout_ms: int = 3000,
    scenario=None,
    progress: bool = True,
    scan: bool = False,
    floor: int = 0,
    scan_only: bool = False,
) -> Summary:
    """Collect the plan's points not yet stored (module docstring); scan_only implies scan."""
    scan = scan or scan_only
    whole("--samples", n, 1, SAMPLES_MAX)
    whole("--timeout-ms", timeout_ms, 1, TIMEOUT_MAX_MS)
    whole("--floor", floor, 0, FLOOR_MAX)
    if floor and not scan:
        raise UserError("--floor is the floor of the Wi-Fi scans: it takes --scan or --scan-only")
    if scan and scenario is not None:
        floors = scenario.building.floors if scenario.building is not None else 1
        if floor >= floors:
            raise UserError(f"--floor must be a floor of {scenario.name}, 0..{floors - 1}, not {floor}")
    if survey is not None and not survey.strip():
        raise UserError("a survey needs a non-empty name (--survey)")
    plan = load_plan(plan_path)
    mover = open_robot(robot)
    if scan and isinstance(mover, SimRobot):  # the simulated robot scans on the floor the rows say
        mover.robot._ask(f"FLOOR {floor}")  # the world server's line (docs/simulator.md)
    name = survey or Path(plan_path).stem
    db = Path(db)
    with contextlib.ExitStack() as stack:
        # An existing store is opened (and checked) before the board; a new one is made with the first point.
        store = stack.enter_context(Store.open(db)) if db.exists() else None
        if store is None:
            check_writable(db)
        link = stack.enter_context(BoardLink(port))
        hello = link.hello()
        summary = Summary()
        t0 = time.monotonic()
        sid = None
        existing = {s.name: s for s in store.surveys()} if store is not None else {}
        if name in existing:
            sid = existing[name].id
            if scan:
                assert store is not None
                _same_floor(store, name, floor)
        done = store.done_seqs(sid) if store is not None and sid is not None else set()
        todo = [p for p in plan.points if p.seq not in done]
        summary.skipped = len(plan.points) - len(todo)
        bar = _progress(len(todo), name) if progress and todo else None
        forward, told = True, False  # send headings until the node says it cannot use one
        opened = False  # the survey created or its resumption checked (at the first point stored)
        for i, p in enumerate(todo):
            x, y, heading = mover.goto(p, i, len(todo))
            fp = rec = None
            if not scan_only:
                if heading is not None and forward:
                    forward = told = _tell_heading(link, heading)
                elif heading is None and told:  # no heading here: the last one must not turn this field
                    link.clear_heading()
                    told = False
                fp = link.sample(p.seq, n, timeout_ms)
                try:
                    rec = from_fingerprint(fp, p.seq, p.kind, x, y, heading)
                except Contradiction as exc:  # counted and skipped, as a corrupt frame is; a re-run takes it
                    summary.contradictions.append(str(exc))
                    continue
            wifi = None
            if scan:
                try:
                    wifi = take_scan(link, p.seq)
                except (
                    wire.FrameError
                ) as exc:  # a SCAN that breaks its layout: counted, the point taken again
                    summary.contradictions.append(f"point {p.seq}: its SCAN was refused ({exc.args[1]})")
                    continue
            if rec is None:  # --scan-only: the point is its position and its scan (docs/store.md "Scans")
                assert wifi is not None
                rec = PointRecord(p.seq, p.kind, x, y, heading, t_ms=wifi["t_ms"], node_seq=wifi["scan_seq"])
            if store is None:  # a new store: made now that there is a point to put in it
                store = stack.enter_context(Store.open(db))
            if not opened:  # creates the survey, or checks that a resumed one has the same plan and anchors
                if fp is None:  # --scan-only: a survey of no anchors
                    anchors = []
                elif scenario is not None:
                    anchors = list(scenario.anchors)
                else:
                    anchors = [a["id"] for a in fp["anchors"]]
                site = scenario.name if scenario is not None else None
                meta = node_meta(f"serial {port}", hello, wire.VERSION, str(plan_path), site)
                sid = store.create_or_resume_survey(name, plan.sha256, anchors, **meta)
            assert sid is not None  # created or resumed at the first point stored
            opened = True
            store.add_point(sid, rec, scan=wifi, floor=floor)
            if wifi is not None:
                summary.scans += 1
                summary.aps_heard += len(wifi["aps"])
                summary.scan_ms.append(wifi["t_ms"])
            summary.collected += 1
            if fp is not None:
                summary.board_ms.append(fp["t_ms"])
                summary.anchor_slots += len(fp["anchors"])
                summary.heard += sum(1 for a in fp["anchors"] if a["n"] > 0)
            if bar is not None:
                bar[0].advance(bar[1])
        if bar is not None:
            bar[0].stop()
        summary.wall_s = time.monotonic() - t0
        summary.frames_bad = link.deframer.frames_bad
    return summary


def _same_floor(store: Store, name: str, floor: int) -> None:
    """A resumed scan survey goes on on its own floor: another floor is a survey of its own, never points
    skipped as already stored."""
    other = sorted(set(store.load_scans(name).floor.tolist()) - {floor})
    if other:
        raise UserError(
            f"survey '{name}' holds scans of floor {other[0]}, not --floor {floor}: another floor is a survey "
            "of its own (give it --survey NAME)"
        )


def take_scan(link: BoardLink, point_seq: int) -> dict:
    """The node's Wi-Fi scan at this point (SCAN, echoing point_seq): wirescan.unpack_scan's dict;
    wire.FrameError when the SCAN breaks its layout."""
    seq = point_seq & 0xFFFFFFFF
    payload = link.command(
        {"cmd": wirescan.CMD_SCAN, "data": wirescan.pack_command(seq)},
        wire.SCAN,
        SCAN_TIMEOUT_S,
        match=lambda p: len(p) >= 4 and int.from_bytes(p[:4], "little") == seq,
    )
    return wirescan.unpack_scan(payload)


def _tell_heading(link: BoardLink, heading: float) -> bool:
    """Give the node the robot's heading right before it samples, so that a calibrated node stores the field
    in the plan's frame (docs/calibration.md, section 6). A node without a calibration cannot use a heading:
    that is said once, and False means do not send more."""
    try:
        link.set_heading(heading, age_ms=0)
    except BoardRefused as exc:
        if exc.code != wire.NOT_SUPPORTED:
            raise
        print(
            "note: the node has no magnetometer calibration, so it cannot use the robot's heading; the field "
            "is stored in the sensor frame (run magfuse calibrate first to store it in the plan's frame)",
            file=sys.stderr,
        )
        return False
    return True


def _progress(total: int, name: str):
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    class _Rate(TextColumn):
        def render(self, task):
            speed = task.finished_speed or task.speed
            return f"{speed:.1f} points/s" if speed else "- points/s"

    prog = Progress(
        TextColumn(f"collecting {name}"),
        BarColumn(),
        MofNCompleteColumn(),
        _Rate(""),
        TextColumn("ETA"),
        TimeRemainingColumn(),
        transient=False,
    )
    prog.start()
    return prog, prog.add_task("collect", total=total)


def register(sub) -> None:
    p = sub.add_parser(
        "collect",
        help="survey: take a fingerprint at every plan point and store it in SQLite",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=(
            "Examples:\n"
            "  magfuse collect --port /dev/ttyUSB0 --plan plan.csv --db survey.sqlite\n"
            "  magfuse collect --port /dev/pts/3 --plan plan.csv --db survey.sqlite --robot sim://127.0.0.1:40123"
        ),
    )
    p.add_argument("--port", required=True, help="serial port of the mobile node (or a pyserial URL)")
    p.add_argument("--plan", help="plan CSV (magfuse plan grid ...)")
    p.add_argument(
        "--drive",
        metavar="PLAN",
        help="survey while driving: a drive plan CSV (t_s,x,y,heading_deg), or 'lawnmower' (made from "
        "--scenario, --spacing, --speed); the node streams its samples (with --robot sim://HOST:PORT, pose:FILE "
        "or pose:-; magfuse.drivecollect)",
    )
    p.add_argument(
        "--spacing", type=float, default=1.0, help="--drive lawnmower: lane spacing in m (default 1.0)"
    )
    p.add_argument("--speed", type=float, default=0.5, help="--drive lawnmower: speed in m/s (default 0.5)")
    p.add_argument(
        "--box",
        metavar="X0,Y0,X1,Y1",
        help="--drive lawnmower: cover only this part of the floor, in metres (the follow-up drive `magfuse map "
        "check` proposes)",
    )
    p.add_argument("--db", required=True, help="fingerprint store (SQLite), created if missing")
    p.add_argument("--survey", help="survey name (default: the plan file's name)")
    p.add_argument("--robot", default="manual", help="manual (default), sim://HOST:PORT, pose:FILE or pose:-")
    p.add_argument("--scenario", help="scenario (room, lab or .toml) giving the anchors' positions")
    p.add_argument("--samples", type=int, default=10, help="samples per anchor and magnetometer (default 10)")
    p.add_argument(
        "--timeout-ms", type=int, default=3000, help="sampling time limit per point (default 3000)"
    )
    p.add_argument(
        "--period-ms", type=int, default=200, help="--drive: ms between the node's batches (default 200)"
    )
    p.add_argument(
        "--cell", type=float, default=0.4, help="--drive: cell size in m for the progress (default 0.4)"
    )
    p.add_argument(
        "--scan",
        action="store_true",
        help="also scan the building's Wi-Fi access points at every point (stored with the point)",
    )
    p.add_argument(
        "--scan-only",
        action="store_true",
        help="scan the Wi-Fi access points at every point and take no SAMPLE (no anchors, no magnetometer): "
        "a building without anchors, surveyed at the scan's pace",
    )
    p.add_argument(
        "--floor",
        type=int,
        default=0,
        help="--scan/--scan-only: the floor the plan is on (default 0; the simulated robot is put there)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_main)


def _main(args) -> int:
    scenario = None
    if args.scenario:
        from magfuse.sim.scenario import load_scenario

        scenario = load_scenario(args.scenario)
    if (args.plan is None) == (args.drive is None):
        raise UserError("collect takes one of --plan (stop and go) and --drive (a survey while driving)")
    if args.drive is not None and (args.scan or args.scan_only):
        raise UserError(
            "--scan and --scan-only take a stop-and-go survey (--plan): a scan stops the node for over a second"
        )
    if args.drive is None and args.box is not None:
        raise UserError(
            "--box chooses the part of the floor --drive lawnmower covers; it does not go with --plan"
        )
    if args.drive is not None:
        from magfuse.drivecollect import LAWNMOWER, collect_drive, lawnmower_drive

        if args.robot == "manual":
            raise UserError("a survey while driving needs --robot sim://HOST:PORT, pose:FILE or pose:-")
        drive = args.drive
        if drive == LAWNMOWER:
            if scenario is None:
                raise UserError("--drive lawnmower needs --scenario (the floor to cover)")
            floor = (0.0, 0.0, scenario.width_m, scenario.depth_m)
            box = checks.box("--box", args.box, floor) if args.box is not None else None
            drive = lawnmower_drive(scenario, args.spacing, args.speed, box)
        elif args.box is not None:
            raise UserError(
                "--box chooses the part of the floor --drive lawnmower covers; a drive plan CSV is its own path"
            )
        d = collect_drive(
            args.port,
            drive,
            args.db,
            args.survey,
            args.robot,
            args.period_ms,
            args.cell,
            scenario,
            progress=not args.no_progress,
        )
        print(d.line())
        return 0
    s = collect(
        args.port,
        args.plan,
        args.db,
        args.survey,
        args.robot,
        args.samples,
        args.timeout_ms,
        scenario,
        progress=not args.no_progress,
        scan=args.scan,
        floor=args.floor,
        scan_only=args.scan_only,
    )
    print(s.line())
    return 0
