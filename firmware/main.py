"""Board entry point: read the board's configuration (board.json) and run its role, whatever happens.

The hardware layer is chosen by the configuration's "hal": "esp32" on a real board (the only one deployed),
"sim" when the firmware runs under the MicroPython unix port against the world simulator.

An exception that escapes the role's main loop (or the hardware layer's start) is reported in a LOG error
frame and the role starts again a second later; the restarts are counted in STATUS. A board.json that
cannot be read leaves the board at the REPL, saying why, so that `magfuse board install` can fix it. The
role returns only for the REPL command: main.py then ends and the REPL has the line.
"""

import sys
import time

import wire

RETRY_MS = 1000


def report(text):
    """A LOG error frame on the serial line (the host's link), written without the hardware layer."""
    out = sys.stdout.buffer
    out.write(b"\x00" + wire.encode(wire.LOG, 0, {"level": wire.LOG_ERROR, "text": text}))
    if hasattr(out, "flush"):
        out.flush()


def config():
    """board.json as boardcfg reads it; boardcfg is let go after, its code would hold heap a model needs
    (a module that needs it later imports it again)."""
    import boardcfg

    try:
        return boardcfg.load("board.json")
    finally:
        del sys.modules["boardcfg"]


def start():
    try:
        cfg = config()
    except Exception as e:
        return report(
            "board.json refused (" + type(e).__name__ + ": " + str(e) + "): the board stays at the REPL"
        )
    if cfg["hal"] == "sim":
        from hal import sim as hal
    else:
        from hal import esp32 as hal
    if cfg["role"] == "anchor":
        import anchor as role
    else:
        import mobile as role
    board = None
    restarts = 0
    while True:
        try:
            if board is None:
                board = hal.Board(cfg)
            role.run(board, cfg, restarts)
            return  # the REPL command
        except Exception as e:
            restarts += 1
            try:
                report(cfg["role"] + " restarts (" + str(restarts) + "): " + type(e).__name__ + ": " + str(e))
            except Exception:
                pass
            if board is None:
                time.sleep_ms(RETRY_MS)
            else:
                board.sleep_ms(RETRY_MS)


start()
