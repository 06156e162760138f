#!/usr/bin/env python3
"""Mapping the simulated lab by driving against today's stop-and-go survey, densification, and keeping the
map true (change detection and repair). World seed 0 throughout (unless --densify-world-seeds says more);
every other seed is printed.

1. Survey: robot time to map the lab and the lab-200 MAE of one model trained on each map, side by side.
   Stop-and-go: every one of the plan's 1408 grid points, at the board's own sampling time per point
   measured on the simulated board (magfuse.collect against magfuse.sim.boardsim, its virtual clock, over
   the first --board-points points, as `make demo` collects) plus the scenario's move time between points
   (survey.move_s); its fingerprints are the world's stationary survey of the grid (10 samples a point,
   seed 0). Driving: coverage of the floor (magfuse.mapping.simdrive.coverage: lanes along x, every
   drivable stretch of each) at each speed and lane spacing (sample seed 0), each drive ending when the
   stop-and-go survey ends, binned into 0.2 m cells (the grid's pitch); robot time is the path's
   duration. A last row drives trajectory.lawnmower (a lane's first to last drivable point, round each
   obstacle by the shortest route), and under it the stop-and-go map cut to the grid points within
   0.1 m of that path: what its map loses by the stretches it skips; "+densified" is the same map with every floor cell it
   lacks predicted by pathloss+idw (F2's densify). The lab-200 fixes: the lab's 200 random test points
   (tools/bench_accuracy.py's lab-200), from the scenario's test_delay_h (0.5 h) after the maps end, as
   the paper's test points, at a random heading each (magfuse.mapping.simchange.test_fixes). Model:
   --method (default mlp-auto, bench_accuracy's default; --quick uses wknn) on --features (rssi+bxbybz),
   seed 0. Ratios: against stop-and-go.
2. Densification: F2's evaluate_densification on the lab with 30 % never driven (a corner block, then a
   strip across the middle), seeds 0, wknn on rssi; then the MAE by each fix's distance to the nearest
   measured cell (gap_table), and (not with --quick) none, walls+idw and walls+gpr again on rssi+bxbybz,
   the magnetic field densified with the radio. --densify-world-seeds 0,1,2,3 repeats both cases in other
   worlds (the plan the same, the shadowing, the anchors' offsets and the steel's moments drawn anew) and
   prints each method's MAE / none per world seed.
3. Change detection (magfuse.mapping.change) of a map driven (coverage) at 0.5 m lanes and 0.5 m/s: each of the four
   simulated changes (lab-anchor-moved, -off, -weak, lab-cabinet-moved) re-driven (coverage) over the west quarter of
   the floor (x 0-3 m: 25 %) a day later (sample seed 7); then 10 unchanged re-drives (sample seeds
   11-20, each quarter of the floor in turn, 6-51 h after the map). After `map update` (update_map) the
   lab-200 MAE (fixes 1 h after the re-drive, in the changed world) against a fresh full drive of the
   changed lab at the re-drive's time; ratio updated / fresh. Then the guided follow-up: the drives
   map check proposes from the west quarter's findings (magfuse.mapping.followup: a box round a moved
   anchor's located position, a changed area and its margin), each driven (coverage) after the one before
   it (sample seeds 9, 10, ...), their share of the floor, and the MAE after update_map from the re-drive
   and the follow-ups together (the later winning per cell), against the same fresh drive. Last,
   lab-anchor-weak re-driven at the unchanged re-drives' times and places: how often the -6 dB is flagged
   when the drift has moved on. Every unchanged re-drive is also asked for a follow-up (none expected).

Usage: python tools/bench_survey.py [--quick] [--method M] [--features F]
--quick (say so when quoting it): wknn, one speed/spacing pair less, densification without gpr and the
magnetic pass, 5 unchanged re-drives, 10 board points.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree  # pyright: ignore[reportAttributeAccessIssue]

from magfuse.features import MinMax, features_from_arrays
from magfuse.learn.dataset import Dataset
from magfuse.learn.metrics import errors_m
from magfuse.mapping.binning import bin_samples
from magfuse.mapping.change import ALPHA, DRIFT_DB, check_map
from magfuse.mapping.densify import densify, floor_cells
from magfuse.mapping.evaluate import (
    DENSIFY_CHOICES,
    cellmap_dataset,
    evaluate_densification,
    fix_gaps,
    format_table,
    gap_table,
)
from magfuse.mapping.followup import floor_area, propose_follow_up
from magfuse.mapping.simchange import QUARTERS, redrive, test_fixes
from magfuse.mapping.simdrive import densification_case, drive_path, scenario_drive, simulate_drive
from magfuse.mapping.update import latest, update_map
from magfuse.mapping.walls import plan_boxes
from magfuse.sim import World, load_scenario

CELL_M = 0.3  # change detection's cells
CHANGE_PATTERN = "coverage"  # the change section's map and re-drives (simdrive.coverage)
SURVEY_CELL_M = 0.2  # the drive maps, against the 0.2 m stop-and-go grid
CHANGES = (  # scenario, what a correct check names: (kind, anchor) or ("area", footprint boxes)
    ("lab-anchor-moved", ("moved", 3)),
    ("lab-anchor-off", ("off", 2)),
    ("lab-anchor-weak", ("level", 4)),
    ("lab-cabinet-moved", ("area", ((0.0, 1.5, 0.5, 3.5), (0.0, 3.0, 0.5, 5.0)))),
)
NEW_POSITION = {"lab-anchor-moved": {3: (9.95, 7.95)}}


def mae(d: Dataset, fixes, fset: str, method: str) -> float:
    from magfuse.learn.methods import make
    from magfuse.learn.registry import Context

    xy, rssi, mag = fixes
    X = d.features(fset)
    scaler = MinMax.fit(X)
    model = make(method, Context(d, fset, seed=0)).fit(scaler.transform(X), d.xy)
    return float(errors_m(model.predict(scaler.transform(features_from_arrays(rssi, mag, fset))), xy).mean())


def map_mae(cm, fixes, fset, method) -> float:
    keep = ~np.isnan(cm.mag_ut).any(axis=1)
    return mae(cellmap_dataset(cm, keep), fixes, fset, method)


def board_seconds_per_point(scn, n_points: int) -> float:
    """The simulated board's own sampling time per point (its virtual clock), over the plan's first points."""
    from magfuse.collect import collect
    from magfuse.plan import grid_plan, write_plan
    from magfuse.sim.boardsim import SimBoard

    with tempfile.TemporaryDirectory() as tmp:
        write_plan(Path(tmp) / "plan.csv", grid_plan(scn)[:n_points])
        with SimBoard(scn, seed=0) as board:
            s = collect(
                board.port,
                Path(tmp) / "plan.csv",
                Path(tmp) / "s.sqlite",
                "lab",
                board.robot_url,
                scenario=scn,
                progress=False,
            )
    return sum(s.board_ms) / len(s.board_ms) / 1000


def survey_section(args, lab) -> None:
    t0 = time.perf_counter()
    per_point = board_seconds_per_point(lab, args.board_points) + lab.survey.move_s
    grid = lab.grid_points()
    world = World(lab, 0)
    stop = world.survey(grid, kind=np.array(["grid"] * len(grid)), t_s=np.arange(len(grid)) * per_point)
    stop_time = len(grid) * per_point
    fixes = test_fixes(lab, at_h=stop_time / 3600 + lab.survey.test_delay_h)
    stop_mae = mae(Dataset.from_sim(stop), fixes, args.features, args.method)
    print(f"\n## Survey time and lab-200 MAE ({args.method} on {args.features}, cells {SURVEY_CELL_M} m)")
    print(
        f"stop-and-go: {len(grid)} points x ({per_point - lab.survey.move_s:.2f} s board sampling, measured "
        f"over {args.board_points} points, + {lab.survey.move_s:.2f} s move)"
    )
    head = f"{'survey':<28} {'robot min':>9} {'cells':>6} {'MAE m':>7} {'time/stop':>9} {'MAE/stop':>9}"
    head += f" {'+densified':>10} {'MAE/stop':>9}"
    print(head + "\n" + "-" * len(head))
    print(
        f"{'stop-and-go grid':<28} {stop_time / 60:>9.1f} {len(grid):>6} {stop_mae:>7.3f} {1:>9.2f} {1:>9.2f}"
    )
    configs = [
        ("coverage", 0.5, 0.5),
        ("coverage", 0.5, 1.0),
        ("coverage", 0.25, 0.5),
        ("coverage", 0.25, 1.0),
    ]
    configs += [("lawnmower", 0.25, 1.0)]  # the planner that skips the stretches between obstacles
    floor = floor_cells(lab, SURVEY_CELL_M)
    for pattern, spacing, speed in configs[1:] if args.quick else configs:
        path = drive_path(lab, pattern, spacing, speed)
        drive = simulate_drive(world, path, 0, survey_t0_s=stop_time - path.duration_s)
        cm = bin_samples(drive, SURVEY_CELL_M, "bin", frame="world")
        m = map_mae(cm, fixes, args.features, args.method)
        md = map_mae(densify(cm, floor, "pathloss+idw"), fixes, args.features, args.method)
        label = f"{pattern} {spacing} m, {speed} m/s"
        print(
            f"{label:<28} {drive.duration_s / 60:>9.1f} {len(cm):>6} {m:>7.3f} "
            f"{drive.duration_s / stop_time:>9.2f} {m / stop_mae:>9.2f} {md:>10.3f} {md / stop_mae:>9.2f}"
        )
        if pattern == "lawnmower":  # where its loss comes from: the grid points it never came near
            xy = path.pose_at(np.linspace(0.0, path.duration_s, 40_000))[0]
            near = cKDTree(xy).query(grid)[0] < SURVEY_CELL_M / 2
            sub = Dataset.from_sim(stop)
            sub = replace(sub, xy=sub.xy[near], kind=sub.kind[near], location=sub.location[near])
            sub = replace(sub, rssi=sub.rssi[near], mag=None if sub.mag is None else sub.mag[near])
            ms = mae(sub, fixes, args.features, args.method)
            label = "  stop-and-go on its cover"
            print(f"{label:<28} {'':>9} {int(near.sum()):>6} {ms:>7.3f} {'':>9} {ms / stop_mae:>9.2f}")
    print(f"({time.perf_counter() - t0:.0f} s)")


def densify_section(args) -> None:
    methods = tuple(m for m in DENSIFY_CHOICES if not (args.quick and m == "gpr"))
    seeds = [int(v) for v in args.densify_world_seeds.split(",")]
    for where in ("corner", "middle"):
        ratios = {}
        for ws in seeds:
            t0 = time.perf_counter()
            case = densification_case("lab", ws, 0, hole_frac=0.3, where=where)
            rows = evaluate_densification(case, methods)
            ratios[ws] = {r["method"]: r["ratio"] for r in rows}
            if ws != seeds[0]:
                continue
            lo, hi = case.hole_ij.min(axis=0) * case.cell_m, (case.hole_ij.max(axis=0) + 1) * case.cell_m
            print(f"\n## Densification: {case.name} (wknn on rssi, F2's evaluate_densification)")
            print(
                f"held out: x {lo[0]:.1f}-{hi[0]:.1f} m, y {lo[1]:.1f}-{hi[1]:.1f} m ({len(case.hole_ij)} "
                f"floor cells of {case.cell_m} m), never driven nor fitted on; {len(case.test_xy)} fixes inside it"
            )
            print(format_table(rows))
            print(gap_table(rows, fix_gaps(case)))
            if not args.quick:
                mag = evaluate_densification(case, ("none", "walls+idw", "walls+gpr"), fset="rssi+bxbybz")
                print("wknn on rssi+bxbybz (the field densified by IDW / GPR):")
                print(format_table(mag))
            print(f"({time.perf_counter() - t0:.0f} s)")
        if len(seeds) > 1:  # the same case in other worlds: how much one world's ranking says
            print(f"\nMAE / none, {where}, world seeds {args.densify_world_seeds} (seed 0, wknn on rssi):")
            print(f"{'densify':<12} " + " ".join(f"{f'ws {w}':>6}" for w in seeds) + f" {'mean':>6}")
            for m in [*methods, "(driven)"]:
                v = [ratios[w][m] for w in seeds]
                print(f"{m:<12} " + " ".join(f"{x:>6.2f}" for x in v) + f" {np.mean(v):>6.2f}")


def _correct(rep, expect) -> bool:
    kind, what = expect
    if kind == "area":
        return any(
            a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3] for a in rep.areas() for b in what
        )
    return kind in rep.flagged_anchors().get(what, set())


def change_section(args, lab) -> None:
    t0 = time.perf_counter()
    old = bin_samples(scenario_drive(lab, 0, CHANGE_PATTERN, 0.5, 0.5, 0), CELL_M, "bin", frame="world")
    print(
        f"\n## Change detection: map of {len(old)} cells ({CHANGE_PATTERN}, 0.5 m lanes, 0.5 m/s); re-drive x 0-3 m "
        "(25 %), 24 h later"
    )
    head = (
        f"{'change':<18} {'expected':<14} {'found':<34} {'ok':>3} {'MAE upd':>8} {'fresh':>7} {'upd/fresh':>9}"
        f" {'old map':>8} {'follow-up':>9} {'MAE f-up':>8} {'f-up/fresh':>10}"
    )
    print(head + "\n" + "-" * len(head))
    floor = (0.0, 0.0, lab.width_m, lab.depth_m)
    proposals = []
    for name, expect in CHANGES:
        scn = load_scenario(name)
        first = redrive(scn, 0, 7, QUARTERS[0], 24.0, pattern=CHANGE_PATTERN)
        new = bin_samples(first, CELL_M, "bin", frame="world")
        rep = check_map(old, new)
        fixes = test_fixes(scn, at_h=25.0)
        boxes, now = plan_boxes(lab), plan_boxes(scn)  # the site plan as the map's, and as it is now
        fixed, _ = update_map(old, new, rep, floor_box=floor, obstacles=boxes, obstacles_now=now)
        follow = propose_follow_up(old, new, rep, floor, boxes)
        proposals.append((name, follow))
        drives, at_h = [new], 24.0 + first.duration_s / 3600
        for k, f in enumerate(
            follow
        ):  # each follow-up driven after the drive before it, sample seeds 9, 10, ...
            d = redrive(scn, 0, 9 + k, f.box, at_h, pattern=CHANGE_PATTERN)
            drives.append(bin_samples(d, CELL_M, "bin", frame="world"))
            at_h += d.duration_s / 3600
        both = latest(drives)
        rep2 = check_map(old, both) if follow else rep
        fixed2 = (
            update_map(old, both, rep2, floor_box=floor, obstacles=boxes, obstacles_now=now)[0]
            if follow
            else fixed
        )
        fresh = bin_samples(
            redrive(scn, 0, 8, None, 24.0, pattern=CHANGE_PATTERN), CELL_M, "bin", frame="world"
        )
        m_upd, m_fresh = (
            map_mae(fixed, fixes, args.features, args.method),
            map_mae(fresh, fixes, args.features, args.method),
        )
        m_old = map_mae(old, fixes, args.features, args.method)
        m_f = map_mae(fixed2, fixes, args.features, args.method)
        share = sum(f.area_m2() for f in follow) / floor_area(floor)
        found = ", ".join(
            sorted({f"{f.kind} {f.anchor}" if f.anchor is not None else "area" for f in rep.findings})
        )
        exp = f"{expect[0]} {expect[1]}" if expect[0] != "area" else "area (cabinet)"
        print(
            f"{name:<18} {exp:<14} {found or '-':<34} {'yes' if _correct(rep, expect) else 'NO':>3} "
            f"{m_upd:>8.3f} {m_fresh:>7.3f} {m_upd / m_fresh:>9.2f} {m_old:>8.3f} "
            + (f"{100 * share:>8.0f}% {m_f:>8.3f} {m_f / m_fresh:>10.2f}" if follow else f"{'none':>9}")
        )
        if name in NEW_POSITION:
            given, _ = update_map(
                old, new, rep, floor_box=floor, anchor_at=NEW_POSITION[name], obstacles=boxes
            )
            m_g = map_mae(given, fixes, args.features, args.method)
            print(
                f"{'  (position given)':<18} {'':<14} {'':<34} {'':>3} {m_g:>8.3f} {m_fresh:>7.3f} {m_g / m_fresh:>9.2f}"
            )
    print("\nthe follow-up drives map check proposed (each then driven, coverage, sample seeds 9, ...):")
    for name, follow in proposals:
        print(f"  {name}: " + ("; ".join(f"{f.arg()} ({f.why})" for f in follow) or "none"))
    n_null = 5 if args.quick else 10
    flagged = others = proposed = 0
    null_levels, weak_levels = [], []
    print(f"\nunchanged re-drives (lab, sample seeds 11-{10 + n_null}):")
    for k in range(n_null):
        box = QUARTERS[k % 4]
        new = bin_samples(
            redrive(lab, 0, 11 + k, box, 6.0 + 5 * k, pattern=CHANGE_PATTERN), CELL_M, "bin", frame="world"
        )
        rep = check_map(old, new)
        flagged += bool(rep.findings)
        proposed += bool(propose_follow_up(old, new, rep, floor, plan_boxes(lab)))
        null_levels.append([(i["rel"], i["crit"]) for i in rep.anchors.values() if "rel" in i])
        others += any(f.kind != "level" for f in rep.findings)
        levels = " ".join(f"{a}:{i.get('level', float('nan')):+.1f}" for a, i in rep.anchors.items())
        print(
            f"  seed {11 + k} x {box[0]:g}-{box[2]:g} m at {6 + 5 * k} h: {len(rep.findings)} flags "
            f"{[f.describe() for f in rep.findings] or ''} (levels dB {levels}; worst area Q/crit "
            f"{max(t[4] for t in rep.tiles):.2f}, worst pattern {max(i.get('q_ratio', 0) for i in rep.anchors.values()):.2f})"
        )
    print(f"re-drives with any flag: {flagged} of {n_null}; with a follow-up drive proposed: {proposed}")
    weak = load_scenario("lab-anchor-weak")
    found = 0
    for k in range(n_null):  # the -6 dB anchor at the same times and places: the drift's share
        rep = check_map(
            old,
            bin_samples(
                redrive(weak, 0, 11 + k, QUARTERS[k % 4], 6.0 + 5 * k, pattern=CHANGE_PATTERN),
                CELL_M,
                "bin",
                frame="world",
            ),
        )
        found += "level" in rep.flagged_anchors().get(4, set())
        weak_levels.append((rep.anchors[4].get("rel", np.nan), rep.anchors[4].get("crit", np.nan)))
    print(
        f"lab-anchor-weak re-driven at the same {n_null} times and places: anchor 4's level flagged {found} times"
    )
    lv = np.array([v for row in null_levels for v in row])
    wk = np.array(weak_levels)
    print(
        f"\nthe level test (an anchor's level less the others' median, two-sided at alpha {ALPHA:g} with "
        f"{DRIFT_DB:g} dB rms of an anchor's own drift; {others} unchanged re-drives flagged by another test):"
    )
    print(
        f"unchanged anchors: level less the others' rms {np.sqrt((lv[:, 0] ** 2).mean()):.2f} dB over {len(lv)}, "
        f"largest |.| {np.abs(lv[:, 0]).max():.2f} dB, thresholds {lv[:, 1].min():.2f}-{lv[:, 1].max():.2f} dB"
    )
    print(
        f"the -6 dB anchor: level less the others' {np.nanmin(wk[:, 0]):+.2f} to {np.nanmax(wk[:, 0]):+.2f} dB "
        f"(mean {np.nanmean(wk[:, 0]):+.2f}), found {found} of {n_null}"
    )
    print(f"({time.perf_counter() - t0:.0f} s)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--method", help="position model (default mlp-auto; wknn with --quick)")
    ap.add_argument("--features", default="rssi+bxbybz")
    ap.add_argument("--board-points", type=int, help="stop-and-go points timed on the simulated board (30)")
    ap.add_argument("--only", default="survey,densify,change")
    ap.add_argument(
        "--densify-world-seeds",
        default="0",
        help="world seeds of the densification cases, comma-separated (0); the first one's tables in full",
    )
    args = ap.parse_args()
    args.method = args.method or ("wknn" if args.quick else "mlp-auto")
    args.board_points = args.board_points or (10 if args.quick else 30)
    lab = load_scenario("lab")
    print(f"bench_survey{' --quick' if args.quick else ''}: simulated lab, world seed 0")
    only = set(args.only.split(","))
    if "survey" in only:
        survey_section(args, lab)
    if "densify" in only:
        densify_section(args)
    if "change" in only:
        change_section(args, lab)


if __name__ == "__main__":
    main()
