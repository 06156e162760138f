"""The tanh network every MLP of magfuse shares: x (F) -> tanh(W1 x + b1) (H) -> W2 h + b2.

magfuse.learn.mlp (two linear outputs) and magfuse.learn.cells (a softmax over floor cells) differ only in
their output head; the hidden layer, the untrained-model check (trained_weights) and the JSON layout of the
weights are here, once, so neither model module imports the other.
"""

from __future__ import annotations

import numpy as np

from magfuse.errors import UserError

__all__ = ["hidden_layer", "network_dict", "network_from_dict", "trained_weights"]


def trained_weights(model, then: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(W1, b1, W2, b2) of a trained one-hidden-layer model (magfuse.learn.mlp's or magfuse.learn.cells');
    one sentence, ending in `then`, for a model not trained yet."""
    W1, b1, W2, b2 = model.W1, model.b1, model.W2, model.b2
    if W1 is None or b1 is None or W2 is None or b2 is None:
        raise UserError(f"the {model.name} model is not trained; {then}")
    return W1, b1, W2, b2


def hidden_layer(model, X) -> np.ndarray:
    """tanh(W1 x + b1) of a trained one-hidden-layer model for inputs X (N, F) scaled as in training; one
    sentence for an untrained model or the wrong width."""
    W1, b1, _, _ = trained_weights(model, "fit it or load a bundle first")
    X = np.asarray(X, dtype=float)
    if X.ndim != 2 or X.shape[1] != W1.shape[1]:
        raise UserError(f"the model takes {W1.shape[1]} inputs per row, got an array of shape {X.shape}")
    return np.tanh(X @ W1.T + b1)


def network_dict(model, fmt: str, version: int, **own) -> dict:
    """A trained one-hidden-layer model as plain JSON data: the header and tanh layer every MLP format
    shares, its output layer's W2 and b2, then the format's own fields."""
    return {
        "format": fmt,
        "version": version,
        "class": type(model).__name__,
        "name": model.name,
        "params": model.params(),
        "n_inputs": int(model.W1.shape[1]),
        "activation": "tanh",
        **{k: getattr(model, k).tolist() for k in ("W1", "b1", "W2", "b2")},
        **own,
    }


def network_from_dict(cls, d, fmt: str, version: int, what: str, arrays: tuple = ()):
    """cls(**params) with W1, b1, W2, b2 and the named extra arrays of a dict network_dict wrote, after
    checking its format and version; the caller checks the shapes. what names the format in the errors."""
    if not isinstance(d, dict) or d.get("format") != fmt:
        raise UserError(f"this is not a magfuse {what} (format {fmt!r})")
    if d.get("version") != version:
        raise UserError(f"{what} format version {d.get('version')} is not the version {version} read here")
    try:
        m = cls(**d["params"])
        for k in ("W1", "b1", "W2", "b2", *arrays):
            setattr(m, k, np.asarray(d[k], dtype=float))
    except (KeyError, TypeError, ValueError) as exc:
        raise UserError(f"the {what} data is incomplete or malformed ({exc})") from None
    m.history = dict(d.get("training") or {})
    return m
