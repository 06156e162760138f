"""Check tests/vectors/beacon.json with whatever interpreter runs this: MicroPython's unix port or CPython.

    MICROPYPATH=firmware/lib micropython tests/mpy/check_beacon_vectors.py tests/vectors/beacon.json
    PYTHONPATH=firmware/lib python tests/mpy/check_beacon_vectors.py tests/vectors/beacon.json

hmac256's digests against CPython's hmac, beacon.pack/unpack against CPython's struct and hmac, and the
node's accept decisions and counts (beaconauth.Gate) against the firmware's under CPython. Prints one
line per failure and `N passed, M failed`; exits 1 if anything failed.
"""

import json
import sys
from binascii import hexlify, unhexlify

import beacon
import beaconauth
import hmac256


def hx(b):
    return hexlify(b).decode()


data = json.load(open(sys.argv[1]))
ok = bad = 0


def check(cond, what):
    global ok, bad
    if cond:
        ok += 1
    else:
        bad += 1
        print("FAIL " + what)


for k, m, want in data["hmac"]:
    check(hx(hmac256.Key(unhexlify(k)).digest(unhexlify(m))) == want, "hmac key " + k[:16] + " msg " + m[:16])
key = hmac256.Key(unhexlify(data["site_key"]))
for aid, boot, seq, signed, want in data["beacons"]:
    msg = beacon.pack(aid, boot, seq, key if signed else None)
    check(hx(msg) == want, "pack " + str((aid, boot, seq, signed)))
    check(beacon.unpack(unhexlify(want)) == (aid, boot, seq, signed), "unpack " + want)
for g in data["gates"]:
    gate = beaconauth.Gate(None if g["key"] is None else unhexlify(g["key"]), lambda a, b: a - b)
    got = [gate.accept(unhexlify(msg), t) for t, msg in g["events"]]
    for i in range(len(got)):
        check(got[i] == g["expected"][i], g["name"] + " event " + str(i) + ": " + str(got[i]))
    counts = gate.counts()
    for name in beaconauth.KINDS:
        check(
            counts["beacon_" + name] == g["counts"]["beacon_" + name],
            g["name"] + " count " + name + " " + str(counts["beacon_" + name]),
        )
print(str(ok) + " passed, " + str(bad) + " failed")
sys.exit(1 if bad else 0)
