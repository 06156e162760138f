"""A simulated board's power and reset: runs the firmware again when it resets, and the REPL when it ends.

    python -m magfuse.sim.reboot FIRMWARE_COMMAND... -- REPL_COMMAND...

magfuse.sim.boardsim starts this on the board's pty: FIRMWARE_COMMAND is the unix port running main.py,
REPL_COMMAND the same port with no script (its interactive REPL, which mpremote's raw REPL needs). The
firmware's stdin and stdout are this process's, the pty, as a board's UART stays connected through its
resets. An exit status of RESET_EXIT (the simulated hardware layer resetting: the watchdog, a planned
reset, firmware/hal/sim.py) starts the firmware again, in a fresh interpreter with a fresh heap, as a
board boots; any other end (main.py returning for the REPL command, or a crash) hands the line to the
REPL, where a real board lands too.
"""

from __future__ import annotations

import os
import subprocess
import sys

RESET_EXIT = 75  # firmware/hal/sim.py RESET_EXIT


def main(argv: list[str]) -> int:
    if "--" not in argv:
        print("usage: python -m magfuse.sim.reboot FIRMWARE_COMMAND... -- REPL_COMMAND...", file=sys.stderr)
        return 2
    k = argv.index("--")
    firmware, repl = argv[:k], argv[k + 1 :]
    while subprocess.call(firmware) == RESET_EXIT:
        pass
    os.execvp(repl[0], repl)  # the REPL takes the line, in place of this process


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
