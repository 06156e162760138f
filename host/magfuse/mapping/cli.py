"""`magfuse map ...`: a survey from a drive's samples, the frame of a robot's map, and the ranking of inputs.

magfuse map bin --db S --survey lab-drive --from-sim lab --spacing 0.5 --cell 0.2 --rule bin
magfuse map bin --db S --survey lab-drive --drive drive.npz --control control.csv --densify idw
magfuse map frame --control control.csv
magfuse map rank --db S --survey lab-drive --features rssi+bxbybz
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from magfuse import checks
from magfuse.errors import UserError
from magfuse.mapping import changecli
from magfuse.mapping.binning import MAG_FRAMES, RULES, bin_samples, check_cell, to_records
from magfuse.mapping.densify import METHODS as DENSIFY

PATTERNS = (
    "lawnmower",
    "coverage",
    "random",
)  # magfuse.mapping.simdrive.PATTERNS, without importing the simulator


def register(sub) -> None:
    p = sub.add_parser(
        "map", help="maps from driven samples: bin a drive into a survey, frames, input ranking"
    )
    m = p.add_subparsers(dest="map_verb", metavar="MAPVERB")
    m.required = True

    b = m.add_parser(
        "bin",
        help="bin a drive's samples into cells and store them as a new survey (docs/mapping.md)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Example:\n  magfuse map bin --db s.sqlite --survey lab-drive --from-sim lab --cell 0.2 --rule bin",
    )
    b.add_argument("--db", required=True, type=Path, help="fingerprint store (SQLite); created if missing")
    b.add_argument("--survey", required=True, help="name of the new survey")
    src = b.add_mutually_exclusive_group(required=True)
    src.add_argument("--drive", type=Path, help="a drive file (.npz, magfuse.mapping.drive)")
    src.add_argument(
        "--from-sim", metavar="SCENARIO", help="drive the simulated robot in room, lab or a .toml"
    )
    b.add_argument(
        "--pattern",
        choices=PATTERNS,
        default="lawnmower",
        help="simulated path (default lawnmower; coverage drives every stretch between obstacles too)",
    )
    b.add_argument(
        "--spacing", type=float, default=1.0, help="lane spacing (lawnmower, coverage), m (default 1.0)"
    )
    b.add_argument("--speed", type=float, default=0.5, help="cruise speed, 0.2..1.0 m/s (default 0.5)")
    b.add_argument("--duration", type=float, default=600.0, help="random walk's length, s (default 600)")
    b.add_argument("--seed", type=int, default=0, help="seed of the simulated path and samples (default 0)")
    b.add_argument("--world-seed", type=int, default=0, help="simulated world's seed (default 0)")
    b.add_argument("--save-drive", type=Path, help="also write the simulated drive to this .npz file")
    b.add_argument("--cell", type=float, default=0.2, help="cell size, 0.1..0.4 m (default 0.2)")
    b.add_argument("--rule", choices=RULES, default="bin", help="bin (seed 003) or distance-mean (seed 002)")
    b.add_argument("--radius", type=float, help="distance-mean radius, m (default: the cell size)")
    b.add_argument("--frame", choices=MAG_FRAMES, default="world", help="magnetic frame (default world)")
    b.add_argument("--min-samples", type=int, default=1, help="drop cells with fewer samples (default 1)")
    b.add_argument("--control", type=Path, help="control points CSV: move a local-frame drive to the site")
    b.add_argument("--densify", choices=DENSIFY, help="also predict the floor's unvisited cells")
    b.add_argument("--scenario", help="the floor whose cells --densify fills (default: the --from-sim one)")
    b.add_argument("--node-height", type=float, default=0.1, help="sensor height for pathloss, m")
    b.set_defaults(func=_bin)

    f = m.add_parser("frame", help="fit the Helmert transform of control points and print its residuals")
    f.add_argument("--control", required=True, type=Path, help="CSV: local_x,local_y,site_x,site_y")
    f.set_defaults(func=_frame)

    r = m.add_parser("rank", help="permutation importance of each anchor and magnetic input, k best anchors")
    r.add_argument("--db", required=True, type=Path, help="fingerprint store (SQLite)")
    r.add_argument("--survey", help="survey name (needed when the store holds several)")
    r.add_argument("--features", default="rssi+bxbybz", help="feature set (default rssi+bxbybz)")
    r.add_argument("--method", default="wknn", help="position method to rank with (default wknn)")
    r.add_argument("--tile", type=float, default=2.0, help="held-out tile size, m (default 2)")
    r.add_argument("--folds", type=int, default=5, help="folds of tiles (default 5)")
    r.add_argument("--repeats", type=int, default=5, help="shuffles per input and fold (default 5)")
    r.add_argument("--seed", type=int, default=0, help="seed of the folds, shuffles and method (default 0)")
    r.set_defaults(func=_rank)
    changecli.register(m)  # map check, map update


# ------------------------------------------------------------------------------------------------- bin


def _check_bin(args) -> None:
    check_cell(args.cell)
    checks.whole("--min-samples", args.min_samples, 1, 1_000_000)
    checks.seed(args.world_seed, "--world-seed")
    checks.finite("--speed", args.speed, 0.2, 1.0, " m/s")
    checks.finite("--spacing", args.spacing, 0.1, 10.0, " m")
    checks.finite("--duration", args.duration, 1.0, 36000.0, " s")
    checks.finite("--node-height", args.node_height, 0.0, 10.0, " m")
    if args.radius is not None:
        checks.finite("--radius", args.radius, 0.01, 5.0, " m")
    if not args.survey.strip():
        raise UserError("a survey needs a non-empty name (--survey)")
    if args.from_sim is not None and args.control is not None:
        raise UserError(
            "--control moves a drive recorded in a robot's local frame; a simulated drive is in the site frame"
        )
    if args.save_drive is not None:
        if args.from_sim is None:
            raise UserError("--save-drive writes the simulated drive; it goes with --from-sim")
        checks.output_file(args.save_drive, "--save-drive")
    _check_new_survey(args.db, args.survey)


def _check_new_survey(db: Path, name: str) -> None:
    from magfuse.store import Store

    if db.is_dir():
        raise UserError(f"store {db} is a folder, not a file")
    if not db.exists():
        checks.writable_folder(db.parent, f"store {db}")
        return
    with Store.open(db, create=True) as st:  # create: a store that cannot be written is refused now
        if name in {s.name for s in st.surveys()}:
            raise UserError(f"{db} already holds a survey named '{name}'; choose another --survey name")


def _bin(args) -> int:
    from magfuse.datasets import store_imported
    from magfuse.datasets.reading import Imported
    from magfuse.mapping import frames
    from magfuse.mapping.drive import DriveSamples

    _check_bin(args)
    helmert = frames.read_control_points(args.control) if args.control is not None else None
    scenario = args.scenario or args.from_sim
    scn = None
    if scenario is not None:
        from magfuse.sim.scenario import load_scenario

        scn = load_scenario(scenario)
    if args.from_sim is not None:
        from magfuse.mapping import simdrive

        assert scn is not None
        drive = simdrive.scenario_drive(
            scn, args.world_seed, args.pattern, args.spacing, args.speed, args.seed, args.duration
        )
        if args.save_drive is not None:
            drive.save(args.save_drive)
    else:
        drive = DriveSamples.load(args.drive)
    frame_note = f"frame: {drive.frame}"
    if helmert is not None:
        if drive.frame != "local":
            raise UserError(
                f"{args.drive or 'the drive'} is in the site frame already; --control moves a local one"
            )
        drive = drive.moved(helmert.apply, helmert.rotation_deg)
        frame_note = helmert.to_text()
    cm = bin_samples(drive, args.cell, args.rule, args.radius, args.frame, args.min_samples)
    if args.densify:
        from magfuse.mapping.densify import densify
        from magfuse.mapping.walls import plan_boxes

        boxes = None if scn is None else plan_boxes(scn)
        cm = densify(cm, _floor(cm, scn), args.densify, args.node_height, args.seed, boxes)
    records = to_records(cm)
    n_pred = int((~cm.measured).sum())
    how = f"map: rule {cm.rule}, cell {cm.cell_m:g} m"
    if cm.radius_m is not None:
        how += f", radius {cm.radius_m:g} m"
    how += f", magnetic frame {cm.frame}; {len(cm) - n_pred} cells measured"
    if n_pred:
        how += f", {n_pred} predicted by {args.densify}"
    anchors = [
        {"id": a, **{k: (None if np.isnan(v) else float(v)) for k, v in zip("xyz", xyz, strict=True)}}
        for a, xyz in zip(drive.anchor_ids, drive.anchor_xyz, strict=True)
    ]
    meta = {"source": drive.source or None, "site": scn.name if scn is not None else None}
    meta["notes"] = f"{frame_note}\n{how}"
    data = Imported(anchors, records, meta)
    store_imported(args.db, args.survey, data)
    print(
        f"{args.survey}: {len(cm) - n_pred} cells of {cm.cell_m:g} m ({cm.rule}, magnetic frame {cm.frame}) from "
        f"{drive.n_rssi} RSSI and {drive.n_mag} magnetometer samples over {drive.duration_s:.0f} s"
        + (f", {n_pred} more predicted by {args.densify}" if n_pred else "")
        + f"; stored in {args.db} ({frame_note.split(' (')[0]})"
    )
    if helmert is not None:
        print(f"local to site: {helmert.describe()}")
    return 0


def _floor(cm, scn) -> np.ndarray:
    """The cells --densify fills: the scenario's floor cells, else every cell of the map's bounding box."""
    from magfuse.mapping.densify import box_cells, floor_cells

    return floor_cells(scn, cm.cell_m) if scn is not None else box_cells(cm.ij)


# ----------------------------------------------------------------------------------------- frame, rank


def _frame(args) -> int:
    from magfuse.mapping import frames

    h = frames.read_control_points(args.control)
    print(f"local to site: {h.describe()}")
    print("point  residual m")
    for k, r in enumerate(h.residuals_m, start=1):
        print(f"{k:>5}  {r:.4f}")
    return 0


def _rank(args) -> int:
    from magfuse.features import parse_feature_set
    from magfuse.learn.dataset import Dataset
    from magfuse.learn.methods import names
    from magfuse.mapping.rank import format_ranking, rank_inputs

    parse_feature_set(args.features)
    if args.method not in names():
        raise UserError(f"unknown method {args.method!r}; known: {', '.join(names())}")
    checks.finite("--tile", args.tile, 0.1, 1000.0, " m")
    checks.whole("--folds", args.folds, 2, 100)
    checks.whole("--repeats", args.repeats, 1, 1000)
    if not args.db.is_file():
        raise UserError(f"there is no store {args.db}")
    r = rank_inputs(
        Dataset.from_store(args.db, args.survey),
        args.features,
        args.method,
        args.tile,
        args.folds,
        args.repeats,
        args.seed,
    )
    print(format_ranking(r))
    return 0
