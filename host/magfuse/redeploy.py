"""Redeploy in place: a running node handed back to the REPL, and the board's own files kept across a flash.

    to_repl("/dev/ttyUSB0")              # the REPL command (docs/protocol.md): mpremote can reach it now
    saved = backup("/dev/ttyUSB0", dir)  # the files of KEPT_FILES the board holds, copied into dir
    restore("/dev/ttyUSB0", dir, saved)  # ... and back, after the flash was erased and written

A running node ignores Ctrl-C (stdiolink, so that a 0x03 in a frame cannot stop it), so mpremote cannot
interrupt it: `magfuse board install` and `board flash` first send the REPL command, which the node
acknowledges before it leaves its main loop. A board that does not answer it is taken to be at the REPL
already (fresh MicroPython, or a node that crashed there). mpremote connects with `resume` here: no soft
reset, which the MicroPython unix port of a simulated board would answer by exiting.
"""

from __future__ import annotations

import ast
import shutil
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from magfuse import boardtools
from magfuse.errors import UserError

# The board's own data (docs/flashing.md): calibration, model, positioning settings, the STATUS counters
# kept across resets, and an anchor's boot counter (its beacons' replay counter must never go back).
KEPT_FILES = ("calib.json", "model.mfq", "position.json", "counters.json", "boot.count")
REPL_WAIT_S = 1.5  # how long a running node has to acknowledge the REPL command


def to_repl(port: str, timeout_s: float = REPL_WAIT_S) -> bool:
    """Ask the magfuse node on `port` to leave for the REPL; True if it acknowledged, False if nothing
    answered (the REPL may have the line already). A node that refuses is a UserError."""
    from magfuse.link import BoardLink, BoardRefused, NoAnswer

    try:
        link = BoardLink(port)
    except UserError:
        return False  # a port that does not open: mpremote or esptool will say why, in their words
    try:
        with link:
            link.repl(timeout_s)
            return True
    except NoAnswer:
        return False
    except BoardRefused as exc:
        raise UserError(
            f"the node on {port} refused the REPL command ({exc}); its firmware predates protocol 2: flash "
            "it again (magfuse board flash reaches the bootloader whatever runs)"
        ) from None


def _mpremote(port: str, *args: str) -> str:
    rc, out = boardtools.run([sys.executable, "-m", "mpremote", "connect", port, "resume", *args], echo=False)
    if rc != 0:
        raise UserError(boardtools.mpremote_failure(port, out))
    return out


def board_listing(port: str) -> list[str]:
    """The names in the board's root directory."""
    out = _mpremote(port, "exec", "import os; print('MFLS', repr(sorted(os.listdir())))")
    for line in out.splitlines():
        if line.startswith("MFLS "):
            return list(ast.literal_eval(line[5:]))
    raise UserError(f"mpremote listed nothing on {port}: {out.strip()[-200:]}")


def backup(port: str, dest: Path) -> list[str]:
    """Copy the KEPT_FILES the board holds into dest; returns their names (none copied: [])."""
    names = [n for n in KEPT_FILES if n in board_listing(port)]
    if names:
        dest.mkdir(parents=True, exist_ok=True)
        args: list[str] = []
        for n in names:
            args += ["+", "cp", ":" + n, str(dest / n)]
        _mpremote(port, *args[1:])
    return names


def restore(port: str, src: Path, names: list[str]) -> None:
    """Copy the files `names` from src back to the board's root."""
    if not names:
        return
    args: list[str] = []
    for n in names:
        args += ["+", "cp", str(src / n), ":" + n]
    _mpremote(port, *args[1:])


@contextmanager
def files_kept(port: str) -> Iterator[list[str]]:
    """Around a flash: the board's KEPT_FILES copied off before and back after; yields the names kept.
    Only a magfuse node that acknowledges the REPL command is read; a board where none answers keeps
    nothing. If the copy back fails, the sentence names the folder holding the copies."""
    saved = Path(tempfile.mkdtemp(prefix="magfuse-kept-"))
    names: list[str] = []
    if not to_repl(port):
        # No node answered: a blank chip, or MicroPython without our firmware (whose REPL a silent line
        # may not be either: mpremote would wait for it forever).
        print(f"magfuse: no magfuse node answered on {port}: no files to keep")
    else:
        try:
            names = backup(port, saved)
        except UserError as exc:
            print(f"magfuse: nothing kept from {port}: {exc}")
    if names:
        print(f"magfuse: kept {', '.join(names)} from {port} (copies in {saved})")
    yield names
    try:
        restore(port, saved, names)
    except UserError as exc:
        raise UserError(f"{exc}; the board's files are in {saved}: copy them back with mpremote cp") from None
    shutil.rmtree(saved, ignore_errors=True)
