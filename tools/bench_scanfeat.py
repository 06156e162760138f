#!/usr/bin/env python3
"""Positioning from a building's scanned APs, no anchors: seed 001's feature sets, AP selection and floors.

For each dataset: MAE (2D, cm) and, where the site has several floors, floor accuracy, for the feature sets
RCI, SFE, RCI+SFE and dBm (RCI's dBm columns alone; magfuse.learn.scanfeat), with every AP heard in
training and with the K best by permutation feature importance (magfuse.learn.apselect: the importance of
each AP's dBm to an rf model, on held-out tiles of each fold's training scans), for magfuse's MLP
(mlp-auto) and every baseline of the registry that takes a feature matrix (one that needs anchor
positions, pathloss_knn, is listed as not run), each beside the ratio of its MAE to the best baseline's in
the same feature set and selection, run in the same process. Floors first where there are several: a
random-forest floor classifier, then each floor's own model of the method (magfuse.learn.floors). Every
split is location-disjoint: K-fold cross-validation over square tiles (magfuse.learn.splits blocks; a tile
holds its places on every floor, all held out together), the APs, the encoder, the scaling, the floor
classifier and the models chosen on each fold's training scans only. Off-grid test points (kind "test")
are tested in their tile's fold, never trained on. mlp-auto keeps only models that fit the esp32-generic
board's model heap; where none does (many APs as inputs), its row says so.

Datasets:
  office     simulated one-floor office, 24 APs on channels 1/6/11 (magfuse.sim.scan.scan_survey, world
             seed 0), grid at --spacing metres and its test points
  office-3f  its three-floor variant, 36 APs
  ipin2016   real (Barsocchi et al.), both campaigns, all 127 APs (no channels in the data, one floor);
             a place's two scans are one location
Seeds: world 0, tiles to folds 0, models 0, permutations 0. MLP sweep hidden --hidden x --restarts.

Quick configurations (say so when quoting them): --folds-run N scores only the first N folds of each
split; --methods a comma list instead of all; --skip leaves methods out (default gp_knn: one Gaussian
process per feature column, about 9 minutes a fold on the office's RCI+SFE); --spacing a coarser grid;
--sets fewer feature sets.

Usage: python tools/bench_scanfeat.py [--only office,office-3f,ipin2016] [--spacing 1] [--tile 6]
       [--folds 5] [--folds-run N] [--k 7] [--methods all|mlp-auto,wknn,...] [--skip gp_knn]
       [--sets rci,sfe,rci+sfe,dbm] [--hidden 2,5,...] [--restarts 3]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

from magfuse.errors import UserError
from magfuse.learn.registry import Sweep
from magfuse.learn.scan import ScanData
from magfuse.learn.scaneval import ScanResult, fold_aps, run_scan
from magfuse.learn.scanfeat import LABELS, SCAN_SETS, ScanEncoder, context_of, parse_scan_set
from magfuse.learn.splits import make_splits

OURS = "mlp-auto"
REPO = Path(__file__).resolve().parent.parent


def datasets(only: list[str], spacing: float, root: Path):
    from magfuse.sim.scan import scan_survey

    for name in ("office", "office-3f"):
        if name in only:
            yield name, scan_survey(name, 0, spacing)
    ipin = root / "ipin2016_wlan_mag"
    if "ipin2016" in only:
        if ipin.is_dir():
            yield "ipin2016", ScanData.from_ipin2016(ipin)
        else:
            print(f"\n## ipin2016: not run, the dataset is not at {ipin}")


def methods_for(data: ScanData, wanted: str, skip: list[str]) -> tuple[list[str], dict[str, str]]:
    """(the methods to run: mlp-auto, then every baseline that takes a feature matrix; those left out and
    why): a baseline whose model cannot be made from the scans alone (it needs anchor positions) is left out,
    and so is every method in skip (a quick configuration)."""
    from magfuse.learn import methods

    names = [OURS, *methods.names("baseline")] if wanted == "all" else wanted.split(",")
    ctx = context_of(data, ScanEncoder.fit(data, "rci"))
    run, left_out = [], {}
    for n in names:
        if n in skip:
            left_out[n] = "left out of this run (--skip)"
            continue
        try:
            methods.make(n, ctx)
        except UserError as exc:
            left_out[n] = str(exc)
            continue
        run.append(n)
    return run, left_out


def table(results: list[tuple[str, str, str, ScanResult | UserError]], floors: bool) -> list[str]:
    """One line per (feature set, selection, method), with the ratio of its MAE to the group's best
    baseline's."""
    head = f"{'features':9} {'APs':7} {'method':13} {'MAE cm':>8} {'median':>7} {'p90':>7}"
    head += f" {'floor %':>8}" if floors else ""
    head += f" {'x best baseline':>20} {'s':>6}"
    lines = [head]
    groups: dict[tuple[str, str], list[tuple[str, ScanResult | UserError]]] = {}
    for fset, sel, method, r in results:
        groups.setdefault((fset, sel), []).append((method, r))
    for (fset, sel), rs in groups.items():
        base = [r for m, r in rs if m != OURS and isinstance(r, ScanResult)]
        best = min(base, key=lambda r: r.metrics["mae"]) if base else None
        for method, r in rs:
            lead = f"{LABELS[fset]:9} {sel:7} {method:13}"
            if not isinstance(r, ScanResult):
                lines.append(f"{lead} not run: {r}")
                continue
            m = r.metrics
            line = f"{lead} {100 * m['mae']:8.1f} {100 * m['median']:7.1f} {100 * m['p90']:7.1f}"
            line += f" {100 * r.floor_accuracy:8.1f}" if floors else ""
            ratio = f"{m['mae'] / best.metrics['mae']:.2f} ({best.method})" if best else "-"
            lines.append(line + f" {ratio:>20} {r.seconds:6.1f}")
    return lines


def bench(name: str, data: ScanData, args, sweep: Sweep) -> None:
    t0 = time.perf_counter()
    plan = make_splits(f"blocks:{args.tile:g}:{args.folds}", data.kind, data.xy, data.location, seed=0)
    if args.folds_run and args.folds_run < len(plan.splits):  # a quick configuration
        plan.splits = plan.splits[: args.folds_run]
        plan.description += f", only the first {args.folds_run} of its folds"
    names, left_out = methods_for(data, args.methods, args.skip.split(",") if args.skip else [])
    pfi = f"pfi:{args.k}"
    selections = {"all": None, pfi: fold_aps(data, plan, pfi, seed=0, sweep=sweep)}
    t_sel = time.perf_counter() - t0
    results: list[tuple[str, str, str, ScanResult | UserError]] = []
    for fset in args.sets.split(","):
        for sel, aps in selections.items():
            for m in names:
                try:
                    r = run_scan(data, fset, m, plan, seed=0, sweep=sweep, aps=aps, selection=sel)
                except UserError as exc:  # mlp-auto with no candidate small enough for the board
                    r = exc
                results.append((fset, sel, m, r))
    floors = len(data.floors) > 1
    n_train = sum(len(s.train) for s in plan.splits) // len(plan.splits)
    print(
        f"\n## {name}: {data.name}; {len(data)} scans, {len(data.bssids)} APs, {len(data.floors)} floor(s); "
        f"split {plan.name}: {plan.description}; {n_train} train scans per fold on average, "
        f"{len(plan.test_rows)} test scans in all; {time.perf_counter() - t0:.0f} s "
        f"({t_sel:.0f} s choosing APs by PFI)"
    )
    for line in table(results, floors):
        print(line)
    chosen = selections[pfi]
    if chosen:
        print(f"PFI's {args.k} APs in fold 1: {', '.join(chosen[0] or [])}")
    for m, why in left_out.items():
        print(f"{m}: not run: {why}")
    sys.stdout.flush()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", default="office,office-3f,ipin2016")
    ap.add_argument("--spacing", type=float, default=1.0, help="the simulated survey's grid spacing (m)")
    ap.add_argument("--tile", type=float, default=6.0, help="the cross-validation tiles' side (m)")
    ap.add_argument("--folds", type=int, default=5)
    ap.add_argument("--folds-run", type=int, help="a quick configuration: only the first N folds")
    ap.add_argument("--k", type=int, default=7, help="the APs PFI keeps (seed 001: 7)")
    ap.add_argument("--methods", default="all")
    ap.add_argument("--skip", default="gp_knn", help="methods left out (comma list; '' for none)")
    ap.add_argument("--sets", default=",".join(SCAN_SETS))
    ap.add_argument("--hidden", default="2,5,10,15,20,30,40,50")
    ap.add_argument("--restarts", type=int, default=3)
    ap.add_argument("--root", type=Path, help="the folder of the real datasets (default: $MAGFUSE_DATASETS)")
    args = ap.parse_args()
    try:
        for f in args.sets.split(","):
            parse_scan_set(f)
    except UserError as exc:
        ap.error(str(exc))
    root = args.root or Path(os.environ.get("MAGFUSE_DATASETS") or REPO.parent / "shared" / "datasets")
    sweep = Sweep.parse(args.hidden, args.restarts)
    print(
        f"bench_scanfeat: {' '.join(sys.argv[1:]) or '(defaults)'}; MLP sweep hidden {args.hidden} x "
        f"{args.restarts} restarts; seeds 0"
    )
    np.seterr(all="ignore")
    for name, data in datasets(args.only.split(","), args.spacing, root):
        bench(name, data, args, sweep)


if __name__ == "__main__":
    main()
