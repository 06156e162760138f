"""The int8 position model: read a model artifact (docs/model-format.md) and run it, on the board and the host.

    model = mlpq.load("model.mfq")                     # checks magic, version and CRC
    model.check(board_anchors, has_mag=True)           # ValueError naming any mismatch with the board
    x, y = model.predict(features.vector(model.feature_set, rssi, mag))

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

MAGIC = b"MFQM"
VERSION = 2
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
        """n values as a compact array (2 bytes per int16 on the board, not a list of objects)."""
        size = {"b": 1, "B": 1, "h": 2, "i": 4, "f": 4}[code]
        v = array(code)
        for k in range(0, n, 64):  # in slices, so loading never needs one large temporary tuple
            m = min(64, n - k)
            for e in struct.unpack_from("<" + code * m, self.buf, self.o + size * k):
                v.append(e)
        self.o += size * n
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
        d, h = r.take("<BH")
        self.d, self.h = d, h
        self.in_a = r.array("f", d)
        self.in_c = r.array("f", d)
        # Weight planes: hi rows, then lo rows. The fast path reads them in place as 2 x (rows) int8 rows.
        self.w1_raw = bytes(buf[r.o : r.o + 2 * h * d])
        self.w1 = r.array("b", h * d)
        self.w1_lo = r.array("b", h * d)
        self.b1 = r.array("i", h)
        self.r1 = r.array("f", h)
        self.r1_lo = array("f", [v / 128 for v in self.r1])  # exact: a power of two
        lut_n = r.one("<H")
        if lut_n < 2:
            raise ValueError("model artifact has a tanh table of " + str(lut_n) + " entries")
        self.lut = r.array("h", lut_n)
        self.w2_raw = bytes(buf[r.o : r.o + 4 * h])
        self.w2 = r.array("b", 2 * h)
        self.w2_lo = r.array("b", 2 * h)
        self.b2 = r.array("i", 2)
        self.r2 = r.array("f", 2)
        self.r2_lo = array("f", [v / 128 for v in self.r2])
        self.c2 = r.array("f", 2)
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
        d, hi, lo, lut = self.d, self.w1, self.w1_lo, self.lut
        top = len(lut) - 1
        out = []
        for j in range(self.h):
            s_hi = self.b1[j]
            s_lo = 0
            base = j * d
            for i in range(d):
                s_hi += hi[base + i] * q[i]
                s_lo += lo[base + i] * q[i]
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
        """int16 activations -> the four output accumulators [hi x, hi y, lo x, lo y] (b2 in the hi ones)."""
        h, hi, lo = self.h, self.w2, self.w2_lo
        acc = [self.b2[0], self.b2[1], 0, 0]
        for o in range(2):
            base = o * h
            for j in range(h):
                acc[o] += hi[base + j] * a[j]
                acc[2 + o] += lo[base + j] * a[j]
        return acc

    def position(self, acc):
        """(x, y) in metres: each output's hi and lo accumulators scaled, plus the de-scaling offset."""
        r, r_lo, c = self.r2, self.r2_lo, self.c2
        return acc[0] * r[0] + acc[2] * r_lo[0] + c[0], acc[1] * r[1] + acc[3] * r_lo[1] + c[1]

    def predict(self, vec):
        """(x, y) in metres for one raw feature vector."""
        return self.position(self.outputs(self.hidden(self.quantize(vec))))


def load(path):
    with open(path, "rb") as f:
        return Model(f.read())
