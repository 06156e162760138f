"""The host end of the serial link to a mobile node (docs/protocol.md), over pyserial.

    with BoardLink("/dev/ttyUSB0") as link:       # or the pty a simulated board prints, or socket://...
        hello = link.hello()                       # checks the protocol version
        fp = link.sample(point_seq=0)              # one FINGERPRINT dict
        link.set_heading(90.0, age_ms=15)          # the robot's heading: next SAMPLE in the world frame
        raw = link.mag_stream(300, interval_ms=50) # MAGRAW dicts of a calibration dance
        link.set_calibration(A_inv, b_ut)          # stored on the board (calib.json), applied from then on

Corrupt frames are counted and skipped (link.deframer.stats()); every failure a user can cause (no such
port, a board that never says HELLO, another protocol version) is a UserError of one sentence.
"""

from __future__ import annotations

import math
import time
from collections import deque

import serial

from magfuse.errors import UserError
from magfuse.fw import wire, wirehost

BAUD = 115200


class BoardRefused(UserError):
    """The board answered a command with ERROR (or an ACK that is not OK); code is the wire error code.

    `what` names the refused thing in the sentence ("the command", "the model", ...)."""

    def __init__(self, code: int, text: str, what: str = "the command"):
        super().__init__(f"the board refused {what}: {wirehost.error_name(code)}: {text}")
        self.code = code


class NoAnswer(UserError):
    """The board did not answer a command in time (a caller may send it again)."""


class BoardLink:
    def __init__(self, port: str, baud: int = BAUD):
        self.port_name = port
        try:
            self.port = serial.serial_for_url(port, baudrate=baud, timeout=0.02)
        except (serial.SerialException, OSError, ValueError) as exc:
            reason = getattr(exc, "strerror", None) or str(exc)
            raise UserError(f"cannot open serial port {port}: {reason}") from None
        self.deframer = wire.Deframer()
        self.seq = 0
        self.port.write(b"\x00")  # a lone delimiter ends any noise on the line before our first frame
        self.logs: list[str] = []
        self._pending: deque = deque()  # frames read and not yet handed to a caller of messages()
        self.hello_msg: dict | None = None

    def __enter__(self) -> BoardLink:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self.port.close()

    # ------------------------------------------------------------------------------------ plumbing

    def send(self, mtype: int, msg: dict) -> int:
        seq = self.seq
        self.port.write(wire.encode(mtype, seq, msg))
        self.seq = (self.seq + 1) & 0xFFFF
        return seq

    def messages(self, timeout_s: float):
        """Yield (type, seq, msg) as frames arrive, until timeout_s passes without the caller stopping.

        Frames read with the one the caller stopped at wait for the next call: none is lost."""
        end = time.monotonic() + timeout_s
        while True:
            while self._pending:
                yield self._pending.popleft()
            if time.monotonic() >= end:
                return
            try:
                data = self.port.read(self.port.in_waiting or 1)
            except (serial.SerialException, OSError) as exc:
                raise UserError(f"the serial link {self.port_name} failed: {exc}") from None
            for m in self.deframer.feed(data):
                if m[0] == wire.LOG:
                    self.logs.append(m[2]["text"])
                self._pending.append(m)
            if self.deframer.peer_version is not None:
                raise UserError(f"{self.port_name}: {wire.mismatch_text(self.deframer.peer_version)}")

    def _await(self, ref: int, timeout_s: float, accept=None, what: str = "the command") -> dict:
        """The answer to the COMMAND sent with seq `ref`: the first message for which accept(type, msg)
        holds (by default: the OK ACK of ref), every message read meanwhile offered to accept in turn.

        An ERROR quoting ref, or an ACK of ref that is not OK, raises BoardRefused (naming `what`); no
        answer within timeout_s raises NoAnswer."""
        for mtype, _seq, reply in self.messages(timeout_s):
            if accept is not None and accept(mtype, reply):
                return reply
            if mtype in (wire.ACK, wire.ERROR) and reply["ref_seq"] == ref:
                if mtype == wire.ERROR or reply["code"] != wire.OK:
                    raise BoardRefused(reply["code"], reply.get("text", ""), what)
                if accept is None:
                    return reply
        raise NoAnswer(f"no answer from the board on {self.port_name} within {timeout_s:.0f} s")

    def command(self, msg: dict, expect: int, timeout_s: float, match=None) -> dict:
        """Send a COMMAND and wait for the answer of type `expect` (for which match(msg) holds)."""
        ref = self.send(wire.COMMAND, msg)
        return self._await(ref, timeout_s, lambda t, m: t == expect and (match is None or match(m)))

    def request(self, msg: dict, timeout_s: float = 5.0, what: str = "the command") -> int:
        """Send a COMMAND that is answered by an ACK alone; returns its seq. An ERROR is BoardRefused,
        silence NoAnswer (both UserErrors)."""
        ref = self.send(wire.COMMAND, msg)
        self._await(ref, timeout_s, what=what)
        return ref

    # ------------------------------------------------------------------------------------ commands

    def hello(self, timeout_s: float = 5.0, role: str | None = "mobile") -> dict:
        """Ask for HELLO and check it; the board also says HELLO by itself when it starts."""
        self.send(wire.COMMAND, {"cmd": wire.CMD_HELLO_REQUEST})
        for mtype, _seq, msg in self.messages(timeout_s):
            if mtype == wire.HELLO:
                if role is not None and msg["role"] != role:
                    raise UserError(
                        f"the board on {self.port_name} is a {msg['role']} (board {msg['board_id']}); "
                        f"this needs a {role}"
                    )
                self.hello_msg = msg
                return msg
        raise UserError(
            f"no board said HELLO on {self.port_name} within {timeout_s:.0f} s: is magfuse firmware running "
            f"there, at {self.port.baudrate} baud?"
        )

    def sample(self, point_seq: int, n: int = 10, timeout_ms: int = 3000) -> dict:
        """One FINGERPRINT: n beacons per anchor and n magnetometer samples, taken now."""
        return self.command(
            {"cmd": wire.CMD_SAMPLE, "n_samples": n, "timeout_ms": timeout_ms, "point_seq": point_seq},
            wire.FINGERPRINT,
            timeout_ms / 1000 + 5.0,
            match=lambda fp: fp["point_seq"] == point_seq,
        )

    def mag_stream(self, n: int, interval_ms: int = 50, timeout_s: float | None = None) -> list[dict]:
        """n raw magnetometer samples (MAGRAW dicts, index 0..n-1), one every interval_ms on the board."""
        if not 1 <= n <= 65535 or not 0 <= interval_ms <= 65535:
            raise UserError(
                f"a magnetometer stream takes 1..65535 samples 0..65535 ms apart, not {n} / {interval_ms}"
            )
        ref = self.send(wire.COMMAND, {"cmd": wire.CMD_MAG_STREAM, "n": n, "interval_ms": interval_ms})
        if timeout_s is None:
            timeout_s = 5.0 + n * (interval_ms + 20) / 1000  # 75 Hz output: a sample every 14 ms at best
        got: list[dict] = []
        acked = False

        def take(mtype: int, reply: dict) -> bool:  # the samples that follow the stream's ACK, in order
            nonlocal acked
            if mtype == wire.ACK and reply["ref_seq"] == ref:
                acked = True
            elif mtype == wire.MAGRAW and acked:
                if reply["index"] != len(got):
                    raise UserError(
                        f"the magnetometer stream lost samples: got index {reply['index']} after {len(got)}"
                    )
                got.append(reply)
            return len(got) == n

        try:
            self._await(ref, timeout_s, take, what="the magnetometer stream")
        except NoAnswer:
            raise UserError(
                f"the magnetometer stream on {self.port_name} stopped after {len(got)} of {n} samples "
                f"({timeout_s:.0f} s)"
            ) from None
        return got

    def set_calibration(self, a_inv, b_ut) -> None:
        """Store M = A^-1 (3 x 3) and b (3, uT) on the board; it corrects m = M (B - b) from then on.

        Checked here first with the board's own rule (magfuse.fw.sampling.calibration), so a value the
        board would refuse is a UserError and nothing is sent.
        """
        from magfuse.fw import sampling

        m = [float(v) for row in a_inv for v in row]
        b = [float(v) for v in b_ut]
        if len(m) != 9 or len(b) != 3:
            raise UserError("a calibration is a 3 x 3 matrix A^-1 and a 3-vector b")
        try:
            sampling.calibration(m, b)
        except (ValueError, OverflowError) as exc:
            raise UserError(f"the calibration cannot be sent to the board: {exc}") from None
        self.request({"cmd": wire.CMD_SET_CALIBRATION, "m": m, "b_ut": b})

    def clear_calibration(self) -> None:
        """Make the board forget its calibration (it deletes calib.json and reports raw fields again)."""
        self.request({"cmd": wire.CMD_SET_CALIBRATION, "m": None, "b_ut": None})

    def set_heading(self, deg: float, age_ms: int = 0) -> None:
        """The robot's heading (deg, anticlockwise from the plan's +x seen from above), measured age_ms ago.

        An angle in -360..360 is wrapped into [0, 360) and sent in centidegrees; anything else is refused,
        as is an age above the board's limit (2000 ms): then nothing is sent (the board would refuse it too).
        """
        from magfuse.fw import sampling

        if isinstance(deg, bool) or not isinstance(deg, (int, float)) or not math.isfinite(deg):
            raise UserError(f"a heading must be a finite number of degrees, not {deg!r}")
        if not -360.0 <= deg <= 360.0:
            raise UserError(f"heading {deg} deg is outside -360..360 degrees")
        if not isinstance(age_ms, int) or age_ms < 0:
            raise UserError(f"a heading's age must be a whole number of milliseconds >= 0, not {age_ms!r}")
        if age_ms > HEADING_MAX_AGE_MS:
            raise UserError(
                f"the heading is stale: measured {age_ms} ms ago, the board takes headings at most "
                f"{HEADING_MAX_AGE_MS} ms old"
            )
        cdeg = int(round(deg * 100)) % sampling.HEADING_UNITS
        self.request({"cmd": wire.CMD_SET_HEADING, "heading_cdeg": cdeg, "age_ms": age_ms})

    def clear_heading(self) -> None:
        """Tell the board there is no heading (the robot is turning): its next SAMPLEs are in the sensor frame."""
        self.request({"cmd": wire.CMD_SET_HEADING, "heading_cdeg": wire.HEADING_NONE, "age_ms": 0})

    def status(self, timeout_s: float = 5.0) -> dict:
        """The node's STATUS: {"counters": {name: int}, "note": str} (docs/protocol.md, STATUS)."""
        return self.command({"cmd": wire.CMD_STATUS}, wire.STATUS, timeout_s)

    def repl(self, timeout_s: float = 5.0) -> None:
        """Ask the node to leave its main loop for the MicroPython REPL (so that mpremote can reach it)."""
        self.request({"cmd": wire.CMD_REPL}, timeout_s, what="the REPL command")


HEADING_MAX_AGE_MS = 2000  # firmware/mobile.py HEADING_MAX_AGE_MS
