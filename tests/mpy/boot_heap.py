# The heap a booted mobile node holds without a model ("boot"), or what the simulated hardware layer's own
# modules and Board take ("sim-only"); run on the 32-bit unix port against a world server (MAGFUSE_SIM),
# from the compiled firmware tree, in a folder holding board.json.
import gc
import sys

import boardcfg

cfg = boardcfg.load("board.json")
if sys.argv[-1] == "sim-only":
    # The register model takes the chip's units from the firmware's HMC5883L driver, which the node holds
    # anyway: the driver counts as the firmware's, not as the simulated hardware layer's.
    import hmc5883l  # noqa: F401

    gc.collect()
    base = gc.mem_alloc()
    from hal import sim as hal

    board = hal.Board(cfg)
else:
    del sys.modules["boardcfg"]  # the firmware's own: counted from here
    del boardcfg
    gc.collect()
    base = gc.mem_alloc()
    import boardcfg

    cfg = boardcfg.load("board.json")
    del sys.modules["boardcfg"]  # as main.config() lets it go once board.json is read
    del boardcfg
    import mobile
    from hal import sim as hal

    board = hal.Board(cfg)
    node = mobile.Mobile(board, cfg)
gc.collect()
print("alloc", gc.mem_alloc() - base)
