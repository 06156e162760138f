"""Check the SCAN vectors of tests/vectors/wire.json ("scans") with whatever interpreter runs this.

    MICROPYPATH=firmware/lib micropython tests/mpy/check_scan_vectors.py tests/vectors/wire.json

Prints one line per vector (`kind name ok` or `kind name FAIL why`) and a summary; exits 1 on a failure.
tests/test_wirescan.py demands the same lines from CPython and MicroPython (source and xtensawin bytecode).
"""

import json
import sys

import wire
import wirescan


def recs(v):
    return [(bytes.fromhex(a[0]["hex"]), a[1], a[2]) for a in v]


def main(path):
    with open(path) as f:
        doc = json.load(f)["scans"]
    bad = 0
    for v in doc["packed"]:
        aps = recs(v["aps"])
        why = None
        p = wirescan.pack_scan(v["seq"], v["t_ms"], aps)
        if p.hex() != v["payload"]:
            why = "packed " + p.hex()
        else:
            d = wirescan.unpack_scan(bytes.fromhex(v["payload"]))
            want = wirescan.strongest(aps)
            if d["scan_seq"] != v["seq"] or d["t_ms"] != v["t_ms"] or d["n_seen"] != len(aps):
                why = "head " + repr((d["scan_seq"], d["t_ms"], d["n_seen"]))
            elif d["aps"] != want:
                why = "records differ"
        bad += why is not None
        print("packed", v["name"], "ok" if why is None else "FAIL " + why)
    for v in doc["rejects"]:
        why = "decoded"
        try:
            wirescan.unpack_scan(bytes.fromhex(v["payload"]))
        except wire.FrameError as e:
            why = None if v["text"] in e.args[1] and e.args[0] == wire.REJECT_PAYLOAD else "said " + e.args[1]
        bad += why is not None
        print("reject", v["name"], "ok" if why is None else "FAIL " + why)
    print("failed", bad)
    return 1 if bad else 0


sys.exit(main(sys.argv[1]))
