"""ESP-NOW beacon payload of an anchor: small enough for an ESP-NOW v1 peer (<= 250 bytes).

    >>> msg = pack(3, 1234)        # anchor id 3, sequence 1234
    >>> unpack(msg)
    (3, 1234)

Layout (little-endian): b"MB", version u8, anchor id u8, sequence u32. 8 bytes.
"""

import struct

MAGIC = b"MB"
VERSION = 1
SIZE = 8
_FMT = "<2sBBI"


def pack(anchor_id, seq):
    """The beacon an anchor broadcasts; seq wraps at 2**32."""
    return struct.pack(_FMT, MAGIC, VERSION, anchor_id, seq & 0xFFFFFFFF)


def unpack(msg):
    """(anchor_id, seq) of a beacon, or None for anything that is not a magfuse beacon of this version."""
    if msg is None or len(msg) != SIZE:
        return None
    magic, version, anchor_id, seq = struct.unpack(_FMT, msg)
    if magic != MAGIC or version != VERSION:
        return None
    return anchor_id, seq
