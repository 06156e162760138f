"""Export a trained model: the int8 artifact the board loads (docs/model-format.md), or a float ONNX graph.

    magfuse export --model model.json --format int8 --out model.mfq
    magfuse export --model model.json --format onnx --out model.onnx

The int8 export refuses, writing nothing, an artifact the board would refuse or could not run: the
firmware's own validation (mlpq.validate, firmware/lib/mlpqcheck.py: feature set, anchors, input width,
finite floats, accumulator ranges) and a loaded form that would not fit the board's heap (--board, default
esp32-generic): board_fit gives the resident heap of the model and its tracking filter (mlpq.resident_bytes,
trackheap.of_model) and the profile's model budget.

Both take the raw feature vector of magfuse.fw.features.vector (RSSI in anchor order with the floor for
anchors not heard, then the magnetic part) and include the input scaling and the output de-scaling, so
their output is metres.
"""

from __future__ import annotations

import argparse
import struct
from binascii import crc32
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from magfuse.atomic import atomic_write
from magfuse.errors import UserError
from magfuse.fw import boardprofile, mlpq

LUT_Q = 7  # tanh table step 1/128 (769 int16 entries up to 6), linearly interpolated by the reader
LUT_MAX = 6.0  # tanh(6) = 0.99998: beyond it the table saturates
IN_RANGE = mlpq.IN_CLIP  # scaled inputs are clipped to [-2, 2] (the one rule, mlpq.IN_CLIP), host and board
RELU_MARGIN = 4.0  # a ReLU neuron's int16 range: 4 x its largest activation over the training inputs


@dataclass
class FloatMLP:
    """The float model as trained: raw inputs -> [-1, 1] -> tanh layer -> linear layer -> metres, or, with
    centroids (mlp-cells), -> logits over cells -> softmax -> the probability-weighted mean of the centroids."""

    feature_set: str
    anchor_ids: list
    floor_dbm: float
    in_lo: np.ndarray  # (D,) training minima of the raw inputs
    in_hi: np.ndarray
    w1: np.ndarray  # (H, D)
    b1: np.ndarray  # (H,)
    w2: np.ndarray  # (C, H): C = 2 outputs, or C cells
    b2: np.ndarray  # (C,)
    y_lo: np.ndarray  # (2,) training minima of the targets (-1, -1 for cells: the logits are not scaled)
    y_hi: np.ndarray
    cov: np.ndarray  # (3,) xx, xy, yy of the position error, m^2
    centroids: np.ndarray | None = None  # (C, 2) metres: the cells head
    out_planes: int = 2  # int8 planes of the output layer in the artifact: 2 (15-bit weights) or 1 (8-bit)
    cell_m: float | None = None  # the cells head's square size (mlp-cells' cell_m), for the grid filter
    track: dict | None = None  # the tracking filter's parameters (the bundle's "track"; defaults if absent)
    deep: list = field(default_factory=list)  # the hidden layers after the first: (W, b) pairs
    activation: str = "tanh"  # every hidden layer's: "tanh" or "relu"
    act_max: list | None = None  # per hidden layer, each neuron's largest activation over the training inputs
    bound: np.ndarray | None = None  # position head: x_lo, y_lo, x_hi, y_hi the position is clipped to
    aps: list | None = None  # a scan model's APs in input order, [(bssid, channel)] (magfuse.scanexport)

    def layers(self) -> list:
        """Every hidden layer's (W, b), first to last."""
        return [(self.w1, self.b1), *self.deep]

    def position_bound(self) -> np.ndarray:
        """The box the position head's output is clipped to: the bound given, else the training targets'
        range plus magfuse.learn.mlp.BOUND_MARGIN_M each side."""
        if self.bound is not None:
            return np.asarray(self.bound, dtype=float)
        from magfuse.learn.mlp import BOUND_MARGIN_M

        return np.concatenate([self.y_lo - BOUND_MARGIN_M, self.y_hi + BOUND_MARGIN_M])

    @classmethod
    def from_model(
        cls, model, scaler, feature_set: str, anchor_ids, floor_dbm: float = -100.0, cov=None, track=None
    ):
        """The FloatMLP of a trained MLP (magfuse.learn.mlp or .cells; its hidden layers as
        magfuse.learn.network holds them) and its input scaler; track, the tracking filter's parameters (a
        bundle's "track" dict)."""
        cent = getattr(model, "centroids", None)  # the cells head: logits, no target scaling
        planes = int(getattr(model, "out_planes", 2))  # mlp-cells says how many its output layer takes
        y_lo, y_hi = (model.y_lo, model.y_hi) if cent is None else (-np.ones(2), np.ones(2))
        return cls(
            feature_set,
            list(anchor_ids),
            float(floor_dbm),
            scaler.lo,
            scaler.hi,
            model.W1,
            model.b1,
            model.W2,
            model.b2,
            y_lo,
            y_hi,
            np.zeros(3) if cov is None else np.asarray(cov, dtype=float),
            cent,
            planes,
            getattr(model, "cell_m", None),
            track,
            [
                (np.asarray(w, dtype=float), np.asarray(b, dtype=float))
                for w, b in getattr(model, "deep", None) or []
            ],
            getattr(model, "activation", "tanh"),
            getattr(model, "act_max", None),
        )

    def input_affine(self):
        span = self.in_hi - self.in_lo
        a = np.where(span > 0, 2.0 / np.where(span > 0, span, 1.0), 0.0)
        return a, np.where(span > 0, -a * self.in_lo - 1.0, 0.0)

    def output_affine(self):
        return (self.y_hi - self.y_lo) / 2.0, (self.y_hi + self.y_lo) / 2.0

    def hidden(self, x: np.ndarray) -> np.ndarray:
        """The last hidden layer's activations (N, H_L) of raw feature vectors x (N, D): inputs scaled and
        clipped to +-IN_RANGE, then every hidden layer."""
        from magfuse.learn.network import activate

        a, c = self.input_affine()
        h = np.clip(x * a + c, -IN_RANGE, IN_RANGE)
        for w, b in self.layers():
            h = activate(h @ w.T + b, self.activation)
        return h

    def predict(self, x: np.ndarray) -> np.ndarray:
        """Positions (N, 2) of raw feature vectors x (N, D): the hidden layers' activations, then the head
        (the position head's output clipped to position_bound)."""
        h = self.hidden(x)
        if self.centroids is not None:
            from magfuse.learn.cells import softmax_position

            return softmax_position(h @ self.w2.T + self.b2, self.centroids)
        ya, yc = self.output_affine()
        box = self.position_bound()
        return np.clip((h @ self.w2.T + self.b2) * ya + yc, box[:2], box[2:])


def from_bundle(b: dict, model, scaler) -> FloatMLP:
    """The FloatMLP of a bundle written by `magfuse train` (its model must be an MLP); a scan model's
    (feature set "scan:<set>") with its APs, or UserError for one the board cannot run (scanexport)."""
    cov = b["report"].get("error_cov_m2", [0.0, 0.0, 0.0])
    fset, aps, floor = b["feature_set"], None, b.get("floor_dbm", -100.0)
    if str(fset).startswith("scan:"):
        from magfuse.scanexport import board_scan

        fset, aps = board_scan(b)
    m = FloatMLP.from_model(model, scaler, fset, b["anchor_ids"], floor, cov, b.get("track"))
    m.aps = aps
    return m


def _f32(v) -> np.ndarray:
    return np.asarray(v, dtype="<f4")


def planes(w: np.ndarray, floor: float | np.ndarray = 0.0):
    """Each row of w as two int8 planes with one scale: w ~ s (hi + lo / 128), 15 significant bits where one
    int8 plane has 8; no scale below floor (per row). Returns (s, hi, lo)."""
    s = np.maximum(np.max(np.abs(w), axis=1) / 127.0, floor)
    s = np.where(s > 0, s, 1.0)
    hi = np.clip(np.round(w / s[:, None]), -127, 127)
    lo = np.clip(np.round((w / s[:, None] - hi) * 128), -127, 127)
    return s, hi.astype(np.int8), lo.astype(np.int8)


def requant_params(r: np.ndarray):
    """Each positive factor r as an integer multiplier and shift, r ~ m / 2^s with m in [2^13, 2^14) (14
    significant bits) where the shift allows, s in 1..30: mlpq.requant's operands. Returns (m, s)."""
    r = np.asarray(r, dtype=float)
    if not (np.all(r > 0) and np.all(np.isfinite(r))):
        raise UserError("a layer's scale is not a positive number; the model's weights are degenerate")
    s = np.clip(np.floor(np.log2(mlpq.M_LIMIT / r)), 1, 30).astype(np.int64)
    m = np.round(r * 2.0**s).astype(np.int64)
    over = m >= mlpq.M_LIMIT  # rounding up to 2^14: one shift less
    s[over] -= 1
    m[over] = np.round(r[over] * 2.0 ** s[over]).astype(np.int64)
    if (s < 1).any() or (m >= mlpq.M_LIMIT).any():
        raise UserError(
            "a layer's scale is too large for the int8 format; the model's weights are degenerate"
        )
    return m.astype("<u2"), s.astype("u1")


MAX_LAYER_INPUTS = int((2**31 - 1) / (127 * 32767 * (1 + 1 / 128)))  # 511: sums of int8 x int16 in an int32


def _bias_room(n_in: int) -> float:
    """How large a bias (in hi-plane accumulator steps) an int32 accumulator of n_in products leaves room for."""
    return 2**31 - 2 - 127 * 32767 * n_in * (1 + 1 / 128)


def _accumulators_fit(b: np.ndarray, n_in: int) -> bool:
    """Whether bias + n_in int8 x int16 products, and hi + lo / 128, stay inside an int32 on the board."""
    worst = np.abs(b).max(initial=0) + 127 * 32767 * n_in * (1 + 1 / 128)
    return worst < 2**31 - 1


def _layer_bytes(w, b, g, u0, relu_range=None) -> tuple[bytes, np.ndarray]:
    """A hidden layer's planes, bias, multiplier and shift (its inputs' integer step g * u0), and its
    outputs' integer step per neuron in units of 1 / Q_H (1 for tanh; each ReLU neuron's range)."""
    n_in = w.shape[1]
    s, hi, lo = planes(w * g[None, :], np.abs(b) / _bias_room(n_in) / u0 * 1.001)
    unit = s * u0  # pre-activation of one hi-plane accumulator step of each neuron
    bq = np.round(b / unit).astype(np.int64)
    if not _accumulators_fit(bq, n_in):
        raise UserError("a bias does not fit the int32 accumulator; the model's weights are degenerate")
    if relu_range is None:
        m, sh = requant_params(unit * (1 << LUT_Q) * 256)  # -> table index in 1/256 entries
        g_out = np.ones(len(b))
    else:
        m, sh = requant_params(unit * mlpq.Q_H / relu_range)  # -> activation in 1/Q_H of the neuron's range
        g_out = relu_range
    data = hi.tobytes() + lo.tobytes() + bq.astype("<i4").tobytes() + m.tobytes() + sh.tobytes()
    return data, g_out


def int8_artifact(m: FloatMLP) -> bytes:
    """Quantise and serialise (docs/model-format.md), after folding the model's degenerate neurons into
    the next layer's bias (magfuse.fold: constant over every input the clipping lets through, or a ReLU that
    never fires on the training inputs), so that no constant neuron reaches the quantiser."""
    from magfuse.fold import fold_degenerate, relu_ranges

    m = fold_degenerate(m)[0]
    layers = m.layers()
    h, d = m.w1.shape
    n_out = len(m.b2)
    widths = [len(b) for _, b in layers]
    if d > 255 or max(widths) > 65535 or n_out > 65535 or len(m.anchor_ids) > 255:
        raise UserError(
            f"a {d}-input, {'-'.join(map(str, widths))}-hidden, {n_out}-output model is larger than the "
            "artifact format holds"
        )
    if not 1 <= len(layers) <= mlpq.MAX_LAYERS or m.activation not in ("tanh", "relu"):
        raise UserError(
            f"the int8 format takes 1 to {mlpq.MAX_LAYERS} hidden layers of tanh or relu, not "
            f"{len(layers)} of {m.activation}"
        )
    if max(d, *widths) > MAX_LAYER_INPUTS:
        raise UserError(
            f"a layer of {max(d, *widths)} inputs could overflow the board's 32-bit accumulators; "
            f"the int8 format takes at most {MAX_LAYER_INPUTS}"
        )
    head = mlpq.HEAD_POSITION if m.centroids is None else mlpq.HEAD_CELLS
    weights = [m.w2, m.b2, *[v for layer in layers for v in layer]]
    for what, v in (("input range", (m.in_lo, m.in_hi)), ("weights", weights)):
        if not all(np.all(np.isfinite(np.asarray(a, dtype=float))) for a in v):
            # NaN would be cast to an arbitrary int8: an artifact that passes every check and computes nonsense
            raise UserError(f"the model's {what} hold a value that is not a finite number")
    if m.out_planes not in (1, 2):
        raise UserError(f"the output layer takes 1 or 2 int8 planes, not {m.out_planes!r}")
    relu = m.activation == "relu"
    ranges = relu_ranges(m, RELU_MARGIN) if relu else [None] * len(layers)
    a, c = m.input_affine()
    in_a, in_c = _f32(a / IN_RANGE * mlpq.Q_IN), _f32(c / IN_RANGE * mlpq.Q_IN)
    first, g = _layer_bytes(m.w1, m.b1, np.ones(d), IN_RANGE / mlpq.Q_IN, ranges[0])
    deep = b""
    for (w, b), rng in zip(layers[1:], ranges[1:], strict=True):
        part, g = _layer_bytes(w, b, g, 1.0 / mlpq.Q_H, rng)
        deep += struct.pack("<H", len(b)) + part
    if relu:
        lut = np.zeros(0, dtype="<i2")
    else:
        lut = np.round(np.tanh(np.arange(int(LUT_MAX * (1 << LUT_Q)) + 1) / (1 << LUT_Q)) * mlpq.Q_H).astype(
            "<i2"
        )
    hl = widths[-1]
    w2 = m.w2 * g[None, :]  # on the last hidden layer's int16 activations in 1 / Q_H of each neuron's range
    floor2 = np.abs(m.b2) / _bias_room(hl) * mlpq.Q_H * 1.001
    s2, hi2, lo2 = planes(w2, floor2)
    b2 = m.b2
    if m.out_planes == 1:  # one plane: GPTQ on activations of the training box, the bias taking the mean
        from magfuse.gptq import box_activations, one_plane

        z = np.clip(box_activations(m) / g[None, :], -1.0, 1.0)  # as the board's activations saturate
        hi2, b2 = one_plane(w2, s2, z, m.b2, free=s2 > floor2)
    unit2 = s2 / mlpq.Q_H  # output of one hi-plane accumulator step, before the de-scaling
    b2q = np.round(b2 / unit2).astype(np.int64)
    if not _accumulators_fit(b2q, hl):
        raise UserError("a bias does not fit the int32 accumulator; the model's weights are degenerate")
    name = m.feature_set.encode()
    act = mlpq.ACT_RELU if relu else mlpq.ACT_TANH
    out = bytearray(mlpq.MAGIC)
    # the lowest version that holds the model: 7 for an anchor model, 8 with a scan model's AP table, 9 for an
    # anchor model with the compass's part
    from magfuse.fw import trackcompass

    compass = compass_part(m)
    version = trackcompass.VERSION if compass else (mlpq.VERSION if m.aps is None else mlpq.VERSION_SCAN)
    field = field_part(m)  # version 10: its header after the anchors, its body after the compass's part
    if field is not None:
        from magfuse.fw import trackfieldpart

        version = trackfieldpart.VERSION
    out += struct.pack("<BB", version, len(name)) + name
    out += struct.pack("<B", len(m.anchor_ids)) + bytes(m.anchor_ids)
    if field is not None:
        out += struct.pack("<BBBH", 1 if compass else 0, field[0], field[1], field[2])
    if m.aps is not None:
        from magfuse.scanexport import ap_table, check_aps

        out += ap_table(check_aps([b for b, _ in m.aps], [ch for _, ch in m.aps]))
    out += struct.pack("<fBHBHBBB", m.floor_dbm, d, h, head, n_out, m.out_planes, len(layers), act)
    out += in_a.tobytes() + in_c.tobytes() + first + deep
    out += struct.pack("<H", len(lut)) + lut.tobytes()
    # one plane: hi alone, each weight rounded to its row's scale (no fine part)
    out += hi2.tobytes() + (lo2.tobytes() if m.out_planes == 2 else b"") + b2q.astype("<i4").tobytes()
    if head == mlpq.HEAD_CELLS:
        # logits in 1/1024 of a base-2 exponent: the integer softmax's unit
        m2, sh2 = requant_params(unit2 * (1 << mlpq.LOGIT_BITS) / np.log(2))
        out += m2.tobytes() + sh2.tobytes()
        cen = np.asarray(m.centroids, dtype=float)
        lo_, hi_ = cen.min(axis=0), cen.max(axis=0)
        origin = _f32((lo_ + hi_) / 2)
        k = _f32(np.where(hi_ > lo_, (hi_ - lo_) / 2 / 32767, 1.0))
        cq = np.clip(np.round((cen - origin.astype(float)) / k.astype(float)), -32767, 32767)
        out += _f32([origin[0], origin[1], k[0], k[1]]).tobytes() + cq.astype("<i2").tobytes()  # row per cell
    else:
        ya, yc = m.output_affine()
        out += _f32(ya * unit2).tobytes() + _f32(yc).tobytes() + _f32(m.position_bound()).tobytes()
    out += _f32(m.cov).tobytes()
    out += track_section(m) + compass + (b"" if field is None else field[3])
    out += struct.pack("<I", crc32(out) & 0xFFFFFFFF)
    return bytes(out)


def track_section(m: FloatMLP) -> bytes:
    """The artifact's tracking section (docs/model-format.md, "Tracking"): the filter's parameters (the
    bundle's "track", magfuse.track.TrackParams' defaults for what it lacks) and, for the cells head, the
    cells' squares on their lattice (magfuse.track.GridSpec). Cells that no lattice of at most
    mlpq.TRACK_LATTICE_MAX squares separates, one to a square, get nx = ny = 0: no grid filter (export
    says so)."""
    from magfuse.learn.budget import cells_grid
    from magfuse.track import TrackParams

    p = TrackParams.from_dict(m.track)
    out = struct.pack("<fffffB", *p.as_tuple())
    if m.centroids is None:
        return out
    spec = cells_grid(m.centroids, m.cell_m)
    if spec is None:
        return out + struct.pack("<fHH", 1.0, 0, 0) + bytes(2 * len(m.centroids))
    return out + struct.pack("<fHH", spec.cell_m, spec.nx, spec.ny) + spec.lattice.astype("<u2").tobytes()


def compass_part(m: FloatMLP) -> bytes:
    """The tracking section's compass part (version 9: trackcompass.Compass's rc, rs, v_mm_s, still_nt as
    i16) of a bundle whose "track" has "compass" (magfuse.compasstrack.section), else nothing. UserError
    for a scan model (its node reads no field) or values the node cannot take."""
    c = (m.track or {}).get("compass")
    if c is None:
        return b""
    if m.aps is not None:
        raise UserError("a scan model cannot track with the compass: its fixes read no magnetic field")
    from magfuse.compasstrack import integers

    try:
        rc, rs, v, still = integers(float(c["ref_rad"]), float(c["v_mps"]), float(c["still_ut"]))
    except (KeyError, TypeError, ValueError):
        raise UserError("the model's track compass needs numbers ref_rad, v_mps and still_ut") from None
    if not (0 <= v <= 16383 and 0 <= still <= 16383):
        raise UserError(
            "the model's track compass is out of range (v_mps in [0, 16.383], still_ut in [0, 16.383])"
        )
    return struct.pack("<hhhh", rc, rs, v, still)


def field_part(m: FloatMLP) -> tuple[int, int, int, bytes] | None:
    """The field map's part (version 10: magfuse.fieldmatch.part, (nx, ny, n_free, bytes)) of a bundle whose
    "track" has "field" (magfuse.fieldmatch.section), else None. UserError for a scan or a cells model (the
    position head's filter takes it), a malformed one, or a lattice larger than the node's filter takes."""
    f = (m.track or {}).get("field")
    if f is None:
        return None
    if m.aps is not None:
        raise UserError("a scan model cannot match the field map: its fixes read no magnetic field")
    if m.centroids is not None:
        raise UserError("the field map is the position head's filter's; this model has the cells head")
    from magfuse import fieldmatch
    from magfuse.fw import trackfield

    try:
        fmap, p = fieldmatch.from_section(f)
    except ValueError as e:
        raise UserError(str(e)) from None
    lat = fmap.lattice
    if not lat.node_takes():
        raise UserError(
            f"the model's field map is {lat.nx} x {lat.ny} squares, larger than the node's filter takes "
            f"(at most {trackfield.SIDE_MAX} a side, {trackfield.SQUARES_MAX} in all): use larger squares"
        )
    return fieldmatch.part(fmap, p)


def board_fit(artifact: bytes, profile="esp32-generic") -> tuple[int, int]:
    """(resident heap bytes the loaded model and its tracking filter hold on the board's fast path, the
    board's model budget): mlpq.resident_bytes from the artifact's header plus trackheap.of_model (POSITION_MODE
    may switch the filter on at any time), and for a scan model its positioning's code (SCAN_CODE_BYTES);
    profile is a boardprofile dict or name. ValueError for an artifact the board would refuse."""
    from magfuse.fw import boardprofile, trackheap

    p = boardprofile.get(profile) if isinstance(profile, str) else profile
    m = mlpq.Model(artifact)
    beside = trackheap.of_model(m)
    if m.aps is not None:  # a scan model: its positioning's code comes with it (scanexport)
        from magfuse.learn.budget import SCAN_CODE_BYTES

        beside += SCAN_CODE_BYTES
    return mlpq.resident_bytes(**mlpq.header(artifact), fast=True) + beside, int(p["model_budget_bytes"])


def int8_predict(artifact: bytes, x: np.ndarray) -> np.ndarray:
    """The host's int8 reference: the firmware's own code (magfuse.fw.mlpq) on every row."""
    model = mlpq.Model(artifact)
    return np.array([model.predict([float(v) for v in row]) for row in x])


def onnx_model(m: FloatMLP):
    """A float ONNX graph from the weights (skl2onnx mis-shapes two-output MLPs): scaling and the clipping
    to +-IN_RANGE, the hidden layers, then the linear outputs de-scaled and clipped to the position bound,
    or for the cells head: softmax, the probabilities times the centroids."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    a, c = m.input_affine()
    ya, yc = m.output_affine()
    tensors = [
        ("in_a", a),
        ("in_c", c),
        ("clip_lo", -IN_RANGE),
        ("clip_hi", IN_RANGE),
        ("w_out", m.w2.T),
        ("b_out", m.b2),
    ]
    nodes = [
        helper.make_node("Mul", ["features", "in_a"], ["za"]),
        helper.make_node("Add", ["za", "in_c"], ["zs"]),
        helper.make_node("Clip", ["zs", "clip_lo", "clip_hi"], ["h0"]),
    ]
    act = "Tanh" if m.activation == "tanh" else "Relu"
    for k, (w, b) in enumerate(m.layers(), start=1):
        tensors += [(f"w{k}t", w.T), (f"b{k}", b)]
        nodes += [
            helper.make_node("MatMul", [f"h{k - 1}", f"w{k}t"], [f"u{k}"]),
            helper.make_node("Add", [f"u{k}", f"b{k}"], [f"z{k}"]),
            helper.make_node(act, [f"z{k}"], [f"h{k}"]),
        ]
    last = f"h{len(m.layers())}"
    nodes += [
        helper.make_node("MatMul", [last, "w_out"], ["o"]),
        helper.make_node("Add", ["o", "b_out"], ["ob"]),
    ]
    if m.centroids is not None:
        tensors.append(("centroids", m.centroids))
        nodes += [
            helper.make_node("Softmax", ["ob"], ["p"], axis=-1),
            helper.make_node("MatMul", ["p", "centroids"], ["position"]),
        ]
    else:
        box = m.position_bound()
        tensors += [("out_a", ya), ("out_c", yc), ("pos_lo", box[:2]), ("pos_hi", box[2:])]
        nodes += [
            helper.make_node("Mul", ["ob", "out_a"], ["oa"]),
            helper.make_node("Add", ["oa", "out_c"], ["oc"]),
            helper.make_node("Max", ["oc", "pos_lo"], ["om"]),
            helper.make_node("Min", ["om", "pos_hi"], ["position"]),
        ]
    inits = [numpy_helper.from_array(np.asarray(v, dtype=np.float32), name) for name, v in tensors]
    d = m.w1.shape[1]
    graph = helper.make_graph(
        nodes,
        "magfuse_mlp",
        [helper.make_tensor_value_info("features", TensorProto.FLOAT, [None, d])],
        [helper.make_tensor_value_info("position", TensorProto.FLOAT, [None, 2])],
        inits,
    )
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)], producer_name="magfuse")
    model.ir_version = 8
    meta = {
        "feature_set": m.feature_set,
        "anchor_ids": ",".join(str(i) for i in m.anchor_ids),
        "floor_dbm": repr(m.floor_dbm),
        "units": "input: raw feature vector; output: x, y in metres",
    }
    if m.aps is not None:  # a scan model: its inputs' APs, in order
        meta["aps"] = ",".join(f"{b}/{ch}" for b, ch in m.aps)
    for k, v in meta.items():
        model.metadata_props.add(key=k, value=v)
    onnx.checker.check_model(model)
    return model


def register(sub) -> None:
    p = sub.add_parser(
        "export",
        help="export a trained model as the board's int8 artifact or as ONNX",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Examples:\n  magfuse export --model model.json --format int8 --out model.mfq\n"
        "  magfuse export --model model.json --format onnx --out model.onnx",
    )
    p.add_argument("--model", required=True, type=Path, help="a bundle written by magfuse train")
    p.add_argument("--format", required=True, choices=("int8", "onnx"))
    p.add_argument("--out", required=True, type=Path)
    p.add_argument(
        "--board",
        default=boardprofile.DEFAULT,
        choices=sorted(boardprofile.PROFILES),
        help=f"the board the int8 model must fit (default {boardprofile.DEFAULT})",
    )
    p.set_defaults(func=_export)


def board_artifact(m: FloatMLP, board: str = "esp32-generic") -> tuple[bytes, int, int]:
    """(the int8 artifact, its board_fit resident bytes, the board's model budget) of m, after the checks a
    board would make: the largest artifact it accepts, the firmware's own checks (mlpqcheck) with the board's
    profile, and the model budget; UserError, one sentence, for what it would refuse."""
    data = int8_artifact(m)
    if len(data) > mlpq.MAX_BYTES:
        raise UserError(
            f"the int8 artifact would be {len(data)} bytes and a board accepts at most {mlpq.MAX_BYTES}; "
            "train a smaller model (fewer hidden neurons, or fewer cells) or export ONNX for a host"
        )
    try:
        mlpq.validate(mlpq.Model(data), boardprofile.get(board))
    except ValueError as exc:
        raise UserError(str(exc)) from None
    resident, budget = board_fit(data, board)
    if resident > budget:
        raise UserError(
            "the model with its tracking filter"
            + (" and its scans' code" if m.aps is not None else "")
            + (" and its compass" if (m.track or {}).get("compass") else "")
            + f" would hold {resident} bytes of heap on {board}, whose model budget is {budget} bytes; train a "
            "smaller model"
        )
    return data, resident, budget


def _load(path: Path):
    """(bundle, model, scaler) of an anchor model's bundle or a one-floor scan model's (scanexport)."""
    from magfuse.learn.bundle import load_bundle, read_bundle
    from magfuse.learn.scanbundle import is_scan_bundle

    if not is_scan_bundle(read_bundle(path)):
        return load_bundle(path)
    from magfuse.scanexport import load_scan_model

    return load_scan_model(path)


def _export(args) -> int:
    from magfuse.checks import output_file

    output_file(args.out)
    b, model, scaler = _load(args.model)
    if not hasattr(model, "W1"):
        raise UserError(f"{args.model} holds a {b['method']} model; only MLPs export")
    fm = from_bundle(b, model, scaler)
    if args.format == "int8":
        try:
            data, resident, budget = board_artifact(fm, args.board)
        except UserError as exc:
            raise UserError(f"{args.out} not written: {exc}") from None
    else:
        data = onnx_model(fm).SerializeToString()
    with atomic_write(args.out, "wb") as f:
        f.write(data)
    h, d = fm.w1.shape
    if args.format == "int8":  # the layers as exported, degenerate neurons folded (magfuse.fold)
        hd = mlpq.header(data)
        widths = [hd["h"], *hd["deep"]]
        gone = sum(len(b) for _, b in fm.layers()) - sum(widths)
        h = "-".join(map(str, widths)) + (f" ({gone} degenerate folded)" if gone else "")
    else:
        h = "-".join(str(len(b)) for _, b in fm.layers())
    h = f"{h} {fm.activation}"
    head = "2 outputs" if fm.centroids is None else f"softmax over {len(fm.centroids)} cells"
    fit = f", {resident} of {budget} bytes of {args.board}'s model heap" if args.format == "int8" else ""
    if args.format == "int8" and fm.centroids is not None:
        t = mlpq.Model(data).track
        fit += f", grid filter on {t[7]} x {t[8]} squares of {t[6]:.2f} m" if t[7] else ", no grid filter"
    print(
        f"wrote {args.out}: {args.format}, {d} inputs ({fm.feature_set}), {h} hidden, {head}, {len(data)} bytes"
        + fit
    )
    return 0
