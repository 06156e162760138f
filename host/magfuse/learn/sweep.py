"""The paper's model selection (Sec. 4.1): every hidden size x restarts fitted, the lowest validation MSE kept.

    >>> from magfuse.learn.sweep import sweep
    >>> res = sweep(X, Y, hidden=range(1, 101), restarts=10)   # the paper's 1..100 x 10, chosen by validation
    >>> res.best, res.by_hidden("val_mae_m")                   # best model; the curve of Figs. 9 and 11

The models are magfuse.learn.lm's LMMLP by default (any `make` with the same fit, e.g. SklearnMLP). The
table's MSEs are in scaled target units (MATLAB's perf); the `*_mae_m` columns are in metres (the paper's
eq. 4).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import cast

import numpy as np

from magfuse.errors import UserError
from magfuse.learn.lm import LMMLP
from magfuse.learn.mlp import MLP, check_seed, check_xy

__all__ = ["COLUMNS", "SweepResult", "sweep"]

COLUMNS = (
    "hidden",
    "restart",
    "seed",
    "val_mse",
    "train_mse",
    "val_mae_m",
    "train_mae_m",
    "epochs",
    "stop",
    "seconds",  # wall time of the fit in its worker
    "cpu_seconds",  # CPU time of the fit: its cost whatever else the machine runs
)


@dataclass
class SweepResult:
    """The sweep's table (one row per fit, COLUMNS) and the model with the lowest validation MSE."""

    best: MLP
    best_row: dict
    rows: list[dict]
    seed: int
    shared_split: bool
    seconds: float  # wall time of the whole sweep
    models: list | None = None  # every fitted model, in row order, when keep_models=True

    def column(self, name: str) -> np.ndarray:
        return np.array([r[name] for r in self.rows])

    def by_hidden(self, metric: str = "val_mae_m") -> tuple[np.ndarray, np.ndarray]:
        """(hidden sizes, metric of the restart with the lowest validation MSE at each size): Figs. 9/11."""
        sizes = sorted({r["hidden"] for r in self.rows})
        pick = [min((r for r in self.rows if r["hidden"] == h), key=lambda r: r["val_mse"]) for h in sizes]
        return np.array(sizes), np.array([r[metric] for r in pick])


def _child_seed(seed: int, hidden: int, restart: int) -> int:
    return int(np.random.SeedSequence([seed, hidden, restart]).generate_state(1)[0])


def _fit_one(make, hidden, restart, seed, split_seed, X, Y, groups):
    t0, c0 = time.perf_counter(), time.process_time()
    model = make(hidden, seed=seed).fit(X, Y, groups=groups, split_seed=split_seed)
    seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    tr, va = model.split_
    h = model.history

    def mae(rows):
        return float(np.hypot(*(model.predict(X[rows]) - Y[rows]).T).mean()) if len(rows) else math.nan

    best_val = h.get("best_val_mse")
    row = {
        "hidden": hidden,
        "restart": restart,
        "seed": seed,
        "val_mse": math.nan if best_val is None else float(best_val),
        "train_mse": float(h["best_train_mse"]),
        "val_mae_m": mae(va),
        "train_mae_m": mae(tr),
        "epochs": int(h["epochs"]),
        "stop": h["stop"],
        "seconds": seconds,
        "cpu_seconds": cpu,
    }
    return row, model


def sweep(
    X,
    Y,
    hidden: Iterable[int] = range(1, 101),
    restarts: int = 10,
    seed: int = 0,
    n_jobs: int = -1,
    groups=None,
    make: Callable = LMMLP,
    shared_split: bool = True,
    keep_models: bool = False,
) -> SweepResult:
    """Fit make(h, seed=s) for every hidden size h x restart, keep the lowest validation MSE (Sec. 4.1).

    Only training data comes in: the choice is argmin of the models' own validation MSE (their internal
    70/30 split of X), never a test error. shared_split=True draws that split once from `seed` for every
    fit, so validation errors compare like with like and restarts differ only in their initial weights
    (the paper's reason for restarts); False redraws it per fit, as MATLAB's dividerand does on every
    train call. Restart seeds come from SeedSequence([seed, h, r]): the same table for any n_jobs. Ties go
    to the smaller network. make is any picklable callable (a class, functools.partial, a top-level function;
    lambdas work with the default loky backend) whose model has fit(X, Y, groups=, split_seed=).
    """
    from joblib import Parallel, delayed

    X, Y = check_xy(X, Y)
    seed = check_seed(seed)
    sizes = [int(h) for h in hidden]
    if not sizes or min(sizes) < 1:
        raise UserError("the sweep needs hidden sizes of at least 1 neuron")
    if restarts < 1:
        raise UserError(f"the sweep needs at least 1 restart, not {restarts}")
    jobs = [(h, r, _child_seed(seed, h, r)) for h in sizes for r in range(restarts)]
    order = sorted(range(len(jobs)), key=lambda i: -jobs[i][0])  # largest first: the workers end together
    split_seed = seed if shared_split else None
    t0 = time.perf_counter()
    out = cast(  # joblib's default return_as="list": one (row, model) per job, in `order`
        list[tuple[dict, MLP]],
        Parallel(n_jobs=n_jobs)(delayed(_fit_one)(make, *jobs[i], split_seed, X, Y, groups) for i in order),
    )
    seconds = time.perf_counter() - t0
    by_job = dict(zip(order, out, strict=True))
    results = [by_job[i] for i in range(len(jobs))]
    rows = [r for r, _ in results]
    val = np.array([r["val_mse"] for r in rows])
    if not np.isfinite(val).all():
        raise UserError("the sweep chooses by validation error, so the models need val_frac > 0")
    best = int(np.argmin(val))
    return SweepResult(
        best=results[best][1],
        best_row=rows[best],
        rows=rows,
        seed=seed,
        shared_split=shared_split,
        seconds=seconds,
        models=[m for _, m in results] if keep_models else None,
    )
