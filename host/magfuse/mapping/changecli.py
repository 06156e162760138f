"""`magfuse map check` and `magfuse map update`: a new drive against a stored map, and the map repaired.

magfuse map check --db S --survey lab-drive --drive new.npz --png changed.png
magfuse map check --db S --survey lab-drive --from-sim lab-anchor-moved --box 0,0,3,8 --at 24
magfuse map update --db S --survey lab-drive --drive new.npz --drive follow-up.npz --out lab-drive-2
magfuse map update --db S --survey lab-drive --from-sim lab-anchor-moved --box 0,0,3,8 --box 7.7,5.5,12,8 ...

check prints the follow-up drive its findings call for (magfuse.mapping.followup) as the --box a drive
takes; update takes the first re-drive and its follow-ups in the order driven (--drive, or --from-sim's
--box, repeated), the later one winning per cell. update stores the repaired map as a new survey (--out)
and leaves the old one as it was: the store keeps every revision, and the new one's notes name the survey
it revises and what was repaired.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from magfuse import checks
from magfuse.errors import UserError


def register(m) -> None:
    c = m.add_parser(
        "check", help="compare a new (partial) drive with a stored map: changed anchors and areas"
    )
    _drive_args(c)
    c.add_argument("--png", type=Path, help="also draw the changed areas and anchors on the plan (PNG)")
    c.set_defaults(func=_check)
    u = m.add_parser("update", help="repair a stored map from a new drive, stored as a new survey revision")
    _drive_args(u)
    u.add_argument("--out", required=True, help="name of the new survey (the old one is kept as it is)")
    u.add_argument(
        "--anchor-at", action="append", default=[], metavar="ID:X,Y", help="a moved anchor's new position, m"
    )
    u.add_argument(
        "--plan-now",
        metavar="SCENARIO",
        help="the site plan as it is now, when an obstacle was moved since the map (room, lab or a .toml, "
        "the same obstacles as --scenario's): its losses move with it in the cells not driven again",
    )
    u.set_defaults(func=_update)


def _drive_args(p) -> None:
    p.add_argument("--db", required=True, type=Path, help="fingerprint store holding the map")
    p.add_argument("--survey", required=True, help="the map: a survey made by `magfuse map bin`")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument(
        "--drive",
        type=Path,
        action="append",
        help="a new drive (.npz, magfuse.mapping.drive); again for a follow-up drive, in the order driven",
    )
    src.add_argument(
        "--from-sim", metavar="SCENARIO", help="re-drive a simulated scenario (e.g. lab-anchor-off)"
    )
    p.add_argument(
        "--box",
        action="append",
        help="x0,y0,x1,y1 m: the part of the floor --from-sim re-drives (default all); again for a follow-up "
        "drive after it",
    )
    p.add_argument(
        "--scenario",
        help="the site plan (room, lab or a .toml): its floor bounds the follow-up boxes, and a moved anchor "
        "is located and mended with its obstacles (the multi-wall model); --from-sim's scenario by default",
    )
    p.add_argument(
        "--at",
        type=float,
        default=24.0,
        help="hours after the map's drive, --from-sim (24); a follow-up starts where the drive before it ended",
    )
    p.add_argument(
        "--pattern",
        choices=("lawnmower", "coverage"),
        default="lawnmower",
        help="the re-drive's planner, --from-sim: the map's (default lawnmower, as map bin's)",
    )
    p.add_argument("--spacing", type=float, default=0.5, help="re-drive lane spacing, m (default 0.5)")
    p.add_argument("--speed", type=float, default=0.5, help="re-drive speed, 0.2..1.0 m/s (default 0.5)")
    p.add_argument("--seed", type=int, default=1, help="seed of the re-drive's samples (default 1)")
    p.add_argument("--world-seed", type=int, default=0, help="simulated world's seed (default 0)")
    p.add_argument("--alpha", type=float, default=0.01, help="false-alarm rate per check (default 0.01)")
    p.add_argument(
        "--drift-db",
        type=float,
        default=1.0,
        help="the level test's allowance: rms of one anchor's own level drift between two drives (1 dB)",
    )


def _anchor_at(items: list[str], old) -> dict:
    out = {}
    for text in items:
        try:
            aid, xy = text.split(":")
            x, y = (float(v) for v in xy.split(","))
            out[int(aid)] = (x, y)
        except ValueError:
            raise UserError(f"--anchor-at is ID:X,Y (an anchor id, metres), not {text!r}") from None
        if int(aid) not in old.anchor_ids:
            raise UserError(f"--anchor-at {text}: anchor {aid} is not an anchor of the map")
    return out


def _load(args):
    """(the map's table, old map, the new drives' cells merged (the later winning per cell), report, scenario
    or None, floor box) after checking every argument."""
    from magfuse.mapping.binning import bin_samples
    from magfuse.mapping.change import cellmap_from_table, check_map
    from magfuse.mapping.drive import DriveSamples
    from magfuse.mapping.update import latest
    from magfuse.store import Store

    checks.finite("--alpha", args.alpha, 1e-9, 0.5)
    checks.finite("--drift-db", args.drift_db, 0.1, 20.0, " dB")
    checks.finite("--at", args.at, 0.0, 1e5, " h")
    checks.finite("--speed", args.speed, 0.2, 1.0, " m/s")
    checks.finite("--spacing", args.spacing, 0.1, 10.0, " m")
    checks.seed(args.world_seed, "--world-seed")
    if args.box and args.from_sim is None:
        raise UserError("--box chooses where the simulated robot re-drives; it goes with --from-sim")
    scn = None
    if args.scenario is not None or args.from_sim is not None:
        from magfuse.sim.scenario import load_scenario

        scn = load_scenario(args.scenario if args.scenario is not None else args.from_sim)
    floor = (0.0, 0.0, scn.width_m, scn.depth_m) if scn is not None else None
    boxes = [checks.box("--box", b, floor) for b in args.box or []]
    for d in args.drive or []:
        if not d.is_file():
            raise UserError(f"there is no drive file {d}")
    if not args.db.is_file():
        raise UserError(f"there is no store {args.db}")
    with Store.open(args.db, create=False) as st:
        if args.survey not in {s.name for s in st.surveys()}:
            raise UserError(f"{args.db} holds no survey named '{args.survey}'")
        if getattr(args, "out", None) is not None and args.out in {s.name for s in st.surveys()}:
            raise UserError(f"{args.db} already holds a survey named '{args.out}'; choose another --out name")
        table = st.load_survey(args.survey)
    old = cellmap_from_table(table)
    if args.from_sim is not None:
        from magfuse.mapping.simchange import redrive
        from magfuse.sim.scenario import load_scenario

        world = load_scenario(args.from_sim)
        drives, at_h = [], args.at
        for k, box in enumerate(boxes or [None]):  # each follow-up starts where the drive before it ended
            d = redrive(
                world, args.world_seed, args.seed + k, box, at_h, args.spacing, args.speed, args.pattern
            )
            drives.append(d)
            at_h += d.duration_s / 3600.0
    else:
        drives = [DriveSamples.load(p) for p in args.drive]
    new = latest([bin_samples(d, old.cell_m, "bin", frame=old.frame) for d in drives])
    if floor is None:  # without a plan: the cells' extent
        lo, hi = np.vstack([old.xy, new.xy]).min(axis=0), np.vstack([old.xy, new.xy]).max(axis=0)
        floor = (
            lo[0] - old.cell_m / 2,
            lo[1] - old.cell_m / 2,
            hi[0] + old.cell_m / 2,
            hi[1] + old.cell_m / 2,
        )
    rep = check_map(old, new, args.alpha, drift_db=args.drift_db)
    return table, old, new, rep, scn, tuple(float(v) for v in floor)


def _check(args) -> int:
    from magfuse.mapping.change import format_report

    if args.png is not None:
        checks.output_file(args.png, "--png")
    from magfuse.mapping.followup import format_follow_up, propose_follow_up
    from magfuse.mapping.walls import plan_boxes

    _, old, new, rep, scn, floor = _load(args)
    print(format_report(rep))
    plan = plan_boxes(scn) if scn is not None else None
    follow = propose_follow_up(old, new, rep, floor, plan)
    print(format_follow_up(follow, floor))
    if args.png is not None:
        _plot(args.png, old, new, rep, scn, follow)
        print(f"changed areas drawn in {args.png}")
    return 0


def _update(args) -> int:
    from magfuse.datasets import store_imported
    from magfuse.datasets.reading import Imported
    from magfuse.mapping.binning import to_records
    from magfuse.mapping.change import format_report
    from magfuse.mapping.update import update_map
    from magfuse.mapping.walls import plan_boxes

    if not args.out.strip():
        raise UserError("a survey needs a non-empty name (--out)")
    table, old, new, rep, scn, floor = _load(args)
    print(format_report(rep))
    box = floor if scn is not None else None
    boxes = plan_boxes(scn) if scn is not None else None
    now = None
    if args.plan_now is not None:
        from magfuse.sim.scenario import load_scenario

        if boxes is None:
            raise UserError("--plan-now says how the plan changed; it needs the map's plan too (--scenario)")
        now = plan_boxes(load_scenario(args.plan_now))
        if len(now) != len(boxes):
            raise UserError(
                f"--plan-now {args.plan_now} has {len(now)} obstacles, the map's plan {len(boxes)}: it must be "
                "the same plan with some moved"
            )
    at = _anchor_at(args.anchor_at, old)
    fixed, notes = update_map(old, new, rep, floor_box=box, anchor_at=at, obstacles=boxes, obstacles_now=now)
    anchors = [
        {"id": a, "x": float(p[0]), "y": float(p[1]), "z": float(p[2])}
        for a, p in zip(fixed.anchor_ids, fixed.anchor_xyz, strict=True)
    ]
    old_notes = (table.meta.notes or "").splitlines()
    frame = old_notes[0] if old_notes and old_notes[0].startswith("frame:") else "frame: site"
    how = (
        f"map: rule bin, cell {fixed.cell_m:g} m, magnetic frame {fixed.frame}; {len(fixed)} cells measured\n"
        f"revision of '{args.survey}' ({len(rep.findings)} changes found): " + "; ".join(notes)
    )
    meta = {"source": table.meta.source, "site": table.meta.site, "notes": f"{frame}\n{how}"}
    store_imported(args.db, args.out, Imported(anchors, to_records(fixed), meta))
    for line in notes:
        print(line)
    print(f"{args.out}: {len(fixed)} cells stored in {args.db}; '{args.survey}' kept as it was")
    return 0


def _plot(path: Path, old, new, rep, scn, follow) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    from magfuse.atomic import atomic_write
    from magfuse.plots import draw_plan

    fig, ax = plt.subplots(figsize=(8, 5.5))
    if scn is not None:
        draw_plan(ax, scn, label=False)
    ax.scatter(*old.xy.T, s=3, c="#cccccc", label="map cells")
    ax.scatter(*new.xy.T, s=4, c="#1f5fa8", label="re-driven cells", zorder=4)
    for x0, y0, x1, y1, _ in rep.tiles:
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ec="#999999", lw=0.3))
    for f in rep.findings:
        if f.area is not None:
            colour = "#d62728" if f.kind == "area" else "#ff7f0e"
            ax.add_patch(
                Rectangle(f.area[:2], f.area[2] - f.area[0], f.area[3] - f.area[1], fc=colour, alpha=0.35)
            )
    for k, f in enumerate(follow):
        x0, y0, x1, y1 = f.box
        ax.add_patch(
            Rectangle(
                (x0, y0),
                x1 - x0,
                y1 - y0,
                fill=False,
                ec="#2ca02c",
                lw=1.5,
                ls="--",
                zorder=5,
                label="follow-up drive" if k == 0 else None,
            )
        )
    for a, aid in enumerate(old.anchor_ids):
        kinds = rep.flagged_anchors().get(aid)
        if kinds:
            ax.annotate(", ".join(sorted(kinds)), old.anchor_xyz[a, :2], color="#d62728", fontsize=9)
    ax.set_aspect("equal")
    ax.set_title("; ".join(f.describe() for f in rep.findings)[:120] or "no change found", fontsize=8)
    ax.legend(loc="upper right", fontsize=7)
    fig.tight_layout()
    with atomic_write(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=110)
    plt.close(fig)
