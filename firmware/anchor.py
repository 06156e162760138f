"""An anchor: broadcasts a small ESP-NOW beacon (anchor id, counter, tag) at beacon_hz on the shared channel.

Each beacon carries the counter (boot, seq) and, at a site with a key (board.json "site_key"), an HMAC tag
(beacon.py, docs/protocol.md "Beacons"). boot is one more than the last stored in BOOT_PATH, written to
flash before the first beacon of a start, so the counter grows across resets and a node refuses a
recorded beacon replayed later. Keep BOOT_PATH when reinstalling an anchor: one that starts again at boot
1 is taken for a replayer by the nodes until they restart themselves.
"""

import os

import beacon
import boardcfg
import health
import hmac256
import wire

BOOT_PATH = "boot.count"  # relative: "/" on the board, the unix port's cwd stands in for it


def next_boot(board):
    """This start's boot number, stored before it is used (write then rename: a cut never loses it)."""
    try:
        with open(BOOT_PATH) as f:
            last = int(f.read())
    except (OSError, ValueError):
        last = 0
    boot = min(last + 1, beacon.COUNTER_LIMIT - 1)  # 2**30 starts: a node then takes none as new
    tmp = BOOT_PATH + ".new"
    with open(tmp, "w") as f:
        board.flash_write(f, str(boot))
    try:
        os.rename(tmp, BOOT_PATH)
    except OSError:  # a filesystem that will not rename over an existing file
        os.remove(BOOT_PATH)
        os.rename(tmp, BOOT_PATH)
    return boot


def run(board, cfg, restarts=0):
    """The anchor's loop. A beacon the radio refuses (ESP_ERR_ESPNOW_NO_MEM: its queue is full) is lost,
    counted and reported in a LOG error (one a second at most); the loop goes on and feeds the watchdog."""
    board.link.write(b"\x00")
    board.link.write(
        wire.encode(
            wire.HELLO,
            0,
            {"fw_version": wire.FW_VERSION, "role": "anchor", "board_id": cfg["id"], "mac": board.mac},
        )
    )
    raw_key = boardcfg.site_key(cfg)
    key = hmac256.Key(raw_key) if raw_key else None
    if key is None:
        board.link.write(wire.encode(wire.LOG, 0, {"level": wire.LOG_WARNING, "text": beacon.UNSIGNED_SITE}))
    boot = next_boot(board)
    period = int(1000 / cfg["beacon_hz"])
    seq = 0
    due = board.ticks_ms()
    h = health.Health()
    h.counters["restarts"] = restarts
    while True:
        board.feed()
        try:
            board.send_beacon(beacon.pack(cfg["id"], boot, seq, key))
        except Exception as e:
            text = h.fault(e) + " (" + str(h.counters.get("exc_oserror", 0)) + " OSErrors so far)"
            if h.should_log(board.ticks_ms(), board.ticks_diff, type(e).__name__):
                board.link.write(wire.encode(wire.LOG, 0, {"level": wire.LOG_ERROR, "text": text}))
        seq += 1
        if seq == beacon.COUNTER_LIMIT:  # 248 days at 50 Hz: the counter goes on in a new boot
            boot = next_boot(board)
            seq = 0
        # ticks wrap at 2**30 ms on the board: a deadline is ticks_add()ed, never added to.
        due = board.ticks_add(due, period)
        wait = board.ticks_diff(due, board.ticks_ms())
        if wait > 0:
            board.sleep_ms(wait)
        elif wait < -period:
            due = board.ticks_ms()  # fell behind by more than a beacon: resume the rate, do not burst
