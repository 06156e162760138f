"""Run the anchor's loop (firmware/anchor.py) against a stand-in board for N beacons, in the cwd (its flash).

    MICROPYPATH=firmware/lib:firmware micropython tests/mpy/anchor_beacons.py SITE_KEY_HEX|none N

Prints `log TEXT` for each LOG frame the anchor wrote on its link and `beacon HEX` for each beacon it sent;
the N+1-th sleep ends the run (SystemExit, which the loop's fault handling does not catch).
"""

import sys
from binascii import hexlify

import anchor
import boardcfg
import wire
import wirehost  # noqa: F401 - decodes the anchor's frames (the host's half of the codec)

key = sys.argv[1]
n = int(sys.argv[2])
cfg = {"schema": 1, "role": "anchor", "id": 4, "hal": "sim", "beacon_hz": 50}
if key != "none":
    cfg["site_key"] = key
cfg = boardcfg.validate(cfg)


class Link:
    def __init__(self):
        self.deframer = wire.Deframer()

    def write(self, buf):
        for mtype, _seq, msg in self.deframer.feed(buf):
            if mtype == wire.LOG:
                print("log " + msg["text"])
        return len(buf)


class Board:
    """What anchor.run uses of a hardware layer: a link, the radio's send, a clock, the flash."""

    def __init__(self):
        self.link = Link()
        self.mac = b"\x02MF\x00\x00\x04"
        self.t = 0
        self.sent = 0

    def ticks_ms(self):
        return self.t

    def ticks_add(self, t, d):
        return t + d

    def ticks_diff(self, a, b):
        return a - b

    def sleep_ms(self, ms):
        if self.sent >= n:
            raise SystemExit(0)
        self.t += ms

    def feed(self):  # the watchdog
        pass

    def flash_write(self, f, buf):
        return f.write(buf)

    def send_beacon(self, msg):
        self.sent += 1
        print("beacon " + hexlify(msg).decode())


anchor.run(Board(), cfg)
