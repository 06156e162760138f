"""Every position method by name, behind one interface, and the fit of a method on training rows.

    ctx = Context(dataset, "rssi+bxbybz", seed=0, sweep=Sweep((10, 20), 2), groups=locations)
    model = make("wknn", ctx).fit(X, Y)             # any method: the MLPs and every baseline
    model, info = fit("mlp-auto", ctx, X, Y)         # what train and evaluate call: the trained model, its report

The interface (PositionModel): `fit(X, Y) -> self`, `predict(X) -> (N, 2)` metres, `name`, `params()`; X is
(N, F) min-max scaled to [-1, 1] on the training rows, Y (N, 2) metres. What a method needs beyond X and Y
(the survey's anchors, the feature set, the seed, the MLP sweep, the board the model must fit, the location
of each training row) is the Context its factory gets; every method is made the same way, `make(name, ctx)`.

Methods (METHODS):
  mlp-lm, mlp-lbfgs, mlp-adam  the paper's MLP swept over hidden sizes x restarts, the network with the
                               lowest validation error kept (SweptMLP; magfuse.learn.mlp)
  mlp-lm-ens                   the same sweep, the ENSEMBLE_K best merged into one network (magfuse.learn.ensemble)
  mlp-cells                    magfuse's MLP with a softmax over floor cells, sized to the board (CellMLPMethod)
  mlp-auto                     the better of AUTO_CANDIDATES in held-out tiles of the training rows (AutoMLP)
  the baselines                magfuse.learn.baselines.BASELINES (docs/baselines.md)

A method that trains a network (TrainedMethod) keeps it as `network_`, the model a bundle stores and export
converts, and says what its fit did in `info_`; `fit` returns (that network, or the fitted baseline; the info).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import partial
from typing import Any, Protocol, runtime_checkable

import numpy as np

from magfuse.errors import UserError
from magfuse.features import features_from_arrays, parse_feature_set
from magfuse.learn import mlp
from magfuse.learn.baselines import BASELINES, make_baseline
from magfuse.learn.budget import DEFAULT_BOARD, board_budget, resident_bytes
from magfuse.learn.cells import CellMLP, DoesNotFit, point_spacing
from magfuse.learn.dataset import Dataset
from magfuse.learn.ensemble import best_k, validation_residuals
from magfuse.learn.metrics import errors_m
from magfuse.learn.splits import Split, make_splits

__all__ = [
    "AUTO_CANDIDATES",
    "METHODS",
    "TRAINABLE",
    "AutoMLP",
    "CellMLPMethod",
    "Context",
    "PositionModel",
    "Sweep",
    "SweptMLP",
    "TrainedMethod",
    "auto_check_split",
    "fit",
    "make",
]

MLP_SOLVERS = {"mlp-lm": "lm", "mlp-lm-ens": "lm", "mlp-lbfgs": "lbfgs", "mlp-adam": "adam"}
ENSEMBLE_K = 5
AUTO_CANDIDATES = ("mlp-lm-ens", "mlp-cells")  # what mlp-auto chooses between
AUTO_TILE_SPACINGS = 3.0  # mlp-auto's check holds out square tiles of 3 x the point spacing...
AUTO_CHECK_FOLDS = 5  # ...one fold in five of them


@runtime_checkable
class PositionModel(Protocol):
    """The interface every position model (the baselines and the MLP methods) offers."""

    name: str

    def fit(self, X: np.ndarray, Y: np.ndarray) -> PositionModel: ...

    def predict(self, X: np.ndarray) -> np.ndarray: ...

    def params(self) -> dict: ...


@dataclass
class Sweep:
    """The MLP methods' model selection: every hidden size x restarts, fitted on n_jobs workers."""

    hidden: tuple = tuple(range(1, 101))
    restarts: int = 10
    n_jobs: int = -1

    @classmethod
    def parse(cls, hidden: str, restarts: int) -> Sweep:
        """The sweep of `--hidden N` or `--hidden LO-HI` and `--restarts`; one sentence for a bad one."""
        lo, _, hi = hidden.partition("-")
        try:
            sizes = tuple(range(int(lo), int(hi or lo) + 1))
        except ValueError:
            raise UserError(f"--hidden takes N or LO-HI, e.g. 1-100, not {hidden!r}") from None
        if not sizes or min(sizes) < 1:
            raise UserError(f"--hidden must name sizes of at least 1, not {hidden!r}")
        return cls(sizes, restarts)


@dataclass
class Context:
    """What a method may need beyond X and Y."""

    dataset: Dataset | None  # the survey: its anchors and their positions, the widths of the feature parts
    fset: str  # the feature set of X (magfuse.features)
    seed: int = 0  # every random draw of the method comes from it
    sweep: Sweep = field(default_factory=Sweep)
    board: str = DEFAULT_BOARD  # the board profile whose model heap the model must fit
    groups: np.ndarray | None = None  # the location of each training row: a location stays on one side


class TrainedMethod(ABC):
    """A method that trains a one-hidden-layer network: after fit, `network_` is the network (what a bundle
    stores and export converts) and `info_` what the fit did (the fields of the report)."""

    name: str

    def __init__(self, ctx: Context):
        self.ctx = ctx
        self.network_: Any = None
        self.info_: dict = {}

    @abstractmethod
    def fit(self, X, Y) -> TrainedMethod: ...

    def predict(self, X) -> np.ndarray:
        if self.network_ is None:
            raise UserError(f"the {self.name} model is not trained; fit it first")
        return self.network_.predict(X)

    def params(self) -> dict:
        return {"seed": self.ctx.seed, "board": self.ctx.board}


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
        make_net = mlp.LMMLP if self.solver == "lm" else partial(mlp.SklearnMLP, solver=self.solver)
        res = mlp.sweep(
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


def _baseline(name: str, ctx: Context) -> PositionModel:
    """A fresh baseline with the columns of X that are RSSI and magnetic, and the anchors' positions."""
    d = ctx.dataset
    if d is None:
        raise UserError(f"the baseline {name} needs the survey (its anchors and feature widths)")
    uses_rssi, _part = parse_feature_set(ctx.fset)
    n_rssi = len(d.anchor_ids) if uses_rssi else 0
    width = features_from_arrays(
        d.rssi[:1] if d.rssi is not None else None, d.mag[:1] if d.mag is not None else None, ctx.fset
    ).shape[1]
    return make_baseline(
        name,
        rssi_cols=list(range(n_rssi)),
        mag_cols=list(range(n_rssi, width)),
        anchor_xy=d.anchor_xy,
        seed=ctx.seed,
    )


#: name -> factory(ctx) -> a fresh, unfitted model: the one registry of methods.
METHODS: dict[str, Callable[[Context], PositionModel]] = {
    **{name: partial(SweptMLP, name) for name in MLP_SOLVERS},
    CellMLPMethod.name: CellMLPMethod,
    AutoMLP.name: AutoMLP,
    **{name: partial(_baseline, name) for name in BASELINES},
}
#: the methods `magfuse train` writes as a bundle and `magfuse export` exports (one-hidden-layer networks)
TRAINABLE = (*sorted(MLP_SOLVERS), CellMLPMethod.name, AutoMLP.name)


def make(name: str, ctx: Context) -> PositionModel:
    """A fresh, unfitted model of the named method; one sentence for an unknown name."""
    factory = METHODS.get(name)
    if factory is None:
        raise UserError(f"unknown method {name!r}; known: {', '.join(METHODS)}")
    return factory(ctx)


def fit(name: str, ctx: Context, X, Y) -> tuple[Any, dict]:
    """Fit the named method on the training rows X (scaled), Y (metres): (the trained model, info). The
    model is a TrainedMethod's network_, or the fitted baseline; info is what the fit did (a baseline's
    params()), and for a model that held training rows out (the MLP methods) info["held_out_mae_m"] is its
    MAE on them (never test rows). mlp-cells sizes itself to ctx.board's model heap, and mlp-auto chooses
    only among candidates that fit it."""
    est = make(name, ctx).fit(X, Y)
    info: dict[str, Any]
    if isinstance(est, TrainedMethod):
        model, info = est.network_, est.info_
    else:
        model, info = est, {"params": est.params()}
    held = validation_residuals(model, X, Y)
    if held is not None:
        info["held_out_mae_m"] = float(np.hypot(*held[1].T).mean())
    return model, info
