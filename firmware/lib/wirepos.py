"""Wire protocol v2, positioning part (docs/protocol.md, "Positions"): the POSITION payload, its flags and the
commands that upload a model and start positioning. Same conventions as wire.py: plain dicts, struct,
range checks before packing, one file for board and host.

    payload = pack_position({"seq": 7, "t_ms": 1200, "x_m": 3.2, "y_m": 1.5, "cov": (0.4, 0.0, 0.3),
                             "flags": 0, "missing": 0})
    wire.frame_bytes(wire.POSITION, seq, payload)       # POSITION frames carry this payload
    unpack_command(CMD_MODEL_BEGIN, data)               # the node's side of a positioning COMMAND

This file is what the node needs; the host's half (the POSITION decoder, the commands' encoder) is
wireposhost.py, which the board does not hold.
"""

import struct

CMD_MODEL_BEGIN = 7  # size u32, crc32 u32 of the whole artifact
CMD_MODEL_CHUNK = 8  # offset u32, then the bytes (at most MAX_CHUNK)
CMD_MODEL_COMMIT = 9  # no arguments: check, store, switch
CMD_POSITION_MODE = 10  # rate in 0.1 Hz u16 (0 = off), flags u8 (MODE_TEXT, MODE_FINGERPRINTS, MODE_FILTER)
CMD_SET_ODOMETRY = 13  # dx_mm i16, dy_mm i16 (plan frame), dtheta_mrad i16, age_ms u16: a displacement
MODE_TEXT = 1  # $MFPOS lines on the robot UART
MODE_FINGERPRINTS = 2  # before each POSITION, the FINGERPRINT of the samples it was computed from
MODE_FILTER = 4  # each fix through the model's tracking filter (track.py): FLAG_FILTERED positions
ODOMETRY_MAX_AGE_MS = 2000  # an older SET_ODOMETRY is refused (stale), as SET_HEADING's heading
MAX_CHUNK = 512

TICKS_PERIOD = 1 << 30  # the board's time.ticks_ms() wraps here; POSITION t_ms is such a tick


def ticks_add(t, delta):
    """A board tick delta ms after t, across the wrap: as time.ticks_add on the board."""
    return (t + delta) % TICKS_PERIOD


def ticks_diff(a, b):
    """a - b for two board ticks (POSITION t_ms), across the wrap: as time.ticks_diff on the board."""
    half = TICKS_PERIOD >> 1
    return ((a - b + half) % TICKS_PERIOD) - half


# POSITION flags (the estimate sets them, locate.estimate; docs/protocol.md, "Positions").
FLAG_ANCHOR_MISSING = 1  # an anchor the model uses was not heard within the window's horizon
FLAG_NO_MAG = 2  # no valid magnetometer reading (no position is sent when the model needs one)
FLAG_HEADING_STALE = 4  # the heading is stale (world-frame models)
FLAG_WINDOW_FILLING = 8  # a window is not yet full
# ... and the tracking filter's (track.py): the fix went through it, it restarted from this fix, or this
# fix was an outlier and not applied (the position is the filter's prediction).
FLAG_FILTERED = 16
FLAG_REINIT = 32
FLAG_OUTLIER = 64

_POS = "<IIiifffBB"  # seq, t_ms, x_mm, y_mm, cov xx, xy, yy (m^2), flags, anchors missing
POSITION_SIZE = struct.calcsize(_POS)


def _u(v, hi, name):
    v = int(v)
    if v < 0 or v > hi:
        raise ValueError(name + " out of range")
    return v


def pack_position(p):
    x_mm, y_mm = int(round(p["x_m"] * 1000)), int(round(p["y_m"] * 1000))
    if abs(x_mm) > 2147483647 or abs(y_mm) > 2147483647:
        raise ValueError("position out of range")
    c = p["cov"]
    return struct.pack(
        _POS,
        _u(p["seq"], 4294967295, "seq"),
        _u(p["t_ms"], 4294967295, "t_ms"),
        x_mm,
        y_mm,
        c[0],
        c[1],
        c[2],
        _u(p["flags"], 255, "flags"),
        _u(p["missing"], 255, "missing"),
    )


def unpack_command(cmd, data):
    """The argument dict of a positioning COMMAND's data bytes; ValueError when malformed."""
    if cmd == CMD_MODEL_BEGIN and len(data) == 8:
        size, crc = struct.unpack("<II", data)
        return {"size": size, "crc": crc}
    if cmd == CMD_MODEL_CHUNK and 4 <= len(data) <= 4 + MAX_CHUNK:
        return {"offset": struct.unpack_from("<I", data, 0)[0], "data": bytes(data[4:])}
    if cmd == CMD_MODEL_COMMIT and len(data) == 0:
        return {}
    if cmd == CMD_POSITION_MODE and len(data) == 3:
        rate, flags = struct.unpack("<HB", data)
        if flags & ~(MODE_TEXT | MODE_FINGERPRINTS | MODE_FILTER):
            raise ValueError("POSITION_MODE flags " + str(flags) + " not understood")
        return {
            "rate_dhz": rate,
            "text": bool(flags & MODE_TEXT),
            "fingerprints": bool(flags & MODE_FINGERPRINTS),
            "filter": bool(flags & MODE_FILTER),
        }
    if cmd == CMD_SET_ODOMETRY and len(data) == 8:
        dx, dy, dth, age = struct.unpack("<hhhH", data)
        return {"dx_m": dx / 1000, "dy_m": dy / 1000, "dtheta_rad": dth / 1000, "age_ms": age}
    raise ValueError("malformed arguments for command " + str(cmd))
