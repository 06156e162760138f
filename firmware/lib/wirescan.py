"""Wire protocol v2, scan part (docs/protocol.md, "Scans"): the SCAN payload, what one Wi-Fi scan of the
building's access points heard, and the SCAN command that asks for it. Same conventions as wire.py and
wirestream.py: plain dicts and struct, range checks before packing, one file for board and host.

    aps = [(bssid, channel, rssi), ...]               # what board.scan_aps() gives, in any order
    wire.Writer(uart).send(wire.SCAN, pack_scan(seq, t_ms, aps))   # the strongest MAX_APS, strongest first
    unpack_scan(payload)   # the host's: {"scan_seq", "t_ms", "n_seen", "aps": [(bssid, channel, rssi), ...]}
    data = pack_command(7); wire.encode(wire.COMMAND, seq, {"cmd": CMD_SCAN, "data": data})

A SCAN payload is scan_seq u32 | t_ms u32 (how long the scan took) | n_seen u8 (APs the scan returned, at
most 255) | n u8 (records that follow), then n x (bssid 6 bytes, channel u8, rssi i8), strongest first
(ties by BSSID). A whole SCAN frame fits the board's 256-byte UART buffer, COBS and delimiter included: at
most MAX_APS = 29 records, the strongest the scan heard; n_seen says how many more there were.
"""

import struct

try:  # the host imports this file as magfuse.fw.wirescan, the board as the top-level wirescan
    from .wire import REJECT_PAYLOAD, FrameError, _int
except ImportError:
    from wire import REJECT_PAYLOAD, FrameError, _int

CMD_SCAN = 15  # scan_seq u32: ACK, then one SCAN frame echoing it
MAX_APS = 29  # records per SCAN: 10 + 8 x 29 = 242 bytes, a 250-byte frame, 252 on the wire
HEAD = "<IIBB"
HEAD_SIZE = 10
RECORD_SIZE = 8
MAX_SIZE = HEAD_SIZE + MAX_APS * RECORD_SIZE  # 242
CHANNEL_MAX = 14  # 2.4 GHz channels 1..14


def strongest(aps, cap=MAX_APS):
    """The cap strongest of (bssid, channel, rssi) records, strongest first, ties by BSSID: the one rule the
    node and the simulator's scan survey keep."""
    return sorted(aps, key=lambda a: (-a[2], bytes(a[0])))[:cap]


def pack_scan(scan_seq, t_ms, aps):
    """The SCAN payload of one scan's (bssid 6 bytes, channel, rssi dBm) records; ValueError for a bad one."""
    kept = strongest(aps)
    out = bytearray(HEAD_SIZE + RECORD_SIZE * len(kept))
    n_seen = len(aps) if len(aps) < 255 else 255
    struct.pack_into(
        HEAD,
        out,
        0,
        _int(scan_seq, 0, 4294967295, "scan_seq"),
        _int(t_ms, 0, 4294967295, "t_ms"),
        n_seen,
        len(kept),
    )
    o = HEAD_SIZE
    for bssid, channel, rssi in kept:
        if len(bssid) != 6:
            raise ValueError("a BSSID is 6 bytes, got " + str(len(bssid)))
        out[o : o + 6] = bssid
        struct.pack_into(
            "<Bb", out, o + 6, _int(channel, 1, CHANNEL_MAX, "channel"), _int(rssi, -128, 127, "rssi")
        )
        o += RECORD_SIZE
    return bytes(out)


def _bad(text):
    return FrameError(REJECT_PAYLOAD, text)


def unpack_scan(p):
    """{"scan_seq", "t_ms", "n_seen", "aps": [(bssid bytes, channel, rssi), ...]} of a SCAN payload;
    FrameError (a bad frame) when it breaks the layout: its length, the counts, a channel, the order."""
    if len(p) < HEAD_SIZE:
        raise _bad("SCAN of " + str(len(p)) + " bytes, shorter than its " + str(HEAD_SIZE) + "-byte head")
    scan_seq, t_ms, n_seen, n = struct.unpack_from(HEAD, p, 0)
    if n > MAX_APS or n > n_seen:
        raise _bad(
            "SCAN with " + str(n) + " records of " + str(n_seen) + " seen (at most " + str(MAX_APS) + ")"
        )
    if len(p) != HEAD_SIZE + RECORD_SIZE * n:
        raise _bad("SCAN of " + str(len(p)) + " bytes for " + str(n) + " records")
    aps = []
    seen = set()
    o = HEAD_SIZE
    for _ in range(n):
        bssid = bytes(p[o : o + 6])
        channel, rssi = struct.unpack_from("<Bb", p, o + 6)
        if channel < 1 or channel > CHANNEL_MAX:
            raise _bad("SCAN channel " + str(channel) + " is not 1.." + str(CHANNEL_MAX))
        if bssid in seen:
            raise _bad("SCAN lists a BSSID twice")
        if aps and (rssi > aps[-1][2] or (rssi == aps[-1][2] and bssid < aps[-1][0])):
            raise _bad("SCAN records are not strongest first (ties by BSSID)")
        seen.add(bssid)
        aps.append((bssid, channel, rssi))
        o += RECORD_SIZE
    return {"scan_seq": scan_seq, "t_ms": t_ms, "n_seen": n_seen, "aps": aps}


def pack_command(scan_seq):
    """The SCAN command's argument bytes."""
    return struct.pack("<I", _int(scan_seq, 0, 4294967295, "scan_seq"))


def unpack_command(data):
    """scan_seq of the SCAN command's argument bytes; ValueError when they are not 4 bytes."""
    if len(data) != 4:
        raise ValueError("SCAN takes scan_seq u32 (4 bytes), got " + str(len(data)))
    return struct.unpack("<I", data)[0]
