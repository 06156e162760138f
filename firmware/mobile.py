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

import sys

import beacon
import beaconauth
import health
import hmc5883l
import positioning
import sampling
import wire

CALIB_PATH = "calib.json"  # relative: "/" on the board, the unix port's cwd stands in for it
COUNTERS_PATH = "counters.json"  # the STATUS counters kept across a reset (health.py)
MAG_OUTAGE_MS = 500  # the magnetometer failing this long is an outage (reported), not a stray I2C error
HEADING_MAX_AGE_MS = 2000  # a heading older than this when it arrives or when a SAMPLE starts is not used
_MAG_RATE = hmc5883l.RATE_75HZ  # 10 samples in 133 ms, within the 200 ms that 10 beacons at 50 Hz take
_CMD_STREAM = 14  # wirestream.CMD_STREAM: that module and streaming.py are loaded by the first STREAM
_WHILE_STREAMING = (_CMD_STREAM, wire.CMD_STATUS, wire.CMD_HELLO_REQUEST)  # what a streaming node takes
_CMD_SCAN = 15  # wirescan.CMD_SCAN: scancmd.py and wirescan are loaded for each SCAN and let go after


class Mobile:
    def __init__(self, board, cfg, restarts=0):
        self.board = board
        self.cfg = cfg
        self.out = wire.Writer(board.link)  # buffers allocated once, at boot, from an unfragmented heap
        self.deframer = wire.Deframer()
        # Counters for STATUS (any part of the node may add its own: self.health.count(name)).
        self.health = health.Health(COUNTERS_PATH)
        self.health.boot(board.reset_cause())
        self.health.counters["restarts"] = restarts
        self.leave = False  # set by the REPL command: the main loop ends and the REPL has the UART
        self._answered = False  # the command being handled has had its ACK or ERROR
        self.mag_down = None  # [ticks of the first failed read, reported yet] while the sensor fails
        self.mag = None
        self.mag_error = None
        for _ in range(3):  # a stray I2C error at boot must not cost the magnetometer for the whole run
            try:
                self.mag = hmc5883l.HMC5883L(
                    board.i2c,
                    gain=cfg["mag_gain"],
                    averaging=1,
                    rate=_MAG_RATE,
                    sleep_ms=board.sleep_ms,
                    clock_ms=board.ticks_ms,
                    ticks_diff=board.ticks_diff,
                )
                self.mag_error = None
                break
            except OSError as e:
                self.mag_error = str(e.args[-1]) if e.args else "HMC5883L not found"
                self.health.count("i2c_errors")
                board.sleep_ms(10)
        self.cal = None  # (mq, bq): sampling.calibration() of the stored M and b
        self.cal_error = None
        self.heading = None  # (heading_cdeg, (cos, sin), ticks when received, age_ms when received)
        self.load_calibration()
        # Which beacons may be used: signed, fresh and right at a site with a key (beaconauth; counts()).
        self.gate = beaconauth.Gate(_site_key(cfg), board.ticks_diff)
        self.pos = positioning.Positioner(self)
        self.stream = None  # streaming.Streamer while a STREAM runs (docs/protocol.md, "Streaming")

    # ---------------------------------------------------------------------------------------- link

    def send(self, mtype, msg):
        self.out.send(mtype, msg)

    def ack(self, ref_seq):
        self._answered = True
        self.send(wire.ACK, {"ref_seq": ref_seq, "code": wire.OK})

    def log(self, level, text):
        self.send(wire.LOG, {"level": level, "text": text[:200]})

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
        self._answered = True
        if code == wire.BAD_ARGUMENT:
            self.health.count("bad_arguments")
        self.send(wire.ERROR, {"ref_seq": ref_seq, "code": code, "text": text[:200]})

    def fault(self, e):
        """Count an exception, say so in a LOG error (at most one a second for the same one); its text."""
        text = self.health.fault(e)
        self.health.note = "last fault: " + text
        try:
            if self.health.should_log(self.board.ticks_ms(), self.board.ticks_diff, text):
                self.log(wire.LOG_ERROR, text)
        except Exception:  # the link itself failing (a MemoryError again): the counter has it
            pass
        return text

    def rare(self, name, *args):
        """nodecmd.<name>(self, *args): rarely used code, loaded for the call and let go after (its
        bytecode would otherwise hold heap a model needs)."""
        loaded = list(sys.modules)
        import nodecmd

        try:
            return getattr(nodecmd, name)(self, *args)
        finally:
            for m in list(sys.modules):  # nodecmd, and what it brought in (boardcfg)
                if m not in loaded:
                    del sys.modules[m]
            sys.modules.pop("boardcfg", None)  # SET_CONFIG's checks: let go with it

    def poll(self, wait_ms=10):
        """Handle the commands that have arrived (waiting up to wait_ms for some)."""
        link = self.board.link
        if not link.wait(wait_ms):
            return
        bad = self.deframer.frames_bad
        for mtype, seq, msg in self.deframer.feed(link.read()):
            if mtype == wire.COMMAND:
                self._answered = False
                try:
                    self.command(seq, msg)
                except Exception as e:  # whatever went wrong, the node answers and goes on
                    text = self.fault(e)
                    if not self._answered:
                        self.error(seq, wire.INTERNAL, "command " + str(msg.get("cmd")) + " failed: " + text)
            else:
                self.error(seq, wire.UNKNOWN_COMMAND, "the mobile node takes COMMAND frames only")
        if self.deframer.frames_bad != bad:
            self.error(0, wire.BAD_FRAME, "dropped a corrupt frame: " + str(self.deframer.last_error))

    def command(self, seq, msg):
        cmd = msg["cmd"]
        # Every COMMAND gets exactly one ACK or ERROR quoting its seq; the data follow the ACK.
        if self.stream is not None and cmd not in _WHILE_STREAMING:
            self.error(
                seq, wire.BUSY, "command " + str(cmd) + " refused: the node is streaming (STREAM 0 first)"
            )
        elif cmd == _CMD_STREAM:
            self.stream_command(seq, msg.get("data", b""))
        elif cmd == _CMD_SCAN:
            self.scan_command(seq, msg.get("data", b""))
        elif cmd == wire.CMD_SAMPLE:
            rot, expired = self.fresh_heading()
            self.ack(seq)
            fp = self.sample(msg["n_samples"], msg["timeout_ms"], msg["point_seq"], rot)
            self.send(wire.FINGERPRINT, fp)
            if expired:
                self.send(wire.LOG, {"level": wire.LOG_WARNING, "text": expired})
        elif cmd == wire.CMD_HELLO_REQUEST:
            self.ack(seq)
            self.hello()
        elif cmd == wire.CMD_STATUS:
            self.ack(seq)
            self.send(wire.STATUS, self.rare("status"))  # the payload, packed by wirestatus
        elif cmd == wire.CMD_REPL:
            self.ack(seq)
            self.leave = True
        elif cmd == wire.CMD_SET_CONFIG:
            self.rare("set_config", seq, msg["json"])
        elif cmd == wire.CMD_MAG_STREAM:
            self.rare("mag_stream", seq, msg["n"], msg["interval_ms"])
        elif cmd == wire.CMD_SET_CALIBRATION:
            self.rare("set_calibration", seq, msg["m"], msg["b_ut"])
        elif cmd == wire.CMD_SET_HEADING:
            self.set_heading(seq, msg["heading_cdeg"], msg["age_ms"])
        elif not self.pos.command(seq, cmd, msg.get("data", b"")):
            self.error(
                seq, wire.NOT_SUPPORTED, "command " + str(cmd) + " is not supported by " + wire.FW_VERSION
            )

    def stream_command(self, seq, data):
        """STREAM: streaming.Streamer, made at the first and let go (its modules too) when it stops."""
        if self.stream is None:
            import streaming

            self.stream = streaming.Streamer(self)
        self.stream.command(seq, data)
        if not self.stream.active():
            self.stream = None
            for name in ("streaming", "wirestream"):
                sys.modules.pop(name, None)

    def scan_command(self, seq, data):
        """SCAN (scancmd.scan): the command's module and wirescan are loaded for the call, let go after."""
        import scancmd

        try:
            scancmd.scan(self, seq, data)
        finally:
            for name in ("scancmd", "wirescan"):
                sys.modules.pop(name, None)

    # -------------------------------------------------------------------------- calibration, heading

    def load_calibration(self):
        """The calibration stored in calib.json, if any; a damaged file is reported at HELLO and ignored."""
        self.rare("load_calibration")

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
        self.drain_beacons()
        t0 = board.ticks_ms()
        mag = self.mag
        need_mag = mag is not None
        while True:
            board.feed()  # a SAMPLE may take up to 65 s: the watchdog is fed while it runs
            if need_mag:
                r = self.mag_poll()
                if r is not None:
                    raw.append(r)
                    need_mag = len(raw) < n
            elapsed = board.ticks_diff(board.ticks_ms(), t0)
            if (missing == 0 and not need_mag) or elapsed >= timeout_ms:
                break
            if missing == 0:
                board.sleep_ms(2)
                continue
            got = self.recv_beacon(min(5, timeout_ms - elapsed))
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

    # ------------------------------------------------------------------------- faults of the hardware

    def mag_poll(self):
        """A new magnetometer reading, or None: none ready yet, or the sensor failed (counted, reported)."""
        mag = self.mag
        if mag is None:
            return None
        try:
            if not mag.ready():
                return None
            raw = mag.read_raw()
        except OSError as e:
            self.mag_failed(e)
            return None
        self.mag_ok()
        return raw

    def mag_failed(self, e):
        """A failed I2C transfer: counted; one that lasts MAG_OUTAGE_MS is an outage, said in a LOG.
        Returns [ticks of the first failure, outage reported, its text]."""
        self.health.count("i2c_errors")
        now = self.board.ticks_ms()
        down = self.mag_down
        if down is None:
            down = self.mag_down = [now, False, "OSError: " + str(e)]
        elif not down[1] and self.board.ticks_diff(now, down[0]) >= MAG_OUTAGE_MS:
            down[1] = True
            self.health.count("mag_outages")
            self.log(
                wire.LOG_WARNING, "magnetometer not answering for " + str(MAG_OUTAGE_MS) + " ms: " + down[2]
            )
        return down

    def mag_ok(self):
        down = self.mag_down
        if down is not None:
            self.mag_down = None
            if down[1]:
                ms = self.board.ticks_diff(self.board.ticks_ms(), down[0])
                self.log(wire.LOG_INFO, "magnetometer answers again after " + str(ms) + " ms")

    def recv_beacon(self, timeout_ms):
        """board.recv_beacon, with a radio error (ESP_ERR_ESPNOW_NO_MEM and the like) counted as nothing heard."""
        try:
            return self.board.recv_beacon(timeout_ms)
        except OSError as e:
            self.health.count("radio_errors")
            self.fault(e)
            return None

    def drain_beacons(self):
        try:
            self.board.drain_beacons()
        except OSError as e:
            self.health.count("radio_errors")
            self.fault(e)


def _site_key(cfg):
    """The site key of board.json (boardcfg.site_key), boardcfg let go after: main.py lets it go at boot."""
    import boardcfg

    try:
        return boardcfg.site_key(cfg)
    finally:
        del sys.modules["boardcfg"]


def run(board, cfg, restarts=0):
    """The node's main loop; returns only for the REPL command. Every exception is counted, reported in a
    LOG error and survived; the watchdog is fed once a turn (docs/hardware.md, "A node that never stops")."""
    board.link.write(b"\x00")  # ends whatever noise the line carried before us (docs/protocol.md)
    node = Mobile(board, cfg, restarts)
    node.hello()
    node.pos.resume()
    while not node.leave:
        board.feed()
        try:
            if node.stream is not None:
                node.poll(0)
                if node.stream is not None:  # not stopped by the command just handled
                    node.stream.tick()
            elif node.pos.active():
                node.poll(0)
                node.pos.tick()
            else:
                node.poll()
        except Exception as e:
            node.fault(e)
    board.release()  # the REPL: Ctrl-C works again, the watchdog is no longer the loop's to feed
