"""`magfuse demo`: the end-to-end demo on a simulated board, composed of the functions the verbs call.

    magfuse demo --scenario lab --out out/demo

    plan (magfuse plan)  -> collect through the real firmware on a simulated mobile node (magfuse collect)
      -> the store and its figures -> train mlp-auto on the grid points (magfuse train: train.train)
      -> the int8 artifact (magfuse export: export.from_bundle, int8_artifact, board_fit)
      -> upload it to the node (magfuse upload-model: positioning.upload_model) -> drive the robot through
      the test points and score the node's own fixes (positioning.position_mode) -> drive one trajectory
      (magfuse.sim.trajectory), the robot sending its odometry (positioning.send_odometry), and score the
      node's filtered track against its single-shot fixes (track.png)

It leaves in OUT the plan, the store (survey.sqlite), the figures, the bundle (model.json), the artifact
(model.mfq) and the driven trajectory's plot (track.png). This module composes the app with the simulated
world (magfuse.sim), so it lives outside both.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

FSET = "rssi+bxbybz"
METHOD = "mlp-auto"
SWEEP_HIDDEN, SWEEP_RESTARTS = (10, 20, 30), 2  # mlp-auto's mlp-lm-ens candidate: a short sweep
REPEATS = 5  # the node's fixes scored at each test stop
DRIVE_S, DRIVE_SPEED = 30.0, 0.5  # the trajectory driven after the test points, and its cruise speed
ODOMETRY = (0.02, 2.0)  # the simulated robot's odometry: scale error, heading drift in degrees per minute


def register(sub) -> None:
    d = sub.add_parser(
        "demo",
        help="the end-to-end demo: survey a simulated scenario through the firmware, train, deploy, position",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Example:\n  magfuse demo --scenario lab --out out/demo",
    )
    d.add_argument("--scenario", default="lab", help="room, lab, or a scenario .toml file (default lab)")
    d.add_argument("--out", required=True, type=Path, help="folder for the plan, the store and the figures")
    d.add_argument("--seed", type=int, default=0, help="world seed (default 0)")
    d.add_argument("--limit", type=int, help="survey only the first N plan points")
    d.set_defaults(func=_demo)


def _demo(args) -> int:
    """Survey the scenario's plan through the simulated node into a store, draw it, then _on_device."""
    from magfuse.collect import collect
    from magfuse.plan import grid_plan, write_plan
    from magfuse.sim import load_scenario
    from magfuse.sim.boardsim import SimBoard
    from magfuse.sim.render import render_survey
    from magfuse.store import Store

    scn = load_scenario(args.scenario)
    args.out.mkdir(parents=True, exist_ok=True)
    points = grid_plan(scn, with_test=True)[: args.limit]
    plan_path = args.out / "plan.csv"
    write_plan(plan_path, points)
    db = args.out / "survey.sqlite"
    print(
        f"{scn.name}: surveying {len(points)} points through the simulated mobile node (world seed {args.seed})"
    )
    with SimBoard(scn, seed=args.seed) as board:
        print(f"  board on {board.port}, robot at {board.robot_url}; firmware on {board.interpreter_text}")
        summary = collect(board.port, plan_path, db, scn.name, board.robot_url, scenario=scn)
        print("  " + summary.line())
        with Store.open(db, create=False) as store:
            t = store.load_survey(scn.name)
        grid = t.kind == "grid"
        written = render_survey(
            args.out / "figures",
            scn,
            t.xy[grid],
            t.rssi_mean[grid],
            t.mag_ut[grid],
            t.anchor_ids,
            scn.survey.grid_step_m,
            "collected through the firmware",
        )
        print(
            f"  store {db}: {len(t)} points ({int(grid.sum())} grid, {int((~grid).sum())} test), "
            f"anchors {list(t.anchor_ids)}; {len(written)} figures in {args.out / 'figures'}"
        )
        if (~grid).any():
            _on_device(args, board, t)
    return 0


def _on_device(args, board, t) -> None:
    """Train on the collected grid, export int8, upload to the node, drive through the test points.

    At each test stop the node sends, before each POSITION, the FINGERPRINT of exactly the samples that fix
    averaged (POSITION_MODE's fingerprints flag), so the host's float model is scored on the very samples the
    node used: the two errors differ only by the board's int8 arithmetic."""
    import time

    from magfuse.atomic import atomic_write
    from magfuse.export import board_fit, from_bundle, int8_artifact, int8_predict
    from magfuse.features import features_from_arrays
    from magfuse.fw import boardprofile, wirepos
    from magfuse.fw import features as fw_features
    from magfuse.learn.bundle import save_bundle
    from magfuse.learn.dataset import Dataset
    from magfuse.learn.registry import Sweep
    from magfuse.learn.splits import make_splits
    from magfuse.link import BoardLink
    from magfuse.positioning import position_mode, upload_model
    from magfuse.robot import RobotClient
    from magfuse.train import train

    d = Dataset.from_table(t)
    x = d.features(FSET)
    plan = make_splits("grid-test", d.kind, d.xy, d.location, d.split, args.seed)
    grid, test = plan.splits[0].train, plan.splits[0].test
    t0 = time.monotonic()
    trained = train(d, FSET, METHOD, plan, args.seed, Sweep(SWEEP_HIDDEN, SWEEP_RESTARTS))
    info = trained.info
    save_bundle(args.out / "model.json", trained.bundle)
    fm = from_bundle(trained.bundle, trained.model, trained.scaler)
    art = int8_artifact(fm)
    resident, budget = board_fit(art, board.profile)
    with atomic_write(args.out / "model.mfq", "wb") as f:
        f.write(art)
    host_err = np.hypot(*(fm.predict(x[test]) - d.xy[test]).T)
    held = ", ".join(f"{k} {100 * v:.1f} cm" for k, v in info["candidates_mae_m"].items())
    print(
        f"  trained {METHOD} on the {len(grid)} grid points ({FSET}): chose {info['chosen']} ({held}; "
        f"{info['choice']}); sweep {info['sweep']}; {time.monotonic() - t0:.0f} s; "
        f"int8 artifact {len(art)} bytes, {resident / 1024:.1f} KB resident on the board "
        f"(the {boardprofile.get(board.profile)['name']} model budget: {budget / 1024:.1f} KB)"
    )
    robot = RobotClient(board.robot_url)
    node, host_f, host_q = [], [], []
    with BoardLink(board.port) as link:
        link.hello()
        sent = upload_model(link, art, board=board.profile)
        position_mode(link, 2.0, fingerprints=True)
        stream = fix_stream(link)
        for i in test:
            robot.move(float(d.xy[i, 0]), float(d.xy[i, 1]))
            first, _ = next(stream)
            # Five positions one second of board time apart, the first two seconds on: by then no beacon in
            # the windows (anchor_timeout_ms 1500) was heard before the robot arrived here.
            t_next = wirepos.ticks_add(first["t_ms"], 1000)
            for _ in range(REPEATS):
                p, fp = next(q for q in stream if wirepos.ticks_diff(q[0]["t_ms"], t_next) >= 1000)
                t_next = p["t_ms"]
                node.append(np.hypot(p["x_m"] - d.xy[i, 0], p["y_m"] - d.xy[i, 1]))
                rssi_dbm, mag_ut = fw_features.from_fingerprint(fp)
                rssi = np.array([[np.nan if v is None else v for v in rssi_dbm]])
                xi = features_from_arrays(rssi, np.array([mag_ut]), FSET)
                host_f.append(np.hypot(*(fm.predict(xi)[0] - d.xy[i])))
                host_q.append(np.hypot(*(int8_predict(art, xi)[0] - d.xy[i])))
        dev, here = np.array(node), np.array(host_f)
        print(
            f"  deployed in {sent['chunks']} chunks of {sent['chunk_bytes']} bytes ({sent['resent']} sent again); "
            f"on the {len(test)} test points (the robot driven there, {REPEATS} fixes each): on-device int8 MAE "
            f"{100 * dev.mean():.1f} cm, host float model MAE {100 * here.mean():.1f} cm on the samples of the same "
            f"fixes (ratio {dev.mean() / here.mean():.3f}; the host's int8 reference on them "
            f"{100 * np.mean(host_q):.1f} cm); {100 * host_err.mean():.1f} cm on the surveyed test fingerprints",
            flush=True,
        )
        drive_track(
            args, board, link, robot, art, stream, (float(d.xy[test[-1], 0]), float(d.xy[test[-1], 1]))
        )
        position_mode(link, 0)


def fix_stream(link):
    """(POSITION, the FINGERPRINT of its samples or None), as the node sends them (POSITION_MODE's
    fingerprints flag); SystemExit when the node sends no position for 10 s."""
    from magfuse.fw import wire, wireposhost

    windows: dict[int, dict] = {}
    while True:
        got = False
        for mtype, _seq, msg in link.messages(10.0):
            if mtype == wire.FINGERPRINT:
                windows[msg["point_seq"]] = msg
            elif mtype == wire.POSITION:
                p = wireposhost.unpack_position(msg)
                got = True
                yield p, windows.pop(p["seq"] & 0xFFFFFFFF, None)
                break
        if not got:
            raise SystemExit("the node stopped sending positions")


def drive_track(args, board, link, robot, art: bytes, stream, start) -> None:
    """Drive one trajectory from `start` with the node filtering its fixes and the robot sending its
    odometry after each fix; print the node's filtered errors beside its single-shot ones (the int8 fix of
    each window's samples, which the node computes before filtering) and plot the track."""
    from magfuse.fw import wire
    from magfuse.learn.metrics import metrics
    from magfuse.link import BoardRefused
    from magfuse.sim import trajectory

    scn = board.server.scn
    # At the survey's heading (the node's field is in the robot's frame, its model learnt at that heading).
    walk = trajectory.random_walk(scn, args.seed + 100, DRIVE_S, DRIVE_SPEED, start=start)
    path = walk.holding(scn.robot.heading_deg)
    try:
        run = drive_node(board, link, robot, art, stream, path, odometry=ODOMETRY, seed=args.seed)
    except BoardRefused as exc:
        if exc.code != wire.MODEL_MISMATCH:
            raise
        # A cells model whose cells have no grid has no filter (the node makes a model's filter as the model
        # loads, so its heap is never what refuses it: docs/hardware.md, "The model's heap").
        print(f"  no drive: the node has no tracking filter for this model ({exc})")
        return
    on = run["t_s"] >= 0
    e_fix = metrics(np.hypot(*(run["fix"][on] - run["truth"][on]).T))
    e_filt = metrics(np.hypot(*(run["filtered"][on] - run["truth"][on]).T))
    print(
        f"  drove {path.length_m():.1f} m in {path.duration_s:.0f} s (a random walk at {DRIVE_SPEED} m/s at the "
        f"survey's heading, odometry {100 * ODOMETRY[0]:.0f} % scale error, {ODOMETRY[1]:g} deg/min drift): "
        f"{e_fix['n']} fixes on the node, single-shot mean {100 * e_fix['mae']:.1f} cm, median "
        f"{100 * e_fix['median']:.1f}, p90 {100 * e_fix['p90']:.1f}; filtered mean {100 * e_filt['mae']:.1f} "
        f"cm, median {100 * e_filt['median']:.1f}, p90 {100 * e_filt['p90']:.1f}; plot {args.out / 'track.png'}"
    )
    _plot_track(args.out / "track.png", scn, path.xy, run["fix"][on], run["filtered"][on], run["cov"][on])


def drive_node(board, link, robot, art: bytes, stream, path, odometry=None, seed: int = 0) -> dict:
    """The node positioning at 2 Hz with its filter while the simulated robot drives path (magfuse.sim
    trajectory), sending its odometry ((scale error, drift deg/min)) after each fix, or none. stream yields
    (POSITION, its window's FINGERPRINT). Returns, per fix from the mode's start until the path ends:
    t_s (on the path's clock; negative before the drive began), truth, fix (the int8 model on the window:
    the node's single-shot fix), filtered, cov, flags, seq, ticks, odo (the odometry the node summed for
    it, as sent), x (the window's features), missing (anchors not heard)."""
    from magfuse.export import int8_predict
    from magfuse.features import features_from_arrays
    from magfuse.fw import features as fw_features
    from magfuse.fw import mlpq, wirepos
    from magfuse.positioning import position_mode, send_odometry

    fset = mlpq.Model(art).feature_set
    position_mode(link, 2.0, fingerprints=True, filter=True)
    keys = np.column_stack([path.t_s, path.xy, np.degrees(path.heading)])
    scale, drift = odometry if odometry is not None else (0.0, 0.0)
    t0 = board.ticks_at(robot.drive(keys, scale, drift, seed=seed))  # the node's tick at the start
    out: dict[str, list] = {k: [] for k in ("t_s", "truth", "fix", "filtered", "cov", "flags", "seq")}
    out.update(ticks=[], odo=[], x=[], missing=[])
    sent = np.zeros(2)
    while True:
        p, fp = next(stream)
        t = wirepos.ticks_diff(p["t_ms"], t0) / 1000.0
        if t > path.duration_s:
            break
        odo, sent = sent, np.zeros(2)
        if odometry is not None:
            dx, dy, dth, _ = robot.odometry()
            send_odometry(link, dx, dy, dth, 0)
            sent = np.round(np.array([dx, dy]) * 1000) / 1000  # what the wire carries: whole millimetres
        if fp is None:
            continue
        rssi_dbm, mag_ut = fw_features.from_fingerprint(fp)
        rssi = np.array([[np.nan if v is None else v for v in rssi_dbm]])
        xi = features_from_arrays(rssi, np.array([mag_ut]), fset)
        row = (
            t,
            path.pose_at([t])[0][0],
            int8_predict(art, xi)[0],
            (p["x_m"], p["y_m"]),
            p["cov"],
            p["flags"],
        )
        for k, v in zip(("t_s", "truth", "fix", "filtered", "cov", "flags"), row, strict=True):
            out[k].append(v)
        out["seq"].append(p["seq"])
        out["ticks"].append(p["t_ms"])
        out["odo"].append(odo)
        out["x"].append(xi[0])
        out["missing"].append(p["missing"])
    return {k: np.array(v) for k, v in out.items()}


def _plot_track(out, scn, truth, fixes, filt, cov) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from magfuse.plots import draw_plan, draw_track

    fig, ax = plt.subplots(figsize=(8, 5.5))
    draw_plan(ax, scn, label=False)
    draw_track(ax, fixes, filt, cov, truth)
    ax.set_title(f"{scn.name}: the node's fixes and its filtered track (2-sigma ellipses)", fontsize=9)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
