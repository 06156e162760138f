"""The mobile node: hears the anchors' beacons, reads the HMC5883L, answers the host's commands.

On SAMPLE it takes n beacons per expected anchor (ESP-NOW updates peers_table only when a message is read,
so n samples are n beacons read) and n magnetometer samples, within the command's timeout, and answers with
one FINGERPRINT: per anchor its raw samples and their statistics (an anchor not heard reports n = 0 and no
mean, never a made-up value), the magnetometer's raw counts and statistics (docs/protocol.md).
"""

import json

import beacon
import hmc5883l
import sampling
import wire

FW_VERSION = "magfuse-fw 0.1.0"
_MAG_RATE = hmc5883l.RATE_75HZ  # 10 samples in 133 ms, within the 200 ms that 10 beacons at 50 Hz take


class Mobile:
    def __init__(self, board, cfg):
        self.board = board
        self.cfg = cfg
        self.out = wire.Writer(board.link)  # buffers allocated once, at boot, from an unfragmented heap
        self.deframer = wire.Deframer()
        self.mag = None
        self.mag_error = None
        try:
            self.mag = hmc5883l.HMC5883L(
                board.i2c, gain=cfg["mag_gain"], averaging=1, rate=_MAG_RATE, sleep_ms=board.sleep_ms
            )
        except OSError as e:
            self.mag_error = str(e.args[-1]) if e.args else "HMC5883L not found"

    # ---------------------------------------------------------------------------------------- link

    def send(self, mtype, msg):
        self.out.send(mtype, msg)

    def ack(self, ref_seq):
        self.send(wire.ACK, {"ref_seq": ref_seq, "code": wire.OK})

    def hello(self):
        self.send(
            wire.HELLO,
            {"fw_version": FW_VERSION, "role": "mobile", "board_id": self.cfg["id"], "mac": self.board.mac},
        )
        if self.mag_error:
            self.send(wire.LOG, {"level": wire.LOG_WARNING, "text": self.mag_error[:200]})

    def error(self, ref_seq, code, text):
        self.send(wire.ERROR, {"ref_seq": ref_seq, "code": code, "text": text[:200]})

    def poll(self, wait_ms=10):
        """Handle the commands that have arrived (waiting up to wait_ms for some)."""
        link = self.board.link
        if not link.wait(wait_ms):
            return
        bad = self.deframer.frames_bad
        for mtype, seq, msg in self.deframer.feed(link.read()):
            if mtype == wire.COMMAND:
                self.command(seq, msg)
            else:
                self.error(seq, wire.UNKNOWN_COMMAND, "the mobile node takes COMMAND frames only")
        if self.deframer.frames_bad != bad:
            self.error(0, wire.BAD_FRAME, "dropped a corrupt frame: " + str(self.deframer.last_error))

    def command(self, seq, msg):
        cmd = msg["cmd"]
        # Every COMMAND gets exactly one ACK or ERROR quoting its seq; the data follow the ACK.
        if cmd == wire.CMD_SAMPLE:
            self.ack(seq)
            self.send(wire.FINGERPRINT, self.sample(msg["n_samples"], msg["timeout_ms"], msg["point_seq"]))
        elif cmd == wire.CMD_HELLO_REQUEST:
            self.ack(seq)
            self.hello()
        elif cmd == wire.CMD_SET_CONFIG:
            self.set_config(seq, msg["json"])
        elif cmd == wire.CMD_MAG_STREAM:
            self.mag_stream(seq, msg["n"], msg["interval_ms"])
        else:
            self.error(seq, wire.NOT_SUPPORTED, "command " + str(cmd) + " is not supported by " + FW_VERSION)

    def set_config(self, seq, text):
        try:
            changes = json.loads(text)
        except ValueError:
            return self.error(seq, wire.BAD_ARGUMENT, "SET_CONFIG needs a JSON object")
        for key in changes:
            if key not in ("samples", "anchor_timeout_ms", "anchors"):
                return self.error(seq, wire.BAD_ARGUMENT, "SET_CONFIG cannot change " + str(key))
        self.cfg.update(changes)
        self.ack(seq)

    # ------------------------------------------------------------------------------------ sampling

    def sample(self, n, timeout_ms, point_seq):
        """n beacons per expected anchor and n magnetometer samples, or what came within timeout_ms."""
        board = self.board
        expected = self.cfg["anchors"]
        samples = {}
        for a in expected:
            samples[a] = []
        raw = []
        missing = len(expected)
        t0 = board.ticks_ms()
        mag = self.mag
        need_mag = mag is not None
        while True:
            if mag is not None and need_mag and mag.ready():
                raw.append(mag.read_raw())
                need_mag = len(raw) < n
            elapsed = board.ticks_diff(board.ticks_ms(), t0)
            if (missing == 0 and not need_mag) or elapsed >= timeout_ms:
                break
            if missing == 0:
                board.sleep_ms(2)
                continue
            got = board.recv_beacon(min(5, timeout_ms - elapsed))
            if got is None:
                continue
            b = beacon.unpack(got[0])
            if b is None or b[0] not in samples:
                continue
            s = samples[b[0]]
            if len(s) < n:
                s.append(got[1])
                if len(s) == n:
                    missing -= 1
        return {
            "point_seq": point_seq,
            "t_ms": board.ticks_diff(board.ticks_ms(), t0),
            "anchors": [sampling.anchor_record(a, samples[a]) for a in expected],
            "mag": sampling.mag_record(raw, mag.gain) if mag is not None else None,
        }

    def mag_stream(self, seq, n, interval_ms):
        """Raw magnetometer samples for a calibration dance, one MAGRAW frame each."""
        if self.mag is None:
            return self.error(seq, wire.SENSOR_FAILURE, self.mag_error or "no magnetometer")
        self.ack(seq)
        for i in range(n):
            raw = self.mag.read_raw()
            over = hmc5883l.overflowed(raw)
            self.send(wire.MAGRAW, {"index": i, "gain": self.mag.gain, "raw": raw, "overflow": over})
            if interval_ms:
                self.board.sleep_ms(interval_ms)


def run(board, cfg):
    board.link.write(b"\x00")  # ends whatever noise the line carried before us (docs/protocol.md)
    node = Mobile(board, cfg)
    node.hello()
    while True:
        node.poll()
