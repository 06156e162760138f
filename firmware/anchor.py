"""An anchor: broadcasts a small ESP-NOW beacon (anchor id, sequence) at beacon_hz on the shared channel."""

import beacon
import wire

FW_VERSION = "magfuse-fw 0.1.0"


def run(board, cfg):
    board.link.write(b"\x00")
    board.link.write(
        wire.encode(
            wire.HELLO,
            0,
            {"fw_version": FW_VERSION, "role": "anchor", "board_id": cfg["id"], "mac": board.mac},
        )
    )
    period = int(1000 / cfg["beacon_hz"])
    seq = 0
    due = board.ticks_ms()
    while True:
        board.send_beacon(beacon.pack(cfg["id"], seq))
        seq += 1
        due += period
        wait = board.ticks_diff(due, board.ticks_ms())
        if wait > 0:
            board.sleep_ms(wait)
