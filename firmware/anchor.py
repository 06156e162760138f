"""An anchor: broadcasts a small ESP-NOW beacon (anchor id, sequence) at beacon_hz on the shared channel."""

import beacon
import wire


def run(board, cfg):
    board.link.write(b"\x00")
    board.link.write(
        wire.encode(
            wire.HELLO,
            0,
            {"fw_version": wire.FW_VERSION, "role": "anchor", "board_id": cfg["id"], "mac": board.mac},
        )
    )
    period = int(1000 / cfg["beacon_hz"])
    seq = 0
    due = board.ticks_ms()
    while True:
        board.send_beacon(beacon.pack(cfg["id"], seq))
        seq = (seq + 1) & 0xFFFFFFFF
        # ticks wrap at 2**30 ms on the board: a deadline is ticks_add()ed, never added to.
        due = board.ticks_add(due, period)
        wait = board.ticks_diff(due, board.ticks_ms())
        if wait > 0:
            board.sleep_ms(wait)
        elif wait < -period:
            due = board.ticks_ms()  # fell behind by more than a beacon: resume the rate, do not burst
