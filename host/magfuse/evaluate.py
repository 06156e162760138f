"""`magfuse evaluate` and `magfuse report`: the paper's table for any survey, feature sets and methods, under
honest splits.

    magfuse evaluate --db survey.sqlite --split grid-test --features all --methods mlp-lm,wknn --out out/eval
    magfuse evaluate --db survey.sqlite --model model.json
    magfuse evaluate --model model.json --tracks walks.csv --out out/tracks   # the trajectory protocol
    magfuse evaluate --scans --db scans.sqlite --scan-features rci+sfe --aps all,pfi:7 --methods wknn  # Wi-Fi
    magfuse report --eval out/eval --out report.md

Every table states its split, split sizes and seeds; each method is fitted (magfuse.learn.registry.fit) on
the training rows of each split with the scaling fitted on those rows only, and scored on its test rows.
MLP model selection (hidden size x restarts) uses the model's own 70/30 validation split of the training
rows, never the test rows. Training one model and writing its bundle is `magfuse train` (magfuse.train);
a Wi-Fi scan survey's table (--scans) is magfuse.scanreport's.
"""

from __future__ import annotations

import argparse
import json
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from magfuse import checks
from magfuse.atomic import atomic_write
from magfuse.errors import UserError
from magfuse.features import FEATURE_SETS, LABELS, MinMax, parse_feature_set
from magfuse.learn.budget import DEFAULT_BOARD
from magfuse.learn.bundle import load_bundle
from magfuse.learn.dataset import Dataset, anchors_option
from magfuse.learn.metrics import errors_m, metrics
from magfuse.learn.registry import Context, Sweep
from magfuse.learn.splits import SplitPlan
from magfuse.scanreport import add_scan_arguments, evaluate_scans
from magfuse.train import add_survey_arguments, not_heard_of, plan_of, sweep_of


@dataclass
class Result:
    fset: str
    method: str
    split: str  # the name of the SplitPlan
    pred: np.ndarray  # (len(test rows), 2)
    truth: np.ndarray
    rows: np.ndarray
    metrics: dict
    seconds: float  # wall time of fitting and predicting, every fold
    info: dict = field(default_factory=dict)
    cpu_seconds: float = 0.0  # CPU time of the same, joblib's workers included (magfuse.learn.cost)


def run(
    d: Dataset,
    fset: str,
    method: str,
    plan: SplitPlan,
    seed: int = 0,
    sweep: Sweep | None = None,
    board: str = DEFAULT_BOARD,
    top_anchors: int | None = None,
) -> Result:
    """Fit the method on the training rows of each split of the plan and score it on that split's test rows
    (the scaling, and with top_anchors the K anchors heard in the most training rows, chosen on the training
    rows only); every fold's predictions pooled into one Result, with its wall and CPU time. A progress bar
    on a terminal's stderr counts the folds."""
    from rich.console import Console
    from rich.progress import Progress

    from magfuse.learn import methods  # scikit-learn: loaded when a model is fitted, not at start-up
    from magfuse.learn.cost import measured

    sweep = sweep or Sweep()
    full = d
    preds, rows, infos = [], [], []
    console = Console(stderr=True)
    with (
        measured() as cost,
        Progress(console=console, transient=True, disable=not console.is_terminal) as bar,
    ):
        task = bar.add_task(f"{method} on {fset}", total=len(plan.splits))
        for s in plan.splits:
            d = full if top_anchors is None else full.top_anchors(s.train, top_anchors)
            x = d.features(fset)
            scaler = MinMax.fit(x[s.train])  # training rows only
            ctx = Context(d, fset, seed, sweep, board, groups=d.location[s.train])
            model, info = methods.fit(method, ctx, scaler.transform(x[s.train]), d.xy[s.train])
            pred = model.predict(scaler.transform(x[s.test]))
            preds.append(pred)
            rows.append(s.test)
            infos.append({**info, "anchors": list(d.anchor_ids)} if top_anchors else info)
            bar.advance(task)
    rows_all = np.concatenate(rows)
    pred = np.concatenate(preds)
    truth = full.xy[rows_all]
    m = metrics(errors_m(pred, truth))
    info = infos[0] if len(infos) == 1 else {"folds": infos}
    return Result(
        fset, method, plan.name, pred, truth, rows_all, m, cost["seconds"], info, cost["cpu_seconds"]
    )


# -------------------------------------------------------------------------------------------- tables


def table(results: list[Result], title: str) -> str:
    """The paper's table layout (Tables 2 and 3): one row per feature set or method, in centimetres, with
    the wall and CPU seconds each took (every fold's fit and prediction)."""
    lines = [
        title,
        f"{'used data':22} {'method':12} {'MAE ± STD [cm]':>18} {'RMSE [cm]':>10} "
        f"{'median':>7} {'p90':>7} {'n':>5} {'wall s':>7} {'CPU s':>7}",
    ]
    for r in results:
        m = r.metrics
        lines.append(
            f"{LABELS.get(r.fset, r.fset):22} {r.method:12} {100 * m['mae']:8.2f} ± {100 * m['std']:7.2f} "
            f"{100 * m['rmse']:10.2f} {100 * m['median']:7.1f} {100 * m['p90']:7.1f} {m['n']:5d} "
            f"{r.seconds:7.1f} {r.cpu_seconds:7.1f}"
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
        from magfuse.plots import draw_plan

        draw_plan(ax, scenario, label=False)
    e = errors_m(r.pred, r.truth) * 100
    for (tx, ty), (px, py) in zip(r.truth, r.pred, strict=True):
        ax.plot([tx, px], [ty, py], color="#999999", lw=0.5)
    sc = ax.scatter(r.truth[:, 0], r.truth[:, 1], c=e, cmap="magma_r", s=14, zorder=3)
    fig.colorbar(sc, ax=ax, label="error [cm]")
    ax.set_aspect("equal")
    ax.set_title(f"{d.name}: {LABELS.get(r.fset, r.fset)}, {r.method} ({r.split}); lines to the estimate")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ----------------------------------------------------------------------------------------------- CLI


def _feature_list(spec: str) -> list[str]:
    sets: list[str] = list(FEATURE_SETS) if spec == "all" else spec.split(",")
    for f in sets:
        parse_feature_set(f)
    return sets


class _HelpNamesMethods(argparse.RawDescriptionHelpFormatter):
    """evaluate --help lists every registered method by name (the registry loads scikit-learn, so only
    when the help is shown)."""

    def _get_help_string(self, action):
        text = action.help or ""
        if action.dest == "methods":
            from magfuse.learn.methods import names

            text += " (" + "; ".join(f"{k}: {', '.join(names(k))}" for k in ("mlp", "baseline")) + ")"
        return text


def register(sub) -> None:
    p = sub.add_parser(
        "evaluate",
        help="the paper-style table, CDF plots and an error map",
        formatter_class=_HelpNamesMethods,
        epilog="Example:\n  magfuse evaluate --db survey.sqlite --features all --methods mlp-lm,wknn "
        "--out out/eval\n  magfuse evaluate --db survey.sqlite --model model.json",
    )
    add_survey_arguments(p, db_required=False)
    p.add_argument("--features", default="all", help="'all' or a comma list of feature sets")
    p.add_argument(
        "--methods",
        default="mlp-lm",
        help="comma list of methods (default mlp-lm)",
    )
    p.add_argument(
        "--model", type=Path, help="evaluate this trained bundle on the survey's test rows instead"
    )
    p.add_argument(
        "--tracks",
        type=Path,
        help="with --model: its test tracks (a CSV with t and track columns), per fix and filtered (magfuse.tracking)",
    )
    p.add_argument("--out", type=Path, help="folder for the table, the CDF plot and the error map")
    add_scan_arguments(p)
    p.set_defaults(func=_evaluate)

    p = sub.add_parser(
        "report",
        help="gather evaluation folders into one Markdown report",
        epilog="Example:\n  magfuse report --eval out/eval --out report.md",
    )
    p.add_argument("--eval", nargs="+", required=True, type=Path, help="folders written by magfuse evaluate")
    p.add_argument("--out", required=True, type=Path, help="the report (Markdown)")
    p.set_defaults(func=_report)


def _evaluate(args) -> int:
    sweep = sweep_of(args)
    k = anchors_option(args.anchors)
    not_heard = not_heard_of(args)
    if args.out:
        checks.output_folder(args.out)
    if args.scans:
        return evaluate_scans(args, sweep, _methods_of(args.methods))
    if args.scan_features is not None or args.aps is not None:
        raise UserError("--scan-features and --aps apply to a scan survey: add --scans")
    if args.tracks:
        from magfuse.tracking import evaluate_cli

        return evaluate_cli(args)
    if not args.db:
        raise UserError("evaluate needs the survey's store (--db), or --model with --tracks")
    d = replace(Dataset.from_store(args.db, args.survey), not_heard=not_heard)
    if args.model:
        b, model, scaler = load_bundle(args.model)
        d = replace(d, not_heard=float(b["floor_dbm"]))  # the model's own fill value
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
    methods = _methods_of(args.methods)
    plan = plan_of(args, d)
    results = [run(d, f, m, plan, args.seed, sweep, top_anchors=k) for f in sets for m in methods]
    s = plan.splits
    title = (
        f"{d.name}: split {plan.name} ({plan.description}); "
        f"{sum(len(x.train) for x in s) // len(s)} train / {len(plan.test_rows)} test points; "
        f"seed {args.seed}; MLP sweep hidden {args.hidden} x {args.restarts} restarts"
    )
    text = table(results, title)
    print(text)
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        cap = 300 if np.ptp(d.xy[:, 0]) < 8 else 600
        plot_cdf(results, args.out / "cdf.png", f"{d.name}: error CDF ({plan.name})", cap)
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
                            "protocol": r.split,  # the key keeps the results.json format
                            **r.metrics,
                            "seconds": r.seconds,
                            "cpu_seconds": r.cpu_seconds,
                            "info": r.info,
                        }
                        for r in results
                    ],
                    indent=1,
                )
            )
    return 0


def _methods_of(spec: str) -> list[str]:
    """The --methods list, every name checked against the registry before any method is fitted."""
    from magfuse.learn import methods as catalogue  # every method registered (scikit-learn loads here)

    methods = spec.split(",")
    unknown = [m for m in methods if m not in catalogue.names()]
    if unknown:
        raise UserError(f"--methods: unknown method {unknown[0]!r}; known: {', '.join(catalogue.names())}")
    return methods


def _report(args) -> int:
    checks.output_file(args.out)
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
