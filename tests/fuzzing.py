"""Frame fuzzing shared by tests/test_wire_fuzz.py and tools/bench_robustness.py: the mutator, the stream
makers and the oracle that knows nothing of the Deframer.

The oracle splits a stream at 0x00. Each non-empty run is either the COBS encoding of one of the valid
frames put in (POOL, the golden vectors' messages), or it is not. A valid frame must come out, in order;
anything else must be counted in frames_bad, with its bytes in bytes_dropped. A run that a mutation left
decoding to the very same frame (a COBS variant) counts as intact. Any other accepted run would be a CRC-32
collision, with probability 2**-32 per run.
"""

from __future__ import annotations

import json
import random
from pathlib import Path

from magfuse.fw import wire

VECTORS = Path(__file__).resolve().parent / "vectors"
DOC = json.loads((VECTORS / "wire.json").read_text(encoding="utf-8"))
POOL = [bytes.fromhex(v["frame"])[:-1] for v in DOC["messages"]]  # 10 to 1551 bytes, mean 114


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


def mutate(data: bytes, prog: bytes) -> bytes:
    """Apply the mutations that prog encodes, 4 bytes each: kind, position (u16), value."""
    b = bytearray(data)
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


def random_bytes(rng: random.Random, n: int) -> bytes:
    """Between 0 and n random bytes."""
    return rng.randbytes(rng.randrange(n + 1))


def random_streams(rng: random.Random, count: int):
    """count (kind, stream) pairs, the three makers in turn, each from rng's random programs."""
    for k in range(count):
        kind = ("garbage", "mutated", "interleaved")[k % 3]
        if kind == "garbage":
            yield kind, garbage_stream(random_bytes(rng, 600))
        elif kind == "mutated":
            yield kind, mutated_stream(random_bytes(rng, 80))[0]
        else:
            noise = [random_bytes(rng, 120) for _ in range(rng.randrange(5))]
            yield kind, interleaved_stream(random_bytes(rng, 6), noise, random_bytes(rng, 40))[0]
