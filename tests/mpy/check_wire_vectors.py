"""Check the golden wire vectors with whatever interpreter runs this: MicroPython's unix port or CPython.

    MICROPYPATH=firmware/lib micropython tests/mpy/check_wire_vectors.py tests/vectors/wire.json
    PYTHONPATH=firmware/lib python tests/mpy/check_wire_vectors.py tests/vectors/wire.json

Prints `interpreter: NAME`, then one line per vector (`kind name ok digest` or `kind name FAIL why`), then a
summary line; exits 1 if anything failed. The digest is the CRC-32 of a canonical rendering of what this
interpreter computed, so tests/test_wire.py can also demand that the two interpreters print the same lines.
Only modules both interpreters have (io, json, binascii, sys) and the firmware's top-level wire (with wirehost) and sampling.
"""

import io
import json
import sys
from binascii import crc32

import sampling
import wire
import wirehost  # noqa: F401 - the host's half of the codec, added to wire's tables


def from_json(v):
    """JSON -> codec values: {"hex": ...} becomes bytes."""
    if isinstance(v, dict):
        if len(v) == 1 and "hex" in v:
            return bytes.fromhex(v["hex"])
        return {k: from_json(x) for k, x in v.items()}
    if isinstance(v, list):
        return [from_json(x) for x in v]
    return v


def to_json(v):
    """Codec values -> JSON: bytes become {"hex": ...}, tuples become lists."""
    if isinstance(v, (bytes, bytearray)):
        return {"hex": bytes(v).hex()}
    if isinstance(v, dict):
        return {k: to_json(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [to_json(x) for x in v]
    return v


def same(a, b):
    """Deep equality that also demands equal types: True is not 1, a list is not a tuple."""
    if type(a) is not type(b):
        return False
    if isinstance(a, dict):
        if sorted(a.keys()) != sorted(b.keys()):
            return False
        for k in a:
            if not same(a[k], b[k]):
                return False
        return True
    if isinstance(a, list):
        if len(a) != len(b):
            return False
        for i in range(len(a)):
            if not same(a[i], b[i]):
                return False
        return True
    return a == b


def canon(v):
    """One rendering both interpreters agree on (dict order and str repr differ between them)."""
    if isinstance(v, dict):
        return "{" + ",".join(canon(k) + ":" + canon(v[k]) for k in sorted(v.keys())) + "}"
    if isinstance(v, (list, tuple)):
        return "[" + ",".join(canon(x) for x in v) + "]"
    if isinstance(v, str):
        return "s" + v.encode("utf-8").hex()
    if isinstance(v, (bytes, bytearray)):
        return "b" + bytes(v).hex()
    if v is None:
        return "null"
    if v is True:
        return "true"
    if v is False:
        return "false"
    return str(v)


def digest(v):
    return "{:08x}".format(crc32(canon(v).encode("utf-8")) & 0xFFFFFFFF)


class Report:
    def __init__(self):
        self.failures = 0
        self.counts = {}

    def line(self, kind, name, problem, value):
        self.counts[kind] = self.counts.get(kind, 0) + 1
        if problem:
            self.failures += 1
            print(kind, name, "FAIL", problem)
        else:
            print(kind, name, "ok", digest(value))


def check_message(v, rep):
    fields = from_json(v["fields"])
    want = from_json(v.get("decoded", v["fields"]))
    try:
        frame = wire.encode(v["type"], v["seq"], fields)
    except Exception as e:
        rep.line("message", v["name"], "encode raised " + repr(e), None)
        return None
    if frame.hex() != v["frame"]:
        rep.line("message", v["name"], "frame differs: " + frame.hex(), None)
        return None
    out = wire.Writer(io.BytesIO(), v["seq"])
    if (
        out.send(v["type"], fields) != v["seq"]
        or out.stream.getvalue() != frame
        or out.bytes_sent != len(frame)
    ):
        rep.line("message", v["name"], "Writer.send() differs from encode()", None)
        return None
    d = wire.Deframer()
    got = d.feed(frame)
    if len(got) != 1 or d.frames_ok != 1 or d.frames_bad != 0:
        rep.line(
            "message", v["name"], "deframer gave " + str(len(got)) + " messages, " + str(d.last_error), None
        )
        return None
    mtype, seq, msg = got[0]
    if mtype != v["type"] or seq != v["seq"] or not same(to_json(msg), to_json(want)):
        rep.line("message", v["name"], "decoded differs: " + canon(msg), None)
        return None
    rep.line("message", v["name"], None, [frame, msg])
    return got[0]


def _feed_counts(d, stream, step):
    got = []
    if step:
        for i in range(0, len(stream), step):
            got.extend(d.feed(stream[i : i + step]))
    else:
        got = d.feed(stream)
    return got


def check_reject(v, rep):
    stream = bytes.fromhex(v["stream"])
    results = []
    for step in (0, 1, 13):  # all at once, byte by byte, odd chunks: the same outcome
        d = wire.Deframer()
        try:
            got = _feed_counts(d, stream, step)
        except Exception as e:
            rep.line("reject", v["name"], "feed raised " + repr(e), None)
            return
        stats = d.stats()
        want = {}
        for k in wire.REJECT_NAMES:
            want[k] = v["rejects"].get(k, 0)
        problem = None
        for k in wire.REJECT_NAMES:
            if stats[k] != want[k]:
                problem = "step " + str(step) + ": " + k + " " + str(stats[k]) + " != " + str(want[k])
        if d.frames_ok != v["frames_ok"] or d.frames_bad != v["frames_bad"]:
            problem = "step " + str(step) + ": frames " + str(d.frames_ok) + "/" + str(d.frames_bad)
        if d.bytes_dropped != v["bytes_dropped"]:
            problem = "step " + str(step) + ": bytes_dropped " + str(d.bytes_dropped)
        if d.peer_version != v["peer_version"]:
            problem = "step " + str(step) + ": peer_version " + str(d.peer_version)
        if not same(to_json([list(m) for m in got]), v["messages"]):
            problem = "step " + str(step) + ": messages differ"
        if problem:
            rep.line("reject", v["name"], problem, None)
            return
        results.append(stats)
    rep.line("reject", v["name"], None, [results[0], d.last_error])


def check_stream(messages, frames, rep):
    """All message frames back to back, fed in chunks of 7 bytes: every message back, in order."""
    stream = b"".join(frames)
    d = wire.Deframer()
    got = _feed_counts(d, stream, 7)
    problem = None
    if d.frames_ok != len(messages) or d.frames_bad != 0:
        problem = "frames " + str(d.frames_ok) + "/" + str(d.frames_bad)
    elif not same(to_json([list(m) for m in got]), to_json([list(m) for m in messages])):
        problem = "messages differ"
    rep.line("stream", "all_messages_7_byte_chunks", problem, [len(stream), d.stats()])


def check_cobs(v, rep):
    data = bytes.fromhex(v["data"])
    enc = wirehost.cobs_encode(data)
    problem = None
    if enc.hex() != v["encoded"]:
        problem = "encoded " + enc.hex()
    elif wirehost.cobs_decode(enc) != data:
        problem = "decode differs"
    rep.line("cobs", v["name"], problem, enc)


def check_rssi(v, rep):
    got = sampling.rssi_stats(v["samples"])
    want = (v["n"], v["mean_ddbm"], v["spread_ddb"])
    rep.line("rssi", v["name"], None if got == want else "got " + canon(got), got)


def check_mag(v, rep):
    raw = [tuple(s) for s in v["raw"]]
    n, mean, spread, overflow = sampling.mag_stats(raw, v["gain"])
    got = to_json([n, mean, spread, overflow])
    want = [v["n"], v["mean_nt"], v["spread_nt"], v["overflow"]]
    rep.line("mag", v["name"], None if same(got, want) else "got " + canon(got), got)


def check_mag_cal(v, rep):
    raw = [tuple(s) for s in v["raw"]]
    try:
        cal = sampling.calibration(v["m"], v["b_ut"])
        h = v["heading_cdeg"]
        rot = None if h is None else sampling.cos_sin_cdeg(h)
        n, mean, spread, overflow = sampling.mag_stats(raw, v["gain"], cal, rot)
    except Exception as e:
        rep.line("mag_cal", v["name"], "raised " + repr(e), None)
        return
    got = to_json([n, mean, spread, overflow])
    want = [v["n"], v["mean_nt"], v["spread_nt"], v["overflow"]]
    rep.line("mag_cal", v["name"], None if same(got, want) else "got " + canon(got), [got, cal])


def check_heading(v, rep):
    got = sampling.cos_sin_cdeg(v["heading_cdeg"])
    want = (v["cos_q30"], v["sin_q30"])
    rep.line("heading", v["name"], None if got == want else "got " + canon(got), got)


def main(path):
    with open(path) as f:
        doc = json.load(f)
    print("interpreter:", sys.implementation.name)
    rep = Report()
    if doc["protocol_version"] != wire.VERSION:
        rep.line("version", "protocol_version", "vectors for " + str(doc["protocol_version"]), None)
    messages = []
    frames = []
    for v in doc["messages"]:
        m = check_message(v, rep)
        if m is not None:
            messages.append(m)
            frames.append(bytes.fromhex(v["frame"]))
    check_stream(messages, frames, rep)
    for v in doc["rejects"]:
        check_reject(v, rep)
    for v in doc["cobs"]:
        check_cobs(v, rep)
    for v in doc["rssi_stats"]:
        check_rssi(v, rep)
    for v in doc["mag_stats"]:
        check_mag(v, rep)
    for v in doc["mag_cal_stats"]:
        check_mag_cal(v, rep)
    for v in doc["heading"]:
        check_heading(v, rep)
    names = sorted(rep.counts.keys())
    print("summary", " ".join(k + "=" + str(rep.counts[k]) for k in names), "failures=" + str(rep.failures))
    return 1 if rep.failures else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
