"""Every position method by name, behind one interface: the one registry the MLPs and every baseline are in.

    ctx = Context(dataset, "rssi+bxbybz", seed=0, sweep=Sweep((10, 20), 2), groups=locations)
    model = make("wknn", ctx).fit(X, Y)             # any method: the MLPs and every baseline
    model, info = fit("mlp-auto", ctx, X, Y)         # what train and evaluate call: the trained model, its report
    names("baseline")                                # the baselines, in the order they registered

The interface (PositionModel): `fit(X, Y) -> self`, `predict(X) -> (N, 2)` metres, `name`, `params()`; X is
(N, F) min-max scaled to [-1, 1] on the training rows, Y (N, 2) metres. What a method needs beyond X and Y
(the survey's anchors, the feature set, the seed, the MLP sweep, the board the model must fit, the location
of each training row) is the Context its factory gets; every method is made the same way, `make(name, ctx)`.

How a method gets here: the module that defines it calls `register(name, factory, kind)` when it is
imported (the baselines through magfuse.learn.baseline.register_baseline). magfuse.learn.methods imports
every such module and hands out these lookups, so the catalogue is complete for whoever looks a method up
there. This module imports none of them (they import it), so there is no import cycle.

Methods (METHODS; docs/baselines.md describes each):
  kind "mlp"       mlp-lm, mlp-lm-ens, mlp-lbfgs, mlp-adam, mlp-cells, mlp-auto (magfuse.learn.mlp_methods)
  kind "baseline"  centroid, knn, wknn (magfuse.learn.neighbours); rf, adaboost, gb (.trees); svr, kelm
                   (.kernels); elm, oselm (.elm); gp_knn, pathloss_knn (.radiomap); wqs (.wqs); bayes (.bayes)

A method that trains a network (TrainedMethod) keeps it as `network_`, the model a bundle stores and export
converts, and says what its fit did in `info_`; `fit` returns (that network, or the fitted baseline; the info).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from magfuse.errors import UserError
from magfuse.learn.budget import DEFAULT_BOARD
from magfuse.learn.dataset import Dataset
from magfuse.learn.ensemble import validation_residuals

__all__ = [
    "KINDS",
    "METHODS",
    "Context",
    "Method",
    "PositionModel",
    "Sweep",
    "TrainedMethod",
    "fit",
    "make",
    "names",
    "register",
]

KINDS = ("mlp", "baseline")  # a method is one of magfuse's MLPs or a baseline they are compared with


@runtime_checkable
class PositionModel(Protocol):
    """The interface every position model (the baselines and the MLP methods) offers."""

    name: str

    def fit(self, X: np.ndarray, Y: np.ndarray) -> PositionModel: ...

    def predict(self, X: np.ndarray) -> np.ndarray: ...

    def params(self) -> dict: ...


@dataclass
class Sweep:
    """The MLP methods' model selection: every hidden size x restarts, fitted on n_jobs workers; mlp-auto's
    check tiles of check_tile metres (None: scaled to the site, magfuse.learn.mlp_methods.check_tile_m)."""

    hidden: tuple = tuple(range(1, 101))
    restarts: int = 10
    n_jobs: int = -1
    check_tile: float | None = None

    @classmethod
    def parse(cls, hidden: str, restarts: int) -> Sweep:
        """The sweep of `--hidden` and `--restarts`: a comma list of sizes N and ranges LO-HI (1-100,
        2,5,10,20,40 or 1-5,10,20), in increasing order without repeats; one sentence for a bad one."""
        sizes: list[int] = []
        try:
            for part in hidden.split(","):
                lo, _, hi = part.strip().partition("-")
                run = range(int(lo), int(hi or lo) + 1)
                if not run:
                    raise ValueError(part)
                sizes.extend(run)
        except ValueError:
            raise UserError(
                f"--hidden takes sizes N and ranges LO-HI separated by commas, e.g. 1-100 or 2,5,10,20,40, "
                f"not {hidden!r}"
            ) from None
        if min(sizes) < 1:
            raise UserError(f"--hidden must name sizes of at least 1, not {hidden!r}")
        return cls(tuple(sorted(set(sizes))), restarts)


@dataclass
class Context:
    """What a method may need beyond X and Y."""

    dataset: Dataset | None  # the survey: its anchors and their positions, the widths of the feature parts
    fset: str  # the feature set of X (magfuse.features)
    seed: int = 0  # every random draw of the method comes from it
    sweep: Sweep = field(default_factory=Sweep)
    board: str = DEFAULT_BOARD  # the board profile whose model heap the model must fit
    groups: np.ndarray | None = None  # the location of each training row: a location stays on one side
    # the unit a method's own held-out part keeps whole (early stopping, out-of-fold rows): mlp-auto's
    # check tiles; None: the location
    tiles: np.ndarray | None = None
    # heap the model must leave free on the board beside it (a scan model's AP table and positioning code:
    # magfuse.learn.budget.scan_reserve), taken off the board's model budget (budget.model_budget)
    reserve_bytes: int = 0
    reserve_for: str = ""  # what holds it, for messages: "a scan model", "the compass"
    position_only: bool = False  # the model feeds a position head's filter (--field-map): no cells head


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


@dataclass(frozen=True)
class Method:
    """One entry of the registry: factory(ctx) -> a fresh, unfitted model of the method."""

    name: str
    kind: str  # one of KINDS
    factory: Callable[[Context], PositionModel]


#: name -> Method, in the order the methods registered: the one registry of methods.
METHODS: dict[str, Method] = {}


def register(name: str, factory: Callable[[Context], PositionModel], kind: str) -> None:
    """Enter a method in the registry: make(name, ctx) will return factory(ctx). kind is one of KINDS."""
    if kind not in KINDS:
        raise ValueError(f"a method's kind is one of {', '.join(KINDS)}, not {kind!r}")
    if name in METHODS:
        raise ValueError(f"the method {name!r} is registered twice")
    METHODS[name] = Method(name, kind, factory)


def names(kind: str | None = None) -> tuple[str, ...]:
    """The registered methods (of that kind): kind by kind in the order of KINDS, each kind in the order its
    methods registered (magfuse.learn.methods imports them in a fixed order)."""
    kinds = KINDS if kind is None else (kind,)
    return tuple(n for k in kinds for n, m in METHODS.items() if m.kind == k)


def make(name: str, ctx: Context) -> PositionModel:
    """A fresh, unfitted model of the named method; one sentence for an unknown name."""
    method = METHODS.get(name)
    if method is None:
        raise UserError(f"unknown method {name!r}; known: {', '.join(names())}")
    return method.factory(ctx)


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
