"""The wire protocol (docs/protocol.md) against its golden vectors, under CPython and the MicroPython unix port.

tests/vectors/wire.json is the authority: CPython must encode every message to the committed frame and
decode it back field by field, and tests/mpy/check_wire_vectors.py must print the very same lines under
MicroPython, from source and from xtensawin bytecode.
"""

from __future__ import annotations

import binascii
import importlib.util
import json
import math
import os
import re
import subprocess
import sys
from decimal import ROUND_HALF_UP, Decimal, localcontext
from fractions import Fraction
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from magfuse.fw import hmc5883l, sampling, wire, wirehost

ROOT = Path(__file__).resolve().parent.parent
VECTORS_PATH = ROOT / "tests" / "vectors" / "wire.json"
CHECK_SCRIPT = ROOT / "tests" / "mpy" / "check_wire_vectors.py"
FW_FILES = ("wire.py", "sampling.py", "hmc5883l.py")  # sampling imports the HMC5883L units
DOC = json.loads(VECTORS_PATH.read_text(encoding="utf-8"))


def to_json(v):
    if isinstance(v, (bytes, bytearray)):
        return {"hex": bytes(v).hex()}
    if isinstance(v, dict):
        return {k: to_json(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [to_json(x) for x in v]
    return v


def from_json(v):
    if isinstance(v, dict):
        if set(v) == {"hex"}:
            return bytes.fromhex(v["hex"])
        return {k: from_json(x) for k, x in v.items()}
    if isinstance(v, list):
        return [from_json(x) for x in v]
    return v


def strict(v):
    """A comparable form that keeps bool apart from int (True == 1 in Python)."""
    if isinstance(v, dict):
        return {k: strict(x) for k, x in v.items()}
    if isinstance(v, list):
        return [strict(x) for x in v]
    if isinstance(v, bool):
        return ("bool", v)
    return v


def by_name(kind: str):
    return pytest.mark.parametrize("v", DOC[kind], ids=[v["name"] for v in DOC[kind]])


# ------------------------------------------------------------------------------------ golden vectors


def test_vectors_cover_the_protocol():
    types = {v["type"] for v in DOC["messages"]}
    assert types == set(wirehost.TYPE_NAMES), "every message type has a vector"
    assert DOC["protocol_version"] == wire.VERSION
    for k in ("messages", "rejects", "cobs", "rssi_stats", "mag_stats", "mag_cal_stats", "heading"):
        assert len({v["name"] for v in DOC[k]}) == len(DOC[k]), k
    reasons = set()
    for v in DOC["rejects"]:
        reasons.update(v["rejects"])
    assert reasons == set(wire.REJECT_NAMES), "every reject reason has a vector"


@by_name("messages")
def test_message_encodes_to_golden_frame(v):
    assert wire.encode(v["type"], v["seq"], from_json(v["fields"])).hex() == v["frame"]


@by_name("messages")
def test_golden_frame_decodes_to_fields(v):
    frame = bytes.fromhex(v["frame"])
    assert frame[-1] == 0 and 0 not in frame[:-1]
    mtype, seq, msg = wire.decode(frame[:-1])
    assert (mtype, seq) == (v["type"], v["seq"])
    assert strict(to_json(msg)) == strict(v.get("decoded", v["fields"]))


@by_name("rejects")
@pytest.mark.parametrize("step", [0, 1, 5])
def test_reject_vector(v, step):
    stream = bytes.fromhex(v["stream"])
    d = wire.Deframer()
    got = []
    if step:
        for i in range(0, len(stream), step):
            got += d.feed(stream[i : i + step])
    else:
        got = d.feed(stream)
    stats = d.stats()
    assert {k: stats[k] for k in wire.REJECT_NAMES if stats[k]} == v["rejects"]
    assert (d.frames_ok, d.frames_bad, d.bytes_dropped) == (
        v["frames_ok"],
        v["frames_bad"],
        v["bytes_dropped"],
    )
    assert d.peer_version == v["peer_version"]
    assert d.version_mismatches == v["rejects"].get("version", 0)
    assert to_json([list(m) for m in got]) == v["messages"]


@by_name("cobs")
def test_cobs_vector(v):
    data, enc = bytes.fromhex(v["data"]), bytes.fromhex(v["encoded"])
    assert wirehost.cobs_encode(data) == enc
    assert wirehost.cobs_decode(enc) == data
    assert wirehost.cobs_encode(data, True) == enc + b"\x00"


@by_name("rssi_stats")
def test_rssi_vector(v):
    assert sampling.rssi_stats(v["samples"]) == (v["n"], v["mean_ddbm"], v["spread_ddb"])


@by_name("mag_stats")
def test_mag_vector(v):
    n, mean, spread, overflow = sampling.mag_stats([tuple(s) for s in v["raw"]], v["gain"])
    assert [n, list(mean) if mean else None, list(spread), overflow] == [
        v["n"],
        v["mean_nt"],
        v["spread_nt"],
        v["overflow"],
    ]


@by_name("mag_cal_stats")
def test_mag_cal_vector(v):
    cal = sampling.calibration(v["m"], v["b_ut"])
    rot = None if v["heading_cdeg"] is None else sampling.cos_sin_cdeg(v["heading_cdeg"])
    n, mean, spread, overflow = sampling.mag_stats([tuple(s) for s in v["raw"]], v["gain"], cal, rot)
    assert [n, list(mean) if mean else None, list(spread), overflow] == [
        v["n"],
        v["mean_nt"],
        v["spread_nt"],
        v["overflow"],
    ]


@by_name("heading")
def test_heading_vector(v):
    assert sampling.cos_sin_cdeg(v["heading_cdeg"]) == (v["cos_q30"], v["sin_q30"])


def test_generator_reproduces_the_committed_vectors(capsys):
    spec = importlib.util.spec_from_file_location("gen_wire_vectors", ROOT / "tools" / "gen_wire_vectors.py")
    gen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen)
    assert gen.main(["--check"]) == 0, capsys.readouterr().err


def test_worked_example_in_the_spec_is_the_ack_vector():
    spec = (ROOT / "docs" / "protocol.md").read_text(encoding="utf-8")
    ack = next(v for v in DOC["messages"] if v["name"] == "ack_ok")
    assert f"`{ack['frame']}`" in spec
    assert re.search(r"crc32\(`02 04 07 00 03 00 00`\) = 0x2104EE08", spec)
    assert binascii.crc32(bytes.fromhex("02040700030000")) == 0x2104EE08


# ------------------------------------------------------------------------- the MicroPython unix port


def _cpython_check_output() -> list[str]:
    env = dict(os.environ, PYTHONPATH=str(ROOT / "firmware" / "lib"))
    proc = subprocess.run(
        [sys.executable, str(CHECK_SCRIPT), str(VECTORS_PATH)], env=env, capture_output=True, timeout=60
    )
    assert proc.returncode == 0, proc.stdout.decode()[-3000:] + proc.stderr.decode()
    return proc.stdout.decode().splitlines()


def _expected_summary() -> str:
    counts = {
        "cobs": len(DOC["cobs"]),
        "heading": len(DOC["heading"]),
        "mag": len(DOC["mag_stats"]),
        "mag_cal": len(DOC["mag_cal_stats"]),
        "message": len(DOC["messages"]),
        "reject": len(DOC["rejects"]),
        "rssi": len(DOC["rssi_stats"]),
        "stream": 1,
    }
    return "summary " + " ".join(f"{k}={counts[k]}" for k in sorted(counts)) + " failures=0"


def _assert_same_as_cpython(proc, label: str):
    out = proc.stdout.decode().splitlines()
    assert proc.returncode == 0, "\n".join([ln for ln in out if "FAIL" in ln][:20]) + proc.stderr.decode()
    assert out[0] == "interpreter: micropython", label
    assert out[-1] == _expected_summary()
    cpy = _cpython_check_output()
    assert cpy[0] == "interpreter: cpython"
    diff = [(a, b) for a, b in zip(out[1:], cpy[1:], strict=True) if a != b]
    assert not diff, f"{label}: MicroPython and CPython differ: {diff[:5]}"


def test_vectors_under_micropython(run_micropython):
    proc = run_micropython(CHECK_SCRIPT, str(VECTORS_PATH))
    _assert_same_as_cpython(proc, "source")


def _mpy_cross() -> str:
    beside = Path(sys.executable).with_name("mpy-cross")
    return str(beside) if beside.exists() else "mpy-cross"


@pytest.fixture(scope="module")
def xtensawin_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("xtensawin")
    for name in FW_FILES:
        src = ROOT / "firmware" / "lib" / name
        dst = out / name.replace(".py", ".mpy")
        proc = subprocess.run(
            [_mpy_cross(), "-march=xtensawin", "-o", str(dst), str(src)], capture_output=True, timeout=60
        )
        assert proc.returncode == 0, proc.stderr.decode()
    return out


@pytest.mark.parametrize("name", FW_FILES)
def test_mpy_cross_xtensawin(xtensawin_dir, name):
    data = (xtensawin_dir / name.replace(".py", ".mpy")).read_bytes()
    assert data[:2] == b"M\x06", "an mpy v6 file"
    assert data[2] & 0xFC == 0, "bytecode only: no native code, loads on any arch"


def test_vectors_under_micropython_from_xtensawin_bytecode(run_micropython, xtensawin_dir):
    where = run_micropython(
        "import wire, sampling; print(wire.__file__, sampling.__file__)", extra_path=(xtensawin_dir,)
    )
    assert where.returncode == 0, where.stderr.decode()
    assert where.stdout.decode().split() == [
        str(xtensawin_dir / "wire.mpy"),
        str(xtensawin_dir / "sampling.mpy"),
    ]
    proc = run_micropython(CHECK_SCRIPT, str(VECTORS_PATH), extra_path=(xtensawin_dir,))
    _assert_same_as_cpython(proc, "xtensawin bytecode")


BOARD_LOOP = """
import gc, wire, sampling
from binascii import crc32


class Sink:  # a UART stand-in that keeps only a running CRC of what it was given
    def __init__(self):
        self.n = 0
        self.crc = 0

    def write(self, b):
        self.n += len(b)
        self.crc = crc32(b, self.crc)
        return len(b)


out = wire.Writer(Sink())  # at boot, like the firmware: its buffers come from an unfragmented heap
d = wire.Deframer(max_encoded=300)
anchors = [sampling.anchor_record(i + 1, [-60 - (i + j) % 30 for j in range(wire.MAX_SAMPLES)])
           for i in range(wire.MAX_ANCHORS)]
raw = [(200 + j, -40 - j, -4096 if j == 5 else -430 + j) for j in range(wire.MAX_SAMPLES)]
point = {"point_seq": 1, "t_ms": 1500, "anchors": anchors, "mag": sampling.mag_record(raw, 1)}
cmd = bytes.fromhex("CMD_HEX")  # the host encodes commands (wirehost): the board only decodes them
for k in range(50):
    assert out.send(wire.FINGERPRINT, point) == k
    got = d.feed(cmd[:4]) + d.feed(cmd[4:])
    assert got[0][2]["point_seq"] == 5
    n, mean, spread = sampling.rssi_stats(anchors[k % 16]["samples"])
    got = None
print("ok", d.frames_ok, d.frames_bad, out.stream.n, out.bytes_sent, out.stream.crc & 0xFFFFFFFF)
"""


def test_board_workload_fits_a_small_heap(run_micropython, xtensawin_dir):
    # The board's loop: stream the largest FINGERPRINT out with a Writer, deframe a command, average.
    # 72 KiB of heap on the 64-bit unix port (objects are twice their ESP32 size), modules as bytecode: the
    # loop's 64 KiB plus the HMC5883L driver's 8 (sampling takes the chip's units from it; the node has it).
    cmd = {"cmd": wire.CMD_SAMPLE, "n_samples": 10, "timeout_ms": 2000, "point_seq": 5}
    script = BOARD_LOOP.replace("CMD_HEX", wire.encode(wire.COMMAND, 9, cmd).hex())
    proc = run_micropython(script, extra_path=(xtensawin_dir,), heapsize="72K")
    assert proc.returncode == 0, proc.stderr.decode()
    anchors = [
        sampling.anchor_record(i + 1, [-60 - (i + j) % 30 for j in range(wire.MAX_SAMPLES)])
        for i in range(wire.MAX_ANCHORS)
    ]
    raw = [(200 + j, -40 - j, -4096 if j == 5 else -430 + j) for j in range(wire.MAX_SAMPLES)]
    point = {"point_seq": 1, "t_ms": 1500, "anchors": anchors, "mag": sampling.mag_record(raw, 1)}
    frames = b"".join(wire.encode(wire.FINGERPRINT, k, point) for k in range(50))
    n = str(len(frames))
    assert proc.stdout.decode().split() == ["ok", "50", "0", n, n, str(binascii.crc32(frames))]


class Chunks:
    def __init__(self):
        self.chunks = []

    def write(self, b):
        self.chunks.append(bytes(b))
        return len(b)


@by_name("messages")
def test_writer_streams_the_same_bytes_in_small_pieces(v):
    out = wire.Writer(Chunks(), seq=v["seq"])
    assert out.send(v["type"], from_json(v["fields"])) == v["seq"]
    assert b"".join(out.stream.chunks).hex() == v["frame"]
    assert out.bytes_sent == len(v["frame"]) // 2
    assert max(len(c) for c in out.stream.chunks) <= 256
    assert out.seq == (v["seq"] + 1) % 65536


# ------------------------------------------------------------------------------------- codec rules


def test_constants_are_the_documented_numbers():
    assert (
        wire.HELLO,
        wire.FINGERPRINT,
        wire.COMMAND,
        wire.ACK,
        wire.ERROR,
        wire.LOG,
        wire.POSITION,
        wire.MAGRAW,
    ) == (1, 2, 3, 4, 5, 6, 7, 8)
    assert (
        wire.OK,
        wire.BAD_FRAME,
        wire.UNKNOWN_COMMAND,
        wire.BAD_ARGUMENT,
        wire.BUSY,
        wire.SENSOR_FAILURE,
        wire.MODEL_MISMATCH,
        wire.NOT_SUPPORTED,
    ) == tuple(range(8))
    assert (
        wire.CMD_SAMPLE,
        wire.CMD_SET_CONFIG,
        wire.CMD_MAG_STREAM,
        wire.CMD_HELLO_REQUEST,
        wire.CMD_SET_HEADING,
        wire.CMD_SET_CALIBRATION,
    ) == (1, 2, 3, 4, 5, 6)
    assert wire.MAX_FRAME == wire.HEADER_LEN + wire.MAX_PAYLOAD + wire.CRC_LEN
    assert wire.MAX_ENCODED == wire.MAX_FRAME + wire.MAX_FRAME // 254 + 1
    assert hmc5883l.GAIN_LSB_PER_GAUSS == (1370, 1090, 820, 660, 440, 390, 330, 230)
    assert [wirehost.error_name(c) for c in (0, 7, 99)] == ["OK", "NOT_SUPPORTED", "code 99"]
    assert [wirehost.type_name(t) for t in (2, 99)] == ["FINGERPRINT", "type 99"]


def test_the_largest_message_fits_the_limits():
    biggest = max(DOC["messages"], key=lambda v: len(v["frame"]))
    assert biggest["name"] == "fingerprint_max"
    assert len(biggest["frame"]) // 2 - 1 <= wire.MAX_ENCODED


def test_version_mismatch_is_reported_in_one_sentence():
    d = wire.Deframer()
    frame = wire.frame_bytes(wire.HELLO, 0, b"\x02\x01" + bytes(6) + b"\x00", version=1)
    assert d.feed(b"\x00" + frame + wire.encode(wire.ACK, 1, {"ref_seq": 0, "code": 0})) == [
        (wire.ACK, 1, {"ref_seq": 0, "code": 0})
    ]
    assert (d.version_mismatches, d.peer_version, d.frames_bad) == (1, 1, 1)
    assert wire.mismatch_text(d.peer_version).startswith("protocol version mismatch: board speaks 1, host 2")
    assert d.last_error == wire.mismatch_text(1)
    with pytest.raises(wire.FrameError) as e:
        wire.decode(frame[:-1])
    assert e.value.args[0] == wire.REJECT_VERSION and e.value.args[2] == 1


GOOD_POINT = {"point_seq": 1, "t_ms": 2, "anchors": [sampling.anchor_record(1, [-70])], "mag": None}
GOOD_MAG = sampling.mag_record([(1, 2, 3), (4, 5, 6)], 1)


def _with(base, **changes):
    out = json.loads(json.dumps(base))  # deep copy; tuples become lists, which the codec accepts
    out.update(changes)
    return out


BAD_MESSAGES = [
    ("board_id_256", wire.HELLO, {"fw_version": "1", "role": "mobile", "board_id": 256, "mac": bytes(6)}),
    ("board_id_bool", wire.HELLO, {"fw_version": "1", "role": "mobile", "board_id": True, "mac": bytes(6)}),
    ("role_robot", wire.HELLO, {"fw_version": "1", "role": "robot", "board_id": 1, "mac": bytes(6)}),
    ("mac_5_bytes", wire.HELLO, {"fw_version": "1", "role": "anchor", "board_id": 1, "mac": bytes(5)}),
    ("fw_33_bytes", wire.HELLO, {"fw_version": "a" * 33, "role": "anchor", "board_id": 1, "mac": bytes(6)}),
    (
        "missing_anchor_with_mean",
        wire.FINGERPRINT,
        _with(GOOD_POINT, anchors=[{"id": 1, "n": 0, "samples": [], "mean_ddbm": -1000, "spread_ddb": 0}]),
    ),
    (
        "heard_anchor_without_mean",
        wire.FINGERPRINT,
        _with(GOOD_POINT, anchors=[{"id": 1, "n": 1, "samples": [-70], "mean_ddbm": None, "spread_ddb": 0}]),
    ),
    (
        "mean_is_sentinel",
        wire.FINGERPRINT,
        _with(
            GOOD_POINT, anchors=[{"id": 1, "n": 1, "samples": [-70], "mean_ddbm": -32768, "spread_ddb": 0}]
        ),
    ),
    (
        "n_not_len_samples",
        wire.FINGERPRINT,
        _with(GOOD_POINT, anchors=[{"id": 1, "n": 2, "samples": [-70], "mean_ddbm": -700, "spread_ddb": 0}]),
    ),
    ("rssi_sample_128", wire.FINGERPRINT, _with(GOOD_POINT, anchors=[sampling.anchor_record(1, [128])])),
    ("65_samples", wire.FINGERPRINT, _with(GOOD_POINT, anchors=[sampling.anchor_record(1, [-70] * 65)])),
    (
        "17_anchors",
        wire.FINGERPRINT,
        _with(GOOD_POINT, anchors=[sampling.anchor_record(i, []) for i in range(17)]),
    ),
    ("duplicate_anchor", wire.FINGERPRINT, _with(GOOD_POINT, anchors=[sampling.anchor_record(1, [])] * 2)),
    ("point_seq_negative", wire.FINGERPRINT, _with(GOOD_POINT, point_seq=-1)),
    ("t_ms_float", wire.FINGERPRINT, _with(GOOD_POINT, t_ms=1.5)),
    ("gain_8", wire.FINGERPRINT, _with(GOOD_POINT, mag=_with(GOOD_MAG, gain=8))),
    ("mag_n_above_raw", wire.FINGERPRINT, _with(GOOD_POINT, mag=_with(GOOD_MAG, n=3))),
    ("mag_no_valid_but_mean", wire.FINGERPRINT, _with(GOOD_POINT, mag=_with(GOOD_MAG, n=0))),
    (
        "raw_count_32768",
        wire.FINGERPRINT,
        _with(GOOD_POINT, mag=_with(GOOD_MAG, raw=[[32768, 0, 0], [0, 0, 0]])),
    ),
    ("spread_negative", wire.FINGERPRINT, _with(GOOD_POINT, mag=_with(GOOD_MAG, spread_nt=[-1, 0, 0]))),
    ("sample_n_0", wire.COMMAND, {"cmd": 1, "n_samples": 0, "timeout_ms": 1, "point_seq": 1}),
    ("sample_timeout_65536", wire.COMMAND, {"cmd": 1, "n_samples": 1, "timeout_ms": 65536, "point_seq": 1}),
    ("config_too_long", wire.COMMAND, {"cmd": 2, "json": "{" + " " * 300 + "}"}),
    ("ack_ref_seq_65536", wire.ACK, {"ref_seq": 65536, "code": 0}),
    ("log_level_4", wire.LOG, {"level": 4, "text": "x"}),
    ("magraw_gain_9", wire.MAGRAW, {"index": 0, "gain": 9, "raw": (0, 0, 0), "overflow": False}),
    ("heading_65536", wire.COMMAND, {"cmd": 5, "heading_cdeg": 65536, "age_ms": 0}),
    ("heading_age_negative", wire.COMMAND, {"cmd": 5, "heading_cdeg": 0, "age_ms": -1}),
    ("heading_float", wire.COMMAND, {"cmd": 5, "heading_cdeg": 90.0, "age_ms": 0}),
    ("calibration_8_m", wire.COMMAND, {"cmd": 6, "m": [1.0] * 8, "b_ut": [0.0] * 3}),
    ("calibration_b_missing", wire.COMMAND, {"cmd": 6, "m": [1.0] * 9, "b_ut": None}),
    ("calibration_beyond_float32", wire.COMMAND, {"cmd": 6, "m": [1e39] + [1.0] * 8, "b_ut": [0.0] * 3}),
    ("calibration_text", wire.COMMAND, {"cmd": 6, "m": ["1"] + [1.0] * 8, "b_ut": [0.0] * 3}),
    ("position_too_long", wire.POSITION, bytes(wire.MAX_PAYLOAD + 1)),
    ("unknown_type", 12, {}),
    ("status_counter_name", wire.STATUS, {"counters": {"Bad Name": 1}, "note": ""}),
    ("status_counter_negative", wire.STATUS, {"counters": {"boots": -1}, "note": ""}),
]


@pytest.mark.parametrize("mtype,msg", [c[1:] for c in BAD_MESSAGES], ids=[c[0] for c in BAD_MESSAGES])
def test_encoder_refuses_out_of_range_fields(mtype, msg):
    # MicroPython's struct.pack would silently truncate these; the codec checks every range itself.
    with pytest.raises(ValueError):
        wire.encode(mtype, 0, msg)


def test_seq_must_be_u16():
    with pytest.raises(ValueError):
        wire.encode(wire.ACK, 65536, {"ref_seq": 0, "code": 0})


def test_cobs_decoder_accepts_the_trailing_empty_block_variant():
    run = bytes(range(1, 255))
    assert wirehost.cobs_decode(b"\xff" + run + b"\x01") == run == wirehost.cobs_decode(b"\xff" + run)


def test_deframer_bounded_buffer_drops_and_resyncs():
    d = wire.Deframer(max_encoded=32)
    ack = wire.encode(wire.ACK, 1, {"ref_seq": 2, "code": 0})
    got = []
    for _ in range(10):
        got += d.feed(b"\x55" * 20)  # 200 bytes of garbage with no delimiter, arriving in pieces
    assert len(d._buf) == 0
    got += d.feed(b"\x00" + ack)
    assert got == [(wire.ACK, 1, {"ref_seq": 2, "code": 0})]
    assert (d.frames_bad, d.rejects[wire.REJECT_OVERLONG], d.bytes_dropped) == (1, 1, 200)


# ------------------------------------------------------------------------------ property tests (CPython)


def _dec_round(q: Fraction) -> int:
    with localcontext() as ctx:
        ctx.prec = 60
        return int(
            (Decimal(q.numerator) / Decimal(q.denominator)).quantize(Decimal(1), rounding=ROUND_HALF_UP)
        )


def _dec_sqrt_round(q: Fraction) -> int:
    with localcontext() as ctx:
        ctx.prec = 60
        root = (Decimal(q.numerator) / Decimal(q.denominator)).sqrt()
        return int(root.quantize(Decimal(1), rounding=ROUND_HALF_UP))


@settings(max_examples=400, deadline=None)
@given(st.lists(st.integers(-128, 127), max_size=64))
def test_rssi_stats_matches_exact_reference(samples):
    n, mean, spread = sampling.rssi_stats(samples)
    assert n == len(samples)
    if not samples:
        assert (mean, spread) == (None, 0)
        return
    m = Fraction(sum(samples), n)
    assert mean == _dec_round(10 * m)
    var = sum((v - m) ** 2 for v in samples) / (n - 1) if n > 1 else Fraction(0)
    assert spread == _dec_sqrt_round(100 * var)
    assert sampling.rssi_stats([-v for v in samples])[1] == -mean, "odd symmetry of the mean"


_counts = st.one_of(st.integers(-2048, 2047), st.just(-4096), st.integers(-32768, 32767))


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(_counts, _counts, _counts), max_size=64), st.integers(0, 7))
def test_mag_stats_matches_exact_reference(raw, gain):
    n, mean, spread, overflow = sampling.mag_stats(raw, gain)
    valid = [s for s in raw if -4096 not in s]
    assert (n, overflow) == (len(valid), len(valid) != len(raw))
    scale = Fraction(100000, hmc5883l.GAIN_LSB_PER_GAUSS[gain])
    if not valid:
        assert (mean, spread) == (None, (0, 0, 0))
        return
    for axis in range(3):
        m = Fraction(sum(s[axis] for s in valid), n)
        assert mean[axis] == _dec_round(m * scale)
        var = sum((s[axis] - m) ** 2 for s in valid) / (n - 1) if n > 1 else Fraction(0)
        assert spread[axis] == _dec_sqrt_round(var * scale * scale)


@settings(max_examples=500, deadline=None)
@given(st.integers(0, 10**40))
def test_isqrt_matches_math(n):
    assert sampling.isqrt(n) == math.isqrt(n)


@settings(max_examples=500, deadline=None)
@given(st.integers(-(10**30), 10**30), st.integers(1, 10**12))
def test_div_round_is_half_away_from_zero(num, den):
    assert sampling.div_round(num, den) == _dec_round(Fraction(num, den))


@settings(max_examples=2000, deadline=None)
@given(st.binary(max_size=12))
def test_utf8_check_agrees_with_cpython_strict_decoder(b):
    try:
        b.decode("utf-8")
        ok = True
    except UnicodeDecodeError:
        ok = False
    assert wire.utf8_valid(b) == ok


@settings(max_examples=300, deadline=None)
@given(st.text(max_size=300))
def test_text_clipping_keeps_whole_characters(text):
    mtype, seq, msg = wire.decode(wire.encode(wire.LOG, 3, {"level": 1, "text": text})[:-1])
    raw = text.encode("utf-8")
    assert len(msg["text"].encode("utf-8")) <= wire.MAX_TEXT
    assert raw.startswith(msg["text"].encode("utf-8"))
    assert msg["text"] == text or len(raw) > wire.MAX_TEXT


_rssi = st.lists(st.integers(-128, 127), max_size=wire.MAX_SAMPLES)
_raw = st.lists(st.tuples(_counts, _counts, _counts), max_size=wire.MAX_SAMPLES)


@st.composite
def fingerprints(draw):
    ids = draw(st.lists(st.integers(0, 255), unique=True, max_size=wire.MAX_ANCHORS))
    anchors = [sampling.anchor_record(i, draw(_rssi)) for i in ids]
    mag = None
    if draw(st.booleans()):
        mag = sampling.mag_record(draw(_raw), draw(st.integers(0, 7)))
        mag["calibrated"] = draw(st.booleans())
        mag["world_frame"] = draw(st.booleans())
    return {
        "point_seq": draw(st.integers(0, 2**32 - 1)),
        "t_ms": draw(st.integers(0, 2**32 - 1)),
        "anchors": anchors,
        "mag": mag,
    }


_u16 = st.integers(0, 65535)
_f32 = st.floats(width=32, allow_nan=False)  # float32 values (inf included) survive the round trip exactly
_text = st.text(max_size=60)
MESSAGES = st.one_of(
    st.tuples(st.just(wire.FINGERPRINT), fingerprints()),
    st.tuples(
        st.just(wire.HELLO),
        st.fixed_dictionaries(
            {
                "fw_version": st.text(max_size=8),
                "role": st.sampled_from(["anchor", "mobile"]),
                "board_id": st.integers(0, 255),
                "mac": st.binary(min_size=6, max_size=6),
            }
        ),
    ),
    st.tuples(
        st.just(wire.COMMAND),
        st.one_of(
            st.fixed_dictionaries(
                {
                    "cmd": st.just(1),
                    "n_samples": st.integers(1, wire.MAX_SAMPLES),
                    "timeout_ms": _u16,
                    "point_seq": st.integers(0, 2**32 - 1),
                }
            ),
            st.fixed_dictionaries({"cmd": st.just(2), "json": _text}),
            st.fixed_dictionaries({"cmd": st.just(3), "n": _u16, "interval_ms": _u16}),
            st.fixed_dictionaries({"cmd": st.just(4)}),
            st.fixed_dictionaries({"cmd": st.just(5), "heading_cdeg": _u16, "age_ms": _u16}),
            st.fixed_dictionaries(
                {
                    "cmd": st.just(6),
                    "m": st.tuples(*[_f32] * 9),
                    "b_ut": st.tuples(*[_f32] * 3),
                }
            ),
            st.fixed_dictionaries({"cmd": st.just(6), "m": st.none(), "b_ut": st.none()}),
            st.fixed_dictionaries({"cmd": st.sampled_from([0, 7, 200, 255]), "data": st.binary(max_size=80)}),
        ),
    ),
    st.tuples(st.just(wire.ACK), st.fixed_dictionaries({"ref_seq": _u16, "code": st.integers(0, 255)})),
    st.tuples(
        st.just(wire.ERROR),
        st.fixed_dictionaries({"ref_seq": _u16, "code": st.integers(0, 255), "text": _text}),
    ),
    st.tuples(st.just(wire.LOG), st.fixed_dictionaries({"level": st.integers(0, 3), "text": _text})),
    st.tuples(st.just(wire.POSITION), st.binary(max_size=100)),
    st.tuples(
        st.just(wire.MAGRAW),
        st.fixed_dictionaries(
            {
                "index": _u16,
                "gain": st.integers(0, 7),
                "raw": st.tuples(_counts, _counts, _counts),
                "overflow": st.booleans(),
            }
        ),
    ),
)


@settings(max_examples=1500, deadline=None)
@given(MESSAGES, _u16)
def test_every_valid_message_round_trips(typed_msg, seq):
    mtype, msg = typed_msg
    frame = wire.encode(mtype, seq, msg)
    assert frame.endswith(b"\x00") and 0 not in frame[:-1]
    assert len(frame) - 1 <= wire.MAX_ENCODED
    assert strict(to_json(wire.decode(frame[:-1]))) == strict(to_json((mtype, seq, msg)))
