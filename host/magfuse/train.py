"""`magfuse train`: fit one method on a survey's training rows and write its bundle (model.json).

    magfuse train --db survey.sqlite --features rssi+bxbybz --split grid-test --out model.json
    magfuse train --db survey.sqlite --tracks walks.csv --compass --out model.json   # the node's compass too
    magfuse train --db survey.sqlite --tracks walks.csv --field-map --out model.json   # its field map filter
    magfuse train --scans --db scans.sqlite --scan-features dbm --method kelm --out model.json  # magfuse.scantrain

The scaling is fitted on the training rows only; MLP model selection (hidden size x restarts) uses the
model's own 70/30 validation split of the training rows, never the test rows. The bundle's report says the
split, the seed, what the fit did, the covariance of the position error on held-out training rows (what the
board reports with each POSITION) and, where the split has test rows, the test metrics.
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from magfuse import checks
from magfuse.errors import UserError
from magfuse.features import FEATURE_SETS, FLOOR_DBM, MinMax, parse_feature_set
from magfuse.fw.boardprofile import PROFILES
from magfuse.learn.budget import DEFAULT_BOARD, board_budget, cells_grid, compass_reserve, field_reserve
from magfuse.learn.bundle import bundle, save_bundle, zero_times
from magfuse.learn.dataset import Dataset, anchors_option
from magfuse.learn.ensemble import validation_residuals
from magfuse.learn.metrics import errors_m, metrics
from magfuse.learn.mlp_methods import TRAINABLE
from magfuse.learn.registry import Context, Sweep
from magfuse.learn.splits import SplitPlan, make_splits

if TYPE_CHECKING:
    from magfuse.compasstrain import SurveyPart

DEFAULT_FEATURES = "rssi+bxbybz"
COMPASS_NEEDS_TRACKS = "--compass is fitted on training tracks: give them with --tracks walks.csv"


@dataclass
class Trained:
    """A method fitted on a survey's training rows, and the bundle that holds it."""

    bundle: dict  # what model.json holds (magfuse.learn.bundle)
    model: Any  # the trained network
    scaler: MinMax  # fitted on the training rows
    info: dict  # what the fit did (also in bundle["report"])
    train_rows: np.ndarray


def training_rows(plan: SplitPlan, n: int) -> np.ndarray:
    """The rows a model is fitted on: the training rows of plan, or all n when it has several folds."""
    return plan.splits[0].train if len(plan.splits) == 1 else np.arange(n)


def train(
    d: Dataset,
    fset: str,
    method: str,
    plan: SplitPlan,
    seed: int = 0,
    sweep: Sweep | None = None,
    board: str = DEFAULT_BOARD,
    tracks: Path | None = None,
    top_anchors: int | None = None,
    compass: SurveyPart | None = None,
    field_map: bool = False,
) -> Trained:
    """Fit `method` on the training rows of plan (all rows when it has several folds) and build its bundle;
    the tracking filter's parameters from the training rows and the training tracks of `tracks` (a generic
    CSV with t and track columns, magfuse.tracking), if given. With compass (the survey's part of the
    node's compass, magfuse.compasstrain.survey_part; needs tracks): the board's budget reserves the
    compass's heap, and the bundle's track["compass"] and the filter's parameters are fitted with the
    compass's displacements on the training tracks (magfuse.compasstrack.fit)."""
    from magfuse.learn import methods  # scikit-learn: loaded when a model is fitted, not at start-up

    if compass is not None and tracks is None:
        raise UserError(COMPASS_NEEDS_TRACKS)
    if field_map and (tracks is None or compass is not None):
        from magfuse.fieldtrain import FIELD_NEEDS_TRACKS

        raise UserError(
            FIELD_NEEDS_TRACKS if tracks is None else "--field-map and --compass are not fitted together"
        )
    sweep = sweep or Sweep()
    rows = training_rows(plan, len(d.xy))
    if top_anchors is not None:  # the K anchors heard in the most training rows: the bundle's anchors
        d = d.top_anchors(rows, top_anchors)
    x = d.features(fset)
    scaler = MinMax.fit(x[rows])
    z = scaler.transform(x[rows])
    ctx = Context(d, fset, seed, sweep, board, groups=d.location[rows])
    ctx.reserve_bytes += compass_reserve(compass is not None)
    ctx.reserve_for = "the compass" if compass is not None else ""
    fmap = None
    if field_map:  # the training rows' field map, its filter's heap reserved beyond the Kalman filter's
        from magfuse import fieldtrain

        lat, fmap = fieldtrain.survey_map(d, rows, board_budget(board), z.shape[1], len(d.anchor_ids), fset)
        ctx.reserve_bytes += field_reserve(lat.nx, lat.ny, lat.size)
        ctx.reserve_for = "the field map's filter"
        ctx.position_only = True
    model, info = methods.fit(method, ctx, z, d.xy[rows])
    report = {
        "survey": d.name,
        "protocol": plan.name,  # the split (the key keeps the bundle format's name)
        "protocol_description": plan.description,
        "train_points": int(len(rows)),
        "seed": seed,
        **info,
    }
    # The POSITION covariance: the error on training rows the model did not learn from (never test rows);
    # a baseline without a held-out part gives its training error.
    held = validation_residuals(model, z, d.xy[rows])
    res = held[1] if held is not None else model.predict(z) - d.xy[rows]
    c = np.cov(res.T) if len(res) > 2 else np.eye(2)
    report["error_cov_m2"] = [float(c[0, 0]), float(c[0, 1]), float(c[1, 1])]
    if len(plan.splits) == 1 and not plan.training_error:
        s = plan.splits[0]
        err = errors_m(model.predict(scaler.transform(x[s.test])), d.xy[s.test])
        report["test"] = metrics(err)
    # The node's tracking filter: its parameters from training data alone (magfuse.learn.tracks).
    from magfuse.learn.tracks import Head, fit_params

    b = bundle(d, fset, method, model, scaler, report)
    tz = txy = walks = tmag = None
    if tracks is not None:
        from magfuse.tracking import training_tracks

        tz, txy, walks, tmag = training_tracks(tracks, b, scaler, compass is not None)
    if compass is not None and getattr(model, "centroids", None) is not None:
        if cells_grid(model.centroids, getattr(model, "cell_m", None)) is None:
            raise UserError(
                "--compass feeds the node's tracking filter, and this cells model has none (its cells lie on "
                "no grid the node's filter takes): train it without --compass"
            )
    head = Head.of(model, report["error_cov_m2"])
    if fmap is not None:
        from magfuse import fieldtrain

        if getattr(model, "centroids", None) is not None:
            raise UserError(
                "--field-map is the position head's filter, and this model has the cells head: train it with a "
                "position method (mlp-lm) or without --field-map"
            )
        assert tracks is not None
        b["track"], report["track_fitted"] = fieldtrain.fit(
            model, b, scaler, fmap, report["error_cov_m2"], tracks
        )
    elif compass is None:
        b["track"], report["track_fitted"] = fit_params(head, z, d.xy[rows], held, tz, txy, walks)
    else:
        from magfuse import compasstrack as ct

        assert tz is not None and txy is not None and walks is not None and tmag is not None
        ref, still = compass.ref_rad, compass.still_ut
        p, v, how = ct.fit(head, z, d.xy[rows], held, tz, txy, walks, tmag, ref, still)
        b["track"] = {**p, "compass": ct.section(ref, v, still)}
        report["track_fitted"] = f"{how}; the compass's {compass.source}"
    # the same survey, method, seed and code give the same bytes: no wall or CPU time in the bundle (info
    # keeps them)
    return Trained(zero_times(b), model, scaler, info, rows)


# ----------------------------------------------------------------------------------------------- CLI


def add_survey_arguments(p, db_required: bool = True) -> None:
    """The arguments `train` and `evaluate` share: the survey, its split, the MLP sweep and the seed."""
    p.add_argument("--db", required=db_required, help="fingerprint store (SQLite)")
    p.add_argument("--survey", help="survey name (needed when the store holds several)")
    p.add_argument(
        "--split",
        default="grid-test",
        help="all-grid, every-second, grid-test (default), blocks[:SIZE[:FOLDS]], split:A:B",
    )
    p.add_argument(
        "--tile-origin",
        default="0,0",
        metavar="X,Y",
        help="where the blocks split's tiles start, metres (default 0,0)",
    )
    p.add_argument(
        "--fold-seed", type=int, help="seed dealing the blocks split's tiles to folds (default --seed)"
    )
    p.add_argument(
        "--hidden",
        default="1-100",
        help="MLP hidden sizes to sweep: sizes and LO-HI ranges, comma-separated, e.g. 2,5,10,20,40 "
        "(default 1-100)",
    )
    p.add_argument("--restarts", type=int, default=10, help="restarts per hidden size (default 10)")
    p.add_argument(
        "--check-tile",
        type=float,
        metavar="M",
        help="mlp-auto's check tiles, metres (default 1/16 of the site's size, at least 3 x the point spacing)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of splits and initial weights (default 0)")
    p.add_argument(
        "--not-heard",
        type=float,
        default=FLOOR_DBM,
        metavar="DBM",
        help=f"the RSSI input of an anchor not heard, written into the model for the board (default {FLOOR_DBM:g})",
    )
    p.add_argument(
        "--anchors",
        metavar="top:K",
        help="use only the K anchors heard in the most training rows (chosen on each fold's training rows; "
        "default all)",
    )


NOT_HEARD_RANGE = (-200.0, 0.0)  # the artifact's floor_dbm (docs/model-format.md)


def not_heard_of(args) -> float:
    """The --not-heard value, checked with one sentence before any data is read."""
    lo, hi = NOT_HEARD_RANGE
    if not lo <= args.not_heard <= hi:
        raise UserError(f"--not-heard takes a level from {lo:g} to {hi:g} dBm, not {args.not_heard!r}")
    return float(args.not_heard)


def plan_of(args, d: Dataset) -> SplitPlan:
    """The split the shared arguments name over the survey d."""
    try:
        x, y = (float(v) for v in args.tile_origin.split(","))
    except ValueError:
        raise UserError(f"--tile-origin takes X,Y in metres, e.g. 0,0, not {args.tile_origin!r}") from None
    if args.fold_seed is not None:
        checks.seed(args.fold_seed)
    return make_splits(args.split, d.kind, d.xy, d.location, d.split, args.seed, (x, y), args.fold_seed)


MAX_HIDDEN = 511  # the int8 format's widest layer (magfuse.export.MAX_LAYER_INPUTS)
MAX_RESTARTS = 1000


def sweep_of(args) -> Sweep:
    """The MLP sweep of the shared arguments, each checked with one sentence before any data is read."""
    checks.seed(args.seed)
    checks.whole("--restarts", args.restarts, 1, MAX_RESTARTS)
    sweep = Sweep.parse(args.hidden, args.restarts)
    if max(sweep.hidden) > MAX_HIDDEN:
        raise UserError(
            f"--hidden sizes must be at most {MAX_HIDDEN} (the int8 format's widest layer), not {args.hidden!r}"
        )
    tile = getattr(args, "check_tile", None)
    if tile is not None and not 0 < tile < 1e6:
        raise UserError(f"--check-tile takes a positive size in metres, not {tile!r}")
    sweep.check_tile = tile
    return sweep


def register(sub) -> None:
    p = sub.add_parser(
        "train",
        help="train a model on a survey and write its bundle (weights, scaling, report)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Examples:\n  magfuse train --db survey.sqlite --features rssi+bxbybz --out model.json\n"
        "  magfuse train --scans --db scans.sqlite --scan-features dbm --method kelm --out model.json",
    )
    add_survey_arguments(p)
    p.add_argument(
        "--features", help=f"one of {', '.join(FEATURE_SETS)} (default {DEFAULT_FEATURES}; not with --scans)"
    )
    p.add_argument(
        "--method",
        default="mlp-auto",
        help=f"the method: one of {', '.join(TRAINABLE)} (default mlp-auto: head and inputs chosen on "
        "held-out tiles of the training rows); with --scans any method of the registry",
    )
    p.add_argument(
        "--board",
        default=DEFAULT_BOARD,
        choices=sorted(PROFILES),
        help=f"board profile the model must fit (mlp-cells, mlp-auto; default {DEFAULT_BOARD})",
    )
    p.add_argument(
        "--tracks",
        type=Path,
        help="a CSV with t and track columns whose grid tracks tune the tracking filter",
    )
    p.add_argument(
        "--compass",
        action="store_true",
        help="fit the node's compass (odometry for a robot without wheel encoders, docs/tracking.md) from the "
        "survey and the training tracks of --tracks, whose rows need bx, by, bz and heading_deg; export ships it",
    )
    p.add_argument(
        "--compass-still",
        type=float,
        metavar="UT",
        help="with --compass: the field's change (uT) below which the robot is at rest, for a survey that keeps "
        "no magnetometer samples (default: from the survey's samples at rest)",
    )
    p.add_argument(
        "--field-map",
        action="store_true",
        help="fit the position head's field map for the node (docs/tracking.md) from the survey's training points "
        "and the training tracks of --tracks; export ships it (artifact version 10)",
    )
    p.add_argument("--out", required=True, type=Path, help="model bundle (JSON)")
    p.set_defaults(func=_train)  # magfuse.scantrain adds --scans and its options to this verb


def _train(args) -> int:
    args.features = args.features or DEFAULT_FEATURES
    parse_feature_set(args.features)
    if args.method not in TRAINABLE:
        raise UserError(
            f"--method: invalid choice for an anchor model: {args.method!r} (choose from {', '.join(TRAINABLE)}; "
            "every method of the registry trains on Wi-Fi scans, with --scans)"
        )
    sweep = sweep_of(args)
    k = anchors_option(args.anchors)
    not_heard = not_heard_of(args)
    compass_options(args)
    checks.output_file(args.out)
    d = replace(Dataset.from_store(args.db, args.survey), not_heard=not_heard)
    plan = plan_of(args, d)
    part = compass_of(args, d, plan) if args.compass else None
    t0 = time.perf_counter()
    t = train(
        d,
        args.features,
        args.method,
        plan,
        args.seed,
        sweep,
        args.board,
        args.tracks,
        k,
        part,
        args.field_map,
    )
    seconds = time.perf_counter() - t0
    save_bundle(args.out, t.bundle)
    test, info = t.bundle["report"].get("test"), t.info
    what = f"{args.method} (chose {info['chosen']} on {info['inputs']})" if "chosen" in info else args.method
    check = info.get("candidates_mae_m")
    arch = info.get("architecture") or f"hidden {info.get('hidden')}"
    print(
        f"trained {what} on {len(t.train_rows)} points of {d.name} ({args.features}; {arch}); "
        + (
            f"check MAE in held-out {info['check_tile_m']:.2f} m tiles: "
            + ", ".join(f"{k} {100 * v:.1f} cm" for k, v in check.items())
            + "; "
            if check
            else ""
        )
        + (f"test MAE {100 * test['mae']:.1f} cm on {test['n']} points; " if test else "")
        + f"{seconds:.0f} s; wrote {args.out}"
    )
    c = (t.bundle.get("track") or {}).get("compass")
    if c is not None:
        p = {k: v for k, v in t.bundle["track"].items() if k != "compass"}
        print(
            f"compass: reference {math.degrees(c['ref_rad']):.1f} deg, at rest below {c['still_ut']} uT, "
            f"{c['v_mps']} m/s (the training tracks' mean speed); the filter's {p} fitted with its "
            f"displacements on the training tracks; {part.source if part else ''}"
        )
    return 0


MAX_STILL_UT = 16.383  # the artifact's compass part holds still in nT as an i16 (docs/model-format.md)


def compass_options(args) -> None:
    """--compass and --compass-still, checked with one sentence before any data is read."""
    if args.compass_still is not None:
        if not args.compass:
            raise UserError("--compass-still applies to the compass: add --compass")
        if not 0 <= args.compass_still <= MAX_STILL_UT:
            raise UserError(
                f"--compass-still takes a field change from 0 to {MAX_STILL_UT} uT, not {args.compass_still!r}"
            )
    if args.compass and args.tracks is None:
        raise UserError(COMPASS_NEEDS_TRACKS)


def compass_of(args, d: Dataset, plan: SplitPlan):
    """The survey's part of the node's compass (magfuse.compasstrain.survey_part) over plan's training rows,
    from the store's survey with its raw samples."""
    from magfuse.compasstrain import survey_part
    from magfuse.store import Store

    rows = training_rows(plan, len(d.xy))
    with Store.open(args.db, create=False) as st:
        table = st.load_survey(d.name, samples=True)
    return survey_part(table, rows, args.compass_still)
