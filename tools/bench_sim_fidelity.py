#!/usr/bin/env python3
"""Fidelity of the simulated room and laboratory against the reference paper (Sarcevic et al. 2023).

Scenarios: room; lab, the quiet floor (no people about: the lab at night, where the robot maps it and
checks its map); lab-day, the same lab with its people and robots about (people_db 5, docs/simulator.md
"People"): the paper's conditions, which surveyed and tested its lab by day. The room and lab-day rows are
the paper's conditions and are judged against the target; the quiet lab is shown beside them, not judged.

For each scenario: RSSI range, |B| (Bxyz) mean and spread, and the test MAE of a plain WKNN baseline on
RSSI only, on RSSI + Bx, By, Bz and on Bx, By, Bz alone, under the paper's protocols:
  room:         train on every second grid point (even index in survey order), test on the others;
  lab, lab-day: train on all grid points, test on the 20 random off-grid points.
Features are min-max scaled to [-1, 1] on the training points only; an anchor not heard takes -100 dBm.
WKNN: k = 4 neighbours, weights 1/distance (scikit-learn). Magnetometer readings are calibrated with the
robot's true A and b (the paper calibrates before each survey). World seeds 0..4; the table's headline row
is seed 0, and the last columns give the mean and spread over the five seeds.

The paper's numbers are its RSSI-only MLP test MAE (Table 2: room 75.43 cm; Table 3: lab 151.58 cm) and
its Bx, By, Bz-only MLP test MAE (room 141.48 cm, lab 130.49 cm).
The target is the simulated RSSI-only baseline within +-30 % of them in the paper's conditions (room and
lab-day), and the lab's Bxyz spread several times the room's (the paper's Fig. 8).

Usage: python tools/bench_sim_fidelity.py [--seeds 5]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from sklearn.neighbors import KNeighborsRegressor

from magfuse.sim import World, load_scenario

PAPER_RSSI_TEST_MAE_CM = {"room": 75.43, "lab": 151.58}
PAPER_B3_TEST_MAE_CM = {"room": 141.48, "lab": 130.49}  # the Bx, By, Bz-only MLP of Tables 2 and 3
MISSING_DBM = -100.0
# scenario -> (the paper's site it stands for, its conditions, judged against the target)
SCENARIOS = {
    "room": ("room", "paper", True),
    "lab": ("lab", "quiet", False),
    "lab-day": ("lab", "paper", True),
}
TARGET = 0.30  # the RSSI-only baseline within +-30 % of the paper's


def split(survey, site: str):
    grid = np.flatnonzero(survey.kind == "grid")
    if site == "room":
        return grid[0::2], grid[1::2]
    return grid, np.flatnonzero(survey.kind == "test")


def features(survey, with_rssi: bool, with_mag: bool) -> np.ndarray:
    cols = []
    if with_rssi:
        cols.append(np.nan_to_num(survey.mean_rssi(), nan=MISSING_DBM))
    if with_mag:
        cols.append(survey.mag_calibrated_ut())
    return np.column_stack(cols)


def wknn_mae_cm(x: np.ndarray, xy: np.ndarray, train: np.ndarray, test: np.ndarray) -> float:
    lo, hi = x[train].min(axis=0), x[train].max(axis=0)
    span = np.where(hi > lo, hi - lo, 1.0)
    z = 2 * (x - lo) / span - 1
    model = KNeighborsRegressor(n_neighbors=4, weights="distance").fit(z[train], xy[train])
    err = np.linalg.norm(model.predict(z[test]) - xy[test], axis=1)
    return 100 * float(err.mean())


def measure(name: str, seed: int) -> dict:
    world = World(load_scenario(name), seed=seed)
    t0 = time.perf_counter()
    s = world.paper_survey()
    render_s = time.perf_counter() - t0
    grid = s.kind == "grid"
    rssi = s.mean_rssi()[grid]
    bxyz = np.linalg.norm(s.mag_calibrated_ut()[grid], axis=1)
    train, test = split(s, SCENARIOS[name][0])
    return {
        "points": int(grid.sum()),
        "test": len(test),
        "rssi_min": float(np.nanmin(rssi)),
        "rssi_max": float(np.nanmax(rssi)),
        "not_heard": float(np.isnan(rssi).mean()),
        "b_mean": float(np.nanmean(bxyz)),
        "b_std": float(np.nanstd(bxyz)),
        "b_min": float(np.nanmin(bxyz)),
        "b_max": float(np.nanmax(bxyz)),
        "mae_rssi": wknn_mae_cm(features(s, True, False), s.xy, train, test),
        "mae_fused": wknn_mae_cm(features(s, True, True), s.xy, train, test),
        "mae_mag": wknn_mae_cm(features(s, False, True), s.xy, train, test),
        "render_s": render_s,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=5)
    args = ap.parse_args()
    rows = {n: [measure(n, seed) for seed in range(args.seeds)] for n in SCENARIOS}

    print(f"Simulator fidelity (world seeds 0..{args.seeds - 1}; headline = seed 0)")
    print("conditions: paper = the paper's (room; lab-day, people about), quiet = the lab with no people\n")
    hdr = (
        f"{'scenario':8} {'conditions':>10} {'grid':>5} {'test':>4} {'RSSI dBm':>13} {'unheard':>7}"
        f" {'Bxyz uT mean±std':>17} {'Bxyz range':>12} {'survey s':>8}"
    )
    print(hdr)
    for n, rs in rows.items():
        r = rs[0]
        print(
            f"{n:8} {SCENARIOS[n][1]:>10} {r['points']:5d} {r['test']:4d}"
            f" {r['rssi_min']:6.1f}..{r['rssi_max']:5.1f} {r['not_heard']:7.1%}"
            f" {r['b_mean']:8.2f} ± {r['b_std']:5.2f} {r['b_min']:5.1f}..{r['b_max']:5.1f} {r['render_s']:8.3f}"
        )
    print()
    hdr = (
        f"{'scenario':8} {'conditions':>10} {'paper MLP RSSI':>14} {'WKNN RSSI':>10} {'sim/paper':>9}"
        f" {'WKNN RSSI+B':>11} {'fused/RSSI':>10} {'RSSI over seeds':>16} {'RSSI+B over seeds':>18}"
    )
    print("Test MAE, cm (paper: Table 2 room 'every second point, test'; Table 3 lab 'test points')")
    print(hdr)
    verdicts = []
    for n, rs in rows.items():
        r = rs[0]
        a = np.array([x["mae_rssi"] for x in rs])
        b = np.array([x["mae_fused"] for x in rs])
        site, conditions, judged = SCENARIOS[n]
        paper = PAPER_RSSI_TEST_MAE_CM[site]
        print(
            f"{n:8} {conditions:>10} {paper:14.2f} {r['mae_rssi']:10.2f} {r['mae_rssi'] / paper:9.2f}"
            f" {r['mae_fused']:11.2f} {r['mae_fused'] / r['mae_rssi']:10.2f}"
            f" {a.mean():9.2f} ± {a.std():4.1f} {b.mean():11.2f} ± {b.std():4.1f}"
        )
        ratios = r["mae_rssi"] / paper, a.mean() / paper
        if judged:
            within = ["within" if abs(x - 1) <= TARGET else "OUTSIDE" for x in ratios]
            verdicts.append(
                f"{n:8} {ratios[0]:.2f} at seed 0 ({within[0]}), {ratios[1]:.2f} over the seeds ({within[1]})"
            )
        else:
            verdicts.append(
                f"{n:8} {ratios[0]:.2f} at seed 0, {ratios[1]:.2f} over the seeds: the quiet floor, not the"
                " paper's conditions, not judged"
            )
    in_paper = ", ".join(n for n, (_, _, j) in SCENARIOS.items() if j)
    print(f"\nRSSI-only target, sim/paper within 1 ± {TARGET:.2f} in the paper's conditions ({in_paper}):")
    for line in verdicts:
        print(line)
    print(
        "\nTest MAE, cm, of the magnetic field alone (Bx, By, Bz): the paper's MLP against the WKNN baseline"
    )
    print(
        f"{'scenario':8} {'conditions':>10} {'paper MLP B':>11} {'WKNN B':>8} {'sim/paper':>9}"
        f" {'WKNN B over seeds':>18}"
    )
    for n, rs in rows.items():
        c = np.array([x["mae_mag"] for x in rs])
        paper = PAPER_B3_TEST_MAE_CM[SCENARIOS[n][0]]
        print(
            f"{n:8} {SCENARIOS[n][1]:>10} {paper:11.2f} {rs[0]['mae_mag']:8.2f}"
            f" {rs[0]['mae_mag'] / paper:9.2f} {c.mean():11.2f} ± {c.std():4.1f}"
        )
    ratio = rows["lab"][0]["b_std"] / rows["room"][0]["b_std"]
    print(f"\nBxyz spread, lab / room: {ratio:.1f}x (target: several times; paper Fig. 8)")


if __name__ == "__main__":
    main()
