"""Board entry point: read the board's configuration (board.json) and run its role.

The hardware layer is chosen by the configuration's "hal": "esp32" on a real board (the only one deployed),
"sim" when the firmware runs under the MicroPython unix port against the world simulator.
"""

import boardcfg

cfg = boardcfg.load("board.json")
if cfg["hal"] == "sim":
    from hal import sim as hal
else:
    from hal import esp32 as hal

board = hal.Board(cfg)
if cfg["role"] == "anchor":
    import anchor

    anchor.run(board, cfg)
else:
    import mobile

    mobile.run(board, cfg)
