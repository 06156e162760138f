"""Time per beacon of signing (the anchor) and checking (the node), under whatever interpreter runs this.

    MICROPYPATH=firmware/lib micropython tests/mpy/beacon_cost.py N
    PYTHONPATH=firmware/lib python tests/mpy/beacon_cost.py N

Prints one line per operation, `name microseconds-per-beacon`, each the best of three runs of N:
pack (unsigned), pack_signed, accept_open (a site without a key), accept_signed (a fresh signed beacon,
after the anchor's probation), accept_replay (refused on its counter, no hashing), accept_forged (a fresh
counter and a wrong tag: one HMAC).
"""

import gc
import sys
import time

import beacon
import beaconauth
import hmac256

if sys.implementation.name == "micropython":

    def now_us():
        return time.ticks_us()

    def since(t0):
        return time.ticks_diff(time.ticks_us(), t0)

else:

    def now_us():
        return time.perf_counter()

    def since(t0):
        return (time.perf_counter() - t0) * 1e6


N = int(sys.argv[1])
KEY = b"\x5a" * 32
key = hmac256.Key(KEY)


def diff(a, b):
    return a - b


def best(fn, prepare=None):
    """The fastest of three timed runs of fn(data), data = prepare(run) made before each (not timed)."""
    t = None
    for run in range(3):
        data = None
        gc.collect()
        data = prepare(run) if prepare else None
        t0 = now_us()
        fn(data)
        d = since(t0)
        t = d if t is None or d < t else t
    return t / N


def pack_plain(_):
    for i in range(N):
        beacon.pack(1, 1, i)


def pack_signed(_):
    for i in range(N):
        beacon.pack(1, 1, i, key)


def accept_all(msgs):
    for m in msgs:
        gate.accept(m, 1000)


def accept_open(msgs):
    g = beaconauth.Gate(None, diff)
    for m in msgs:
        g.accept(m, 0)


def fresh(run):  # signed beacons newer than every one accepted so far
    return [beacon.pack(1, 2, run * N + i, key) for i in range(N)]


def old(run):
    return [beacon.pack(1, 1, 5, key)] * N


def forged(run):
    return [beacon.pack(1, 3, i) + bytes(beacon.TAG) for i in range(N)]


def plain(run):
    return [beacon.pack(1, 2, i) for i in range(N)]


gate = beaconauth.Gate(KEY, diff)
gate.accept(beacon.pack(1, 1, 0, key), 0)  # the anchor heard, its probation over by tick 1000
for name, fn, prepare in (
    ("pack", pack_plain, None),
    ("pack_signed", pack_signed, None),
    ("accept_open", accept_open, plain),
    ("accept_signed", accept_all, fresh),
    ("accept_replay", accept_all, old),
    ("accept_forged", accept_all, forged),
):
    print(name + " " + str(round(best(fn, prepare), 2)))
c = gate.counts()
ok = c["beacon_accepted"] == 3 * N and c["beacon_replayed"] == 3 * N and c["beacon_forged"] == 3 * N
print("counts " + ("ok" if ok else "WRONG " + str(c)))
