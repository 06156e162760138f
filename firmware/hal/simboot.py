"""The simulated board's boot: runs main.py, and again after each reset, as a board's boot ROM does.

`micropython -i -m hal.simboot` with MAGFUSE_SIM_MAIN naming main.py (magfuse.sim.boardsim starts it so).
A reset of the simulated board (the watchdog, a planned reset: hal/sim.py raises SimReset) ends main.py
wherever it is; the firmware's modules are forgotten and main.py runs again in a fresh namespace, with the
board's files as they were and the hardware layer's clock running on. When main.py returns (the REPL
command), `-i` gives the line to the REPL, where mpremote finds it.
"""

import gc
import os
import sys

from hal import sim

_KEEP = ("hal", "hal.sim", "hal.simfaults", "hal.hmc5883l_model", "hal.simboot", "boardprofile", "__main__")


def boot(path):
    with open(path) as f:
        code = compile(f.read(), path, "exec")
    while True:
        try:
            exec(code, {"__name__": "__main__", "__file__": path})
            return
        except sim.SimReset:
            pass
        for name in list(sys.modules):
            if name not in _KEEP:
                del sys.modules[name]
        gc.collect()


if __name__ == "__main__":
    boot(os.getenv("MAGFUSE_SIM_MAIN") or "main.py")
