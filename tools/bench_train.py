#!/usr/bin/env python3
"""Training cost of the paper's MLP sweep (Sarcevic et al. 2023, Sec. 4.1): LM as trainlm vs sklearn solvers.

Protocol (printed again in the header):
  data      simulated lab, World(load_scenario("lab"), seed=0).paper_survey(): 1408 grid points for
            training, the 20 random test points for testing only
  features  "rssi+bxbybz": mean RSSI of the 5 anchors (not heard -> -100 dBm) and calibrated Bx, By, Bz (uT),
            min-max scaled to [-1, 1] with constants fitted on the grid rows only
  sweep     magfuse.learn.sweep.sweep(seed=0, n_jobs=--jobs) for each solver, side by side in this process:
            every hidden size x restart, one shared seeded 70/30 train/validation split of the grid, restart
            seeds SeedSequence([0, h, r]); the best model is the lowest validation MSE. The test points are
            only predicted afterwards, by that one model; they never take part in the choice.
  solvers   lm     LMMLP: Levenberg-Marquardt as MATLAB trainlm, Table 1 (6000 epochs, 20 validation fails)
            lbfgs  SklearnMLP(solver="lbfgs"): max_iter 2000, no early stopping (sklearn has none for it)
            adam   SklearnMLP(solver="adam"): up to 2000 epochs, early stop after 20 epochs without a new
                   best validation MSE, lr 1e-3, batch 200
Columns: wall time of the sweep and its ratio to LM's; CPU time summed over the fits (what other load on
the machine cannot inflate); the chosen network; its validation MAE (the 30% of the grid) and test MAE (the
20 test points), in metres (eq. 4).
Usage: python tools/bench_train.py [--hidden 1-100] [--restarts 10] [--solvers lm,lbfgs,adam] [--jobs -1]
"""

from __future__ import annotations

import argparse
import functools
import os
import time

import numpy as np

from magfuse.features import MinMax, features_from_arrays
from magfuse.learn.lm import LMMLP
from magfuse.learn.sklearn_mlp import SklearnMLP
from magfuse.learn.sweep import sweep
from magfuse.sim import World, load_scenario

SOLVERS = {
    "lm": LMMLP,
    "lbfgs": functools.partial(SklearnMLP, solver="lbfgs"),
    "adam": functools.partial(SklearnMLP, solver="adam"),
}


def hidden_sizes(spec: str) -> list[int]:
    """'1-100' or '1,5,10' (or a mix: '1-10,20,50')."""
    out = []
    for part in spec.split(","):
        lo, _, hi = part.partition("-")
        out += range(int(lo), int(hi or lo) + 1)
    return out


def lab_data():
    s = World(load_scenario("lab"), seed=0).paper_survey()
    x = features_from_arrays(s.mean_rssi(), s.mag_calibrated_ut(), "rssi+bxbybz")
    grid, test = s.kind == "grid", s.kind == "test"
    scaler = MinMax.fit(x[grid])  # the grid (training) rows only
    return scaler.transform(x[grid]), s.xy[grid], scaler.transform(x[test]), s.xy[test]


def mae(pred, truth) -> float:
    return float(np.hypot(*(pred - truth).T).mean())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--hidden", default="1-100", help="hidden sizes, e.g. 1-100 (default) or 1,5,10,20")
    ap.add_argument("--restarts", type=int, default=10)
    ap.add_argument("--solvers", default="lm,lbfgs,adam", help="comma list of " + ", ".join(SOLVERS))
    ap.add_argument("--jobs", type=int, default=-1, help="joblib workers (default -1: every core)")
    args = ap.parse_args()
    sizes = hidden_sizes(args.hidden)
    solvers = args.solvers.split(",")
    unknown = [s for s in solvers if s not in SOLVERS]
    if unknown:
        ap.error(f"unknown solver(s) {', '.join(unknown)}; known: {', '.join(SOLVERS)}")

    Xg, Yg, Xt, Yt = lab_data()
    fits = len(sizes) * args.restarts
    print("magfuse MLP training bench (tools/bench_train.py)")
    print(
        f"data: simulated lab, world seed 0, paper_survey(): {len(Xg)} grid rows (train), {len(Xt)} test rows"
    )
    print(f"features: rssi+bxbybz ({Xg.shape[1]} inputs; not heard -> -100 dBm), min-max [-1, 1] on the grid")
    print(
        f"sweep: hidden {args.hidden} ({len(sizes)} sizes) x {args.restarts} restarts = {fits} fits per solver; "
        "sweep seed 0, restart seeds SeedSequence([0, h, r]), one shared 70/30 split seeded 0"
    )
    print(
        "choice: lowest validation MSE (the models' own 30% of the grid); test rows predicted afterwards only"
    )
    print(
        f"machine: {os.cpu_count()} cores, n_jobs={args.jobs}, load average at start {os.getloadavg()[0]:.2f}"
    )
    print()

    results = []
    for name in solvers:
        load0 = os.getloadavg()[0]
        t0 = time.perf_counter()
        res = sweep(
            Xg, Yg, hidden=sizes, restarts=args.restarts, seed=0, n_jobs=args.jobs, make=SOLVERS[name]
        )
        wall = time.perf_counter() - t0
        b, row = res.best, res.best_row
        results.append(
            {
                "solver": name,
                "wall": wall,
                "cpu": float(res.column("cpu_seconds").sum()),
                "hidden": row["hidden"],
                "restart": row["restart"],
                "epochs": row["epochs"],
                "stop": row["stop"],
                "val": row["val_mae_m"],
                "test": mae(b.predict(Xt), Yt),
                "load": (load0 + os.getloadavg()[0]) / 2,
                "curve": res.by_hidden("val_mae_m"),
            }
        )
        print(f"  {name}: {wall:.1f} s", flush=True)
    print()

    ref = next((r for r in results if r["solver"] == "lm"), results[0])
    head = (
        f"{'solver':<7}{'fits':>6}{'wall s':>9}{'/ ' + ref['solver']:>8}{'CPU s':>9}{'load':>6}"
        f"{'best H':>8}{'restart':>8}{'epochs':>8}  {'stop':<10}{'val MAE m':>10}{'test MAE m':>11}"
    )
    print(head)
    print("-" * len(head))
    for r in results:
        print(
            f"{r['solver']:<7}{fits:>6}{r['wall']:>9.1f}{r['wall'] / ref['wall']:>8.2f}{r['cpu']:>9.1f}"
            f"{r['load']:>6.1f}{r['hidden']:>8}{r['restart']:>8}{r['epochs']:>8}  {r['stop']:<10}"
            f"{r['val']:>10.3f}{r['test']:>11.3f}"
        )
    print()
    print("validation MAE (m) of the best restart per hidden size (Figs. 9/11 style), every 10th size:")
    for r in results:
        h, v = r["curve"]
        pick = [i for i, hh in enumerate(h) if hh == 1 or hh % 10 == 0] or list(range(len(h)))
        print(f"  {r['solver']:<6}" + " ".join(f"H{h[i]}={v[i]:.3f}" for i in pick))


if __name__ == "__main__":
    main()
