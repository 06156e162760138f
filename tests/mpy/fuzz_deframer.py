"""Feed byte streams to the firmware's Deframer under whatever interpreter runs this; print what came out.

    MICROPYPATH=tests/mpy:firmware/lib micropython tests/mpy/fuzz_deframer.py STREAMS

STREAMS has one stream a line: `chunk max_encoded hex`. For each, one line: `ok bad dropped digests`, the
Deframer's frames_ok, frames_bad and bytes_dropped, and the digest of each message it returned (digest():
the CRC-32 of the message encoded again, the same in both interpreters), comma-separated (`-` for none);
`crash NAME` if feed() raised. The host holds each line to
the oracle of tests/fuzzing.py (tools/bench_robustness.py). Then `done N`.
"""

import gc
import sys
from binascii import crc32, unhexlify

try:
    import wire
    import wirehost  # noqa: F401 - the host's half of the codec, added to wire's tables
except ImportError:  # CPython on the host (tools/bench_robustness.py): the same file, as magfuse.fw
    from magfuse.fw import wire


def digest(mtype, seq, msg):
    """The CRC-32 of the message's frame as wire.encode makes it again, as 8 hex digits."""
    return f"{crc32(wire.encode(mtype, seq, msg)) & 0xFFFFFFFF:08x}"


def run(line):
    chunk, max_encoded, hexed = line.split()
    chunk = int(chunk)
    stream = unhexlify(hexed)
    del hexed
    d = wire.Deframer(int(max_encoded))
    got = []
    try:
        for i in range(0, len(stream), chunk):
            got.extend(d.feed(stream[i : i + chunk]))
    except Exception as e:  # the one outcome the host counts as a crash
        return "crash " + type(e).__name__
    del stream
    gc.collect()  # the digests are the bench's, not the board's: give them the heap the stream held
    digests = ",".join(digest(*m) for m in got) or "-"
    return " ".join((str(d.frames_ok), str(d.frames_bad), str(d.bytes_dropped), digests))


def main(path):
    n = 0
    with open(path) as f:
        for line in f:
            if line.strip():
                out = run(line)
                del line
                print(out)
                n += 1
    print("done", n)


if __name__ == "__main__":
    main(sys.argv[1])
