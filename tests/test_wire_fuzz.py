"""Property tests of the host Deframer: over 100k random and mutated byte streams, nothing escapes.

Each stream is checked against an oracle that knows nothing of the Deframer (tests/fuzzing.py, shared with
tools/bench_robustness.py): a valid frame put in must come out, in order; anything else must be counted in
frames_bad, with its bytes in bytes_dropped.

Each Hypothesis example feeds STREAMS_PER_EXAMPLE streams. The first is built from what Hypothesis drew, so
it shrinks. The others are built in the same way by a random.Random seeded from the draw, so they are
reproducible. The runs are derandomized: a run that passes once passes again.
"""

from __future__ import annotations

import random

import pytest
from fuzzing import (
    BY_ENCODING,
    garbage_stream,
    interleaved_stream,
    mutated_stream,
    oracle,
    random_bytes,
)
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from magfuse.fw import wire

pytestmark = pytest.mark.slow  # 100k streams: a minute of CPU; test_wire.py's frame tests stay quick

STREAMS_PER_EXAMPLE = 4
EXAMPLES = {"garbage": 9000, "mutated": 10000, "interleaved": 7000}  # x 4 streams: 104k streams in all
STREAMS = {k: 0 for k in EXAMPLES}
REJECTED = {k: 0 for k in EXAMPLES}  # bad frames seen: a vacuous run (nothing ever rejected) fails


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


def _subsequence(want: list, got: list) -> bool:
    it = iter(got)
    return all(any(w == g for g in it) for w in want)


# ---------------------------------------------------------------------------------------------- tests


@_settings("garbage")
@given(st.binary(max_size=600), st.sampled_from(CHUNK_SIZES), st.sampled_from(BUFFER_SIZES), SEEDS)
def _garbage(prog, chunk, max_encoded, seed):
    rng = random.Random(seed)
    for k in range(STREAMS_PER_EXAMPLE):
        stream = garbage_stream(prog if k == 0 else random_bytes(rng, 600))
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
        stream, untouched = mutated_stream(prog if k == 0 else random_bytes(rng, 80))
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
            prog = random_bytes(rng, 6)
            noise = [random_bytes(rng, 120) for _ in range(rng.randrange(5))]
            tail = random_bytes(rng, 40)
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
