"""The registry's MLP methods: each a TrainedMethod that fits one of magfuse.learn's networks from a Context.

    mlp-lm, mlp-lbfgs, mlp-adam  the paper's MLP swept over hidden sizes x restarts, the network with the
                                 lowest validation error kept (SweptMLP; magfuse.learn.lm, .sklearn_mlp, .sweep)
    mlp-lm-ens                   the same sweep, the ENSEMBLE_K best merged into one network (magfuse.learn.ensemble)
    mlp-mix                      mlp-lm-ens with each network's training part grown by virtual rows interpolated
                                 between neighbouring places (MIX; magfuse.learn.augment)
    mlp-cells                    magfuse's MLP with a softmax over floor cells, sized to the board (CellMLPMethod;
                                 magfuse.learn.cells)
    mlp-deep                     DEEP["layers"] hidden ReLU layers trained by Adam, stopped early on held-out
                                 check tiles, as wide as the board allows (DeepMLPMethod)
    mlp-auto                     the best head of AUTO_CANDIDATES on the best input choice (RSSI alone or fused),
                                 by the error in held-out tiles of the training rows (AutoMLP); the default

Each registers itself (magfuse.learn.registry.register, kind "mlp") when this module is imported; TRAINABLE
are the methods `magfuse train` writes as a bundle and `magfuse export` exports. docs/baselines.md describes
them beside the baselines.
"""

from __future__ import annotations

import time
from dataclasses import replace
from functools import partial

import numpy as np

from magfuse.errors import UserError
from magfuse.learn.budget import model_budget, resident_bytes
from magfuse.learn.cells import CellMLP, DoesNotFit, point_spacing
from magfuse.learn.ensemble import best_k
from magfuse.learn.lm import LMMLP
from magfuse.learn.registry import Context, TrainedMethod, fit, register
from magfuse.learn.sklearn_mlp import SklearnMLP
from magfuse.learn.sweep import sweep as run_sweep

__all__ = [
    "AUTO_CANDIDATES",
    "ENSEMBLE_K",
    "MLP_SOLVERS",
    "TRAINABLE",
    "AutoMLP",
    "CellMLPMethod",
    "DEEP",
    "DeepMLPMethod",
    "SweptMLP",
    "auto_inputs",
    "check_tile_m",
    "check_tiles",
    "zero_inputs",
]

MLP_SOLVERS = {"mlp-lm": "lm", "mlp-lm-ens": "lm", "mlp-mix": "lm", "mlp-lbfgs": "lbfgs", "mlp-adam": "adam"}
ENSEMBLE_K = 5
# mlp-mix's virtual rows (magfuse.learn.augment), LMMLP's settings: per training row mix of them, each interpolated
# towards one of its mix_neighbours nearest surveyed rows, the inputs jittered by mix_noise (scaled units)
MIX = {"mix": 3, "mix_noise": 0.02, "mix_neighbours": 30}
# the heads mlp-auto chooses between (on each input choice); mlp-deep is not one: chosen by the same check
# tiles it lowered the error there but raised it on the test tiles (docs/accuracy.md)
AUTO_CANDIDATES = ("mlp-lm-ens", "mlp-mix", "mlp-cells")
# mlp-deep's network: hidden layers, the widest width (narrowed until it fits the board, not below the
# narrowest), activation, L2 penalty, Adam's mini-batch
DEEP = {"layers": 2, "width": 64, "min_width": 16, "activation": "relu", "alpha": 0.1, "batch_size": 200}
AUTO_SITE_FRACTION = 0.0625  # mlp-auto's check tiles: 1/16 of the site's size...
AUTO_TILE_SPACINGS = 3.0  # ...and at least 3 x the point spacing
AUTO_MIN_TILES = 5  # the fewest check tiles its candidates hold out from


class SweptMLP(TrainedMethod):
    """mlp-lm, mlp-lbfgs, mlp-adam: the sweep's network with the lowest validation error; mlp-lm-ens: its
    ENSEMBLE_K best, each fit on its own 70/30 split, merged into one network."""

    def __init__(self, name: str, ctx: Context):
        super().__init__(ctx)
        self.name = name
        self.solver = MLP_SOLVERS[name]

    def params(self) -> dict:
        s = self.ctx.sweep
        return {
            "solver": self.solver,
            "hidden": list(s.hidden),
            "restarts": s.restarts,
            "seed": self.ctx.seed,
            **({"virtual_rows": MIX} if self.name == "mlp-mix" else {}),
        }

    def fit(self, X, Y) -> SweptMLP:
        sweep, ens = self.ctx.sweep, self.name in ("mlp-lm-ens", "mlp-mix")
        make_net = LMMLP if self.solver == "lm" else partial(SklearnMLP, solver=self.solver)
        if self.name == "mlp-mix":
            make_net = partial(LMMLP, **MIX)
        res = run_sweep(
            X,
            Y,
            hidden=sweep.hidden,
            restarts=sweep.restarts,
            seed=self.ctx.seed,
            n_jobs=sweep.n_jobs,
            groups=self.ctx.groups if self.ctx.tiles is None else self.ctx.tiles,
            make=make_net,
            keep_models=ens,
            # the ensemble's members each hold out their own 30%, so together they learn from every row
            shared_split=not ens,
        )
        how = "chosen by validation error"
        if ens:
            model = best_k(res, ENSEMBLE_K)
            how = (
                f"each fit on its own 70/30 split, the {ENSEMBLE_K} with the lowest validation error "
                "averaged into one network"
            )
        else:
            model = res.best
        if self.name == "mlp-mix":
            how += (
                f"; each network's training part grown by {MIX['mix']} virtual rows per row, interpolated "
                f"towards one of its {MIX['mix_neighbours']} nearest (magfuse.learn.augment)"
            )
        self.network_ = model
        members = model.history.get("members") if ens else None
        self.info_ = {
            "hidden": model.hidden,
            "architecture": (
                f"{len(members)} tanh networks of hidden {', '.join(map(str, members))} averaged into one "
                f"of {model.hidden}"
                if members
                else f"one tanh network of hidden {model.hidden}"
            ),
            "sweep": f"hidden {', '.join(map(str, sweep.hidden))} x {sweep.restarts} restarts, {how}",
        }
        return self


def _reserved(ctx) -> str:
    """What the budget a message names leaves out: ctx.reserve_bytes and what holds them, said; nothing
    where none."""
    n = int(getattr(ctx, "reserve_bytes", 0))
    what = getattr(ctx, "reserve_for", "") or "the node"
    return f" ({n + model_budget(ctx)} less the {n} bytes {what} holds beside it)" if n else ""


class CellMLPMethod(TrainedMethod):
    """mlp-cells: magfuse.learn.cells.CellMLP with its defaults, sized to the board's model heap."""

    name = "mlp-cells"

    def fit(self, X, Y) -> CellMLPMethod:
        ctx = self.ctx
        model = CellMLP(seed=ctx.seed, n_jobs=ctx.sweep.n_jobs, max_bytes=model_budget(ctx)).fit(
            X, Y, ctx.groups, folds_by=ctx.tiles
        )
        hist = model.history
        assert model.W1 is not None and model.centroids is not None  # fitted
        self.network_ = model
        self.info_ = {
            "hidden": int(model.W1.shape[0]),
            "architecture": f"{model.members} tanh networks of hidden {hist['member_hidden']} merged into one "
            f"of {model.W1.shape[0]}, a softmax over {len(model.centroids)} cells",
            "sweep": f"none: {model.members} members of hidden {hist['member_hidden']} on a location-disjoint "
            f"{model.members}-fold split, {len(model.centroids)} cells of {model.cell_m:.2f} m; "
            f"{ctx.board}: {hist['board_fit']}",
            "params": model.params(),
        }
        return self


class DeepMLPMethod(TrainedMethod):
    """mlp-deep: DEEP["layers"] hidden layers of one width, ReLU, trained by scikit-learn's Adam on the
    targets' MSE with an L2 penalty, stopped early on a held-out 30% of whole check tiles
    (_stopping_tiles), the best epoch's weights kept. The width is
    DEEP["width"], or the widest below it (each try 0.8 x narrower) whose int8 model and tracking filter
    fit the board's model heap (budget.model_budget); DoesNotFit where not even DEEP["min_width"] does."""

    name = "mlp-deep"

    def params(self) -> dict:
        return {**DEEP, **super().params()}

    def fit(self, X, Y) -> DeepMLPMethod:
        from magfuse.fw import mlpq
        from magfuse.learn.budget import tracking_bytes

        ctx = self.ctx
        X, Y = np.asarray(X, dtype=float), np.asarray(Y, dtype=float)
        budget, layers = model_budget(ctx), int(DEEP["layers"])
        n_anchors = X.shape[1] if ctx.dataset is None else len(ctx.dataset.anchor_ids)

        def resident(w: int) -> int:  # as budget.resident_bytes counts the trained network
            deep = [w] * (layers - 1)
            n = mlpq.resident_bytes(
                X.shape[1], w, mlpq.HEAD_POSITION, 2, 769, n_anchors, len(ctx.fset), deep=deep
            )
            return n + tracking_bytes()

        width = int(DEEP["width"])
        while resident(width) > budget:
            if width <= DEEP["min_width"]:
                raise DoesNotFit(
                    f"no mlp-deep network of {layers} x {DEEP['min_width']} hidden or more fits {budget} bytes "
                    "of board heap"
                )
            width = max(int(DEEP["min_width"]), int(0.8 * width))
        net = SklearnMLP(
            width,
            solver="adam",
            seed=ctx.seed,
            layers=layers,
            activation=str(DEEP["activation"]),
            alpha=float(DEEP["alpha"]),
            batch_size=int(DEEP["batch_size"]),
        ).fit(X, Y, groups=_stopping_tiles(ctx, Y))
        self.network_ = net
        self.info_ = {
            "hidden": width,
            "architecture": f"{layers} {DEEP['activation']} hidden layers of {width}",
            "sweep": f"none: Adam, alpha {DEEP['alpha']}, early stopping on 30 % of the check tiles held out "
            f"(stopped: {net.history['stop']} after {net.history['epochs']} epochs); {ctx.board}: "
            f"{resident(width)} of {budget} bytes (tracking filter included)",
        }
        return self


class AutoMLP(TrainedMethod):
    """mlp-auto: every head of AUTO_CANDIDATES on every input choice of the feature set (auto_inputs: the
    whole set, and where it fuses RSSI with the magnetic field, RSSI alone) fitted on the training rows with
    the check tiles (check_tiles) as the unit its own held-out part keeps whole (the LM networks' early
    stopping split, the cell members' folds), and scored on the rows it held out: each predicted by networks
    that never saw its tile. The best of those that fit the board is refitted on every training row as the
    method fits by itself (its held-out part whole locations). So the magnetometer is used only where it
    lowered the error in tiles the candidates never saw. For a model that feeds the field map's filter
    (Context.position_only, `train --field-map`) only the position heads are candidates.

    The cost is one fit per candidate and one refit (info["candidates_seconds"] says where the time went).
    The check is not blind for mlp-lm-ens: its members were picked by their error on the same held-out
    tiles (the best ENSEMBLE_K of the sweep), which flatters it a little against mlp-cells, whose
    out-of-fold rows chose nothing."""

    name = "mlp-auto"

    def params(self) -> dict:
        return {
            "candidates": list(AUTO_CANDIDATES),
            "check_tile": self.ctx.sweep.check_tile,
            **super().params(),
        }

    def fit(self, X, Y) -> AutoMLP:
        ctx = self.ctx
        X, Y = np.asarray(X, dtype=float), np.asarray(Y, dtype=float)
        budget = model_budget(ctx)
        n_anchors = None if ctx.dataset is None else len(ctx.dataset.anchor_ids)
        tiles, size = check_tiles(Y, ctx.groups, ctx.sweep.check_tile)
        sub = replace(ctx, tiles=tiles)  # each candidate's own held-out part: whole check tiles
        scores: dict[str, float] = {}
        too_big: dict[str, int | None] = {}
        seconds: dict[str, float] = {}  # where the time goes: each candidate's wall time
        inputs_of = auto_inputs(ctx.fset, X.shape[1])
        for inputs, off in inputs_of.items():
            x = _without(X, off)
            for head in AUTO_CANDIDATES:
                if ctx.position_only and head == "mlp-cells":
                    continue  # the field map's filter is the position head's
                key = f"{head} on {inputs}"
                t0 = time.perf_counter()
                try:
                    cand, cinfo = fit(head, sub, x, Y)
                except DoesNotFit:
                    too_big[key] = None  # no size of it fits
                    continue
                finally:
                    seconds[key] = time.perf_counter() - t0
                zero_inputs(cand, off)
                resident = resident_bytes(cand, n_anchors, ctx.fset)
                if resident is not None and resident > budget:
                    too_big[key] = resident  # cannot run on the board: not considered
                    continue
                scores[key] = float(cinfo["held_out_mae_m"])
        # ties go to the first: RSSI alone before fusion, mlp-lm-ens before mlp-mix before mlp-cells
        for key in sorted(scores, key=lambda k: scores[k]):
            head, inputs = key.split(" on ")
            off = inputs_of[inputs]
            t0 = time.perf_counter()
            try:
                model, info = fit(head, ctx, _without(X, off), Y)
            except DoesNotFit:
                too_big[key] = None
                continue
            finally:
                seconds["refit " + key] = time.perf_counter() - t0
            zero_inputs(model, off)
            resident = resident_bytes(model, n_anchors, ctx.fset)
            if resident is None or resident <= budget:
                break
            too_big[key] = resident  # refitted on all rows it outgrew the board
        else:
            raise UserError(
                f"no mlp-auto candidate fits the {budget}-byte model heap of {ctx.board}{_reserved(ctx)} "
                f"({', '.join(f'{m} {b} bytes' if b else f'{m} no size' for m, b in too_big.items())})"
            )
        how = (
            f"each candidate fitted on the {len(Y)} training rows with whole {size:.2f} m tiles "
            f"({len(np.unique(tiles))}) as its own held-out part, scored on the rows in tiles it never saw; the "
            f"best of those that fit {ctx.board}'s {budget}-byte model heap refitted on all as the method fits"
        )
        if too_big:
            how += "; not considered, too large for the board: " + ", ".join(
                f"{m} ({b} bytes)" if b else f"{m} (no size fits)" for m, b in too_big.items()
            )
        extra = {
            "chosen": head,
            "inputs": inputs,
            "architecture": f"{info['architecture']}; inputs {inputs}",
            "candidates_mae_m": scores,
            "candidates_seconds": seconds,
            "check_tile_m": size,
            "choice": how,
            "board": ctx.board,
        }
        extra.update({"too_large_bytes": too_big, "resident_bytes": resident, "budget_bytes": budget})
        self.network_, self.info_ = model, {**info, **extra}
        return self


def _stopping_tiles(ctx: Context, Y) -> np.ndarray | None:
    """The unit mlp-deep's early stopping holds out whole: mlp-auto's check tiles where it is a candidate
    (ctx.tiles), else check tiles of its own training rows (check_tiles), else (too few tiles) the
    locations. Held-out locations beside trained ones would let it fit neighbours, not places unseen."""
    if ctx.tiles is not None:
        return ctx.tiles
    try:
        return check_tiles(Y, ctx.groups, ctx.sweep.check_tile)[0]
    except UserError:
        return ctx.groups


def _without(X: np.ndarray, columns: list[int]) -> np.ndarray:
    """X with the given input columns set to zero: they carry nothing a network can learn from (and
    zero_inputs then removes their weights, so the network ignores whatever they hold)."""
    if not columns:
        return X
    x = X.copy()
    x[:, columns] = 0.0
    return x


def auto_inputs(fset: str, n_inputs: int) -> dict[str, list[int]]:
    """mlp-auto's input choices for X of feature set fset: name -> the columns left out (set to zero, their
    weights zeroed). The whole set; where it fuses RSSI with magnetic features, RSSI alone as well, first."""
    from magfuse.fw.features import MAG_WIDTH, parse

    uses_rssi, mag = parse(fset)
    if not (uses_rssi and mag):
        return {fset: []}
    return {"rssi": list(range(n_inputs - MAG_WIDTH[mag], n_inputs)), fset: []}


def zero_inputs(model, columns: list[int]) -> None:
    """Zero the first-layer weights of the given input columns in a network (and in the members it merges)."""
    if not columns:
        return
    for net in [model, *(getattr(model, "members_", None) or [])]:
        net.W1[:, columns] = 0.0


def check_tile_m(y_train, groups) -> float:
    """mlp-auto's check tile (m): AUTO_SITE_FRACTION of the site's size (the square root of the training
    positions' bounding-box area), and at least AUTO_TILE_SPACINGS x the point spacing: a tile scales with the
    floor, not with how densely it was sampled (0.1 m bins would otherwise give 0.3 m tiles, no test of
    generalisation)."""
    y_train = np.asarray(y_train, dtype=float)
    w, h = np.ptp(y_train, axis=0)
    site = float(np.sqrt(max(w, 1e-9) * max(h, 1e-9)))
    return max(AUTO_SITE_FRACTION * site, AUTO_TILE_SPACINGS * point_spacing(y_train, groups))


def check_tiles(y_train, groups, size: float | None = None) -> tuple[np.ndarray, float]:
    """(the check tile of each training row, the tile size in metres): squares of `size` metres (None:
    check_tile_m) from the training positions' lower corner, each location in the tile of its mean position
    (so a location is never split). One sentence where they fall in fewer than AUTO_MIN_TILES tiles."""
    y_train = np.asarray(y_train, dtype=float)
    if groups is None:  # each distinct position is one location
        groups = np.unique(np.round(y_train, 6), axis=0, return_inverse=True)[1].ravel()
    size = check_tile_m(y_train, groups) if size is None else float(size)
    if not size > 0:
        raise UserError(f"mlp-auto's check tile must be a positive size in metres, not {size!r}")
    _, loc = np.unique(np.asarray(groups), return_inverse=True)
    loc = loc.ravel()
    n = np.bincount(loc)
    centre = np.stack([np.bincount(loc, y_train[:, k]) / n for k in range(2)], axis=1)
    ij = np.floor((centre - y_train.min(axis=0)) / size).astype(np.int64)
    tile_of_loc = np.unique(ij, axis=0, return_inverse=True)[1].ravel()
    tiles = tile_of_loc[loc]
    if len(np.unique(tiles)) < AUTO_MIN_TILES:
        raise UserError(
            f"mlp-auto cannot hold out {size:.2f} m tiles of these training points: they fall in "
            f"{len(np.unique(tiles))} tiles, and its check needs at least {AUTO_MIN_TILES} (set a smaller "
            "--check-tile)"
        )
    return tiles, size


def _register() -> None:
    for name in MLP_SOLVERS:
        register(name, partial(SweptMLP, name), "mlp")
    register(CellMLPMethod.name, CellMLPMethod, "mlp")
    register(DeepMLPMethod.name, DeepMLPMethod, "mlp")
    register(AutoMLP.name, AutoMLP, "mlp")


_register()
#: the methods `magfuse train` writes as a bundle and `magfuse export` exports (the networks of magfuse.learn)
TRAINABLE = (*sorted(MLP_SOLVERS), CellMLPMethod.name, DeepMLPMethod.name, AutoMLP.name)
