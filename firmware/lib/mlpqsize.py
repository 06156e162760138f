"""What a loaded model holds on a 32-bit board's heap (ESP32), predicted from its artifact's header: the host's
half of mlpq (host-only, magfuse.board.HOST_ONLY: the node learns its heap by MemoryError, and this code
would hold heap a model needs). The host reaches it as mlpq.resident_bytes and mlpq.header.

    mlpqsize.resident_bytes(**mlpqsize.header(data))   # bytes, the FastModel's (fast=True) by default

tests/test_model_heap.py holds it to the 32-bit unix port.
"""

try:  # the host imports this file as magfuse.fw.mlpqsize
    from .mlpq import (
        _SIZE,
        AP_BYTES,
        HEAD_CELLS,
        HEAD_POSITION,
        LUT_PIECE,
        Model,
        count,
        rows_per_chunk,
        rows_per_piece,
    )
except ImportError:
    from mlpq import (
        _SIZE,
        AP_BYTES,
        HEAD_CELLS,
        HEAD_POSITION,
        LUT_PIECE,
        Model,
        count,
        rows_per_chunk,
        rows_per_piece,
    )


def _blocks(n):
    """Heap bytes of an allocation of n bytes on a 32-bit board: whole GC blocks of 16 bytes."""
    return (n + 15) // 16 * 16


def _arr(code, n):
    """Heap bytes of an array of n items on a 32-bit board: the object (one block) and its items."""
    return 16 + (_blocks(_SIZE[code] * n) if n else 0)


def _rows(code, n, per, width=1):
    """Heap bytes of n rows of width items kept as a list of arrays of per rows (mlpq.Model._rows) on a
    32-bit board: the list (room for 4 items at least) and each array."""
    full, rest = divmod(n, per)
    return (
        16
        + _blocks(4 * max(4, full + (1 if rest else 0)))
        + full * _arr(code, per * width)
        + (_arr(code, rest * width) if rest else 0)
    )


def _plane(c, h):
    """Heap bytes of one int8 weight plane of c rows of h on a 32-bit board (arrays of rows_per_chunk(h) rows)."""
    return _rows("b", c, rows_per_chunk(h), h)


def _neurons(w, h):
    """Heap bytes of a layer of w neurons on h inputs beside its weights: its biases, multipliers and shifts,
    each a list of arrays of rows_per_piece(h) neurons."""
    per = rows_per_piece(h)
    return _rows("i", w, per) + _rows("H", w, per) + _rows("B", w, per)


# The part of a loaded model on a 32-bit board that does not grow with its size: the instance, its attribute
# table (its size steps with the attribute count) and the floor_dbm float, per (head, fast), measured on the
# 32-bit unix port (a model loaded after the process's first, every feature set and depth alike), plus
# _MARGIN: the first FastModel load of a process holds 16 bytes more once, and a stray GC block may stay.
# tests/test_model_heap.py holds resident_bytes to measurement: _MARGIN above it, to the block.
_MARGIN = 32
_FIXED = {
    (HEAD_POSITION, False): 288 + _MARGIN,
    (HEAD_POSITION, True): 288 + _MARGIN,
    (HEAD_CELLS, False): 288 + _MARGIN,  # its track list's lattice and _logit step the table
    (HEAD_CELLS, True): 352 + _MARGIN,
}


# A scan model's instance attribute aps steps its attribute table only on the fast path's position head
# (its 29 attributes fill a table of 29 slots: the next holds 37, 64 bytes more); measured on the 32-bit
# port (tests/test_scan_position.py).
_SCAN_ATTR = {(HEAD_POSITION, True): 64}


# The feature-set names the node holds interned (qstrs) by the time a model's name is read: "rssi" (mlpq's
# check compares it) and the magnetic sets alone (features.MAG_WIDTH's keys; mlpq.load imports the checks'
# module, which imports features, before the read). Reading an interned name gives the qstr and allocates
# nothing; any other name (the "rssi+..." sets: in features only inside its SETS tuple, a constant that
# mpy-cross stores as str objects) is a str object and its bytes' data, kept. The scan sets count as not
# interned: "scan:rci" is, once a scan model's checks have imported scanfeatvec (32 bytes over after that).
INTERNED = ("rssi", "bxbybz", "bxy_bz", "bxyz")


def _name(name_len, feature_set):
    """Heap bytes of the feature-set name on a 32-bit board: none for an INTERNED one, else the str (one
    block) and its data; without the name itself (feature_set None), as if not interned (an upper bound)."""
    return 0 if feature_set in INTERNED else 16 + _blocks(name_len + 1)


def _floats(n):
    """Heap bytes of a list of n boxed floats on a 32-bit board."""
    return 16 + _blocks(4 * n) + 16 * n


def resident_bytes(
    d,
    h,
    head,
    c,
    lut_n=769,
    n_anchors=8,
    name_len=11,
    fast=True,
    out_planes=2,
    deep=(),
    n_aps=0,
    compass=False,
    feature_set=None,
):
    """Heap bytes a loaded model holds on a 32-bit board (ESP32): each array's object (one 16-byte GC block)
    and its items (in whole blocks), the lists of floats, the feature-set string and the anchor list, the
    fixed part, and with fast the FastModel's preallocated buffers. Arguments: the header fields (header());
    out_planes, the output layer's int8 planes (1 or 2); deep, the widths of the hidden layers after the
    first (h wide); n_aps, a scan model's APs (its AP table: a bytes object of AP_BYTES each); compass, a
    version-9 artifact's compass part (an array of 4 i16 in the tracking list); feature_set, the name itself
    (exact; without it, as from header() alone, the name counts as not interned: 32 bytes over for an
    INTERNED one). Exact to the block on the 32-bit port: _MARGIN above each load measured
    (tests/test_model_heap.py)."""
    n = _FIXED[(head, bool(fast))] + _name(name_len, feature_set) + 16 + _blocks(4 * max(4, n_anchors))
    n += _SCAN_ATTR.get((head, bool(fast)), 0) + 16 + _blocks(AP_BYTES * n_aps + 1) if n_aps else 0
    # a hidden layer's weights: the list of its two planes (32 bytes), each a list of arrays of rows
    n += 2 * _floats(d) + 32 + 2 * _plane(h, d) + _neurons(h, d)
    n += 16 + _blocks(4 * max(4, len(deep)))  # the list of the deeper layers (room for 4 at least)
    prev = widest = h
    for w in deep:  # each: a list of its four arrays
        n += 16 + 16 + 32 + 2 * _plane(w, prev) + _neurons(w, prev)
        prev = w
        widest = w if w > widest else widest
    n += _rows("h", lut_n, LUT_PIECE) + out_planes * _plane(c, prev) + _arr("i", c) + _arr("f", 3)
    n += 16 + _blocks(4 * 11) + 16 * (5 if head == HEAD_POSITION else 6)  # the tracking list and its floats
    n += _arr("h", 4) if compass else 0
    if head == HEAD_POSITION:
        n += 2 * _floats(c) + _floats(4)
    else:
        n += _arr("H", c) + _arr("B", c) + _floats(4) + _arr("h", 2 * c) + _arr("H", c) + _arr("i", c)
    if fast:
        n += _arr("h", d) + 32 + _arr("h", widest) + _arr("i", out_planes * c)  # 32: the activations' list
        n += _arr("I", 2 * ((lut_n + LUT_PIECE - 1) // LUT_PIECE))  # the table's pieces' addresses
        n += _arr("h", widest) if deep else 0  # the second activation buffer of a deeper network
        if head == HEAD_CELLS:
            n += _arr("i", 5)
    return n


def header(data):
    """The header fields of an artifact's bytes as a dict (d, h, head, c, lut_n, n_anchors, name_len,
    out_planes, deep, a scan model's n_aps, compass), for resident_bytes (the name by its length: add
    feature_set=mlpq.Model(data).feature_set for the exact count); ValueError as Model gives for a damaged
    one."""
    m = Model(data)
    out = {
        "d": m.d,
        "h": m.h,
        "head": m.head,
        "c": m.c,
        "lut_n": count(m.lut),
        "n_anchors": len(m.anchor_ids),
        "name_len": len(m.feature_set),
        "out_planes": m.out_planes,
        "deep": [count(layer[1]) for layer in m.deep],
    }
    if m.aps is not None:
        out["n_aps"] = len(m.aps) // AP_BYTES
    if m.track[10] is not None:
        out["compass"] = True
    return out
