"""The network every MLP of magfuse shares: x (F) -> L hidden layers (tanh or ReLU) -> W2 h + b2.

    h = hidden_layer(model, X)        # the last hidden layer's activations (N, H_L)
    layers = hidden_weights(model)    # [(W1, b1), (W, b) of each deeper layer ...]

A model holds its first hidden layer as W1, b1, its deeper hidden layers (2 to 5 in all) as `deep`, a list of
(W, b) pairs (empty for the paper's one-layer network), one `activation` for every hidden layer ("tanh" or
"relu"), and its output layer as W2, b2 on the last hidden layer. Optionally `act_max`: per hidden layer the
largest activation of each neuron over the training inputs (record_ranges), which the int8 export uses to
scale ReLU layers and to find neurons that never fire. magfuse.learn.mlp (two linear outputs) and
magfuse.learn.cells (a softmax over floor cells) differ only in their output head; the hidden layers, the
untrained-model check (trained_weights) and the JSON layout of the weights are here, once
(docs/model-format.md, "Bundle").
"""

from __future__ import annotations

import numpy as np

from magfuse.errors import UserError
from magfuse.fw import mlpq

__all__ = [
    "ACTIVATIONS",
    "MAX_HIDDEN_LAYERS",
    "activate",
    "hidden_layer",
    "hidden_weights",
    "network_dict",
    "network_from_dict",
    "record_ranges",
    "trained_weights",
]

ACTIVATIONS = ("tanh", "relu")
MAX_HIDDEN_LAYERS = 5


def activate(z: np.ndarray, activation: str) -> np.ndarray:
    """The hidden layers' activation function."""
    return np.tanh(z) if activation == "tanh" else np.maximum(z, 0.0)


def trained_weights(model, then: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(W1, b1, W2, b2) of a trained model (magfuse.learn.mlp's or magfuse.learn.cells'); one sentence,
    ending in `then`, for a model not trained yet."""
    W1, b1, W2, b2 = model.W1, model.b1, model.W2, model.b2
    if W1 is None or b1 is None or W2 is None or b2 is None:
        raise UserError(f"the {model.name} model is not trained; {then}")
    return W1, b1, W2, b2


def hidden_weights(model) -> list[tuple[np.ndarray, np.ndarray]]:
    """Every hidden layer's (W, b), first to last, of a trained model."""
    W1, b1, _, _ = trained_weights(model, "fit it or load a bundle first")
    return [(W1, b1), *[(np.asarray(w), np.asarray(b)) for w, b in getattr(model, "deep", None) or []]]


def hidden_layer(model, X) -> np.ndarray:
    """The last hidden layer's activations of a trained model for inputs X (N, F) scaled as in training and
    clipped to +-mlpq.IN_CLIP (the board's rule: its artifact clamps there); one sentence for an untrained
    model or the wrong width."""
    layers = hidden_weights(model)
    X = np.asarray(X, dtype=float)
    if X.ndim != 2 or X.shape[1] != layers[0][0].shape[1]:
        raise UserError(
            f"the model takes {layers[0][0].shape[1]} inputs per row, got an array of shape {X.shape}"
        )
    act = getattr(model, "activation", "tanh")
    h = np.clip(X, -mlpq.IN_CLIP, mlpq.IN_CLIP)
    for W, b in layers:
        h = activate(h @ W.T + b, act)
    return h


def record_ranges(model, X) -> None:
    """Set model.act_max: per hidden layer, each neuron's largest activation over the scaled training inputs
    X (what the int8 export scales ReLU layers by and finds dead neurons with)."""
    act = getattr(model, "activation", "tanh")
    h, out = np.asarray(X, dtype=float), []
    for W, b in hidden_weights(model):
        h = activate(h @ W.T + b, act)
        out.append(np.abs(h).max(axis=0) if len(h) else np.zeros(len(b)))
    model.act_max = out


def network_dict(model, fmt: str, version: int, **own) -> dict:
    """A trained model as plain JSON data: the header and hidden layers every MLP format shares, its output
    layer's W2 and b2, then the format's own fields."""
    deep = getattr(model, "deep", None) or []
    act_max = getattr(model, "act_max", None)
    return {
        "format": fmt,
        "version": version,
        "class": type(model).__name__,
        "name": model.name,
        "params": model.params(),
        "n_inputs": int(model.W1.shape[1]),
        "activation": getattr(model, "activation", "tanh"),
        **{k: getattr(model, k).tolist() for k in ("W1", "b1", "W2", "b2")},
        "deep": [{"W": np.asarray(w).tolist(), "b": np.asarray(b).tolist()} for w, b in deep],
        **({"act_max": [np.asarray(a).tolist() for a in act_max]} if act_max is not None else {}),
        **own,
    }


def network_from_dict(cls, d, fmt: str, version: int, what: str, arrays: tuple = ()):
    """cls(**params) with W1, b1, W2, b2, the deeper hidden layers and the named extra arrays of a dict
    network_dict wrote, after checking its format, version and the hidden layers' shapes; the caller checks
    W1 against b1 and the output layer. what names the format in the errors."""
    if not isinstance(d, dict) or d.get("format") != fmt:
        raise UserError(f"this is not a magfuse {what} (format {fmt!r})")
    if d.get("version") != version:
        raise UserError(f"{what} format version {d.get('version')} is not the version {version} read here")
    try:
        m = cls(**d["params"])
        for k in ("W1", "b1", "W2", "b2", *arrays):
            setattr(m, k, np.asarray(d[k], dtype=float))
        m.deep = [
            (np.asarray(x["W"], dtype=float), np.asarray(x["b"], dtype=float)) for x in d.get("deep", [])
        ]
        m.activation = d.get("activation", "tanh")
        if "act_max" in d:
            m.act_max = [np.asarray(a, dtype=float) for a in d["act_max"]]
    except (KeyError, TypeError, ValueError) as exc:
        raise UserError(f"the {what} data is incomplete or malformed ({exc})") from None
    if m.activation not in ACTIVATIONS:
        raise UserError(f"the {what} has an unknown activation {m.activation!r} (known: tanh, relu)")
    width = m.b1.shape[0] if m.b1.ndim == 1 else -1
    if len(m.deep) + 1 > MAX_HIDDEN_LAYERS:
        raise UserError(
            f"the {what} has {len(m.deep) + 1} hidden layers; at most {MAX_HIDDEN_LAYERS} are read"
        )
    for W, b in m.deep:
        if W.ndim != 2 or b.ndim != 1 or W.shape != (len(b), width):
            raise UserError(f"the {what}'s hidden layers do not chain (a layer of {width} into {W.shape})")
        width = len(b)
    if m.W2.ndim != 2 or m.W2.shape[-1] != width:
        raise UserError(f"the {what}'s output layer does not take its last hidden layer's {width} neurons")
    act_max = getattr(m, "act_max", None)
    if act_max is not None and [len(a) for a in act_max] != [len(m.b1)] + [len(b) for _, b in m.deep]:
        raise UserError(f"the {what}'s act_max does not list one value per hidden neuron")
    m.history = dict(d.get("training") or {})
    return m
