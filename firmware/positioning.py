"""Positioning mode of the mobile node: the model on the board, positions to the host and the robot.

The estimate itself is locate.estimate (a pure function of the windows, firmware/lib/locate.py); this module
keeps the I/O around it. Ring buffers hold the last n beacons of each anchor, with their arrival ticks
(none older than anchor_timeout_ms is used, so a moving robot does not average in where it was), and the
last n magnetometer samples. At the set rate the node averages them exactly as a FINGERPRINT is averaged,
runs the int8 model (mlpq; the viper path on MicroPython) and sends a POSITION frame and, on the robot's
UART, a `$MFPOS` line (docs/protocol.md, "Positions"). With the fingerprints flag it first sends the
window's samples as a FINGERPRINT whose point_seq is the POSITION's seq. With the filter flag each fix goes
through the model's tracking filter (track.Tracker), moved by the robot's SET_ODOMETRY between fixes, or,
where none came and the artifact carries the compass's part (version 9), by the node's compass
(trackcompass: the training walks' speed along the heading of the fix's calibrated field). A position model
with the field map's part (version 10) is filtered by its field filter (trackfield), fed each fix's window
field (_field) and the heading the node was given.

A scan model (its inputs the building's Wi-Fi APs: artifact version 8) takes no beacon and no field: each
fix is one Wi-Fi scan (scancmd.fix: about 1.2 s on an ESP32, which the fix rate cannot beat), its inputs by
the model's AP table (scanfeatvec), the model, then the same POSITION and $MFPOS line; with the fingerprints
flag the scan goes first as a SCAN frame whose scan_seq is the POSITION's seq, and the filter flag works as
for any model of its head (docs/scan.md, "Positioning on the node from scans").

A new model arrives over the link (MODEL_BEGIN, MODEL_CHUNK, MODEL_COMMIT) and is written to flash as it
comes (model.mfq.tmp), never held in RAM whole, by modelxfer: imported for the transfer and let go when it
ends. At MODEL_COMMIT the file's size and CRC are checked; then the running model is let go and the new
one is loaded from flash (one model in the heap at a time, so a model that fits the board's budget can
always replace another), checked against the board, and renamed to model.mfq. A refused model (corrupt,
for other anchors, too large for the heap) leaves the previous one running: it is loaded again from
model.mfq.
"""

import gc
import json
import os
import sys

import locate
import mlpq
import wire
import wirepos

MODEL_PATH = "model.mfq"
UPLOAD_PATH = "model.mfq.tmp"
SETTINGS_PATH = "position.json"  # the last POSITION_MODE (rate, flags): resumed at boot
MAX_RATE_DHZ = 500  # 50 fixes a second: the anchors beacon at 50 Hz, a faster fix repeats the last one
_ENOENT = 2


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
        self.fingerprints = False
        self.filtering = False  # POSITION_MODE's MODE_FILTER: each fix through the model's tracking filter
        # track.Tracker: the model's tracking filter, made as the model loads (loaded())
        self.tracker = None
        self.compass = None  # trackcompass.Compass of a model whose artifact has the part (loaded())
        self.scan = None  # scancmd while a scan model is loaded (imported with it: its heap counts with it)
        self.seq = 0
        self.due = 0
        self.upload = None  # [size, crc so far, bytes written, open file] during MODEL_BEGIN .. COMMIT
        self._saved = None  # the settings SETTINGS_PATH holds
        self.resume_error = None
        self.win = locate.Windows(node.cfg["anchors"], node.cfg["samples"])
        self.load_stored()

    def load_stored(self):
        """Load model.mfq, if any; a model the board cannot hold or use is reported at HELLO and in STATUS,
        and the node runs on without positioning (whatever the file holds)."""
        self.model = None
        self._drop_filter()
        gc.collect()
        why = None
        try:
            self.model = self.loaded(MODEL_PATH)
            self.model_error = None
        except OSError as e:
            if e.args and e.args[0] == _ENOENT:
                return  # no model yet
            why = "cannot read it (OSError: " + str(e) + ")"
        except ValueError as e:
            why = str(e)
        except MemoryError:
            self.model = None
            self._drop_filter()
            gc.collect()
            why = "it does not fit this board's heap"
        except Exception as e:  # a file no check foresaw: the node boots all the same
            self.model = None
            why = type(e).__name__ + ": " + str(e)
        if why is not None:
            self.model_error = "stored model not used: " + why
            self.node.health.count("model_load_failures")

    def checked(self, m):
        """m, if the board can feed it; ValueError naming the mismatch (other anchors, no magnetometer)."""
        m.check(self.node.cfg["anchors"], self.node.mag is not None)
        return m

    def loaded(self, path):
        """The model at path, checked, with its tracking filter made beside it: the filter is part of the
        model's heap (the budget counts it), made as the model loads, so that POSITION_MODE can switch it
        on at any time without asking the heap for more. MemoryError when the two do not fit."""
        m = self.checked(mlpq.load(path, _model_class()))
        if m.aps is not None:  # a scan model: its fixes' code comes with it (scanfeatvec: the validation's)
            import scancmd

            self.scan = scancmd
        import track

        f = self._tracker().filter = track.for_model(m)  # None for cells without a grid: prepare() says why
        if f is not None and m.track[10] is not None:  # the artifact's compass part (version 9)
            import trackcompass

            self.compass = trackcompass.of_model(m)
        return m

    def _drop_filter(self):
        """Let go of what the model brought beside it: its filter, its compass's code, a scan model's fixes'."""
        if self.tracker is not None:
            self.tracker.drop()
        self.scan = self.compass = None
        for name in ("scancmd", "scanfeatvec", "wirescan", "trackcompass"):
            sys.modules.pop(name, None)

    def reset_windows(self):
        """Start the windows afresh, and drop what the radio holds: every fix is of beacons heard from now."""
        if len(self.win.anchors) != len(self.node.cfg["anchors"]) or self.win.n != self.node.cfg["samples"]:
            self.win = locate.Windows(self.node.cfg["anchors"], self.node.cfg["samples"])
        else:
            self.win.anchors[:] = self.node.cfg["anchors"]
            self.win.slot.clear()
            for i in range(len(self.win.anchors)):
                self.win.slot[self.win.anchors[i]] = i
        self.win.clear()
        self.node.board.drain_beacons()

    # ------------------------------------------------------------------------------------ commands

    def command(self, seq, cmd, data):
        """Handle a positioning COMMAND (wirepos); False when cmd is not one of them."""
        if cmd not in (
            wirepos.CMD_MODEL_BEGIN,
            wirepos.CMD_MODEL_CHUNK,
            wirepos.CMD_MODEL_COMMIT,
            wirepos.CMD_POSITION_MODE,
            wirepos.CMD_SET_ODOMETRY,
        ):
            return False
        try:
            a = wirepos.unpack_command(cmd, data)
        except ValueError as e:
            self.node.error(seq, wire.BAD_ARGUMENT, str(e))
            return True
        try:
            if cmd == wirepos.CMD_SET_ODOMETRY:
                self.odometry(seq, a)
            elif cmd == wirepos.CMD_POSITION_MODE:
                self.mode(seq, a["rate_dhz"], a["text"], a["fingerprints"], a["filter"])
            elif self.transfer(seq, cmd, a):  # MODEL_COMMIT of a whole, intact file: load it
                self.commit(seq)
        except MemoryError:
            # Out of heap while receiving or loading a model: that model is refused, the previous one kept.
            self.abort_upload()
            sys.modules.pop("modelxfer", None)
            remove(UPLOAD_PATH)
            gc.collect()
            if self.model is None:
                self.load_stored()
            self.node.health.count("model_load_failures")
            if not self.node._answered:
                if cmd in (wirepos.CMD_MODEL_CHUNK, wirepos.CMD_MODEL_COMMIT):
                    why = "out of memory with the uploaded model: refused, previous model kept"
                else:
                    why = "out of memory beside the model"
                self.node.error(seq, wire.MODEL_MISMATCH, why)
        return True

    def abort_upload(self):
        """Close and remove the upload file of a transfer in progress, if any."""
        up, self.upload = self.upload, None
        if up is not None:
            up[3].close()
            remove(UPLOAD_PATH)

    def transfer(self, seq, cmd, a):
        """MODEL_BEGIN, MODEL_CHUNK or MODEL_COMMIT's checks (modelxfer, held while a transfer is open and
        let go when it ends); True for a MODEL_COMMIT whose file is whole and intact, to be loaded."""
        import modelxfer

        try:
            if cmd == wirepos.CMD_MODEL_BEGIN:
                modelxfer.begin(self, seq, a["size"], a["crc"])
            elif cmd == wirepos.CMD_MODEL_CHUNK:
                modelxfer.chunk(self, seq, a["offset"], a["data"])
            else:
                return modelxfer.complete(self, seq)
            return False
        finally:
            if self.upload is None:  # no transfer open: its code goes before a committed model loads
                sys.modules.pop("modelxfer", None)

    def commit(self, seq):
        """MODEL_COMMIT of the checked upload file: the running model let go, the new one loaded and checked
        and renamed to MODEL_PATH; a refused one leaves the previous model running (loaded again)."""
        had = self.model is not None
        self.model = None  # one model in the heap at a time: the new one gets the old one's room
        self._drop_filter()  # its filter too
        gc.collect()
        m = None
        why = ""
        try:
            m = self.loaded(UPLOAD_PATH)
        except ValueError as e:
            why = str(e)
        except MemoryError:
            self._drop_filter()
            why = "the model does not fit this board's heap"
        except Exception as e:  # an artifact no check foresaw: refused like the others
            why = "the model does not load (" + type(e).__name__ + ": " + str(e) + ")"
        if m is None:
            gc.collect()
            remove(UPLOAD_PATH)
            if had:
                self.load_stored()  # first, into the heap the refused one left: the count's dict may grow
            self.node.health.count("model_load_failures")
            return self.node.error(seq, wire.MODEL_MISMATCH, why + "; previous model kept")
        remove(MODEL_PATH)
        os.rename(UPLOAD_PATH, MODEL_PATH)
        self.model = m
        self.model_error = None
        self.node.ack(seq)

    def odometry(self, seq, a):
        """SET_ODOMETRY: the robot's plan-frame displacement since its previous one, summed until the next fix
        (dtheta too: the field filter's turn rule; the filters track the position alone)."""
        if a["age_ms"] > wirepos.ODOMETRY_MAX_AGE_MS:
            return self.node.error(seq, wire.BAD_ARGUMENT, "odometry " + str(a["age_ms"]) + " ms old: stale")
        if self.filtering:
            tr = self._tracker()
            tr.odometry(a["dx_m"], a["dy_m"])
            if self.model is not None and self.model.track[11] is not None and tr.filter is not None:
                tr.filter.turn += a["dtheta_rad"]  # pyright: ignore[reportAttributeAccessIssue]
        self.node.ack(seq)

    def _field(self, rot):
        """The field filter's inputs: the window's calibrated mean field in uT (locate.estimate's, in the plan
        frame with the heading's rotation rot, else the sensor frame's) or None, and the heading (centidegrees)
        where it is in the plan frame, else None (the filter then takes Bz alone)."""
        import features
        import sampling

        node = self.node
        if node.mag is None or not self.win.mag_count:
            return None, None
        mean = sampling.mag_stats(self.win.mag_samples(), node.mag.gain, node.cal, rot)[1]
        return features.microtesla(mean), None if rot is None or node.heading is None else node.heading[0]

    def _tracker(self):
        if self.tracker is None:
            import track

            self.tracker = track.Tracker()
        return self.tracker

    def _prepare_filter(self):
        """The running model's tracking filter made: None, or why there is none (one sentence)."""
        try:
            return self._tracker().prepare(self.model)
        except MemoryError:  # the module's code itself
            return "the tracking filter does not fit this board's heap beside the model"

    def mode(self, seq, rate_dhz, text, fingerprints=False, filtering=False):
        if rate_dhz > MAX_RATE_DHZ:
            return self.node.error(
                seq,
                wire.BAD_ARGUMENT,
                "POSITION_MODE rate_dhz must be 0.." + str(MAX_RATE_DHZ) + " (0.1 Hz), got " + str(rate_dhz),
            )
        if rate_dhz and self.model is None:
            return self.node.error(seq, wire.MODEL_MISMATCH, self.model_error or "no model deployed")
        if filtering and rate_dhz:
            why = self._prepare_filter()
            if why:
                return self.node.error(seq, wire.MODEL_MISMATCH, why)
        self.start(rate_dhz, text, fingerprints, filtering)
        self.save_settings()
        self.node.ack(seq)

    def start(self, rate_dhz, text, fingerprints, filtering=False):
        self.rate_dhz = rate_dhz
        self.text = text
        self.fingerprints = fingerprints
        self.filtering = filtering
        if filtering:
            self._tracker().reset()  # a new track
        if rate_dhz:
            self.reset_windows()
        self.due = self.node.board.ticks_ms()

    # ------------------------------------------------------------------- settings kept across a reset

    def settings(self):
        return {
            "rate_dhz": self.rate_dhz,
            "text": self.text,
            "fingerprints": self.fingerprints,
            "filter": self.filtering,
        }

    def save_settings(self):
        """Keep the settings for a reset in SETTINGS_PATH (write, then rename), if they changed. Resident, as
        every POSITION_MODE may need it: loaded per call, its code found no room on a heap fragmented
        beside a model of the budget's size. Not kept (a full flash, out of heap), the node says so and the
        mode holds: stopping never fails."""
        doc = self.settings()
        if doc == self._saved:
            return
        tmp = SETTINGS_PATH + ".new"
        try:
            with open(tmp, "w") as f:
                self.node.board.flash_write(f, json.dumps(doc))
            remove(SETTINGS_PATH)
            os.rename(tmp, SETTINGS_PATH)
            self._saved = doc
            return
        except OSError as e:
            why = "OSError: " + str(e)
        except MemoryError:
            why = "out of memory"
        gc.collect()
        self.node.health.count("flash_errors")
        self.node.log(wire.LOG_WARNING, "positioning settings not kept: " + why)

    def resume(self):
        """At boot: positioning as it was before the reset (SETTINGS_PATH), if the model allows it."""
        self.node.rare("resume")

    def why_off(self):
        """Why the node does not position, when it was asked to (or has a model it cannot use), else None."""
        if self.model_error:
            return self.model_error
        return self.resume_error

    # --------------------------------------------------------------------------------- the loop

    def active(self):
        return self.rate_dhz > 0 and self.model is not None

    def tick(self):
        """Read what the radio and the sensor have, and send a position when one is due."""
        if not self.active():
            return  # positioning was switched off by the command just handled
        node, board = self.node, self.node.board
        if self.scan is not None:
            board.sleep_ms(5)  # a scan model hears no beacon: its fix is a scan when one is due
        else:
            r = node.mag_poll()  # a failed read is counted and reported by the node
            if r is not None:
                self.win.add_mag(r)
            got = node.recv_beacon(5)
            if got is not None:
                aid = node.gate.accept(got[0], got[2])  # signed, fresh and right (beaconauth), or dropped
                if aid is not None:
                    self.win.add_beacon(aid, got[1], got[2])
        if board.ticks_diff(board.ticks_ms(), self.due) >= 0:
            # ticks wrap at 2**30 ms: the next deadline is ticks_add()ed to this one, so the rate holds
            self.due = board.ticks_add(self.due, 10000 // self.rate_dhz)
            if board.ticks_diff(board.ticks_ms(), self.due) > 0:
                self.due = board.ticks_ms()  # fell a whole period behind: do not send a burst
            self.emit()

    def emit(self):
        node, model, board = self.node, self.model, self.node.board
        if model is None:
            return
        rot = None  # the heading's rotation of the window's field (none for a scan)
        if self.scan is not None:  # one scan (none of the model's APs heard: no fix)
            fix, now = self.scan.fix(self)
            if fix is None:
                return
        else:
            now = board.ticks_ms()
            horizon = node.cfg["anchor_timeout_ms"]
            gain = node.mag.gain if node.mag is not None else None
            rot, stale = node.fresh_heading()
            fix = locate.estimate(self.win, model, now, horizon, board.ticks_diff, gain, node.cal, rot, stale)
            if fix is None:
                return  # without the field the model's input is undefined: no position rather than a wrong one
            if self.fingerprints:
                fp = locate.record(self.win, now, horizon, board.ticks_diff, self.seq, gain, node.cal, rot)
                node.send(wire.FINGERPRINT, fp)
        x, y, cov, flags, missing = fix
        if self.filtering:  # the filter's position and covariance (FLAG_FILTERED), from this inference
            tr = self._tracker()
            if self.compass is not None:  # its displacement as the fix's odometry, unless one came
                self.compass.feed(tr, self.win, node, now, board.ticks_diff)
            if model.track[11] is not None and tr.filter is not None:  # the field filter: the fix's field
                tr.filter.given(*self._field(rot))  # pyright: ignore[reportAttributeAccessIssue]
            x, y, cov, f = tr.fix(model, x, y, cov, now, board.ticks_diff)
            flags |= f
        t = now & 0xFFFFFFFF
        payload = wirepos.pack_position(
            {"seq": self.seq, "t_ms": t, "x_m": x, "y_m": y, "cov": cov, "flags": flags, "missing": missing}
        )
        node.send(wire.POSITION, payload)
        if self.text and board.robot_uart is not None:
            board.robot_uart.write(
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


def remove(path):
    """os.remove, a missing file no error."""
    try:
        os.remove(path)
    except OSError:
        pass
