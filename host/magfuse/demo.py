"""`magfuse demo`: the end-to-end demo on a simulated board, composed of the functions the verbs call.

    magfuse demo --scenario lab --out out/demo

    calibrate the node's magnetometer (magfuse calibrate: the simulator turns the sensor through its dance)
      -> plan (magfuse plan, at the scenario's survey heading) -> collect through the real firmware on a
      simulated mobile node (magfuse collect) -> the store and its figures -> training walks of the same
      world (magfuse sim-tracks: magfuse.sim.trackscsv) -> train mlp-auto on the grid points with the
      field map's filter fitted on the walks (magfuse train --tracks --field-map: train.train), or, where
      train refuses the field map (its filter does not fit the board's budget beside a model; a cells
      model), that one sentence and mlp-auto with its filter fitted on the same walks
      -> the int8 artifact (magfuse export: export.from_bundle, int8_artifact, board_fit; version 10 with
      the field map) -> upload it to the node (magfuse upload-model: positioning.upload_model) -> drive the
      robot through the test points and score the node's own fixes (positioning.position_mode) -> drive one
      trajectory (magfuse.sim.trajectory), the robot sending its odometry (positioning.send_odometry), and
      score the node's filtered track (field map, lattice or Kalman filter) against its single-shot fixes
      (track.png)

The heading. The robot holds the scenario's survey heading throughout (the survey, the test stops, the
training walks and the drive: a holonomic robot), and the node is told that heading before every sample
and every fix (SET_HEADING), which turns the window's calibrated field into the plan frame. It turns the
model's own input too (locate.estimate rotates the field it feeds the model by the heading), so the survey
is told the same heading (the plan's heading_deg, which the collector sends): the store holds the
calibrated plan-frame field (docs/store.md, world_frame), the model learns that, and at the test stops and
on the drive its input is turned exactly as at the survey. The field filter then gets the plan-frame
field, Bx and By with Bz, which is what the survey's map holds and what the training walks' rows hold (the
calibrated field turned by the robot's reported heading); its turn rule keeps Bx and By, the heading
never turning. A heading needs the calibration (the node refuses to turn an uncalibrated field), hence
the dance first; without a heading the window would stay in the sensor frame and the field filter take Bz
alone.

It leaves in OUT the plan, the store (survey.sqlite, with the calibration), the figures, the training
walks (walks.csv), the bundle (model.json), the artifact (model.mfq) and the driven trajectory's plot
(track.png). This module composes the app with the simulated world (magfuse.sim), so it lives outside both.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

FSET = "rssi+bxbybz"
METHOD = "mlp-auto"
# mlp-auto's mlp-lm-ens candidate: a short sweep, its sizes small enough that the ensemble fits beside the
# field map's filter (the lab's: 19920 of esp32-generic's 20480 bytes; at 10, 20, 30 it held 13520 of the
# 12960 the filter leaves)
SWEEP_HIDDEN, SWEEP_RESTARTS = (5, 10, 15), 2
REPEATS = 5  # the node's fixes scored at each test stop
DRIVE_S, DRIVE_SPEED = 30.0, 0.5  # the trajectory driven after the test points, and its cruise speed
ODOMETRY = (0.02, 2.0)  # the simulated robot's odometry: scale error, heading drift in degrees per minute
WALKS, WALK_S, WALK_SEED = 4, 60.0, 1000  # the training walks: how many, each one's length, walk k's seed - k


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
    """Calibrate the simulated node, survey the scenario's plan through it into a store at the survey's
    heading (module docstring), draw it, then _on_device."""
    from magfuse.calibrate import calibrate
    from magfuse.calibrate import summary as calibrated
    from magfuse.collect import collect
    from magfuse.plan import grid_plan, write_plan
    from magfuse.sim import load_scenario
    from magfuse.sim.boardsim import SimBoard
    from magfuse.sim.render import render_survey
    from magfuse.store import Store

    scn = load_scenario(args.scenario)
    args.out.mkdir(parents=True, exist_ok=True)
    points = grid_plan(scn, with_test=True, heading_deg=scn.robot.heading_deg)[: args.limit]
    plan_path = args.out / "plan.csv"
    write_plan(plan_path, points)
    db = args.out / "survey.sqlite"
    print(
        f"{scn.name}: surveying {len(points)} points through the simulated mobile node (world seed {args.seed})"
    )
    with SimBoard(scn, seed=args.seed) as board:
        print(f"  board on {board.port}, robot at {board.robot_url}; firmware on {board.interpreter_text}")
        result, cal_id = calibrate(board.port, board.robot_url, db=db, seed=args.seed, out=lambda _: None)
        print("  " + calibrated(result, result.quality["board_id"], cal_id))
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
    """Make the training walks, train on the collected grid and them (field map or, refused, without), export
    int8, upload to the node, drive through the test points, then drive_track.

    At each test stop the node sends, before each POSITION, the FINGERPRINT of exactly the samples that fix
    averaged (POSITION_MODE's fingerprints flag), so the host's float model is scored on the very samples the
    node used: the two errors differ only by the board's int8 arithmetic."""
    import time

    from magfuse.atomic import atomic_write
    from magfuse.export import board_fit, from_bundle, int8_artifact, int8_predict
    from magfuse.features import features_from_arrays
    from magfuse.fw import boardprofile, mlpq, wirepos
    from magfuse.fw import features as fw_features
    from magfuse.learn.bundle import save_bundle
    from magfuse.learn.dataset import Dataset
    from magfuse.learn.registry import Sweep
    from magfuse.learn.splits import make_splits
    from magfuse.link import BoardLink
    from magfuse.positioning import position_mode, upload_model
    from magfuse.robot import RobotClient
    from magfuse.sim import World, trackscsv

    scn = board.server.scn
    heading = scn.robot.heading_deg
    d = Dataset.from_table(t)
    x = d.features(FSET)
    plan = make_splits("grid-test", d.kind, d.xy, d.location, d.split, args.seed)
    grid, test = plan.splits[0].train, plan.splits[0].test
    walks = args.out / "walks.csv"
    n = trackscsv.write(
        walks,
        World(scn, args.seed),
        WALKS,
        WALK_SEED,
        WALK_S,
        DRIVE_SPEED,
        "grid",
        hold_deg=heading,
        odometry=ODOMETRY,
    )
    print(
        f"  training walks {walks}: {WALKS} simulated random walks of the same world (world seed "
        f"{args.seed}, walk seeds {WALK_SEED}..{WALK_SEED + WALKS - 1}), {WALK_S:g} s each at {DRIVE_SPEED} "
        f"m/s at the survey's heading, with the robot's odometry ({100 * ODOMETRY[0]:g} % scale error, "
        f"{ODOMETRY[1]:g} deg/min drift, as it drives below), {n} fixes at {trackscsv.RATE_HZ:g} Hz (magfuse "
        "sim-tracks --odometry)"
    )
    t0 = time.monotonic()
    trained = train_for_node(d, FSET, METHOD, plan, args.seed, Sweep(SWEEP_HIDDEN, SWEEP_RESTARTS), walks)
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
        f"{info['choice']}); sweep {info['sweep']}; the node's {filter_name(art)} fitted on the training "
        f"walks; {time.monotonic() - t0:.0f} s; int8 artifact version {mlpq.Model(art).version}, {len(art)} "
        f"bytes, {resident / 1024:.1f} KB resident on the board with its filter "
        f"(the {boardprofile.get(board.profile)['name']} model budget: {budget / 1024:.1f} KB)"
    )
    robot = RobotClient(board.robot_url)
    node, host_f, host_q = [], [], []
    with BoardLink(board.port) as link:
        link.hello()
        sent = upload_model(link, art, board=board.profile)
        position_mode(link, 2.0, fingerprints=True)
        stream = fix_stream(link, heading)
        for i in test:
            robot.move(float(d.xy[i, 0]), float(d.xy[i, 1]), heading)
            first, _ = next(stream)
            # Five positions one second of board time apart, the first two seconds on: by then no beacon in
            # the windows (anchor_timeout_ms 1500) was heard before the robot arrived here. (A FINGERPRINT
            # read while the host awaited SET_HEADING's ACK is not kept: its position is skipped.)
            t_next = wirepos.ticks_add(first["t_ms"], 1000)
            for _ in range(REPEATS):
                p, fp = next(
                    q for q in stream if q[1] is not None and wirepos.ticks_diff(q[0]["t_ms"], t_next) >= 1000
                )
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


def train_for_node(d, fset: str, method: str, plan, seed: int, sweep, walks: Path, out=print):
    """train.train's model with the field map's filter fitted on the training walks (--tracks walks
    --field-map); where train refuses that (the filter leaves the board's budget no room for a model, the
    method chose the cells head), its one sentence to out and the model without the field map, its filter
    fitted on the same walks (--tracks walks)."""
    from magfuse.errors import UserError
    from magfuse.train import train

    try:
        return train(d, fset, method, plan, seed, sweep, tracks=walks, field_map=True)
    except UserError as exc:
        out(f"  no field map: {exc}; {method} without it instead")
    return train(d, fset, method, plan, seed, sweep, tracks=walks)


def fix_stream(link, heading_deg: float | None = None):
    """(POSITION, the FINGERPRINT of its samples or None), as the node sends them (POSITION_MODE's
    fingerprints flag); SystemExit when the node sends no position for 10 s. With heading_deg the node is
    told the robot's heading (SET_HEADING, age 0) before the first position and after each, so that every
    window's field is turned by it (the node drops a heading 2 s old)."""
    from magfuse.fw import wire, wireposhost

    windows: dict[int, dict] = {}
    while True:
        if heading_deg is not None:
            link.set_heading(heading_deg)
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
    fix_err, filt_err = (
        f"mean {100 * e['mae']:.1f} cm, median {100 * e['median']:.1f}, p90 {100 * e['p90']:.1f}"
        for e in (e_fix, e_filt)
    )
    print(
        f"  drove {path.length_m():.1f} m in {path.duration_s:.0f} s (a random walk at {DRIVE_SPEED} m/s at the "
        f"survey's heading, odometry {100 * ODOMETRY[0]:.0f} % scale error, {ODOMETRY[1]:g} deg/min drift), the "
        f"node filtering with its {filter_name(art)}: {e_fix['n']} fixes on the node, single-shot {fix_err}; "
        f"filtered {filt_err}; plot {args.out / 'track.png'}"
    )
    _plot_track(args.out / "track.png", scn, path.xy, run["fix"][on], run["filtered"][on], run["cov"][on])


def filter_name(art: bytes) -> str:
    """The tracking filter the node makes for the artifact's model as it loads (positioning.py)."""
    from magfuse.fw import mlpq

    m = mlpq.Model(art)
    if m.track is not None and len(m.track) > 11 and m.track[11] is not None:
        return "field map filter"
    return "lattice (grid) filter" if m.head == mlpq.HEAD_CELLS else "Kalman filter"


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
