"""The encoders of the two messages a mobile node sends only for a rare command (docs/protocol.md): STATUS
(CMD_STATUS) and MAGRAW (MAG_STREAM). Same conventions as wire.py, of whose codec they are part.

    payload = wirestatus.pack_status({"counters": {"boots": 1}, "note": ""})
    out.send(wire.STATUS, payload)     # the node: wire passes a STATUS or MAGRAW payload through as bytes

The node's nodecmd imports this module for the command and lets it go after (its code would otherwise hold
heap a model needs); wirehost imports it too and puts both encoders in wire.pack() on the host, so that
wire.encode(wire.STATUS, {...}) works there (and for the parity checks of tests/mpy) as for any message.
"""

import struct

try:  # the host imports this file as magfuse.fw.wirestatus, MicroPython as the top-level wirestatus
    from . import wire
except ImportError:
    import wire


def pack_magraw(msg):
    """{"index": u16, "gain": 0..7, "raw": (x, y, z) int16 counts, "overflow": bool} -> payload."""
    raw = msg["raw"]
    return struct.pack(
        "<HBhhhB",
        wire._int(msg["index"], 0, 65535, "index"),
        wire._int(msg["gain"], 0, 7, "gain"),
        wire._int(raw[0], -32768, 32767, "raw count"),
        wire._int(raw[1], -32768, 32767, "raw count"),
        wire._int(raw[2], -32768, 32767, "raw count"),
        1 if msg["overflow"] else 0,
    )


# STATUS: n u8, then n x (name_len u8, name, value u32) with the names in strictly increasing order, then
# the node's note (UTF-8, at most MAX_TEXT bytes, may be empty).


def counter_name_ok(b):
    """True for a STATUS counter name: 1..MAX_COUNTER_NAME bytes of a-z, 0-9 and _."""
    if len(b) < 1 or len(b) > wire.MAX_COUNTER_NAME:
        return False
    for c in b:
        if not (0x61 <= c <= 0x7A or 0x30 <= c <= 0x39 or c == 0x5F):
            return False
    return True


def pack_status(msg):
    """{"counters": {name: u32}, "note": str} -> payload; names a..z 0..9 _, 1..24 bytes, sorted on the wire."""
    counters = msg["counters"]
    names = sorted(counters)
    if len(names) > wire.MAX_COUNTERS:
        raise ValueError("more than " + str(wire.MAX_COUNTERS) + " STATUS counters")
    out = bytearray((len(names),))
    for k in names:
        b = k.encode("utf-8")
        if not counter_name_ok(b):
            raise ValueError("STATUS counter name " + repr(k) + " is not 1..24 of a-z 0-9 _")
        out += bytes((len(b),)) + b + struct.pack("<I", wire._int(counters[k], 0, 4294967295, "counter " + k))
    return bytes(out) + wire._text_out(msg["note"], wire.MAX_TEXT, "STATUS note", True)
