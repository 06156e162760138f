"""The registry's MLP methods: each a TrainedMethod that fits one of magfuse.learn's networks from a Context.

    mlp-lm, mlp-lbfgs, mlp-adam  the paper's MLP swept over hidden sizes x restarts, the network with the
                                 lowest validation error kept (SweptMLP; magfuse.learn.lm, .sklearn_mlp, .sweep)
    mlp-lm-ens                   the same sweep, the ENSEMBLE_K best merged into one network (magfuse.learn.ensemble)
    mlp-cells                    magfuse's MLP with a softmax over floor cells, sized to the board (CellMLPMethod;
                                 magfuse.learn.cells)
    mlp-auto                     the better of AUTO_CANDIDATES in held-out tiles of the training rows (AutoMLP)

Each registers itself (magfuse.learn.registry.register, kind "mlp") when this module is imported; TRAINABLE
are the methods `magfuse train` writes as a bundle and `magfuse export` exports. docs/baselines.md describes
them beside the baselines.
"""

from __future__ import annotations

from dataclasses import replace
from functools import partial

import numpy as np

from magfuse.errors import UserError
from magfuse.learn.budget import board_budget, resident_bytes
from magfuse.learn.cells import CellMLP, DoesNotFit, point_spacing
from magfuse.learn.ensemble import best_k
from magfuse.learn.lm import LMMLP
from magfuse.learn.metrics import errors_m
from magfuse.learn.registry import Context, TrainedMethod, fit, register
from magfuse.learn.sklearn_mlp import SklearnMLP
from magfuse.learn.splits import Split, make_splits
from magfuse.learn.sweep import sweep as run_sweep

__all__ = [
    "AUTO_CANDIDATES",
    "ENSEMBLE_K",
    "MLP_SOLVERS",
    "TRAINABLE",
    "AutoMLP",
    "CellMLPMethod",
    "SweptMLP",
    "auto_check_split",
]

MLP_SOLVERS = {"mlp-lm": "lm", "mlp-lm-ens": "lm", "mlp-lbfgs": "lbfgs", "mlp-adam": "adam"}
ENSEMBLE_K = 5
AUTO_CANDIDATES = ("mlp-lm-ens", "mlp-cells")  # what mlp-auto chooses between
AUTO_TILE_SPACINGS = 3.0  # mlp-auto's check holds out square tiles of 3 x the point spacing...
AUTO_CHECK_FOLDS = 5  # ...one fold in five of them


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
        }

    def fit(self, X, Y) -> SweptMLP:
        sweep, ens = self.ctx.sweep, self.name == "mlp-lm-ens"
        make_net = LMMLP if self.solver == "lm" else partial(SklearnMLP, solver=self.solver)
        res = run_sweep(
            X,
            Y,
            hidden=sweep.hidden,
            restarts=sweep.restarts,
            seed=self.ctx.seed,
            n_jobs=sweep.n_jobs,
            groups=self.ctx.groups,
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
        self.network_ = model
        self.info_ = {
            "hidden": model.hidden,
            "sweep": f"hidden {min(sweep.hidden)}..{max(sweep.hidden)} "
            f"({len(sweep.hidden)} sizes) x {sweep.restarts} restarts, {how}",
        }
        return self


class CellMLPMethod(TrainedMethod):
    """mlp-cells: magfuse.learn.cells.CellMLP with its defaults, sized to the board's model heap."""

    name = "mlp-cells"

    def fit(self, X, Y) -> CellMLPMethod:
        ctx = self.ctx
        model = CellMLP(seed=ctx.seed, n_jobs=ctx.sweep.n_jobs, max_bytes=board_budget(ctx.board)).fit(
            X, Y, ctx.groups
        )
        hist = model.history
        assert model.W1 is not None and model.centroids is not None  # fitted
        self.network_ = model
        self.info_ = {
            "hidden": int(model.W1.shape[0]),
            "sweep": f"none: {model.members} members of hidden {hist['member_hidden']} on a location-disjoint "
            f"{model.members}-fold split, {len(model.centroids)} cells of {model.cell_m:.2f} m; "
            f"{ctx.board}: {hist['board_fit']}",
            "params": model.params(),
        }
        return self


class AutoMLP(TrainedMethod):
    """mlp-auto: each of AUTO_CANDIDATES fitted on the training rows outside held-out tiles
    (auto_check_split) and scored in them; the better one of those that fit the board refitted on all."""

    name = "mlp-auto"

    def params(self) -> dict:
        return {"candidates": list(AUTO_CANDIDATES), **super().params()}

    def fit(self, X, Y) -> AutoMLP:
        ctx = self.ctx
        budget = board_budget(ctx.board)
        n_anchors = None if ctx.dataset is None else len(ctx.dataset.anchor_ids)
        check, size = auto_check_split(Y, ctx.groups, ctx.seed)
        scores, too_big = {}, {}
        g = None if ctx.groups is None else np.asarray(ctx.groups)[check.train]
        for m in AUTO_CANDIDATES:
            try:
                cand, _ = fit(m, replace(ctx, groups=g), X[check.train], Y[check.train])
            except DoesNotFit:
                too_big[m] = None  # no size of it fits
                continue
            resident = resident_bytes(cand, n_anchors, ctx.fset)
            if resident is not None and resident > budget:
                too_big[m] = resident  # cannot run on the board: not considered
                continue
            scores[m] = float(errors_m(cand.predict(X[check.test]), Y[check.test]).mean())
        order = sorted(scores, key=lambda m: scores[m])  # ties go to the first candidate
        for chosen in order:
            try:
                model, info = fit(chosen, ctx, X, Y)
            except DoesNotFit:
                too_big[chosen] = None
                continue
            resident = resident_bytes(model, n_anchors, ctx.fset)
            if resident is None or resident <= budget:
                break
            too_big[chosen] = resident  # refitted on all rows it outgrew the board
        else:
            raise UserError(
                f"no mlp-auto candidate fits the {budget}-byte model heap of {ctx.board} "
                f"({', '.join(f'{m} {b} bytes' if b else f'{m} no size' for m, b in too_big.items())})"
            )
        how = (
            f"each candidate fitted on {len(check.train)} training rows and scored on the {len(check.test)} "
            f"in held-out {size:.2f} m tiles, the better one of those that fit {ctx.board}'s {budget}-byte model "
            "heap refitted on all"
        )
        if too_big:
            how += "; not considered, too large for the board: " + ", ".join(
                f"{m} ({b} bytes)" if b else f"{m} (no size fits)" for m, b in too_big.items()
            )
        extra = {"chosen": chosen, "candidates_mae_m": scores, "choice": how, "board": ctx.board}
        extra.update({"too_large_bytes": too_big, "resident_bytes": resident, "budget_bytes": budget})
        self.network_, self.info_ = model, {**info, **extra}
        return self


def auto_check_split(y_train, groups, seed: int) -> tuple[Split, float]:
    """mlp-auto's check on the training rows: square tiles of AUTO_TILE_SPACINGS x the point spacing, one
    fold in AUTO_CHECK_FOLDS of them held out (the rows to score on) and the rest to fit on; and the tile size
    (m). The held-out rows lie in patches three point spacings wide that hold no training place, as where a
    robot leaves the surveyed points or a test holds out whole patches of the floor."""
    y_train = np.asarray(y_train, dtype=float)
    if groups is None:  # each distinct position is one location
        groups = np.unique(np.round(y_train, 6), axis=0, return_inverse=True)[1].ravel()
    size = AUTO_TILE_SPACINGS * point_spacing(y_train, groups)
    try:
        p = make_splits(
            f"blocks:{size:.3f}:{AUTO_CHECK_FOLDS}", np.full(len(y_train), "grid"), y_train, groups, seed=seed
        )
    except UserError as exc:
        raise UserError(
            f"mlp-auto cannot hold out {size:.2f} m tiles of these training points: {exc}"
        ) from None
    return p.splits[0], size


def _register() -> None:
    for name in MLP_SOLVERS:
        register(name, partial(SweptMLP, name), "mlp")
    register(CellMLPMethod.name, CellMLPMethod, "mlp")
    register(AutoMLP.name, AutoMLP, "mlp")


_register()
#: the methods `magfuse train` writes as a bundle and `magfuse export` exports (one-hidden-layer networks)
TRAINABLE = (*sorted(MLP_SOLVERS), CellMLPMethod.name, AutoMLP.name)
