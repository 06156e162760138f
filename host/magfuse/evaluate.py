"""Train and evaluate: the paper's table for any survey, feature sets and methods, under honest protocols.

    magfuse evaluate --db survey.sqlite --protocol grid-test --features all --methods mlp-lm,wknn --out out/eval
    magfuse train --db survey.sqlite --features rssi+bxbybz --protocol grid-test --out model.json
    magfuse report --eval out/eval --out report.md

Every table states its protocol, split sizes and seeds; scaling is fitted on the training rows of each split
only; MLP model selection (hidden size x restarts) uses the model's own 70/30 validation split of the
training rows, never the test rows.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from magfuse.atomic import atomic_write
from magfuse.errors import UserError
from magfuse.features import FEATURE_SETS, FLOOR_DBM, LABELS, MinMax, features_from_arrays, parse_feature_set
from magfuse.protocols import Protocol, Split, errors_m, make_protocol, metrics

MLP_METHODS = {"mlp-lm": "lm", "mlp-lm-ens": "lm", "mlp-lbfgs": "lbfgs", "mlp-adam": "adam"}
AUTO_CANDIDATES = ("mlp-lm-ens", "mlp-cells")  # what mlp-auto chooses between
AUTO_TILE_SPACINGS = 3.0  # mlp-auto's check holds out square tiles of 3 x the point spacing...
AUTO_CHECK_FOLDS = 5  # ...one fold in five of them
TRAINABLE = (*sorted(MLP_METHODS), "mlp-cells", "mlp-auto")  # what `magfuse train` writes and exports
ENSEMBLE_K = 5
DEFAULT_BOARD = "esp32-generic"  # the board profile (magfuse.fw.boardprofile) a trained model must fit
BUNDLE_FORMAT = "magfuse-model"
BUNDLE_VERSION = 1


@dataclass
class Dataset:
    """What evaluation needs of a survey, whatever it came from (the store, the simulator, a real dataset)."""

    name: str
    xy: np.ndarray
    kind: np.ndarray
    location: np.ndarray
    rssi: np.ndarray | None  # (N, A) dBm, NaN = not heard
    mag: np.ndarray | None  # (N, 3) uT, None when the survey has no magnetometer
    anchor_ids: tuple
    anchor_xy: np.ndarray | None = None  # (A, 2), None when unknown
    split: np.ndarray | None = None

    @classmethod
    def from_table(cls, t) -> Dataset:
        mag = t.mag_ut if np.asarray(t.has_mag).any() else None
        axy = np.asarray(t.anchor_xyz)[:, :2]
        split = getattr(t, "split", None)
        location = getattr(t, "location", None)
        return cls(
            t.name,
            t.xy,
            np.asarray(t.kind),
            np.asarray(location) if location is not None else np.array([f"p{s}" for s in t.seq]),
            t.rssi_mean,
            mag,
            tuple(t.anchor_ids),
            None if np.isnan(axy).any() else axy,
            np.asarray(split) if split is not None else None,
        )

    @classmethod
    def from_sim(cls, survey, calibrated: bool = True) -> Dataset:
        """A simulated survey (magfuse.sim.SurveyData); calibrated uses the robot's true iron (the paper
        calibrates before each survey)."""
        scn = survey.scenario
        mag = survey.mag_calibrated_ut() if calibrated else survey.mag_ut()
        return cls(
            scn.name,
            survey.xy,
            np.asarray(survey.kind),
            np.array([f"p{i}" for i in range(len(survey.xy))]),
            survey.mean_rssi(),
            mag,
            scn.anchor_ids,
            np.array([[a.x, a.y] for a in scn.anchors]),
        )

    def features(self, fset: str) -> np.ndarray:
        return features_from_arrays(self.rssi, self.mag, fset)


@dataclass
class Sweep:
    hidden: tuple = tuple(range(1, 101))
    restarts: int = 10
    n_jobs: int = -1


@dataclass
class Result:
    fset: str
    method: str
    protocol: str
    pred: np.ndarray  # (len(test rows), 2)
    truth: np.ndarray
    rows: np.ndarray
    metrics: dict
    seconds: float
    info: dict = field(default_factory=dict)


def make_model(method: str, d: Dataset, fset: str, seed: int):
    """A fresh estimator for a baseline method (MLPs go through the sweep)."""
    from magfuse.models.baselines import make_baseline

    uses_rssi, part = parse_feature_set(fset)
    n_rssi = len(d.anchor_ids) if uses_rssi else 0
    width = features_from_arrays(
        d.rssi[:1] if d.rssi is not None else None, d.mag[:1] if d.mag is not None else None, fset
    ).shape[1]
    return make_baseline(
        method,
        rssi_cols=list(range(n_rssi)),
        mag_cols=list(range(n_rssi, width)),
        anchor_xy=d.anchor_xy,
        seed=seed,
    )


def board_budget(board: str) -> int:
    """The heap (bytes) a loaded int8 model may hold on the named board profile."""
    from magfuse.fw import boardprofile

    try:
        return int(boardprofile.get(board)["model_budget_bytes"])
    except ValueError as exc:
        raise UserError(str(exc)) from None


def resident_bytes(model, d: Dataset | None, fset: str) -> int | None:
    """The heap the model's int8 artifact holds once loaded on a board (mlpq.resident_bytes), or None for
    a model that does not export (not a one-hidden-layer MLP)."""
    from magfuse.fw import mlpq

    if getattr(model, "W1", None) is None:
        return None
    cells = getattr(model, "centroids", None) is not None
    h, n_in = model.W1.shape
    n_anchors = len(d.anchor_ids) if d is not None else n_in
    head = mlpq.HEAD_CELLS if cells else mlpq.HEAD_POSITION
    planes = int(getattr(model, "out_planes", 2))  # as export.FloatMLP.from_model writes it
    return mlpq.resident_bytes(n_in, h, head, len(model.b2), 769, n_anchors, len(fset), out_planes=planes)


def fit_predict(
    method: str,
    d: Dataset,
    fset: str,
    z_train,
    y_train,
    z_test,
    groups,
    seed: int,
    sweep: Sweep,
    board: str = DEFAULT_BOARD,
):
    """Fit on the training rows, predict the test rows; returns (pred, info, model). For a model that held
    training rows out (the MLP methods), info["held_out_mae_m"] is its MAE on them (never test rows).
    mlp-cells sizes itself to the board's model heap, and mlp-auto chooses only among candidates that fit it."""
    from magfuse.models.ensemble import validation_residuals

    pred, info, model = _fit_predict(method, d, fset, z_train, y_train, z_test, groups, seed, sweep, board)
    held = validation_residuals(model, z_train, y_train)
    if held is not None:
        info["held_out_mae_m"] = float(np.hypot(*held[1].T).mean())
    return pred, info, model


def _fit_predict(method, d, fset, z_train, y_train, z_test, groups, seed, sweep, board=DEFAULT_BOARD):
    if method == "mlp-auto":
        budget = board_budget(board)
        check, size = auto_check_split(y_train, groups, seed)
        scores, too_big = {}, {}
        g = None if groups is None else np.asarray(groups)[check.train]
        from magfuse.models.cells import DoesNotFit

        for m in AUTO_CANDIDATES:
            sub = (z_train[check.train], y_train[check.train], z_train[check.test], g)
            try:
                p, _, cand = fit_predict(m, d, fset, *sub, seed, sweep, board)
            except DoesNotFit:
                too_big[m] = None  # no size of it fits
                continue
            resident = resident_bytes(cand, d, fset)
            if resident is not None and resident > budget:
                too_big[m] = resident  # cannot run on the board: not considered
                continue
            scores[m] = float(errors_m(p, y_train[check.test]).mean())
        order = sorted(scores, key=scores.get)  # ties go to the first candidate
        for chosen in order:
            try:
                pred, info, model = fit_predict(
                    chosen, d, fset, z_train, y_train, z_test, groups, seed, sweep, board
                )
            except DoesNotFit:
                too_big[chosen] = None
                continue
            resident = resident_bytes(model, d, fset)
            if resident is None or resident <= budget:
                break
            too_big[chosen] = resident  # refitted on all rows it outgrew the board
        else:
            raise UserError(
                f"no mlp-auto candidate fits the {budget}-byte model heap of {board} "
                f"({', '.join(f'{m} {b} bytes' if b else f'{m} no size' for m, b in too_big.items())})"
            )
        how = (
            f"each candidate fitted on {len(check.train)} training rows and scored on the {len(check.test)} "
            f"in held-out {size:.2f} m tiles, the better one of those that fit {board}'s {budget}-byte model "
            "heap refitted on all"
        )
        if too_big:
            how += "; not considered, too large for the board: " + ", ".join(
                f"{m} ({b} bytes)" if b else f"{m} (no size fits)" for m, b in too_big.items()
            )
        extra = {"chosen": chosen, "candidates_mae_m": scores, "choice": how, "board": board}
        extra.update({"too_large_bytes": too_big, "resident_bytes": resident, "budget_bytes": budget})
        return pred, {**info, **extra}, model
    if method == "mlp-cells":
        from magfuse.models.cells import CellMLP

        model = CellMLP(seed=seed, n_jobs=sweep.n_jobs, max_bytes=board_budget(board)).fit(
            z_train, y_train, groups
        )
        hist = model.history
        info = {
            "hidden": int(model.W1.shape[0]),
            "sweep": f"none: {model.members} members of hidden {hist['member_hidden']} on a location-disjoint "
            f"{model.members}-fold split, {len(model.centroids)} cells of {model.cell_m:.2f} m; "
            f"{board}: {hist['board_fit']}",
            "params": model.params(),
        }
        return model.predict(z_test), info, model
    if method in MLP_METHODS:
        from magfuse.models import mlp

        solver = MLP_METHODS[method]
        make = (
            mlp.LMMLP
            if solver == "lm"
            else (lambda hidden, seed=0, _s=solver: mlp.SklearnMLP(hidden, solver=_s, seed=seed))
        )
        res = mlp.sweep(
            z_train,
            y_train,
            hidden=sweep.hidden,
            restarts=sweep.restarts,
            seed=seed,
            n_jobs=sweep.n_jobs,
            groups=groups,
            make=make,
            keep_models=method == "mlp-lm-ens",
            # the ensemble's members each hold out their own 30%, so together they learn from every row
            shared_split=method != "mlp-lm-ens",
        )
        how = "chosen by validation error"
        if method == "mlp-lm-ens":
            from magfuse.models.ensemble import best_k

            model = best_k(res, ENSEMBLE_K)
            how = (
                f"each fit on its own 70/30 split, the {ENSEMBLE_K} with the lowest validation error "
                "averaged into one network"
            )
        else:
            model = res.best
        info = {
            "hidden": model.hidden,
            "sweep": f"hidden {min(sweep.hidden)}..{max(sweep.hidden)} "
            f"({len(sweep.hidden)} sizes) x {sweep.restarts} restarts, {how}",
        }
        return model.predict(z_test), info, model
    model = make_model(method, d, fset, seed)
    model.fit(z_train, y_train)
    return model.predict(z_test), {"params": model.params()}, model


def auto_check_split(y_train, groups, seed: int) -> tuple[Split, float]:
    """mlp-auto's check on the training rows: square tiles of AUTO_TILE_SPACINGS x the point spacing, one
    fold in AUTO_CHECK_FOLDS of them held out (the rows to score on) and the rest to fit on; and the tile size
    (m). The held-out rows lie in patches three point spacings wide that hold no training place, as where a
    robot leaves the surveyed points or a test holds out whole patches of the floor."""
    from magfuse.models.cells import point_spacing

    y_train = np.asarray(y_train, dtype=float)
    if groups is None:  # each distinct position is one location
        groups = np.unique(np.round(y_train, 6), axis=0, return_inverse=True)[1].ravel()
    size = AUTO_TILE_SPACINGS * point_spacing(y_train, groups)
    try:
        p = make_protocol(
            f"blocks:{size:.3f}:{AUTO_CHECK_FOLDS}", np.full(len(y_train), "grid"), y_train, groups, seed=seed
        )
    except UserError as exc:
        raise UserError(
            f"mlp-auto cannot hold out {size:.2f} m tiles of these training points: {exc}"
        ) from None
    return p.splits[0], size


def run(
    d: Dataset,
    fset: str,
    method: str,
    protocol: Protocol,
    seed: int = 0,
    sweep: Sweep | None = None,
    board: str = DEFAULT_BOARD,
) -> Result:
    sweep = sweep or Sweep()
    x = d.features(fset)
    t0 = time.perf_counter()
    preds, rows, infos = [], [], []
    for s in protocol.splits:
        scaler = MinMax.fit(x[s.train])  # training rows only
        pred, info, _ = fit_predict(
            method,
            d,
            fset,
            scaler.transform(x[s.train]),
            d.xy[s.train],
            scaler.transform(x[s.test]),
            d.location[s.train],
            seed,
            sweep,
            board,
        )
        preds.append(pred)
        rows.append(s.test)
        infos.append(info)
    rows_all = np.concatenate(rows)
    pred = np.concatenate(preds)
    truth = d.xy[rows_all]
    m = metrics(errors_m(pred, truth))
    info = infos[0] if len(infos) == 1 else {"folds": infos}
    return Result(fset, method, protocol.name, pred, truth, rows_all, m, time.perf_counter() - t0, info)


# -------------------------------------------------------------------------------------------- tables


def table(results: list[Result], title: str) -> str:
    """The paper's table layout (Tables 2 and 3): one row per feature set or method, in centimetres."""
    lines = [
        title,
        f"{'used data':22} {'method':12} {'MAE ± STD [cm]':>18} {'RMSE [cm]':>10} "
        f"{'median':>7} {'p90':>7} {'n':>5}",
    ]
    for r in results:
        m = r.metrics
        lines.append(
            f"{LABELS.get(r.fset, r.fset):22} {r.method:12} {100 * m['mae']:8.2f} ± {100 * m['std']:7.2f} "
            f"{100 * m['rmse']:10.2f} {100 * m['median']:7.1f} {100 * m['p90']:7.1f} {m['n']:5d}"
        )
    return "\n".join(lines)


def plot_cdf(results: list[Result], path: Path, title: str, cap_cm: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for r in results:
        e = np.sort(errors_m(r.pred, r.truth)) * 100
        ax.plot(e, np.arange(1, len(e) + 1) / len(e), label=f"{LABELS.get(r.fset, r.fset)} ({r.method})")
    ax.set_xlim(0, cap_cm)
    ax.set_xlabel("error [cm]")
    ax.set_ylabel("CDF")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_error_map(r: Result, d: Dataset, path: Path, scenario=None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 5))
    if scenario is not None:
        from magfuse.sim.render import draw_plan

        draw_plan(ax, scenario, label=False)
    e = errors_m(r.pred, r.truth) * 100
    for (tx, ty), (px, py) in zip(r.truth, r.pred, strict=True):
        ax.plot([tx, px], [ty, py], color="#999999", lw=0.5)
    sc = ax.scatter(r.truth[:, 0], r.truth[:, 1], c=e, cmap="magma_r", s=14, zorder=3)
    fig.colorbar(sc, ax=ax, label="error [cm]")
    ax.set_aspect("equal")
    ax.set_title(f"{d.name}: {LABELS.get(r.fset, r.fset)}, {r.method} ({r.protocol}); lines to the estimate")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ------------------------------------------------------------------------------------------- bundles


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
    from magfuse.models import mlp

    return b, mlp.model_from_dict(b["model"]), MinMax.from_dict(b["scaler"])


# ----------------------------------------------------------------------------------------------- CLI


def _dataset(args) -> Dataset:
    from magfuse.store import Store

    with Store.open(args.db, create=False) as st:
        surveys = st.surveys()
        if not surveys:
            raise UserError(f"{args.db} holds no survey")
        name = args.survey or (surveys[0].name if len(surveys) == 1 else None)
        if name is None:
            raise UserError(
                f"{args.db} holds {len(surveys)} surveys; name one with --survey "
                f"({', '.join(s.name for s in surveys)})"
            )
        return Dataset.from_table(st.load_survey(name))


def _sweep(args) -> Sweep:
    lo, _, hi = args.hidden.partition("-")
    try:
        hidden = tuple(range(int(lo), int(hi or lo) + 1))
    except ValueError:
        raise UserError(f"--hidden takes N or LO-HI, e.g. 1-100, not {args.hidden!r}") from None
    if not hidden or min(hidden) < 1:
        raise UserError(f"--hidden must name sizes of at least 1, not {args.hidden!r}")
    return Sweep(hidden, args.restarts)


def _feature_list(spec: str) -> list[str]:
    sets = list(FEATURE_SETS) if spec == "all" else spec.split(",")
    for f in sets:
        parse_feature_set(f)
    return sets


def _common(p) -> None:
    p.add_argument("--db", required=True, help="fingerprint store (SQLite)")
    p.add_argument("--survey", help="survey name (needed when the store holds several)")
    p.add_argument(
        "--protocol",
        default="grid-test",
        help="all-grid, every-second, grid-test (default), blocks[:SIZE[:FOLDS]], split:A:B",
    )
    p.add_argument("--hidden", default="1-100", help="MLP hidden sizes to sweep, N or LO-HI (default 1-100)")
    p.add_argument("--restarts", type=int, default=10, help="restarts per hidden size (default 10)")
    p.add_argument("--seed", type=int, default=0, help="seed of splits and initial weights (default 0)")


def register(sub) -> None:
    p = sub.add_parser(
        "train",
        help="train a model on a survey and write its bundle (weights, scaling, report)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Example:\n  magfuse train --db survey.sqlite --features rssi+bxbybz --out model.json",
    )
    _common(p)
    p.add_argument("--features", default="rssi+bxbybz", help=f"one of {', '.join(FEATURE_SETS)}")
    p.add_argument("--method", default="mlp-lm", choices=TRAINABLE)
    p.add_argument(
        "--board",
        default=DEFAULT_BOARD,
        help=f"board profile the model must fit (mlp-cells, mlp-auto; default {DEFAULT_BOARD})",
    )
    p.add_argument("--out", required=True, type=Path, help="model bundle (JSON)")
    p.set_defaults(func=_train)

    p = sub.add_parser(
        "evaluate",
        help="the paper-style table, CDF plots and an error map",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Example:\n  magfuse evaluate --db survey.sqlite --features all --methods mlp-lm,wknn "
        "--out out/eval\n  magfuse evaluate --db survey.sqlite --model model.json",
    )
    _common(p)
    p.add_argument("--features", default="all", help="'all' or a comma list of feature sets")
    p.add_argument(
        "--methods",
        default="mlp-lm",
        help="comma list: mlp-lm, mlp-lm-ens, mlp-lbfgs, mlp-adam, mlp-cells, mlp-auto and the baselines",
    )
    p.add_argument(
        "--model", type=Path, help="evaluate this trained bundle on the survey's test rows instead"
    )
    p.add_argument("--out", type=Path, help="folder for the table, the CDF plot and the error map")
    p.set_defaults(func=_evaluate)

    p = sub.add_parser(
        "report",
        help="gather evaluation folders into one Markdown report",
        epilog="Example:\n  magfuse report --eval out/eval --out report.md",
    )
    p.add_argument("--eval", nargs="+", required=True, type=Path, help="folders written by magfuse evaluate")
    p.add_argument("--out", required=True, type=Path, help="the report (Markdown)")
    p.set_defaults(func=_report)


def _train(args) -> int:
    parse_feature_set(args.features)
    d = _dataset(args)
    sweep = _sweep(args)
    protocol = make_protocol(args.protocol, d.kind, d.xy, d.location, d.split, args.seed)
    x = d.features(args.features)
    train = protocol.splits[0].train if len(protocol.splits) == 1 else np.arange(len(x))
    scaler = MinMax.fit(x[train])
    _, info, model = fit_predict(
        args.method,
        d,
        args.features,
        scaler.transform(x[train]),
        d.xy[train],
        scaler.transform(x[train[:1]]),
        d.location[train],
        args.seed,
        sweep,
        args.board,
    )
    report = {
        "survey": d.name,
        "protocol": protocol.name,
        "protocol_description": protocol.description,
        "train_points": int(len(train)),
        "seed": args.seed,
        **info,
    }
    # The POSITION covariance: the error on training rows the model did not learn from (never test rows);
    # a baseline without a held-out part gives its training error.
    from magfuse.models.ensemble import validation_residuals

    z = scaler.transform(x[train])
    held = validation_residuals(model, z, d.xy[train])
    res = held[1] if held is not None else model.predict(z) - d.xy[train]
    c = np.cov(res.T) if len(res) > 2 else np.eye(2)
    report["error_cov_m2"] = [float(c[0, 0]), float(c[0, 1]), float(c[1, 1])]
    if len(protocol.splits) == 1 and not protocol.training_error:
        s = protocol.splits[0]
        err = errors_m(model.predict(scaler.transform(x[s.test])), d.xy[s.test])
        report["test"] = metrics(err)
    with atomic_write(args.out) as f:
        f.write(json.dumps(bundle(d, args.features, args.method, model, scaler, report), indent=1))
    test = report.get("test")
    what = f"{args.method} (chose {info['chosen']})" if "chosen" in info else args.method
    print(
        f"trained {what} on {len(train)} points of {d.name} ({args.features}, hidden {info.get('hidden')}); "
        + (f"test MAE {100 * test['mae']:.1f} cm on {test['n']} points; " if test else "")
        + f"wrote {args.out}"
    )
    return 0


def _evaluate(args) -> int:
    d = _dataset(args)
    if args.model:
        b, model, scaler = load_bundle(args.model)
        if tuple(b["anchor_ids"]) != d.anchor_ids:
            raise UserError(
                f"model {args.model} is for anchors {b['anchor_ids']}, the survey has {list(d.anchor_ids)}"
            )
        test = np.flatnonzero(d.kind == "test")
        if not len(test):
            raise UserError(f"survey {d.name} has no test points to evaluate the model on")
        pred = model.predict(scaler.transform(d.features(b["feature_set"])[test]))
        r = Result(
            b["feature_set"],
            b["method"],
            "model on test points",
            pred,
            d.xy[test],
            test,
            metrics(errors_m(pred, d.xy[test])),
            0.0,
        )
        print(table([r], f"{d.name}: model {args.model} on the {len(test)} test points"))
        return 0
    sets = _feature_list(args.features)
    methods = args.methods.split(",")
    sweep = _sweep(args)
    protocol = make_protocol(args.protocol, d.kind, d.xy, d.location, d.split, args.seed)
    results = [run(d, f, m, protocol, args.seed, sweep) for f in sets for m in methods]
    s = protocol.splits
    title = (
        f"{d.name}: protocol {protocol.name} ({protocol.description}); "
        f"{sum(len(x.train) for x in s) // len(s)} train / {len(protocol.test_rows)} test points; "
        f"seed {args.seed}; MLP sweep hidden {args.hidden} x {args.restarts} restarts"
    )
    text = table(results, title)
    print(text)
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        cap = 300 if np.ptp(d.xy[:, 0]) < 8 else 600
        plot_cdf(results, args.out / "cdf.png", f"{d.name}: error CDF ({protocol.name})", cap)
        best = min(results, key=lambda r: r.metrics["mae"])
        plot_error_map(best, d, args.out / "error_map.png")
        with atomic_write(args.out / "table.txt") as f:
            f.write(text + "\n")
        with atomic_write(args.out / "results.json") as f:
            f.write(
                json.dumps(
                    [
                        {
                            "features": r.fset,
                            "method": r.method,
                            "protocol": r.protocol,
                            **r.metrics,
                            "info": r.info,
                        }
                        for r in results
                    ],
                    indent=1,
                )
            )
    return 0


def _report(args) -> int:
    parts = ["# magfuse evaluation report", ""]
    for folder in args.eval:
        tab = folder / "table.txt"
        if not tab.exists():
            raise UserError(f"{folder} is not a folder written by magfuse evaluate (no table.txt)")
        parts += [f"## {folder.name}", "", "```", tab.read_text().rstrip(), "```", ""]
        for png in ("cdf.png", "error_map.png"):
            if (folder / png).exists():
                rel = os.path.relpath(folder / png, args.out.parent)
                parts += [f"![{folder.name} {png}]({rel})", ""]
    with atomic_write(args.out) as f:
        f.write("\n".join(parts))
    print(f"wrote {args.out} ({len(args.eval)} evaluations)")
    return 0
