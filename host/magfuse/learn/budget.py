"""What a trained model costs on the board: the heap its int8 artifact holds, against the board's budget.

mlp-cells sizes itself to the budget, and mlp-auto considers only candidates that fit it
(magfuse.learn.mlp_methods); export refuses an artifact that would not fit (magfuse.export).
"""

from __future__ import annotations

from magfuse.errors import UserError

DEFAULT_BOARD = "esp32-generic"  # the board profile (magfuse.fw.boardprofile) a trained model must fit


def board_budget(board: str) -> int:
    """The heap (bytes) a loaded int8 model may hold on the named board profile."""
    from magfuse.fw import boardprofile

    try:
        return int(boardprofile.get(board)["model_budget_bytes"])
    except ValueError as exc:
        raise UserError(str(exc)) from None


def resident_bytes(model, n_anchors: int | None, fset: str) -> int | None:
    """The heap the model's int8 artifact holds once loaded on a board (mlpq.resident_bytes), or None for
    a model that does not export (not a one-hidden-layer MLP). n_anchors is the survey's anchor count
    (None: the model's input count, the largest it can be)."""
    from magfuse.fw import mlpq

    if getattr(model, "W1", None) is None:
        return None
    cells = getattr(model, "centroids", None) is not None
    h, n_in = model.W1.shape
    head = mlpq.HEAD_CELLS if cells else mlpq.HEAD_POSITION
    planes = int(getattr(model, "out_planes", 2))  # as export.FloatMLP.from_model writes it
    anchors = n_in if n_anchors is None else n_anchors
    return mlpq.resident_bytes(n_in, h, head, len(model.b2), 769, anchors, len(fset), out_planes=planes)
