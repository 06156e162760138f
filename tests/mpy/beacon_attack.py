"""A rogue transmitter against the node's beacon check, fed at full speed (no radio, no clock but the ticks).

    MICROPYPATH=firmware/lib micropython tests/mpy/beacon_attack.py SITE_KEY_HEX|none SECONDS

Five anchors beacon at 50 Hz (signed when a key is given); a rogue sends, each at 200 Hz, replays of anchor
1's beacons recorded earlier (its previous boot, and the same boot 40 ms late), forgeries claiming anchor
1 with fresh counters and random tags, and unsigned beacons claiming anchor 1. Every beacon goes through
beaconauth.Gate in arrival order, as mobile.sample() and positioning's tick() feed it; a clean run (the
anchors alone) goes through a second gate. Prints:

    rogue sent N accepted M
    genuine accepted A clean accepted C same True|False
    anchor 1 mean rssi attacked X clean Y
    counts {...}

Seeded (random.seed(15)): the same output on every run and both ports.
"""

import random
import sys
from binascii import unhexlify

import beacon
import beaconauth
import hmac256

random.seed(15)
key_hex = sys.argv[1]
raw = None if key_hex == "none" else unhexlify(key_hex)
key = hmac256.Key(raw) if raw else None
seconds = int(sys.argv[2])
BOOT = 5
SEQ0 = 180000  # the anchors have been up an hour when the node starts listening


def diff(a, b):
    return a - b


def genuine_rssi(aid, k):
    return -58 - 3 * aid + (k * 7 + aid) % 5


def note(acc, aid, seq):
    acc[0] += 1
    acc[1] = (acc[1] * 31 + aid * 1000003 + seq) % 536870909


def rand_tag():
    return bytes(random.getrandbits(8) for _ in range(beacon.TAG))


attacked = beaconauth.Gate(raw, diff)
clean = beaconauth.Gate(raw, diff)
sent = accepted_rogue = 0
# What each gate let through, as a count and a rolling checksum of (anchor, seq) in order (no list: the
# run must fit the board's heap).
genuine_ok = [0, 0]
clean_ok = [0, 0]
sums = {"attacked": [0, 0], "clean": [0, 0]}
period = 20
rogue_period = 5  # ms: 200 Hz per kind
for t in range(0, 1000 * seconds):
    if t % period == 0:
        k = t // period
        for aid in (1, 2, 3, 4, 5):
            msg = beacon.pack(aid, BOOT, SEQ0 + k, key)
            r = genuine_rssi(aid, k)
            a = attacked.accept(msg, t)
            c = clean.accept(msg, t)
            if a is not None:
                note(genuine_ok, a, SEQ0 + k)
                if a == 1:
                    sums["attacked"][0] += r
                    sums["attacked"][1] += 1
            if c is not None:
                note(clean_ok, c, SEQ0 + k)
                if c == 1:
                    sums["clean"][0] += r
                    sums["clean"][1] += 1
    if t % rogue_period == 2:
        j = t // rogue_period
        k_now = t // period
        rogue = (
            beacon.pack(1, BOOT - 1, 40 * j % 900000, key),  # recorded in the anchor's previous boot
            beacon.pack(1, BOOT, SEQ0 + max(0, k_now - 2), key),  # recorded 40 ms ago
            beacon.pack(1, BOOT, SEQ0 + k_now + 1 + j, None) + rand_tag(),  # forged: fresh counter
            beacon.pack(1, BOOT + 1, j, None),  # unsigned
        )
        for msg in rogue:
            sent += 1
            a = attacked.accept(msg, t)
            if a is not None:
                accepted_rogue += 1
                sums["attacked"][0] += -30  # the rogue stands next to the node
                sums["attacked"][1] += 1
print("rogue sent " + str(sent) + " accepted " + str(accepted_rogue))
print(
    "genuine accepted "
    + str(genuine_ok[0])
    + " clean accepted "
    + str(clean_ok[0])
    + " same "
    + str(genuine_ok == clean_ok)
)


def mean(s):
    return "%.2f" % (s[0] / s[1]) if s[1] else "none"


print("anchor 1 mean rssi attacked " + mean(sums["attacked"]) + " clean " + mean(sums["clean"]))
c = attacked.counts()
print("counts " + " ".join(k + "=" + str(c["beacon_" + k]) for k in beaconauth.KINDS))
