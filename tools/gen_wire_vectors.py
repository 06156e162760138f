#!/usr/bin/env python3
"""Write tests/vectors/wire.json, the golden vectors of the wire protocol (docs/protocol.md).

Run once when the protocol changes; the committed JSON is the authority, and both CPython and the
MicroPython unix port are tested against it (tests/test_wire.py). `--check` regenerates in memory and
fails if the committed file differs, which is how a codec change that would silently alter the bytes on
the wire is caught.

Authorities, so the vectors are not merely the codec's own output:
* COBS: the encoding examples of the Wikipedia article "Consistent Overhead Byte Stuffing" (they follow
  Cheshire & Baker 1999), typed in below by hand and only checked against the codec;
* CRC-32: binascii.crc32 (IEEE 802.3, reflected, init and xorout 0xFFFFFFFF; check value 0xCBF43926);
* averaging: an independent reference in exact decimal arithmetic (60 digits, ROUND_HALF_UP, which the
  decimal module defines as halves away from zero), asserted equal to firmware/lib/sampling.py;
* calibrated and world-frame averaging, and the heading's cos and sin: the same rule computed with
  Fractions from numpy's float32 rounding of M and b and a 60-digit decimal Taylor series of cos and sin,
  asserted equal to sampling.mag_stats with a calibration and a rotation;
* message frames: the codec's output, each decoded again and compared field by field; the ACK example
  is also derived byte by byte in docs/protocol.md.

Usage: python tools/gen_wire_vectors.py [--check]
"""

from __future__ import annotations

import argparse
import json
import random
import sys
from decimal import ROUND_HALF_UP, Decimal, localcontext
from fractions import Fraction
from pathlib import Path

from magfuse.fw import sampling, wire, wirehost, wirescan, wirestream
from magfuse.fw.hmc5883l import GAIN_LSB_PER_GAUSS, OVERFLOW

OUT = Path(__file__).resolve().parent.parent / "tests" / "vectors" / "wire.json"

# Wikipedia, "Consistent Overhead Byte Stuffing", section "Encoding examples" (delimiter not shown here).
_RUN_01_FE = bytes(range(1, 255))
COBS_EXAMPLES = [
    ("one_zero", b"\x00", b"\x01\x01"),
    ("two_zeros", b"\x00\x00", b"\x01\x01\x01"),
    ("zero_x11_zero", b"\x00\x11\x00", b"\x01\x02\x11\x01"),
    ("x11_x22_zero_x33", b"\x11\x22\x00\x33", b"\x03\x11\x22\x02\x33"),
    ("no_zero", b"\x11\x22\x33\x44", b"\x05\x11\x22\x33\x44"),
    ("trailing_zeros", b"\x11\x00\x00\x00", b"\x02\x11\x01\x01\x01"),
    ("run_254", _RUN_01_FE, b"\xff" + _RUN_01_FE),
    ("zero_then_run_254", b"\x00" + _RUN_01_FE, b"\x01\xff" + _RUN_01_FE),
    ("run_255", bytes(range(1, 256)), b"\xff" + _RUN_01_FE + b"\x02\xff"),
    ("run_254_then_zero", bytes(range(2, 256)) + b"\x00", b"\xff" + bytes(range(2, 256)) + b"\x01\x01"),
    ("run_253_zero_01", bytes(range(3, 256)) + b"\x00\x01", b"\xfe" + bytes(range(3, 256)) + b"\x02\x01"),
    ("empty", b"", b"\x01"),
]


# ------------------------------------------------------------------------------ reference averaging


def _round_half_away(q: Fraction) -> int:
    with localcontext() as ctx:
        ctx.prec = 60
        return int(
            (Decimal(q.numerator) / Decimal(q.denominator)).quantize(Decimal(1), rounding=ROUND_HALF_UP)
        )


def _sqrt_round(q: Fraction) -> int:
    with localcontext() as ctx:
        ctx.prec = 60
        root = (Decimal(q.numerator) / Decimal(q.denominator)).sqrt()
        return int(root.quantize(Decimal(1), rounding=ROUND_HALF_UP))


def ref_rssi(samples: list[int]) -> tuple[int, int | None, int]:
    n = len(samples)
    if n == 0:
        return 0, None, 0
    mean = Fraction(sum(samples), n)
    spread = 0
    if n > 1:
        var = sum((Fraction(v) - mean) ** 2 for v in samples) / (n - 1)
        spread = _sqrt_round(var * 100)
    return n, _round_half_away(mean * 10), spread


def ref_mag(raw: list[tuple[int, int, int]], gain: int):
    lsb = GAIN_LSB_PER_GAUSS[gain]
    valid = [s for s in raw if OVERFLOW not in s]
    overflow = len(valid) != len(raw)
    n = len(valid)
    if n == 0:
        return 0, None, (0, 0, 0), overflow
    scale = Fraction(100000, lsb)  # nT per count
    mean, spread = [], []
    for axis in range(3):
        m = Fraction(sum(s[axis] for s in valid), n)
        mean.append(_round_half_away(m * scale))
        if n > 1:
            var = sum((Fraction(s[axis]) - m) ** 2 for s in valid) / (n - 1)
            spread.append(_sqrt_round(var * scale * scale))
        else:
            spread.append(0)
    return n, tuple(mean), tuple(spread), overflow


def averaging_vectors() -> tuple[list[dict], list[dict]]:
    rng = random.Random(20261214)
    rssi_cases = [
        ("none_heard", [], "n == 0: no mean (missing anchor), spread 0"),
        ("one_sample", [-70], "n == 1: spread 0"),
        ("constant", [-63] * 10, ""),
        ("tie_negative_down", [-70, -70, -70, -71], "mean -702.5 ddBm rounds away from zero to -703"),
        ("tie_negative_up", [-70, -71, -71, -71], "mean -707.5 ddBm -> -708"),
        ("tie_small_negative", [0, 0, 0, -1], "mean -2.5 ddBm -> -3"),
        ("tie_small_positive", [0, 0, 0, 1], "mean 2.5 ddBm -> 3 (odd symmetry)"),
        ("tie_positive", [1, 1, 1, 2], "mean 12.5 ddBm -> 13"),
        ("two_apart", [0, 1], "std 0.7071 dB -> 7 ddB"),
        # var = 15 / (16 * 15) dB^2: std 0.25 dB = 2.5 ddB exactly (n (n - 1) must hold 2^4 for a tie).
        ("spread_tie", [-71] + [-70] * 15, "std exactly 2.5 ddB: rounds up to 3"),
        ("typical_10", [-67, -66, -69, -70, -66, -67, -71, -68, -66, -69], ""),
        ("int8_extremes", [-128, 127], "mean -0.5 dBm = -5 ddBm exactly; std 180.31 dB"),
        (
            "max_64_alternating",
            [-128 if i % 2 else 127 for i in range(sampling_max())],
            "MAX_SAMPLES samples",
        ),
        ("max_64_floor", [-127] * sampling_max(), ""),
        ("random_20", [rng.randint(-95, -30) for _ in range(20)], ""),
    ]
    rssi = []
    for name, samples, note in rssi_cases:
        n, mean, spread = sampling.rssi_stats(samples)
        assert (n, mean, spread) == ref_rssi(samples), name
        rssi.append(
            {"name": name, "note": note, "samples": samples, "n": n, "mean_ddbm": mean, "spread_ddb": spread}
        )

    mag_cases = [
        ("empty", 1, [], "no sample at all: n 0, mean None"),
        (
            "all_overflow",
            1,
            [(OVERFLOW, 10, 10), (10, OVERFLOW, 10), (10, 10, OVERFLOW)],
            "any axis at -4096 drops the sample",
        ),
        (
            "one_valid",
            1,
            [(100, -200, 50), (OVERFLOW, 0, 0)],
            "n 1: spread 0; 100 counts at 1090 LSB/G = 9174.3 nT",
        ),
        ("mean_tie", 0, [(137, -137, 0)] + [(0, 0, 0)] * 31, "x mean 312.5 nT -> 313, y -312.5 -> -313"),
        # 64 q - s^2 = 7623 counts^2 at 440 LSB/G makes 4 var_nt = 5^8: std exactly 312.5 nT.
        ("spread_tie", 4, [(11, 0, -11)] + [(0, 0, 0)] * 63, "x and z std exactly 312.5 nT: round up to 313"),
        (
            "typical_10_gain1",
            1,
            [
                (rng.randint(-30, 30) + 210, rng.randint(-30, 30) - 40, rng.randint(-30, 30) - 430)
                for _ in range(10)
            ],
            "a 43 uT field at the default gain",
        ),
        (
            "with_overflow",
            5,
            [(300, 120, OVERFLOW)] + [(310 + i, 118 - i, -380 + 2 * i) for i in range(9)],
            "",
        ),
        ("extremes_gain7", 7, [(2047, -2048, 2047), (-2048, 2047, -2048)], "full-scale at 230 LSB/G"),
        ("int16_extremes", 0, [(32767, -32768, 0), (-32768, 32767, 0)], "int16 limits (not HMC5883L output)"),
        (
            "max_64",
            3,
            [
                (rng.randint(-2048, 2047), rng.randint(-2048, 2047), rng.randint(-2048, 2047))
                for _ in range(sampling_max())
            ],
            "MAX_SAMPLES samples",
        ),
    ]
    for g in range(8):
        mag_cases.append((f"one_count_gain{g}", g, [(1, -1, 0)], "1 count = 100000 / lsb nT"))
    mag = []
    for name, gain, raw, note in mag_cases:
        n, mean, spread, overflow = sampling.mag_stats(raw, gain)
        assert (n, mean, spread, overflow) == ref_mag(raw, gain), name
        mag.append(
            {
                "name": name,
                "note": note,
                "gain": gain,
                "raw": [list(s) for s in raw],
                "n": n,
                "mean_nt": list(mean) if mean is not None else None,
                "spread_nt": list(spread),
                "overflow": overflow,
            }
        )
    return rssi, mag


def sampling_max() -> int:
    return wire.MAX_SAMPLES


# ---------------------------------------------------------------------------------------- messages


def to_json(v):
    """Codec values -> JSON: bytes become {"hex": ...}, tuples become lists."""
    if isinstance(v, (bytes, bytearray)):
        return {"hex": bytes(v).hex()}
    if isinstance(v, dict):
        return {k: to_json(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [to_json(x) for x in v]
    return v


def _mag(raw, gain, **flags):
    m = sampling.mag_record(raw, gain)
    m.update(flags)
    return m


def message_cases():
    rng = random.Random(7)
    a = sampling.anchor_record
    mac = bytes.fromhex("240ac4123456")
    typical_anchors = [a(i, [rng.randint(-80, -55) for _ in range(10)]) for i in (1, 2, 3, 4)]
    typical_mag = _mag(
        [(210 + rng.randint(-5, 5), -40 + rng.randint(-5, 5), -430 + rng.randint(-5, 5)) for _ in range(10)],
        1,
    )
    max_anchors = [
        a(i + 1, [rng.randint(-128, 127) for _ in range(wire.MAX_SAMPLES)]) for i in range(wire.MAX_ANCHORS)
    ]
    max_mag = _mag(
        [
            (rng.randint(-2048, 2047), rng.randint(-2048, 2047), rng.randint(-2048, 2047))
            for _ in range(wire.MAX_SAMPLES)
        ],
        7,
    )
    cal = _mag([(250, -30, -400), (252, -31, -402)], 1, calibrated=True, world_frame=True)
    cal["mean_nt"] = (20112, -2950, -36844)  # after hard/soft-iron correction: no longer the raw mean
    fp = wire.FINGERPRINT
    cmd = wire.COMMAND
    return [
        (
            "hello_mobile",
            wire.HELLO,
            0,
            {"fw_version": "0.1.0", "role": "mobile", "board_id": 1, "mac": mac},
            "",
        ),
        (
            "hello_anchor_zero_mac",
            wire.HELLO,
            1,
            {"fw_version": "", "role": "anchor", "board_id": 0, "mac": bytes(6)},
            "zeros in the payload: COBS at work",
        ),
        (
            "hello_fw_max",
            wire.HELLO,
            2,
            {"fw_version": "v" + "9" * 28 + "-µ", "role": "anchor", "board_id": 255, "mac": b"\xff" * 6},
            "fw_version of MAX_FW_VERSION bytes, UTF-8",
        ),
        (
            "fingerprint_typical",
            fp,
            10,
            {"point_seq": 1, "t_ms": 1480, "anchors": typical_anchors, "mag": typical_mag},
            "4 anchors x 10 samples, mag at gain 1",
        ),
        (
            "fingerprint_missing_anchor",
            fp,
            11,
            {
                "point_seq": 2,
                "t_ms": 1500,
                "anchors": [typical_anchors[0], a(2, []), typical_anchors[2]],
                "mag": typical_mag,
            },
            "anchor 2 not heard: n 0, mean sentinel 0x8000, no samples",
        ),
        (
            "fingerprint_all_missing_no_mag",
            fp,
            12,
            {"point_seq": 3, "t_ms": 3000, "anchors": [a(1, []), a(2, []), a(3, [])], "mag": None},
            "no anchor heard, board without magnetometer",
        ),
        (
            "fingerprint_minimal",
            fp,
            13,
            {"point_seq": 0, "t_ms": 0, "anchors": [], "mag": None},
            "the shortest FINGERPRINT: 10 bytes, mostly zeros",
        ),
        (
            "fingerprint_single_sample",
            fp,
            14,
            {"point_seq": 4, "t_ms": 90, "anchors": [a(7, [-88])], "mag": _mag([(1, 2, 3)], 2)},
            "n 1 everywhere: spreads 0",
        ),
        (
            "fingerprint_mag_overflow",
            fp,
            15,
            {
                "point_seq": 5,
                "t_ms": 1400,
                "anchors": typical_anchors[:2],
                "mag": _mag(
                    [
                        (300, 120, OVERFLOW),
                        (310, 118, -380),
                        (OVERFLOW, OVERFLOW, OVERFLOW),
                        (305, 119, -381),
                    ],
                    5,
                ),
            },
            "two samples overflowed: n 2 of 4 raw, overflow set",
        ),
        (
            "fingerprint_mag_all_overflow",
            fp,
            16,
            {
                "point_seq": 6,
                "t_ms": 1400,
                "anchors": typical_anchors[:1],
                "mag": _mag([(OVERFLOW, 5, 5), (5, OVERFLOW, 5)], 1),
            },
            "no valid sample: mean sentinel, overflow set",
        ),
        (
            "fingerprint_mag_empty",
            fp,
            17,
            {"point_seq": 7, "t_ms": 20, "anchors": typical_anchors[:1], "mag": _mag([], 1)},
            "magnetometer present but no sample taken",
        ),
        (
            "fingerprint_calibrated_world",
            fp,
            18,
            {"point_seq": 8, "t_ms": 1500, "anchors": typical_anchors[:1], "mag": cal},
            "calibrated and world_frame flags set",
        ),
        (
            "fingerprint_zero_heavy",
            fp,
            19,
            {
                "point_seq": 0x01000000,
                "t_ms": 256,
                "anchors": [a(0, [0, 0, 0, 0, 0, 0, 0, 0, 0, 0]), a(1, [0, -1])],
                "mag": _mag([(0, 0, 0)] * 4, 0),
            },
            "many 0x00 bytes: COBS stuffs every one",
        ),
        (
            "fingerprint_ff_runs",
            fp,
            20,
            {
                "point_seq": 0xFFFFFFFF,
                "t_ms": 0xFFFFFFFF,
                "anchors": [a(255, [-1] * wire.MAX_SAMPLES)],
                "mag": _mag([(-1, -1, -1)] * wire.MAX_SAMPLES, 7),
            },
            "runs of more than 254 non-zero bytes: COBS 0xFF blocks",
        ),
        (
            "fingerprint_max",
            fp,
            21,
            {"point_seq": 123456, "t_ms": 65000, "anchors": max_anchors, "mag": max_mag},
            "MAX_ANCHORS anchors x MAX_SAMPLES samples and MAX_SAMPLES raw magnetometer samples",
        ),
        (
            "command_sample",
            cmd,
            100,
            {"cmd": wire.CMD_SAMPLE, "n_samples": 10, "timeout_ms": 3000, "point_seq": 42},
            "",
        ),
        (
            "command_sample_max",
            cmd,
            101,
            {
                "cmd": wire.CMD_SAMPLE,
                "n_samples": wire.MAX_SAMPLES,
                "timeout_ms": 65535,
                "point_seq": 0xFFFFFFFF,
            },
            "",
        ),
        (
            "command_set_config",
            cmd,
            102,
            {"cmd": wire.CMD_SET_CONFIG, "json": '{"channel": 6, "beacon_ms": 50}'},
            "",
        ),
        ("command_mag_stream", cmd, 103, {"cmd": wire.CMD_MAG_STREAM, "n": 600, "interval_ms": 70}, ""),
        ("command_hello_request", cmd, 104, {"cmd": wire.CMD_HELLO_REQUEST}, "no arguments"),
        ("command_status", cmd, 106, {"cmd": wire.CMD_STATUS}, "no arguments; ACK, then STATUS"),
        ("command_repl", cmd, 107, {"cmd": wire.CMD_REPL}, "no arguments; ACK, then the REPL"),
        (
            "command_set_heading",
            cmd,
            105,
            {"cmd": wire.CMD_SET_HEADING, "heading_cdeg": 9000, "age_ms": 40},
            "heading 90.00 deg, measured 40 ms before it was sent",
        ),
        (
            "command_set_heading_out_of_range",
            cmd,
            108,
            {"cmd": wire.CMD_SET_HEADING, "heading_cdeg": 36000, "age_ms": 65535},
            "decodes: the board refuses it with ERROR BAD_ARGUMENT quoting the seq",
        ),
        (
            "command_set_heading_none",
            cmd,
            111,
            {"cmd": wire.CMD_SET_HEADING, "heading_cdeg": wire.HEADING_NONE, "age_ms": 0},
            "heading 0xFFFF: no heading, the board forgets the one it had",
        ),
        (
            "command_set_calibration",
            cmd,
            106,
            {
                "cmd": wire.CMD_SET_CALIBRATION,
                "m": (0.9375, -0.03125, 0.015625, -0.03125, 1.0625, -0.015625, 0.015625, -0.015625, 0.984375),
                "b_ut": (14.0, -9.5, 6.25),
            },
            "M = A^-1 row-major and b in uT, 12 x float32 little-endian",
        ),
        (
            "command_set_calibration_identity",
            cmd,
            109,
            {
                "cmd": wire.CMD_SET_CALIBRATION,
                "m": (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),
                "b_ut": (0.0, 0.0, 0.0),
            },
            "zero-heavy: 0.0 is four 0x00 bytes",
        ),
        (
            "command_set_calibration_clear",
            cmd,
            110,
            {"cmd": wire.CMD_SET_CALIBRATION, "m": None, "b_ut": None},
            "no arguments: the board forgets its calibration",
        ),
        (
            "command_unknown_200",
            cmd,
            107,
            {"cmd": 200, "data": b""},
            "decoded, so the board can answer UNKNOWN_COMMAND with the seq",
        ),
        ("ack_ok", wire.ACK, 7, {"ref_seq": 3, "code": wire.OK}, "the worked example of docs/protocol.md"),
        ("ack_seq_wrap", wire.ACK, 65535, {"ref_seq": 65535, "code": wire.BUSY}, "u16 limits"),
        (
            "error_unknown_command",
            wire.ERROR,
            8,
            {"ref_seq": 107, "code": wire.UNKNOWN_COMMAND, "text": "command 200"},
            "",
        ),
        ("error_empty_text", wire.ERROR, 9, {"ref_seq": 0, "code": wire.SENSOR_FAILURE, "text": ""}, ""),
        (
            "error_utf8",
            wire.ERROR,
            10,
            {"ref_seq": 5, "code": wire.MODEL_MISMATCH, "text": "modèle ≠ 2 µT ✓"},
            "multi-byte UTF-8",
        ),
        ("log_debug", wire.LOG, 11, {"level": wire.LOG_DEBUG, "text": "beacon rx 12"}, ""),
        (
            "log_error",
            wire.LOG,
            12,
            {"level": wire.LOG_ERROR, "text": "HMC5883L: nothing answers at 0x1E"},
            "",
        ),
        (
            "log_max_text",
            wire.LOG,
            13,
            {"level": wire.LOG_INFO, "text": "x" * wire.MAX_TEXT},
            "MAX_TEXT bytes",
        ),
        (
            "position_reserved",
            wire.POSITION,
            14,
            bytes.fromhex("00e8030000f4010000"),
            "raw bytes in version 1",
        ),
        ("position_empty", wire.POSITION, 15, b"", ""),
        (
            "magraw_sample",
            wire.MAGRAW,
            16,
            {"index": 0, "gain": 1, "raw": (215, -38, -431), "overflow": False},
            "",
        ),
        (
            "magraw_overflow",
            wire.MAGRAW,
            17,
            {"index": 65535, "gain": 7, "raw": (OVERFLOW, 2047, -2048), "overflow": True},
            "",
        ),
        (
            "status_counters",
            wire.STATUS,
            18,
            {"counters": {"boots": 3, "exc_oserror": 2, "i2c_errors": 4294967295}, "note": "model refused"},
            "names sorted on the wire, u32 values",
        ),
        ("status_empty", wire.STATUS, 19, {"counters": {}, "note": ""}, "no counters, no note"),
        (
            "stream_batch",
            wire.STREAM,
            40,
            wirestream.pack_stream(
                {
                    "batch": 7,
                    "t0_ms": (1 << 30) - 3,
                    "missed": 2,
                    "gain": 1,
                    "rssi": [(0, 1, -38), (-2, 5, -90), (32767, 255, -128)],
                    "mag": [(1, 215, -38, -431), (-32767, OVERFLOW, 2047, -2048)],
                }
            ),
            "STREAM payload bytes (wirestream.py): t0 3 ms before the wrap, dt at both limits",
        ),
        (
            "stream_empty",
            wire.STREAM,
            41,
            wirestream.pack_stream({"batch": 0, "t0_ms": 0, "missed": 0, "gain": 7, "rssi": [], "mag": []}),
            "a batch with no sample: the stream is alive",
        ),
        (
            "scan_aps",
            wire.SCAN,
            42,
            wirescan.pack_scan(9, 1480, SCAN_APS),
            "SCAN payload bytes (wirescan.py): strongest first, a tie ordered by BSSID, channels 1/6/11/14",
        ),
        (
            "scan_capped",
            wire.SCAN,
            43,
            wirescan.pack_scan(0xFFFFFFFF, 1560, SCAN_MANY),
            "40 APs heard, the 29 strongest sent: the largest SCAN, a frame within the 256-byte UART buffer",
        ),
        ("scan_empty", wire.SCAN, 44, wirescan.pack_scan(0, 1560, []), "a scan that heard nothing"),
        (
            "command_scan",
            wire.COMMAND,
            112,
            {"cmd": wirescan.CMD_SCAN, "data": wirescan.pack_command(7)},
            "scan_seq u32: ACK, then one SCAN echoing it (the codec passes the bytes through)",
        ),
    ]


# Scans (wirescan.py): three APs and a tie, and forty, of which only the 29 strongest travel.
SCAN_APS = [
    (bytes.fromhex("0a4d46000003"), 6, -71),
    (bytes.fromhex("0a4d46000001"), 1, -48),
    (bytes.fromhex("0a4d46000002"), 11, -71),
    (bytes.fromhex("0a4d46000004"), 14, -128),
]
SCAN_MANY = [(bytes([0x0A, 0x4D, 0x46, 0, 1, k]), (1, 6, 11)[k % 3], -40 - (k * 7) % 53) for k in range(40)]


def scan_vectors() -> dict:
    """SCAN payloads: what pack_scan makes of records in any order, and payloads unpack_scan refuses."""
    packed = []
    for name, seq, t_ms, aps in (
        ("three_and_a_tie", 9, 1480, SCAN_APS),
        ("forty_capped", 0xFFFFFFFF, 1560, SCAN_MANY),
        ("none", 0, 0, []),
    ):
        payload = wirescan.pack_scan(seq, t_ms, aps)
        kept = sorted(aps, key=lambda a: (-a[2], a[0]))[: wirescan.MAX_APS]
        want = {"scan_seq": seq, "t_ms": t_ms, "n_seen": len(aps), "aps": kept}
        assert wirescan.unpack_scan(payload) == want, name
        assert len(wire.encode(wire.SCAN, 65535, payload)) <= 256, name
        packed.append({"name": name, "seq": seq, "t_ms": t_ms, "aps": to_json(aps), "payload": payload.hex()})
    good = wirescan.pack_scan(9, 1480, SCAN_APS)
    rec = wirescan.HEAD_SIZE

    def with_byte(i, v):
        return good[:i] + bytes([v]) + good[i + 1 :]

    refused = [
        ("short_head", good[:9], "shorter than its 10-byte head"),
        ("truncated_record", good[:-1], "bytes for 4 records"),
        ("extra_byte", good + b"\x00", "bytes for 4 records"),
        ("more_records_than_seen", with_byte(8, 3), "records of 3 seen"),
        ("too_many_records", bytes(8) + bytes([40, 30]) + bytes(240), "at most 29"),
        ("channel_zero", with_byte(rec + 6, 0), "channel 0"),
        ("channel_fifteen", with_byte(rec + 6, 15), "channel 15"),
        ("bssid_twice", good[: rec + 8] + good[rec : rec + 8] + good[rec + 16 :], "twice"),
        (
            "weaker_first",
            good[:rec] + good[rec + 8 : rec + 16] + good[rec : rec + 8] + good[rec + 16 :],
            "strongest first",
        ),
        (
            "tie_out_of_order",
            good[: rec + 8] + good[rec + 16 : rec + 24] + good[rec + 8 : rec + 16] + good[rec + 24 :],
            "ties by BSSID",
        ),
    ]
    rejects = []
    for name, payload, text in refused:
        try:
            wirescan.unpack_scan(payload)
        except wire.FrameError as e:
            assert text in e.args[1], (name, e.args[1])
        else:
            raise AssertionError(name + " decoded")
        rejects.append({"name": name, "payload": payload.hex(), "text": text})
    return {"packed": packed, "rejects": rejects}


def encode_only_cases():
    """Messages the encoder changes: the frame decodes to `decoded`, not to the fields given."""
    return [
        (
            "log_clipped_on_char_boundary",
            wire.LOG,
            30,
            {"level": wire.LOG_WARNING, "text": "é" * 200},
            {"level": wire.LOG_WARNING, "text": "é" * 127},
            "400 bytes cut to 254, not 255: no half character",
        ),
        (
            "error_clipped",
            wire.ERROR,
            31,
            {"ref_seq": 1, "code": wire.BUSY, "text": "y" * 300},
            {"ref_seq": 1, "code": wire.BUSY, "text": "y" * wire.MAX_TEXT},
            "",
        ),
    ]


def message_vectors():
    out = []
    for name, mtype, seq, fields, note in message_cases():
        frame = wire.encode(mtype, seq, fields)
        got = wire.decode(frame[:-1])
        assert to_json(got) == to_json((mtype, seq, fields)), name
        out.append(
            {
                "name": name,
                "note": note,
                "type": mtype,
                "type_name": wirehost.type_name(mtype),
                "seq": seq,
                "fields": to_json(fields),
                "frame": frame.hex(),
            }
        )
    for name, mtype, seq, fields, decoded, note in encode_only_cases():
        frame = wire.encode(mtype, seq, fields)
        assert to_json(wire.decode(frame[:-1])[2]) == to_json(decoded), name
        out.append(
            {
                "name": name,
                "note": note,
                "type": mtype,
                "type_name": wirehost.type_name(mtype),
                "seq": seq,
                "fields": to_json(fields),
                "decoded": to_json(decoded),
                "frame": frame.hex(),
            }
        )
    return out


# ----------------------------------------------------------------------------------------- rejects


def reject_vectors():
    fb = wire.frame_bytes
    ack = wire.encode(wire.ACK, 7, {"ref_seq": 3, "code": 0})
    raw = wirehost.cobs_decode(ack[:-1])
    crc_flip = wirehost.cobs_encode(raw[:-1] + bytes([raw[-1] ^ 0x01]), True)
    body_flip = wirehost.cobs_encode(raw[:5] + bytes([raw[5] ^ 0x80]) + raw[6:], True)
    anchor_missing_with_value = bytes.fromhex("01000000000000000102009cff000000")
    anchor_heard_sentinel = bytes.fromhex("010000000000000001020100800000b800")
    dup_anchor = bytes.fromhex("01000000000000000201000080000001000080000000")
    cases = [
        ("bit_flip_in_crc", crc_flip, {"crc": 1}, None, "one flipped bit in the CRC"),
        ("bit_flip_in_payload", body_flip, {"crc": 1}, None, ""),
        ("truncated", ack[:-3] + b"\x00", {"cobs": 1}, None, "COBS block runs past the delimiter"),
        (
            "too_short",
            wirehost.cobs_encode(b"\x01\x04\x00", True),
            {"length": 1},
            None,
            "3 bytes: no room for a CRC",
        ),
        ("cobs_block_overrun", b"\x05\x01\x02\x00", {"cobs": 1}, None, "code 5 announces 4 bytes, 2 follow"),
        (
            "boot_noise_then_frame",
            b"boot noise\r\n\x00" + ack,
            {"cobs": 1},
            None,
            "text before a frame costs one bad frame when it ends with 0x00; the frame survives",
        ),
        (
            "idle_fill",
            b"\x00\x00" + ack + b"\x00\x00",
            {},
            None,
            "empty runs between delimiters are not frames",
        ),
        (
            "version_1",
            fb(wire.ACK, 7, bytes.fromhex("030000"), version=1),
            {"version": 1},
            1,
            "an intact frame of protocol 1: counted apart, version kept",
        ),
        (
            "version_3",
            fb(wire.ACK, 7, bytes.fromhex("030000"), version=3),
            {"version": 1},
            3,
            "an intact frame of a later protocol: counted apart, version kept",
        ),
        ("version_0", fb(wire.HELLO, 0, b"", version=0), {"version": 1}, 0, ""),
        (
            "version_255_bad_crc",
            wirehost.cobs_encode(b"\xff\x04\x07\x00" + b"\x03\x00\x00" + b"\x00" * 4, True),
            {"crc": 1},
            None,
            "version byte 255 but CRC wrong: a CRC failure, not a version mismatch",
        ),
        ("type_0", fb(0, 1, b""), {"type": 1}, None, ""),
        ("type_12", fb(12, 1, b"\x01"), {"type": 1}, None, "a type this version does not know"),
        ("ack_trailing_byte", fb(wire.ACK, 1, b"\x03\x00\x00\x00"), {"payload": 1}, None, "strict lengths"),
        ("ack_short", fb(wire.ACK, 1, b"\x03\x00"), {"payload": 1}, None, ""),
        ("hello_role_0", fb(wire.HELLO, 1, b"\x00\x01" + bytes(6) + b"\x00"), {"payload": 1}, None, ""),
        (
            "hello_fw_too_long",
            fb(wire.HELLO, 1, b"\x01\x01" + bytes(6) + b"\x21" + b"a" * 33),
            {"payload": 1},
            None,
            "",
        ),
        ("log_level_4", fb(wire.LOG, 1, b"\x04hi"), {"payload": 1}, None, ""),
        (
            "log_utf8_overlong",
            fb(wire.LOG, 1, b"\x01\xc0\x80"),
            {"payload": 1},
            None,
            "overlong NUL: MicroPython's str() would accept it, the codec must not",
        ),
        (
            "log_utf8_surrogate",
            fb(wire.LOG, 1, b"\x01\xed\xa0\x80"),
            {"payload": 1},
            None,
            "UTF-16 surrogate",
        ),
        ("log_utf8_above_10ffff", fb(wire.LOG, 1, b"\x01\xf4\x90\x80\x80"), {"payload": 1}, None, ""),
        ("log_utf8_truncated", fb(wire.LOG, 1, b"\x01ok\xe2\x82"), {"payload": 1}, None, ""),
        ("log_text_too_long", fb(wire.LOG, 1, b"\x01" + b"z" * 256), {"payload": 1}, None, ""),
        ("error_short", fb(wire.ERROR, 1, b"\x01\x00"), {"payload": 1}, None, ""),
        ("command_empty", fb(wire.COMMAND, 1, b""), {"payload": 1}, None, ""),
        ("sample_n_0", fb(wire.COMMAND, 1, b"\x01\x00\x10\x00\x01\x00\x00\x00"), {"payload": 1}, None, ""),
        (
            "sample_n_65",
            fb(wire.COMMAND, 1, b"\x01\x41\x10\x00\x01\x00\x00\x00"),
            {"payload": 1},
            None,
            "more than MAX_SAMPLES",
        ),
        ("hello_request_with_args", fb(wire.COMMAND, 1, b"\x04\x00"), {"payload": 1}, None, ""),
        ("status_request_with_args", fb(wire.COMMAND, 1, b"\x0b\x00"), {"payload": 1}, None, ""),
        (
            "status_names_unsorted",
            fb(wire.STATUS, 1, b"\x02\x01b\x00\x00\x00\x00\x01a\x00\x00\x00\x00"),
            {"payload": 1},
            None,
            "one encoding per set of counters",
        ),
        ("status_truncated", fb(wire.STATUS, 1, b"\x01\x05boots\x01\x00"), {"payload": 1}, None, ""),
        ("status_name_upper", fb(wire.STATUS, 1, b"\x01\x01A\x00\x00\x00\x00"), {"payload": 1}, None, ""),
        ("set_heading_short", fb(wire.COMMAND, 1, b"\x05\x28\x23\x00"), {"payload": 1}, None, "3 bytes"),
        ("set_heading_long", fb(wire.COMMAND, 1, b"\x05" + bytes(5)), {"payload": 1}, None, ""),
        (
            "set_calibration_47_bytes",
            fb(wire.COMMAND, 1, b"\x06" + bytes(47)),
            {"payload": 1},
            None,
            "12 float32 or nothing",
        ),
        (
            "magraw_gain_8",
            fb(wire.MAGRAW, 1, bytes.fromhex("00000801000200030000")),
            {"payload": 1},
            None,
            "",
        ),
        (
            "magraw_flags_2",
            fb(wire.MAGRAW, 1, bytes.fromhex("00000101000200030002")),
            {"payload": 1},
            None,
            "",
        ),
        (
            "fingerprint_missing_anchor_with_value",
            fb(wire.FINGERPRINT, 1, anchor_missing_with_value),
            {"payload": 1},
            None,
            "n 0 but a mean: a made-up value for a missing anchor",
        ),
        (
            "fingerprint_heard_anchor_sentinel",
            fb(wire.FINGERPRINT, 1, anchor_heard_sentinel),
            {"payload": 1},
            None,
            "n 1 but the missing sentinel",
        ),
        ("fingerprint_duplicate_anchor", fb(wire.FINGERPRINT, 1, dup_anchor), {"payload": 1}, None, ""),
        (
            "fingerprint_17_anchors",
            fb(
                wire.FINGERPRINT,
                1,
                bytes.fromhex("000000000000000011")
                + b"".join(bytes([i]) + bytes.fromhex("0000800000") for i in range(17))
                + b"\x00",
            ),
            {"payload": 1},
            None,
            "more than MAX_ANCHORS",
        ),
        (
            "fingerprint_mag_reserved_flag",
            fb(wire.FINGERPRINT, 1, bytes(9) + b"\x10"),
            {"payload": 1},
            None,
            "",
        ),
        (
            "fingerprint_mag_flags_without_present",
            fb(wire.FINGERPRINT, 1, bytes(9) + b"\x02"),
            {"payload": 1},
            None,
            "",
        ),
        (
            "fingerprint_mag_n_above_raw",
            fb(wire.FINGERPRINT, 1, bytes(9) + b"\x01\x01\x01\x00" + bytes(24)),
            {"payload": 1},
            None,
            "n valid 1 of 0 raw samples",
        ),
        ("fingerprint_trailing_byte", fb(wire.FINGERPRINT, 1, bytes(10) + b"\x00"), {"payload": 1}, None, ""),
        (
            "fingerprint_truncated_mag",
            fb(wire.FINGERPRINT, 1, bytes(9) + b"\x01\x00\x01"),
            {"payload": 1},
            None,
            "",
        ),
        (
            "overlong_run",
            b"\x01" * (wire.MAX_ENCODED + 1) + b"\x00" + ack,
            {"overlong": 1},
            None,
            "longer than MAX_ENCODED: dropped without buffering; the next frame survives",
        ),
        (
            "longest_accepted_run",
            b"\x01" * wire.MAX_ENCODED + b"\x00",
            {"length": 1},
            None,
            "exactly MAX_ENCODED bytes is buffered and decoded: 2064 zero bytes, longer than MAX_FRAME",
        ),
    ]
    out = []
    for name, stream, reasons, peer_version, note in cases:
        d = wire.Deframer()
        got = d.feed(stream)
        want = {k: 0 for k in wire.REJECT_NAMES}
        want.update(reasons)
        stats = d.stats()
        assert {k: stats[k] for k in wire.REJECT_NAMES} == want, (name, stats)
        assert d.peer_version == peer_version, name
        out.append(
            {
                "name": name,
                "note": note,
                "stream": stream.hex(),
                "frames_ok": d.frames_ok,
                "frames_bad": d.frames_bad,
                "bytes_dropped": d.bytes_dropped,
                "rejects": reasons,
                "peer_version": peer_version,
                "messages": to_json([list(m) for m in got]),
            }
        )
    return out


# ------------------------------------------------------------------------ calibrated averaging


def _f32_fraction(v: float) -> Fraction:
    import numpy as np

    return Fraction(float(np.float32(v)))  # the float32 nearest v, exactly


def _dec_cos_sin(cdeg: int) -> tuple[int, int]:
    """round(cos, sin * 2**30) of cdeg centidegrees, by a 60-digit decimal Taylor series (halves away)."""
    with localcontext() as ctx:
        ctx.prec = 60
        pi = Decimal("3.14159265358979323846264338327950288419716939937510582097494")
        x = Decimal(cdeg) * pi / Decimal(18000)
        # reduce to (-pi, pi] so the series converges quickly
        while x > pi:
            x -= 2 * pi
        c = s = Decimal(0)
        term = Decimal(1)
        k = 0
        while abs(term) > Decimal(10) ** -58 or k < 4:
            if k % 2 == 0:
                c += term if k % 4 == 0 else -term
            else:
                s += term if k % 4 == 1 else -term
            k += 1
            term = term * x / k
        scale = Decimal(2) ** 30
        return (
            int((c * scale).quantize(Decimal(1), rounding=ROUND_HALF_UP)),
            int((s * scale).quantize(Decimal(1), rounding=ROUND_HALF_UP)),
        )


def ref_mag_cal(raw, gain, m, b_ut, heading_cdeg):
    """The calibrated (and world-frame) averaging rule of docs/protocol.md section 5, in Fractions."""
    lsb = GAIN_LSB_PER_GAUSS[gain]
    mq = [_round_half_away(_f32_fraction(v) * 2**20) for v in m]
    bq = [_round_half_away(_f32_fraction(v) * 1000) for v in b_ut]
    valid = [s for s in raw if OVERFLOW not in s]
    overflow = len(valid) != len(raw)
    n = len(valid)
    if n == 0:
        return 0, None, (0, 0, 0), overflow
    rows = []
    for c in valid:
        d = [Fraction(c[i] * 100000, lsb) - bq[i] for i in range(3)]
        v = [sum(Fraction(mq[3 * j + i], 2**20) * d[i] for i in range(3)) for j in range(3)]
        if heading_cdeg is not None:
            cq, sq = _dec_cos_sin(heading_cdeg)
            cf, sf = Fraction(cq, 2**30), Fraction(sq, 2**30)
            v = [cf * v[0] - sf * v[1], sf * v[0] + cf * v[1], v[2]]
        rows.append(v)
    mean, spread = [], []
    for axis in range(3):
        mu = sum(r[axis] for r in rows) / n
        mean.append(_round_half_away(mu))
        if n > 1:
            spread.append(_sqrt_round(sum((r[axis] - mu) ** 2 for r in rows) / (n - 1)))
        else:
            spread.append(0)
    return n, tuple(mean), tuple(spread), overflow


def calibrated_vectors() -> tuple[list[dict], list[dict]]:
    import numpy as np

    rng = random.Random(20261215)
    a = np.array([[1.06, 0.03, -0.02], [0.03, 0.95, 0.02], [-0.02, 0.02, 1.02]])  # the lab robot's iron
    lab_m = [float(np.float32(v)) for v in np.linalg.inv(a).ravel()]
    lab_b = [14.0, -9.5, 6.0]
    ident = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    field = [
        (rng.randint(-20, 20) + 320, rng.randint(-20, 20) - 150, rng.randint(-20, 20) - 470)
        for _ in range(10)
    ]
    cases = [
        ("identity_is_raw", 1, field, ident, [0.0, 0.0, 0.0], None, "M = I, b = 0: the raw rule's numbers"),
        ("hard_iron_only", 1, field, ident, [14.0, -9.5, 6.0], None, "the mean moves by -b"),
        ("lab_iron", 1, field, lab_m, lab_b, None, "the lab robot's soft and hard iron"),
        ("lab_iron_heading_90", 1, field, lab_m, lab_b, 9000, "world frame: (x, y) -> (-y, x)"),
        ("lab_iron_heading_12345", 1, field, lab_m, lab_b, 12345, "123.45 deg"),
        ("lab_iron_heading_35999", 5, field, lab_m, lab_b, 35999, "359.99 deg, gain 5"),
        (
            "with_overflow",
            1,
            [(OVERFLOW, 0, 0)] + field[:4],
            lab_m,
            lab_b,
            4500,
            "overflowed sample left out",
        ),
        ("all_overflow", 1, [(OVERFLOW, 0, 0)], lab_m, lab_b, 4500, "no valid sample: mean None"),
        ("one_sample", 7, [(2047, -2048, 100)], lab_m, lab_b, 27000, "n 1: spread 0, full scale"),
        (
            "mean_tie",
            1,
            [(0, 0, 0), (0, 0, 0)],
            ident,
            [0.0005, -0.0015, 0.0025],
            None,
            "b rounds to whole nT",
        ),
        (
            "max_64",
            3,
            [
                (rng.randint(-2048, 2047), rng.randint(-2048, 2047), rng.randint(-2048, 2047))
                for _ in range(wire.MAX_SAMPLES)
            ],
            lab_m,
            lab_b,
            31000,
            "MAX_SAMPLES samples",
        ),
    ]
    out = []
    for name, gain, raw, m, b, heading, note in cases:
        cal = sampling.calibration(m, b)
        rot = None if heading is None else sampling.cos_sin_cdeg(heading)
        got = sampling.mag_stats(raw, gain, cal, rot)
        assert got == ref_mag_cal(raw, gain, m, b, heading), name
        n, mean, spread, overflow = got
        out.append(
            {
                "name": name,
                "note": note,
                "gain": gain,
                "raw": [list(s) for s in raw],
                "m": m,
                "b_ut": b,
                "heading_cdeg": heading,
                "n": n,
                "mean_nt": list(mean) if mean is not None else None,
                "spread_nt": list(spread),
                "overflow": overflow,
            }
        )
    headings = []
    for cdeg in (
        0,
        1,
        100,
        3000,
        4499,
        4500,
        4501,
        6000,
        8999,
        9000,
        12345,
        18000,
        22500,
        27000,
        33333,
        35999,
    ):
        got = sampling.cos_sin_cdeg(cdeg)
        assert got == _dec_cos_sin(cdeg), cdeg
        headings.append({"name": f"cdeg_{cdeg}", "heading_cdeg": cdeg, "cos_q30": got[0], "sin_q30": got[1]})
    return out, headings


def cobs_vectors():
    out = []
    for name, data, enc in COBS_EXAMPLES:
        assert wirehost.cobs_encode(data) == enc, name
        assert wirehost.cobs_decode(enc) == data, name
        out.append({"name": name, "data": data.hex(), "encoded": enc.hex()})
    return out


def build() -> dict:
    assert wire.MAX_FRAME == wire.HEADER_LEN + wire.MAX_PAYLOAD + wire.CRC_LEN
    assert wire.MAX_ENCODED == wire.MAX_FRAME + wire.MAX_FRAME // 254 + 1
    rssi, mag = averaging_vectors()
    mag_cal, headings = calibrated_vectors()
    return {
        "protocol_version": wire.VERSION,
        "about": "Golden vectors of the magfuse wire protocol (docs/protocol.md), written by "
        'tools/gen_wire_vectors.py. Bytes are {"hex": ...}; frames include the 0x00 delimiter.',
        "messages": message_vectors(),
        "rejects": reject_vectors(),
        "cobs": cobs_vectors(),
        "rssi_stats": rssi,
        "mag_stats": mag,
        "mag_cal_stats": mag_cal,
        "heading": headings,
        "scans": scan_vectors(),
    }


def dumps(doc: dict) -> str:
    return json.dumps(doc, indent=1, ensure_ascii=False) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="fail if the committed vectors differ")
    args = ap.parse_args(argv)
    text = dumps(build())
    if args.check:
        if OUT.read_text(encoding="utf-8") != text:
            print(f"{OUT.name} differs from what the codec produces now", file=sys.stderr)
            return 1
        print(f"{OUT.name} is up to date")
        return 0
    OUT.write_text(text, encoding="utf-8")
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
