"""`magfuse sim ...`: the simulated world from the command line."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def register(sub) -> None:
    from magfuse.sim.scenario import BUILTIN

    scenario_help = f"a built-in scenario ({', '.join(BUILTIN)}) or a scenario .toml file"
    p = sub.add_parser("sim", help="the simulated world: render scenarios, run simulated boards")
    sim = p.add_subparsers(dest="sim_verb", metavar="SIMVERB")
    sim.required = True

    r = sim.add_parser(
        "render",
        help="render a scenario's floor plan, RSSI and magnetic heatmaps (the paper's Figs. 3-8)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Example:\n  magfuse sim render --scenario lab --out out/lab",
    )
    r.add_argument("--scenario", required=True, help=scenario_help)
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
    b.add_argument("--scenario", required=True, help=scenario_help)
    b.add_argument("--role", choices=("mobile", "anchor"), default="mobile")
    b.add_argument("--id", type=int, help="board id (default 100 for a mobile node, 1 for an anchor)")
    b.add_argument("--seed", type=int, default=0, help="world seed (default 0)")
    b.add_argument(
        "--floor",
        type=int,
        default=0,
        help="a building scenario (office-3f): the floor the robot stands on (default 0; the world "
        "server's FLOOR line moves it)",
    )
    b.set_defaults(func=_board)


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

    from magfuse.errors import UserError
    from magfuse.sim.boardsim import SimBoard
    from magfuse.sim.scenario import load_scenario

    scn = load_scenario(args.scenario)
    floors = scn.building.floors if scn.building is not None else 1
    if not 0 <= args.floor < floors:
        raise UserError(f"--floor must be a floor of {scn.name}, 0..{floors - 1}, not {args.floor}")
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    with SimBoard(scn, seed=args.seed, role=args.role, board_id=args.id) as board:
        board.server.floor = args.floor
        print(f"serial port: {board.port}")
        print(f"robot:       {board.robot_url}")
        print("running; Ctrl-C stops the board", flush=True)
        bridge = board.bridge
        assert bridge is not None  # started by SimBoard.__enter__
        try:
            while not stop.wait(0.5):
                if bridge.returncode is not None:
                    print(f"the firmware exited with status {bridge.returncode}")
                    return 1
        except KeyboardInterrupt:
            pass
    return 0
