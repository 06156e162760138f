"""Tracking without odometry, helped by the node's own compass: the displacement between fixes taken as the
training tracks' mean speed along the compass heading, fed to the node's filters as their odometry.

    ref = compasstrack.reference_rad(field_plan_ut)                 # the plan's field direction, from the survey
    h = compasstrack.heading_rad(mag_sensor_ut, ref)                # each fix's compass heading (for reports)
    still = compasstrack.still_ut(survey_samples_ut)                # the field's change of a robot at rest
    odo = compasstrack.displacements(mag_sensor_ut, tracks, ref, v, still)   # (N, 2) m, evaluate(odo=...)'s
    params, v, how = compasstrack.fit(head, z, y, held, train_z, train_xy, train_tracks, train_mag, ref, still)

A robot without wheel odometry still drives forward along its heading, and the node's magnetometer gives
that heading: the calibrated field's horizontal direction in the sensor frame against the plan's field
direction, which the survey (its field in the plan frame) gives as one angle. This is not odometry (no
encoder, no gyro): the node's own sensor, and the speed is not measured but assumed, the training tracks'
mean. The displacement is the node's own integers (firmware/lib/trackcompass.py, magfuse.fw.trackcompass);
the filters are the node's (magfuse.track), which take it as they take SET_ODOMETRY, with an error per
metre (odo_sigma_frac) chosen on the training tracks with q and the temperature (magfuse.learn.tracks
.fit_params with the training tracks' compass displacements). Tuning nothing on test tracks: the reference
comes from the survey, the speed and every filter parameter from the training tracks.

What this assumes, and the simulated robot does: the robot drives forward (its heading is its direction of
travel, up to the slip of a turn) at a roughly steady speed when it moves. A robot at rest is told apart by
its field: where the calibrated field has changed by less than `still` since the previous fix, the
displacement is 0; `still` is STILL_SIGMAS times the spread of that change for a robot at rest, from the
survey's points (each one's samples taken at rest: still_ut). A robot reversing or driving sideways is
moved forward all the same (docs/tracking.md).
"""

from __future__ import annotations

import math

import numpy as np

from magfuse import track
from magfuse.fw import trackcompass
from magfuse.fw.hmc5883l import NT_PER_GAUSS, UT_PER_GAUSS
from magfuse.learn import tracks as tk

STILL_SIGMAS = 2.8  # the chi distribution of 3 degrees of freedom's 95th percentile
# the displacement's error per metre, tried on training tracks
ODO_SIGMA_FRACS = (0.05, 0.1, 0.2, 0.35, 0.5, 0.7, 1.0)
Q_STEPS = (0.25, 1.0, 4.0)  # x the q fit_params chose, tried with each


def wrap(a):
    """Angles (rad) into (-pi, pi]."""
    return np.angle(np.exp(1j * np.asarray(a, dtype=float)))


def reference_rad(field_plan_ut: np.ndarray) -> float:
    """The direction (rad, anticlockwise from the plan's +x) of the horizontal field over surveyed points
    whose field is in the plan frame (N, 3): the circular mean of each point's direction."""
    f = np.asarray(field_plan_ut, dtype=float)
    return float(np.angle(np.mean(np.exp(1j * np.arctan2(f[:, 1], f[:, 0])))))


def heading_rad(mag_sensor_ut: np.ndarray, ref_rad: float) -> np.ndarray:
    """The compass heading (rad, anticlockwise from the plan's +x) of calibrated sensor-frame fields (N, 3)
    of a level robot: the field's direction in the plan (ref_rad) less its direction in the sensor frame."""
    m = np.asarray(mag_sensor_ut, dtype=float)
    return wrap(ref_rad - np.arctan2(m[:, 1], m[:, 0]))


def still_ut(samples_ut: np.ndarray) -> float:
    """The field's change (uT) between two fixes below which a robot is taken to stand still: STILL_SIGMAS
    times the spread of the difference of two windows' means at rest, sigma sqrt(2 / n) per axis, sigma
    the rms spread of the samples (N, n, 3) of points surveyed at rest (NaN: an overflowed sample)."""
    s = np.asarray(samples_ut, dtype=float)
    sigma = float(np.sqrt(np.nanmean(np.nanvar(s, axis=1, ddof=1))))
    return STILL_SIGMAS * sigma * math.sqrt(2.0 / s.shape[1])


def integers(ref_rad: float, v_mps: float, still: float = 0.0) -> tuple[int, int, int, int]:
    """trackcompass.Compass's arguments: cos and sin of the reference in Q14, the speed in mm/s, the
    still threshold (uT) in nT."""
    one = trackcompass.ONE
    return (
        round(math.cos(ref_rad) * one),
        round(math.sin(ref_rad) * one),
        round(v_mps * 1000),
        round(still * 1000),
    )


def section(ref_rad: float, v_mps: float, still: float) -> dict:
    """The bundle's track["compass"] (the artifact's compass part, docs/model-format.md, "Tracking"): the
    plan's field direction, the speed and the still threshold (uT), as export turns them into integers."""
    return {
        "ref_rad": round(float(ref_rad), 6),
        "v_mps": round(float(v_mps), 4),
        "still_ut": round(float(still), 4),
    }


def displacements(
    mag_sensor_ut: np.ndarray, tracks: tk.Tracks, ref_rad: float, v_mps: float, still: float = 0.0
) -> np.ndarray:
    """(N, 2) m: each row's displacement since its track's previous row, v_mps times the interval along the
    row's compass heading, 0 where the field changed by less than still (uT) since that row, in the node's
    integers (its field in nT, as the node's statistics give it); 0 for a track's first row and a row on no
    track."""
    c = trackcompass.Compass(*integers(ref_rad, v_mps, still))
    nt = np.round(np.asarray(mag_sensor_ut, dtype=float) * (NT_PER_GAUSS / UT_PER_GAUSS))
    ms = np.round(1000 * np.asarray(tracks.t_s, dtype=float))
    out = np.zeros((len(nt), 2))
    for _, r in tracks.groups():
        c.reset()
        for i, b in enumerate(r):
            if np.isfinite(nt[b]).all():
                c.run(int(nt[b, 0]), int(nt[b, 1]), int(nt[b, 2]), int(ms[b] - ms[r[i - 1]]) if i else 0)
                out[b] = (c.out[0] / 1000, c.out[1] / 1000) if i else (0.0, 0.0)
    return out


def mean_speed(xy: np.ndarray, tracks: tk.Tracks) -> float:
    """The mean speed (m/s) along the tracks: their length over their duration."""
    dist = dur = 0.0
    for _, r in tracks.groups():
        dist += float(np.hypot(*np.diff(xy[r], axis=0).T).sum())
        dur += float(tracks.t_s[r[-1]] - tracks.t_s[r[0]])
    return dist / dur if dur > 0 else 0.0


def fit(
    head: tk.Head,
    z: np.ndarray,
    y: np.ndarray,
    held,
    train_z: np.ndarray,
    train_xy: np.ndarray,
    train_tracks: tk.Tracks,
    train_mag: np.ndarray,
    ref_rad: float,
    still: float = 0.0,
    v_mps: float | None = None,
) -> tuple[dict, float, str]:
    """(the filter's parameters, the speed v_mps, how) from the training tracks alone: v their mean speed
    (or v_mps, that of other training tracks: the walks whose kidnapped copies are among these); q and the temperature as fit_params chooses them with the training tracks' compass displacements as
    their odometry; then odo_sigma_frac in ODO_SIGMA_FRACS and q x Q_STEPS of that one, the pair with the
    lowest mean filtered error on the training tracks among those whose filtered p90 there is no worse than
    the fixes' (of all where none is)."""
    v = mean_speed(train_xy, train_tracks) if v_mps is None else float(v_mps)
    odo = displacements(train_mag, train_tracks, ref_rad, v, still)
    first, _ = tk.fit_params(head, z, y, held, train_z, train_xy, train_tracks, odo)
    q = float(first.get("q", track.DEFAULTS[2]))
    tried = []
    for sf in ODO_SIGMA_FRACS:
        for qf in Q_STEPS:
            p = {**first, "odo_sigma_frac": sf, "q": q * qf}
            ev = tk.evaluate(head, p, train_z, train_xy, train_tracks, odo=odo)
            tried.append((ev.filtered["p90"] > ev.per_fix["p90"], ev.filtered["mae"], len(tried), p))
    how = (
        f"the compass's displacement at the training tracks' mean speed {v:.3f} m/s; q, the temperature and "
        "odo_sigma_frac chosen on the training tracks"
    )
    return min(tried)[3], v, how
