"""Drive the mobile node's calibration and heading commands with a fake board; run by either interpreter.

    MICROPYPATH=firmware/lib:firmware micropython tests/mpy/mobile_calib_check.py CALIBRATION_JSON
    PYTHONPATH=firmware/lib:firmware python tests/mpy/mobile_calib_check.py CALIBRATION_JSON

Run in a scratch directory: the node keeps calib.json in the current directory, as on the board's "/".
CALIBRATION_JSON holds {"m": [9], "b_ut": [3], "counts": [[x, y, z], ...]}: the calibration the host sends
and the raw counts the fake HMC5883L reports in turn. One line per reply the node sends (`ack STEP`,
`err STEP CODE TEXT`, `log STEP TEXT`, `fp STEP CALIBRATED WORLD N MEAN... SPREAD... RAW`) and per file check
(`file STEP present|absent`), so tests/test_firmware_calib.py can demand the same lines from both
interpreters and check the numbers against numpy.
"""

import json
import os
import sys

import mobile
import wire
import wirehost  # noqa: F401 - decodes the node's replies (the host's half of the codec)
from hal.hmc5883l_model import FakeI2C, HMC5883LModel


class Link:
    def __init__(self):
        self.inbox = b""
        self.out = []

    def wait(self, ms):
        return bool(self.inbox)

    def read(self, limit=256):
        b = self.inbox[:limit]
        self.inbox = self.inbox[limit:]
        return b

    def write(self, buf):
        self.out.append(bytes(buf))


class Board:
    def __init__(self, counts):
        self.now = 0
        self.mac = b"\x02MF\x00\x00d"
        self.link = Link()
        self.counts = counts
        self.k = 0
        self.i2c = FakeI2C()
        self.i2c.attach(HMC5883LModel(source=self.source, clock_ms=self.ticks_ms))

    def source(self, gain):
        c = self.counts[self.k % len(self.counts)]
        self.k += 1
        return c[0], c[1], c[2]

    def ticks_ms(self):
        return self.now

    def ticks_diff(self, a, b):
        return a - b

    def sleep_ms(self, ms):
        self.now += ms

    def ticks_add(self, t, delta):
        return t + delta

    def recv_beacon(self, timeout_ms):
        self.now += timeout_ms  # no anchor is on the air: sampling ends at its timeout
        return None

    def drain_beacons(self):
        return 0

    def feed(self):
        pass  # the watchdog: nothing hangs here

    def reset_cause(self):
        return "power"

    def flash_write(self, f, buf):
        return f.write(buf)


CFG = {"id": 100, "anchors": [1], "mag_gain": 1, "samples": 10, "anchor_timeout_ms": 1500}


def run(node, step, msg):
    deframer = wire.Deframer()
    node.board.link.inbox = wire.encode(wire.COMMAND, step, msg)
    node.board.link.out = []
    node.poll(0)
    for mtype, _seq, reply in deframer.feed(b"".join(node.board.link.out)):
        if mtype == wire.ACK:
            print("ack", step)
        elif mtype == wire.ERROR:
            print("err", step, wirehost.error_name(reply["code"]), reply["text"])
        elif mtype == wire.LOG:
            print("log", step, reply["text"])
        elif mtype == wire.FINGERPRINT:
            m = reply["mag"]
            mean = m["mean_nt"]
            print(
                "fp",
                step,
                "calibrated" if m["calibrated"] else "raw",
                "world" if m["world_frame"] else "body",
                m["n"],
                mean[0],
                mean[1],
                mean[2],
                m["spread_nt"][0],
                m["spread_nt"][1],
                m["spread_nt"][2],
                ";".join(str(c[0]) + "," + str(c[1]) + "," + str(c[2]) for c in m["raw"]),
            )
        elif mtype == wire.HELLO:
            print("hello", step, reply["fw_version"])
        else:
            print("other", step, wirehost.type_name(mtype))


def file_state(step):
    try:
        os.stat(mobile.CALIB_PATH)
        print("file", step, "present")
    except OSError:
        print("file", step, "absent")


def sample(step):
    return {"cmd": wire.CMD_SAMPLE, "n_samples": 8, "timeout_ms": 200, "point_seq": step}


def cal(m, b):
    return {"cmd": wire.CMD_SET_CALIBRATION, "m": m, "b_ut": b}


def heading(cdeg, age):
    return {"cmd": wire.CMD_SET_HEADING, "heading_cdeg": cdeg, "age_ms": age}


def main(path):
    with open(path) as f:
        doc = json.load(f)
    m, b = doc["m"], doc["b_ut"]
    counts = [tuple(c) for c in doc["counts"]]
    nan = float("nan")
    board = Board(counts)
    node = mobile.Mobile(board, dict(CFG))
    file_state(0)
    run(node, 1, sample(1))
    run(node, 2, heading(9000, 0))  # no calibration yet: refused
    run(node, 3, cal(m[:4] + [nan] + m[5:], b))
    file_state(3)
    run(node, 4, cal([1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0], b))  # singular
    run(node, 5, cal(m, [b[0], 2000.0, b[2]]))  # b out of range
    run(node, 6, cal([1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, -1.0], b))  # a mirror
    file_state(6)
    run(node, 7, cal(m, b))
    file_state(7)
    run(node, 8, sample(8))
    run(node, 9, heading(36000, 0))  # out of range
    run(node, 10, heading(9000, 2001))  # stale on arrival
    run(node, 11, sample(11))  # the refused headings were never applied
    run(node, 12, heading(9000, 1500))
    run(node, 13, sample(13))  # fresh: world frame (the sample itself takes 200 ms of board time)
    board.sleep_ms(400)  # now 1500 + 200 + 400 ms old
    run(node, 14, sample(14))  # expired: sensor frame, and a warning
    run(node, 15, sample(15))  # forgotten: sensor frame, no warning
    run(node, 16, heading(4500, 0))
    run(node, 17, sample(17))
    run(node, 18, heading(27000, 10))
    run(node, 19, sample(19))
    run(node, 28, heading(65535, 0))  # no heading: forget it
    run(node, 29, sample(29))
    # A reboot: a new node reads calib.json.
    board2 = Board(counts)
    node2 = mobile.Mobile(board2, dict(CFG))
    run(node2, 20, sample(20))
    run(node2, 21, heading(18000, 0))
    run(node2, 22, heading(90000 // 10, 0))
    run(node2, 23, cal(None, None))  # forget the calibration
    file_state(23)
    run(node2, 24, sample(24))
    # A damaged calib.json: the node says so at HELLO and runs uncalibrated.
    with open(mobile.CALIB_PATH, "w") as f:
        f.write('{"schema": 1, "f32": "00"}')
    board3 = Board(counts)
    node3 = mobile.Mobile(board3, dict(CFG))
    run(node3, 25, {"cmd": wire.CMD_HELLO_REQUEST})
    run(node3, 26, sample(26))
    run(node3, 27, cal(None, None))
    file_state(27)
    print("done")


if __name__ == "__main__":
    main(sys.argv[1])
