"""The mobile node: hears the anchors' beacons, reads the HMC5883L, answers the host's commands.

On SAMPLE it takes n beacons per expected anchor (ESP-NOW updates peers_table only when a message is read,
so n samples are n beacons read) and n magnetometer samples, within the command's timeout, and answers with
one FINGERPRINT: per anchor its raw samples and their statistics (an anchor not heard reports n = 0 and no
mean, never a made-up value), the magnetometer's raw counts and statistics (docs/protocol.md).

Calibration and heading (docs/calibration.md): SET_CALIBRATION stores M = A^-1 and b in calib.json (loaded
at boot) and from then on every magnetometer sample is corrected, m = M (B - b), before averaging. A
SET_HEADING no older than HEADING_MAX_AGE_MS when a SAMPLE starts turns that sample's field into the plan's
frame. The raw counts in the FINGERPRINT always stay raw.
"""

import json
import os
import struct
from binascii import hexlify, unhexlify

import beacon
import beaconauth
import boardcfg
import hmc5883l
import positioning
import sampling
import wire

CALIB_PATH = "calib.json"  # relative: "/" on the board, the unix port's cwd stands in for it
HEADING_MAX_AGE_MS = 2000  # a heading older than this when it arrives or when a SAMPLE starts is not used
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
        self.cal = None  # (mq, bq): sampling.calibration() of the stored M and b
        self.cal_error = None
        self.heading = None  # (heading_cdeg, (cos, sin), ticks when received, age_ms when received)
        self.load_calibration()
        # Which beacons may be used: signed, fresh and right at a site with a key (beaconauth; counts()).
        self.gate = beaconauth.Gate(boardcfg.site_key(cfg), board.ticks_diff)
        self.pos = positioning.Positioner(self)

    # ---------------------------------------------------------------------------------------- link

    def send(self, mtype, msg):
        self.out.send(mtype, msg)

    def ack(self, ref_seq):
        self.send(wire.ACK, {"ref_seq": ref_seq, "code": wire.OK})

    def hello(self):
        self.send(
            wire.HELLO,
            {
                "fw_version": wire.FW_VERSION,
                "role": "mobile",
                "board_id": self.cfg["id"],
                "mac": self.board.mac,
            },
        )
        if self.mag_error:
            self.send(wire.LOG, {"level": wire.LOG_WARNING, "text": self.mag_error[:200]})
        if self.cal_error:
            self.send(wire.LOG, {"level": wire.LOG_WARNING, "text": self.cal_error[:200]})
        if self.pos.model_error:
            self.send(wire.LOG, {"level": wire.LOG_WARNING, "text": self.pos.model_error[:200]})
        if not self.gate.authenticated:
            self.send(wire.LOG, {"level": wire.LOG_WARNING, "text": beacon.UNSIGNED_SITE})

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
            rot, expired = self.fresh_heading()
            self.ack(seq)
            fp = self.sample(msg["n_samples"], msg["timeout_ms"], msg["point_seq"], rot)
            self.send(wire.FINGERPRINT, fp)
            if expired:
                self.send(wire.LOG, {"level": wire.LOG_WARNING, "text": expired})
        elif cmd == wire.CMD_HELLO_REQUEST:
            self.ack(seq)
            self.hello()
        elif cmd == wire.CMD_SET_CONFIG:
            self.set_config(seq, msg["json"])
        elif cmd == wire.CMD_MAG_STREAM:
            self.mag_stream(seq, msg["n"], msg["interval_ms"])
        elif cmd == wire.CMD_SET_CALIBRATION:
            self.set_calibration(seq, msg["m"], msg["b_ut"])
        elif cmd == wire.CMD_SET_HEADING:
            self.set_heading(seq, msg["heading_cdeg"], msg["age_ms"])
        elif not self.pos.command(seq, cmd, msg.get("data", b"")):
            self.error(
                seq, wire.NOT_SUPPORTED, "command " + str(cmd) + " is not supported by " + wire.FW_VERSION
            )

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

    # -------------------------------------------------------------------------- calibration, heading

    def load_calibration(self):
        """The calibration stored in calib.json, if any; a damaged file is reported at HELLO and ignored."""
        try:
            with open(CALIB_PATH) as f:
                text = f.read()
        except OSError:
            return  # none stored: uncalibrated
        try:
            raw = unhexlify(json.loads(text)["f32"])
            if len(raw) != 4 * 12:
                raise ValueError("f32 holds " + str(len(raw)) + " bytes, not 48")
            v = struct.unpack("<12f", raw)
            self.cal = sampling.calibration(v[:9], v[9:])
        except Exception as e:  # whatever the file holds, the node boots (and says why it is uncalibrated)
            self.cal_error = CALIB_PATH + " refused (" + str(e) + "); the node runs uncalibrated"

    def set_calibration(self, seq, m, b_ut):
        if m is None:
            try:
                os.remove(CALIB_PATH)
            except OSError:
                pass  # there was none
            self.cal = None
            self.cal_error = None
            return self.ack(seq)
        if self.mag is None:
            return self.error(seq, wire.SENSOR_FAILURE, self.mag_error or "no magnetometer to calibrate")
        try:
            cal = sampling.calibration(m, b_ut)
        except ValueError as e:
            return self.error(seq, wire.BAD_ARGUMENT, "SET_CALIBRATION refused: " + str(e))
        f32 = struct.pack("<12f", *(tuple(m) + tuple(b_ut)))
        doc = {"schema": 1, "f32": hexlify(f32).decode(), "m": list(m), "b_ut": list(b_ut)}
        tmp = CALIB_PATH + ".new"
        try:
            with open(tmp, "w") as f:
                self.board.flash_write(f, json.dumps(doc))
            try:
                os.rename(tmp, CALIB_PATH)
            except OSError:  # a filesystem that will not rename over an existing file
                os.remove(CALIB_PATH)
                os.rename(tmp, CALIB_PATH)
        except OSError as e:
            return self.error(seq, wire.SENSOR_FAILURE, "cannot write " + CALIB_PATH + ": " + str(e))
        self.cal = cal
        self.cal_error = None
        self.ack(seq)

    def set_heading(self, seq, heading_cdeg, age_ms):
        # A refused heading also forgets the one before: the robot says it has turned, to where is unknown.
        self.heading = None
        if heading_cdeg == wire.HEADING_NONE:
            return self.ack(seq)  # the robot has no heading to give (it is turning): sensor frame from now
        if heading_cdeg >= sampling.HEADING_UNITS:
            return self.error(
                seq,
                wire.BAD_ARGUMENT,
                "heading " + str(heading_cdeg) + " is out of range: SET_HEADING takes 0..35999 centidegrees",
            )
        if age_ms > HEADING_MAX_AGE_MS:
            return self.error(
                seq,
                wire.BAD_ARGUMENT,
                "heading is stale: measured "
                + str(age_ms)
                + " ms ago, the node takes headings at most "
                + str(HEADING_MAX_AGE_MS)
                + " ms old",
            )
        if self.cal is None:
            return self.error(
                seq,
                wire.NOT_SUPPORTED,
                "no calibration on this board (run magfuse calibrate): an uncalibrated field cannot be "
                "turned into the world frame",
            )
        rot = sampling.cos_sin_cdeg(heading_cdeg)
        self.heading = (heading_cdeg, rot, self.board.ticks_ms(), age_ms)
        self.ack(seq)

    def fresh_heading(self):
        """(rotation or None, warning or None) for a SAMPLE starting now; an expired heading is dropped."""
        h = self.heading
        if h is None or self.cal is None:
            return None, None
        age = self.board.ticks_diff(self.board.ticks_ms(), h[2]) + h[3]
        if age <= HEADING_MAX_AGE_MS:
            return h[1], None
        self.heading = None
        return None, (
            "heading expired: "
            + str(age)
            + " ms old at SAMPLE (limit "
            + str(HEADING_MAX_AGE_MS)
            + " ms); this point is in the sensor frame"
        )

    # ------------------------------------------------------------------------------------ sampling

    def sample(self, n, timeout_ms, point_seq, rot=None):
        """n beacons per expected anchor and n magnetometer samples, or what came within timeout_ms."""
        board = self.board
        expected = self.cfg["anchors"]
        samples = {}
        for a in expected:
            samples[a] = []
        raw = []
        missing = len(expected)
        # What the ESP-NOW ring holds was heard before this command (it keeps the oldest packets and drops
        # new ones once full, so an idle node's ring holds the previous point's beacons): drop it.
        board.drain_beacons()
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
            aid = self.gate.accept(got[0], got[2])
            if aid is None or aid not in samples:
                continue
            s = samples[aid]
            if len(s) < n:
                s.append(got[1])
                if len(s) == n:
                    missing -= 1
        return {
            "point_seq": point_seq,
            "t_ms": board.ticks_diff(board.ticks_ms(), t0),
            "anchors": [sampling.anchor_record(a, samples[a]) for a in expected],
            "mag": sampling.mag_record(raw, mag.gain, self.cal, rot) if mag is not None else None,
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
        if node.pos.active():
            node.poll(0)
            node.pos.tick()
        else:
            node.poll()
