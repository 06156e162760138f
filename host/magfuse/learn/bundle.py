"""The model bundle: one JSON file (model.json) that `magfuse train` writes and evaluate and export read.

    b = bundle(dataset, "rssi+bxbybz", "mlp-lm", model, scaler, report)   # a dict
    save_bundle("model.json", b)                                          # JSON, written atomically
    b, model, scaler = load_bundle("model.json")                          # ready to predict

It holds the feature set, the anchors, the input scaling, the method, the trained network in its own
versioned format (magfuse.learn.mlp or magfuse.learn.cells) and the training report (docs/model-format.md).
A change of its layout bumps BUNDLE_VERSION; a bundle of another version is refused with one sentence.
"""

from __future__ import annotations

import json
from pathlib import Path

from magfuse.atomic import atomic_write
from magfuse.errors import UserError
from magfuse.features import FLOOR_DBM, MinMax
from magfuse.learn.cells import CellMLP
from magfuse.learn.dataset import Dataset
from magfuse.learn.lm import LMMLP
from magfuse.learn.sklearn_mlp import SklearnMLP

BUNDLE_FORMAT = "magfuse-model"
BUNDLE_VERSION = 1
MODEL_CLASSES = {"LMMLP": LMMLP, "SklearnMLP": SklearnMLP, "CellMLP": CellMLP}  # the "class" of a model dict


def bundle(d: Dataset, fset: str, method: str, model, scaler: MinMax, report: dict) -> dict:
    return {
        "format": BUNDLE_FORMAT,
        "version": BUNDLE_VERSION,
        "feature_set": fset,
        "anchor_ids": list(d.anchor_ids),
        "floor_dbm": FLOOR_DBM,
        "scaler": scaler.to_dict(),
        "method": method,
        "model": model.to_dict(),
        "report": report,
    }


def save_bundle(path: str | Path, b: dict) -> None:
    """Write a bundle as JSON; a reader never sees half of it (magfuse.atomic)."""
    with atomic_write(path) as f:
        f.write(json.dumps(b, indent=1))


def model_from_dict(d: dict):
    """An LMMLP, SklearnMLP or CellMLP from the dict its to_dict() wrote."""
    cls = MODEL_CLASSES.get(str(d.get("class"))) if isinstance(d, dict) else None
    if cls is None:
        raise UserError("this is not a magfuse MLP (class LMMLP, SklearnMLP or CellMLP)")
    return cls.from_dict(d)


def load_bundle(path: str | Path):
    """(bundle dict, model, scaler) of a model file written by `magfuse train`."""
    try:
        b = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise UserError(f"cannot read model {path}: {exc}") from None
    if not isinstance(b, dict) or b.get("format") != BUNDLE_FORMAT:
        raise UserError(f"{path} is not a magfuse model bundle")
    if b.get("version") != BUNDLE_VERSION:
        raise UserError(
            f"{path} is model bundle version {b.get('version')}; this magfuse reads {BUNDLE_VERSION}"
        )
    return b, model_from_dict(b["model"]), MinMax.from_dict(b["scaler"])
