"""The magfuse wire protocol, version 2 (docs/protocol.md): framing, messages, and a stream deframer.

    import wire
    frame = wire.encode(wire.ACK, 7, {"ref_seq": 3, "code": wire.OK})   # bytes, ends with the 0x00 delimiter
    d = wire.Deframer()
    d.feed(b"boot noise\x00" + frame)   # [(4, 7, {'ref_seq': 3, 'code': 0})]; d.frames_bad == 1
    out = wire.Writer(uart)              # the board sends through a Writer: buffers allocated once
    out.send(wire.LOG, {"level": wire.LOG_INFO, "text": "ready"})

One codec for both ends: MicroPython runs it on the ESP32 (top-level `wire`), CPython on the host
(`magfuse.fw.wire`). This file is what the node needs: the encoders of what it sends, COMMAND's decoder,
framing, Writer and Deframer; the encoders of STATUS and MAGRAW, which a node sends only for a rare
command, are wirestatus.py's (the node packs those payloads with it and sends them as bytes; wirehost adds
them to pack() on the host). The host's half, the decoders of what the node sends, COMMAND's encoder,
the names of types and codes and COBS alone, is wirehost.py: importing it adds them to pack() and unpack() here (the host's magfuse.fw imports it, so
the example above holds there; a board without it decodes every type but COMMAND as its payload bytes),
and `magfuse board install` leaves it off the board. Hence plain dicts, struct for signed fields (MicroPython's int.from_bytes ignores
`signed`), explicit range checks before every struct.pack (MicroPython truncates out-of-range values
silently, CPython raises), and our own strict UTF-8 check (MicroPython's decoder accepts overlong forms and
surrogates that CPython rejects).

A frame on the wire is COBS(header + payload + crc32) followed by one 0x00. The header is version u8, type u8,
seq u16 LE; the CRC-32 (IEEE, binascii.crc32) covers header + payload and is sent little-endian.
"""

import struct
from binascii import crc32

try:
    from micropython import const  # pyright: ignore[reportAssignmentType]
except ImportError:

    def const(x):
        return x


VERSION = const(2)

# Message types (header byte 1).
HELLO = const(1)
FINGERPRINT = const(2)
COMMAND = const(3)
ACK = const(4)
ERROR = const(5)
LOG = const(6)
POSITION = const(7)  # reserved for on-device inference: payload defined in a later version, passed as bytes
MAGRAW = const(8)
STATUS = const(9)  # the node's counters, after the ACK of CMD_STATUS
STREAM = const(10)  # a batch of raw samples while streaming: bytes passed through (wirestream.py)
SCAN = const(11)  # the access points one Wi-Fi scan heard: bytes passed through (wirescan.py)

# COMMAND numbers (payload byte 0).
CMD_SAMPLE = const(1)
CMD_SET_CONFIG = const(2)
CMD_MAG_STREAM = const(3)
CMD_HELLO_REQUEST = const(4)
CMD_SET_HEADING = const(5)  # heading_cdeg u16, age_ms u16
CMD_SET_CALIBRATION = const(6)  # M = A^-1 (9 x f32, row-major) and b (3 x f32, uT), or nothing to clear
# 7..10 are the positioning commands of wirepos.py.
CMD_STATUS = const(11)  # no arguments: ACK, then a STATUS frame
CMD_REPL = const(12)  # no arguments: ACK, then the node leaves its main loop for the MicroPython REPL
# 13 is wirepos's SET_ODOMETRY, 14 wirestream's STREAM, 15 wirescan's SCAN.

# ACK / ERROR codes.
OK = const(0)
BAD_FRAME = const(1)
UNKNOWN_COMMAND = const(2)
BAD_ARGUMENT = const(3)
BUSY = const(4)
SENSOR_FAILURE = const(5)
MODEL_MISMATCH = const(6)
NOT_SUPPORTED = const(7)
INTERNAL = const(8)  # the node hit an unexpected exception (the text names it) and kept running

# LOG levels.
LOG_DEBUG = const(0)
LOG_INFO = const(1)
LOG_WARNING = const(2)
LOG_ERROR = const(3)

# The firmware's version, which every board (anchor.py, mobile.py) reports in HELLO's fw_version.
FW_VERSION = "magfuse-fw 0.1.0"

# HELLO role byte.
ROLE_ANCHOR = const(1)
ROLE_MOBILE = const(2)

# Limits. A frame's payload never exceeds MAX_PAYLOAD, so a receiver needs at most MAX_ENCODED bytes of buffer.
HEADER_LEN = const(4)
CRC_LEN = const(4)
MAX_PAYLOAD = const(2048)
MAX_FRAME = const(2056)  # HEADER_LEN + MAX_PAYLOAD + CRC_LEN
MAX_ENCODED = const(2065)  # MAX_FRAME + MAX_FRAME // 254 + 1: COBS adds one byte per 254 at worst
MAX_ANCHORS = const(16)
MAX_SAMPLES = const(64)  # per anchor, and raw magnetometer samples per point
MAX_TEXT = const(255)  # bytes of UTF-8 in LOG, ERROR and SET_CONFIG
MAX_FW_VERSION = const(32)  # bytes of UTF-8 in HELLO
MAX_COUNTERS = const(48)  # STATUS entries
MAX_COUNTER_NAME = const(24)  # bytes of a STATUS counter name: a..z, 0..9, _
CALIBRATION_LEN = const(48)  # SET_CALIBRATION arguments: 12 float32
HEADING_NONE = const(0xFFFF)  # SET_HEADING heading_cdeg: "no heading", the node forgets the one it has

# In-band "no value": a missing anchor's mean, and the magnetometer mean when no sample was valid.
MISSING_DDBM = const(-32768)
MISSING_NT = -2147483648  # not a const(): it does not fit a small int on the ESP32

# FINGERPRINT magnetometer flag bits.
MAG_PRESENT = const(1)
MAG_OVERFLOW = const(2)
MAG_CALIBRATED = const(4)
MAG_WORLD_FRAME = const(8)

# Why a frame was rejected: indexes into Deframer.rejects and REJECT_NAMES, FrameError.args[0].
REJECT_COBS = const(0)
REJECT_LENGTH = const(1)
REJECT_CRC = const(2)
REJECT_VERSION = const(3)
REJECT_TYPE = const(4)
REJECT_PAYLOAD = const(5)
REJECT_OVERLONG = const(6)
REJECT_NAMES = ("cobs", "length", "crc", "version", "type", "payload", "overlong")

ROLES = ("anchor", "mobile")  # ROLES[ROLE_ANCHOR - 1] == "anchor"


class FrameError(ValueError):
    """A frame that must be rejected. args = (reason, text), plus the peer's version for REJECT_VERSION."""


def mismatch_text(peer_version):
    """The one sentence the host prints when it refuses a board that speaks another protocol version."""
    return (
        "protocol version mismatch: board speaks "
        + str(peer_version)
        + ", host "
        + str(VERSION)
        + " (flash firmware built for protocol "
        + str(VERSION)
        + ", or use the matching host tools)"
    )


# ---------------------------------------------------------------------------------------------- COBS


def _cobs(parts, total, out, stream):
    # COBS-encode the concatenation of `parts` (`total` bytes) and append the 0x00 delimiter.
    # stream None: into `out` (at least total + total // 254 + 2 bytes); returns the length written.
    # Otherwise `out` is a scratch of 256 bytes and each block goes to stream.write() as it closes, so a
    # frame is never held whole; returns the number of bytes written.
    code_at = 0
    o = 1
    code = 1
    seen = 0
    sent = 0
    for part in parts:
        for b in part:
            seen += 1
            if b:
                out[o] = b
                o += 1
                code += 1
                # A block of 254 data bytes closes, unless it ends the data (no empty 0x01 block after it).
                if code != 0xFF or seen == total:
                    continue
            out[code_at] = code
            if stream is None:
                code_at = o
                o += 1
            else:
                stream.write(memoryview(out)[:o])
                sent += o
                o = 1
            code = 1
    out[code_at] = code
    out[o] = 0
    o += 1
    if stream is None:
        return o
    stream.write(memoryview(out)[:o])
    return sent + o


def _cobs_decode(enc):
    # -> (buffer, length): the decoded bytes are buffer[:length], without a copy.
    if type(enc) is not bytes:
        enc = bytes(enc)
    n = len(enc)
    if n == 0:
        raise FrameError(REJECT_COBS, "empty frame")
    if enc.find(b"\x00") >= 0:
        raise FrameError(REJECT_COBS, "0x00 inside a frame")
    out = bytearray(n)
    src = memoryview(enc)
    o = 0
    i = 0
    while i < n:
        code = enc[i]
        end = i + code
        if end > n:
            raise FrameError(REJECT_COBS, "COBS block overruns the frame")
        k = code - 1
        if k:
            out[o : o + k] = src[i + 1 : end]
            o += k
        i = end
        if code != 0xFF and i < n:
            out[o] = 0
            o += 1
    return out, o


# ------------------------------------------------------------------------------------------- helpers


def _int(v, lo, hi, name):
    # type() and not isinstance(): a bool is no count, and MicroPython's bool is not an int subclass anyway.
    if type(v) is not int or v < lo or v > hi:
        raise ValueError(name + " must be an int in " + str(lo) + ".." + str(hi) + ", got " + repr(v))
    return v


def _bad(text):
    return FrameError(REJECT_PAYLOAD, text)


def _need(payload, length, what):
    if len(payload) != length:
        raise _bad(what + ": " + str(len(payload)) + " bytes, expected " + str(length))


def utf8_valid(b):
    """True iff b is well-formed UTF-8 (Unicode 15, Table 3-7): what CPython's strict decoder accepts."""
    n = len(b)
    i = 0
    while i < n:
        c = b[i]
        if c < 0x80:
            i += 1
            continue
        lo = 0x80
        hi = 0xBF
        if 0xC2 <= c <= 0xDF:
            k = 1
        elif c == 0xE0:
            k = 2
            lo = 0xA0
        elif c == 0xED:
            k = 2
            hi = 0x9F
        elif 0xE1 <= c <= 0xEF:
            k = 2
        elif c == 0xF0:
            k = 3
            lo = 0x90
        elif c == 0xF4:
            k = 3
            hi = 0x8F
        elif 0xF1 <= c <= 0xF3:
            k = 3
        else:
            return False
        if i + k >= n:
            return False
        d = b[i + 1]
        if d < lo or d > hi:
            return False
        j = i + 2
        while j <= i + k:
            if b[j] & 0xC0 != 0x80:
                return False
            j += 1
        i += k + 1
    return True


def _text_in(b, limit, what):
    if len(b) > limit:
        raise _bad(what + " longer than " + str(limit) + " bytes")
    if not utf8_valid(b):
        raise _bad(what + " is not valid UTF-8")
    return bytes(b).decode("utf-8")


def _text_out(s, limit, what, clip):
    b = s.encode("utf-8")
    if len(b) > limit:
        if not clip:
            raise ValueError(what + " longer than " + str(limit) + " bytes")
        # Cut on a character boundary: back up over UTF-8 continuation bytes.
        k = limit
        while k > 0 and b[k] & 0xC0 == 0x80:
            k -= 1
        b = b[:k]
    return b


# ---------------------------------------------------------------------------------------------- HELLO


def pack_hello(msg):
    """{"fw_version": str, "role": "anchor"|"mobile", "board_id": u8, "mac": 6 bytes} -> payload."""
    role = msg["role"]
    if role not in ROLES:
        raise ValueError("role must be 'anchor' or 'mobile'")
    mac = bytes(msg["mac"])
    if len(mac) != 6:
        raise ValueError("mac must be 6 bytes")
    fw = _text_out(msg["fw_version"], MAX_FW_VERSION, "fw_version", False)
    head = struct.pack("<BB", ROLES.index(role) + 1, _int(msg["board_id"], 0, 255, "board_id"))
    return head + mac + bytes((len(fw),)) + fw


# ---------------------------------------------------------------------------------------- FINGERPRINT
# point_seq u32, t_ms u32, n_anchors u8, anchors, mag block. Anchor: id u8, n u8, mean i16, spread u16,
# n x i8. Mag block: flags u8; when MAG_PRESENT: n u8, gain u8, n_raw u8, mean 3 x i32, spread 3 x u32,
# n_raw x (x, y, z) i16.


def _pack_anchor(a, out, o):
    # Writes one anchor record at out[o:]; returns the offset after it.
    samples = a["samples"]
    n = len(samples)
    mean = a["mean_ddbm"]
    spread = _int(a["spread_ddb"], 0, 65535, "spread_ddb")
    if n == 0:
        # A missing anchor is never given a made-up value.
        if mean is not None or spread:
            raise ValueError("an anchor with n == 0 has mean_ddbm None and spread_ddb 0")
        mean = MISSING_DDBM
    else:
        _int(mean, -32767, 32767, "mean_ddbm")
    struct.pack_into("<BBhH", out, o, _int(a["id"], 0, 255, "anchor id"), n, mean, spread)
    o += 6
    for v in samples:
        out[o] = _int(v, -128, 127, "RSSI sample") & 0xFF
        o += 1
    return o


def _pack_mag(m, out, o):
    # Writes the magnetometer block at out[o:] (its size was checked by the caller).
    if m is None:
        out[o] = 0
        return
    raw = m["raw"]
    n_raw = len(raw)
    n = _int(m["n"], 0, n_raw, "mag n (valid samples, at most len(raw))")
    mean = m["mean_nt"]
    spread = m["spread_nt"]
    if n == 0:
        if mean is not None or spread[0] or spread[1] or spread[2]:
            raise ValueError("mag with n == 0 has mean_nt None and spread_nt (0, 0, 0)")
        mean = (MISSING_NT, MISSING_NT, MISSING_NT)
    flags = MAG_PRESENT
    if m["overflow"]:
        flags |= MAG_OVERFLOW
    if m["calibrated"]:
        flags |= MAG_CALIBRATED
    if m["world_frame"]:
        flags |= MAG_WORLD_FRAME
    lo = MISSING_NT + 1 if n else MISSING_NT
    struct.pack_into(
        "<BBBBiiiIII",
        out,
        o,
        flags,
        n,
        _int(m["gain"], 0, 7, "gain"),
        n_raw,
        _int(mean[0], lo, 2147483647, "mean_nt"),
        _int(mean[1], lo, 2147483647, "mean_nt"),
        _int(mean[2], lo, 2147483647, "mean_nt"),
        _int(spread[0], 0, 4294967295, "spread_nt"),
        _int(spread[1], 0, 4294967295, "spread_nt"),
        _int(spread[2], 0, 4294967295, "spread_nt"),
    )
    o += 28
    for s in raw:
        struct.pack_into(
            "<hhh",
            out,
            o,
            _int(s[0], -32768, 32767, "raw count"),
            _int(s[1], -32768, 32767, "raw count"),
            _int(s[2], -32768, 32767, "raw count"),
        )
        o += 6


def _fingerprint_size(msg):
    # Checks the counts and returns the payload size, so the payload can be written in one buffer.
    anchors = msg["anchors"]
    if len(anchors) > MAX_ANCHORS:
        raise ValueError("more than " + str(MAX_ANCHORS) + " anchors")
    size = 10
    seen = []
    for a in anchors:
        if a["id"] in seen:
            raise ValueError("anchor " + str(a["id"]) + " listed twice")
        seen.append(a["id"])
        n = _int(a["n"], 0, MAX_SAMPLES, "anchor n")
        if len(a["samples"]) != n:
            raise ValueError("anchor n must equal len(samples)")
        size += 6 + n
    mag = msg.get("mag")
    if mag is not None:
        if len(mag["raw"]) > MAX_SAMPLES:
            raise ValueError("more than " + str(MAX_SAMPLES) + " magnetometer samples")
        size += 27 + 6 * len(mag["raw"])
    return size


def _fingerprint_into(msg, out):
    anchors = msg["anchors"]
    struct.pack_into(
        "<IIB",
        out,
        0,
        _int(msg["point_seq"], 0, 4294967295, "point_seq"),
        _int(msg["t_ms"], 0, 4294967295, "t_ms"),
        len(anchors),
    )
    o = 9
    for a in anchors:
        o = _pack_anchor(a, out, o)
    _pack_mag(msg.get("mag"), out, o)


def pack_fingerprint(msg):
    """{"point_seq", "t_ms", "anchors": [...], "mag": {...} or None} -> payload (docs/protocol.md)."""
    out = bytearray(_fingerprint_size(msg))
    _fingerprint_into(msg, out)
    return out


# -------------------------------------------------------------------------------------------- COMMAND


def unpack_command(p):
    if len(p) == 0:
        raise _bad("COMMAND without a command number")
    cmd = p[0]
    if cmd == CMD_SAMPLE:
        _need(p, 8, "SAMPLE")
        n, timeout_ms, point_seq = struct.unpack_from("<BHI", p, 1)
        if n < 1 or n > MAX_SAMPLES:
            raise _bad("SAMPLE n_samples " + str(n) + " out of range")
        return {"cmd": cmd, "n_samples": n, "timeout_ms": timeout_ms, "point_seq": point_seq}
    if cmd == CMD_SET_CONFIG:
        return {"cmd": cmd, "json": _text_in(p[1:], MAX_TEXT, "SET_CONFIG json")}
    if cmd == CMD_MAG_STREAM:
        _need(p, 5, "MAG_STREAM")
        n, interval_ms = struct.unpack_from("<HH", p, 1)
        return {"cmd": cmd, "n": n, "interval_ms": interval_ms}
    if cmd == CMD_HELLO_REQUEST or cmd == CMD_STATUS or cmd == CMD_REPL:
        _need(p, 1, "command " + str(cmd))
        return {"cmd": cmd}
    if cmd == CMD_SET_HEADING:
        # Any u16 decodes: the board itself refuses a heading out of range, with an ERROR quoting the seq.
        _need(p, 5, "SET_HEADING")
        heading, age = struct.unpack_from("<HH", p, 1)
        return {"cmd": cmd, "heading_cdeg": heading, "age_ms": age}
    if cmd == CMD_SET_CALIBRATION:
        if len(p) == 1:
            return {"cmd": cmd, "m": None, "b_ut": None}
        _need(p, 1 + CALIBRATION_LEN, "SET_CALIBRATION")
        v = struct.unpack_from("<12f", p, 1)
        # Values are not judged here (NaN decodes): the board answers BAD_ARGUMENT naming the bad one.
        return {"cmd": cmd, "m": tuple(v[:9]), "b_ut": tuple(v[9:])}
    # Numbers this version does not know: the handler answers UNKNOWN_COMMAND or NOT_SUPPORTED quoting
    # the frame's seq, so the frame itself is accepted.
    return {"cmd": cmd, "data": bytes(p[1:])}


# ---------------------------------------------------------------------------------- ACK, ERROR, LOG


def pack_ack(msg):
    """{"ref_seq": u16 (the seq of the frame acknowledged), "code": u8} -> payload."""
    return struct.pack("<HB", _int(msg["ref_seq"], 0, 65535, "ref_seq"), _int(msg["code"], 0, 255, "code"))


def pack_error(msg):
    """{"ref_seq": u16, "code": u8, "text": str} -> payload; text is cut to MAX_TEXT bytes."""
    return pack_ack(msg) + _text_out(msg["text"], MAX_TEXT, "ERROR text", True)


def pack_log(msg):
    """{"level": 0..3, "text": str} -> payload; text is cut to MAX_TEXT bytes (a log line never fails)."""
    return bytes((_int(msg["level"], 0, 3, "level"),)) + _text_out(msg["text"], MAX_TEXT, "LOG text", True)


# ----------------------------------------------------------------------------------- POSITION, MAGRAW


def pack_position(msg):
    """The payload is the given bytes, unchanged: wirepos.pack_position lays them out (and
    wirestream.Batch a STREAM's, wirescan.pack_scan a SCAN's, wirestatus a STATUS's and a MAGRAW's on the
    node)."""
    return bytes(msg)


def unpack_position(p):
    return bytes(p)


_PACK = {
    HELLO: pack_hello,
    FINGERPRINT: pack_fingerprint,
    ACK: pack_ack,
    ERROR: pack_error,
    LOG: pack_log,
    POSITION: pack_position,
    MAGRAW: pack_position,  # wirestatus packs it (the node's nodecmd, for MAG_STREAM; wirehost on the host)
    STATUS: pack_position,  # wirestatus packs it (the node's nodecmd, for CMD_STATUS; wirehost on the host)
    STREAM: pack_position,
    SCAN: pack_position,
}
# What the node takes: COMMAND decoded, every other type as its payload bytes (the node answers those by
# UNKNOWN_COMMAND). The host's decoders and COMMAND's encoder live in wirehost.py, which adds itself to
# these tables when imported (magfuse.fw imports it): the board never holds their code.
_UNPACK = {
    HELLO: unpack_position,
    FINGERPRINT: unpack_position,
    COMMAND: unpack_command,
    ACK: unpack_position,
    ERROR: unpack_position,
    LOG: unpack_position,
    POSITION: unpack_position,
    MAGRAW: unpack_position,
    STATUS: unpack_position,
    STREAM: unpack_position,
    SCAN: unpack_position,
}


def pack(mtype, msg):
    """Payload bytes of a message; ValueError (bad value) or KeyError (missing field) on a bad message."""
    f = _PACK.get(mtype)
    if f is None:
        raise ValueError("unknown message type " + str(mtype))
    p = f(msg)
    if len(p) > MAX_PAYLOAD:
        raise ValueError("payload longer than " + str(MAX_PAYLOAD) + " bytes")
    return p


def unpack(mtype, payload):
    """The message dict (bytes for POSITION, STREAM and SCAN; without wirehost, for every type but COMMAND) of a
    payload; FrameError when it is malformed."""
    f = _UNPACK.get(mtype)
    if f is None:
        raise FrameError(REJECT_TYPE, "unknown message type " + str(mtype))
    return f(payload)


# --------------------------------------------------------------------------------------------- frames


def _parts(mtype, seq, payload, version):
    head = struct.pack("<BBH", version, mtype, seq)
    # crc32(a + b) == crc32(b, crc32(a)) in both interpreters: no copy of header + payload is made.
    return head, payload, struct.pack("<I", crc32(payload, crc32(head)) & 0xFFFFFFFF)


def frame_bytes(mtype, seq, payload, version=VERSION):
    """Frame arbitrary payload bytes as-is (no message check): header, CRC, COBS, 0x00 delimiter."""
    total = HEADER_LEN + len(payload) + CRC_LEN
    out = bytearray(total + total // 254 + 2)
    o = _cobs(_parts(mtype, seq, payload, version), total, out, None)
    return bytes(memoryview(out)[:o])


def encode(mtype, seq, msg):
    """The complete frame for one message, delimiter included; seq is the sender's u16 counter."""
    return frame_bytes(_int(mtype, 0, 255, "type"), _int(seq, 0, 65535, "seq"), pack(mtype, msg))


def decode(enc):
    """(type, seq, message) of one COBS-encoded frame without its 0x00 delimiter; FrameError if it is bad.

    Checks in this order: COBS structure, length, CRC, version, type, payload. The CRC goes before the
    version so that only an intact frame can report a version mismatch.
    """
    if len(enc) > MAX_ENCODED:
        raise FrameError(REJECT_LENGTH, "frame longer than " + str(MAX_ENCODED) + " bytes")
    raw, n = _cobs_decode(enc)
    if n < HEADER_LEN + CRC_LEN or n > MAX_FRAME:
        raise FrameError(REJECT_LENGTH, "frame of " + str(n) + " bytes")
    body = memoryview(raw)[: n - CRC_LEN]
    if crc32(body) & 0xFFFFFFFF != struct.unpack_from("<I", raw, n - CRC_LEN)[0]:
        raise FrameError(REJECT_CRC, "CRC mismatch")
    version, mtype, seq = struct.unpack_from("<BBH", raw, 0)
    if version != VERSION:
        raise FrameError(REJECT_VERSION, mismatch_text(version), version)
    return mtype, seq, unpack(mtype, body[HEADER_LEN:])


class Writer:
    """Sends messages to a stream, counting seq; the board's way to send, with buffers allocated once.

        out = wire.Writer(uart)            # or sys.stdout.buffer
        seq = out.send(wire.LOG, {"level": wire.LOG_INFO, "text": "ready"})

    A FINGERPRINT is packed into a payload buffer made here (MAX_PAYLOAD bytes), and every frame goes out
    COBS block by COBS block (at most 256 bytes per stream.write), so sending never needs a large free
    block of heap. The stream must take all it is given (sys.stdout.buffer does; a UART with a timeout).
    send() writes exactly the bytes encode() returns.
    """

    def __init__(self, stream, seq=0):
        self.stream = stream
        self.seq = seq & 0xFFFF  # the seq of the next frame
        self.bytes_sent = 0
        self._payload = bytearray(MAX_PAYLOAD)
        self._block = bytearray(256)

    def send(self, mtype, msg):
        """Frame and write one message; returns the seq it was sent with. ValueError for a bad message."""
        if mtype == FINGERPRINT:
            size = _fingerprint_size(msg)
            _fingerprint_into(msg, self._payload)
            payload = memoryview(self._payload)[:size]
        else:
            payload = pack(mtype, msg)
        seq = self.seq
        total = HEADER_LEN + len(payload) + CRC_LEN
        self.bytes_sent += _cobs(_parts(mtype, seq, payload, VERSION), total, self._block, self.stream)
        self.seq = (seq + 1) & 0xFFFF
        return seq


class Deframer:
    """Cuts a byte stream into decoded messages; bad frames are counted and skipped, feed() never raises.

        d = Deframer()
        for mtype, seq, msg in d.feed(port.read(256)):
            ...
        if d.peer_version is not None:
            raise SystemExit(wire.mismatch_text(d.peer_version))

    Every non-empty run of bytes between two 0x00 is one frame and ends in exactly one of frames_ok or
    frames_bad (empty runs are idle fill). bytes_dropped counts the bytes of bad frames, delimiters not
    included; rejects[REJECT_*] says why. A run longer than max_encoded is not buffered: its bytes are
    dropped as they come and it counts once, as REJECT_OVERLONG, when its delimiter arrives.
    """

    def __init__(self, max_encoded=MAX_ENCODED):
        self.max_encoded = max_encoded
        self.frames_ok = 0
        self.frames_bad = 0
        self.bytes_dropped = 0
        self.rejects = [0] * len(REJECT_NAMES)
        self.version_mismatches = 0
        self.peer_version = None  # the version of the last intact frame of another protocol version
        self.last_error = None  # text of the last rejection, for a diagnostic line
        self._buf = bytearray()
        self._skipped = -1  # >= 0 while discarding an over-long run: the bytes discarded so far

    def feed(self, data):
        """Consume bytes; return the list of (type, seq, message) of the frames they completed."""
        if type(data) is not bytes:
            data = bytes(data)
        out = []
        n = len(data)
        start = 0
        while start < n:
            end = data.find(b"\x00", start)
            if end < 0:
                self._hold(data, start, n)
                break
            if self._skipped >= 0:
                self._reject(REJECT_OVERLONG, self._skipped + end - start, "over-long frame dropped")
                self._skipped = -1
            elif self._buf:
                self._hold(data, start, end)
                if self._skipped >= 0:
                    self._reject(REJECT_OVERLONG, self._skipped, "over-long frame dropped")
                    self._skipped = -1
                else:
                    self._one(bytes(self._buf), out)
                    self._buf = bytearray()
            elif end > start:
                if end - start > self.max_encoded:
                    self._reject(REJECT_OVERLONG, end - start, "over-long frame dropped")
                else:
                    self._one(data[start:end], out)
            start = end + 1
        return out

    def stats(self):
        """Counters as a dict, e.g. for a log line: frames_ok, frames_bad, bytes_dropped and each reason."""
        d = {"frames_ok": self.frames_ok, "frames_bad": self.frames_bad, "bytes_dropped": self.bytes_dropped}
        for i in range(len(REJECT_NAMES)):
            d[REJECT_NAMES[i]] = self.rejects[i]
        return d

    def _hold(self, data, start, end):
        # Keep a partial frame, or start discarding once it cannot be a frame any more.
        k = end - start
        if self._skipped >= 0:
            self._skipped += k
        elif len(self._buf) + k > self.max_encoded:
            self._skipped = len(self._buf) + k
            self._buf = bytearray()
        else:
            self._buf.extend(data[start:end])

    def _one(self, enc, out):
        try:
            out.append(decode(enc))
            self.frames_ok += 1
        except FrameError as e:
            if e.args[0] == REJECT_VERSION:
                self.version_mismatches += 1
                self.peer_version = e.args[2]
            self._reject(e.args[0], len(enc), e.args[1])
        except Exception as e:  # a codec bug must cost one frame, never the reader loop
            self._reject(REJECT_PAYLOAD, len(enc), "decoder error: " + repr(e))

    def _reject(self, reason, nbytes, text):
        self.frames_bad += 1
        self.bytes_dropped += nbytes
        self.rejects[reason] += 1
        self.last_error = text
