"""What a trained model costs on the board: the heap its int8 artifact and its tracking filter hold, against
the board's budget.

The filter (track.py: the grid filter of a cells head, the Kalman filter of a position head) counts with
the model: POSITION_MODE may switch it on at any time (magfuse.fw.trackheap); so does the compass of a model
trained with --compass (compass_reserve), and the field map's filter of one trained with --field-map
(field_reserve). mlp-cells sizes itself to the
budget, and mlp-auto considers only candidates that fit it (magfuse.learn.mlp_methods); export refuses an
artifact that would not fit (magfuse.export.board_fit).
"""

from __future__ import annotations

from magfuse.errors import UserError

DEFAULT_BOARD = "esp32-generic"  # the board profile (magfuse.fw.boardprofile) a trained model must fit

# What a scan model's positioning holds on the node beside the model and its filter: the code of scancmd and
# scanfeatvec, imported with the model, and what its fixes intern once; measured on the 32-bit port after a
# scan model's upload and 8 fixes, beyond what an anchor model's fixes hold beside theirs (2432 and 2336
# bytes at k = 7 and 24 APs; tests/test_scan_position.py). The fingerprints flag brings in wirescan too
# (2 KB), which this does not count: the flag is for checking a node against the host.
SCAN_CODE_BYTES = 2448


def board_budget(board: str) -> int:
    """The heap (bytes) a loaded int8 model may hold on the named board profile."""
    from magfuse.fw import boardprofile

    try:
        return int(boardprofile.get(board)["model_budget_bytes"])
    except ValueError as exc:
        raise UserError(str(exc)) from None


def model_budget(ctx) -> int:
    """The heap a model fitted in the registry Context ctx may hold: its board's budget less what ctx
    reserves beside the model (ctx.reserve_bytes: a scan model's, scan_reserve; the compass's,
    compass_reserve)."""
    return board_budget(ctx.board) - int(getattr(ctx, "reserve_bytes", 0))


def compass_reserve(compass: bool) -> int:
    """What the node's compass holds beside a model that carries its part (`magfuse train --compass`:
    trackheap.compass_bytes, its code and state), 0 without it."""
    from magfuse.fw import trackheap

    return trackheap.compass_bytes(compass)


def field_reserve(nx: int, ny: int, n_free: int) -> int:
    """What the field map's filter holds beside a model trained with `--field-map` (its map on an nx x ny
    lattice with n_free free squares) beyond the Kalman filter the model's resident bytes already count:
    trackheap.field_bytes less the position head's filter_bytes."""
    from magfuse.fw import mlpq, trackheap

    return trackheap.field_bytes(nx, ny, n_free) - trackheap.filter_bytes(mlpq.HEAD_POSITION, 2, 0)


def scan_reserve(n_aps: int, board_set: str = "scan:dbm") -> int:
    """What a scan model of n_aps APs holds on the board beyond the anchor model that resident_bytes counts
    for its inputs (n_aps anchors, the feature set "rssi"): its AP table and its artifact's feature-set name
    instead of an anchor list, and its positioning's code (SCAN_CODE_BYTES)."""
    from magfuse.fw import mlpq

    def held(anchors: int, aps: int, name: str) -> int:  # the same small network either way
        return mlpq.resident_bytes(n_aps, 2, mlpq.HEAD_POSITION, 2, 769, anchors, len(name), n_aps=aps)

    return held(0, n_aps, board_set) - held(n_aps, 0, "rssi") + SCAN_CODE_BYTES


def cells_grid(centroids, cell_m: float | None):
    """The cells' squares on their lattice as export writes them (magfuse.track.GridSpec), or None where no
    lattice of at most mlpq.TRACK_LATTICE_MAX squares separates them, one to a square (no grid filter).
    Without a cell size: the largest that puts every centroid in a square of its own."""
    import numpy as np

    from magfuse.errors import UserError
    from magfuse.track import GridSpec

    cen = np.asarray(centroids, dtype=float)
    cell = cell_m
    if cell is None:
        d = np.abs(cen[:, None, :] - cen[None, :, :]).max(axis=2)
        cell = float(d[np.triu_indices(len(cen), 1)].min())
    try:
        return GridSpec.from_cells(cen, cell)
    except UserError:
        return None


def tracking_bytes(centroids=None, cell_m: float | None = None) -> int:
    """The heap the tracking filter of a model takes beside it (trackheap.filter_bytes): a position head's
    (no centroids), or a cells head's on the lattice export gives its cells (cells_grid; none without one)."""
    from magfuse.fw import mlpq, trackheap

    if centroids is None:
        return trackheap.filter_bytes(mlpq.HEAD_POSITION, 2, 0)
    spec = cells_grid(centroids, cell_m)
    n = 0 if spec is None else spec.nx * spec.ny
    side = 0 if spec is None else max(spec.nx, spec.ny)
    return trackheap.filter_bytes(mlpq.HEAD_CELLS, len(centroids), n, side)


def resident_bytes(model, n_anchors: int | None, fset: str) -> int | None:
    """The heap the model's int8 artifact and its tracking filter hold once loaded on a board
    (mlpq.resident_bytes + tracking_bytes), or None for a model that does not export (not an MLP). n_anchors
    is the survey's anchor count (None: the model's input count, the largest it can be). The feature-set name
    counts by its length, as export's board_fit counts it (mlpq.header): a str the node allocates, 32 bytes
    over what the node holds for a name it holds interned (mlpqsize.INTERNED)."""
    from magfuse.fw import mlpq

    if getattr(model, "W1", None) is None:
        return None
    cells = getattr(model, "centroids", None) is not None
    h, n_in = model.W1.shape
    head = mlpq.HEAD_CELLS if cells else mlpq.HEAD_POSITION
    planes = int(getattr(model, "out_planes", 2))  # as export.FloatMLP.from_model writes it
    anchors = n_in if n_anchors is None else n_anchors
    deep = [len(b) for _, b in getattr(model, "deep", None) or []]  # the hidden layers after the first
    resident = mlpq.resident_bytes(
        n_in, h, head, len(model.b2), 769, anchors, len(fset), out_planes=planes, deep=deep
    )
    return resident + tracking_bytes(model.centroids if cells else None, getattr(model, "cell_m", None))
