"""magfuse.sim.serialbridge: a child process as a pty or socket:// serial port, opened with pyserial."""

from __future__ import annotations

import os
import sys
import time

import pytest
import serial
from conftest import micropython_binary

from magfuse.sim.serialbridge import PtyBridge, TcpBridge

# A child that echoes raw bytes (os.read/os.write: no text layer, no buffering).
ECHO = [
    sys.executable,
    "-c",
    "import os\nwhile True:\n    d = os.read(0, 4096)\n    if not d: break\n    os.write(1, d)",
]
ALL_BYTES = bytes(range(256))


def read_exactly(port: serial.SerialBase, n: int, timeout: float = 5.0) -> bytes:
    got = b""
    deadline = time.monotonic() + timeout
    while len(got) < n and time.monotonic() < deadline:
        got += port.read(n - len(got))
    return got


def read_until(port: serial.SerialBase, marker: bytes, timeout: float = 5.0) -> bytes:
    got = b""
    deadline = time.monotonic() + timeout
    while marker not in got and time.monotonic() < deadline:
        got += port.read(max(1, port.in_waiting))
    return got


def test_pty_is_binary_clean_both_ways():
    with PtyBridge(ECHO) as b:
        assert b.port.startswith("/dev/")
        with serial.Serial(b.port, 115200, timeout=0.5) as port:
            data = ALL_BYTES * 8 + b"\r\n\n\r\x03\x04\x11\x13"  # CR/LF, Ctrl-C/D, XON/XOFF untouched
            port.write(data)
            assert read_exactly(port, len(data)) == data


def test_pty_survives_clients_coming_and_going(tmp_path):
    link = tmp_path / "ttyFAKE"
    with PtyBridge(ECHO, link=link) as b:
        assert b.port == str(link) and os.path.realpath(link) == b.slave_name
        for i in range(3):
            with serial.Serial(b.port, 115200, timeout=0.5) as port:
                port.write(bytes([i]) * 10)
                assert read_exactly(port, 10) == bytes([i]) * 10
        child = b.child
    assert not link.exists()
    assert child.proc.returncode is not None
    with pytest.raises(OSError):
        os.fstat(child.master)


def test_pty_serves_the_unix_port_raw_repl(tmp_path):
    with PtyBridge([micropython_binary()], cwd=tmp_path) as b, serial.Serial(b.port, timeout=0.2) as port:
        port.write(b"\r\x03\x01")
        assert read_until(port, b"raw REPL; CTRL-B to exit\r\n>").endswith(b"raw REPL; CTRL-B to exit\r\n>")
        port.write(b"print(6 * 7)\x04")
        reply = read_until(port, b"\x04>")
        assert reply.startswith(b"OK42") and reply.endswith(b"\x04\x04>")  # "\n": no ONLCR on a raw pty


def test_pty_goes_silent_when_the_child_exits():
    with PtyBridge([sys.executable, "-c", "print('bye')"]) as b:
        with serial.Serial(b.port, timeout=0.2) as port:
            assert read_until(port, b"bye\n") == b"bye\n"  # raw mode: no LF -> CRLF on the child's tty
            b.child.proc.wait(5)
            port.write(b"ignored")
            assert port.read(10) == b""
        assert b.returncode == 0


def test_tcp_gives_each_connection_a_fresh_child():
    pid_then_echo = [sys.executable, "-c", "import os\nos.write(1, b'%d\\n' % os.getpid())\n" + ECHO[2]]
    pids = []
    with TcpBridge(pid_then_echo) as b:
        assert b.url.startswith("socket://127.0.0.1:")
        for _ in range(2):
            port = serial.serial_for_url(b.url, timeout=0.5)
            pids.append(read_until(port, b"\n").strip())
            port.write(ALL_BYTES)
            assert read_exactly(port, 256) == ALL_BYTES
            port.close()
        assert b.connections == 2
    assert len(set(pids)) == 2 and all(p.isdigit() for p in pids)


def test_tcp_child_exit_closes_the_connection():
    with TcpBridge([sys.executable, "-c", "print('bye')"]) as b:
        port = serial.serial_for_url(b.url, timeout=0.5)
        assert read_until(port, b"bye\n") == b"bye\n"
        with pytest.raises(serial.SerialException, match="disconnected"):
            deadline = time.monotonic() + 5
            while time.monotonic() < deadline:
                port.read(1)
        port.close()


def test_tcp_close_stops_the_children_of_open_connections():
    with TcpBridge(ECHO) as b:
        port = serial.serial_for_url(b.url, timeout=0.5)
        port.write(b"x")
        assert read_exactly(port, 1) == b"x"
        (session,) = b._sessions
    assert session.closed and session.child.proc.returncode is not None
    port.close()
