"""Positioning mode of the mobile node: the model on the board, positions to the host and the robot.

Rolling windows hold the last n beacons of each anchor (none older than anchor_timeout_ms, so a moving robot
does not average in where it was) and the last n magnetometer samples; at the set rate
the node averages them exactly as a FINGERPRINT is averaged (sampling.rssi_stats / mag_stats, with the
calibration and a fresh heading applied as in a survey), builds the feature vector with the host's own
definition (features.vector), runs the int8 model (mlpq; the viper path on MicroPython) and sends a
POSITION frame and, on the robot's UART, a `$MFPOS` line (docs/protocol.md, "Positions").

A new model arrives over the link (MODEL_BEGIN, MODEL_CHUNK, MODEL_COMMIT): it is checked (CRC, version,
anchors, magnetometer) before it replaces the running one, and written to the board's flash as model.mfq
through a temporary file, so a refused or interrupted upload leaves the previous model running.
"""

import os
import sys
from binascii import crc32

import features
import mlpq
import sampling
import wire
import wirepos

MODEL_PATH = "model.mfq"

FLAG_ANCHOR_MISSING = 1
FLAG_NO_MAG = 2
FLAG_HEADING_STALE = 4
FLAG_WINDOW_FILLING = 8


def _model_class():
    if sys.implementation.name == "micropython":
        import mlpq_fast

        return mlpq_fast.FastModel
    return mlpq.Model


def nmea_line(fields):
    """`$MFPOS,...*HH` with the NMEA checksum (XOR of the characters between $ and *)."""
    body = "MFPOS," + ",".join(fields)
    x = 0
    for ch in body:
        x ^= ord(ch)
    return "$" + body + "*" + f"{x:02X}" + "\r\n"


class Positioner:
    def __init__(self, node):
        self.node = node
        self.model = None
        self.model_error = None
        self.rate_dhz = 0
        self.text = True
        self.seq = 0
        self.due = 0
        self.upload = None  # [size, crc, bytearray] while a MODEL_BEGIN .. MODEL_COMMIT is in progress
        self.reset_windows()
        try:
            with open(MODEL_PATH, "rb") as f:
                self.install(f.read())
        except OSError:
            pass  # no model yet
        except ValueError as e:
            self.model_error = "stored model not used: " + str(e)

    def reset_windows(self):
        self.win = {}
        for a in self.node.cfg["anchors"]:
            self.win[a] = []
        self.mag_win = []

    def install(self, data):
        """Parse and check an artifact against this board; ValueError names the mismatch."""
        m = _model_class()(data)
        m.check(self.node.cfg["anchors"], self.node.mag is not None)
        self.model = m

    # ------------------------------------------------------------------------------------ commands

    def command(self, seq, cmd, data):
        """Handle a positioning COMMAND (wirepos); False when cmd is not one of them."""
        if cmd not in (
            wirepos.CMD_MODEL_BEGIN,
            wirepos.CMD_MODEL_CHUNK,
            wirepos.CMD_MODEL_COMMIT,
            wirepos.CMD_POSITION_MODE,
        ):
            return False
        try:
            a = wirepos.unpack_command(cmd, data)
        except ValueError as e:
            self.node.error(seq, wire.BAD_ARGUMENT, str(e))
            return True
        if cmd == wirepos.CMD_MODEL_BEGIN:
            self.begin(seq, a["size"], a["crc"])
        elif cmd == wirepos.CMD_MODEL_CHUNK:
            self.chunk(seq, a["offset"], a["data"])
        elif cmd == wirepos.CMD_MODEL_COMMIT:
            self.commit(seq)
        else:
            self.mode(seq, a["rate_dhz"], a["text"])
        return True

    def begin(self, seq, size, crc):
        if size <= 0 or size > mlpq.MAX_BYTES:
            return self.node.error(seq, wire.BAD_ARGUMENT, "model of " + str(size) + " bytes refused")
        self.upload = [size, crc, bytearray(size)]
        self.node.ack(seq)

    def chunk(self, seq, offset, data):
        up = self.upload
        if up is None or offset + len(data) > up[0]:
            return self.node.error(seq, wire.BAD_ARGUMENT, "MODEL_CHUNK outside the announced model")
        up[2][offset : offset + len(data)] = data
        self.node.ack(seq)

    def commit(self, seq):
        up = self.upload
        self.upload = None
        if up is None:
            return self.node.error(seq, wire.BAD_ARGUMENT, "MODEL_COMMIT without MODEL_BEGIN")
        data = up[2]  # no copy: the board's heap holds the upload, the new model and the previous one
        if crc32(data) & 0xFFFFFFFF != up[1]:
            return self.node.error(
                seq, wire.BAD_FRAME, "model transfer corrupted (CRC mismatch); previous model kept"
            )
        previous = self.model
        try:
            self.install(data)
        except ValueError as e:
            self.model = previous
            return self.node.error(seq, wire.MODEL_MISMATCH, str(e) + "; previous model kept")
        with open(MODEL_PATH + ".tmp", "wb") as f:
            f.write(data)
        os.rename(MODEL_PATH + ".tmp", MODEL_PATH)
        self.model_error = None
        self.node.ack(seq)

    def mode(self, seq, rate_dhz, text):
        if rate_dhz and self.model is None:
            return self.node.error(seq, wire.MODEL_MISMATCH, self.model_error or "no model deployed")
        self.rate_dhz = rate_dhz
        self.text = text
        self.due = self.node.board.ticks_ms()
        self.node.ack(seq)

    # --------------------------------------------------------------------------------- the loop

    def active(self):
        return self.rate_dhz > 0 and self.model is not None

    def tick(self):
        """Read what the radio and the sensor have, and send a position when one is due."""
        node, board = self.node, self.node.board
        n = node.cfg["samples"]
        mag = node.mag
        if mag is not None and mag.ready():
            self.mag_win.append(mag.read_raw())
            if len(self.mag_win) > n:
                self.mag_win.pop(0)
        got = board.recv_beacon(5)
        if got is not None:
            from beacon import unpack

            b = unpack(got[0])
            if b is not None and b[0] in self.win:
                w = self.win[b[0]]
                w.append((board.ticks_ms(), got[1]))
                if len(w) > n:
                    w.pop(0)
        if board.ticks_diff(board.ticks_ms(), self.due) >= 0:
            self.due = board.ticks_ms() + 10000 // self.rate_dhz
            self.emit()

    def emit(self):
        node, model = self.node, self.model
        if model is None:
            return
        n = node.cfg["samples"]
        flags = 0
        rssi = []
        now = node.board.ticks_ms()
        horizon = node.cfg["anchor_timeout_ms"]
        for a in node.cfg["anchors"]:
            # A sample older than the horizon was heard somewhere else by a moving robot: it goes.
            w = self.win[a]
            while w and node.board.ticks_diff(now, w[0][0]) > horizon:
                w.pop(0)
            w = [v for _, v in w]
            if not w:
                flags |= FLAG_ANCHOR_MISSING
                rssi.append(None)
            else:
                if len(w) < n:
                    flags |= FLAG_WINDOW_FILLING
                mean = sampling.rssi_stats(w)[1]
                rssi.append(None if mean is None else mean / 10.0)
        mag_ut = None
        uses_mag = model.feature_set != "rssi"
        if uses_mag and node.mag is not None and self.mag_win:
            rot, stale = node.fresh_heading()
            if stale and model.feature_set.endswith("bxbybz"):
                flags |= FLAG_HEADING_STALE
            k, mean, _, _ = sampling.mag_stats(self.mag_win, node.mag.gain, node.cal, rot)
            if k and mean is not None:
                mag_ut = (mean[0] / 1000.0, mean[1] / 1000.0, mean[2] / 1000.0)
            if len(self.mag_win) < n:
                flags |= FLAG_WINDOW_FILLING
        if uses_mag and mag_ut is None:
            flags |= FLAG_NO_MAG
            return  # without the field the model's input is undefined: no position rather than a wrong one
        x, y = model.predict(features.vector(model.feature_set, rssi, mag_ut, model.floor_dbm))
        missing = 0
        for v in rssi:
            if v is None:
                missing += 1
        grow = 1.0 + missing  # a rough inflation: each anchor not heard widens the uncertainty
        cov = (model.cov[0] * grow, model.cov[1] * grow, model.cov[2] * grow)
        t = node.board.ticks_ms() & 0xFFFFFFFF
        payload = wirepos.pack_position(
            {"seq": self.seq, "t_ms": t, "x_m": x, "y_m": y, "cov": cov, "flags": flags, "missing": missing}
        )
        node.send(wire.POSITION, payload)
        if self.text and node.board.robot_uart is not None:
            node.board.robot_uart.write(
                nmea_line(
                    (
                        str(self.seq),
                        str(t),
                        f"{x:.3f}",
                        f"{y:.3f}",
                        f"{cov[0]:.4f}",
                        f"{cov[1]:.4f}",
                        f"{cov[2]:.4f}",
                        str(flags),
                    )
                ).encode()
            )
        self.seq = (self.seq + 1) & 0xFFFFFFFF
