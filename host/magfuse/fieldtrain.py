"""`magfuse train --tracks walks.csv --field-map`: the position head's field map for the node (artifact
version 10), fitted from training data only.

    lat, fmap = survey_map(d, rows, budget_bytes, n_in, n_anchors, fset)  # the lattice the board holds
    reserve = budget.field_reserve(lat.nx, lat.ny, lat.size)   # its filter's heap beyond the Kalman's
    track, how = fit(model, b, scaler, fmap, cov, walks_csv)   # the bundle's track, with track["field"]

The lattice: squares within REACH_M (the survey grid's spacing) of a training row (the floor the survey
reached), of the finest side in H_CHOICES whose filter leaves the model at least a quarter of the board's
model budget (MODEL_SHARE): 0.2 m is the survey grid's own spacing (tracking.md measured 0.1 m no better);
a larger floor takes a coarser one (docs/tracking.md, "Matching the field map"). The map: the training
rows' field (the store's, in the plan frame) linear between them (magfuse.fieldmatch.FieldMap). The
parameters (fieldmatch.fit): the field's sigma from the training tracks' field against the map at their
positions, v_max from their speeds, the temperature, q and the field's temperature chosen on them (with their
odometry where the walks carry it, odo_dx and odo_dy: for a robot that sends SET_ODOMETRY); each
training track's horizontal field is dropped after a turn of more than trackfield.TURN_DEG in its
heading_deg (the node's turn rule). Nothing of a test row or a test track is read.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from magfuse import fieldmatch as fm
from magfuse.errors import UserError

H_CHOICES = (0.2, 0.3, 0.4)  # the lattice's side, m, finest first
REACH_M = 0.2  # a square is on the floor within this of a training row (the survey grid's spacing)
MODEL_SHARE = 0.25  # the least share of the model budget the field filter leaves the model
FIELD_NEEDS_TRACKS = "--field-map is fitted on training tracks: give them with --tracks walks.csv"


def survey_map(
    d, rows, budget_bytes: int, n_in: int, n_anchors: int, fset: str
) -> tuple[fm.Lattice, fm.FieldMap]:
    """The lattice (lattice()) and map of the survey's training rows (a Dataset and its row indices);
    UserError for a survey without a field."""
    mag = None if d.mag is None else np.asarray(d.mag, dtype=float)[rows]
    if mag is None or not len(mag) or np.isnan(mag).any():
        raise UserError(
            "--field-map needs the survey's field at every training point, and this survey has none"
        )
    lat = lattice(d.xy[rows], budget_bytes, n_in, n_anchors, fset)
    return lat, fm.FieldMap.from_survey(lat, d.xy[rows], mag)


def lattice(xy, budget_bytes: int, n_in: int, n_anchors: int, fset: str) -> fm.Lattice:
    """The field filter's lattice over the floor of the points xy: the finest of H_CHOICES the node's filter
    takes (trackfield.SIDE_MAX, SQUARES_MAX) whose heap (heap()) leaves a position model of these inputs
    at least MODEL_SHARE of the board's model budget. UserError, one sentence, where none does."""
    from magfuse.fw import trackfield

    lat = None
    for h in H_CHOICES:
        lat = fm.Lattice.around(xy, h, REACH_M)
        need, least = heap(lat, n_in, n_anchors, fset)
        if lat.node_takes() and budget_bytes - need >= max(least, MODEL_SHARE * budget_bytes):
            return lat
    assert lat is not None
    if not lat.node_takes():
        raise UserError(
            f"the survey's floor is a {lat.nx} x {lat.ny} lattice of {lat.h:g} m, larger than the node's "
            f"field filter takes (at most {trackfield.SIDE_MAX} squares a side, {trackfield.SQUARES_MAX} in all)"
        )
    raise UserError(
        f"the field map's filter on a {lat.nx} x {lat.ny} lattice of {lat.h:g} m (the coarsest it takes) holds "
        f"{need} bytes of heap, and the board's model budget is {budget_bytes} bytes: it leaves a model less "
        f"than a quarter of it"
    )


def heap(lat: fm.Lattice, n_in: int, n_anchors: int, fset: str) -> tuple[int, int]:
    """(the field filter's heap with its map, trackheap.field_bytes; the smallest position model of these
    inputs, one hidden neuron: its int8 artifact's resident bytes with the Kalman filter they count)."""
    from magfuse.fw import mlpq, trackheap

    least = mlpq.resident_bytes(n_in, 1, mlpq.HEAD_POSITION, 2, n_anchors=n_anchors, name_len=len(fset))
    return trackheap.field_bytes(lat.nx, lat.ny, lat.size), least


def fit(model, b: dict, scaler, fmap: fm.FieldMap, cov, walks: Path) -> tuple[dict, str]:
    """(the bundle's track: the field filter's parameters and track["field"], how they were fitted) from the
    training tracks of walks (kind grid, on a track) through the trained position model."""
    from magfuse.datasets import generic
    from magfuse.tracking import read_with_headings, training_tracks

    tz, txy, tracks, _ = training_tracks(walks, b, scaler)
    td, _, heading = read_with_headings(walks)
    field = _turns_dropped(np.asarray(td.mag, dtype=float), heading, tracks)
    fixes = fm.Fixes.position(model.predict(tz), tuple(cov))
    odo = generic.read_odometry(walks)
    rows = np.concatenate([r for _, r in tracks.groups()])
    if odo is not None and np.isnan(odo[rows]).any():
        raise UserError(
            f"{walks} has odometry (odo_dx, odo_dy) on some training rows and not on others: the field map's "
            "filter is fitted for a robot that sends it or for one that does not"
        )
    best, _, how = fm.fit(fmap, fixes, field, txy, tracks, odo)
    how += "; with the training walks' odometry (odo_dx, odo_dy)" if odo is not None else "; no odometry"
    p = {
        "temperature": best.temperature,
        "v_max_mps": best.v_max_mps,
        "q": best.q,
        "gate": best.gate,
        "odo_sigma_frac": best.odo_sigma_frac,
        "reinit_after": best.reinit_after,
    }
    return {**p, "field": fm.section(fmap, best)}, f"field map: {how}"


def _turns_dropped(field: np.ndarray, heading_deg: np.ndarray, tracks) -> np.ndarray:
    """The training tracks' field with Bx, By NaN where the heading turned by more than TURN_DEG since the
    track's previous row, or is not known (the node's turn rule, trackfield.FieldFilter.turned)."""
    from magfuse.fw import trackfield

    out = field.copy()
    for _, r in tracks.groups():
        h = heading_deg[r]
        turn = np.abs((np.diff(h) + 180.0) % 360.0 - 180.0)
        drop = np.r_[True, ~(turn <= trackfield.TURN_DEG)] | np.isnan(h)
        out[r[drop], :2] = np.nan
    return out
