# The heap a booted mobile node holds without a model ("boot"), or what the simulated hardware layer's own
# modules and Board take ("sim-only"); run on the 32-bit unix port against a world server (MAGFUSE_SIM),
# from the compiled firmware tree, in a folder holding board.json. "boot map": micropython.mem_info(1)'s
# block map of that heap first (tools/boot_heap_table.py reads its free runs).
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
if sys.argv[-1] == "map":
    import micropython

    micropython.mem_info(1)
print("alloc", gc.mem_alloc() - base)
