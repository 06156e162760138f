"""Property tests of the host Deframer: over 100k random and mutated byte streams, nothing escapes.

Each stream is checked against an oracle that knows nothing of the Deframer. The oracle splits the stream at
0x00. Each non-empty run is either the COBS encoding of one of the valid frames put in, or it is not. A valid
frame must come out, in order. Anything else must be counted in frames_bad, with its bytes in bytes_dropped.
A run that a mutation left decoding to the very same frame (a COBS variant) counts as intact. Any other
accepted run would be a CRC-32 collision, with probability 2**-32 per run.

Each Hypothesis example feeds STREAMS_PER_EXAMPLE streams. The first is built from what Hypothesis drew, so
it shrinks. The others are built in the same way by a random.Random seeded from the draw, so they are
reproducible. The runs are derandomized: a run that passes once passes again.
"""

from __future__ import annotations

import json
import random
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from magfuse.fw import wire

pytestmark = pytest.mark.slow  # 100k streams: a minute of CPU; test_wire.py's frame tests stay quick

DOC = json.loads((Path(__file__).resolve().parent / "vectors" / "wire.json").read_text(encoding="utf-8"))
POOL = [bytes.fromhex(v["frame"])[:-1] for v in DOC["messages"]]  # 10 to 1551 bytes, mean 114
STREAMS_PER_EXAMPLE = 4
EXAMPLES = {"garbage": 9000, "mutated": 10000, "interleaved": 7000}  # x 4 streams: 104k streams in all
STREAMS = {k: 0 for k in EXAMPLES}
REJECTED = {k: 0 for k in EXAMPLES}  # bad frames seen: a vacuous run (nothing ever rejected) fails


def ref_cobs_decode(seg: bytes) -> bytes | None:
    """A second COBS decoder, written from the definition: None if the block structure is broken."""
    out = bytearray()
    i = 0
    while i < len(seg):
        code = seg[i]
        if code == 0 or i + code > len(seg):
            return None
        out += seg[i + 1 : i + code]
        i += code
        if code < 0xFF and i < len(seg):
            out.append(0)
    return bytes(out)


# The decoded bytes of each valid frame -> the (type, seq, message) the Deframer must return for it. The
# messages come from wire.decode, which test_wire.py checks field by field against the vectors.
EXPECTED = {ref_cobs_decode(enc): wire.decode(enc) for enc in POOL}
BY_ENCODING = {enc: EXPECTED[ref_cobs_decode(enc)] for enc in POOL}


def oracle(stream: bytes, max_encoded: int):
    """(messages that must come out, bad frames, bytes dropped, over-long runs), by the definition alone."""
    good, bad, dropped, overlong = [], 0, 0, 0
    for run in stream.split(b"\x00")[:-1]:  # what follows the last delimiter is still pending
        if not run:
            continue
        msg = None
        if len(run) > max_encoded:
            overlong += 1
        else:
            msg = BY_ENCODING.get(run) or EXPECTED.get(ref_cobs_decode(run))
        if msg is None:
            bad += 1
            dropped += len(run)
        else:
            good.append(msg)
    return good, bad, dropped, overlong


def check(stream: bytes, chunk: int, max_encoded: int = wire.MAX_ENCODED):
    """Feed the stream in pieces of `chunk` bytes and hold the Deframer to the oracle."""
    if chunk == 1 and len(stream) > 300:
        chunk = 3  # byte-by-byte on short streams only: the cost is per feed() call
    d = wire.Deframer(max_encoded)
    got = []
    for i in range(0, len(stream), chunk):
        got += d.feed(stream[i : i + chunk])  # raises nothing, or the test fails
        assert len(d._buf) <= d.max_encoded, "the buffer stays bounded"
    good, bad, dropped, overlong = oracle(stream, max_encoded)
    assert got == good
    assert (d.frames_ok, d.frames_bad, d.bytes_dropped) == (len(good), bad, dropped)
    assert d.rejects[wire.REJECT_OVERLONG] == overlong
    assert sum(d.rejects) == d.frames_bad
    return good, bad


def _settings(kind: str):
    return settings(
        max_examples=EXAMPLES[kind],
        derandomize=True,
        database=None,
        deadline=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )


CHUNK_SIZES = (1, 2, 5, 17, 64, 255, 1 << 20)
# Small receive buffers too (a board deframing only commands), so over-long runs happen in garbage.
BUFFER_SIZES = (16, 100, wire.MAX_ENCODED)
SEEDS = st.integers(0, 2**32 - 1)


# ---------------------------------------------------------------------------------------- stream makers
# Each maker turns a byte string (Hypothesis's draw, or random bytes) into a stream: the bytes are a small
# program, so a draw that shrinks towards zeros shrinks the stream towards something simple.


def garbage_stream(prog: bytes) -> bytes:
    """Random bytes, with zeros made common so that they cut the stream into many short runs."""
    out = bytearray(prog)
    for i in range(0, len(out), 7):
        if out[i] < 40:
            out[i] = 0
    return bytes(out)


KINDS = ("flip", "truncate", "insert", "delete", "replace", "duplicate")


def mutate(frame: bytes, prog: bytes) -> bytes:
    """Apply the mutations that prog encodes, 4 bytes each: kind, position (u16), value."""
    b = bytearray(frame)
    for j in range(0, len(prog) - 3, 4):
        if not b:
            break
        kind = KINDS[prog[j] % len(KINDS)]
        p = (prog[j + 1] | prog[j + 2] << 8) % len(b)
        val = prog[j + 3]
        if kind == "flip":
            b[p] ^= 1 << (val % 8)
        elif kind == "truncate":
            del b[p:]
        elif kind == "insert":
            b.insert(p, val)
        elif kind == "delete":
            del b[p]
        elif kind == "replace":
            b[p] = val
        else:
            b[p:p] = b[p : p + 1 + val % 8]
    return bytes(b)


def mutated_stream(prog: bytes) -> tuple[bytes, list[bytes]]:
    """Up to 6 valid frames, each with 0 to 3 mutations; returns the stream and the untouched frames."""
    pieces, untouched = [], []
    i = 0
    while i + 2 <= len(prog) and len(pieces) < 6:
        frame = POOL[prog[i] % len(POOL)]
        n_mut = prog[i + 1] % 4
        piece = mutate(frame, prog[i + 2 : i + 2 + 4 * n_mut])
        i += 2 + 4 * n_mut
        pieces.append(piece)
        if n_mut == 0:
            untouched.append(frame)
    return b"".join(p + b"\x00" for p in pieces), untouched


def interleaved_stream(prog: bytes, noise: list[bytes], tail: bytes) -> tuple[bytes, list[bytes]]:
    """Valid frames with garbage between them that ends in a delimiter (what a sender's leading 0x00 gives)."""
    frames = [POOL[b % len(POOL)] for b in prog[:6]] or [POOL[0]]
    parts = []
    for k, frame in enumerate(frames):
        parts.append(noise[k % len(noise)] + b"\x00" + frame + b"\x00" if noise else frame + b"\x00")
    return b"".join(parts) + tail, frames


def _subsequence(want: list, got: list) -> bool:
    it = iter(got)
    return all(any(w == g for g in it) for w in want)


def _random_bytes(rng: random.Random, n: int) -> bytes:
    return rng.randbytes(rng.randrange(n + 1))


# ---------------------------------------------------------------------------------------------- tests


@_settings("garbage")
@given(st.binary(max_size=600), st.sampled_from(CHUNK_SIZES), st.sampled_from(BUFFER_SIZES), SEEDS)
def _garbage(prog, chunk, max_encoded, seed):
    rng = random.Random(seed)
    for k in range(STREAMS_PER_EXAMPLE):
        stream = garbage_stream(prog if k == 0 else _random_bytes(rng, 600))
        if k:
            chunk = rng.choice(CHUNK_SIZES)
            max_encoded = rng.choice(BUFFER_SIZES)
        _, bad = check(stream, chunk, max_encoded)
        STREAMS["garbage"] += 1
        REJECTED["garbage"] += bad
        for run in stream.split(b"\x00"):
            if run:
                try:
                    wire.decode(run)
                except wire.FrameError:
                    pass  # the one exception decode() may raise


def test_random_streams_never_escape():
    _garbage()
    assert STREAMS["garbage"] >= EXAMPLES["garbage"] * STREAMS_PER_EXAMPLE
    assert REJECTED["garbage"] >= EXAMPLES["garbage"]


@_settings("mutated")
@given(st.binary(min_size=2, max_size=80), st.sampled_from(CHUNK_SIZES), SEEDS)
def _mutated(prog, chunk, seed):
    rng = random.Random(seed)
    for k in range(STREAMS_PER_EXAMPLE):
        stream, untouched = mutated_stream(prog if k == 0 else _random_bytes(rng, 80))
        good, bad = check(stream, chunk if k == 0 else rng.choice(CHUNK_SIZES))
        STREAMS["mutated"] += 1
        REJECTED["mutated"] += bad
        # The frames no mutation touched all come out, in order, among whatever else survived intact.
        assert _subsequence([BY_ENCODING[f] for f in untouched], good)


def test_mutated_frames_are_rejected_and_counted():
    _mutated()
    assert STREAMS["mutated"] >= EXAMPLES["mutated"] * STREAMS_PER_EXAMPLE
    assert REJECTED["mutated"] >= EXAMPLES["mutated"]


@_settings("interleaved")
@given(
    st.binary(max_size=6),
    st.lists(st.binary(max_size=120), max_size=4),
    st.binary(max_size=40),
    st.sampled_from(CHUNK_SIZES),
    SEEDS,
)
def _interleaved(prog, noise, tail, chunk, seed):
    rng = random.Random(seed)
    for k in range(STREAMS_PER_EXAMPLE):
        if k:
            prog = _random_bytes(rng, 6)
            noise = [_random_bytes(rng, 120) for _ in range(rng.randrange(5))]
            tail = _random_bytes(rng, 40)
            chunk = rng.choice(CHUNK_SIZES)
        stream, frames = interleaved_stream(prog, noise, tail)
        good, bad = check(stream, chunk)
        STREAMS["interleaved"] += 1
        REJECTED["interleaved"] += bad
        assert _subsequence([BY_ENCODING[f] for f in frames], good), "every valid frame is recovered"


def test_valid_frames_interleaved_with_garbage_are_all_recovered():
    _interleaved()
    assert STREAMS["interleaved"] >= EXAMPLES["interleaved"] * STREAMS_PER_EXAMPLE
    assert REJECTED["interleaved"] >= EXAMPLES["interleaved"]
