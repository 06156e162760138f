"""Wire protocol v2, streaming part (docs/protocol.md, "Streaming"): the STREAM payload, a batch of raw
samples taken while the robot drives, and the STREAM command that starts and stops it. Same conventions as
wire.py and wirepos.py: plain dicts and struct, range checks before packing, one file for board and host.

    b = Batch()                                   # the board's: one buffer, allocated once
    b.start(batch=0, t0=ticks, missed=0, gain=1)
    b.add_rssi(tick, anchor_id, dbm); b.add_mag(tick, (x, y, z))
    wire.Writer(uart).send(wire.STREAM, b.payload())
    unpack_stream(payload)   # the host's: {"batch", "t0_ms", "missed", "gain", "rssi": [...], "mag": [...]}
    data = pack_command({"period_ms": 200}); wire.encode(wire.COMMAND, seq, {"cmd": CMD_STREAM, "data": data})

A STREAM payload is batch u32 | t0_ms u32 (a board tick, below 2^30) | missed u32 | gain u8 | n_rssi u8 |
n_mag u8, then n_rssi x (dt_ms i16, anchor id u8, rssi i8) and n_mag x (dt_ms i16, x i16, y i16, z i16):
each sample's tick is t0_ms + dt_ms across the wrap (ticks_add).
"""

import struct

try:  # the host imports this file as magfuse.fw.wirestream, the board as the top-level wirestream
    from .wire import _int
except ImportError:
    from wire import _int

CMD_STREAM = 14  # period_ms u16: 0 stops the stream, else PERIOD_MIN_MS..PERIOD_MAX_MS between batches
PERIOD_MIN_MS = 50
PERIOD_MAX_MS = 2000
MAX_RSSI = 120  # beacons per batch: 50 Hz x 8 anchors for 300 ms
MAX_MAG = 40  # magnetometer readings per batch: 75 Hz for 530 ms
HEAD = "<IIIBBB"
HEAD_SIZE = struct.calcsize(HEAD)  # 15
RSSI_SIZE = 4
MAG_SIZE = 8
MAX_SIZE = HEAD_SIZE + MAX_RSSI * RSSI_SIZE + MAX_MAG * MAG_SIZE  # 815 bytes
TICKS_PERIOD = 1 << 30  # the board's time.ticks_ms() wraps here (as wirepos.TICKS_PERIOD)
DT_LIMIT = 32767  # a sample's tick is within this many ms of its batch's t0


class Batch:
    """The samples of one STREAM frame, packed as they come into one buffer allocated once."""

    def __init__(self):
        self.buf = bytearray(MAX_SIZE)
        self.mag = bytearray(MAX_MAG * MAG_SIZE)  # readings wait here: their block follows the RSSI block
        self.n_rssi = 0
        self.n_mag = 0
        self.t0 = 0

    def start(self, batch, t0, missed, gain):
        struct.pack_into(HEAD, self.buf, 0, batch, t0, missed, gain, 0, 0)
        self.t0 = t0
        self.n_rssi = 0
        self.n_mag = 0

    def full(self):
        return self.n_rssi >= MAX_RSSI or self.n_mag >= MAX_MAG

    def empty(self):
        return self.n_rssi == 0 and self.n_mag == 0

    def add_rssi(self, dt, anchor_id, dbm):
        """One beacon, dt ms after t0 (the caller's ticks_diff); False when the batch has no room."""
        if self.n_rssi >= MAX_RSSI:
            return False
        struct.pack_into("<hBb", self.buf, HEAD_SIZE + self.n_rssi * RSSI_SIZE, dt, anchor_id, dbm)
        self.n_rssi += 1
        return True

    def add_mag(self, dt, raw):
        """One magnetometer reading (x, y, z counts), dt ms after t0; False when the batch has no room."""
        if self.n_mag >= MAX_MAG:
            return False
        struct.pack_into("<hhhh", self.mag, self.n_mag * MAG_SIZE, dt, raw[0], raw[1], raw[2])
        self.n_mag += 1
        return True

    def payload(self, missed):
        """The payload bytes (a memoryview of the buffer), with the batch's final missed count."""
        buf = self.buf
        struct.pack_into("<I", buf, 8, missed)
        buf[13] = self.n_rssi
        buf[14] = self.n_mag
        o = HEAD_SIZE + self.n_rssi * RSSI_SIZE
        k = self.n_mag * MAG_SIZE
        buf[o : o + k] = memoryview(self.mag)[:k]
        return memoryview(buf)[: o + k]


def pack_stream(msg):
    """The STREAM payload of a dict as unpack_stream returns it (host side: tests, vectors)."""
    rssi, mag = msg["rssi"], msg["mag"]
    if len(rssi) > MAX_RSSI or len(mag) > MAX_MAG:
        raise ValueError(
            "a STREAM batch holds at most " + str(MAX_RSSI) + " beacons and " + str(MAX_MAG) + " readings"
        )
    out = struct.pack(
        HEAD,
        _int(msg["batch"], 0, 4294967295, "batch"),
        _int(msg["t0_ms"], 0, TICKS_PERIOD - 1, "t0_ms"),
        _int(msg["missed"], 0, 4294967295, "missed"),
        _int(msg["gain"], 0, 7, "gain"),
        len(rssi),
        len(mag),
    )
    parts = [out]
    for dt, aid, dbm in rssi:
        parts.append(
            struct.pack(
                "<hBb",
                _int(dt, -DT_LIMIT, DT_LIMIT, "dt_ms"),
                _int(aid, 0, 255, "anchor id"),
                _int(dbm, -128, 127, "rssi"),
            )
        )
    for dt, x, y, z in mag:
        c = [_int(v, -32768, 32767, "magnetometer count") for v in (x, y, z)]
        parts.append(struct.pack("<hhhh", _int(dt, -DT_LIMIT, DT_LIMIT, "dt_ms"), c[0], c[1], c[2]))
    return b"".join(parts)


def unpack_stream(payload):
    """The STREAM dict of a payload; ValueError when it is not one. rssi rows are (dt_ms, anchor id, dBm),
    mag rows (dt_ms, x, y, z) counts."""
    n = len(payload)
    if n < HEAD_SIZE:
        raise ValueError("STREAM payload of " + str(n) + " bytes is shorter than its header")
    batch, t0, missed, gain, nr, nm = struct.unpack_from(HEAD, payload, 0)
    if n != HEAD_SIZE + nr * RSSI_SIZE + nm * MAG_SIZE:
        raise ValueError(
            "STREAM payload of " + str(n) + " bytes for " + str(nr) + " beacons and " + str(nm) + " readings"
        )
    if nr > MAX_RSSI or nm > MAX_MAG or gain > 7 or t0 >= TICKS_PERIOD:
        raise ValueError("STREAM header out of range")
    rssi = []
    o = HEAD_SIZE
    for _ in range(nr):
        rssi.append(struct.unpack_from("<hBb", payload, o))
        o += RSSI_SIZE
    mag = []
    for _ in range(nm):
        mag.append(struct.unpack_from("<hhhh", payload, o))
        o += MAG_SIZE
    return {"batch": batch, "t0_ms": t0, "missed": missed, "gain": gain, "rssi": rssi, "mag": mag}


def pack_command(args):
    """STREAM's argument bytes (sent as wire's {"cmd": CMD_STREAM, "data": bytes})."""
    return struct.pack("<H", _int(args["period_ms"], 0, 65535, "period_ms"))


def unpack_command(data):
    """{"period_ms"} of STREAM's argument bytes; ValueError when malformed or out of range."""
    if len(data) != 2:
        raise ValueError("STREAM takes period_ms u16, got " + str(len(data)) + " bytes")
    p = struct.unpack("<H", data)[0]
    if p and (p < PERIOD_MIN_MS or p > PERIOD_MAX_MS):
        raise ValueError(
            "STREAM period_ms must be 0 (stop) or "
            + str(PERIOD_MIN_MS)
            + ".."
            + str(PERIOD_MAX_MS)
            + ", got "
            + str(p)
        )
    return {"period_ms": p}
