"""The int8 position model: read a model artifact (docs/model-format.md) and run it, on the board and the host.

    model = mlpq.load("model.mfq")                     # read in blocks: the file is never held in RAM
    model = mlpq.load("model.mfq", mlpq_fast.FastModel)  # the board's viper path, same results
    model = mlpq.Model(data)                           # from bytes (the host's int8 reference)
    model.check(board_anchors, has_mag=True)           # ValueError naming any mismatch with the board
    x, y = model.predict(features.vector(model.feature_set, rssi, mag))

The output is either the position itself (head 0, the paper's two linear outputs) or logits over floor cells
(head 1, magfuse's mlp-cells) turned into a position by a softmax over the cells' centroids.
The model is data loaded at run time, not generated code, so a new model needs no reflash. It has 1 to 5
hidden layers, all tanh or all ReLU, the inputs clipped by one rule (IN_CLIP) and head 0's position to the
artifact's bound, as the host's float model does. Arithmetic: int16 inputs; each layer's weights as two int8 planes (coarse + fine, w = s (hi + lo / 128)) with one scale
per neuron, each plane's products summed in an int32 accumulator (the cells head's output layer: one plane,
the header says); every rescaling an integer multiply and
shift (requant); tanh from a small int16 table with linear interpolation (ReLU: a clamp); int16 hidden
activations; for the
cells head an integer softmax (base-2 exponent from two 32-entry tables) and integer centroid sums. Floats
remain only where a constant few are needed: the D input scalings and the final x, y. The same file runs
under CPython, which makes it the host's int8 reference; CPython and MicroPython compute bit for bit the same.

Loading reads the header with small reads, allocates each array once at its exact size and fills it with
readinto, computing the CRC-32 as it goes; no array is longer than CHUNK_BYTES (the cells head's arrays of
its C outputs aside): the weight planes, the tanh table and each layer's biases and rescalings are lists
of such arrays. Refusals are ValueError with one sentence, and a MemoryError propagates. resident_bytes() (the host's, mlpqsize) predicts the heap a loaded model holds on a
32-bit board.
"""

import gc
import os
import struct
import sys
from array import array
from binascii import crc32

MAGIC = b"MFQM"
VERSION = 7  # an anchor model's artifact: what the exporter writes for it (the lowest version that holds it)
VERSION_SCAN = 8  # version 7 and an AP table after the anchors: a scan model (docs/model-format.md)
# 9: version 7 and the compass's part (8 bytes) at the tracking section's end: trackcompass.VERSION; 10:
# version 7 with its parts (the compass's, optional, and the field map's: trackfieldpart.VERSION). Literals
# here, as no constant more in this module's globals, which the booted node holds
SCAN_SETS = ("scan:dbm", "scan:rci")  # a scan model's feature sets: 1 and 2 inputs per AP (scanfeatvec)
AP_BYTES = 7  # an AP table's entry: BSSID (6 bytes), channel (u8)
MAX_BYTES = 65536  # the largest artifact a board accepts
HEAD_POSITION = 0  # two outputs: x, y in metres
HEAD_CELLS = 1  # C outputs: logits over floor cells; the position is the softmax-weighted mean of centroids
Q_IN = 32767  # inputs in [-IN_CLIP, IN_CLIP] -> int16
# The one input clipping rule of host and board: min-max scaled inputs (training range -> [-1, 1]) are clipped
# to [-IN_CLIP, IN_CLIP]; the artifact's in_a, in_c map that interval onto +-Q_IN, whose clamp applies it.
IN_CLIP = 2.0
ACT_TANH = 0  # the hidden layers' activation (header byte): tanh from the table
ACT_RELU = 1  # max(0, .) in int16 units of each neuron's own range (no table: lut_n = 0)
MAX_LAYERS = 5  # hidden layers an artifact may hold
Q_H = 32767  # tanh table values in [-1, 1] -> int16
LUT_MAX_N = 1025  # the longest tanh table: indices saturate below 2^18, which requant's clamp keeps
M_LIMIT = 1 << 14  # requant multipliers are below this (their products with 16-bit halves fit an int32)
LOGIT_BITS = 10  # cells logits are in 1/1024 of a base-2 exponent
# 2^(-i/32) and 2^(-i/1024) in Q15 (i = 0..31): the integer softmax's exponent tables (tests check them)
EXP2_HI = array(
    "H",
    (32768, 32066, 31379, 30706, 30048, 29405, 28774, 28158, 27554, 26964, 26386, 25821, 25268, 24726, 24196, 23678,
     23170, 22674, 22188, 21713, 21247, 20792, 20347, 19911, 19484, 19066, 18658, 18258, 17867, 17484, 17109, 16743),
)  # fmt: skip
EXP2_LO = array(
    "H",
    (32768, 32746, 32724, 32702, 32679, 32657, 32635, 32613, 32591, 32569, 32547, 32525, 32503, 32481, 32459, 32437,
     32415, 32393, 32371, 32349, 32327, 32306, 32284, 32262, 32240, 32218, 32196, 32175, 32153, 32131, 32109, 32088),
)  # fmt: skip

_MPY = sys.implementation.name == "micropython"
_SIZE = {"b": 1, "B": 1, "h": 2, "H": 2, "i": 4, "I": 4, "f": 4}


def requant(u, m, s):
    """floor((clamp(u, +-2^(s+5)) * m + 2^(s-1)) / 2^s): an integer times m / 2^s, rounded (half up).

    The clamp keeps the board's 32-bit arithmetic exact; it only bites where the result is far beyond any
    table index or logit that matters (|result| >= 2^18 since m >= 2^13 whenever s <= 25)."""
    if s <= 25:
        lim = 1 << (s + 5)
        u = lim if u > lim else (-lim if u < -lim else u)
    return (u * m + (1 << (s - 1))) >> s


def new_array(code, n):
    """A zeroed array of n items allocated once at its exact size (MicroPython fills it from a range, which
    makes no temporary; CPython from bytes)."""
    if _MPY:
        return array(code, range(n))
    return array(code, bytes(_SIZE[code] * n))


# No array of a loaded model (the arrays of the cells head's C outputs aside) is longer than this many bytes:
# every weight plane is read into arrays of whole rows, and each layer's biases, multipliers and shifts and
# the tanh table into arrays of as many items, of at most CHUNK_BYTES each. The booted node's free heap is
# mostly runs shorter than 1 KB (on the 32-bit port ~23 of its ~36 KB; two runs longer), so a model of 1 KB
# arrays found no room where one of 256-byte arrays loads (tests/test_board_limits.py), and a 1.5 KB table
# found none on a heap an I2C fault had broken up (tests/test_node_faults.py).
CHUNK_BYTES = 256
LUT_SHIFT = 7  # the tanh table's entry e is item e & LUT_MASK of its piece e >> LUT_SHIFT
LUT_PIECE = 1 << LUT_SHIFT  # entries a piece of the table holds (2 bytes each: CHUNK_BYTES)
LUT_MASK = LUT_PIECE - 1


def rows_per_chunk(h):
    """How many rows of h int8 weights one array of a plane holds: as many as fit CHUNK_BYTES (a row wider
    than that, of a layer on more than 256 inputs, is one array), at most as many int32 biases as do."""
    return max(1, CHUNK_BYTES // h) if h > 4 else CHUNK_BYTES // 4


def rows_per_piece(h):
    """How many neurons one array of the biases, multipliers and shifts of a layer on h inputs holds: the
    rows of whole arrays of its planes, as many as CHUNK_BYTES of int32 biases hold."""
    per = rows_per_chunk(h)
    return CHUNK_BYTES // 4 // per * per


def count(pieces):
    """The items of an array kept as a list of arrays (a layer's biases, the tanh table)."""
    n = 0
    for p in pieces:
        n += len(p)
    return n


TRACK_BYTES = 21  # the tracking section's fixed part (its cells head part: 8 + 2 C more)
TRACK_LATTICE_MAX = 1024  # the largest cell lattice the node's grid filter takes (track.py)


def deep_bytes(h, deep):
    """The bytes of the hidden layers after the first (widths deep, the first h wide): per layer its u16
    width, two weight planes, bias, multiplier and shift."""
    n = 0
    for w in deep:
        n += 2 + 2 * w * h + 7 * w
        h = w
    return n


def file_bytes(name_len, n_anchors, d, h, head, c, lut_n, out_planes=2, deep=()):
    """The size an artifact with these header fields has (docs/model-format.md); deep, the widths of the
    hidden layers after the first (the output layer takes the last). One expression, no local: a frame of
    more than 8 locals would be allocated on the heap at each call, which the load's peak feels."""
    return (
        4 + 1 + 1 + name_len + 1 + n_anchors + 4 + 1 + 2 + 1 + 2 + 1 + 2
        + 8 * d + 2 * h * d + 4 * h + 2 * h + h + deep_bytes(h, deep) + 2 + 2 * lut_n
        + out_planes * c * (deep[-1] if deep else h) + 4 * c
        + (8 * c + 16 if head == HEAD_POSITION else 3 * c + 16 + 4 * c)
        + 12 + TRACK_BYTES + (0 if head == HEAD_POSITION else 8 + 2 * c) + 4
    )  # fmt: skip


def _list(seq):
    """A list of seq's items allocated at its exact length (list(seq) may leave room to grow)."""
    out = [0] * len(seq)
    for i in range(len(seq)):
        out[i] = seq[i]
    return out


def _check_requant(m, s):
    """m, s: a layer's multipliers and shifts, each a list of arrays of the same lengths."""
    for k in range(len(m)):
        mk, sk = m[k], s[k]
        for i in range(len(mk)):
            if mk[i] >= M_LIMIT or sk[i] < 1 or sk[i] > 30:
                raise ValueError("model artifact has a rescaling out of range")


class _Source:
    """An artifact read from a stream, the running CRC-32 updated with every byte."""

    def __init__(self, f, size):
        self.f = f
        self.size = size
        self.got = 0
        self.crc = 0

    def take(self, fmt):
        n = struct.calcsize(fmt)
        b = self.f.read(n)
        if len(b) != n:
            raise ValueError("model artifact is corrupt or truncated (it ends early)")
        self.got += n
        self.crc = crc32(b, self.crc)
        return struct.unpack(fmt, b)

    def one(self, fmt):
        return self.take(fmt)[0]

    def array(self, code, n):
        """n little-endian values read straight into a new array (both the ESP32 and the host are
        little-endian), the array allocated once at its exact size."""
        if self.got + _SIZE[code] * n > self.size:  # checked before the allocation a damaged width asks for
            raise ValueError("model artifact is corrupt or truncated (it ends early)")
        return self.fill(new_array(code, n), _SIZE[code] * n)

    def fill(self, a, n):
        """Read the n bytes of the array a (allocated before) into it."""
        if n:
            k = self.f.readinto(a)
            if k != n:
                raise ValueError("model artifact is corrupt or truncated (it ends early)")
            self.got += k
            self.crc = crc32(a, self.crc)
        return a


class Model:
    """A parsed artifact: see docs/model-format.md for the fields.

    Model(data) parses and validates bytes; Model(None, stream, size) reads size bytes from a file object
    and leaves validate() and prepare() to its caller (mlpq.load, once the file is closed)."""

    # A scan model's AP table (version 8): AP_BYTES per AP, in input order, as bytes; an anchor model has
    # none (the class's None: no instance attribute, whose table would step an anchor model's heap).
    aps = None

    def __init__(self, buf=None, stream=None, size=None):
        if buf is not None:
            from io import BytesIO

            stream, size = BytesIO(buf), len(buf)
        self._read(_Source(stream, size))
        if buf is not None:  # from a stream (load), the checks and prepare() come once the file is closed
            validate(self)
            self.prepare()

    @property
    def out_planes(self):
        """The output layer's int8 planes: 2 (hi and lo, 15-bit weights) or 1 (hi alone; w2_lo is None)."""
        return 1 if self.w2_lo is None else 2

    def prepare(self):
        """Allocate what inference needs beyond the weights: the cells head's logits (FastModel: more)."""
        if self.head == HEAD_CELLS:
            self._logit = new_array("i", self.c)

    def _read(self, r):
        """Parse the artifact from r: every array allocated when the read reaches it, at most CHUNK_BYTES."""
        size = r.size
        if size < 12 or bytes(r.f.read(4)) != MAGIC:
            raise ValueError("not a magfuse model artifact (bad magic)")
        r.got, r.crc = 4, crc32(MAGIC)
        self.version = r.one("<B")
        if self.version < VERSION or self.version > 10:
            raise ValueError(
                "model artifact version "
                + str(self.version)
                + "; this firmware reads "
                + str(VERSION)
                + " to 10"
            )
        n = r.one("<B")
        try:
            self.feature_set = bytes(r.take("<" + str(n) + "s")[0]).decode()
        except UnicodeError:
            raise ValueError("model artifact has a feature set name that is not text") from None
        na = r.one("<B")
        self.anchor_ids = _list(r.take("<" + str(na) + "B"))
        extra = 8 if self.version == 9 else 0  # the compass's part, beyond what file_bytes counts
        parts = fnx = fny = nfree = 0
        if self.version == 10:  # its parts (bit 0: the compass's), the field map's lattice and free squares
            parts, fnx, fny, nfree = r.take("<BBBH")  # 49: these 5 bytes and trackfieldpart.PART_BYTES
            extra = 49 + (8 if parts & 1 else 0) + (fnx * fny + 7) // 8 + 3 * nfree
        if self.version == VERSION_SCAN:
            k = r.one("<B")
            extra += 1 + AP_BYTES * k
            self.aps = bytes(r.take("<" + str(AP_BYTES * k) + "s")[0])
        self.floor_dbm = r.one("<f")
        d, h, head, c, planes, layers, act = r.take("<BHBHBBB")
        if head not in (HEAD_POSITION, HEAD_CELLS) or c < 2 or (head == HEAD_POSITION and c != 2):
            raise ValueError("model artifact has an unknown output head " + str(head) + " with " + str(c))
        if planes < 1 or planes > 2:
            raise ValueError("model artifact has an output layer of " + str(planes) + " weight planes")
        if layers < 1 or layers > MAX_LAYERS or act > ACT_RELU:
            raise ValueError("model artifact has an unknown layer count or activation")
        self.d, self.h, self.head, self.c = d, h, head, c  # the plane count is w2_lo's: no attribute more
        self.act = act
        # Before any weight is allocated: the header must describe this many bytes (a damaged header would
        # otherwise ask for arrays the heap cannot hold). The table's length comes later; 0 is its least,
        # and each deeper layer at least one neuron wide (their widths come with them: _Source checks each).
        if extra + file_bytes(n, na, d, h, head, c, 0, planes) + 9 * (layers - 1) > size:
            raise ValueError(self._short(size, extra + file_bytes(n, na, d, h, head, c, 0, planes)))
        # q = round(clamp(in_a * x + in_c, -Q_IN, Q_IN)), ties to even. As lists of floats, not arrays: an
        # array's item is boxed anew at each read (a heap allocation on the board), a list's is not.
        self.in_a = _list(r.array("f", d))
        self.in_c = _list(r.array("f", d))
        # Each hidden layer's weights as [hi, lo], its two planes, each a list of arrays of whole rows (as
        # the output planes are: _chunks), and its biases, multipliers and shifts each a list of arrays of
        # rows_per_piece(d) neurons (_rows), the rows of whole arrays of the planes.
        self.w1 = [self._chunks(r, h, d), self._chunks(r, h, d)]
        self.b1 = self._rows(r, "i", h, rows_per_piece(d))
        self.m1 = self._rows(r, "H", h, rows_per_piece(d))
        self.s1 = self._rows(r, "B", h, rows_per_piece(d))
        # The deeper hidden layers: [w (arrays as w1's), b, m, s (lists of arrays as b1's)] each, on the
        # previous layer's width.
        self.deep = [None] * (layers - 1)
        widths = [0] * (layers - 1)
        prev = h
        for k in range(layers - 1):
            w = r.one("<H")
            if w < 1:
                raise ValueError("model artifact has an unknown layer count or activation")
            widths[k] = w
            ws = [self._chunks(r, w, prev), self._chunks(r, w, prev)]
            per = rows_per_piece(prev)
            self.deep[k] = [
                ws,
                self._rows(r, "i", w, per),
                self._rows(r, "H", w, per),
                self._rows(r, "B", w, per),
            ]
            prev = w
        lut_n = r.one("<H")
        if (act == ACT_TANH and (lut_n < 2 or lut_n > LUT_MAX_N)) or (act == ACT_RELU and lut_n):
            raise ValueError("model artifact has a tanh table of " + str(lut_n) + " entries")
        want = extra + file_bytes(n, na, d, h, head, c, lut_n, planes, widths)
        if want > size:
            raise ValueError(self._short(size, want))
        if want < size:
            raise ValueError("model artifact has " + str(size - want) + " unexpected bytes")
        self.lut = self._rows(r, "h", lut_n, LUT_PIECE)  # pieces of LUT_PIECE entries (count(self.lut))
        # The output planes as lists of arrays of whole rows, each at most CHUNK_BYTES: a board's heap,
        # fragmented by the firmware, has far fewer large free runs than it has free bytes (the node with
        # 39 KB free had no 10 KB run left for a second whole plane; the booted node's largest is ~7 KB,
        # ~2-4 KB once a model came over the link). One plane: w2_lo is None.
        self.w2 = self._chunks(r, c, prev)
        self.w2_lo = self._chunks(r, c, prev) if planes == 2 else None
        self.b2 = r.array("i", c)
        if head == HEAD_POSITION:
            self.r2 = _list(r.array("f", c))
            self.c2 = _list(r.array("f", c))
            self.bound = _list(r.array("f", 4))  # x_lo, y_lo, x_hi, y_hi: positions are clipped to it
        else:
            self.m2 = r.array("H", c)
            self.s2 = r.array("B", c)
            self.grid = _list(r.array("f", 4))  # x0, y0, kx, ky: centroid o is (x0 + kx cx_o, y0 + ky cy_o)
            self.centroids = r.array("h", 2 * c)
        self.cov = r.array("f", 3)
        self._read_track(r, head, c)
        # the compass's part: rc, rs, v_mm_s, still_nt, trackcompass.Compass's (it clamps them)
        if self.version == 9 or parts & 1:
            self.track[10] = r.array("h", 4)
        if self.version == 10:  # the field map's part: trackfield's spec
            try:
                from . import trackfieldpart
            except ImportError:
                import trackfieldpart
            self.track[11] = trackfieldpart.read_part(r, fnx, fny, nfree)
        crc = r.crc & 0xFFFFFFFF
        if r.one("<I") != crc:
            raise ValueError("model artifact is corrupt or truncated (CRC mismatch)")
        _check_requant(self.m1, self.s1)
        for layer in self.deep:
            _check_requant(layer[2], layer[3])
        if head == HEAD_CELLS:
            _check_requant([self.m2], [self.s2])

    def _read_track(self, r, head, c):
        """The tracking section: track = [temperature, v_max_mps, q, gate, odo_sigma_frac, reinit_after,
        cell_m, nx, ny (these three 0 for the position head), lattice, compass, field]: lattice, for the
        cells head each cell's square on the nx x ny lattice (an array of C u16), else None; compass, a
        version-9 artifact's compass part (read after this section: an array of 4 i16), else None; field, a
        version-10 artifact's field map (trackfieldpart.read_part's spec, read after the compass), else None."""
        t = r.take("<fffffB" if head == HEAD_POSITION else "<fffffBfHH")  # one read: the load's peak is tight
        if not (
            0 < t[0] <= 4 and 0 < t[1] <= 20 and 0 <= t[2] <= 100 and 0 < t[3] <= 1000 and 0 <= t[4] <= 1
        ):
            raise ValueError("model artifact has tracking parameters out of range")
        if t[5] < 1:
            raise ValueError("model artifact has tracking parameters out of range")
        if head == HEAD_POSITION:
            self.track = [t[0], t[1], t[2], t[3], t[4], t[5], 0, 0, 0, None, None, None]
            return
        n = t[7] * t[8]
        if not (0 < t[6] <= 1000) or n > TRACK_LATTICE_MAX:  # nx = ny = 0: no grid filter
            raise ValueError("model artifact has a cell grid the tracking filter cannot take")
        lat = r.array("H", c)  # in track, not an attribute of its own: the attribute table would step
        self.track = [t[0], t[1], t[2], t[3], t[4], t[5], t[6], t[7], t[8], lat, None, None]  # fmt: skip
        for o in range(c):
            if n and lat[o] >= n:
                raise ValueError("model artifact has a cell outside its grid")

    def cell_logits(self):
        """The cells head's C integer logits of the last inference (1/1024 of a base-2 exponent): what the
        grid filter (track.py) takes, without a second pass."""
        return self._logit

    @staticmethod
    def _chunks(r, c, h):
        """A plane of c rows of h int8 weights: a list of arrays of rows_per_chunk(h) rows."""
        return Model._rows(r, "b", c, rows_per_chunk(h), h)

    @staticmethod
    def _rows(r, code, n, per, width=1):
        """n rows of width items of type code read from r as a list of arrays of per rows (the last may hold
        fewer)."""
        out = [None] * ((n + per - 1) // per)
        k = 0
        while k < len(out):  # not a range: its iterator would be one more allocation per list
            out[k] = r.array(code, (min(n, (k + 1) * per) - k * per) * width)
            k += 1
        return out

    @staticmethod
    def _short(size, want):
        return (
            "model artifact is corrupt or truncated ("
            + str(size)
            + " bytes, its header needs "
            + str(want)
            + ")"
        )

    def check(self, anchor_ids, has_mag):
        """Refuse a model the board cannot feed: other anchors, or a magnetic feature set without a sensor.
        A scan model takes neither (its inputs are the building's APs, which any board's Wi-Fi scans)."""
        if self.aps is not None:
            return
        if list(anchor_ids) != self.anchor_ids:
            raise ValueError(
                "model is for anchors " + str(self.anchor_ids) + ", the board has " + str(list(anchor_ids))
            )
        if self.feature_set != "rssi" and not has_mag:
            raise ValueError("model uses '" + self.feature_set + "' but the board has no magnetometer")

    @property
    def h_out(self):
        """The width of the last hidden layer: what the output layer takes."""
        return count(self.deep[-1][1]) if self.deep else self.h

    # The plain path's inference, the host's int8 reference: its code is mlpqplain's, imported at the first
    # plain inference. The board's FastModel overrides all four, so the booted node never holds it.

    def quantize(self, vec):
        """Raw feature vector -> int16 inputs."""
        return _plain().quantize(self, vec)

    def hidden(self, q):
        """int16 inputs -> int16 activations of the last hidden layer (every layer in turn)."""
        return _plain().hidden(self, q)

    def outputs(self, a):
        """int16 activations -> the output accumulators: C hi ones (b2 in them), then with two planes C lo
        ones."""
        return _plain().outputs(self, a)

    def softmax_sums(self, acc):
        """The cells head in integers: (sw, sx_hi, sx_lo, sy_hi, sy_lo), the softmax weights' sum and the
        weighted centroid sums split at 2^16 (so each fits an int32 on the board)."""
        return _plain().softmax_sums(self, acc)

    def position(self, acc):
        """(x, y) in metres: the two outputs, or the cells' centroids weighted by the softmax of the logits."""
        c = self.c
        if self.head == HEAD_POSITION:
            r, off, b = self.r2, self.c2, self.bound
            if self.out_planes == 1:
                x, y = acc[0] * r[0] + off[0], acc[1] * r[1] + off[1]
            else:
                x = (acc[0] + (acc[c] >> 7)) * r[0] + off[0]
                y = (acc[1] + (acc[c + 1] >> 7)) * r[1] + off[1]
            x = b[0] if x < b[0] else (b[2] if x > b[2] else x)  # clipped to the artifact's box
            return x, (b[1] if y < b[1] else (b[3] if y > b[3] else y))
        # within the centroids' hull: a mean weighted by the softmax
        return self.centre(self.softmax_sums(acc))

    def centre(self, s):
        """(x, y) from softmax_sums' five integers: a constant few float operations."""
        g = self.grid
        return (
            g[0] + g[2] * (s[1] * 65536.0 + s[2]) / s[0],
            g[1] + g[3] * (s[3] * 65536.0 + s[4]) / s[0],
        )

    def predict(self, vec):
        """(x, y) in metres for one raw feature vector."""
        return self.position(self.outputs(self.hidden(self.quantize(vec))))


def _plain():
    try:  # the host imports this file as magfuse.fw.mlpq, the board as the top-level mlpq
        from . import mlpqplain
    except ImportError:
        import mlpqplain
    return mlpqplain


def _checks():
    try:  # the host imports this file as magfuse.fw.mlpq, the board as the top-level mlpq
        from . import mlpqcheck
    except ImportError:
        import mlpqcheck
    return mlpqcheck


def scan_inputs(m):
    """The inputs a scan model's AP table takes, the table checked (scanfeatvec.inputs, what its positioning
    imports anyway): mlpqcheck's, here so that its code stays out of the checks' module for anchor models."""
    try:
        from . import scanfeatvec
    except ImportError:
        import scanfeatvec
    return scanfeatvec.inputs(m)


def validate(m, profile=None):
    """ValueError with one sentence for a parsed artifact the board cannot run as it is (mlpqcheck.validate:
    its feature set, anchors, width, floats, accumulators and outputs; with a board profile, its heap).
    Model() calls it on every parse: the node checks at MODEL_COMMIT and at boot, the host wherever it reads
    an artifact.

    On the board the checks' module is imported for the check and let go after it: its code (4 KB on the
    32-bit port) would otherwise stay on a heap that has no room to spare, for a check made once per load."""
    try:
        _checks().validate(m, profile)
    finally:
        if _MPY:
            sys.modules.pop("mlpqcheck", None)
            sys.modules.pop("trackfieldpart", None)  # a version-10 part's reading and checks


def load(path, cls=None):
    """The model of class cls (default Model; the node passes mlpq_fast.FastModel) read from the file at path
    in blocks, never holding the whole artifact in RAM. ValueError for a refused artifact; MemoryError when
    the heap cannot hold it; OSError when the file cannot be read.

    The checks' module comes in before the model's first array: its code (its largest piece 577-640 bytes
    on the 32-bit port, the load's largest allocation: docs/model-format.md, "Loading and heap") takes its
    room before the model's arrays break up the heap's free runs (imported after the weights, it found no
    run left on the 32-bit port beside a model of the budget's size), and goes when the model is checked."""
    size = os.stat(path)[6]
    try:
        _checks()
        with open(path, "rb") as f:
            m = (cls or Model)(None, f, size)
        gc.collect()  # the file object and the header reads go before the checks run
        validate(m)
    finally:
        if _MPY:
            sys.modules.pop("mlpqcheck", None)
    m.prepare()
    return m


try:  # the host's half (host-only): what a model holds on a board's heap
    from .mlpqsize import _arr, header, resident_bytes  # noqa: F401
except ImportError:  # the board (no package): never imported there
    pass
