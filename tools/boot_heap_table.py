#!/usr/bin/env python3
"""What the booted mobile node holds on the heap, piece by piece: a measuring aid, not a benchmark.

Runs on the 32-bit unix port at the board's heap (../shared/tools/micropython32 or $MAGFUSE_MICROPYTHON32),
from the firmware tree compiled as the board gets it (mpy-cross), against a world server of the room, in a
folder holding the simulated board's board.json, as tests/mpy/boot_heap.py does. Prints one table:

  module rows    gc.mem_alloc() after gc.collect(), before and after each module the node imports at boot,
                 in the order that imports them leaves first (what a module imports before it is counted
                 in its own row; the interpreter's string pool growing counts where it grows)
  object rows    the buffers the node allocates once at boot (wire.Writer's, wire.Deframer's: each made
                 alone, for its size), then the whole mobile.Mobile() (its state and buffers, the driver, the
                 calibration load's transient module and the names it interns); the simulated hardware
                 layer's Board beside them (not on a board, not in the sum)
  booted node    tests/mpy/boot_heap.py's figures, the ones tests/test_board_limits.py holds to the board
                 profile: the boot ("boot"), the simulated hardware layer's own share ("sim-only"), and the
                 firmware's heap, boot - sim-only + the profile's hal_heap_bytes, beside firmware_heap_bytes
  free heap      micropython.mem_info(1)'s block map after boot_heap.py's boot: the free bytes, those in
                 runs shorter than 1 KB, and the longest runs

The module rows and mobile.Mobile() add up to about the boot's figure (the order and the interpreter's
string pool move some hundred bytes between rows).
Usage: python tools/boot_heap_table.py [--firmware DIR]   (DIR: another firmware tree to measure, such as an
       earlier commit's from `git archive COMMIT firmware | tar -x -C /tmp/old`, /tmp/old/firmware)
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "host"))

from magfuse.fw import boardcfg, boardprofile  # noqa: E402
from magfuse.sim import boardsim  # noqa: E402
from magfuse.sim.boardsim import SimBoard  # noqa: E402

# The modules a booted mobile node holds, leaves first (mobile.py's imports and theirs; mlpq_fast comes in
# with the attempt to load model.mfq, which finds none).
MODULES = (
    "wire wirepos beacon hmac256 beaconauth health hmc5883l features sampling locate mlpq mlpq_fast positioning"
    " mobile"
).split()

SCRIPT = """
import gc
import sys
import micropython
import boardcfg

cfg = boardcfg.load("board.json")
del sys.modules["boardcfg"]
del boardcfg


def row(name, b):
    gc.collect()
    print("row", name, gc.mem_alloc() - b)


for name in sys.argv[1].split(","):
    gc.collect()
    b = gc.mem_alloc()
    __import__(name)
    row(name, b)
import mobile
import wire
from hal import sim as hal

gc.collect()
b = gc.mem_alloc()
board = hal.Board(cfg)
row("hal.sim.Board (simulated hardware layer, not on a board)", b)
gc.collect()
b = gc.mem_alloc()
w = wire.Writer(board.link)
row("wire.Writer (payload and COBS block buffers)", b)
gc.collect()
b = gc.mem_alloc()
d = wire.Deframer()
row("wire.Deframer", b)
w = d = None
gc.collect()
b = gc.mem_alloc()
node = mobile.Mobile(board, cfg)
row("mobile.Mobile() (state, buffers, driver, what its boot calls intern)", b)
gc.collect()
micropython.mem_info(1)
"""


def free_runs(out: str) -> list[int]:
    """The free runs (bytes) of mem_info(1)'s block map: 64 blocks of 16 bytes a line on a 32-bit port."""
    cells = []
    for line in out.splitlines():
        m = re.match(r"\s*\((\d+) lines all free\)", line)
        if m:
            cells.append("." * 64 * int(m.group(1)))
        elif re.match(r"[0-9a-f]{8}: ", line):
            cells.append(line[10:])
    return [len(r) * 16 for r in re.findall(r"\.+", "".join(cells))]


def _run(cmd, fw, addr, cwd, *args) -> str:
    env = dict(os.environ, MICROPYPATH=f"{fw / 'lib'}:{fw}", MAGFUSE_SIM=addr)
    p = subprocess.run(
        [*cmd, *args], capture_output=True, text=True, env=env, cwd=cwd, stdin=subprocess.DEVNULL, timeout=300
    )
    if p.returncode != 0:
        raise SystemExit(p.stdout + p.stderr)
    return p.stdout


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--firmware", type=Path, help="the firmware tree to measure (default: this one's)")
    args = ap.parse_args()
    cmd, arch, what = boardsim.interpreter("32")
    if args.firmware is not None:
        boardsim.FIRMWARE = args.firmware.resolve()  # what compiled_firmware compiles
    fw = boardsim.compiled_firmware(arch)
    sb = SimBoard("room", seed=1)
    srv, addr = sb.server.serve()
    boot_heap = str(ROOT / "tests" / "mpy" / "boot_heap.py")
    try:
        with tempfile.TemporaryDirectory() as tmp:
            (Path(tmp) / "board.json").write_text(boardcfg.dumps(boardcfg.validate(sb.board_config())))
            (Path(tmp) / "census.py").write_text(SCRIPT)
            census = _run(cmd, fw, addr, tmp, "census.py", ",".join(MODULES))
            booted = _run(cmd, fw, addr, tmp, boot_heap, "boot", "map")
            boot = int(_run(cmd, fw, addr, tmp, boot_heap, "boot").split()[-1])
            sim = int(_run(cmd, fw, addr, tmp, boot_heap, "sim-only").split()[-1])
    finally:
        srv.shutdown()
        srv.server_close()
    print(f"booted mobile node, {what}")
    rows = [line.split(" ", 1)[1].rsplit(" ", 1) for line in census.splitlines() if line.startswith("row ")]
    width = max(len(name) for name, _ in rows)
    print(f"{'module or object':<{width}}  bytes")
    for name, n in rows:
        print(f"{name:<{width}}  {int(n):5d}")
    total = sum(int(n) for name, n in rows if name in MODULES or name.startswith("mobile.Mobile"))
    print(f"{'modules and mobile.Mobile()':<{width}}  {total:5d}")
    prof = boardprofile.get()
    print(
        f"boot_heap.py: boot {boot}, sim-only {sim}; firmware {boot - sim} + hal_heap_bytes "
        f"{prof['hal_heap_bytes']} = {boot - sim + prof['hal_heap_bytes']} (firmware_heap_bytes "
        f"{prof['firmware_heap_bytes']}, the test's floor {prof['firmware_heap_bytes'] - 4096})"
    )
    runs = free_runs(booted)
    short = sum(r for r in runs if r < 1024)
    longest = sorted(runs, reverse=True)[:3]
    print(
        f"free heap after that boot {sum(runs)} bytes, {short} in runs shorter than 1 KB; longest {longest}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
