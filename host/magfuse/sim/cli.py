"""`magfuse sim ...`: the simulated world from the command line."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def register(sub) -> None:
    p = sub.add_parser("sim", help="the simulated world: render scenarios, run simulated boards")
    sim = p.add_subparsers(dest="sim_verb", metavar="SIMVERB")
    sim.required = True

    r = sim.add_parser(
        "render",
        help="render a scenario's floor plan, RSSI and magnetic heatmaps (the paper's Figs. 3-8)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Example:\n  magfuse sim render --scenario lab --out out/lab",
    )
    r.add_argument("--scenario", required=True, help="room, lab, or a scenario .toml file")
    r.add_argument("--out", required=True, type=Path, help="folder for the PNG files")
    r.add_argument("--seed", type=int, default=0, help="world seed (default 0)")
    r.set_defaults(func=_render)

    b = sim.add_parser(
        "board",
        help="start the real firmware under the MicroPython unix port on a simulated board",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=(
            "Example:\n  magfuse sim board --scenario lab --role mobile\n"
            "It prints the serial port to open (a pty) and the robot's address (sim://HOST:PORT), then runs\n"
            "until Ctrl-C."
        ),
    )
    b.add_argument("--scenario", required=True, help="room, lab, or a scenario .toml file")
    b.add_argument("--role", choices=("mobile", "anchor"), default="mobile")
    b.add_argument("--id", type=int, help="board id (default 100 for a mobile node, 1 for an anchor)")
    b.add_argument("--seed", type=int, default=0, help="world seed (default 0)")
    b.set_defaults(func=_board)

    d = sim.add_parser(
        "demo",
        help="the end-to-end demo: survey a scenario through the simulated firmware into SQLite",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Example:\n  magfuse sim demo --scenario lab --out out/demo",
    )
    d.add_argument("--scenario", default="lab", help="room, lab, or a scenario .toml file (default lab)")
    d.add_argument("--out", required=True, type=Path, help="folder for the plan, the store and the figures")
    d.add_argument("--seed", type=int, default=0, help="world seed (default 0)")
    d.add_argument("--limit", type=int, help="survey only the first N plan points")
    d.set_defaults(func=_demo)


def _render(args) -> int:
    from magfuse.sim import World, load_scenario
    from magfuse.sim.render import render_survey

    scn = load_scenario(args.scenario)
    world = World(scn, seed=args.seed)
    survey = world.survey(world.grid_points())
    rssi = survey.mean_rssi()
    written = render_survey(
        args.out,
        scn,
        survey.xy,
        rssi,
        survey.mag_calibrated_ut(),
        scn.anchor_ids,
        scn.survey.grid_step_m,
        f"simulated, seed {args.seed}",
    )
    heard = np.isfinite(rssi)
    print(
        f"{scn.name}: {len(survey.xy)} grid points, {len(scn.anchors)} anchors, "
        f"RSSI {np.nanmin(rssi):.0f}..{np.nanmax(rssi):.0f} dBm, {heard.mean():.1%} of anchor readings heard; "
        f"wrote {len(written)} figures to {args.out}"
    )
    return 0


def _board(args) -> int:
    import signal
    import threading

    from magfuse.sim.boardsim import SimBoard

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    with SimBoard(args.scenario, seed=args.seed, role=args.role, board_id=args.id) as board:
        print(f"serial port: {board.port}")
        print(f"robot:       {board.robot_url}")
        print("running; Ctrl-C stops the board", flush=True)
        try:
            while not stop.wait(0.5):
                if board.bridge.returncode is not None:
                    print(f"the firmware exited with status {board.bridge.returncode}")
                    return 1
        except KeyboardInterrupt:
            pass
    return 0


def _demo(args) -> int:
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
            _demo_on_device(args, board, t)
    return 0


REPEATS = 5


def _demo_on_device(args, board, t) -> None:
    """Train on the collected grid, export int8, deploy to the node, drive through the test points.

    At each test stop the node sends, before each POSITION, the FINGERPRINT of exactly the samples that fix
    averaged (POSITION_MODE's fingerprints flag), so the host's float model is scored on the very samples the
    node used: the two errors differ only by the board's int8 arithmetic."""
    import time

    from magfuse.deploy import position_mode, upload_model
    from magfuse.evaluate import Dataset, Sweep, fit_predict
    from magfuse.export import FloatMLP, board_fit, int8_artifact, int8_predict
    from magfuse.features import MinMax, features_from_arrays
    from magfuse.fw import boardprofile, wire, wirepos
    from magfuse.link import BoardLink
    from magfuse.robot import RobotClient

    fset = "rssi+bxbybz"
    d = Dataset.from_table(t)
    x = d.features(fset)
    grid, test = np.flatnonzero(d.kind == "grid"), np.flatnonzero(d.kind == "test")
    scaler = MinMax.fit(x[grid])
    t0 = time.monotonic()
    sweep = Sweep((10, 20, 30), 2)  # mlp-auto's mlp-lm-ens candidate: a short sweep
    _, info, model = fit_predict(
        "mlp-auto",
        d,
        fset,
        scaler.transform(x[grid]),
        d.xy[grid],
        scaler.transform(x[test]),
        d.location[grid],
        args.seed,
        sweep,
    )
    fm = FloatMLP.from_model(model, scaler, fset, d.anchor_ids)
    art = int8_artifact(fm)
    resident, budget = board_fit(art, board.profile)
    host_err = np.hypot(*(fm.predict(x[test]) - d.xy[test]).T)
    held = ", ".join(f"{k} {100 * v:.1f} cm" for k, v in info["candidates_mae_m"].items())
    print(
        f"  trained mlp-auto on the {len(grid)} grid points ({fset}): chose {info['chosen']} ({held}; "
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
        windows: dict[int, dict] = {}

        def fixes():
            """(POSITION, the FINGERPRINT of its samples), as the node sends them."""
            while True:
                got = False
                for mtype, _seq, msg in link.messages(10.0):
                    if mtype == wire.FINGERPRINT:
                        windows[msg["point_seq"]] = msg
                    elif mtype == wire.POSITION:
                        p = wirepos.unpack_position(msg)
                        got = True
                        yield p, windows.pop(p["seq"] & 0xFFFFFFFF, None)
                        break
                if not got:
                    raise SystemExit("the node stopped sending positions")

        stream = fixes()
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
                rssi = np.array(
                    [[np.nan if a["mean_ddbm"] is None else a["mean_ddbm"] / 10 for a in fp["anchors"]]]
                )
                mag = np.array([[v / 1000 for v in fp["mag"]["mean_nt"]]])
                xi = features_from_arrays(rssi, mag, fset)
                host_f.append(np.hypot(*(fm.predict(xi)[0] - d.xy[i])))
                host_q.append(np.hypot(*(int8_predict(art, xi)[0] - d.xy[i])))
        position_mode(link, 0)
    dev, here = np.array(node), np.array(host_f)
    print(
        f"  deployed in {sent['chunks']} chunks of {sent['chunk_bytes']} bytes ({sent['resent']} sent again); "
        f"on the {len(test)} test points (the robot driven there, {REPEATS} fixes each): on-device int8 MAE "
        f"{100 * dev.mean():.1f} cm, host float model MAE {100 * here.mean():.1f} cm on the samples of the same "
        f"fixes (ratio {dev.mean() / here.mean():.3f}; the host's int8 reference on them "
        f"{100 * np.mean(host_q):.1f} cm); {100 * host_err.mean():.1f} cm on the surveyed test fingerprints"
    )
