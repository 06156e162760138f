"""Degenerate neurons folded away before the int8 export quantises a model (docs/model-format.md, "Folding").

    m, report = fold_degenerate(float_mlp)   # an equivalent FloatMLP without constant or dead neurons
    ranges = relu_ranges(m, margin)          # each ReLU neuron's int16 range, per hidden layer

A neuron is degenerate when its output cannot matter to the quantiser's arithmetic:
- constant: over every input the clipping lets through (scaled inputs in +-mlpq.IN_CLIP) its activation
  moves by so little that the next layer's pre-activations move by at most FOLD_EPS: input weights ~0, a
  dead ReLU (never above 0), a saturated tanh (always beyond +-20). Its activation at the centre of its range
  is added to the next layer's bias, and the neuron removed: every prediction moves by at most what FOLD_EPS
  moves the next layer by (interval arithmetic, layer by layer, makes the bound sound);
- a ReLU that never fires on the training inputs (the bundle's act_max of 0): removed, its output 0 on every
  training input;
- one whose outgoing weights are all 0: removed.
Such neurons gave the int8 format rows whose scale is dwarfed by their bias (the export used to refuse
them); removing them also spares the board their weights. At least one neuron of each layer stays.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from magfuse.fw import mlpq
from magfuse.learn.network import activate

FOLD_EPS = 1e-12  # the largest move of a next-layer pre-activation (or output) a fold may cause


def _input_box(m) -> tuple[np.ndarray, np.ndarray]:
    """The scaled inputs' interval after clipping: +-IN_CLIP, or exactly 0 for an input constant in training."""
    a, _ = m.input_affine()
    lim = np.where(a != 0, mlpq.IN_CLIP, 0.0)
    return -lim, lim


def _interval(w: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray):
    """The pre-activations' exact range of w x + b over the box lo <= x <= hi."""
    wp, wn = np.maximum(w, 0.0), np.minimum(w, 0.0)
    return b + wp @ lo + wn @ hi, b + wp @ hi + wn @ lo


def activation_ranges(m) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per hidden layer, each neuron's activation range over every clipped input (sound, not tight beyond
    the first layer)."""
    lo, hi = _input_box(m)
    out = []
    for w, b in m.layers():
        zlo, zhi = _interval(w, b, lo, hi)
        lo, hi = activate(zlo, m.activation), activate(zhi, m.activation)
        out.append((lo, hi))
    return out


def relu_ranges(m, margin: float) -> list[np.ndarray]:
    """Each ReLU neuron's int16 range per hidden layer: margin x its largest activation over the training
    inputs (act_max) where the bundle has it, never beyond its sound upper bound; the bound alone otherwise."""
    out = []
    for k, (_, hi) in enumerate(activation_ranges(m)):
        r = hi
        if m.act_max is not None:
            r = np.minimum(hi, margin * np.asarray(m.act_max[k], dtype=float))
        out.append(np.maximum(r, 1e-12))
    return out


def fold_degenerate(m):
    """(the FloatMLP m with its degenerate neurons folded into the next layer's bias, a report: per hidden
    layer the neurons folded as constant, dropped as never firing, dropped as unused)."""
    layers = [(np.array(w, dtype=float), np.array(b, dtype=float)) for w, b in m.layers()]
    act_max = None if m.act_max is None else [np.array(a, dtype=float) for a in m.act_max]
    w_out, b_out = np.array(m.w2, dtype=float), np.array(m.b2, dtype=float)
    report = []
    lo, hi = _input_box(m)
    for k in range(len(layers)):
        w, b = layers[k]
        zlo, zhi = _interval(w, b, lo, hi)
        alo, ahi = activate(zlo, m.activation), activate(zhi, m.activation)
        nxt_w, nxt_b = layers[k + 1] if k + 1 < len(layers) else (w_out, b_out)
        reach = np.abs(nxt_w).sum(axis=0)  # how much each neuron moves the next layer per unit
        const = (ahi - alo) * reach <= FOLD_EPS
        silent = np.zeros(len(b), dtype=bool)
        if act_max is not None and m.activation == "relu":
            silent = (act_max[k] <= 0) & ~const
        unused = (reach == 0) & ~const & ~silent
        drop = const | silent | unused
        if drop.all():  # keep one neuron: zero in, zero out, activation 0 under tanh and relu alike
            keep0 = int(np.argmax(drop))
            nxt_b = (
                nxt_b + nxt_w[:, drop] @ np.where(const, activate((zlo + zhi) / 2, m.activation), 0.0)[drop]
            )
            nxt_w = nxt_w.copy()
            nxt_w[:, keep0] = 0.0
            w, b = w.copy(), b.copy()
            w[keep0], b[keep0] = 0.0, 0.0
            drop = drop.copy()
            drop[keep0] = False
            alo, ahi = alo.copy(), ahi.copy()
            alo[keep0] = ahi[keep0] = 0.0
        else:
            centre = activate((zlo + zhi) / 2, m.activation)
            nxt_b = nxt_b + nxt_w[:, const] @ centre[const]
        keep = ~drop
        report.append(
            {"constant": int(const.sum()), "never_active": int(silent.sum()), "unused": int(unused.sum())}
        )
        layers[k] = (w[keep], b[keep])
        if act_max is not None:
            act_max[k] = act_max[k][keep]
        nxt_w = nxt_w[:, keep]
        if k + 1 < len(layers):
            layers[k + 1] = (nxt_w, nxt_b)
        else:
            w_out, b_out = nxt_w, nxt_b
        lo, hi = alo[keep], ahi[keep]
    out = replace(
        m,
        w1=layers[0][0],
        b1=layers[0][1],
        deep=layers[1:],
        w2=w_out,
        b2=b_out,
        act_max=act_max,
    )
    return out, report
