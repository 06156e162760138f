"""Robot transports: how a survey (`magfuse collect`) and a calibration dance (`magfuse calibrate`) move the
sensor. One spec names the transport, parsed here once (`parse_spec`):

    manual            the operator moves the sensor and presses Enter
    sim://HOST:PORT   the simulated robot, moved through the world server (never through the board's link)
    pose:FILE, pose:- the robot drives itself and reports `x,y[,heading_deg]` lines, one per plan point
                      (for a survey while driving, `t,x,y,heading_deg` lines as it goes: TimedPoses)

    robot = open_robot("sim://127.0.0.1:40123")      # a transport: robot.goto(point, i, total) -> (x, y, heading)
    RobotClient("sim://127.0.0.1:40123").attitude(10, -30, 45)   # the simulated robot's full attitude

`RobotClient` is the client side of the world server's line protocol (docs/simulator.md, "Simulated
boards": POSE, ATTITUDE, WAIT, WHERE, and DRIVE and ODOM for a robot driving a path with its odometry);
the server lives in the simulator (magfuse.sim.boardsim) and nothing but that protocol ties the two.
"""

from __future__ import annotations

import math
import socket
import sys
import threading
from dataclasses import dataclass
from typing import Protocol

from magfuse.errors import UserError
from magfuse.plan import PlanPoint

KINDS = ("manual", "sim", "pose")
_SPELLING = {"manual": "manual", "sim": "sim://HOST:PORT", "pose": "pose:FILE (pose:- for stdin)"}


@dataclass(frozen=True)
class RobotSpec:
    """A parsed --robot: kind is "manual", "sim" or "pose"; target the sim:// URL, the pose file ("-" for
    standard input), or "" for manual."""

    kind: str
    target: str = ""


def parse_spec(spec: str, kinds: tuple[str, ...] = KINDS) -> RobotSpec:
    """The transport a --robot spec names, refused with one sentence unless it is one of `kinds`."""
    if spec == "manual" and "manual" in kinds:
        return RobotSpec("manual")
    if spec.startswith("sim://") and "sim" in kinds:
        return RobotSpec("sim", spec)
    if spec.startswith("pose:") and "pose" in kinds:
        return RobotSpec("pose", spec[len("pose:") :])
    if kinds == ("sim",):
        allowed = "sim://HOST:PORT (the simulated world)"
    else:
        names = [_SPELLING[k] for k in kinds]
        allowed = names[0] if len(names) == 1 else ", ".join(names[:-1]) + " or " + names[-1]
    raise UserError(f"--robot must be {allowed}, not {spec!r}")


class Transport(Protocol):
    def goto(self, p: PlanPoint, i: int, total: int) -> tuple[float, float, float | None]:
        """Bring the sensor to plan point p (the i-th of total to visit): the pose to store, x, y, heading."""
        ...


def open_robot(spec: str) -> Transport:
    """The survey transport a --robot spec names (manual, sim://HOST:PORT or pose:FILE)."""
    s = parse_spec(spec)
    if s.kind == "sim":
        return SimRobot(s.target)
    if s.kind == "pose":
        return PoseStream(s.target)
    return Manual()


class Manual:
    """The operator moves the sensor to each point and presses Enter; the plan's pose is stored."""

    def goto(self, p: PlanPoint, i: int, total: int) -> tuple[float, float, float | None]:
        print(
            f"Move the sensor to x = {p.x:.2f} m, y = {p.y:.2f} m (point {i + 1} of {total}), then press Enter"
        )
        if not sys.stdin.readline():
            raise UserError("standard input closed before the survey was complete")
        return p.x, p.y, p.heading_deg


class SimRobot:
    """The simulated robot drives to each point; before the first test point the survey clock jumps ahead."""

    robot_test_delay_s = 1800.0  # the test points come half an hour after the grid, as in the scenario files

    def __init__(self, url: str):
        self.robot = RobotClient(url)
        self.last_kind = "grid"

    def goto(self, p: PlanPoint, i: int, total: int) -> tuple[float, float, float | None]:
        if p.kind == "test" and self.last_kind == "grid":
            self.robot.wait(self.robot_test_delay_s)
        self.last_kind = p.kind
        self.robot.move(p.x, p.y, p.heading_deg)
        return p.x, p.y, p.heading_deg


class PoseStream:
    """A robot that drives itself and reports where it stands, one `x,y[,heading_deg]` line per point."""

    def __init__(self, source: str):
        try:
            self.f = sys.stdin if source == "-" else open(source, encoding="utf-8")  # noqa: SIM115
        except OSError as exc:
            raise UserError(f"cannot read the pose stream {source}: {exc.strerror or exc}") from None
        self.source = "standard input" if source == "-" else source
        self.line = 0

    def goto(self, p: PlanPoint, i: int, total: int) -> tuple[float, float, float | None]:
        try:
            text = self.f.readline()
        except (OSError, UnicodeDecodeError) as exc:
            raise UserError(f"cannot read the pose stream {self.source}: {exc}") from None
        self.line += 1
        if not text:
            raise UserError(f"the pose stream {self.source} ended after {self.line - 1} poses")
        cells = text.strip().split(",")
        try:
            vals = [float(c) for c in cells]
        except ValueError:
            vals = []
        if len(vals) not in (2, 3):
            raise UserError(
                f"{self.source} line {self.line}: expected 'x,y' or 'x,y,heading_deg', got {text!r}"
            )
        if not all(math.isfinite(v) for v in vals):
            raise UserError(f"{self.source} line {self.line}: a pose is finite numbers, got {text.strip()!r}")
        return vals[0], vals[1], vals[2] if len(vals) == 3 else None


class TimedPoses:
    """A robot driving itself, reporting `t,x,y,heading_deg` lines as it goes (a survey while driving: t in
    seconds on the host's clock, time.time(), which the robot's clock must share, e.g. by NTP; heading in
    degrees anticlockwise from the plan's +x axis). A thread reads the lines as they come; a malformed line
    ends the stream with its one sentence (`error`), as its end does.

        poses = TimedPoses("-"); poses.start()
        poses.upto()        # (K, 4) array of t, x, y, heading_deg received so far, in time order
    """

    def __init__(self, source: str):
        try:
            self.f = sys.stdin if source == "-" else open(source, encoding="utf-8")  # noqa: SIM115
        except OSError as exc:
            raise UserError(f"cannot read the pose stream {source}: {exc.strerror or exc}") from None
        self.source = "standard input" if source == "-" else source
        self.rows: list[tuple[float, float, float, float]] = []
        self.ended = False
        self.error: str | None = None
        self._lock = threading.Lock()

    def start(self) -> None:
        threading.Thread(target=self._read, daemon=True, name="pose-stream").start()

    def _read(self) -> None:
        line = 0
        try:
            for text in self.f:
                line += 1
                if not text.strip():
                    continue
                row = self.parse(text, line)
                with self._lock:
                    if self.rows and row[0] <= self.rows[-1][0]:
                        raise UserError(f"{self.source} line {line}: t must increase from pose to pose")
                    self.rows.append(row)
        except UserError as exc:
            self.error = str(exc)
        except (OSError, UnicodeDecodeError) as exc:
            self.error = f"cannot read the pose stream {self.source}: {exc}"
        finally:
            self.ended = True

    def parse(self, text: str, line: int) -> tuple[float, float, float, float]:
        try:
            vals = [float(c) for c in text.strip().split(",")]
        except ValueError:
            vals = []
        if len(vals) != 4 or not all(math.isfinite(v) for v in vals):
            raise UserError(
                f"{self.source} line {line}: expected 't,x,y,heading_deg' (finite numbers), got {text!r}"
            )
        return vals[0], vals[1], vals[2], vals[3]

    def upto(self):
        import numpy as np

        with self._lock:
            return np.array(self.rows, dtype=float).reshape(-1, 4)


class RobotClient:
    """Sets the simulated robot's true pose: `RobotClient("sim://127.0.0.1:40123").move(x, y)`."""

    def __init__(self, url: str):
        if not url.startswith("sim://"):
            raise UserError(f"a simulated robot is addressed as sim://HOST:PORT, got {url!r}")
        host, _, port = url[len("sim://") :].partition(":")
        try:
            self.sock = socket.create_connection((host, int(port)), timeout=5)
        except (OSError, ValueError) as exc:
            raise UserError(f"no simulated world answers at {url}: {exc}") from None
        self.f = self.sock.makefile("rwb")

    def _ask(self, line: str) -> str:
        self.f.write(line.encode() + b"\n")
        self.f.flush()
        reply = self.f.readline().decode().strip()
        if not reply or reply.startswith("E"):
            raise UserError(f"the simulated world refused {line!r}: {reply or 'no answer'}")
        return reply

    def move(self, x: float, y: float, heading_deg: float | None = None) -> None:
        self._ask(f"POSE {x} {y}" + ("" if heading_deg is None else f" {heading_deg}"))

    def attitude(self, roll_deg: float, pitch_deg: float, yaw_deg: float) -> None:
        """Turn the sensor in place (degrees, magnetic.body_to_plan), as in a calibration dance."""
        self._ask(f"ATTITUDE {roll_deg!r} {pitch_deg!r} {yaw_deg!r}")

    def wait(self, seconds: float) -> None:
        self._ask(f"WAIT {seconds}")

    def where(self) -> tuple[float, float, float, float]:
        _, x, y, h, t = self._ask("WHERE").split()
        return float(x), float(y), float(h), float(t)

    def drive(
        self, keyframes, scale_error: float = 0.02, drift_deg_per_min: float = 2.0, seed: int = 0
    ) -> int:
        """Drive the robot along keyframes ((t_s, x, y, heading_deg) rows, t from 0) in board time, its
        odometry off by scale_error and drifting by drift_deg_per_min; the board time (ms) it started."""
        cells = " ".join(f"{v!r}" for row in keyframes for v in map(float, row))
        return int(self._ask(f"DRIVE {scale_error!r} {drift_deg_per_min!r} {int(seed)} {cells}").split()[1])

    def odometry(self) -> tuple[float, float, float, int]:
        """The robot's odometry since the previous call (or the drive's start): (dx, dy) m in the plan
        frame, dtheta rad, and the board time (ms) it runs to."""
        _, dx, dy, dth, t = self._ask("ODOM").split()
        return float(dx), float(dy), float(dth), int(t)

    def clock_ms(self) -> int:
        """The world's board time (ms, unwrapped) as the board last reported it, while the robot drives:
        the simulated robot's clock, the one its drive's poses are in (ODOM's t_ms)."""
        return self.odometry()[3]

    def close(self) -> None:
        self.f.close()
        self.sock.close()
