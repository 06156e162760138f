"""The mobile node's rarely used commands, loaded for the call and let go after (mobile.Mobile.rare):
SET_CONFIG's checks, MAG_STREAM, SET_CALIBRATION and loading calib.json at boot, the STATUS reply, and
resuming the positioning settings at boot (positioning.py keeps them: every POSITION_MODE may). The encoders
of the STATUS and MAGRAW messages (wirestatus) come and go with it.

Resident, their bytecode would hold about 2.5 KB of the heap a model needs (docs/hardware.md, "A node that
never stops"); loaded from flash when one comes, it costs a few milliseconds.
"""

import gc
import json
import os
import struct
from binascii import hexlify, unhexlify

import hmc5883l
import mobile
import positioning
import sampling
import wire
import wirestatus

MAG_STREAM_MAX_INTERVAL_MS = 1000  # MAG_STREAM's interval_ms limit: a stream keeps the node busy


def status(node):
    """The STATUS message's payload: the health counters, the link's and what the node cannot do now."""
    c = node.health.counters
    c["frames_bad"] = node.deframer.frames_bad
    c["positioning"] = 1 if node.pos.active() else 0
    c["model_loaded"] = 0 if node.pos.model is None else 1
    c["mag_present"] = 0 if node.mag is None else 1
    gc.collect()
    c["heap_free"] = gc.mem_free()
    c.update(node.gate.counts())  # beacon_auth and what the beacon check let through or dropped
    why = []
    for problem in (node.pos.why_off(), node.mag_error, node.cal_error, node.health.note):
        if problem:
            why.append(problem)
    return wirestatus.pack_status({"counters": c, "note": "; ".join(why)})


def set_config(node, seq, text):
    """Change samples, anchor_timeout_ms or anchors; every value checked first (docs/protocol.md)."""
    try:
        changes = json.loads(text)
    except ValueError:
        changes = None
    if type(changes) is not dict:
        return node.error(seq, wire.BAD_ARGUMENT, "SET_CONFIG needs a JSON object, got " + text[:60])
    new = dict(node.cfg)
    for key in changes:
        if key not in ("samples", "anchor_timeout_ms", "anchors"):
            return node.error(seq, wire.BAD_ARGUMENT, "SET_CONFIG cannot change " + str(key)[:40])
        new[key] = changes[key]
    import boardcfg  # SET_CONFIG's alone (3.7 KB of code): the other calls load without it

    try:
        new = boardcfg.validate(new)  # the board.json rules: types, ranges, distinct anchor ids
        if len(new["anchors"]) > wire.MAX_ANCHORS or new["samples"] > wire.MAX_SAMPLES:
            raise ValueError(
                "a FINGERPRINT holds at most "
                + str(wire.MAX_ANCHORS)
                + " anchors and "
                + str(wire.MAX_SAMPLES)
                + " samples"
            )
    except ValueError as e:
        return node.error(seq, wire.BAD_ARGUMENT, "SET_CONFIG refused: " + str(e))
    if node.pos.model is not None:
        try:
            node.pos.model.check(new["anchors"], node.mag is not None)
        except ValueError as e:
            return node.error(seq, wire.MODEL_MISMATCH, "SET_CONFIG refused, the model: " + str(e))
    for key in changes:
        node.cfg[key] = new[key]
    if node.pos.active():
        node.pos.reset_windows()  # windows of the new anchors and sample count
    node.ack(seq)


def mag_stream(node, seq, n, interval_ms):
    """Raw magnetometer samples for a calibration dance, one MAGRAW frame each.

    A read that fails is tried again (the failure counted); a sensor that fails for longer than
    mobile.MAG_OUTAGE_MS ends the stream early, with a LOG error."""
    if interval_ms > MAG_STREAM_MAX_INTERVAL_MS:
        return node.error(
            seq,
            wire.BAD_ARGUMENT,
            "MAG_STREAM interval_ms must be 0.."
            + str(MAG_STREAM_MAX_INTERVAL_MS)
            + ", got "
            + str(interval_ms),
        )
    if node.mag is None:
        return node.error(seq, wire.SENSOR_FAILURE, node.mag_error or "no magnetometer")
    node.ack(seq)
    board = node.board
    for i in range(n):
        board.feed()
        while True:
            try:
                raw = node.mag.read_raw()
                break
            except OSError as e:
                down = node.mag_failed(e)
                if board.ticks_diff(board.ticks_ms(), down[0]) > mobile.MAG_OUTAGE_MS:
                    return node.log(
                        wire.LOG_ERROR, "MAG_STREAM ended after " + str(i) + " samples: " + down[2]
                    )
                board.sleep_ms(5)
        node.mag_ok()
        over = hmc5883l.overflowed(raw)
        msg = {"index": i, "gain": node.mag.gain, "raw": raw, "overflow": over}
        node.send(wire.MAGRAW, wirestatus.pack_magraw(msg))
        if interval_ms:
            board.sleep_ms(interval_ms)


def resume(node):
    """At boot: positioning as it was before the reset (positioning.SETTINGS_PATH), if the model allows it."""
    pos = node.pos
    try:
        with open(positioning.SETTINGS_PATH) as f:
            doc = json.loads(f.read())
        rate = doc["rate_dhz"]
        text = doc["text"]
        fps = doc["fingerprints"]
        flt = doc.get("filter", False)
        if type(rate) is not int or not 0 <= rate <= positioning.MAX_RATE_DHZ or type(text) is not bool:
            raise ValueError("rate_dhz " + repr(rate) + ", text " + repr(text))
        if type(fps) is not bool or type(flt) is not bool:
            raise ValueError("fingerprints " + repr(fps) + ", filter " + repr(flt))
    except OSError:
        return  # never set: positioning stays off until a POSITION_MODE
    except (ValueError, KeyError, TypeError) as e:
        pos.resume_error = positioning.SETTINGS_PATH + " refused (" + str(e) + "): positioning off"
        pos.node.log(wire.LOG_WARNING, pos.resume_error)
        return
    pos._saved = doc
    if not rate:
        return
    if pos.model is None:
        pos.resume_error = "positioning not resumed: " + (pos.model_error or "no model deployed")
        pos.node.log(wire.LOG_WARNING, pos.resume_error)
        return
    why = pos._prepare_filter() if flt else None
    if why:
        flt = False
        node.log(wire.LOG_WARNING, "positioning resumed without its filter: " + why)
    pos.start(rate, text, fps, flt)
    pos.node.log(wire.LOG_INFO, "positioning resumed at " + str(rate) + " dHz")


def load_calibration(node):
    """The calibration stored in calib.json, if any; a damaged file is reported at HELLO and ignored."""
    try:
        with open(mobile.CALIB_PATH) as f:
            text = f.read()
    except OSError:
        return  # none stored: uncalibrated
    try:
        raw = unhexlify(json.loads(text)["f32"])
        if len(raw) != 4 * 12:
            raise ValueError("f32 holds " + str(len(raw)) + " bytes, not 48")
        v = struct.unpack("<12f", raw)
        node.cal = sampling.calibration(v[:9], v[9:])
    except Exception as e:  # whatever the file holds, the node boots (and says why it is uncalibrated)
        node.cal_error = mobile.CALIB_PATH + " refused (" + str(e) + "); the node runs uncalibrated"


def set_calibration(node, seq, m, b_ut):
    if m is None:
        try:
            os.remove(mobile.CALIB_PATH)
        except OSError:
            pass  # there was none
        node.cal = None
        node.cal_error = None
        return node.ack(seq)
    if node.mag is None:
        return node.error(seq, wire.SENSOR_FAILURE, node.mag_error or "no magnetometer to calibrate")
    try:
        cal = sampling.calibration(m, b_ut)
    except ValueError as e:
        return node.error(seq, wire.BAD_ARGUMENT, "SET_CALIBRATION refused: " + str(e))
    f32 = struct.pack("<12f", *(tuple(m) + tuple(b_ut)))
    doc = {"schema": 1, "f32": hexlify(f32).decode(), "m": list(m), "b_ut": list(b_ut)}
    tmp = mobile.CALIB_PATH + ".new"
    try:
        with open(tmp, "w") as f:
            node.board.flash_write(f, json.dumps(doc))
        try:
            os.rename(tmp, mobile.CALIB_PATH)
        except OSError:  # a filesystem that will not rename over an existing file
            os.remove(mobile.CALIB_PATH)
            os.rename(tmp, mobile.CALIB_PATH)
    except OSError as e:
        return node.error(seq, wire.SENSOR_FAILURE, "cannot write " + mobile.CALIB_PATH + ": " + str(e))
    node.cal = cal
    node.cal_error = None
    node.ack(seq)
