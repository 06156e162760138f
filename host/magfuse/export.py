"""Export a trained model: the int8 artifact the board loads (docs/model-format.md), or a float ONNX graph.

    magfuse export --model model.json --format int8 --out model.mfq
    magfuse export --model model.json --format onnx --out model.onnx

The int8 export refuses, writing nothing, an artifact the board would refuse or could not run: the
firmware's own validation (mlpq.validate, firmware/lib/mlpqcheck.py: feature set, anchors, input width,
finite floats, accumulator ranges) and a loaded form that would not fit the board's heap (--board, default
esp32-generic): board_fit gives the resident heap (mlpq.resident_bytes) and the profile's model budget.

Both take the raw feature vector of magfuse.fw.features.vector (RSSI in anchor order with the floor for
anchors not heard, then the magnetic part) and include the input scaling and the output de-scaling, so
their output is metres.
"""

from __future__ import annotations

import argparse
import struct
from binascii import crc32
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from magfuse.atomic import atomic_write
from magfuse.errors import UserError
from magfuse.fw import boardprofile, mlpq

LUT_Q = 7  # tanh table step 1/128 (769 int16 entries up to 6), linearly interpolated by the reader
LUT_MAX = 6.0  # tanh(6) = 0.99998: beyond it the table saturates
IN_RANGE = 2.0  # scaled inputs are represented over [-2, 2], room for test points beyond the training range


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

    @classmethod
    def from_model(
        cls, model, scaler, feature_set: str, anchor_ids, floor_dbm: float = -100.0, cov=None, track=None
    ):
        """The FloatMLP of a trained one-hidden-layer MLP (magfuse.learn.mlp or .cells) and its input scaler;
        track, the tracking filter's parameters (a bundle's "track" dict)."""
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
        )

    def input_affine(self):
        span = self.in_hi - self.in_lo
        a = np.where(span > 0, 2.0 / np.where(span > 0, span, 1.0), 0.0)
        return a, np.where(span > 0, -a * self.in_lo - 1.0, 0.0)

    def output_affine(self):
        return (self.y_hi - self.y_lo) / 2.0, (self.y_hi + self.y_lo) / 2.0

    def predict(self, x: np.ndarray) -> np.ndarray:
        a, c = self.input_affine()
        h = np.tanh((x * a + c) @ self.w1.T + self.b1)
        if self.centroids is not None:
            from magfuse.learn.cells import softmax_position

            return softmax_position(h @ self.w2.T + self.b2, self.centroids)
        ya, yc = self.output_affine()
        return (h @ self.w2.T + self.b2) * ya + yc


def from_bundle(b: dict, model, scaler) -> FloatMLP:
    """The FloatMLP of a bundle written by `magfuse train` (its model must be a one-hidden-layer MLP)."""
    cov = b["report"].get("error_cov_m2", [0.0, 0.0, 0.0])
    return FloatMLP.from_model(
        model, scaler, b["feature_set"], b["anchor_ids"], b["floor_dbm"], cov, b.get("track")
    )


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


def int8_artifact(m: FloatMLP) -> bytes:
    """Quantise and serialise (docs/model-format.md)."""
    h, d = m.w1.shape
    n_out = len(m.b2)
    if d > 255 or h > 65535 or n_out > 65535 or len(m.anchor_ids) > 255:
        raise UserError(
            f"a {d}-input, {h}-hidden, {n_out}-output model is larger than the artifact format holds"
        )
    if max(d, h) > MAX_LAYER_INPUTS:
        raise UserError(
            f"a layer of {max(d, h)} inputs could overflow the board's 32-bit accumulators; "
            f"the int8 format takes at most {MAX_LAYER_INPUTS}"
        )
    head = mlpq.HEAD_POSITION if m.centroids is None else mlpq.HEAD_CELLS
    for what, v in (("input range", (m.in_lo, m.in_hi)), ("weights", (m.w1, m.b1, m.w2, m.b2))):
        if not all(np.all(np.isfinite(np.asarray(a, dtype=float))) for a in v):
            # NaN would be cast to an arbitrary int8: an artifact that passes every check and computes nonsense
            raise UserError(f"the model's {what} hold a value that is not a finite number")
    if m.out_planes not in (1, 2):
        raise UserError(f"the output layer takes 1 or 2 int8 planes, not {m.out_planes!r}")
    a, c = m.input_affine()
    in_a, in_c = _f32(a / IN_RANGE * mlpq.Q_IN), _f32(c / IN_RANGE * mlpq.Q_IN)
    # A row whose weights are tiny beside its bias (a cell a merged member never saw) gets a scale large
    # enough that the bias, in accumulator steps, still fits the int32 accumulator.
    s1, hi1, lo1 = planes(m.w1, np.abs(m.b1) / _bias_room(d) * mlpq.Q_IN / IN_RANGE * 1.001)
    unit1 = s1 * IN_RANGE / mlpq.Q_IN  # pre-activation of one hi-plane accumulator step of neuron j
    b1q = np.round(m.b1 / unit1).astype(np.int64)
    m1, sh1 = requant_params(unit1 * (1 << LUT_Q) * 256)  # -> table index in 1/256 entries
    lut = np.round(np.tanh(np.arange(int(LUT_MAX * (1 << LUT_Q)) + 1) / (1 << LUT_Q)) * mlpq.Q_H).astype(
        "<i2"
    )
    s2, hi2, lo2 = planes(m.w2, np.abs(m.b2) / _bias_room(h) * mlpq.Q_H * 1.001)
    unit2 = s2 / mlpq.Q_H  # output of one hi-plane accumulator step, before the de-scaling
    b2q = np.round(m.b2 / unit2).astype(np.int64)
    if not (_accumulators_fit(b1q, d) and _accumulators_fit(b2q, h)):
        raise UserError("a bias does not fit the int32 accumulator; the model's weights are degenerate")
    name = m.feature_set.encode()
    out = bytearray(mlpq.MAGIC)
    out += struct.pack("<BB", mlpq.VERSION, len(name)) + name
    out += struct.pack("<B", len(m.anchor_ids)) + bytes(m.anchor_ids)
    out += struct.pack("<fBHBHB", m.floor_dbm, d, h, head, n_out, m.out_planes)
    out += in_a.tobytes() + in_c.tobytes() + hi1.tobytes() + lo1.tobytes()
    out += b1q.astype("<i4").tobytes() + m1.tobytes() + sh1.tobytes()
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
        out += _f32(ya * unit2).tobytes() + _f32(yc).tobytes()
    out += _f32(m.cov).tobytes()
    out += track_section(m)
    out += struct.pack("<I", crc32(out) & 0xFFFFFFFF)
    return bytes(out)


def track_section(m: FloatMLP) -> bytes:
    """The artifact's tracking section (docs/model-format.md, "Tracking"): the filter's parameters (the
    bundle's "track", magfuse.track.TrackParams' defaults for what it lacks) and, for the cells head, the
    cells' squares on their lattice (magfuse.track.GridSpec). Cells that no lattice of at most
    mlpq.TRACK_LATTICE_MAX squares separates, one to a square, get nx = ny = 0: no grid filter (export
    says so)."""
    from magfuse.track import GridSpec, TrackParams

    p = TrackParams.from_dict(m.track)
    out = struct.pack("<fffffB", *p.as_tuple())
    if m.centroids is None:
        return out
    cen = np.asarray(m.centroids, dtype=float)
    cell = m.cell_m
    if cell is None:  # no cell size: the largest that puts every centroid in a square of its own
        d = np.abs(cen[:, None, :] - cen[None, :, :]).max(axis=2)
        cell = float(d[np.triu_indices(len(cen), 1)].min())
    try:
        spec = GridSpec.from_cells(cen, cell)
    except UserError:
        return out + struct.pack("<fHH", 1.0, 0, 0) + bytes(2 * len(cen))
    return out + struct.pack("<fHH", spec.cell_m, spec.nx, spec.ny) + spec.lattice.astype("<u2").tobytes()


def board_fit(artifact: bytes, profile="esp32-generic") -> tuple[int, int]:
    """(resident heap bytes the loaded model holds on the board's fast path, the board's model budget), by
    mlpq.resident_bytes from the artifact's header; profile is a boardprofile dict or name. ValueError for
    an artifact the board would refuse."""
    from magfuse.fw import boardprofile

    p = boardprofile.get(profile) if isinstance(profile, str) else profile
    return mlpq.resident_bytes(**mlpq.header(artifact), fast=True), int(p["model_budget_bytes"])


def int8_predict(artifact: bytes, x: np.ndarray) -> np.ndarray:
    """The host's int8 reference: the firmware's own code (magfuse.fw.mlpq) on every row."""
    model = mlpq.Model(artifact)
    return np.array([model.predict([float(v) for v in row]) for row in x])


def onnx_model(m: FloatMLP):
    """A float ONNX graph from the weights (skl2onnx mis-shapes two-output MLPs): scaling, MLP, de-scaling,
    or for the cells head: scaling, MLP, softmax, the probabilities times the centroids."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    a, c = m.input_affine()
    ya, yc = m.output_affine()
    inits = [
        numpy_helper.from_array(np.asarray(v, dtype=np.float32), name)
        for name, v in (
            ("in_a", a),
            ("in_c", c),
            ("w1t", m.w1.T),
            ("b1", m.b1),
            ("w2t", m.w2.T),
            ("b2", m.b2),
            ("out_a", ya),
            ("out_c", yc),
            *([("centroids", m.centroids)] if m.centroids is not None else []),
        )
    ]
    nodes = [
        helper.make_node("Mul", ["features", "in_a"], ["za"]),
        helper.make_node("Add", ["za", "in_c"], ["z"]),
        helper.make_node("MatMul", ["z", "w1t"], ["u"]),
        helper.make_node("Add", ["u", "b1"], ["ub"]),
        helper.make_node("Tanh", ["ub"], ["h"]),
        helper.make_node("MatMul", ["h", "w2t"], ["o"]),
        helper.make_node("Add", ["o", "b2"], ["ob"]),
    ]
    if m.centroids is not None:
        nodes += [
            helper.make_node("Softmax", ["ob"], ["p"], axis=-1),
            helper.make_node("MatMul", ["p", "centroids"], ["position"]),
        ]
    else:
        nodes += [
            helper.make_node("Mul", ["ob", "out_a"], ["oa"]),
            helper.make_node("Add", ["oa", "out_c"], ["position"]),
        ]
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


def _export(args) -> int:
    from magfuse.checks import output_file
    from magfuse.learn.bundle import load_bundle

    output_file(args.out)
    b, model, scaler = load_bundle(args.model)
    if not hasattr(model, "W1"):
        raise UserError(f"{args.model} holds a {b['method']} model; only MLPs export")
    fm = from_bundle(b, model, scaler)
    if args.format == "int8":
        data = int8_artifact(fm)
        if len(data) > mlpq.MAX_BYTES:
            raise UserError(
                f"the int8 artifact would be {len(data)} bytes and a board accepts at most {mlpq.MAX_BYTES}; "
                "train a smaller model (fewer hidden neurons, or fewer cells) or export ONNX for a host"
            )
        try:  # the firmware's own checks (mlpqcheck) and the board's model budget: nothing written if not
            mlpq.validate(mlpq.Model(data), boardprofile.get(args.board))
        except ValueError as exc:
            raise UserError(f"{args.out} not written: {exc}") from None
        resident, budget = board_fit(data, args.board)
    else:
        data = onnx_model(fm).SerializeToString()
    with atomic_write(args.out, "wb") as f:
        f.write(data)
    h, d = fm.w1.shape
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
