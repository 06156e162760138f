"""The int8 position model: read a model artifact (docs/model-format.md) and run it, on the board and the host.

    model = mlpq.load("model.mfq")                     # checks magic, version and CRC
    model.check(board_anchors, has_mag=True)           # ValueError naming any mismatch with the board
    x, y = model.predict(features.vector(model.feature_set, rssi, mag))

The output is either the position itself (head 0, the paper's two linear outputs) or logits over floor cells
(head 1, magfuse's mlp-cells) turned into a position by a softmax over the cells' centroids.
The model is data loaded at run time, not generated code, so a new model needs no reflash. Arithmetic:
int16 inputs; each layer's weights as two int8 planes (coarse + fine, w = s (hi + lo / 128)) with one scale
per neuron, each plane's products summed in an int32 accumulator; tanh from a small int16 table with linear
interpolation; int16 hidden activations. The few float products are evaluated in double precision wherever
they run (CPython and the unix port compute bit for bit the same; the ESP32's single-precision floats can
move a rounding step). The same file runs under CPython, which makes it the host's int8 reference.
"""

import struct
from array import array
from binascii import crc32
from math import exp

MAGIC = b"MFQM"
VERSION = 3
MAX_BYTES = 65536  # the largest artifact a board accepts (it holds the upload, the new and the old model)
HEAD_POSITION = 0  # two outputs: x, y in metres
HEAD_CELLS = 1  # C outputs: logits over floor cells; the position is the softmax-weighted mean of centroids
Q_IN = 32767  # inputs in [-1, 1] -> int16
Q_H = 32767  # tanh table values in [-1, 1] -> int16


def _round(v):
    """Round half away from zero, identically in both interpreters."""
    return int(v + 0.5) if v >= 0 else -int(0.5 - v)


class Reader:
    def __init__(self, buf):
        self.buf = buf
        self.o = 0

    def take(self, fmt):
        v = struct.unpack_from(fmt, self.buf, self.o)
        self.o += struct.calcsize(fmt)
        return v

    def one(self, fmt):
        return self.take(fmt)[0]

    def array(self, code, n):
        """n little-endian values as a compact array (one byte per int8 on the board, not a list of objects).

        array(code, bytes) copies the raw bytes in both interpreters; both the ESP32 and the host are
        little-endian."""
        size = {"b": 1, "B": 1, "h": 2, "i": 4, "f": 4}[code]
        end = self.o + size * n
        v = array(code, bytes(self.buf[self.o : end]))
        self.o = end
        return v


class Model:
    """A parsed artifact: see docs/model-format.md for the fields."""

    def __init__(self, buf):
        if len(buf) < 12 or bytes(buf[:4]) != MAGIC:
            raise ValueError("not a magfuse model artifact (bad magic)")
        (stored,) = struct.unpack_from("<I", buf, len(buf) - 4)
        if crc32(memoryview(buf)[:-4]) & 0xFFFFFFFF != stored:
            raise ValueError("model artifact is corrupt or truncated (CRC mismatch)")
        r = Reader(buf)
        r.o = 4
        self.version = r.one("<B")
        if self.version != VERSION:
            raise ValueError(
                "model artifact version " + str(self.version) + "; this firmware reads " + str(VERSION)
            )
        n = r.one("<B")
        self.feature_set = bytes(r.take("<" + str(n) + "s")[0]).decode()
        na = r.one("<B")
        self.anchor_ids = list(r.array("B", na))
        self.floor_dbm = r.one("<f")
        d, h, head, c = r.take("<BHBH")
        if head not in (HEAD_POSITION, HEAD_CELLS) or c < 2 or (head == HEAD_POSITION and c != 2):
            raise ValueError("model artifact has an unknown output head " + str(head) + " with " + str(c))
        self.d, self.h, self.head, self.c = d, h, head, c
        self.in_a = r.array("f", d)
        self.in_c = r.array("f", d)
        # Each layer's two weight planes as one array: the hi rows, then the lo rows (the fast path's layout).
        self.w1 = r.array("b", 2 * h * d)
        self.b1 = r.array("i", h)
        self.r1 = r.array("f", h)
        self.r1_lo = array("f", [v / 128 for v in self.r1])  # exact: a power of two
        lut_n = r.one("<H")
        if lut_n < 2:
            raise ValueError("model artifact has a tanh table of " + str(lut_n) + " entries")
        self.lut = r.array("h", lut_n)
        self.w2 = r.array("b", 2 * c * h)
        self.b2 = r.array("i", c)
        self.r2 = r.array("f", c)
        self.r2_lo = array("f", [v / 128 for v in self.r2])
        self.c2 = r.array("f", c)
        self.centroids = r.array("f", 2 * c if head == HEAD_CELLS else 0)
        self.cov = r.array("f", 3)
        if r.o != len(buf) - 4:
            raise ValueError("model artifact has " + str(len(buf) - 4 - r.o) + " unexpected bytes")

    def check(self, anchor_ids, has_mag):
        """Refuse a model the board cannot feed: other anchors, or a magnetic feature set without a sensor."""
        if list(anchor_ids) != self.anchor_ids:
            raise ValueError(
                "model is for anchors " + str(self.anchor_ids) + ", the board has " + str(list(anchor_ids))
            )
        if self.feature_set != "rssi" and not has_mag:
            raise ValueError("model uses '" + self.feature_set + "' but the board has no magnetometer")

    def quantize(self, vec):
        """Raw feature vector -> int16 inputs."""
        q = []
        for i in range(self.d):
            z = self.in_a[i] * vec[i] + self.in_c[i]
            z = 1.0 if z > 1.0 else (-1.0 if z < -1.0 else z)
            q.append(_round(z * Q_IN))
        return q

    def hidden(self, q):
        """int16 inputs -> int16 tanh activations of the hidden layer.

        Neuron j's table index t is in 1/256 entries; the activation interpolates linearly between the two
        entries around it, with odd symmetry for negative t, and saturates at the table's end."""
        d, w, lut = self.d, self.w1, self.lut
        lo = self.h * d  # where the lo plane starts
        top = len(lut) - 1
        out = []
        for j in range(self.h):
            s_hi = self.b1[j]
            s_lo = 0
            base = j * d
            for i in range(d):
                s_hi += w[base + i] * q[i]
                s_lo += w[lo + base + i] * q[i]
            t = _round(s_hi * self.r1[j] + s_lo * self.r1_lo[j])
            neg = t < 0
            if neg:
                t = -t
            k = t >> 8
            if k >= top:
                v = lut[top]
            else:
                v = lut[k]
                v += ((lut[k + 1] - v) * (t & 255) + 128) >> 8
            out.append(-v if neg else v)
        return out

    def outputs(self, a):
        """int16 activations -> the 2C output accumulators: C hi ones (b2 in them), then C lo ones."""
        h, w = self.h, self.w2
        acc = list(self.b2) + [0] * self.c
        for o in range(2 * self.c):
            base = o * h
            s = 0
            for j in range(h):
                s += w[base + j] * a[j]
            acc[o] += s
        return acc

    def values(self, acc):
        """The C outputs: each one's hi and lo accumulators scaled, plus its offset (x, y in metres for the
        position head, logits for the cells head)."""
        r, r_lo, off, c = self.r2, self.r2_lo, self.c2, self.c
        return [acc[o] * r[o] + acc[c + o] * r_lo[o] + off[o] for o in range(c)]

    def position(self, acc):
        """(x, y) in metres: the two outputs, or the cells' centroids weighted by the softmax of the logits."""
        v = self.values(acc)
        if self.head == HEAD_POSITION:
            return v[0], v[1]
        top = max(v)
        cen = self.centroids
        sw = sx = sy = 0.0
        for o in range(self.c):
            p = exp(v[o] - top)
            sw += p
            sx += p * cen[2 * o]
            sy += p * cen[2 * o + 1]
        return sx / sw, sy / sw

    def predict(self, vec):
        """(x, y) in metres for one raw feature vector."""
        return self.position(self.outputs(self.hidden(self.quantize(vec))))


def load(path):
    with open(path, "rb") as f:
        return Model(f.read())
