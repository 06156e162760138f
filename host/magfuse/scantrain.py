"""`magfuse train --scans`: a model of a building's Wi-Fi scans, fitted on a scan survey's training scans.

    magfuse train --scans --db survey.sqlite --scan-features dbm --aps all --method kelm --out model.json
    magfuse train --scans ipin2016 --method wknn --split split:m1:m2 --out model.json   # $MAGFUSE_DATASETS

On the training scans of the split (all scans when it has several folds) only: the APs (all heard, the K
most heard, or the K of highest permutation importance: magfuse.learn.apselect), the encoder of the feature
set (magfuse.learn.scanfeat), the min-max scaling, the floor classifier and each floor's model of the
method (magfuse.learn.floors), as magfuse.learn.scaneval fits one fold. The bundle (magfuse.learn.scanbundle,
docs/model-format.md) holds them; its report the split, the seed, what the fit did, the covariance of the
position error on training scans the model did not learn from (what serve answers with each position) and,
where the split has test scans, the test metrics and the floor accuracy.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import cast

import numpy as np

from magfuse.errors import UserError
from magfuse.features import MinMax
from magfuse.learn.apselect import choose
from magfuse.learn.budget import DEFAULT_BOARD
from magfuse.learn.floors import FloorPositioner
from magfuse.learn.metrics import errors_m, metrics
from magfuse.learn.registry import Sweep
from magfuse.learn.scan import ScanData
from magfuse.learn.scanbundle import fit_positioner, scan_bundle
from magfuse.learn.scanfeat import LABELS, SCAN_SETS, ScanEncoder, parse_scan_set
from magfuse.learn.splits import SplitPlan

DEFAULT_SET = "dbm"  # the best feature set of docs/scan.md's tables (five folds: svr on dBm leads RCI)
PFI_METHOD = "rf"  # as evaluate --scans (magfuse.scanreport)
NOT_ON_SCANS = {"pathloss_knn": "it needs the anchors' positions, which a building's APs do not give"}


@dataclass
class TrainedScans:
    bundle: dict
    model: FloorPositioner
    scaler: MinMax
    encoder: ScanEncoder
    train_rows: np.ndarray


def held_out_cov(
    loc: np.ndarray, seed: int, residuals: Callable[[np.ndarray, np.ndarray], np.ndarray]
) -> tuple[float, float, float]:
    """(cxx, cxy, cyy) m^2 of a model's error on one training location in five (chosen by seed) when fitted
    on the others: residuals(fit_mask, held_mask) gives the (M, 2) prediction errors on the held rows."""
    places = np.unique(loc)
    pick = np.random.default_rng(seed).choice(places, max(1, len(places) // 5), replace=False)
    held = np.isin(loc, pick)
    res = residuals(~held, held)
    c = np.cov(res.T) if len(res) > 2 else np.eye(2)
    return float(c[0, 0]), float(c[0, 1]), float(c[1, 1])


def train_scans(
    data: ScanData,
    fset: str,
    method: str,
    plan: SplitPlan,
    seed: int = 0,
    sweep: Sweep | None = None,
    board: str = DEFAULT_BOARD,
    selection: str = "all",
    not_heard: float | None = None,
) -> TrainedScans:
    """Fit method on fset of the plan's training scans (every scan when it has several folds) and build its
    bundle (magfuse.learn.scanbundle)."""
    from magfuse.learn.bundle import zero_times
    from magfuse.learn.ensemble import validation_residuals
    from magfuse.learn.scanfeat import NOT_HEARD

    parse_scan_set(fset)
    if method in NOT_ON_SCANS:
        raise UserError(f"{method} cannot position from Wi-Fi scans: {NOT_ON_SCANS[method]}")
    rows = plan.splits[0].train if len(plan.splits) == 1 else np.arange(len(data))
    train = data.rows(rows)
    keep = choose(train, selection, seed, PFI_METHOD, sweep)
    enc = ScanEncoder.fit(train, fset, keep, NOT_HEARD if not_heard is None else not_heard)
    x = enc.transform(train)
    scaler = MinMax.fit(x)
    z = scaler.transform(x)
    pos = fit_positioner(train, enc, scaler, method, seed, sweep, board)
    one = len(pos.models_) == 1
    model0 = next(iter(pos.models_.values()))
    held = validation_residuals(model0, z, train.xy) if one else None
    if held is not None:  # an MLP's own held-out training rows, as magfuse train's anchors
        c = np.cov(held[1].T) if len(held[1]) > 2 else np.eye(2)
        cov = (float(c[0, 0]), float(c[0, 1]), float(c[1, 1]))
    else:

        def residuals(fit, hold):
            part = fit_positioner(train.rows(np.flatnonzero(fit)), enc, scaler, method, seed, sweep, board)
            return part.predict(z[hold])[0] - train.xy[hold]

        cov = held_out_cov(train.location, seed, residuals)
    info = pos.infos_[int(train.floor[0])] if one else {str(f): i for f, i in pos.infos_.items()}
    report: dict = {
        "survey": data.name,
        "protocol": plan.name,
        "protocol_description": plan.description,
        "train_points": int(len(rows)),
        "seed": seed,
        "aps": selection,
        "floors": [int(f) for f in sorted(pos.models_)],
        **({"floor_models": info} if not one else info),
        "error_cov_m2": list(cov),
    }
    if len(plan.splits) == 1 and not plan.training_error and len(plan.splits[0].test):
        test = data.rows(plan.splits[0].test)
        xy, fl = pos.predict(scaler.transform(enc.transform(test)))
        report["test"] = metrics(errors_m(xy, test.xy))
        report["floor_accuracy"] = float(np.mean(fl == test.floor))
    b = scan_bundle(train, enc, scaler, pos, method, seed, report, selection)
    if one and hasattr(model0, "to_dict"):  # an MLP of one floor: its tracking filter, as for anchors
        from magfuse.learn.tracks import Head, fit_params

        b["track"], report["track_fitted"] = fit_params(Head.of(model0, cov), z, train.xy, held)
    return TrainedScans(zero_times(b), pos, scaler, enc, rows)


# ----------------------------------------------------------------------------------------------- CLI


def register(sub) -> None:
    """Add the scan options to the train verb (magfuse.train registers it): with --scans it trains here."""
    from magfuse.scanreport import scan_group

    p = sub.choices["train"]
    g = scan_group(p, "train on")
    g.add_argument(
        "--scan-features",
        help=f"with --scans: one of {', '.join(SCAN_SETS)} (default {DEFAULT_SET})",
    )
    g.add_argument(
        "--aps",
        help="with --scans: all (every AP heard in training, the default), top:K (the K most heard) or "
        "pfi:K (the K of highest permutation importance), chosen on the training scans",
    )
    anchors = p.get_default("func")
    p.set_defaults(func=lambda args: _dispatch(args, anchors))


def _dispatch(args, anchors) -> int:
    if args.scans:
        return _train_scans(args)
    if args.scan_features is not None or args.aps is not None:
        raise UserError("--scan-features and --aps apply to a scan survey: add --scans")
    return anchors(args)


def _train_scans(args) -> int:
    """`magfuse train --scans`: every option checked, the scans read, then fitted, written, summarised."""
    import time

    from magfuse.checks import output_file
    from magfuse.learn import methods
    from magfuse.learn.apselect import selection_option
    from magfuse.learn.bundle import save_bundle
    from magfuse.learn.dataset import Dataset
    from magfuse.scanreport import check_k, load_scans
    from magfuse.train import not_heard_of, plan_of, sweep_of

    if args.field_map:
        raise UserError("a scan model cannot match the field map: its fixes read no magnetic field")
    if args.features is not None or args.anchors is not None or args.tracks is not None or args.compass:
        raise UserError(
            "train --scans takes --scan-features and --aps, not --features, --anchors, --tracks or --compass"
        )
    fset = DEFAULT_SET if args.scan_features is None else args.scan_features
    parse_scan_set(fset)
    selection = "all" if args.aps is None else args.aps
    selection_option(selection)
    sweep, not_heard = sweep_of(args), not_heard_of(args)
    if args.method not in methods.names():
        raise UserError(f"--method: unknown method {args.method!r}; known: {', '.join(methods.names())}")
    if args.method in NOT_ON_SCANS:
        raise UserError(
            f"--method {args.method} cannot position from Wi-Fi scans: {NOT_ON_SCANS[args.method]}"
        )
    output_file(args.out)
    data = load_scans(args)
    check_k(data, [selection])
    plan = plan_of(args, cast(Dataset, data))  # reads only kind, xy, location and split, as ScanData has
    t0 = time.perf_counter()
    t = train_scans(data, fset, args.method, plan, args.seed, sweep, args.board, selection, not_heard)
    seconds = time.perf_counter() - t0
    save_bundle(args.out, t.bundle)
    rep = t.bundle["report"]
    test = rep.get("test")
    floors = len(rep["floors"])
    print(
        f"trained {args.method} on {len(t.train_rows)} scans of {data.name} ({LABELS[fset]} over "
        f"{len(t.encoder.bssids)} APs, {selection}; {floors} floor{'s' if floors > 1 else ''}); "
        + (f"test MAE {100 * test['mae']:.1f} cm on {test['n']} scans; " if test else "")
        + (f"floor accuracy {100 * rep['floor_accuracy']:.1f} %; " if test and floors > 1 else "")
        + f"{seconds:.0f} s; wrote {args.out}"
    )
    return 0
