"""ESP-NOW beacon payload of an anchor (version 2): small enough for an ESP-NOW v1 peer (<= 250 bytes).

    >>> key = hmac256.Key(site_key)            # boardcfg.site_key(cfg); None at a site without a key
    >>> msg = pack(3, 7, 1234, key)            # anchor id 3, boot 7, sequence 1234, signed
    >>> unpack(msg)
    (3, 7, 1234, True)

Layout (little-endian, docs/protocol.md "Beacons"): b"MB", version u8, anchor id u8, boot u32, seq u32
(HEADER = 12 bytes), then, at a site with a key, a TAG-byte tag: the first 12 bytes of HMAC-SHA256(site
key, the 12 header bytes). An unsigned beacon is the header alone. (boot, seq) is the anchor's counter,
compared in that order: boot counts the anchor's starts (kept in its flash), seq its beacons since; both
stay below 2**30 (small ints on the board), and an anchor whose seq reaches 2**30 starts a new boot.
"""

import struct

MAGIC = b"MB"
VERSION = 2
HEADER = 12
TAG = 12  # bytes of the HMAC kept: 96 bits (RFC 2104 section 5 asks for at least 80)
SIGNED_SIZE = HEADER + TAG
COUNTER_LIMIT = 1 << 30  # boot and seq are below this
_FMT = "<2sBBII"
# What a board of a site without a key says at boot (a LOG line after its HELLO).
UNSIGNED_SITE = (
    "beacons unauthenticated: board.json has no site_key, so any transmitter can pose as an anchor"
)


def pack(anchor_id, boot, seq, key=None):
    """The beacon an anchor broadcasts; signed with `key` (an hmac256.Key) when given."""
    head = struct.pack(_FMT, MAGIC, VERSION, anchor_id, boot, seq)
    if key is None:
        return head
    return head + key.tag(head, TAG)


def unpack(msg):
    """(anchor_id, boot, seq, signed) of a beacon, or None for anything that is not a version-2 magfuse
    beacon (signed says a tag follows the header; it is not checked here: beaconauth.Gate does that)."""
    if msg is None or (len(msg) != HEADER and len(msg) != SIGNED_SIZE):
        return None
    magic, version, anchor_id, boot, seq = struct.unpack_from(_FMT, msg)
    if magic != MAGIC or version != VERSION:
        return None
    return anchor_id, boot, seq, len(msg) == SIGNED_SIZE


def version_of(msg):
    """The version byte of something that starts like a magfuse beacon, else None."""
    if msg is None or len(msg) < 3 or msg[0:2] != MAGIC:
        return None
    return msg[2]
