"""The host's half of the wire codec (docs/protocol.md): the decoders of what a node sends, the encoder of
the COMMAND the host sends, the names of message types and error codes, and COBS alone. wire.py holds the rest, all a node needs; importing this module adds these to
wire.pack() and wire.unpack(), and wirestatus's STATUS and MAGRAW encoders to wire.pack(), so wire.encode,
wire.decode and wire.Deframer speak every message type.

    from magfuse.fw import wire           # on the host: magfuse.fw imports wirehost, nothing else to do
    import wire, wirehost                 # under MicroPython (the parity checks of tests/mpy)

`magfuse board install` leaves this file off the board (magfuse.board.HOST_ONLY): its code would hold heap
a node needs for its model, for messages a node never decodes. Same conventions as wire.py, and the same
two interpreters run it (tests/vectors/wire.json).
"""

import struct

try:  # the host imports this file as magfuse.fw.wirehost, MicroPython as the top-level wirehost
    from . import wire, wirestatus
except ImportError:
    import wire
    import wirestatus

_FLT_MAX = 3.4028234663852886e38


TYPE_NAMES = {
    wire.HELLO: "HELLO",
    wire.FINGERPRINT: "FINGERPRINT",
    wire.COMMAND: "COMMAND",
    wire.ACK: "ACK",
    wire.ERROR: "ERROR",
    wire.LOG: "LOG",
    wire.POSITION: "POSITION",
    wire.MAGRAW: "MAGRAW",
    wire.STATUS: "STATUS",
    wire.STREAM: "STREAM",
    wire.SCAN: "SCAN",
}
ERROR_NAMES = (
    "OK",
    "BAD_FRAME",
    "UNKNOWN_COMMAND",
    "BAD_ARGUMENT",
    "BUSY",
    "SENSOR_FAILURE",
    "MODEL_MISMATCH",
    "NOT_SUPPORTED",
    "INTERNAL",
)


def type_name(mtype):
    """'FINGERPRINT' for 2; 'type 99' for a number this version does not know."""
    return TYPE_NAMES.get(mtype) or "type " + str(mtype)


def error_name(code):
    """'BUSY' for 4; 'code 99' for a number this version does not know."""
    return ERROR_NAMES[code] if 0 <= code < len(ERROR_NAMES) else "code " + str(code)


def cobs_encode(data, delimit=False):
    """Consistent Overhead Byte Stuffing (Cheshire & Baker 1999): the result contains no 0x00.

    With delimit=True the frame delimiter 0x00 is appended. A block that reaches 254 data bytes at the very
    end of `data` is not followed by an empty 0x01 block, as in the Wikipedia examples (the paper's
    StuffData() emits one; cobs_decode accepts both).
    """
    n = len(data)
    out = bytearray(n + n // 254 + 2)
    o = wire._cobs((data,), n, out, None)
    return bytes(memoryview(out)[: o if delimit else o - 1])


def cobs_decode(enc):
    """Inverse of cobs_encode (enc without delimiter); FrameError(REJECT_COBS) on a malformed block structure.

    Also accepts the variant some libraries emit, an empty 0x01 block after a final 0xFF block.
    """
    out, n = wire._cobs_decode(enc)
    return bytes(memoryview(out)[:n])


def _f32(v, name):
    # A number for a float32 field. inf and NaN pass (the receiver judges values); a finite value beyond
    # the float32 range is refused, because CPython's struct raises there and MicroPython's gives inf.
    if type(v) is not float and type(v) is not int:
        raise ValueError(name + " must be numbers, got " + repr(v))
    if v == v and (v > _FLT_MAX or v < -_FLT_MAX) and v != float("inf") and v != float("-inf"):
        raise ValueError(name + " value " + repr(v) + " does not fit a float32")
    return v


def unpack_hello(p):
    if len(p) < 9:
        raise wire._bad("HELLO too short")
    role = p[0]
    if role != wire.ROLE_ANCHOR and role != wire.ROLE_MOBILE:
        raise wire._bad("HELLO role " + str(role) + " unknown")
    wire._need(p, 9 + p[8], "HELLO")
    return {
        "fw_version": wire._text_in(p[9:], wire.MAX_FW_VERSION, "fw_version"),
        "role": wire.ROLES[role - 1],
        "board_id": p[1],
        "mac": bytes(p[2:8]),
    }


def unpack_fingerprint(p):
    n_bytes = len(p)
    if n_bytes < 10:
        raise wire._bad("FINGERPRINT too short")
    point_seq, t_ms, n_anchors = struct.unpack_from("<IIB", p, 0)
    if n_anchors > wire.MAX_ANCHORS:
        raise wire._bad("FINGERPRINT lists " + str(n_anchors) + " anchors")
    o = 9
    anchors = []
    seen = []
    for _ in range(n_anchors):
        if o + 6 > n_bytes:
            raise wire._bad("FINGERPRINT anchor truncated")
        aid, n, mean, spread = struct.unpack_from("<BBhH", p, o)
        o += 6
        if n > wire.MAX_SAMPLES or o + n > n_bytes:
            raise wire._bad("FINGERPRINT anchor samples truncated")
        if aid in seen:
            raise wire._bad("FINGERPRINT anchor " + str(aid) + " listed twice")
        seen.append(aid)
        if n == 0:
            if mean != wire.MISSING_DDBM or spread:
                raise wire._bad("FINGERPRINT missing anchor carries a value")
            mean = None
        elif mean == wire.MISSING_DDBM:
            raise wire._bad("FINGERPRINT anchor heard but mean missing")
        samples = list(struct.unpack_from("<" + str(n) + "b", p, o)) if n else []
        o += n
        anchors.append({"id": aid, "n": n, "samples": samples, "mean_ddbm": mean, "spread_ddb": spread})
    if o >= n_bytes:
        raise wire._bad("FINGERPRINT mag flags missing")
    flags = p[o]
    o += 1
    if flags & 0xF0 or (flags and not flags & wire.MAG_PRESENT):
        raise wire._bad("FINGERPRINT mag flags " + hex(flags))
    mag = None
    if flags:
        if o + 27 > n_bytes:
            raise wire._bad("FINGERPRINT mag truncated")
        n, gain, n_raw, mx, my, mz, sx, sy, sz = struct.unpack_from("<BBBiiiIII", p, o)
        o += 27
        if gain > 7 or n_raw > wire.MAX_SAMPLES or n > n_raw:
            raise wire._bad("FINGERPRINT mag header out of range")
        wire._need(p, o + 6 * n_raw, "FINGERPRINT")
        if n == 0:
            if mx != wire.MISSING_NT or my != wire.MISSING_NT or mz != wire.MISSING_NT or sx or sy or sz:
                raise wire._bad("FINGERPRINT mag without valid samples carries a value")
            mean = None
        elif mx == wire.MISSING_NT or my == wire.MISSING_NT or mz == wire.MISSING_NT:
            raise wire._bad("FINGERPRINT mag mean missing")
        else:
            mean = (mx, my, mz)
        raw = []
        for _ in range(n_raw):
            raw.append(struct.unpack_from("<hhh", p, o))
            o += 6
        mag = {
            "n": n,
            "gain": gain,
            "raw": raw,
            "mean_nt": mean,
            "spread_nt": (sx, sy, sz),
            "overflow": bool(flags & wire.MAG_OVERFLOW),
            "calibrated": bool(flags & wire.MAG_CALIBRATED),
            "world_frame": bool(flags & wire.MAG_WORLD_FRAME),
        }
    else:
        wire._need(p, o, "FINGERPRINT")
    return {"point_seq": point_seq, "t_ms": t_ms, "anchors": anchors, "mag": mag}


def pack_command(msg):
    """{"cmd": CMD_*, ...arguments} -> payload; unknown numbers carry {"data": bytes}."""
    cmd = wire._int(msg["cmd"], 0, 255, "cmd")
    head = bytes((cmd,))
    if cmd == wire.CMD_SAMPLE:
        return head + struct.pack(
            "<BHI",
            wire._int(msg["n_samples"], 1, wire.MAX_SAMPLES, "n_samples"),
            wire._int(msg["timeout_ms"], 0, 65535, "timeout_ms"),
            wire._int(msg["point_seq"], 0, 4294967295, "point_seq"),
        )
    if cmd == wire.CMD_SET_CONFIG:
        return head + wire._text_out(msg["json"], wire.MAX_TEXT, "SET_CONFIG json", False)
    if cmd == wire.CMD_MAG_STREAM:
        return head + struct.pack(
            "<HH", wire._int(msg["n"], 0, 65535, "n"), wire._int(msg["interval_ms"], 0, 65535, "interval_ms")
        )
    if cmd == wire.CMD_HELLO_REQUEST or cmd == wire.CMD_STATUS or cmd == wire.CMD_REPL:
        return head
    if cmd == wire.CMD_SET_HEADING:
        return head + struct.pack(
            "<HH",
            wire._int(msg["heading_cdeg"], 0, 65535, "heading_cdeg"),
            wire._int(msg["age_ms"], 0, 65535, "age_ms"),
        )
    if cmd == wire.CMD_SET_CALIBRATION:
        m = msg["m"]
        b = msg["b_ut"]
        if m is None and b is None:
            return head  # no arguments: forget the calibration
        if m is None or b is None or len(m) != 9 or len(b) != 3:
            raise ValueError("SET_CALIBRATION needs 9 numbers m and 3 numbers b_ut, or both None")
        vals = [_f32(v, "m") for v in m] + [_f32(v, "b_ut") for v in b]
        return head + struct.pack("<12f", *vals)
    data = bytes(msg["data"])
    if len(data) > wire.MAX_PAYLOAD - 1:
        raise ValueError("command data too long")
    return head + data


def unpack_ack(p):
    wire._need(p, 3, "ACK")
    ref_seq, code = struct.unpack_from("<HB", p, 0)
    return {"ref_seq": ref_seq, "code": code}


def unpack_error(p):
    if len(p) < 3:
        raise wire._bad("ERROR too short")
    ref_seq, code = struct.unpack_from("<HB", p, 0)
    return {"ref_seq": ref_seq, "code": code, "text": wire._text_in(p[3:], wire.MAX_TEXT, "ERROR text")}


def unpack_log(p):
    if len(p) == 0 or p[0] > wire.LOG_ERROR:
        raise wire._bad("LOG level missing or above 3")
    return {"level": p[0], "text": wire._text_in(p[1:], wire.MAX_TEXT, "LOG text")}


def unpack_magraw(p):
    wire._need(p, 10, "MAGRAW")
    index, gain, x, y, z, flags = struct.unpack_from("<HBhhhB", p, 0)
    if gain > 7 or flags > 1:
        raise wire._bad("MAGRAW gain or flags out of range")
    return {"index": index, "gain": gain, "raw": (x, y, z), "overflow": flags == 1}


def unpack_status(p):
    if len(p) < 1 or p[0] > wire.MAX_COUNTERS:
        raise wire._bad("STATUS counter count missing or above " + str(wire.MAX_COUNTERS))
    counters = {}
    o = 1
    last = b""
    for _ in range(p[0]):
        if o >= len(p) or o + 1 + p[o] + 4 > len(p):
            raise wire._bad("STATUS truncated")
        k = bytes(p[o + 1 : o + 1 + p[o]])
        if not wirestatus.counter_name_ok(k) or k <= last:
            raise wire._bad("STATUS counter names must be a-z 0-9 _ in increasing order")
        last = k
        o += 1 + len(k)
        counters[k.decode("utf-8")] = struct.unpack_from("<I", p, o)[0]
        o += 4
    return {"counters": counters, "note": wire._text_in(p[o:], wire.MAX_TEXT, "STATUS note")}


wire._PACK[wire.COMMAND] = pack_command
wire._PACK[wire.MAGRAW] = wirestatus.pack_magraw
wire._PACK[wire.STATUS] = wirestatus.pack_status
wire._UNPACK[wire.HELLO] = unpack_hello
wire._UNPACK[wire.FINGERPRINT] = unpack_fingerprint
wire._UNPACK[wire.ACK] = unpack_ack
wire._UNPACK[wire.ERROR] = unpack_error
wire._UNPACK[wire.LOG] = unpack_log
wire._UNPACK[wire.MAGRAW] = unpack_magraw
wire._UNPACK[wire.STATUS] = unpack_status
