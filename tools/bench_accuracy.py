#!/usr/bin/env python3
"""Accuracy of magfuse's fusion MLP against every baseline, on the simulated room and lab (quiet and by day)
and on real data.

For each dataset: the seven input combinations of Sarcevic et al. 2023 with the LM-trained MLP (the paper's
method, mlp-lm), then on the best combination (the lowest validation error of the paper's MLP: no test data
chooses it) magfuse's MLP (mlp-auto, the default: its three candidates, mlp-cells, mlp-lm-ens and mlp-mix, on
the combination and on RSSI alone within it, each fitted with check tiles of the training rows (1/16 of the
site, at least 3 x the point spacing) as the unit its early stopping and folds hold out and scored on the rows
in tiles it never saw, the best refitted on all), the three alone (mlp-cells: the same tanh network with a
softmax over floor cells, five members merged into one, magfuse.learn.cells; mlp-lm-ens: the paper's sweep's
five best networks by validation error averaged into one; mlp-mix: mlp-lm-ens with virtual rows interpolated
between neighbouring places in each network's training part, magfuse.learn.augment), mlp-deep (two ReLU layers
by Adam, as wide as the board allows; not one of mlp-auto's candidates) and every baseline, side by side, each
with its wall and CPU seconds (every fold's fit and prediction, joblib's workers included), and the ratio of
magfuse's MAE to the best baseline's, and a ceiling line: the best average of 2 to 4 of the table's methods,
chosen on the test rows themselves (an oracle, not a method: the most that averaging up to 4 of them gives).
magfuse's MLP also runs on RSSI alone and on the three RSSI + magnetic combinations; mlp-auto chooses only
among candidates whose int8 model fits the esp32-generic board's model heap (mlp-cells sizes itself to it; the
summary gives the chosen model's heap and the budget, and the MAE before the board check); the fusion gain is
each MLP's best RSSI + magnetic combination (by its validation error) against its own RSSI alone (the paper's
comparison), for the paper's MLP and for magfuse's. The summary gives mlp-auto's median and p90 beside its
mean, and its training cost per dataset.

val MAE is the MAE on the training rows the MLP held out (its validation rows, out-of-bag or out-of-fold
rows), in cm, averaged over folds. Datasets and splits (each table repeats its own):
  room       simulated (world seed 0), every second grid point for training, the others for test (Table 2)
  lab        simulated (world seed 0), grid for training, the 20 random test points for test (Table 3's
             split on the quiet floor: no people about, the lab as the robot maps it at night)
  lab-day    the same split on lab-day, the lab by day with its people and robots about (people_db 5,
             docs/simulator.md "People"): the paper's conditions, so the paper's Table 3 stands beside it
  lab-200    the same quiet lab with 200 random test points instead of 20 (not the paper's split: with
             per-point errors of about 1 m STD, a 20-point MAE has a standard error near 20 cm, a 200-point
             one 7 cm)
  ipin2016   real (Barsocchi et al.), 8 most-detected APs of campaign 1, both campaigns, location-disjoint
             5-fold cross-validation over 3 m tiles (a place's two visits are one location)
  rtt6/<S>   real (haiyaoyu RTT data set), 6-8 fixed APs + phone magnetometer, every 10th sample,
             location-disjoint 5-fold cross-validation over 3 m tiles of 1 m locations
The paper's figures stand beside room and lab-day, the paper's conditions (it surveyed and tested its lab
by day); lab keeps its own section, quiet, beside lab-200, the project's protocol on the floor the reference
models and the demo use, so its figures stay comparable with earlier runs and with lab-200's.
Real datasets are read in place from ../shared/datasets and skipped when absent.
MLP sweep: by default hidden sizes 2, 5, 10, 15, 20, 30, 40, 50 x 3 restarts (the paper's full 1..100 x 10 with
--full); the model is picked by its own 70/30 validation split of the training rows. mlp-cells has no sweep
(5 members of hidden 20, alpha 0.1, cells of 4 x the point spacing). Seeds: world 0, splits, folds and
initial weights 0.

With --report PATH the bench also writes what it prints as a markdown report (docs/accuracy.md is one,
tools/accuracy_report.py its layout): the same tables, with this description and, per dataset, the run that
printed them (the command line, the commit, the date). With --merge as well it reads the report at PATH
first (refusing, before any work and in one sentence, a report it cannot read back; a PATH not there yet
starts a new report) and replaces only the datasets this run covers: every other dataset keeps its section,
its summary and targets rows and its run, byte for byte.

Keeping the report current: a full run takes hours on 2 cores, so the report is kept up to date by partial
reruns. After a change that moves some datasets' figures, rerun those datasets alone with --only (and
--rtt-scenarios), in the configuration their line in the report's header names, with --report
docs/accuracy.md --merge; the header then says which run, commit and date each dataset's figures come from,
so a reader sees which are older than the change. Never edit the report by hand: --merge refuses a report
whose layout an edit changed (a changed figure it cannot tell, and would carry on as the bench's).

Quick configurations (say so when quoting them): --folds N runs only the first N folds of each split,
--features F only RSSI and the combination F (F is then the best combination, not chosen).

Usage: python tools/bench_accuracy.py [--full] [--only room,lab,lab-day,lab-200,ipin2016,rtt6] [--baselines all|knn,wknn,...]
       [--rtt-scenarios S,...] [--folds N] [--features F] [--report PATH [--merge]]
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path

import accuracy_report
import numpy as np

from magfuse.atomic import atomic_write
from magfuse.checks import output_file
from magfuse.errors import UserError
from magfuse.evaluate import Result, run
from magfuse.features import FEATURE_SETS, LABELS
from magfuse.learn.dataset import Dataset
from magfuse.learn.registry import Sweep
from magfuse.learn.splits import make_splits

QUICK_HIDDEN = (2, 5, 10, 15, 20, 30, 40, 50)
# mlp-auto's MAE (cm) before it had to fit the board (artifact version 3, mlp-cells always 5 x 20 hidden at
# 4 x the spacing, no board check), from this bench's earlier runs: the summary prints them beside today's.
BEFORE_CM = {"lab-200": 47.7, "ipin2016": 254.9, "rtt6/Laboratory": 160.8}
OURS = "mlp-auto"
MLPS = (OURS, "mlp-cells", "mlp-lm-ens", "mlp-mix", "mlp-deep")  # mlp-deep: measured beside, not a candidate
# Table 2 (room, every second point, test data) and Table 3 (lab, test points), beside the datasets in the
# paper's conditions: the room, and the lab by day (lab-day)
PAPER_TEST_MAE_CM = {
    "room": {
        "rssi": 75.43,
        "bxbybz": 141.48,
        "bxy_bz": 145.12,
        "bxyz": 167.02,
        "rssi+bxbybz": 76.67,
        "rssi+bxy_bz": 75.03,
        "rssi+bxyz": 77.79,
    },
    "lab-day": {
        "rssi": 151.58,
        "bxbybz": 130.49,
        "bxy_bz": 232.86,
        "bxyz": 255.07,
        "rssi+bxbybz": 77.27,
        "rssi+bxy_bz": 87.63,
        "rssi+bxyz": 126.25,
    },
}


def sim_datasets():
    from dataclasses import replace

    from magfuse.sim import World, load_scenario

    for name, split in (("room", "every-second"), ("lab", "grid-test"), ("lab-day", "grid-test")):
        d = Dataset.from_sim(World(load_scenario(name), seed=0).paper_survey())
        yield name, d, split
    lab = load_scenario("lab")
    dense = replace(lab, survey=replace(lab.survey, test_points=200))
    yield "lab-200", Dataset.from_sim(World(dense, seed=0).paper_survey()), "grid-test"


def real_datasets(root: Path, rtt_scenarios: list[str] | None = None):
    """Real datasets through the importers, into a temporary store."""
    import tempfile

    from magfuse import datasets
    from magfuse.store import Store

    with tempfile.TemporaryDirectory() as tmp:
        db = Path(tmp) / "real.sqlite"
        if (root / "ipin2016_wlan_mag").is_dir():
            datasets.import_ipin2016(root / "ipin2016_wlan_mag", db, "ipin2016", aps=8)
            with Store.open(db, create=False) as st:
                yield "ipin2016", Dataset.from_table(st.load_survey("ipin2016")), "blocks:3:5"
        rtt = root / "rtt_rss_mag_6scenarios"
        if rtt.is_dir():
            for scen in sorted(p.name for p in rtt.iterdir() if p.is_dir()):
                if rtt_scenarios and scen not in rtt_scenarios:
                    continue
                name = f"rtt6/{scen}"
                datasets.import_rtt6(rtt, db, name, scenario=scen, every=10)
                with Store.open(db, create=False) as st:
                    yield name, Dataset.from_table(st.load_survey(name)), "blocks:3:5"


def _chosen(r) -> str:
    """What mlp-auto chose in a result's folds (head on inputs, with counts), or nothing for another method."""
    folds = r.info.get("folds", [r.info])
    chose = [f"{i['chosen']} on {i['inputs']}" for i in folds if "chosen" in i]
    note = ", ".join(f"{c} {chose.count(c)}/{len(chose)}" for c in sorted(set(chose)))
    return f"  chose {note}" if chose else ""


def held_out(r) -> float:
    """A result's MAE on the training rows its models held out, averaged over the split's folds."""
    folds = r.info.get("folds", [r.info])
    return sum(i["held_out_mae_m"] for i in folds) / len(folds)


def bench(
    name: str,
    d: Dataset,
    split_spec: str,
    sweep: Sweep,
    baselines: list[str],
    out: Callable[[str], None] = print,
    folds: int | None = None,
    features: str | None = None,
) -> dict:
    p = make_splits(split_spec, d.kind, d.xy, d.location, d.split, seed=0)
    if folds is not None and folds < len(p.splits):  # a quick configuration: the first folds only
        p.splits = p.splits[:folds]
        p.description += f", only the first {folds} of its folds"
    sets = [f for f in FEATURE_SETS if d.mag is not None or f == "rssi"]
    if features is not None and features in sets:  # a quick configuration: RSSI and this combination only
        sets = list(dict.fromkeys(["rssi", features]))
    t0 = time.perf_counter()
    mlp = {f: run(d, f, "mlp-lm", p, seed=0, sweep=sweep) for f in sets}
    best = features if features in sets else min(sets, key=lambda f: held_out(mlp[f]))
    # magfuse's MLP on RSSI alone, every RSSI + magnetic combination, and the best one
    ours_sets = [f for f in sets if f == "rssi" or f.startswith("rssi+") or f == best]
    cells = {f: run(d, f, OURS, p, seed=0, sweep=sweep) for f in ours_sets}
    base: dict[str, Result | Exception] = {OURS: cells[best]}
    for m in MLPS[1:]:
        base[m] = run(d, best, m, p, seed=0, sweep=sweep)
    for b in baselines:
        try:
            base[b] = run(d, best, b, p, seed=0, sweep=sweep)
        except Exception as exc:  # a baseline that cannot run here (e.g. no anchor positions) says why
            base[b] = exc
    n_train = sum(len(s.train) for s in p.splits) // len(p.splits)
    out(
        f"\n## {name}: {p.description}; {n_train} train / {len(p.test_rows)} test points, "
        f"{len(d.anchor_ids)} anchors; {time.perf_counter() - t0:.0f} s"
    )
    paper = PAPER_TEST_MAE_CM.get(name, {})
    out(
        f"{'used data':18} {'method':12} {'MAE ± STD [cm]':>17} {'RMSE':>7} {'median':>7} {'p90':>7}"
        f" {'wall s':>7} {'CPU s':>7} {'val MAE':>8}" + (f" {'paper MAE':>9}" if paper else "")
    )
    rows = [(f, "mlp-lm", mlp[f]) for f in sets] + [(f, OURS, cells[f]) for f in ours_sets]
    for f, method, r in rows:
        m = r.metrics
        extra = f" {paper[f]:9.2f}" if paper and method == "mlp-lm" else ""
        chose = _chosen(r) if method == OURS else ""
        out(
            f"{LABELS[f]:18} {method:12} {100 * m['mae']:7.2f} ± {100 * m['std']:6.2f} {100 * m['rmse']:7.2f} "
            f"{100 * m['median']:7.1f} {100 * m['p90']:7.1f} {r.seconds:7.1f} {r.cpu_seconds:7.1f} "
            f"{100 * held_out(r):8.1f}{extra}{chose}"
        )
    out(f"-- every method on the best combination by the paper's MLP's validation error ({LABELS[best]}):")
    for b, r in base.items():
        if isinstance(r, Exception):
            out(f"{LABELS[best]:18} {b:12} not run: {r}")
            continue
        m = r.metrics
        out(
            f"{LABELS[best]:18} {b:12} {100 * m['mae']:7.2f} ± {100 * m['std']:6.2f} {100 * m['rmse']:7.2f} "
            f"{100 * m['median']:7.1f} {100 * m['p90']:7.1f} {r.seconds:7.1f} {r.cpu_seconds:7.1f}{_chosen(r)}"
        )
    ok = {b: r.metrics["mae"] for b, r in base.items() if not isinstance(r, Exception) and b not in MLPS}
    ours = cells[best].metrics["mae"]  # base[OURS]
    if ok:
        out(ceiling({b: r for b, r in base.items() if not isinstance(r, Exception)}, min(ok.values())))
    folds = cells[best].info.get("folds", [cells[best].info])
    fit = max(i["resident_bytes"] for i in folds), folds[0]["budget_bytes"]
    dropped = sorted({m for i in folds for m in i.get("too_large_bytes", {})})
    out(
        f"{OURS} on {folds[0]['board']}: resident heap at most {fit[0]} of {fit[1]} bytes; "
        + (
            f"not considered in some fold (too large): {', '.join(dropped)}"
            if dropped
            else "every candidate fit"
        )
    )
    summary = {
        "best": best,
        "mlp": ours,
        "median": cells[best].metrics["median"],
        "p90": cells[best].metrics["p90"],
        "cost": (cells[best].seconds, cells[best].cpu_seconds),
        "rssi": mlp["rssi"].metrics["mae"],
        "fit": fit,
        "folds": len(p.splits),
    }
    if ok:
        top = min(ok, key=lambda b: ok[b])
        summary["best_baseline"] = (top, ok[top])
        out(f"ratio magfuse MLP ({OURS}) / best baseline ({top}): {ours / ok[top]:.3f}")
    for label, res, key in (
        ("paper's MLP (mlp-lm)", mlp, "paper_gain"),
        (f"magfuse MLP ({OURS})", cells, "gain"),
    ):
        # each MLP's best RSSI + magnetic combination (by validation error) against its RSSI alone; mlp-auto
        # given a fused combination may itself choose RSSI alone within it (its check tiles decide)
        fused = min((f for f in res if f.startswith("rssi+")), key=lambda f: held_out(res[f]), default=None)
        if fused:
            gain = 1 - res[fused].metrics["mae"] / res["rssi"].metrics["mae"]
            summary[key] = gain
            out(
                f"fusion vs RSSI only, {label}: {100 * res['rssi'].metrics['mae']:.1f} -> "
                f"{100 * res[fused].metrics['mae']:.1f} cm ({LABELS[fused]}), {100 * gain:.1f} % lower MAE"
            )
    return summary


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--full", action="store_true", help="the paper's sweep: hidden 1..100 x 10 restarts")
    ap.add_argument("--only", default="room,lab,lab-day,lab-200,ipin2016,rtt6")
    ap.add_argument("--baselines", default="all")
    ap.add_argument("--rtt-scenarios", default="", help="comma list of rtt6 scenarios (default: all six)")
    ap.add_argument(
        "--datasets", type=Path, default=Path(__file__).resolve().parents[1].parent / "shared" / "datasets"
    )
    ap.add_argument("--report", type=Path, help="also write what the bench prints as a markdown report")
    ap.add_argument(
        "--merge",
        action="store_true",
        help="with --report: replace only this run's datasets in the report there",
    )
    ap.add_argument("--folds", type=int, help="a quick configuration: only the first N folds of each split")
    ap.add_argument(
        "--features", help="a quick configuration: RSSI and this combination only (no choice among the seven)"
    )
    args = ap.parse_args()
    try:
        old = prepare(args.report, args.merge)
    except UserError as exc:
        print(f"bench_accuracy: {exc}", file=sys.stderr)
        sys.exit(2)
    run_made = accuracy_report.this_run()  # the commit and the code as the run starts
    lines: list[str] = []

    def out(text: str = "") -> None:
        """Print a line of the bench's output and keep it for the report."""
        print(text, flush=True)
        lines.extend(text.split("\n"))

    from magfuse.learn.methods import names

    baselines = list(names("baseline")) if args.baselines == "all" else args.baselines.split(",")
    sweep = Sweep(tuple(range(1, 101)), 10) if args.full else Sweep(QUICK_HIDDEN, 3)
    only = args.only.split(",")
    out(
        f"magfuse accuracy bench; MLP sweep hidden {sweep.hidden[0]}..{sweep.hidden[-1]} "
        f"({len(sweep.hidden)} sizes) x {sweep.restarts} restarts; seeds 0"
    )
    sources = list(sim_datasets()) if {"room", "lab", "lab-day", "lab-200"} & set(only) else []
    summaries = {}
    for name, d, split in sources:
        if name in only:
            summaries[name] = bench(name, d, split, sweep, baselines, out, args.folds, args.features)
    if {"ipin2016", "rtt6"} & set(only):
        if not args.datasets.is_dir():
            print(f"\nreal datasets skipped: {args.datasets} is absent")  # the report names what it lacks
        else:
            chosen = [x for x in args.rtt_scenarios.split(",") if x] or None
            for name, d, split in real_datasets(args.datasets, chosen):
                if name.split("/")[0] in only:
                    summaries[name] = bench(name, d, split, sweep, baselines, out, args.folds, args.features)
    out("\n" + accuracy_report.SUMMARY)
    out(SUMMARY_HEAD)
    for name, s in summaries.items():
        bb = s.get("best_baseline")
        bbs = f"{bb[0]} {100 * bb[1]:.1f}" if bb else "-"
        ratio = f"{s['mlp'] / bb[1]:.3f}" if bb else "-"
        gain, paper = (f"{100 * s[k]:.1f} %" if k in s else "-" for k in ("gain", "paper_gain"))
        before = BEFORE_CM.get(name)
        before = f"{before:9.1f}" if before else f"{'-':>9}"
        heap = f"{s['fit'][0]}/{s['fit'][1]}"
        out(
            f"{name:22} {LABELS[s['best']]:18} {100 * s['mlp']:14.2f} {100 * s['median']:7.1f} "
            f"{100 * s['p90']:7.1f} {before} {bbs:>22} {ratio:>6} {gain:>11} {paper:>9} {heap:>13} "
            f"{s['cost'][0]:12.1f} {s['cost'][1]:7.1f}"
        )
    out(
        f"train wall s, CPU s: {OURS} on the best combination, every fold's fit and prediction (CPU includes "
        "joblib's workers; wall depends on what else the 2 cores run)"
    )
    out("\n" + accuracy_report.TARGETS)
    for line in targets(summaries):
        out(line)
    if args.report:
        new = accuracy_report.from_lines(lines, run_made)
        what = (__doc__ or "").split("\nWith --report")[0].strip()
        with atomic_write(args.report) as f:
            f.write(accuracy_report.render(accuracy_report.merge(old, new) if old is not None else new, what))


CEILING_K = 4  # the committees the ceiling line tries: averages of up to this many methods


def ceiling(results: dict[str, Result], best_baseline: float) -> str:
    """How far the methods of a table can reach together, as a line: the best committee of 2 to CEILING_K of
    them (their positions averaged) chosen on the test rows themselves, an oracle no method can be (a
    method has only its training rows): the most that averaging up to CEILING_K of these methods gives, as
    a ratio to the best baseline."""
    from itertools import combinations

    names = list(results)
    P = np.stack([results[n].pred for n in names])  # (methods, rows, 2): the same rows in every result
    truth = results[names[0]].truth

    def mae(idx) -> float:
        return float(np.mean(np.linalg.norm(P[list(idx)].mean(axis=0) - truth, axis=1)))

    combos = [c for k in range(2, CEILING_K + 1) for c in combinations(range(len(names)), k)]
    if not combos:
        return "ceiling: one method, nothing to combine"
    top = min(combos, key=mae)
    return (
        f"ceiling: the best average of 2 to {CEILING_K} of these {len(names)} methods, chosen on the test "
        f"rows (an oracle, not a method): {', '.join(names[i] for i in top)} {100 * mae(top):.2f} cm, "
        f"{mae(top) / best_baseline:.3f} of the best baseline"
    )


SUMMARY_HEAD = (
    f"{'dataset':22} {'best combination':18} {OURS + ' cm':>14} {'median':>7} {'p90':>7} {'before cm':>9} "
    f"{'best baseline':>22} {'ratio':>6} {'fusion gain':>11} {'(mlp-lm)':>9} {'heap/budget':>13} "
    f"{'train wall s':>12} {'CPU s':>7}"
)


def prepare(path: Path | None, merge: bool) -> accuracy_report.Report | None:
    """Before any work: the report's file checked writable, and with merge the report there read back (None
    when there is none yet); a UserError, one sentence, for a report --merge cannot read (left as it was)."""
    if path is None:
        if merge:
            raise UserError("--merge needs --report PATH: the report to merge this run into")
        return None
    output_file(path, "--report")
    if not merge or not path.exists():
        return None
    try:
        old = accuracy_report.parse(path.read_text(encoding="utf-8"))
        accuracy_report.same_columns(old, SUMMARY_HEAD, targets({})[0])
    except (UserError, OSError, UnicodeDecodeError) as exc:
        raise UserError(f"--merge refuses {path}, left as it was: {exc}") from exc
    return old


RATIO_TARGET = 0.90  # the default's MAE at most this x the best baseline's
FUSION_TOLERANCE = 0.01  # its fused result at most 1 % worse than its own RSSI-only one
TRAIN_TARGET_S = 180.0  # its training at most 3 minutes per dataset (one fit) on 2 cores


def targets(summaries: dict) -> list[str]:
    """One line per dataset: each target of issue #14 and whether this run met it, from the summary's
    figures (the ratio, the fusion gain, one fit's wall time: the folds' cost over their number)."""
    lines = [
        f"{'dataset':22} {'ratio <= ' + str(RATIO_TARGET):>14} {'fused vs RSSI >= -1 %':>22} "
        f"{'one fit <= 180 s':>17}"
    ]
    for name, s in summaries.items():
        bb = s.get("best_baseline")
        ratio = (
            f"{s['mlp'] / bb[1]:.3f} {'met' if s['mlp'] / bb[1] <= RATIO_TARGET else 'NOT met'}"
            if bb
            else "-"
        )
        gain = s.get("gain")
        fusion = (
            f"{100 * gain:.1f} % {'met' if gain >= -FUSION_TOLERANCE else 'NOT met'}"
            if gain is not None
            else "-"
        )
        per_fit = s["cost"][0] / s["folds"]
        cost = f"{per_fit:.0f} s {'met' if per_fit <= TRAIN_TARGET_S else 'NOT met'}"
        lines.append(f"{name:22} {ratio:>14} {fusion:>22} {cost:>17}")
    lines.append(
        "one fit: mlp-auto's wall time on the best combination over the folds run (fit and prediction; the "
        "2 cores shared with other work)"
    )
    return lines


if __name__ == "__main__":
    main()
