"""`magfuse sim-tracks`: simulated robot walks as a tracks CSV (the generic CSV with t, track and
heading_deg, docs/datasets.md), for `magfuse train --tracks` (kind grid: training tracks, also the compass's)
and `magfuse evaluate --tracks` (kind test).

    magfuse sim-tracks --scenario lab --walks 6 --out walks.csv                       # training walks
    magfuse sim-tracks --scenario lab --walks 10 --kind test --walk-seed 100 --out test.csv

Walk k is magfuse.sim.trajectory.random_walk(scenario, walk_seed + k, duration, speed) (drivable goals
routed round the obstacles), its fixes at the node's rate as the node takes them while moving
(trajectory.render_fixes, fix seed walk_seed + k, starting (1 + k) h into the survey's clock, as
tools/bench_tracking.py drives its walks). Each row: the true position, the mean RSSI per anchor (empty:
not heard), the calibrated field in the plan frame (bx, by, bz: the node's calibrated sensor-frame field
turned by the robot's reported heading, as a world-frame node stores it) and that reported heading
(heading_deg: the true one with the scenario's heading_sigma_deg of error, seeded [walk seed, 90]), the
kind, t (s from the walk's start) and track (the walk's name). With hold_deg (rows(), write()) each walk is
driven at that constant heading instead (Trajectory.holding: a holonomic robot keeping the survey's
heading, as `magfuse demo` drives). With --odometry SCALE,DRIFT each row also carries the robot's
odometry since the walk's previous row (odo_dx, odo_dy, m in the plan frame: magfuse.sim.trajectory.Odometry
dead-reckoned from the walk's start, seeded [walk seed, 70]), for a filter fitted for a robot that sends it.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from magfuse import checks
from magfuse.atomic import atomic_write
from magfuse.errors import UserError

RATE_HZ = 2.0  # fixes per second (the node's default positioning rate in the benches)


def rows(
    world,
    walks: int,
    walk_seed: int,
    duration_s: float,
    speed: float,
    kind: str,
    hold_deg: float | None = None,
    odometry: tuple[float, float] | None = None,
) -> list[list]:
    """The CSV rows (after the header) of `walks` simulated walks (module docstring); with odometry (scale
    error, heading drift in degrees per minute) each row ends with the robot's odometry since the walk's
    previous row (odo_dx, odo_dy)."""
    from magfuse.sim import magnetic as mag
    from magfuse.sim import trajectory as tj

    scn = world.scenario
    out = []
    for k in range(walks):
        seed = walk_seed + k
        path = tj.random_walk(scn, seed, duration_s, speed)
        if hold_deg is not None:
            path = path.holding(hold_deg)
        f = tj.render_fixes(world, path, RATE_HZ, seed=seed, survey_t0_s=3600.0 * (1 + k))
        odo = [[] for _ in f.t_s]
        if odometry is not None:  # as the robot reports it (tools/bench_tracking.py's drives)
            step = tj.Odometry(*odometry).steps(path, f.t_s, f.xy[0], float(f.heading[0]), seed=seed)
            odo = [[f"{a:.4f}", f"{b:.4f}"] for a, b in step]
        rng = np.random.default_rng([seed, 90])
        told = f.heading + np.radians(scn.robot.heading_sigma_deg) * rng.normal(size=len(f.t_s))
        field = mag.to_world(f.mag_calibrated_ut, told)
        deg = np.degrees(np.angle(np.exp(1j * told)))
        for i in range(len(f.t_s)):
            rssi = ["" if np.isnan(v) else f"{v:.2f}" for v in f.rssi[i]]
            b = ["" if np.isnan(v) else f"{v:.4f}" for v in field[i]]
            out.append(
                [f"{f.xy[i, 0]:.4f}", f"{f.xy[i, 1]:.4f}", *rssi, *b, f"{deg[i]:.3f}", kind]
                + [f"{f.t_s[i]:.3f}", path.name, *odo[i]]
            )
    return out


def register(sub) -> None:
    from magfuse.sim.scenario import BUILTIN

    p = sub.add_parser(
        "sim-tracks",
        help="simulated robot walks as a tracks CSV (for train --tracks [--compass] and evaluate --tracks)",
        description="Simulated robot walks as a tracks CSV: the generic CSV with t, track and heading_deg "
        "(docs/datasets.md, Tracks).",
    )
    p.add_argument("--scenario", required=True, help=f"a built-in scenario ({', '.join(BUILTIN)}) or a .toml")
    p.add_argument("--walks", type=int, default=6, help="how many walks (default 6)")
    p.add_argument("--duration", type=float, default=60.0, help="each walk's length, seconds (default 60)")
    p.add_argument("--speed", type=float, default=0.5, help="the robot's cruise speed, m/s (default 0.5)")
    p.add_argument("--kind", choices=("grid", "test"), default="grid", help="the rows' kind (default grid)")
    p.add_argument("--walk-seed", type=int, default=1000, help="walk k's seed is this + k (default 1000)")
    p.add_argument("--seed", type=int, default=0, help="world seed (default 0, the survey's)")
    p.add_argument(
        "--odometry",
        metavar="SCALE,DRIFT",
        help="write the robot's odometry (odo_dx, odo_dy) with this scale error and heading drift in degrees "
        "per minute, e.g. 0.02,2 (default: none)",
    )
    p.add_argument("--out", required=True, type=Path, help="the tracks CSV to write")
    p.set_defaults(func=_sim_tracks)


def _sim_tracks(args) -> int:
    from magfuse.sim import World, load_scenario

    checks.whole("--walks", args.walks, 1, 1000)
    checks.seed(args.walk_seed)
    if not 5.0 <= args.duration <= 3600.0:
        raise UserError(f"--duration takes 5 to 3600 seconds, not {args.duration!r}")
    if not 0.05 <= args.speed <= 2.0:
        raise UserError(f"--speed takes 0.05 to 2 m/s, not {args.speed!r}")
    odometry = None
    if args.odometry is not None:
        try:
            scale, drift = (float(v) for v in args.odometry.split(","))
        except ValueError:
            raise UserError(f"--odometry takes SCALE,DRIFT (e.g. 0.02,2), not {args.odometry!r}") from None
        if not (0.0 <= scale <= 0.2 and 0.0 <= drift <= 60.0):
            raise UserError(
                f"--odometry takes a scale error of 0 to 0.2 and a drift of 0 to 60 deg/min, not {args.odometry!r}"
            )
        odometry = (scale, drift)
    checks.output_file(args.out)
    world = World(load_scenario(args.scenario), args.seed)
    n = write(
        args.out, world, args.walks, args.walk_seed, args.duration, args.speed, args.kind, odometry=odometry
    )
    print(
        f"{world.scenario.name}: {args.walks} walks of {args.duration:g} s at {args.speed:g} m/s (seeds "
        f"{args.walk_seed}..{args.walk_seed + args.walks - 1}), {n} fixes of kind {args.kind}; wrote {args.out}"
    )
    return 0


def write(out: Path, world, *walk, hold_deg: float | None = None, odometry=None) -> int:
    """The tracks CSV of rows(world, *walk, hold_deg, odometry) (walk: walks, walk_seed, duration_s, speed,
    kind) written to out whole (atomic_write); returns how many fixes it holds."""
    body = rows(world, *walk, hold_deg=hold_deg, odometry=odometry)
    ids = world.scenario.anchor_ids
    with atomic_write(out, newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(
            ["x", "y", *(f"rssi_{a}" for a in ids), "bx", "by", "bz", "heading_deg", "kind", "t", "track"]
            + (["odo_dx", "odo_dy"] if odometry is not None else [])
        )
        w.writerows(body)
    return len(body)
