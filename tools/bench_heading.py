#!/usr/bin/env python3
"""Bench: magnetic features of a robot that turns, in the world frame (heading given) or the sensor frame.

Protocol, per world seed (docs/calibration.md, "Bench"):
  1. A simulated lab with the real firmware under the MicroPython unix port (magfuse.sim.boardsim.SimBoard).
  2. `magfuse calibrate` drives the simulated rotation dance (300 random attitudes) at the grid point whose
     field is closest to the site's Earth field, fits, and writes M = A^-1 and b to the board (det A = 1:
     no --field-ut, as a user without a field model would run it).
  3. The robot surveys the 1408 grid points, then (half an hour later) the 20 test points, each at a
     random heading, uniform in [0, 360) deg (numpy seed [heading_seed, world seed]). Before each SAMPLE
     it gives the node its heading (SET_HEADING, age 0 ms, optionally with odometry error), so the board
     reports the calibrated field in the plan's frame; the FINGERPRINT's raw counts give the same point in
     the sensor frame, calibrated (the board's own integer rule, magfuse.fw.sampling) or raw.
  4. Plain WKNN: k = 4, weights 1/d, features min-max scaled to [-1, 1] on the training points, an anchor
     not heard -> -100 dBm. Protocol grid-test: train on the grid, test on the 20 off-grid points (the
     paper's lab protocol); also every-second: train on every second grid point, test on the other 704
     (a steadier figure). MAE = mean Euclidean error, m (the paper's eq. 4-5).
  5. If magfuse.learn.lm exists, its Levenberg-Marquardt MLP (10 hidden neurons, one fit per seed, its
     own 70/30 validation split) is trained on the same scaled features, protocol grid-test.
Rows are input combinations; ratio = MAE / MAE of RSSI only (below 1: the magnetometer helps).

Usage: python tools/bench_heading.py [--seeds 0,1,2] [--heading-seed 1] [--heading-noise-deg 0]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from magfuse.calibrate import calibrate
from magfuse.fw import sampling
from magfuse.link import BoardLink
from magfuse.robot import RobotClient
from magfuse.sim import load_scenario
from magfuse.sim.boardsim import SimBoard

FLOOR_DBM = -100.0
TEST_DELAY_S = 1800.0  # as magfuse collect: the test points come half an hour after the grid


def clean_spot(world) -> tuple[float, float]:
    g = world.grid_points(1.0)
    f = np.linalg.norm(world.field_world(g), axis=1)
    i = int(np.argmin(np.abs(f - world.scenario.site.total_field_ut)))
    return float(g[i, 0]), float(g[i, 1])


def survey(seed: int, heading_seed: int, heading_noise_deg: float, scenario: str = "lab") -> dict:
    """Calibrate, then survey grid + test points at random headings; the arrays the features come from."""
    scn = load_scenario(scenario)
    rng = np.random.default_rng([heading_seed, seed])
    with SimBoard(scn, seed=seed) as board:
        world = board.server.world
        grid, test = world.grid_points(), world.test_points()
        xy = np.concatenate([grid, test])
        kind = np.array(["grid"] * len(grid) + ["test"] * len(test))
        heading = rng.uniform(0.0, 360.0, len(xy))
        told = (
            (heading + rng.normal(0.0, heading_noise_deg, len(xy))) % 360.0 if heading_noise_deg else heading
        )
        robot = RobotClient(board.robot_url)
        robot.move(*clean_spot(world), 0.0)
        t0 = time.monotonic()
        result, _ = calibrate(board.port, robot=board.robot_url, seed=seed, out=lambda *_: None)
        t_cal = time.monotonic() - t0
        cal = sampling.calibration(
            [float(v) for v in result.fit.A_inv.ravel()], [float(v) for v in result.fit.b]
        )
        rssi = np.full((len(xy), len(scn.anchors)), np.nan)
        world_nt = np.zeros((len(xy), 3))
        sensor_nt = np.zeros((len(xy), 3))
        raw_nt = np.zeros((len(xy), 3))
        ids = list(scn.anchor_ids)
        t0 = time.monotonic()
        with BoardLink(board.port) as link:
            link.hello()
            for i in range(len(xy)):
                if i == len(grid):
                    robot.wait(TEST_DELAY_S)
                robot.move(float(xy[i, 0]), float(xy[i, 1]), float(heading[i]))
                link.set_heading(float(told[i]), age_ms=0)
                fp = link.sample(i)
                for a in fp["anchors"]:
                    if a["mean_ddbm"] is not None:
                        rssi[i, ids.index(a["id"])] = a["mean_ddbm"] / 10
                m = fp["mag"]
                if not (m["calibrated"] and m["world_frame"]) or m["mean_nt"] is None:
                    raise SystemExit(f"point {i}: the node did not report a world-frame field: {m}")
                world_nt[i] = m["mean_nt"]
                sensor_nt[i] = sampling.mag_stats(m["raw"], m["gain"], cal)[1]
                raw_nt[i] = sampling.mag_stats(m["raw"], m["gain"])[1]
        t_survey = time.monotonic() - t0
        robot.close()
    return {
        "xy": xy,
        "kind": kind,
        "rssi": rssi,
        "world": world_nt / 1000,
        "sensor": sensor_nt / 1000,
        "raw": raw_nt / 1000,
        "t_cal": t_cal,
        "t_survey": t_survey,
        "cal_quality": result.quality,
    }


def features(d: dict, combo: str) -> np.ndarray:
    r = np.where(np.isnan(d["rssi"]), FLOOR_DBM, d["rssi"])
    if combo == "rssi":
        return r
    part, frame = combo.split("@")
    b = d[frame]
    if part == "bxbybz":
        mag = b
    elif part == "bxy_bz":
        mag = np.column_stack([np.hypot(b[:, 0], b[:, 1]), b[:, 2]])
    else:
        raise ValueError(combo)
    return np.column_stack([r, mag])


def minmax(x_train):
    """Min-max scaling to [-1, 1] fitted on the training rows (a constant input maps to 0)."""
    lo, hi = x_train.min(axis=0), x_train.max(axis=0)
    span = np.where(hi > lo, hi - lo, 1.0)
    return lambda x: np.where(hi > lo, 2 * (x - lo) / span - 1, 0.0)


def wknn(x_train, y_train, x_test, k: int = 4) -> np.ndarray:
    """Weighted k nearest neighbours: weights 1/d in the scaled feature space."""
    scale = minmax(x_train)
    a, b = scale(x_train), scale(x_test)
    d = np.sqrt(((b[:, None, :] - a[None, :, :]) ** 2).sum(axis=2))
    idx = np.argsort(d, axis=1)[:, :k]
    dk = np.take_along_axis(d, idx, axis=1)
    w = 1.0 / np.maximum(dk, 1e-9)
    return (w[:, :, None] * y_train[idx]).sum(axis=1) / w.sum(axis=1, keepdims=True)


def splits(d: dict) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    grid = np.flatnonzero(d["kind"] == "grid")
    test = np.flatnonzero(d["kind"] == "test")
    return {"grid-test": (grid, test), "every-second": (grid[0::2], grid[1::2])}


MLP_HIDDEN = 10


def mlp_model():
    """fit_predict(x_train, y_train, x_test, seed) with magfuse.learn.lm's LM-trained MLP, or None."""
    try:
        from magfuse.learn.lm import LMMLP  # written by another part of the project
    except ImportError:
        return None

    def fit_predict(x_train, y_train, x_test, seed):
        scale = minmax(x_train)
        model = LMMLP(hidden=MLP_HIDDEN, seed=seed).fit(scale(x_train), y_train)
        return np.asarray(model.predict(scale(x_test)))

    return fit_predict


COMBOS = [
    ("rssi", "RSSI only"),
    ("bxbybz@world", "RSSI + Bx, By, Bz  world frame (heading given)"),
    ("bxbybz@sensor", "RSSI + Bx, By, Bz  sensor frame, calibrated"),
    ("bxbybz@raw", "RSSI + Bx, By, Bz  sensor frame, raw"),
    ("bxy_bz@sensor", "RSSI + Bxy, Bz  calibrated"),
    ("bxy_bz@raw", "RSSI + Bxy, Bz  raw"),
]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default="0,1,2", help="world seeds, comma-separated (default 0,1,2)")
    ap.add_argument("--heading-seed", type=int, default=1, help="seed of the random headings (default 1)")
    ap.add_argument(
        "--heading-noise-deg", type=float, default=0.0, help="odometry error of the heading given"
    )
    ap.add_argument("--k", type=int, default=4)
    ap.add_argument("--save", help="write each seed's survey arrays to SAVE-seedN.npz")
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    make_mlp = mlp_model()
    models = ["wknn"] + (["mlp"] if make_mlp else [])
    mae: dict = {}
    for seed in seeds:
        d = survey(seed, args.heading_seed, args.heading_noise_deg)
        if args.save:
            np.savez(
                f"{args.save}-seed{seed}.npz", **{k: v for k, v in d.items() if isinstance(v, np.ndarray)}
            )
        q = d["cal_quality"]
        print(
            f"seed {seed}: calibration |B| spread {q['spread_before']:.1%} -> {q['spread_after']:.2%}, "
            f"{q['directions_covered']}/26 directions ({d['t_cal']:.1f} s); survey of {len(d['xy'])} points "
            f"through the firmware in {d['t_survey']:.0f} s"
        )
        for proto, (tr, te) in splits(d).items():
            for combo, _ in COMBOS:
                x = features(d, combo)
                p = wknn(x[tr], d["xy"][tr], x[te], args.k)
                mae.setdefault(("wknn", proto, combo), []).append(np.hypot(*(p - d["xy"][te]).T).mean())
                if make_mlp and proto == "grid-test":
                    p = make_mlp(x[tr], d["xy"][tr], x[te], seed)
                    mae.setdefault(("mlp", proto, combo), []).append(np.hypot(*(p - d["xy"][te]).T).mean())
    print()
    print(
        f"Simulated lab, world seeds {seeds}, random headings (seed {args.heading_seed}), heading given with "
        f"{args.heading_noise_deg:g} deg error; WKNN k={args.k}, 1/d, min-max [-1, 1] on training points, "
        "missing RSSI -100 dBm."
    )
    print("MAE in m, mean over seeds (per-seed values in brackets); ratio = MAE / MAE(RSSI only).")
    for model in models:
        for proto in ("grid-test", "every-second"):
            if (model, proto, "rssi") not in mae:
                continue
            n_test = "20 test points" if proto == "grid-test" else "704 held-out grid points"
            print()
            name = "WKNN" if model == "wknn" else f"MLP (LM, {MLP_HIDDEN} hidden, one fit per seed)"
            print(f"{name}, protocol {proto} ({n_test})")
            print(f"{'input':<48} {'MAE':>7} {'ratio':>6}   per seed")
            base = np.mean(mae[(model, proto, "rssi")])
            for combo, label in COMBOS:
                v = mae.get((model, proto, combo))
                if v is None:
                    continue
                per = ", ".join(f"{x:.2f}" for x in v)
                print(f"{label:<48} {np.mean(v):7.3f} {np.mean(v) / base:6.2f}   [{per}]")
    if not make_mlp:
        print()
        print("(magfuse.learn.lm is not there: MLP rows skipped)")


if __name__ == "__main__":
    main()
