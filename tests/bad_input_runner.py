"""The runner of the host's bad-input table (tests/bad_inputs.py): a case, its fixtures, its outcome.

    fx = Fixtures()
    outcome = run_case(CASES[0], Path(tmp) / "case", fx)   # -> Outcome: status, stderr, traceback, changed
    assert outcome.clear, outcome.problem()

Each case is a command line (run with the case's folder as the working directory), the files it finds
there (literal text or bytes, or one of the fixtures below changed for the case), and a fragment the
error message must contain. A clear error is exit status 2, exactly one line on standard error, no
traceback, and no file of the folder created, removed or changed (the folder is snapshot before and
after). Cases run in-process through magfuse.cli.main (fast), except:

- needs "board": a simulated mobile node of the room (magfuse.sim.boardsim.SimBoard: the real firmware
  under the unix port behind a pty), started once for all such cases; `{port}` in argv is its pty.
- needs "peer": a pseudo-terminal whose far end (ScriptedPeer) answers HELLO as a mobile node and then
  sends the case's frames: hostile but CRC-valid ones no firmware sends; `{port}` in argv is its device.
- needs "rofs": the case's `ro/` folder is a read-only mount (a bind mount remounted read-only in a
  private mount namespace: `unshare -m` as root, `unshare -m -r` otherwise), so the command runs in a
  child process; `rofs_available()` says whether this machine allows it.

Plain Python (no pytest), so that tools/bench_robustness.py can run the table as tests/test_bad_inputs.py does.
Fixtures are built once per process (`Fixtures`), by the verbs themselves (FIXTURE_STEPS): a generic CSV
of 30 points, the store `magfuse import` makes of it (and one of two surveys, one too small to split, one
without a magnetometer), a bundle `magfuse train` fits on it (mlp-lm, 2 hidden, 1 restart,
seed 0), its int8 artifact (`magfuse export`), and a plan of the room (`magfuse plan grid`).
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import io
import json
import os
import pty
import select
import shlex
import shutil
import subprocess
import sys
import tempfile
import threading
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

Source = str | bytes | Callable[["Fixtures"], str | bytes]
_WITH_SUBVERBS = ("plan", "sim", "board", "map", "serve")


@dataclass(frozen=True)
class Case:
    """One bad input: `magfuse ARGV` in a folder holding `files`; the one-line error contains `expect`."""

    id: str
    argv: str  # shlex-split; {port} is the simulated node's pty (needs "board") or the peer's (needs "peer")
    expect: str  # a fragment of the error message (compared case-insensitively)
    files: tuple[tuple[str, Source], ...] = ()
    stdin: str = ""
    needs: str = ""  # "", "board", "peer" or "rofs"
    frames: Callable[[], bytes] | None = None  # what the peer sends after its HELLO (needs "peer")

    @property
    def verb(self) -> str:
        """The verb the case exercises ("" for none), with its sub-verb where it has them: "plan grid"."""
        words = shlex.split(self.argv)[:2]
        return " ".join(words) if words and words[0] in _WITH_SUBVERBS else "".join(words[:1])


@dataclass
class Outcome:
    status: int | None
    stdout: str
    stderr: str
    traceback: bool  # an exception other than the verb's UserError escaped
    changed: list[str] = field(default_factory=list)  # files created, removed or changed

    @property
    def lines(self) -> list[str]:
        return [line for line in self.stderr.splitlines() if line.strip()]

    @property
    def clear(self) -> bool:
        return self.status == 2 and len(self.lines) == 1 and not self.traceback and not self.changed

    def problem(self) -> str:
        if self.traceback:
            return f"traceback:\n{self.stderr}"
        if self.status == 0:
            return f"accepted silently (exit 0): {self.stdout.strip()[:300]!r}"
        if self.status != 2:
            return f"exit status {self.status}, not 2: {self.stderr!r}"
        if len(self.lines) != 1:
            return f"{len(self.lines)} lines on standard error, not one: {self.stderr!r}"
        if self.changed:
            return f"files created, removed or changed: {self.changed}"
        return ""


# ------------------------------------------------------------------------------------------ fixtures


def _fixture_csv(n_grid: int = 24, n_test: int = 6) -> str:
    """A generic fingerprint CSV: two anchors, a magnetometer, grid points and test points (seed-free)."""
    rows = ["seq,kind,x,y,rssi_1,rssi_2,bx,by,bz"]
    for i in range(n_grid + n_test):
        kind = "grid" if i < n_grid else "test"
        x, y = (i % 6) * 0.5 + (0.25 if kind == "test" else 0), (i // 6) * 0.5
        r1, r2 = -40 - 6 * x - 2 * y, -45 - 3 * x - 5 * y
        bx, by, bz = 20 + 3 * x, -5 + 2 * y, 40 - x * y
        rows.append(f"{i},{kind},{x:g},{y:g},{r1:.1f},{r2:.1f},{bx:.2f},{by:.2f},{bz:.2f}")
    return "\n".join(rows) + "\n"


FIXTURE_STEPS = (  # valid command lines: what the fixtures are made with, and the table's control
    "import --format generic --db survey.sqlite --survey s survey.csv",
    "import --format generic --db two.sqlite --survey a survey.csv",
    "import --format generic --db two.sqlite --survey b survey.csv",
    "train --db survey.sqlite --method mlp-lm --hidden 2 --restarts 1 --out model.json",
    "export --model model.json --format int8 --out model.mfq",
    "plan grid --scenario room --out plan.csv",
    "import --format generic --db tiny.sqlite --survey t tiny.csv",
    "import --format generic --db nomag.sqlite --survey n nomag.csv",
)
TINY_CSV = (
    "seq,kind,x,y,rssi_1,bx,by,bz\n0,grid,0,0,-50,20,1,40\n1,grid,1,0,-60,21,1,40\n"  # too small to split
)
NOMAG_CSV = (
    "seq,kind,x,y,rssi_1\n0,grid,0,0,-50\n1,grid,1,0,\n2,grid,2,0,-70\n3,test,1,1,-65\n"  # no magnetometer
)


class Fixtures:
    """The valid inputs the cases start from, built once by the verbs themselves (see the module's doc)."""

    def __init__(self) -> None:
        self._tmp = tempfile.TemporaryDirectory(prefix="magfuse-bad-inputs-")
        self.dir = Path(self._tmp.name)
        self._built = False
        self._board = None
        self.steps: list[tuple[str, Outcome]] = []  # each FIXTURE_STEPS line and how it ended

    def board_port(self) -> str:
        """The pty of the simulated mobile node, started on first use (needs "board")."""
        if self._board is None:
            from magfuse.sim.boardsim import SimBoard

            board = SimBoard("room", seed=1)
            board.__enter__()
            self._board = board
        return self._board.port

    def build(self) -> None:
        if self._built:
            return
        d = self.dir
        (d / "survey.csv").write_text(_fixture_csv())
        (d / "tiny.csv").write_text(TINY_CSV)
        (d / "nomag.csv").write_text(NOMAG_CSV)
        for argv in FIXTURE_STEPS:
            out = _in_process(argv, d, "")
            self.steps.append((argv, out))
            if out.status != 0:
                raise RuntimeError(f"fixture step `magfuse {argv}` failed: {out.stderr.strip()}")
        self._built = True

    def bytes(self, name: str) -> bytes:
        self.build()
        return (self.dir / name).read_bytes()

    def text(self, name: str) -> str:
        return self.bytes(name).decode()

    def close(self) -> None:
        if self._board is not None:
            self._board.__exit__(None, None, None)
            self._board = None
        self._tmp.cleanup()


def fixture(name: str) -> Callable[[Fixtures], bytes]:
    """A fixture file as it is."""
    return lambda fx: fx.bytes(name)


def bundle_with(edit: Callable[[dict], object]) -> Callable[[Fixtures], str]:
    """The fixture bundle (model.json) with edit(b) applied to its dict in place."""

    def make(fx: Fixtures) -> str:
        b = json.loads(fx.text("model.json"))
        edit(b)
        return json.dumps(b)

    return make


def corrupt_page(name: str, page: int = 3) -> Callable[[Fixtures], bytes]:
    """A store with one page overwritten by garbage (the SQLite header and the other pages intact)."""

    def make(fx: Fixtures) -> bytes:
        data = bytearray(fx.bytes(name))
        size = int.from_bytes(data[16:18], "big") or 65536
        start = (page - 1) * size
        data[start : start + size] = bytes((i * 37 + 11) & 0xFF for i in range(size))
        return bytes(data)

    return make


def csv_rows(*rows: str, header: str = "seq,kind,x,y,rssi_1,bx,by,bz") -> str:
    return "\n".join((header, *rows)) + "\n"


# -------------------------------------------------------------------------------------------- peers


class ScriptedPeer:
    """The far end of a pseudo-terminal that answers HELLO_REQUEST as a mobile node, then sends `frames`.

    The line is a real pty; only the board's answers are scripted, so that a hostile frame (CRC-valid,
    of the wrong length) reaches the host exactly as a board would send it."""

    def __init__(self, frames: bytes = b""):
        self.frames = frames
        self.master, self.slave = pty.openpty()
        tty.setraw(self.slave)
        self.port = os.ttyname(self.slave)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)

    def __enter__(self) -> ScriptedPeer:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(2)
        os.close(self.master)
        os.close(self.slave)

    def _serve(self) -> None:
        from magfuse.fw import wire

        deframer = wire.Deframer()
        hello = {"fw_version": wire.FW_VERSION, "role": "mobile", "board_id": 100, "mac": bytes(6)}
        while not self._stop.is_set():
            ready, _, _ = select.select([self.master], [], [], 0.05)
            if not ready:
                continue
            try:
                data = os.read(self.master, 4096)
            except OSError:
                return
            for mtype, _seq, msg in deframer.feed(data):
                if mtype == wire.COMMAND and msg.get("cmd") == wire.CMD_HELLO_REQUEST:
                    os.write(self.master, wire.encode(wire.HELLO, 0, hello))
                    # apart from HELLO: BoardLink.hello() stops reading at HELLO, and what came in the
                    # same read after it would never be looked at
                    time.sleep(0.05)
                    os.write(self.master, self.frames)


def position_frame(payload: bytes, seq: int = 1) -> bytes:
    """A CRC-valid POSITION frame carrying payload (whatever its length)."""
    from magfuse.fw import wire

    return wire.frame_bytes(wire.POSITION, seq, payload)


# ------------------------------------------------------------------------------------------- running


def _snapshot(folder: Path) -> dict[str, str]:
    out = {}
    for p in sorted(folder.rglob("*")):
        rel = str(p.relative_to(folder))
        if p.is_dir():
            out[rel + "/"] = "dir"
        else:
            out[rel] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def _in_process(argv: str, folder: Path, stdin: str) -> Outcome:
    from magfuse import cli
    from magfuse.errors import UserError

    out, err = io.StringIO(), io.StringIO()
    status: int | None = None
    traceback = False
    old_cwd, old_stdin = os.getcwd(), sys.stdin
    try:
        os.chdir(folder)
        sys.stdin = io.StringIO(stdin)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                status = cli.main(shlex.split(argv))
            except SystemExit as exc:  # argparse
                status = exc.code if isinstance(exc.code, int) else 2
            except UserError as exc:  # escaped main: not turned into a sentence
                traceback = True
                print(f"UserError escaped cli.main: {exc!r}", file=sys.stderr)
            except Exception:  # noqa: BLE001 - the point of the table: count every escape
                import traceback as tb

                traceback = True
                tb.print_exc()
    finally:
        sys.stdin = old_stdin
        os.chdir(old_cwd)
    return Outcome(status, out.getvalue(), err.getvalue(), traceback)


_MOUNT_RO = 'mount --bind "$1" "$1" && mount -o remount,bind,ro "$1" "$1"'
_UNSHARE = (["unshare", "-m"], ["unshare", "-m", "-r"])  # as root; else in a user namespace of one's own


@functools.cache
def _unshare() -> tuple[list[str] | None, str]:
    """The unshare command that gives a private mount namespace where a bind mount can be made read-only
    (checked: a file cannot be created under it), or None and the reason."""
    if shutil.which("unshare") is None:
        return None, "unshare (util-linux) is not installed"
    why = ""
    with tempfile.TemporaryDirectory() as d:
        for cmd in _UNSHARE:
            script = _MOUNT_RO + ' && ! touch "$1/x" 2>/dev/null'
            r = subprocess.run(
                [*cmd, "sh", "-c", script, "sh", d], capture_output=True, text=True, timeout=30
            )
            if r.returncode == 0 and not Path(d, "x").exists():
                return cmd, ""
            why = why or r.stderr.strip() or f"exit status {r.returncode}"
    return None, f"no read-only mount can be made here ({' '.join(_UNSHARE[-1])}: {why})"


def rofs_available() -> str | None:
    """None when a read-only mount can be made here (unshare -m, or -m -r), else the reason it cannot."""
    return _unshare()[1] or None


def _read_only_mount(argv: str, folder: Path, stdin: str) -> Outcome:
    unshare = _unshare()[0]
    assert unshare is not None, rofs_available()
    cmd = [*unshare, "sh", "-c", _MOUNT_RO + ' && shift && exec "$@"', "sh", str(folder / "ro")]
    cmd += [sys.executable, "-m", "magfuse", *shlex.split(argv)]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p))
    r = subprocess.run(cmd, cwd=folder, input=stdin, capture_output=True, text=True, timeout=120, env=env)
    return Outcome(r.returncode, r.stdout, r.stderr, "Traceback (most recent call last)" in r.stderr)


def run_case(case: Case, folder: Path, fixtures: Fixtures) -> Outcome:
    """Set up the case's files in folder (new or empty), run it, and report what happened."""
    folder.mkdir(parents=True, exist_ok=True)
    if case.needs == "rofs":
        (folder / "ro").mkdir(exist_ok=True)
    for name, source in case.files:
        data = source(fixtures) if callable(source) else source
        path = folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(data, str):
            path.write_text(data)
        else:
            path.write_bytes(data)
    before = _snapshot(folder)
    if case.needs == "rofs":
        outcome = _read_only_mount(case.argv, folder, case.stdin)
    elif case.needs == "board":
        outcome = _in_process(case.argv.replace("{port}", fixtures.board_port()), folder, case.stdin)
    elif case.needs == "peer":
        with ScriptedPeer(case.frames() if case.frames else b"") as peer:
            outcome = _in_process(case.argv.replace("{port}", peer.port), folder, case.stdin)
    else:
        outcome = _in_process(case.argv, folder, case.stdin)
    after = _snapshot(folder)
    outcome.changed = sorted(k for k in before.keys() | after.keys() if before.get(k) != after.get(k))
    return outcome


def tally(results: list[tuple[Case, Outcome]]) -> dict[str, int]:
    """How the cases ended: clear (exit 2, one line naming what the case expects, no traceback, nothing
    written), tracebacks, silent accepts (exit 0), other exit statuses, more than one line, files written,
    and clear errors whose sentence lacks the case's fragment."""
    t = dict.fromkeys(
        ("cases", "clear", "tracebacks", "accepted", "other status", "lines", "written", "message"), 0
    )
    for case, o in results:
        t["cases"] += 1
        named = case.expect.lower() in o.stderr.lower()
        t["clear"] += o.clear and named
        t["tracebacks"] += o.traceback
        t["accepted"] += o.status == 0
        t["other status"] += o.status not in (0, 2)
        t["lines"] += len(o.lines) != 1
        t["written"] += bool(o.changed)
        t["message"] += o.clear and not named
    return t


def run_table(cases, fx: Fixtures | None = None) -> list[tuple[Case, Outcome]]:
    """Every case in its own folder of a temporary directory, with fx's fixtures (else new ones, removed
    after); rofs cases are left out where no read-only mount can be made."""
    rofs = rofs_available() is None
    own = fx is None
    fx = fx or Fixtures()
    results = []
    try:
        with tempfile.TemporaryDirectory(prefix="magfuse-bad-") as tmp:
            for i, case in enumerate(cases):
                if case.needs == "rofs" and not rofs:
                    continue
                results.append((case, run_case(case, Path(tmp) / f"{i:03d}", fx)))
    finally:
        if own:
            fx.close()
    return results
