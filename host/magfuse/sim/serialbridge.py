"""A simulated board's serial port: a child process's stdin/stdout, as a pty path or a loopback TCP URL.

    >>> with PtyBridge(["micropython"], cwd="devroot") as b:          # a "board" on /dev/pts/N
    ...     serial.Serial(b.port, 115200).write(b"print(1+1)\\r")
    >>> with TcpBridge(["micropython"], cwd="devroot") as b:          # a fresh "board" per connection
    ...     subprocess.run(["mpremote", "connect", b.url, "resume", "ls"])

It replaces the socat recipes of the embedded-harness notes (section 3), with the standard library only:

* The child always runs on a pty of its own, in raw mode with no echo, because the MicroPython unix port
  offers its REPL (and so the raw REPL that mpremote speaks) only when stdin is a terminal. Raw mode keeps
  the line binary-clean: no CR/LF translation, no echo, no signals from 0x03.
* `PtyBridge` gives pyserial a second pty to open by path, like /dev/ttyUSB0. The bridge holds that pty's
  slave end open itself, so a client may open and close the port repeatedly without a hangup; one child
  serves the bridge's whole life, and when it exits the port goes silent (like a crashed board).
* `TcpBridge` serves `socket://127.0.0.1:PORT` (pyserial's URL, which mpremote accepts) and starts a
  fresh child per connection, like socat's `fork`. Closing the connection ends that child and the child
  exiting closes the connection. This suits mpremote against the unix port, which exits on soft reset.
  Every child shares `cwd`, which the unix port uses as the board's filesystem, so files persist.

Two threads per connection copy bytes, one each way, with non-blocking writes, so a side that stops
reading stalls only its own direction. Shutdown wakes them through a pipe, terminates the child's process
group (SIGTERM, then SIGKILL) and closes every descriptor.

Manual use, e.g. to point mpremote or a monitor at the simulated firmware:

    python -m magfuse.sim.serialbridge --tcp 5555 --cwd devroot -- micropython main.py
    python -m magfuse.sim.serialbridge --link ./ttyFAKE -- micropython
"""

from __future__ import annotations

import argparse
import os
import select
import signal
import socket
import subprocess
import sys
import threading
import time
import tty

__all__ = ["PtyBridge", "TcpBridge", "main"]

_CHUNK = 65536
_QUICKACK = getattr(socket, "TCP_QUICKACK", None)  # Linux only


def _pump(src: int, dst: int, stop_fd: int, on_end, after_read=None, write=os.write) -> None:
    """Copy bytes from fd `src` to fd `dst` until EOF or error on either side, or `stop_fd` is readable;
    `write(dst, data)` (os.write's signature) writes them."""
    poller = select.poll()
    poller.register(stop_fd, select.POLLIN)
    pending = b""
    while True:
        # Watch only the side that can make progress: poll reports HUP even for an fd registered with no
        # events, so leaving `src` registered while a write is pending would spin on a dead child.
        if pending:
            poller.register(dst, select.POLLOUT)
        else:
            poller.register(src, select.POLLIN)
        events = dict(poller.poll())
        poller.unregister(dst if pending else src)
        if events.get(stop_fd):
            return
        if not pending:
            try:
                data = os.read(src, _CHUNK)
            except BlockingIOError:
                continue
            except OSError:  # EIO: a pty whose other end is closed (the child exited)
                data = b""
            if not data:
                on_end()
                return
            if after_read:
                after_read()
            pending = data
        try:
            pending = pending[write(dst, pending) :]
        except BlockingIOError:
            continue
        except OSError:  # EIO on a dead pty, EPIPE/ECONNRESET on a socket
            on_end()
            return


def _start_threads(
    name: str, a: int, b: int, stop_fd: int, on_end, after_read_a=None, write_b=os.write
) -> list[threading.Thread]:
    threads = [
        threading.Thread(
            target=_pump, args=(a, b, stop_fd, on_end, after_read_a, write_b), name=f"{name}>", daemon=True
        ),
        threading.Thread(target=_pump, args=(b, a, stop_fd, on_end), name=f"{name}<", daemon=True),
    ]
    for t in threads:
        t.start()
    return threads


class _Child:
    """A process whose stdin, stdout (and by default stderr) are the slave end of a fresh raw pty."""

    def __init__(self, cmd, env=None, cwd=None, stderr=subprocess.STDOUT):
        self.master, slave = os.openpty()
        try:
            tty.setraw(slave)  # cfmakeraw: no echo, no ICRNL/ONLCR, no ISIG; 8-bit clean
            self.proc = subprocess.Popen(
                list(cmd),
                stdin=slave,
                stdout=slave,
                stderr=stderr,
                env=env,
                cwd=cwd,
                start_new_session=True,
                close_fds=True,
            )
        except BaseException:
            os.close(self.master)
            raise
        finally:
            os.close(slave)  # only the child holds the slave now, so its exit gives EIO on the master
        os.set_blocking(self.master, False)

    def stop(self, grace: float = 1.0) -> None:
        """Terminate the child's process group (SIGTERM, then SIGKILL after `grace` s); close the pty."""
        if self.proc.poll() is None:
            self._signal(signal.SIGTERM)
            try:
                self.proc.wait(grace)
            except subprocess.TimeoutExpired:
                self._signal(signal.SIGKILL)
                self.proc.wait()
        if self.master >= 0:  # once only: a second close could hit a descriptor reused meanwhile
            os.close(self.master)
            self.master = -1

    def _signal(self, sig: int) -> None:
        try:
            os.killpg(self.proc.pid, sig)  # its own session (start_new_session), so the group id is its pid
        except ProcessLookupError:
            pass


class PtyBridge:
    """A child process as a serial port path: `with PtyBridge(cmd) as b: serial.Serial(b.port)`.

    `link`, if given, is a symlink made to the pty (removed again on close), for a stable path.
    `stderr` is where the child's stderr goes: by default the same line as stdout, like a board's REPL
    UART; or anything `subprocess.Popen` accepts (None inherits, DEVNULL, a file).
    """

    def __init__(self, cmd, env=None, cwd=None, link=None, stderr=subprocess.STDOUT):
        self.cmd, self.env, self.cwd, self.link, self.stderr = list(cmd), env, cwd, link, stderr
        self.child: _Child | None = None
        self.slave_name = ""
        self._fds: list[int] = []
        self._threads: list[threading.Thread] = []
        self._lock = threading.Lock()
        self._to_child = 0  # bytes from the port written to the child's line (to_child())
        self._to_child_lock = threading.Lock()

    @property
    def port(self) -> str:
        """The path pyserial, esptool or mpremote open: the symlink if one was asked for, else /dev/pts/N."""
        return str(self.link) if self.link else self.slave_name

    @property
    def returncode(self) -> int | None:
        return self.child.proc.poll() if self.child else None

    def start(self) -> PtyBridge:
        master, slave = os.openpty()
        self._fds += [master, slave]  # the slave stays open here so clients may come and go
        tty.setraw(slave)
        self.slave_name = os.ttyname(slave)
        stop_r, stop_w = os.pipe()
        self._fds += [stop_r, stop_w]
        self._stop_w = stop_w
        try:
            if self.link:
                if os.path.islink(self.link):
                    os.unlink(self.link)
                os.symlink(self.slave_name, self.link)
            self.child = _Child(self.cmd, self.env, self.cwd, self.stderr)
        except BaseException:
            self.close()
            raise
        os.set_blocking(master, False)
        self._threads = _start_threads(
            "pty", master, self.child.master, stop_r, lambda: None, None, self._write_to_child
        )
        return self

    def _write_to_child(self, fd: int, data: bytes) -> int:
        with self._to_child_lock:  # held from before the child can read the bytes until they are counted
            n = os.write(fd, data)
            self._to_child += n
            return n

    def to_child(self) -> int:
        """How many bytes from the port the bridge has written to the child's line so far: all the child
        can have read. Any answer the child gave to bytes it read is counted in it."""
        with self._to_child_lock:
            return self._to_child

    def wait_to_child(self, total: int, timeout_s: float = 5.0) -> bool:
        """Wait until to_child() reaches `total`, at most timeout_s; whether it has: a test's proof that
        what it wrote is on the child's line, where the child's next read finds it."""
        end = time.monotonic() + timeout_s
        while self.to_child() < total:
            if time.monotonic() >= end:
                return False
            time.sleep(0.001)
        return True

    def close(self) -> None:
        with self._lock:
            if not self._fds:
                return
            if self._threads:
                os.write(self._stop_w, b"x")
                for t in self._threads:
                    t.join(2)
            if self.child:
                self.child.stop()
            for fd in self._fds:
                os.close(fd)
            self._fds = []
            if self.link and os.path.islink(self.link):
                os.unlink(self.link)

    def __enter__(self) -> PtyBridge:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()


class _Session:
    """One TCP connection and the child started for it; ends when either side does."""

    def __init__(self, conn: socket.socket, child: _Child, linger: float):
        self.conn, self.child, self.linger = conn, child, linger
        self._stop_r, self._stop_w = os.pipe()
        self._closed = False
        self._done = threading.Event()
        self._lock = threading.Lock()
        conn.setblocking(False)
        # A REPL exchanges many tiny writes; Nagle plus delayed ACKs would add ~40 ms to each round trip.
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.threads = _start_threads(
            "tcp", conn.fileno(), child.master, self._stop_r, self._ended, self._quickack
        )

    def _quickack(self) -> None:
        # pyserial's socket:// client keeps Nagle on, so each of its small writes waits for our ACK; ACK at
        # once (Linux re-enters delayed-ACK mode by itself, hence after every read).
        if _QUICKACK is not None:
            try:
                self.conn.setsockopt(socket.IPPROTO_TCP, _QUICKACK, 1)
            except OSError:
                pass

    def _ended(self) -> None:
        # Called from a pump thread: finish in another one, so that close() may join both pumps.
        threading.Thread(target=self.close, args=(True,), daemon=True).start()

    def close(self, linger: bool = False) -> None:
        """Stop both pumps, close the connection, stop the child; a second caller waits for the first."""
        with self._lock:
            first, self._closed = not self._closed, True
        if not first:
            self._done.wait(5)
            return
        os.write(self._stop_w, b"x")
        for t in self.threads:
            t.join(2)
        try:
            self.conn.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self.conn.close()
        if linger:  # the client hung up: let a child that is finishing its last command exit by itself
            deadline = time.monotonic() + self.linger
            while self.child.proc.poll() is None and time.monotonic() < deadline:
                time.sleep(0.01)
        self.child.stop()
        os.close(self._stop_r)
        os.close(self._stop_w)
        self._done.set()

    @property
    def closed(self) -> bool:
        return self._closed


class TcpBridge:
    """A child process per TCP connection: `with TcpBridge(cmd) as b: serial.serial_for_url(b.url)`.

    `port=0` picks a free port; `url` is `socket://127.0.0.1:PORT`. `linger` is how long a child may
    keep running after its client hung up before it is terminated.
    """

    def __init__(
        self, cmd, env=None, cwd=None, host="127.0.0.1", port=0, stderr=subprocess.STDOUT, linger=0.2
    ):
        self.cmd, self.env, self.cwd, self.stderr, self.linger = list(cmd), env, cwd, stderr, linger
        self.host, self.port = host, port
        self.connections = 0
        self._sessions: list[_Session] = []
        self._server: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()

    @property
    def url(self) -> str:
        return f"socket://{self.host}:{self.port}"

    def start(self) -> TcpBridge:
        server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            server.bind((self.host, self.port))
            server.listen(8)
        except OSError:
            server.close()
            raise
        self._server = server
        self.port = server.getsockname()[1]
        self._stop_r, self._stop_w = os.pipe()
        self._thread = threading.Thread(target=self._serve, name="tcp-accept", daemon=True)
        self._thread.start()
        return self

    def _serve(self) -> None:
        assert self._server is not None
        poller = select.poll()
        poller.register(self._server, select.POLLIN)
        poller.register(self._stop_r, select.POLLIN)
        while True:
            events = dict(poller.poll())
            if events.get(self._stop_r):
                return
            try:
                conn, _ = self._server.accept()
            except OSError:
                continue
            try:
                child = _Child(self.cmd, self.env, self.cwd, self.stderr)
            except OSError as exc:
                print(f"serialbridge: cannot start {self.cmd[0]}: {exc}", file=sys.stderr)
                conn.close()
                continue
            with self._lock:
                self.connections += 1
                self._sessions = [s for s in self._sessions if not s.closed]
                self._sessions.append(_Session(conn, child, self.linger))

    def close(self) -> None:
        if self._server is None:
            return
        os.write(self._stop_w, b"x")
        if self._thread:
            self._thread.join(2)
        self._server.close()
        self._server = None
        with self._lock:
            sessions, self._sessions = self._sessions, []
        for s in sessions:
            s.close()
        os.close(self._stop_r)
        os.close(self._stop_w)

    def __enter__(self) -> TcpBridge:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m magfuse.sim.serialbridge",
        description="Serve a command (e.g. the MicroPython unix port) as a serial port, until Ctrl-C.",
        epilog="Example: python -m magfuse.sim.serialbridge --tcp 5555 --cwd devroot -- micropython",
    )
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--tcp", type=int, metavar="PORT", help="serve socket://127.0.0.1:PORT, a child each")
    where.add_argument("--link", metavar="PATH", help="make PATH a symlink to the pty (default: print it)")
    parser.add_argument("--cwd", help="the child's working directory (the simulated board's filesystem)")
    parser.add_argument("cmd", nargs=argparse.REMAINDER, help="the command, after --")
    args = parser.parse_args(argv)
    cmd = args.cmd[1:] if args.cmd[:1] == ["--"] else args.cmd
    if not cmd:
        parser.error("give the command to run after --")
    bridge = (
        TcpBridge(cmd, cwd=args.cwd, port=args.tcp)
        if args.tcp is not None
        else PtyBridge(cmd, cwd=args.cwd, link=args.link)
    )
    with bridge:
        print(bridge.url if isinstance(bridge, TcpBridge) else bridge.port, flush=True)
        try:
            while isinstance(bridge, TcpBridge) or bridge.returncode is None:
                time.sleep(0.2)
        except KeyboardInterrupt:
            pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
