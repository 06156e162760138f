"""Malformed int8 artifacts with a valid CRC: what tests/test_artifact_validation.py and
tools/bench_robustness.py feed the host's and the node's parser (mlpq.Model, mlpqcheck.validate).

    good = base_artifact()                  # a small RSSI model of the room's five anchors (seed 0)
    for name, data, fragment in malformed(good): ...   # each must be refused with a sentence holding fragment

Each malformed artifact is the good one with one field changed (or one built from a FloatMLP that the export
serialises without judging it), its CRC made valid again, so only the parser and the validation stand
between it and the node's positioning loop. Offsets come from the artifact's own header (docs/model-format.md).
"""

from __future__ import annotations

import random
import struct
from binascii import crc32

import fuzzing
import numpy as np

from magfuse.export import FloatMLP, int8_artifact
from magfuse.fw import mlpq

ROOM_ANCHORS = [1, 2, 3, 4, 5]


def recrc(data: bytes) -> bytes:
    """data with its last four bytes replaced by the CRC-32 of the rest: a transfer-valid artifact."""
    return data[:-4] + struct.pack("<I", crc32(data[:-4]) & 0xFFFFFFFF)


def float_model(seed=0, feature_set="rssi", anchors=ROOM_ANCHORS, d=None, h=6, cells=0) -> FloatMLP:
    """A small one-hidden-layer model with random weights (seed) over realistic input ranges: RSSI in
    -95 .. -35 dBm, the field in -60 .. 60 uT; positions over the room (0 .. 4.5 m by 0 .. 3.5 m)."""
    rng = np.random.default_rng(seed)
    if d is None:
        from magfuse.fw import features

        d = features.width(feature_set, len(anchors))
    lo = np.array([-95.0] * len(anchors) + [-60.0] * (d - len(anchors)))[:d]
    hi = np.array([-35.0] * len(anchors) + [60.0] * (d - len(anchors)))[:d]
    w1, b1 = rng.normal(0, 0.8, (h, d)), rng.normal(0, 0.3, h)
    if cells:
        cent = rng.uniform((0, 0), (4.5, 3.5), (cells, 2))
        w2, b2 = rng.normal(0, 1.5, (cells, h)), rng.normal(0, 0.5, cells)
        y_lo, y_hi = -np.ones(2), np.ones(2)
    else:
        cent = None
        w2, b2 = rng.normal(0, 0.5, (2, h)), rng.normal(0, 0.1, 2)
        y_lo, y_hi = np.zeros(2), np.array([4.5, 3.5])
    cov = np.array([0.25, 0.0, 0.2])
    return FloatMLP(feature_set, list(anchors), -100.0, lo, hi, w1, b1, w2, b2, y_lo, y_hi, cov, cent)


def base_artifact(seed=0, cells=0) -> bytes:
    """The good artifact the malformed ones are made from: RSSI of the room's five anchors, 6 hidden."""
    return int8_artifact(float_model(seed, cells=cells))


class Layout:
    """Byte offsets of an artifact's fields, from its header (docs/model-format.md)."""

    def __init__(self, data: bytes):
        self.name_len = data[5]
        self.name_at = 6
        self.na_at = 6 + self.name_len
        self.na = data[self.na_at]
        self.ids_at = self.na_at + 1
        self.floor_at = self.ids_at + self.na
        self.dims_at = self.floor_at + 4  # D u8, H u16, head u8, C u16, P u8, L u8, act u8
        d, h, head, c, planes, layers, _ = struct.unpack_from("<BHBHBBB", data, self.dims_at)
        assert layers == 1, "Layout knows one hidden layer"
        self.d, self.h, self.head, self.c, self.planes = d, h, head, c, planes
        self.in_a = self.dims_at + 9
        self.in_c = self.in_a + 4 * d
        self.w1 = self.in_c + 4 * d
        self.b1 = self.w1 + 2 * h * d
        self.m1 = self.b1 + 4 * h
        self.s1 = self.m1 + 2 * h
        self.lut_n_at = self.s1 + h
        self.lut_n = struct.unpack_from("<H", data, self.lut_n_at)[0]
        self.lut = self.lut_n_at + 2
        self.w2 = self.lut + 2 * self.lut_n
        self.b2 = self.w2 + planes * c * h
        after = self.b2 + 4 * c
        if head == mlpq.HEAD_POSITION:
            self.r2, self.c2 = after, after + 4 * c
            self.cov = after + 8 * c + 16  # after the position bound
        else:
            self.grid = after + 3 * c
            self.cov = self.grid + 16 + 4 * c


def patched(data: bytes, at: int, fmt: str, *values) -> bytes:
    """data with struct fmt packed at offset at, the CRC made valid again."""
    b = bytearray(data)
    struct.pack_into(fmt, b, at, *values)
    return recrc(bytes(b))


def _rename(data: bytes, name: bytes) -> bytes:
    lay = Layout(data)
    return recrc(data[:5] + bytes([len(name)]) + name + data[lay.na_at :])


def malformed(good: bytes) -> list[tuple[str, bytes, str]]:
    """(name, CRC-valid artifact, a fragment of the sentence that refuses it): 22 cases, one field each."""
    lay = Layout(good)
    nan, inf = float("nan"), float("inf")
    out = [
        # The four (#15): what `magfuse export` wrote with exit 0 and the node crashed on.
        (
            "six-anchors-for-eight-inputs",
            int8_artifact(float_model(feature_set="rssi+bxbybz", anchors=[1, 2, 3, 4, 5, 6], d=8)),
            "inputs",
        ),  # fmt: skip
        ("feature-set-bogus", _rename(good, b"bogus"), "unknown feature set 'bogus'"),
        ("feature-set-newline", _rename(good, b"rssi\n"), "unknown feature set 'rssi\\n'"),  # one line
        ("nan-input-scaling", patched(good, lay.in_a, "<f", nan), "input scaling of nan"),
        ("1e300-output-scaling", patched(good, lay.r2, "<f", inf), "output scaling of inf"),  # 1e300 as f32
        # Truncated sections and wrong shapes.
        ("truncated-before-crc", recrc(good[:-24] + good[-4:]), "corrupt or truncated"),
        ("truncated-header", recrc(good[: lay.in_a + 8] + b"\0\0\0\0"), "corrupt or truncated"),
        ("extra-bytes", recrc(good[:-4] + b"\0" * 8 + good[-4:]), "unexpected bytes"),
        ("inputs-one-more", patched(good, lay.dims_at, "<B", lay.d + 1), "tanh table"),  # read out of step
        ("position-head-3-outputs", patched(good, lay.dims_at + 4, "<H", 3), "output head"),
        ("three-weight-planes", patched(good, lay.dims_at + 6, "<B", 3), "weight planes"),
        ("tanh-table-of-1", patched(good, lay.lut_n_at, "<H", 1), "tanh table"),
        # Anchors, feature set, floats.
        ("duplicate-anchors", patched(good, lay.ids_at + 1, "<B", good[lay.ids_at]), "twice"),
        ("feature-set-not-text", _rename(good, b"\xff\xfe\xfd\xfc"), "feature set"),
        ("floor-nan", patched(good, lay.floor_at, "<f", nan), "floor"),
        ("floor-above-zero", patched(good, lay.floor_at, "<f", 20.0), "floor"),
        ("covariance-inf", patched(good, lay.cov + 4, "<f", -inf), "covariance of -inf"),
        ("variance-negative", patched(good, lay.cov, "<f", -1.0), "negative variance"),
        # Integers the board's 32-bit arithmetic cannot hold, and outputs no POSITION carries.
        ("bias-overflows-int32", patched(good, lay.b1, "<i", 2**31 - 1), "32-bit accumulators"),
        ("tanh-entry-32768", patched(good, lay.lut + 2 * (lay.lut_n - 1), "<h", -32768), "tanh table entry"),
        ("rescaling-shift-0", patched(good, lay.s1, "<B", 0), "rescaling out of range"),
        ("outputs-beyond-position", patched(good, lay.r2, "<f", 1e20), "POSITION"),
    ]
    return out


def mutated(good: bytes, rng: random.Random, n: int) -> list[bytes]:
    """n CRC-valid artifacts, each good with one to four random mutations (fuzzing.mutate: flips, cuts,
    insertions, deletions, replacements, duplications) before its CRC, which is then made valid again;
    half of them mutate the header and the input scalings only (where a change is most often fatal)."""
    head = Layout(good).w1
    out = []
    for k in range(n):
        body = good[:-4]
        span = head if k % 2 else len(body)
        prog = bytearray()
        for _ in range(rng.randint(1, 4)):
            p = rng.randrange(span)
            prog += bytes((rng.randrange(256), p & 0xFF, p >> 8, rng.randrange(256)))
        out.append(recrc(fuzzing.mutate(body, bytes(prog)) + bytes(4)))
    return out
