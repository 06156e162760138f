"""`magfuse evaluate --model model.json --tracks walks.csv`: a trained model on test tracks, per fix and
through the node's tracking filter (the trajectory protocol), and the tracks a training run tunes it on.

    magfuse evaluate --model model.json --tracks walks.csv --out out/tracks
    magfuse train --db survey.sqlite --tracks walks.csv --out model.json   # its grid tracks tune the filter
    magfuse train --db survey.sqlite --tracks walks.csv --compass --out model.json   # and fit the compass

walks.csv is a generic fingerprint CSV with t and track columns (docs/datasets.md): the rows of kind test on
a track are the test tracks, those of kind grid the training tracks. The filter's parameters are the
bundle's "track" (fitted at `magfuse train`, magfuse.learn.tracks.fit_params); nothing is tuned on the test
tracks. Printed: per-fix and filtered mean, median, p90 and max per track and pooled; with --out also
tracks.png (the CDFs, the error over time), tracks.txt and tracks.json.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from magfuse.atomic import atomic_write
from magfuse.errors import UserError
from magfuse.learn import tracks as tk
from magfuse.learn.dataset import Dataset


def read(path: Path) -> tuple[Dataset, tk.Tracks]:
    """A generic CSV with tracks as a Dataset (rows in the file's order) and its Tracks."""
    d, tr, _ = read_with_headings(path)
    return d, tr


def read_with_headings(path: Path) -> tuple[Dataset, tk.Tracks, np.ndarray]:
    """read(), and each row's heading_deg (NaN where none)."""
    from magfuse.datasets import generic

    data, tracks = generic.read_tracks(path)
    if not tracks:
        raise UserError(f"{path} has no rows on a track (it needs t and track columns)")
    kinds: dict[str, set] = {}
    for p in data.points:
        if p.seq in tracks:
            kinds.setdefault(tracks[p.seq][0], set()).add(p.kind)
    mixed = sorted(name for name, k in kinds.items() if len(k) > 1)
    if mixed:
        raise UserError(
            f"{path}: track '{mixed[0]}' has both grid and test rows; a track is for training or for test, "
            "never split between them"
        )
    heading = np.array([np.nan if p.heading_deg is None else p.heading_deg for p in data.points], dtype=float)
    return dataset_of(data), tk.Tracks.from_map([p.seq for p in data.points], tracks), heading


def dataset_of(imported) -> Dataset:
    """A Dataset of a dataset reader's Imported (magfuse.datasets), one row per point, in its order."""
    ids = [a["id"] for a in imported.anchors]
    col = {a: j for j, a in enumerate(ids)}
    pts = imported.points
    rssi = np.full((len(pts), len(ids)), np.nan)
    for i, p in enumerate(pts):
        for r in p.rssi:
            if r.mean_dbm is not None:
                rssi[i, col[r.anchor_id]] = r.mean_dbm
    has_mag = [p.mag is not None and p.mag.mean_ut is not None for p in pts]
    mag = None
    if any(has_mag):
        mag = np.array([p.mag.mean_ut if ok else (np.nan,) * 3 for p, ok in zip(pts, has_mag, strict=True)])
    return Dataset(
        str(imported.meta.get("site") or imported.meta.get("plan_name") or "tracks"),
        np.array([(p.x, p.y) for p in pts], dtype=float).reshape(-1, 2),
        np.array([p.kind for p in pts]),
        np.array([p.location if p.location is not None else f"p{p.seq}" for p in pts]),
        rssi,
        mag,
        tuple(ids),
        split=np.array([p.split or "" for p in pts]),
    )


def scaled(b: dict, scaler, d: Dataset, source) -> np.ndarray:
    """The scaled inputs of d for bundle b, refused with one sentence when its anchors are another's."""
    if tuple(b["anchor_ids"]) != d.anchor_ids:
        raise UserError(f"the model is for anchors {b['anchor_ids']}, {source} has {list(d.anchor_ids)}")
    return scaler.transform(d.features(b["feature_set"]))


def evaluate_cli(args) -> int:
    """evaluate --model M --tracks CSV [--out DIR]."""
    from magfuse.learn.bundle import load_bundle

    if not args.model:
        raise UserError("--tracks evaluates a trained model: give it with --model model.json")
    b, model, scaler = load_bundle(args.model)
    d, tr, heading = read_with_headings(args.tracks)
    z = scaled(b, scaler, d, args.tracks)
    test = np.flatnonzero((d.kind == "test") & (tr.label != ""))
    if not len(test):
        raise UserError(f"{args.tracks} has no test rows on a track (kind test, a track label)")
    head = tk.Head.of(model, b["report"]["error_cov_m2"])
    odo, fed = compass_odometry(b, d, tr, heading, test, args.tracks)
    ev = tk.evaluate(
        head, b.get("track"), z, d.xy, tr, test, odo=odo, name=f"{len(tr.groups(test))} test tracks"
    )
    lines = [
        tk.table(
            [ev],
            f"{args.tracks}: model {args.model} ({b['method']}, {b['feature_set']}); the node's "
            f"{'grid' if head.spec is not None else 'Kalman'} filter with the bundle's parameters "
            f"{b.get('track') or 'defaults'}{fed}; per-fix / filtered [cm]",
        ),
        f"{'track':34} {'fixes':>6} {'per-fix mean':>12} {'filtered mean':>13} {'per-fix p90':>11} "
        f"{'filtered p90':>12}",
    ]
    for t in ev.tracks:
        a, f = t["per_fix"], t["filtered"]
        lines.append(
            f"{t['track'][:34]:34} {t['n']:6d} {100 * a['mae']:12.1f} {100 * f['mae']:13.1f} "
            f"{100 * a['p90']:11.1f} {100 * f['p90']:12.1f}"
        )
    lines.append(tk.flags_summary(ev))
    text = "\n".join(lines)
    print(text)
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        tk.plot(ev, args.out / "tracks.png", f"{args.tracks.name}: per fix and filtered")
        with atomic_write(args.out / "tracks.txt") as f:
            f.write(text + "\n")
        with atomic_write(args.out / "tracks.json") as f:
            f.write(
                json.dumps({"per_fix": ev.per_fix, "filtered": ev.filtered, "tracks": ev.tracks}, indent=1)
            )
    return 0


def compass_odometry(b: dict, d: Dataset, tr: tk.Tracks, heading, rows, source) -> tuple:
    """(the displacement the node's compass gives each row, as evaluate's odo, or None; what the title
    says of it) for a bundle with the compass's part (its track["compass"]), from the rows' field and
    heading (magfuse.compasstrain.sensor_field), as the node feeds its filter without SET_ODOMETRY."""
    c = (b.get("track") or {}).get("compass")
    if c is None:
        return None, ""
    from magfuse import compasstrack as ct
    from magfuse.compasstrain import sensor_field

    mag = sensor_field(d.mag, heading, rows, source, "test")
    odo = ct.displacements(mag, tr.only(rows), float(c["ref_rad"]), float(c["v_mps"]), float(c["still_ut"]))
    return odo, ", fed its compass's displacement (no odometry)"


def training_tracks(
    path: Path, b: dict, scaler, compass: bool = False
) -> tuple[np.ndarray, np.ndarray, tk.Tracks, np.ndarray | None]:
    """(scaled inputs, truth, Tracks of the grid rows, their calibrated sensor-frame field or None) of a
    tracks CSV for fit_params at `magfuse train`; the field (magfuse.compasstrain.sensor_field) with
    compass, for the compass's fit."""
    d, tr, heading = read_with_headings(path)
    z = scaled(b, scaler, d, path)
    grid = np.flatnonzero((d.kind == "grid") & (tr.label != ""))
    if not len(grid):
        raise UserError(f"{path} has no training rows on a track (kind grid, a track label)")
    mag = None
    if compass:
        from magfuse.compasstrain import sensor_field

        mag = sensor_field(d.mag, heading, grid, path)
    return z, d.xy, tr.only(grid), mag
