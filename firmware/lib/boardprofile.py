"""Board profiles: the limits of a board that the simulator, export and the benches hold the firmware to.

    >>> import boardprofile                      # on the host: from magfuse.fw import boardprofile
    >>> p = boardprofile.get("esp32-generic")
    >>> p["heap_bytes"], p["uart_rx_bytes"], p["espnow_rx_beacons"]
    (112640, 256, 80)
    >>> p["model_budget_bytes"]               # heap_bytes - firmware_heap_bytes - reserve_bytes
    20480

One place for every figure, each with its source in docs/board-profiles.md. The firmware proper never
imports this module (a real board is its own profile); the simulated hardware layer, the world server,
`magfuse export` and the tools do.
"""

# ESP-NOW receive ring (ports/esp32/modespnow.c, recv_cb): each packet takes a 7-byte header (magic,
# length, time_ms, rssi) + the 6-byte sender MAC + the message; a packet that does not fit the free space
# is dropped (the newest goes, the buffered ones stay). Default size: two maximum-size packets.
ESPNOW_PACKET_OVERHEAD = 13
ESPNOW_MAX_DATA_LEN = 1470  # ESP-NOW v2 (IDF 5.4+, MicroPython v1.29's espnow.MAX_DATA_LEN)
BEACON_BYTES = 24  # firmware/lib/beacon.py SIGNED_SIZE (an unsigned beacon is 12)


def espnow_capacity(rxbuf_bytes, msg_bytes=BEACON_BYTES):
    """How many messages of msg_bytes the ring holds: recv_cb drops when overhead + len >= free space."""
    per = ESPNOW_PACKET_OVERHEAD + msg_bytes
    n = 0
    free = rxbuf_bytes
    while per < free:
        free -= per
        n += 1
    return n


_ESPNOW_RXBUF = 2 * (ESPNOW_PACKET_OVERHEAD + ESPNOW_MAX_DATA_LEN)  # 2966, modespnow.c default

PROFILES = {
    "esp32-generic": {
        "name": "esp32-generic",
        "board": "ESP32_GENERIC (no PSRAM), MicroPython v1.29",
        # The Python heap: about 110 KB usable once the split heap has grown (mpconfigport.h).
        "heap_bytes": 110 * 1024,
        # The filesystem partition of the 4 MiB layout (partitions-4MiB.csv: vfs 0x200000 bytes).
        "flash_fs_bytes": 0x200000,
        # UART0 (the REPL and host link): stdin ring of 260 bytes in mphalport.c (holds 259), taken as 256.
        "uart_rx_bytes": 256,
        "uart_baud": 115200,
        "espnow_rxbuf_bytes": _ESPNOW_RXBUF,
        "espnow_rx_beacons": espnow_capacity(_ESPNOW_RXBUF),
        "espnow_drop": "newest",
        # time.ticks_ms() wraps at 2**30 ms (12.4 days): MICROPY_PY_TIME_TICKS_PERIOD.
        "ticks_period_ms": 1 << 30,
        "small_int_bits": 31,
        "word_bytes": 4,
        # How many times slower the board runs MicroPython than the PC the simulator runs on (an estimate:
        # the 240 MHz LX6 against a ~4 GHz x86 core, docs/board-profiles.md). The simulated board's clock
        # charges the firmware's own work at this factor, so an inference takes board time.
        "cpu_slowdown": 20,
        # The filesystem's flash (docs/board-profiles.md): LittleFS v2 on the vfs partition, whose block
        # device (ports/esp32/esp32_partition.c) works in 4096-byte blocks, each erased before it is
        # programmed. Typical times of the module's 32 Mbit SPI NOR flash (a W25Q32JV taken for it): a 4 KB
        # sector erase, a 256-byte page program. The CPU runs no Python code meanwhile (the cache is off
        # while the flash is busy); the UART's interrupt handler still fills its receive buffer.
        "fs_block_bytes": 4096,
        "flash_page_bytes": 256,
        "flash_sector_erase_ms": 45,
        "flash_page_program_ms": 0.7,
        # What the ESP32 hardware layer holds on the Python heap (hal/esp32.py): the ESP-NOW receive ring
        # (modespnow.c allocates it with m_new: espnow_rxbuf_bytes), the 1470-byte recvinto buffer, and
        # the WLAN, ESPNow, I2C and UART objects (~300 bytes). From the source, not measured on a board.
        "hal_heap_bytes": _ESPNOW_RXBUF + ESPNOW_MAX_DATA_LEN + 384,
        # What the booted mobile firmware holds without a model (modules, buffers, state), hardware layer
        # included: measured on the 32-bit unix port from the compiled tree (tests/mpy/boot_heap.py: 63920
        # bytes without a hardware layer of its own; the host's halves of the wire codec, wirehost and
        # wireposhost, are not on the board, boardcfg is let go once board.json is read, and the code a node
        # runs once or rarely is loaded for it and let go: tools/boot_heap_table.py) plus hal_heap_bytes:
        # 68740, 2940 bytes under this figure, the room the firmware may grow into before the model budget
        # shrinks. tests/test_board_limits.py holds the measurement to at most this and at least 4 KB under.
        "firmware_heap_bytes": 70 * 1024,
        # Kept free beside firmware and model. Most of it is the booted firmware's own fragmentation: its
        # free heap is ~39 KB, but ~23 KB of that lies in runs shorter than 1 KB (mlpq reads a model in
        # arrays of at most 256 bytes, the largest first). On the 32-bit port (tests/mpy/node_heap.py:
        # upload, filter, fixes, a refused model, the filter again; the 68740-byte boot) a position model
        # of 450 hidden (board_fit 24848 bytes with its filter, 22832 held) goes through and one of 455
        # (24960) is not loaded again after the refused one (cells over 110 cells: 44 hidden, 23296, goes
        # through; 45, 23696, not): the budget is 2816-4368 bytes under what the node goes through with.
        # The rest: a load's transients (~2.6 KB), the link's frame and chunk buffers, inference, and the
        # code the node imports per call and lets go (nodecmd for STATUS and the rest: 4.4 KB, boardcfg with
        # SET_CONFIG; mlpqcheck at a model's load: 4.1 KB; modelxfer while a model's transfer lasts).
        # Re-measured with 256-byte arrays and that boot: with models sized to the budget
        # (tests/test_node_faults.py, tests/test_board_limits.py, slow ones included) all pass at 20 KB;
        # at 16 KB four fail: the soak's stored model is not used at boot and the largest cells
        # model is not loaded again after a refused one ("it does not fit this board's heap"), and the
        # demo's model upload resends 8 chunks. 20 KB, not 16: the margin is kept for what the unix port
        # does not show (the ESP32's heap is split in regions, so its free runs are shorter). The
        # tracking filter is not in it: it counts with its model (trackheap.py).
        "reserve_bytes": 20 * 1024,
    },
}

for _p in PROFILES.values():
    # The heap one model may hold: the node frees its old model before it loads a new one, so one at a time.
    _p["model_budget_bytes"] = _p["heap_bytes"] - _p["firmware_heap_bytes"] - _p["reserve_bytes"]

DEFAULT = "esp32-generic"


def get(name=DEFAULT):
    """The profile dict of a board name; ValueError naming the known ones."""
    p = PROFILES.get(name)
    if p is None:
        raise ValueError("unknown board profile '" + str(name) + "' (known: " + ", ".join(PROFILES) + ")")
    return p
