"""`magfuse collect --drive PLAN`: a survey while driving. The node streams its raw samples (STREAM,
docs/protocol.md "Streaming"), the host puts each on the robot's clock, pairs it with the robot's pose then
and stores it, one STREAM batch per transaction (docs/store.md, "Drives").

    magfuse plan drive --scenario lab --spacing 0.5 --speed 0.5 --out drive.csv
    magfuse collect --port /dev/pts/3 --drive drive.csv --db survey.sqlite --robot sim://127.0.0.1:40123
    robot_poses | magfuse collect --port /dev/ttyUSB0 --drive drive.csv --db survey.sqlite --robot pose:-

Two robots: `sim://HOST:PORT`, the simulated robot, driven along the plan's keyframes by the world server
(its poses are the plan's, on the world's board clock: RobotClient.clock_ms); or `pose:FILE` / `pose:-`, a
robot that drives itself and reports `t,x,y,heading_deg` lines as it goes, t on the host's clock
(robot.TimedPoses). Each sample's board tick is put on the poses' clock by the offset that
magfuse.clocksync estimates from when each batch arrived, and its pose is interpolated there (heading
unwrapped). A sample after the robot's last pose waits for the next; at the end of a pose stream the ones
still after it are counted and not stored.

Counted and stated: batches lost (a gap in the STREAM batch counter), beacons the node missed (counter gaps
of the anchors' beacons: out of reach, or lost in a full ESP-NOW ring), corrupt frames. Progress shows the
distance driven and the cells (of --cell m) holding a sample. Killed, a re-run of the same command resumes:
committed batches stay, and the simulated robot goes on from the plan time the last one reached.
"""

from __future__ import annotations

import contextlib
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from magfuse.checks import finite, whole
from magfuse.clocksync import ClockOffset
from magfuse.errors import UserError
from magfuse.fw import wire, wirestream
from magfuse.link import BoardLink
from magfuse.plan import DrivePlan, drive_plan_text, load_drive_plan, parse_drive_plan
from magfuse.robot import RobotClient, TimedPoses, parse_spec
from magfuse.store import Store, node_meta
from magfuse.storefile import check_writable

STOP_TIMEOUT_S = 5.0
SPACING_M = (0.1, 5.0)  # a lawnmower's lane spacing, m
SPEED_MPS = (0.05, 2.0)  # its speed, m/s
LAWNMOWER = "lawnmower"  # --drive lawnmower: the plan made from --scenario, --spacing and --speed


@dataclass
class DriveSummary:
    batches: int = 0
    batches_lost: int = 0
    beacons_missed: int = 0
    rssi: int = 0
    mag: int = 0
    unpaired: int = 0  # samples after the robot's last pose when its stream ended
    distance_m: float = 0.0
    path_t_s: float = 0.0
    plan_s: float = 0.0
    cells: set = field(default_factory=set)
    clock_offset_s: float = math.nan
    clock_spread_s: float = math.nan
    frames_bad: int = 0
    resumed_at_s: float = 0.0
    robot_s: float = 0.0  # robot time of this run, s (on the poses' clock)
    wall_s: float = 0.0

    def line(self) -> str:
        if not self.batches:
            return f"nothing to drive: the drive already reached the end of its plan ({self.plan_s:.0f} s)"
        resumed = f" (resumed at {self.resumed_at_s:.1f} s)" if self.resumed_at_s else ""
        return (
            f"drove {self.distance_m:.1f} m in {self.robot_s:.1f} s of robot time{resumed}, plan time "
            f"{self.path_t_s:.1f} of {self.plan_s:.1f} s; {self.rssi} beacons and {self.mag} magnetometer "
            f"readings stored in {self.batches} batches, {len(self.cells)} cells filled; {self.batches_lost} "
            f"batches lost, {self.beacons_missed} beacons missed by the node, {self.frames_bad} corrupt frames, "
            f"{self.unpaired} samples after the last pose; board clock offset {self.clock_offset_s:.3f} s "
            f"(median delay {self.clock_spread_s * 1000:.1f} ms)"
        )


def lawnmower_drive(scenario, spacing_m: float, speed_mps: float, box: tuple | None = None) -> DrivePlan:
    """A lawnmower coverage of the scenario's floor (or of box (x0, y0, x1, y1) alone: the follow-up drive
    `magfuse map check` proposes): lanes spacing_m apart along x, driven at speed_mps, routed around what
    blocks them (the simulator's trajectory.lawnmower, docs/simulator.md). The same arguments give the same
    plan (its sha256), so a re-run resumes it."""
    finite("--spacing", spacing_m, *SPACING_M, " m")
    finite("--speed", speed_mps, *SPEED_MPS, " m/s")
    from magfuse.mapping.simdrive import drive_path

    try:
        path = drive_path(scenario, "lawnmower", spacing_m=spacing_m, speed_mps=speed_mps, box=box)
    except ValueError as e:
        raise UserError(f"--box: {e}; widen it or narrow --spacing") from None
    text = drive_plan_text(path.t_s, path.xy, np.degrees(path.heading))
    where = "" if box is None else f" over x {box[0]:g}-{box[2]:g} m, y {box[1]:g}-{box[3]:g} m"
    return parse_drive_plan(text, f"the lawnmower of {scenario.name}{where}")


class SimPoses:
    """The simulated robot driving the plan from plan time t0_s on: poses on the world's board clock."""

    frame = "site"

    def __init__(self, url: str, plan: DrivePlan, t0_s: float):
        self.robot = RobotClient(url)
        self.plan = plan
        self.keys = plan.after(t0_s)
        self.t0_s = t0_s
        self.start_s = math.nan

    def start(self) -> float:
        """Set off; the start on the poses' clock, s."""
        # an exact robot: no odometry error (the survey takes its poses, not its odometry)
        self.start_s = self.robot.drive(self.keys, scale_error=0.0, drift_deg_per_min=0.0) / 1000.0
        return self.start_s

    def now(self) -> float:
        return self.robot.clock_ms() / 1000.0

    def table(self) -> np.ndarray:
        k = self.keys.copy()
        k[:, 0] += self.start_s
        return k

    def done(self, t_s: float) -> bool:
        return t_s >= self.start_s + self.keys[-1, 0]

    def plan_time(self, t_s: float) -> float:
        return self.t0_s + min(max(t_s - self.start_s, 0.0), self.keys[-1, 0])

    def driven(self, plan_t_s: float) -> float:
        """The distance along the plan from where this run started to plan time plan_t_s, m."""
        d = self.plan.distance_m()
        return float(np.interp(plan_t_s, self.plan.t_s, d) - np.interp(self.t0_s, self.plan.t_s, d))

    def close(self) -> None:
        self.robot.close()


class StreamPoses:
    """A robot reporting `t,x,y,heading_deg` lines (robot.TimedPoses) on the host's clock."""

    frame = "local"

    def __init__(self, source: str, t0_s: float):
        self.poses = TimedPoses(source)
        self.t0_s = t0_s

    def start(self) -> float:
        self.poses.start()
        return time.time()

    def now(self) -> float:
        return time.time()

    def table(self) -> np.ndarray:
        if self.poses.error:
            raise UserError(self.poses.error)
        return self.poses.upto()

    def done(self, t_s: float) -> bool:
        return self.poses.ended

    def plan_time(self, t_s: float) -> float:
        k = self.poses.upto()
        return self.t0_s + (max(t_s - k[0, 0], 0.0) if len(k) else 0.0)

    def driven(self, plan_t_s: float) -> float:
        """The length of the robot's reported path so far, m."""
        k = self.poses.upto()
        return float(np.hypot(*np.diff(k[:, 1:3], axis=0).T).sum()) if len(k) > 1 else 0.0

    def close(self) -> None:
        pass


def pose_at(table: np.ndarray, t_s: np.ndarray) -> np.ndarray:
    """(n, 3) x, y, heading_deg of the robot at times t_s, linear between its poses (heading unwrapped)."""
    if not len(table):
        return np.full((len(t_s), 3), np.nan)
    h = np.degrees(np.unwrap(np.radians(table[:, 3])))
    out = np.column_stack(
        [np.interp(t_s, table[:, 0], table[:, j]) for j in (1, 2)] + [np.interp(t_s, table[:, 0], h)]
    )
    out[:, 2] = np.mod(out[:, 2], 360.0)
    return out


class _Pairing:
    """Batches waiting for their poses, and what is stored of them."""

    def __init__(self, store_fn, summary: DriveSummary, cell_m: float):
        self.clock = ClockOffset()
        self.pending: list[dict] = []
        self.store_fn, self.s, self.cell_m = store_fn, summary, cell_m
        self.next_batch: int | None = None

    def arrive(self, msg: dict, host_s: float) -> None:
        s = self.s
        if self.next_batch is not None and msg["batch"] != self.next_batch:
            s.batches_lost += (msg["batch"] - self.next_batch) % (1 << 32)
        self.next_batch = (msg["batch"] + 1) % (1 << 32)
        s.beacons_missed = msg["missed"]
        t0 = msg["t0_ms"]
        msg["rssi_ticks"] = [(t0 + dt) % wirestream.TICKS_PERIOD for dt, _, _ in msg["rssi"]]
        msg["mag_ticks"] = [(t0 + dt) % wirestream.TICKS_PERIOD for dt, *_ in msg["mag"]]
        if msg["rssi_ticks"]:  # a beacon is stamped when it arrived: never after the batch is received
            self.clock.observe(host_s, msg["rssi_ticks"][-1])
        self.pending.append(msg)

    def flush(self, poses, final: bool = False) -> None:
        table = poses.table()
        while self.pending and not math.isnan(self.clock.offset_s):
            msg = self.pending[0]
            t_r = np.array([self.clock.host_time(k) for k in msg["rssi_ticks"]])
            t_m = np.array([self.clock.host_time(k) for k in msg["mag_ticks"]])
            last = max([*t_r, *t_m], default=-math.inf)
            have = table[-1, 0] if len(table) else -math.inf
            if last > have and not final and poses.frame == "local":
                return  # its poses are still to come
            # the simulated robot's poses are known for the whole drive (held at its ends)
            keep_r = t_r <= have if poses.frame == "local" else np.ones(len(t_r), bool)
            keep_m = t_m <= have if poses.frame == "local" else np.ones(len(t_m), bool)
            self.s.unpaired += int((~keep_r).sum() + (~keep_m).sum())
            self._store(msg, t_r, t_m, keep_r, keep_m, table, poses)
            self.pending.pop(0)

    def _store(self, msg, t_r, t_m, keep_r, keep_m, table, poses) -> None:
        s = self.s
        pr, pm = pose_at(table, t_r), pose_at(table, t_m)
        rssi = [
            (msg["rssi_ticks"][i], float(t_r[i]), aid, dbm, *map(float, pr[i]))
            for i, (_, aid, dbm) in enumerate(msg["rssi"])
            if keep_r[i]
        ]
        mag = [
            (msg["mag_ticks"][i], float(t_m[i]), x, y, z, *map(float, pm[i]))
            for i, (_, x, y, z) in enumerate(msg["mag"])
            if keep_m[i]
        ]
        t_all = np.r_[t_r[keep_r], t_m[keep_m]]
        if len(t_all):
            s.path_t_s = max(s.path_t_s, poses.plan_time(float(t_all.max())))
        for xy in np.r_[pr[keep_r, :2], pm[keep_m, :2]]:
            s.cells.add((int(xy[0] // self.cell_m), int(xy[1] // self.cell_m)))
        s.batches += 1
        s.rssi += len(rssi)
        s.mag += len(mag)
        s.clock_offset_s, s.clock_spread_s = self.clock.offset_s, self.clock.spread_s
        self.store_fn(rssi, mag)


def collect_drive(
    port: str,
    plan_path: str | Path | DrivePlan,
    db: str | Path,
    survey: str | None = None,
    robot: str = "",
    period_ms: int = 200,
    cell_m: float = 0.4,
    scenario=None,
    progress: bool = True,
    max_robot_s: float | None = None,
) -> DriveSummary:
    """Drive the plan (or follow the robot's poses) with the node streaming; see the module docstring.
    max_robot_s: stop after this much robot time in this run (a partial drive; a re-run resumes)."""
    whole("--period-ms", period_ms, wirestream.PERIOD_MIN_MS, wirestream.PERIOD_MAX_MS)
    finite("--cell", cell_m, 0.05, 5.0, " m")
    spec = parse_spec(robot, ("sim", "pose"))
    if survey is not None and not survey.strip():
        raise UserError("a survey needs a non-empty name (--survey)")
    if isinstance(plan_path, DrivePlan):
        plan, plan_name = plan_path, LAWNMOWER
    else:
        plan, plan_name = load_drive_plan(plan_path), str(plan_path)
    name = survey or Path(plan_name).stem
    db = Path(db)
    s = DriveSummary(plan_s=plan.duration_s)
    t_wall = time.monotonic()
    with contextlib.ExitStack() as stack:
        store = stack.enter_context(Store.open(db)) if db.exists() else None
        if store is None:
            check_writable(db)
        sid, t0 = None, 0.0
        if store is not None and name in {x.name for x in store.surveys()}:
            info = store.survey_info(name)
            if info.plan_sha256 != plan.sha256:
                raise UserError(f"survey {name} in {db} was driven on another plan; name a new --survey")
            sid = info.id
            t0 = max([g.path_t_s for g in store.drive_segments(sid)], default=0.0)
        s.resumed_at_s = s.path_t_s = t0
        if spec.kind == "sim" and t0 >= plan.duration_s - 1e-3:
            return s
        link = stack.enter_context(BoardLink(port))
        hello = link.hello()
        poses = SimPoses(spec.target, plan, t0) if spec.kind == "sim" else StreamPoses(spec.target, t0)
        stack.callback(poses.close)
        seg_state: dict = {}

        def store_batch(rssi, mag):
            nonlocal store, sid
            if store is None:
                store = stack.enter_context(Store.open(db))
            if sid is None:
                anchors = list(scenario.anchors) if scenario is not None else expected
                site = scenario.name if scenario is not None else None
                meta = node_meta(f"serial {port}, driving", hello, wire.VERSION, plan_name, site)
                sid = store.create_or_resume_survey(name, plan.sha256, anchors, **meta)
            if "segment" not in seg_state:
                seg_state["segment"] = store.begin_drive_segment(sid, t0, poses.frame, seg_state.get("gain"))
            s.distance_m = poses.driven(s.path_t_s)
            progress_row = {
                "path_t_s": s.path_t_s,
                "distance_m": s.distance_m,
                "clock_offset_s": s.clock_offset_s,
                "clock_spread_s": s.clock_spread_s,
                "batches": s.batches,
                "batches_lost": s.batches_lost,
                "beacons_missed": s.beacons_missed,
            }
            store.add_drive_batch(sid, seg_state["segment"], rssi, mag, progress_row)
            if bar is not None:
                bar.update(s)

        # the anchors the node expects (a SAMPLE lists every one, heard or not), for a survey without a scenario
        expected = [] if scenario is not None else [a["id"] for a in link.sample(0, 1, 50)["anchors"]]
        pair = _Pairing(store_batch, s, cell_m)
        bar = _Progress(plan, name) if progress else None
        t_start = poses.start()  # the robot sets off, then the node streams: no sample before the drive
        link.request(
            {"cmd": wirestream.CMD_STREAM, "data": wirestream.pack_command({"period_ms": period_ms})},
            what="STREAM",
        )
        try:
            for mtype, _seq, msg in link.messages(math.inf):
                if mtype == wire.STREAM:
                    pair.arrive(_unpack(msg, link), poses.now())
                    seg_state.setdefault("gain", pair.pending[-1]["gain"])
                    pair.flush(poses)
                    now = poses.now()
                    if poses.done(now) or (max_robot_s is not None and now - t_start >= max_robot_s):
                        break
        finally:
            _stop(link, pair, poses.now)
        pair.flush(poses, final=True)
        s.robot_s = poses.now() - t_start
        if bar is not None:
            bar.stop()
        s.frames_bad = link.deframer.frames_bad
    s.wall_s = time.monotonic() - t_wall
    return s


def _unpack(payload: bytes, link: BoardLink) -> dict:
    try:
        return wirestream.unpack_stream(payload)
    except ValueError as exc:
        raise UserError(f"the node on {link.port_name} sent a malformed STREAM ({exc})") from None


def _stop(link: BoardLink, pair: _Pairing, now) -> None:
    """STREAM 0: the node sends its last batch, then the ACK; every batch before it is taken."""
    ref = link.send(
        wire.COMMAND, {"cmd": wirestream.CMD_STREAM, "data": wirestream.pack_command({"period_ms": 0})}
    )
    for mtype, _seq, msg in link.messages(STOP_TIMEOUT_S):
        if mtype == wire.STREAM:
            pair.arrive(_unpack(msg, link), now())
        elif mtype in (wire.ACK, wire.ERROR) and msg["ref_seq"] == ref:
            return
    print(f"warning: the node on {link.port_name} did not confirm the end of its stream", file=sys.stderr)


class _Progress:
    def __init__(self, plan: DrivePlan, name: str):
        from rich.progress import BarColumn, Progress, TextColumn

        self.total_m = float(plan.distance_m()[-1])
        self.prog = Progress(
            TextColumn(f"driving {name}"), BarColumn(), TextColumn("{task.fields[what]}"), transient=False
        )
        self.prog.start()
        self.task = self.prog.add_task("drive", total=plan.duration_s, what="")

    def update(self, s: DriveSummary) -> None:
        self.prog.update(
            self.task,
            completed=s.path_t_s,
            what=f"{s.distance_m:.1f} m driven, {len(s.cells)} cells filled, {s.batches_lost} batches lost",
        )

    def stop(self) -> None:
        self.prog.stop()
