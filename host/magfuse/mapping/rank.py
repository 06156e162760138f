"""Which inputs matter: permutation feature importance per anchor and per magnetic input (seed 001, Abaci
and Seckin), on held-out tiles, and the accuracy when keeping only the k best anchors.

    r = rank_inputs(Dataset.from_store("survey.sqlite", "lab-drive"), "rssi+bxbybz", method="wknn")
    print(format_ranking(r))

The protocol (docs/mapping.md, "Anchor ranking"): the survey's locations are split into square tiles
(magfuse.learn.splits "blocks:TILE:FOLDS", K folds of whole tiles), so a test location never has a
training location in its tile. For each fold the method is trained on the other folds (min-max scaling
fitted there) and sklearn.inspection.permutation_importance shuffles one input column at a time among the
held-out rows (n_repeats times, seeded): an input's importance is how much the mean position error grows,
in metres, averaged over the folds (weighted by their held-out rows). Anchors are ranked by it, and for
k = 1..A the same folds are refitted with only the k best anchors (and every magnetic input) to give the
MAE. The ranking is made on the same folds that then score the k best, so the k-best MAE is the selected
subset's cross-validated error, not an independent test of the selection.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from magfuse.errors import UserError
from magfuse.features import MinMax, parse_feature_set
from magfuse.learn.dataset import Dataset
from magfuse.learn.metrics import errors_m
from magfuse.learn.splits import make_splits

MAG_INPUTS = {"bxbybz": ("Bx", "By", "Bz"), "bxy_bz": ("Bxy", "Bz"), "bxyz": ("Bxyz",)}


@dataclass
class Ranking:
    fset: str
    method: str
    split: str
    inputs: list[str]  # one name per feature column: "anchor ID", then the magnetic inputs
    importance_m: np.ndarray  # (F,) mean error increase when the column is shuffled
    importance_std_m: np.ndarray  # (F,) its spread over the repeats and folds
    baseline_mae_m: float  # every input kept
    kbest: list[tuple[int, tuple[int, ...], float]]  # (k, the k best anchors, MAE m)


def _subset(d: Dataset, anchors: list[int]) -> Dataset:
    cols = [d.anchor_ids.index(a) for a in anchors]
    return Dataset(
        d.name,
        d.xy,
        d.kind,
        d.location,
        None if d.rssi is None else d.rssi[:, cols],
        d.mag,
        tuple(anchors),
        None if d.anchor_xy is None else d.anchor_xy[cols],
        d.split,
    )


def _folds(d: Dataset, method: str, fset: str, plan, seed: int):
    """(model, scaled held-out X, held-out Y) of each fold."""
    from magfuse.learn.methods import make
    from magfuse.learn.registry import Context

    X = d.features(fset)
    for s in plan.splits:
        scaler = MinMax.fit(X[s.train])
        model = make(method, Context(d, fset, seed=seed)).fit(scaler.transform(X[s.train]), d.xy[s.train])
        yield model, scaler.transform(X[s.test]), d.xy[s.test]


def _cv_mae(d: Dataset, method: str, fset: str, plan, seed: int) -> float:
    errs = [errors_m(m.predict(Xt), Yt) for m, Xt, Yt in _folds(d, method, fset, plan, seed)]
    return float(np.concatenate(errs).mean())


def rank_inputs(
    d: Dataset,
    fset: str = "rssi+bxbybz",
    method: str = "wknn",
    tile_m: float = 2.0,
    folds: int = 5,
    repeats: int = 5,
    seed: int = 0,
) -> Ranking:
    """The importance of each input and the k-best-anchor MAE (see the module docstring)."""
    from sklearn.inspection import permutation_importance

    uses_rssi, part = parse_feature_set(fset)
    if not uses_rssi:
        raise UserError(f"anchor ranking needs RSSI inputs; the feature set '{fset}' has none")
    split = f"blocks:{tile_m:g}:{folds}"
    plan = make_splits(split, d.kind, d.xy, d.location, seed=seed)
    names = [f"anchor {a}" for a in d.anchor_ids] + list(MAG_INPUTS.get(part, ()))

    def score(est, X, Y):
        return -float(errors_m(est.predict(X), Y).mean())

    imp, sq, n_all, errs = np.zeros(len(names)), np.zeros(len(names)), 0, []
    for model, Xt, Yt in _folds(d, method, fset, plan, seed):
        r = permutation_importance(model, Xt, Yt, scoring=score, n_repeats=repeats, random_state=seed)
        n = len(Yt)
        shuffled = np.asarray(r["importances"])  # pyright: ignore[reportIndexIssue]  (a Bunch: untyped)
        imp += shuffled.mean(axis=1) * n
        sq += (shuffled**2).mean(axis=1) * n
        n_all += n
        errs.append(errors_m(model.predict(Xt), Yt))
    imp /= n_all
    std = np.sqrt(np.maximum(sq / n_all - imp**2, 0.0))
    order = sorted(range(len(d.anchor_ids)), key=lambda a: -imp[a])
    ranked = [d.anchor_ids[a] for a in order]
    kbest = []
    for k in range(1, len(ranked) + 1):
        keep = ranked[:k]
        kbest.append((k, tuple(keep), _cv_mae(_subset(d, keep), method, fset, plan, seed)))
    return Ranking(fset, method, plan.description, names, imp, std, float(np.concatenate(errs).mean()), kbest)


def format_ranking(r: Ranking) -> str:
    """The importance table (most important first) and the k-best table."""
    lines = [
        f"permutation importance, {r.method} on {r.fset}, {r.split}; MAE with every input {r.baseline_mae_m:.3f} m",
        f"{'input':<12} {'+MAE m':>8} {'std':>7}",
    ]
    for i in np.argsort(-r.importance_m, kind="stable"):
        lines.append(f"{r.inputs[i]:<12} {r.importance_m[i]:>8.3f} {r.importance_std_m[i]:>7.3f}")
    lines += ["", f"{'k':>2} {'MAE m':>7}  anchors kept"]
    for k, keep, mae in r.kbest:
        lines.append(f"{k:>2} {mae:>7.3f}  {', '.join(str(a) for a in keep)}")
    return "\n".join(lines)
