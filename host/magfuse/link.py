"""The host end of the serial link to a mobile node (docs/protocol.md), over pyserial.

    with BoardLink("/dev/ttyUSB0") as link:       # or the pty a simulated board prints, or socket://...
        hello = link.hello()                       # checks the protocol version
        fp = link.sample(point_seq=0)              # one FINGERPRINT dict

Corrupt frames are counted and skipped (link.deframer.stats()); every failure a user can cause (no such
port, a board that never says HELLO, another protocol version) is a UserError of one sentence.
"""

from __future__ import annotations

import time

import serial

from magfuse.errors import UserError
from magfuse.fw import wire

BAUD = 115200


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
        """Yield (type, seq, msg) as frames arrive, until timeout_s passes without the caller stopping."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            try:
                data = self.port.read(self.port.in_waiting or 1)
            except (serial.SerialException, OSError) as exc:
                raise UserError(f"the serial link {self.port_name} failed: {exc}") from None
            for m in self.deframer.feed(data):
                if m[0] == wire.LOG:
                    self.logs.append(m[2]["text"])
                yield m
            if self.deframer.peer_version is not None:
                raise UserError(f"{self.port_name}: {wire.mismatch_text(self.deframer.peer_version)}")

    def command(self, msg: dict, expect: int, timeout_s: float, match=None) -> dict:
        """Send a COMMAND and wait for the answer of type `expect` (for which match(msg) holds)."""
        ref = self.send(wire.COMMAND, msg)
        for mtype, _seq, reply in self.messages(timeout_s):
            if mtype == expect and (match is None or match(reply)):
                return reply
            if mtype == wire.ERROR and reply["ref_seq"] == ref:
                raise UserError(
                    f"the board refused the command: {wire.error_name(reply['code'])}: {reply['text']}"
                )
        raise UserError(f"no answer from the board on {self.port_name} within {timeout_s:.0f} s")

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
