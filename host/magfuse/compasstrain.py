"""What `magfuse train --tracks walks.csv --compass` fits the node's compass from (magfuse.compasstrack):
the survey's field direction in the plan frame and its spread at rest, from the fingerprint store; the
training tracks' calibrated field in the sensor frame, from the tracks CSV.

    part = compasstrain.survey_part(store_table, rows)            # ref and still from the training points
    mag = compasstrain.sensor_field(field_plan_ut, heading_deg, rows, "walks.csv")

The frames (docs/tracking.md, "Without odometry: the node's compass"; docs/datasets.md, "Tracks"):

- a survey point collected by a calibrated node given the robot's heading holds the field in the plan frame
  (the store's `world_frame`); one collected by a calibrated node without a heading holds it in the sensor
  frame, turned into the plan frame here by the point's plan heading (refused where it has none); a node's
  raw, uncalibrated field is refused (its direction carries the robot's own iron); an imported point (a
  phone or the generic CSV: no gain code) is taken as the calibrated field in the plan frame;
- `still` from the raw samples the store keeps of the training points (each measured at rest: Store
  .load_survey(samples=True), mag_counts), or the value the user gives (--compass-still) where the survey
  keeps none (an imported or a binned drive survey): never made up;
- a tracks CSV's `bx, by, bz` are the calibrated field in the plan frame (what the model takes) and its
  `heading_deg` the heading that turned it there; the sensor-frame field the node's compass reads is that
  field turned back by the heading. A training track row without either is refused.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from magfuse import compasstrack as ct
from magfuse.errors import UserError
from magfuse.fw import hmc5883l


@dataclass(frozen=True)
class SurveyPart:
    """The compass's parameters the survey gives, and what they came from (for the report)."""

    ref_rad: float
    still_ut: float
    source: str


def plan_field(t, rows: np.ndarray) -> np.ndarray:
    """(len(rows), 3) uT: the field of the store survey t's rows (each with a field) in the plan frame."""
    raw = rows[~t.mag_calibrated[rows] & (t.mag_gain[rows] >= 0)]
    if len(raw):
        raise UserError(
            f"--compass needs a calibrated field, and {len(raw)} of survey {t.name}'s training points hold the "
            "node's raw one: calibrate the node (magfuse calibrate) and survey again"
        )
    turn = t.mag_calibrated[rows] & ~t.mag_world_frame[rows]  # the node's sensor frame at the plan heading
    h = t.heading_deg[rows]
    lost = rows[turn & np.isnan(h)]
    if len(lost):
        raise UserError(
            f"--compass needs the survey's field in the plan frame, and survey {t.name}'s point {t.seq[lost[0]]} "
            "holds it in the sensor frame without a heading to turn it by"
        )
    m = t.mag_ut[rows]
    return np.where(turn[:, None], _turned(m, np.radians(np.nan_to_num(h))), m)


def survey_part(t, rows, still_ut: float | None = None) -> SurveyPart:
    """ref (the circular mean of the training points' horizontal field direction in the plan frame) and
    still (compasstrack.still_ut of their raw samples at rest, or still_ut where given) of the store survey
    t (a SurveyTable loaded with samples=True), over its training rows."""
    rows = np.asarray(rows, dtype=np.int64)
    rows = rows[t.has_mag[rows]]
    if not len(rows):
        raise UserError(
            f"--compass needs the survey's magnetic field, and survey {t.name}'s training points have none"
        )
    ref = ct.reference_rad(plan_field(t, rows))
    where = f"the field of survey {t.name}'s {len(rows)} training points in the plan frame"
    if still_ut is not None:
        return SurveyPart(ref, float(still_ut), f"ref from {where}, still as given (--compass-still)")
    counts = t.mag_counts[rows] if t.mag_counts is not None else np.zeros((len(rows), 0, 3))
    kept = np.isfinite(counts).all(axis=2).sum(axis=1) >= 2
    if not kept.any():
        raise UserError(
            f"--compass needs the field's spread at rest, and survey {t.name} keeps no magnetometer samples of "
            "its training points (an imported or drive survey): give it with --compass-still UT"
        )
    # every sample in uT at its point's gain (NaN: padding or an overflowed axis)
    ut = np.stack([_ut(c, int(g)) for c, g in zip(counts[kept], t.mag_gain[rows][kept], strict=True)])
    still = ct.still_ut(ut)
    return SurveyPart(
        ref, still, f"ref from {where}, still from the raw samples of {int(kept.sum())} of them (at rest)"
    )


def sensor_field(field_plan_ut, heading_deg, rows, source, kind: str = "grid") -> np.ndarray:
    """(N, 3) uT: the tracks CSV's field turned back into the sensor frame by its heading_deg on the rows
    (its track rows of that kind), NaN elsewhere; one sentence where a row has no field or no heading."""
    n = len(heading_deg)
    f = np.full((n, 3), np.nan) if field_plan_ut is None else np.asarray(field_plan_ut, dtype=float)
    h = np.asarray(heading_deg, dtype=float)
    bad = [int(i) for i in rows if not (np.isfinite(f[i]).all() and np.isfinite(h[i]))]
    if bad:
        raise UserError(
            f"the compass needs the tracks' field and heading, and {source} has {len(bad)} rows of kind {kind} "
            "on a track without bx, by, bz or heading_deg (docs/datasets.md, Tracks)"
        )
    out = np.full((n, 3), np.nan)
    out[rows] = _turned(f[rows], -np.radians(h[rows]))
    return out


def _turned(m: np.ndarray, angle_rad) -> np.ndarray:
    """Vectors (N, 3) turned anticlockwise about z by angle_rad: a level sensor's field at heading h into the
    plan frame (angle h), as the node's world-frame mode turns it (firmware/lib/sampling.py), and back (-h)."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.stack([c * m[..., 0] - s * m[..., 1], s * m[..., 0] + c * m[..., 1], m[..., 2]], axis=-1)


def _ut(counts: np.ndarray, gain_code: int) -> np.ndarray:
    """A point's samples (S, 3) in counts at its gain code, in uT; NaN (padding) and overflowed axes NaN."""
    c = np.asarray(counts, dtype=float)
    ut = c / hmc5883l.GAIN_LSB_PER_GAUSS[gain_code] * hmc5883l.UT_PER_GAUSS
    return np.where(np.isnan(c) | (c == hmc5883l.OVERFLOW), np.nan, ut)
