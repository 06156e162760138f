#!/usr/bin/env python3
"""Write tests/vectors/beacon.json: HMAC-SHA256 digests, signed beacons and a node's accept decisions.

The digests and the beacons' bytes come from CPython's own hmac, hashlib and struct, not from the
firmware, so firmware/lib/hmac256.py and beacon.py are held to an independent answer (RFC 4231's test
cases are among them). The gate sequences (a stream of genuine, replayed, forged, unsigned and malformed
beacons with their arrival ticks) are decided by the firmware's beaconauth under CPython; the MicroPython
ports must decide alike. tests/test_beacon_auth.py runs tests/mpy/check_beacon_vectors.py on both ports.
Usage: python tools/gen_beacon_vectors.py [--check]
"""

from __future__ import annotations

import hashlib
import hmac
import struct
import sys
from pathlib import Path

import numpy as np
import vectorfile

from magfuse.fw import beacon, beaconauth

OUT = Path(__file__).resolve().parents[1] / "tests" / "vectors" / "beacon.json"
SEED = 20261218

# RFC 4231 section 4: test cases 1, 2, 3, 4, 6 and 7 (5 is a truncation case of case 1's kind).
RFC4231 = [
    ("0b" * 20, b"Hi There".hex()),
    (b"Jefe".hex(), b"what do ya want for nothing?".hex()),
    ("aa" * 20, "dd" * 50),
    ("0102030405060708090a0b0c0d0e0f10111213141516171819", "cd" * 50),
    ("aa" * 131, b"Test Using Larger Than Block-Size Key - Hash Key First".hex()),
    (
        "aa" * 131,
        b"This is a test using a larger than block-size key and a larger than block-size data. The key "
        b"needs to be hashed before being used by the HMAC algorithm.".hex(),
    ),
]


def _digest(key_hex: str, msg_hex: str) -> str:
    return hmac.new(bytes.fromhex(key_hex), bytes.fromhex(msg_hex), hashlib.sha256).hexdigest()


def _beacon(anchor_id: int, boot: int, seq: int, key: bytes | None) -> bytes:
    """A version-2 beacon built from its documented layout with CPython's struct and hmac."""
    head = struct.pack("<2sBBII", b"MB", 2, anchor_id, boot, seq)
    if key is None:
        return head
    return head + hmac.new(key, head, hashlib.sha256).digest()[:12]


def _gate_case(rng, key: bytes | None, name: str) -> dict:
    """Five anchors at 50 Hz for 1.2 s, then restarted, with a replayer, a forger, unsigned and malformed frames mixed in."""
    events = []
    for a in range(1, 6):
        boot = int(rng.integers(1, 5))
        for k in range(60):
            events.append((k * 20 + a, _beacon(a, boot, 1000 + k, key)))
        for k in range(3):  # the anchor restarted: a new boot, its seq from 0
            events.append((1200 + 20 * k + a, _beacon(a, boot + 1, k, key)))
    for j in range(80):
        t = int(rng.integers(0, 1300))
        a = int(rng.integers(1, 6))
        kind = j % 4
        if kind == 0:  # a replay of a beacon recorded earlier
            events.append((t, _beacon(a, 1, int(rng.integers(0, 1000)), key)))
        elif kind == 1:  # a forgery: a fresh counter and a random tag
            events.append((t, _beacon(a, 9, 5000 + j, None) + rng.bytes(12)))
        elif kind == 2:  # unsigned
            events.append((t, _beacon(a, 9, 6000 + j, None)))
        else:  # not a beacon: a version-1 beacon, noise
            events.append((t, struct.pack("<2sBBI", b"MB", 1, a, j) if j % 8 == 3 else rng.bytes(j % 30)))
    events.sort(key=lambda e: e[0])
    gate = beaconauth.Gate(key, lambda x, y: x - y)
    got = [gate.accept(msg, t) for t, msg in events]
    return {
        "name": name,
        "key": None if key is None else key.hex(),
        "events": [[t, msg.hex()] for t, msg in events],
        "expected": got,
        "counts": gate.counts(),
    }


def build() -> dict:
    rng = np.random.default_rng(SEED)
    hmacs = [[k, m, _digest(k, m)] for k, m in RFC4231]
    for klen, mlen in ((16, 0), (32, 12), (32, 55), (32, 56), (63, 64), (64, 100), (65, 12), (100, 200)):
        k, m = rng.bytes(klen).hex(), rng.bytes(mlen).hex()
        hmacs.append([k, m, _digest(k, m)])
    key = rng.bytes(32)
    beacons = []
    for aid, boot, seq, signed in (
        (1, 1, 0, True),
        (254, beacon.COUNTER_LIMIT - 1, beacon.COUNTER_LIMIT - 1, True),
        (3, 7, 1234, False),
        (17, 0, 5, True),
    ):
        beacons.append([aid, boot, seq, signed, _beacon(aid, boot, seq, key if signed else None).hex()])
    gates = [_gate_case(rng, key, "signed site"), _gate_case(rng, None, "site without a key")]
    return {"seed": SEED, "site_key": key.hex(), "hmac": hmacs, "beacons": beacons, "gates": gates}


if __name__ == "__main__":
    sys.exit(vectorfile.main(OUT, build, sys.argv[1:]))
