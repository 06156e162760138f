#!/usr/bin/env python3
"""Tracking: the node's filter (its numpy twin, magfuse.track) against the single-shot fixes, on robot
trajectories through the simulated lab and room, a kidnapped robot, and the real rtt6 walks.

Simulated (world seed 0, magfuse.sim.trajectory): the model the demo deploys, mlp-auto, as the reference
models in models/ hold it (trained on the paper survey of world seed 0, the room on its every-second half;
lab: rssi+bxbybz, room: rssi+bxy_bz; in both mlp-auto chose the position head: the Kalman filter). Test: TEST_TRACKS random walks
around the obstacles (trajectory seeds 100..), 60 s each at a 0.5 m/s cruise (braking to 0.2 m/s for
turns), driven 9 h after the survey began (after the grid and the test points, so on the radio's drift as a
deployment sees it), the node positioning at 2 Hz, each window's samples taken along the path
(trajectory.render_fixes); the field rotated into the plan frame with the robot's heading plus 1 degree rms
of error (the scenario's heading scatter), as the node does with SET_HEADING. Training tracks for the
filter's parameters: TRAIN_TRACKS other walks (seeds 1000..) during the survey (hours 1..7), never a test
track; magfuse.learn.tracks.fit_params says how each parameter is set. Odometry: wheel encoders with a 2 %
scale error, 2 deg/min heading drift and 1 % / 0.2 deg noise (trajectory.Odometry), dead-reckoned from the
track's true start pose into plan-frame displacements between fixes, as the robot would send them
(SET_ODOMETRY). Kidnapped robot: each test walk, the robot lifted at 30 s and put down 5 m away without
odometry (3 m in the room: few of its places have a drivable point 5 m away); fixes to recover = fixes after the put-down until the filtered error is below 1 m (lab) / 0.8 m
(room) for three fixes in a row. Bound: what averaging these fixes can give at best (each fix's error
averaged with those of the previous 8 or 40 fixes of its track, as with perfect odometry; and each track's
mean error, its bias), printed beside the filter's figures (bound()).

lab-cells, room-cells: that scenario's walks, kidnaps and training walks as above, with mlp-cells trained
here as tools/build_models.py trains the reference model (the paper survey's training rows, seed 0, sized to
the board's model budget with its grid filter): the grid filter's figures beside the reference model's.
The filter's parameters are fitted on the model's training rows (the room's: its every-second half) and the
training walks, never on the test half or the test walks.

compass (rows added to lab, lab-cells and room): the same test walks without odometry, the filter fed the
compass's displacement instead (magfuse.compasstrack, firmware/lib/trackcompass.py): the training walks' mean
speed along each fix's compass heading, the heading the fix's calibrated sensor-frame field (the robot's true
iron removed, as a calibrated node has it) against the survey's field direction in the plan; the filter's
q, temperature and odo_sigma_frac chosen on the training walks; the compass's error against the robot's
heading and the direction of travel printed first, and the same filter fed the true heading's displacement
beside it (a perfect compass).

fieldmatch (rows added to lab, lab-cells, room and room-cells): matching the survey's magnetic map along the
track (magfuse.fieldmatch, the host prototype): the same test walks through a grid filter over
a 0.1 m lattice of the scenario's reachable floor (the squares within a grid step of its survey grid), its
update the fix's likelihood (the position head's Gaussian, the cells head's tempered cells) times the
likelihood of the fix's plan-frame field (as its features hold it; Bx and By dropped where the heading turned
by more than 5 degrees since the previous fix) against the map of the model's training rows' field (linear
between them); without odometry and with it, each with its parameters fitted on the training walks (the
field's sigma from their residuals against the map; the temperature, q and the field's temperature chosen on
them), and the same lattice with the field not used; the kidnapped robot with it (with kidnap); the step's
cost (lattice size, ms per step in numpy, the map's bytes as int8 per axis); --fieldmatch-lattice 0.2: the
survey grid's own spacing. For the position head also the rows "field map (node)": the same test walks
through the node's integer field filter (firmware/lib/trackfield.py under CPython, the host twin) on the
survey grid's 0.2 m lattice with the prototype's parameters fitted on the training walks (as train
--field-map fits them), and its heap beside the model against the board's model budget.

Real data (rtt6, read in place from ../shared/datasets): per scenario, the walks (one phone walking the loop
once: "c<circle>-u<user>") split by circle: the even-indexed circles train, the others test; then every
test sample within 1 m of any training sample is dropped, keeping the test tracks' remaining stretches as
tracks (the loop is walked the same way every circle, so this is how far the location labels can be kept
apart: what remains are the stretches where the walks went elsewhere). mlp-auto (hidden 10, 20, 30 x 2
restarts) on rssi+bxbybz, every 5th sample; the filter's parameters from the training walks. No odometry
(the phones' IMU is not used).

Node: the reference artifact (models/<name>/model.mfq) on a simulated node, the firmware under the unix
port (the 32-bit one where present), while the robot drives a 20 s walk (seed 200) at the survey's heading
without odometry (magfuse.demo.drive_node): the node's filtered fixes against the host twin
(magfuse.track.filter_for) stepped on the same windows' int8 outputs and the node's own fix times. With
compass too (node,compass): then the reference bundle exported with the compass's part (artifact version 9:
ref and still from the paper survey, v the training walks' planned mean speed; the bundle's other track
parameters unchanged) while the robot drives the same walk heading along it, and the twin fed
magfuse.fw.trackcompass's displacement of each window's field (its FINGERPRINT's mean): node = host.

Usage: python tools/bench_tracking.py [--quick]
                                     [--only lab,lab-cells,room,room-cells,kidnap,node,rtt6,compass,fieldmatch]
                                     [--interpreter auto|32|64]
--quick: 3 test and 2 training tracks per scenario, 10 s node walks, rtt6 only Laboratory (about a minute).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from magfuse.features import features_from_arrays
from magfuse.fw import trackfield
from magfuse.learn import tracks as tk
from magfuse.learn.bundle import load_bundle
from magfuse.learn.ensemble import validation_residuals
from magfuse.sim import World, load_scenario
from magfuse.sim import magnetic as mag
from magfuse.sim import trajectory as tj

ROOT = Path(__file__).resolve().parents[1]
WORLD_SEED = 0
TEST_TRACKS, TRAIN_TRACKS = 10, 6
DURATION_S, SPEED, RATE_HZ = 60.0, 0.5, 2.0
TEST_T0_H = 9.0  # test drives start 9 h after the survey began
ODOMETRY = tj.Odometry(scale_error=0.02, drift_deg_per_min=2.0, noise_frac=0.01, noise_deg=0.2)
RECOVERED_M = {"lab": 1.0, "room": 0.8}
KIDNAP_M = {"lab": 5.0, "room": 3.0}  # the room (6.6 x 3.6 m) has few places 5 m from where a walk is
TILE_M, APART_M, MIN_STRETCH, EVERY = 5.0, 1.0, 10, 2  # rtt6
STOP_AT_S, STOP_S = 20.0, 20.0  # compass(): the test walks again, with a stop
FM_H_M = 0.1  # fieldmatch(): the lattice's square, m (the survey's 0.2 m grid halved)


@dataclass
class Drives:
    """Fixes of several drives, stacked: scaled inputs, truth, tracks, odometry, the kidnap index."""

    z: np.ndarray
    xy: np.ndarray
    tracks: tk.Tracks
    odo: np.ndarray
    mag: np.ndarray | None = None  # (N, 3) uT, each fix's calibrated field in the sensor frame (compass())
    heading: np.ndarray | None = None  # (N,) rad, the robot's true heading at each fix
    field: np.ndarray | None = None  # (N, 3) uT, each fix's plan-frame field as its features hold it


def drive_fixes(world, bundle, scaler, paths, t0_s, seed0: int) -> Drives:
    zs, xys, labels, ts, odos, mags, heads, fields = [], [], [], [], [], [], [], []
    for k, path in enumerate(paths):
        f = tj.render_fixes(world, path, RATE_HZ, seed=seed0 + k, survey_t0_s=t0_s[k])
        rng = np.random.default_rng([seed0 + k, 90])
        heading = f.heading + np.radians(world.scenario.robot.heading_sigma_deg) * rng.normal(size=len(f.t_s))
        fields.append(mag.to_world(f.mag_calibrated_ut, heading))
        x = features_from_arrays(f.rssi, fields[-1], bundle["feature_set"])
        zs.append(scaler.transform(x))
        xys.append(f.xy)
        labels += [path.name] * len(f.t_s)
        ts.append(f.t_s)
        odos.append(ODOMETRY.steps(path, f.t_s, f.xy[0], float(f.heading[0]), seed=seed0 + k))
        mags.append(f.mag_calibrated_ut)
        heads.append(f.heading)
    tracks = tk.Tracks.from_labels(labels, np.concatenate(ts))
    return Drives(
        np.vstack(zs),
        np.vstack(xys),
        tracks,
        np.vstack(odos),
        np.vstack(mags),
        np.concatenate(heads),
        np.vstack(fields),
    )


def simulated(
    name: str,
    n_test: int,
    n_train: int,
    kidnap: bool,
    method: str | None = None,
    with_compass: bool = False,
    with_fieldmatch: bool = False,
) -> list[str]:
    """The reference model's tracks, or (method) those of that method trained here as build_models.py trains
    the reference model (the paper survey's grid, seed 0, the board's budget); with_compass, the compass
    section's rows after them (compass()); with_fieldmatch, the field map's (fieldmatch())."""
    out = []
    t0 = time.perf_counter()
    scn = load_scenario(name)
    world = World(scn, WORLD_SEED)
    # The training rows as the reference model was trained on them: its split of the paper survey.
    from build_models import REFERENCES, SEED

    from magfuse.learn.dataset import Dataset
    from magfuse.learn.splits import make_splits

    d = Dataset.from_sim(world.paper_survey())
    ref = next(r for r in REFERENCES if r.name == name)
    plan = make_splits(ref.split, d.kind, d.xy, d.location, d.split, SEED)
    if method is None:
        b, model, scaler = load_bundle(ROOT / "models" / name / "model.json")
    else:
        from magfuse.train import train

        trained = train(d, ref.features, method, plan, SEED)
        b, model, scaler = trained.bundle, trained.model, trained.scaler
    label = name if method is None else f"{name} {method}"
    head = tk.Head.of(model, b["report"]["error_cov_m2"])
    grid = plan.splits[0].train  # the model's training rows: the room's test half is not among them
    z_train = scaler.transform(d.features(b["feature_set"])[grid])
    held = validation_residuals(model, z_train, d.xy[grid])  # None: a loaded bundle keeps no held-out part
    train_paths = [tj.random_walk(scn, 1000 + k, DURATION_S, SPEED) for k in range(n_train)]
    tr = drive_fixes(world, b, scaler, train_paths, [3600.0 * (1 + k) for k in range(n_train)], 500)
    p, how = tk.fit_params(head, z_train, d.xy[grid], held, tr.z, tr.xy, tr.tracks)
    # A robot with odometry: its parameters fitted on its training walks with their odometry.
    p_odo, _ = tk.fit_params(head, z_train, d.xy[grid], held, tr.z, tr.xy, tr.tracks, tr.odo)
    test_paths = [tj.random_walk(scn, 100 + k, DURATION_S, SPEED) for k in range(n_test)]
    te = drive_fixes(world, b, scaler, test_paths, [3600.0 * TEST_T0_H + 120.0 * k for k in range(n_test)], 0)
    no_odo = tk.evaluate(head, p, te.z, te.xy, te.tracks, name=f"{label}: no odometry")
    with_odo = tk.evaluate(
        head, p_odo, te.z, te.xy, te.tracks, odo=te.odo, name=f"{label}: odometry, 2 % scale"
    )
    kind = "grid filter (cells head)" if head.spec is not None else "Kalman filter (position head)"
    out.append(
        tk.table(
            [no_odo, with_odo],
            f"{label}: {b['method']} ({type(model).__name__}, {b['feature_set']}), {kind}; {n_test} test walks "
            f"of {DURATION_S:.0f} s at {SPEED} m/s (seeds 100..{99 + n_test}), fixes at {RATE_HZ:g} Hz; "
            f"per-fix / filtered [cm], ratio filtered/per-fix",
        )
    )
    out.append(f"  parameters: {p} ({how}; {n_train} training walks); with odometry {p_odo}")
    out.append(f"  no odometry: {tk.flags_summary(no_odo)}; with odometry: {tk.flags_summary(with_odo)}")
    for ev, what in ((no_odo, "without odometry"), (with_odo, "with odometry")):
        med = ev.filtered["median"] / ev.per_fix["median"]
        p90 = ev.filtered["p90"] / ev.per_fix["p90"]
        target = 0.7 if ev is no_odo else 0.5
        out.append(
            f"  {what}: filtered median {100 * (1 - med):+.0f} % below per-fix (target >= {100 * (1 - target):.0f} %), "
            f"p90 ratio {p90:.2f} (target <= 1.00)"
        )
    out.append(bound(head, te))
    if with_compass:
        out += compass(label, world, b, scaler, d, grid, head, z_train, held, tr, te, no_odo, p, n_test)
    if with_fieldmatch:
        out += fieldmatch(label, world, b, scaler, d, grid, model, head, p, tr, te, no_odo, with_odo, kidnap)
        if method is None:  # the model train --field-map gives, as the demo deploys it
            out += field_model(label, world, d, plan, ref.features, test_paths, n_test)
    if kidnap:
        out += kidnapped(name, scn, world, b, scaler, head, p, n_test)
    out.append(f"  ({time.perf_counter() - t0:.0f} s)")
    return out


def compass(
    label, world, b, scaler, d, grid, head, z_train, held, tr: Drives, te: Drives, no_odo, p_plain, n_test
):
    """The same test walks without odometry, the filter fed the compass's displacement instead
    (magfuse.compasstrack: the training walks' mean speed along each fix's compass heading, the heading the
    calibrated sensor-frame field's direction against the survey's field direction in the plan; none where
    the field has not changed beyond a robot at rest's, from the survey's samples), every parameter from the
    survey and the training walks (with a kidnapped copy of each); beside it the same with the robot's true heading (what a perfect compass
    would give); then the test walks with a STOP_S stop at STOP_AT_S, without and with the compass."""
    from magfuse import compasstrack as ct

    assert tr.mag is not None and te.mag is not None and te.heading is not None
    scn = world.scenario
    ref = ct.reference_rad(mag.to_world(d.mag[grid], np.radians(scn.robot.heading_deg)))
    sv = world.paper_survey()
    still = ct.still_ut(mag.counts_to_ut(sv.mag_counts[grid], sv.gain_code))
    h = ct.heading_rad(te.mag, ref)
    e_true = np.degrees(np.abs(ct.wrap(h - te.heading)))
    e_trav = []
    for _, r in te.tracks.groups():
        dxy = np.diff(te.xy[r], axis=0)
        e_trav.append(np.degrees(np.abs(ct.wrap(h[r][1:] - np.arctan2(dxy[:, 1], dxy[:, 0])))))
    e_trav = np.concatenate(e_trav)
    # the fit's training walks: the training walks and each of them kidnapped at 30 s (a robot may be carried
    # away: a filter that trusts its motion model too far would not follow), the speed the plain walks'
    n_train = len(tr.tracks.groups())
    kid = [
        tj.kidnapped(
            scn, tj.random_walk(scn, 1000 + k, DURATION_S, SPEED), 30.0, KIDNAP_M[scn.name], 1000 + k
        )[0]
        for k in range(n_train)
    ]
    kt = drive_fixes(world, b, scaler, kid, [3600.0 * (1 + k) + 120.0 for k in range(n_train)], 600)
    both = _joined(tr, kt)
    assert both.mag is not None
    v0 = ct.mean_speed(tr.xy, tr.tracks)
    p, v, how = ct.fit(
        head, z_train, d.xy[grid], held, both.z, both.xy, both.tracks, both.mag, ref, still, v0
    )

    def fed(dr: Drives, field, rest: float, what: str):
        odo = ct.displacements(field, dr.tracks, ref, v, rest)
        return tk.evaluate(head, p, dr.z, dr.xy, dr.tracks, odo=odo, name=f"{label}: {what}")

    ev = fed(te, te.mag, still, "compass")
    # a perfect compass: the true heading's field direction (cos h, sin h) in the sensor frame at the reference,
    # moving throughout (as the walks are)
    perfect = np.column_stack([np.cos(ref - te.heading), np.sin(ref - te.heading), np.zeros(len(te.heading))])
    ev_true = fed(te, 20.0 * perfect, 0.0, "true heading")
    out = [
        f"  compass, no odometry: the heading the node's magnetometer gives (reference {np.degrees(ref):.1f} deg "
        f"from the survey's field), its error on the test walks against the robot's heading: mean "
        f"{e_true.mean():.1f} deg, p90 {np.percentile(e_true, 90):.1f}; against the direction of travel between "
        f"fixes: mean {e_trav.mean():.1f}, p90 {np.percentile(e_trav, 90):.1f}",
        tk.table(
            [no_odo, ev, ev_true],
            f"  {label}: no odometry; the constant-velocity / grid filter, then the same filter fed the "
            f"compass's displacement, then fed the true heading's; per-fix / filtered [cm]",
        ),
        f"  compass parameters: {p} ({how}; at rest below {still:.3f} uT of field change); "
        f"{tk.flags_summary(ev)}",
    ]
    for e, what in ((ev, "compass"), (ev_true, "true heading")):
        out.append(
            f"  {what}: filtered median {100 * (1 - e.filtered['median'] / e.per_fix['median']):+.0f} % below "
            f"per-fix (target >= 30 %), p90 ratio {e.filtered['p90'] / e.per_fix['p90']:.2f} (target <= 1.00)"
        )
    walks = [_stopped(tj.random_walk(scn, 100 + k, DURATION_S, SPEED)) for k in range(n_test)]
    st = drive_fixes(world, b, scaler, walks, [3600.0 * TEST_T0_H + 120.0 * k for k in range(n_test)], 0)
    plain = tk.evaluate(head, p_plain, st.z, st.xy, st.tracks, name=f"{label}: stop, no odometry")
    out.append(
        tk.table(
            [plain, fed(st, st.mag, still, "stop, compass")],
            f"  {label}: the test walks with a {STOP_S:g} s stop at {STOP_AT_S:g} s, without odometry: the "
            "filter alone, then fed the compass's displacement",
        )
    )
    out += kidnapped(
        scn.name,
        scn,
        world,
        b,
        scaler,
        head,
        p,
        n_test,
        lambda dr: ct.displacements(dr.mag, dr.tracks, ref, v, still),
        "no odometry, the filter fed the compass's displacement",
    )
    return out


def _joined(a: Drives, b: Drives) -> Drives:
    """The drives of a and of b together (their tracks' labels distinct)."""
    t = tk.Tracks.from_labels(np.r_[a.tracks.label, b.tracks.label], np.r_[a.tracks.t_s, b.tracks.t_s])
    parts = [np.vstack([x, y]) for x, y in ((a.z, b.z), (a.xy, b.xy), (a.odo, b.odo), (a.mag, b.mag))]
    return Drives(parts[0], parts[1], t, parts[2], parts[3], np.r_[a.heading, b.heading])


def _stopped(path: tj.Trajectory) -> tj.Trajectory:
    """path with a stop of STOP_S at STOP_AT_S (the robot standing where it was), then driven on, as long."""
    a = path.until(STOP_AT_S)
    hold = a.t_s[-1] + tj.STEP_S * np.arange(1, int(round(STOP_S / tj.STEP_S)) + 1)
    rest = path.shifted(STOP_AT_S + tj.STEP_S).until(path.duration_s - STOP_AT_S - STOP_S)
    n = len(hold)
    return tj.Trajectory(
        f"{path.name}, stopped",
        np.r_[a.t_s, hold, hold[-1] + tj.STEP_S + rest.t_s],
        np.vstack([a.xy, np.repeat(a.xy[-1:], n, axis=0), rest.xy]),
        np.r_[a.heading, np.full(n, a.heading[-1]), rest.heading],
        np.r_[a.s_m, np.full(n, a.s_m[-1]), a.s_m[-1] + rest.s_m - rest.s_m[0]],
    )


def fieldmatch(
    label, world, b, scaler, d, grid, model, head, p, tr: Drives, te: Drives, no_odo, with_odo, kidnap
):
    """Matching the field map (magfuse.fieldmatch, the host prototype): the same test walks through a grid
    filter over an FM_H_M lattice of the scenario's reachable floor (its survey grid's points, a grid step
    around them), updated by the fix's likelihood times that of the fix's plan-frame field against the map
    of the model's training rows' field; without and with odometry, each fitted on the training walks (with
    their odometry for the odometry row), and the same lattice with the field not used (field_temperature 0:
    what the fine lattice alone gives); beside the node's filter's rows; the kidnapped robot with the field
    map (no odometry); the step's cost."""
    from magfuse import fieldmatch as fm

    assert tr.field is not None and te.field is not None
    scn = world.scenario
    lat, fmap = _survey_map(scn, d, grid, FM_H_M)
    cells = None if head.spec is None else fm.cell_of_square(lat, model.centroids, float(model.cell_m))

    def fixes(dr: Drives) -> fm.Fixes:
        pred = head.predict(dr.z)
        if cells is None:
            return fm.Fixes.position(pred, head.cov)
        return fm.Fixes.cells(pred, head.logits(dr.z), cells)

    # the position head: its covariance / T as the Kalman filter's; the cells head: the calibrated one's multiples
    temps = (0.125, 0.25, 0.5, 1.0)
    if cells is not None:
        temps = tuple(sorted({round(p["temperature"] * f, 4) for f in (0.25, 0.5, 1.0, 2.0)}))
    ftr, fte = fixes(tr), fixes(te)
    tr_field, te_field = _steady(tr), _steady(te)
    rows, fitted, ms = [], {}, []
    for odo, what in ((None, "no odometry"), (tr.odo, "odometry, 2 % scale")):
        best, alone, fit_how = fm.fit(fmap, ftr, tr_field, tr.xy, tr.tracks, odo, temps)
        for pf, how in ((alone, "lattice, no field"), (best, "field map")):
            t0 = time.perf_counter()
            te_odo = None if odo is None else te.odo
            rows.append(
                fm.evaluate(fmap, pf, fte, te_field, te.xy, te.tracks, te_odo, f"{label}: {how}, {what}")
            )
            ms.append(1000 * (time.perf_counter() - t0) / len(te.xy))
            fitted[f"{how}, {what}"] = pf
    node_rows = []
    if cells is None:  # the position head: the node's own filter (trackfield, the host twin) at 0.2 m
        node_rows, node_note = _node_field_rows(
            label, scn, d, grid, fitted, fte, te, te_field, b["feature_set"]
        )
    out = [
        tk.table(
            [no_odo, rows[0], rows[1], *node_rows[:1], with_odo, rows[2], rows[3], *node_rows[1:]],
            f"  {label}: matching the field map (magfuse.fieldmatch, host prototype): the node's filter, the "
            f"{FM_H_M:g} m lattice without the field, with it; without, then with odometry; per-fix / filtered [cm]",
        )
    ]
    for k, pf in fitted.items():
        out.append(
            f"  {k}: temperature {pf.temperature:g}, field_temperature {pf.field_temperature:g}, field_sigma_ut "
            f"{pf.field_sigma_ut}, q {pf.q:g}, v_max_mps {pf.v_max_mps:g}"
        )
    out.append(f"  fitted: {fit_how}; {tk.flags_summary(rows[1])} (field map, no odometry)")
    for ev, node_ev, target in ((rows[1], no_odo, 0.7), (rows[3], with_odo, 0.5)):
        med = ev.filtered["median"] / ev.per_fix["median"]
        out.append(
            f"  {ev.name}: filtered median {100 * (1 - med):+.0f} % below per-fix (target >= "
            f"{100 * (1 - target):.0f} %; the node's filter {100 * (1 - node_ev.filtered['median'] / node_ev.per_fix['median']):+.0f} %), "
            f"p90 ratio {ev.filtered['p90'] / ev.per_fix['p90']:.2f}"
        )
    out.append(
        f"  cost: a {lat.nx} x {lat.ny} lattice of {FM_H_M:g} m, {lat.size} free squares; {np.median(ms):.2f} ms "
        f"per step in numpy (the test walks' fixes, median of the four runs); on a node the map as int8 per axis "
        f"{fmap.int8_bytes()} bytes, the posterior as int16 {2 * lat.size} bytes"
    )
    if node_rows:
        out.append(node_note)
    if kidnap:
        pf = fitted["field map, no odometry"]
        out += kidnapped(
            scn.name, scn, world, b, scaler, head, p, len(te.tracks.groups()),
            how="no odometry, matching the field map",
            ev_of=lambda dr: fm.evaluate(fmap, pf, fixes(dr), _steady(dr), dr.xy, dr.tracks),
        )  # fmt: skip
    return out


def field_model(label, world, d, plan, fset: str, test_paths, n_test: int) -> list[str]:
    """The model `magfuse train --tracks walks.csv --field-map` gives, as the demo trains it (magfuse.demo:
    mlp-auto with its sweep, its training walks: WALKS of WALK_S from WALK_SEED at the survey's heading, as
    `magfuse sim-tracks` writes them) on the reference model's training rows and inputs, its budget less the
    field filter's heap (the lattice fieldtrain.lattice takes), the filter's parameters fitted by
    fieldtrain.fit on those walks: once on walks without odometry, for the row without, and once on walks
    with the robot's odometry (the demo's model), for the row with; each int8 artifact's heap on the board
    (export.board_fit); the same test walks through the node's field filter (the host twin) with the
    parameters its artifact carries."""
    import tempfile

    from build_models import SEED

    from magfuse import demo
    from magfuse import fieldmatch as fm
    from magfuse.export import board_fit, from_bundle, int8_artifact
    from magfuse.fw import mlpq
    from magfuse.learn.registry import Sweep
    from magfuse.sim import trackscsv
    from magfuse.train import train

    t0 = time.perf_counter()
    hold = world.scenario.robot.heading_deg
    sweep = Sweep(demo.SWEEP_HIDDEN, demo.SWEEP_RESTARTS)
    rows, notes = [], []
    # a robot without odometry: its walks carry none; one that sends it (the demo's): they carry its own
    for odometry, what in ((None, "no odometry"), (demo.ODOMETRY, "odometry 2 %")):
        with tempfile.TemporaryDirectory() as tmp:
            walks = Path(tmp) / "walks.csv"
            trackscsv.write(
                walks, world, demo.WALKS, demo.WALK_SEED, demo.WALK_S, SPEED, "grid", hold_deg=hold,
                odometry=odometry,
            )  # fmt: skip
            trained = train(d, fset, demo.METHOD, plan, SEED, sweep, tracks=walks, field_map=True)
        b, model, scaler = trained.bundle, trained.model, trained.scaler
        art = int8_artifact(from_bundle(b, model, scaler))
        resident, budget = board_fit(art)
        head = tk.Head.of(model, b["report"]["error_cov_m2"])
        te = drive_fixes(
            world, b, scaler, test_paths, [3600.0 * TEST_T0_H + 120.0 * k for k in range(n_test)], 0
        )
        tr = b["track"]
        fmap, fp = fm.from_section(tr["field"])
        keys = ("temperature", "v_max_mps", "q", "gate", "odo_sigma_frac", "reinit_after")
        params = fm.MatchParams(field_sigma_ut=fp.field_sigma_ut, field_temperature=fp.field_temperature,
                                **{k: tr[k] for k in keys})  # fmt: skip
        fixes = fm.Fixes.position(head.predict(te.z), head.cov)
        odo = None if odometry is None else te.odo
        rows.append(
            fm.evaluate(fmap, params, fixes, _steady(te), te.xy, te.tracks, odo, f"{label}: field-map model, {what}", node=True)
        )  # fmt: skip
        notes.append(
            f"  {what}: {b['method']} chose {trained.info.get('chosen', '')}; its int8 artifact {len(art)} bytes, version "
            f"{mlpq.Model(art).version}: {resident} bytes resident with its field filter (export.board_fit) of the "
            f"{budget}-byte model budget; parameters {params}"
        )
    lat = fmap.lattice  # pyright: ignore[reportPossiblyUnbound]
    out = [
        tk.table(
            rows,
            f"  {label}: the model train --tracks --field-map gives ({fset}; the demo's sweep and {demo.WALKS} "
            f"training walks, without odometry for the first row, with the robot's for the second: the demo's), "
            f"the node's field filter (host twin) on its {lat.nx} x {lat.ny} lattice of {lat.h:g} m; per-fix / "
            "filtered [cm]",
        ),
        *notes,
    ]
    for ev, target in zip(rows, (0.7, 0.5), strict=True):
        med = ev.filtered["median"] / ev.per_fix["median"]
        out.append(
            f"  {ev.name}: filtered median {100 * (1 - med):+.0f} % below per-fix (target >= "
            f"{100 * (1 - target):.0f} %), p90 ratio {ev.filtered['p90'] / ev.per_fix['p90']:.2f} (target <= 1.00)"
        )
    out.append(f"  ({time.perf_counter() - t0:.0f} s)")
    return out


def _node_field_rows(label, scn, d, grid, fitted, fte, te: Drives, te_field, fset: str):
    """The "field map (node)" rows: the test walks through the node's integer field filter
    (magfuse.fw.trackfield under CPython: fieldmatch.evaluate(node=True)) on the lattice train --field-map takes (fieldtrain.lattice),
    with the prototype's parameters fitted on the training walks (fieldmatch.fit, as train --field-map
    fits them); and its heap beside the model against the board's model budget."""
    from magfuse import fieldmatch as fm
    from magfuse import fieldtrain
    from magfuse.fw import boardprofile

    budget = int(boardprofile.get()["model_budget_bytes"])
    n_in, n_anchors = d.features(fset).shape[1], len(d.anchor_ids)
    lat = fieldtrain.lattice(
        scn.grid_points(), budget, n_in, n_anchors, fset
    )  # as train --field-map takes it
    lat, fmap = _survey_map(scn, d, grid, lat.h)
    rows = []
    for odo, what in ((None, "no odometry"), (te.odo, "odometry, 2 % scale")):
        pf = fitted[f"field map, {what}"]
        rows.append(
            fm.evaluate(
                fmap,
                pf,
                fte,
                te_field,
                te.xy,
                te.tracks,
                odo,
                f"{label}: field map (node), {what}",
                node=True,
            )
        )
    need, least = fieldtrain.heap(lat, n_in, n_anchors, fset)
    note = (
        f"  field map (node): a {lat.nx} x {lat.ny} lattice of {lat.h:g} m, {lat.size} free squares; the filter with its map "
        f"{need} bytes of heap beside the model (trackheap.field_bytes), the model budget {budget}, the "
        f"smallest position model of {fset} {least} (one hidden neuron, its Kalman filter counted): "
        + (
            "leaves a model " + str(budget - need) + " bytes"
            if need + least <= budget
            else "DOES NOT FIT beside any model"
        )
    )
    return rows, note


def _survey_map(scn, d, rows, h_m: float):
    """The lattice of h_m squares over the scenario's reachable floor (its survey grid's points, a grid step
    around them) and the map of the survey rows' plan-frame field on it (magfuse.fieldmatch)."""
    from magfuse import fieldmatch as fm

    lat = fm.Lattice.around(scn.grid_points(), h_m, scn.survey.grid_step_m)
    return lat, fm.FieldMap.from_survey(
        lat, d.xy[rows], mag.to_world(d.mag[rows], np.radians(scn.robot.heading_deg))
    )


def _steady(dr: Drives) -> np.ndarray:
    """Each fix's plan-frame field, its horizontal components NaN (not used) where the heading the node was
    given (the field's rotation from the sensor frame) turned by more than trackfield.TURN_DEG (the node's
    turn rule) since the track's previous fix: the window's samples, taken in the sensor frame while the
    robot turned, rotated by one heading, are off by a good part of the horizontal field."""
    assert dr.field is not None and dr.mag is not None
    h = np.arctan2(dr.field[:, 1], dr.field[:, 0]) - np.arctan2(dr.mag[:, 1], dr.mag[:, 0])
    out = dr.field.copy()
    for _, r in dr.tracks.groups():
        turn = np.abs(np.angle(np.exp(1j * np.diff(h[r]))))
        out[r[1:][turn > np.radians(trackfield.TURN_DEG)], :2] = np.nan
    return out


def bound(head, te: Drives) -> str:
    """What averaging the fixes can give at best: each fix's error vector averaged with those of the
    previous n - 1 fixes of its track, as a filter fed perfect odometry would (the truth's own displacement),
    and the track's mean error vector (its bias, what no filter over these fixes removes)."""
    e = head.predict(te.z) - te.xy
    cells, bias = [], []
    for n in (9, 41):
        got = []
        for _, r in te.tracks.groups():
            c = np.cumsum(np.vstack([np.zeros(2), e[r]]), axis=0)
            lo = np.maximum(0, np.arange(len(r)) + 1 - n)
            got.append(np.hypot(*((c[1:] - c[lo]) / (np.arange(len(r)) + 1 - lo)[:, None]).T))
        cells.append(f"{n} fixes {100 * np.median(np.concatenate(got)):.1f}")
    for _, r in te.tracks.groups():
        bias.append(np.hypot(*e[r].mean(axis=0)))
    return (
        f"  the fixes' errors averaged with perfect odometry (median, cm): {', '.join(cells)}; each track's "
        f"mean error (its bias): median {100 * np.median(bias):.1f}, against the per-fix median "
        f"{100 * np.median(np.hypot(*e.T)):.1f}"
    )


def kidnapped(
    name, scn, world, b, scaler, head, p, n_test, odo_of=None, how="no odometry", ev_of=None
) -> list[str]:
    """Fixes to recover per kidnapped walk; odo_of(drives): the odometry the filter is fed (None: none);
    ev_of(drives): the walk's TrackEval by another filter than the node's (fieldmatch())."""
    fixes = []
    for k in range(n_test):
        walk = tj.random_walk(scn, 100 + k, DURATION_S, SPEED)
        path, jump = tj.kidnapped(scn, walk, 30.0, KIDNAP_M[name], seed=k)
        d = drive_fixes(world, b, scaler, [path], [3600.0 * TEST_T0_H + 120.0 * k], 0)
        after = int(np.searchsorted(d.tracks.t_s, path.t_s[jump]))
        if ev_of is not None:
            ev = ev_of(d)
        else:
            ev = tk.evaluate(head, p, d.z, d.xy, d.tracks, odo=None if odo_of is None else odo_of(d))
        fixes.append(tk.recovery_fixes(ev.err_filt[0], ev.runs[0].flags, after, RECOVERED_M[name]))
    got = [f for f in fixes if f is not None]
    return [
        f"  kidnapped robot ({name}, lifted {KIDNAP_M[name]:g} m at 30 s, {how}): fixes to recover (error < "
        f"{RECOVERED_M[name]} m for 3 fixes) per walk: {fixes}; median {np.median(got) if got else 'n/a'}, "
        f"max {max(got) if got else 'n/a'}, never: {len(fixes) - len(got)}"
    ]


def compass_artifact(name: str) -> tuple[bytes, dict]:
    """The reference model's artifact with the compass's part (version 9): ref and still from the paper
    survey, v the training walks' mean speed (their planned paths: seeds 1000.., as simulated() drives
    them); the bundle's other track parameters as they are (not refitted with the compass)."""
    from magfuse import compasstrack as ct
    from magfuse.export import from_bundle, int8_artifact
    from magfuse.learn.dataset import Dataset

    scn = load_scenario(name)
    sv = World(scn, WORLD_SEED).paper_survey()
    d = Dataset.from_sim(sv)
    grid = np.flatnonzero(d.kind == "grid")
    ref = ct.reference_rad(mag.to_world(d.mag[grid], np.radians(scn.robot.heading_deg)))
    still = ct.still_ut(mag.counts_to_ut(sv.mag_counts[grid], sv.gain_code))
    paths = [tj.random_walk(scn, 1000 + k, DURATION_S, SPEED) for k in range(TRAIN_TRACKS)]
    xy = np.concatenate([p.xy for p in paths])
    t_s = np.concatenate([p.t_s + 3600.0 * k for k, p in enumerate(paths)])
    labels = np.concatenate([[f"w{k}"] * len(p.t_s) for k, p in enumerate(paths)])
    v = ct.mean_speed(xy, tk.Tracks.from_labels(labels, t_s))
    b, model, scaler = load_bundle(ROOT / "models" / name / "model.json")
    part = ct.section(ref, v, still)
    b["track"] = {**(b.get("track") or {}), "compass": part}
    return int8_artifact(from_bundle(b, model, scaler)), part


def field_artifact(name: str) -> bytes:
    """The reference model's artifact with the field map's part (version 10): the paper survey's grid field
    in the plan frame on its 0.2 m lattice, sigma 0.5 uT and field temperature 0.5 (not fitted: for the
    node's parity with its twin), the bundle's track parameters as they are."""
    from magfuse import fieldmatch as fm
    from magfuse.export import from_bundle, int8_artifact
    from magfuse.learn.dataset import Dataset

    scn = load_scenario(name)
    d = Dataset.from_sim(World(scn, WORLD_SEED).paper_survey())
    _, fmap = _survey_map(scn, d, np.flatnonzero(d.kind == "grid"), 0.2)
    b, model, scaler = load_bundle(ROOT / "models" / name / "model.json")
    sec = fm.section(fmap, fm.MatchParams(field_sigma_ut=(0.5, 0.5, 0.5), field_temperature=0.5))
    b["track"] = {**(b.get("track") or {}), "field": sec}
    return int8_artifact(from_bundle(b, model, scaler))


def node(
    name: str, seconds: float, interpreter: str = "auto", with_compass: bool = False, with_field: bool = False
) -> list[str]:
    """The reference model's artifact on a simulated node (the firmware under the unix port) while the robot
    drives a walk without odometry: the node's filtered fixes against the host twin fed the same windows.
    with_compass: the artifact with the compass's part (compass_artifact), the robot heading along its walk,
    the twin fed magfuse.fw.trackcompass's displacement of each window's field (its FINGERPRINT's).
    with_field: the artifact with the field map's part (field_artifact), sent beyond the board profile's
    model budget, which it exceeds (the simulated node's heap holds it), the twin fed each window's field
    (no SET_HEADING: the sensor frame, Bz alone)."""
    from magfuse import demo, track
    from magfuse.errors import UserError
    from magfuse.fw import mlpq, trackcompass, wirepos
    from magfuse.link import BoardLink
    from magfuse.positioning import position_mode, upload_model
    from magfuse.robot import RobotClient
    from magfuse.sim.boardsim import SimBoard

    t0 = time.perf_counter()
    art = (ROOT / "models" / name / "model.mfq").read_bytes()
    part = None
    if with_compass:
        art, part = compass_artifact(name)
    if with_field:
        art = field_artifact(name)
    scn = load_scenario(name)
    path = tj.random_walk(scn, 200, seconds, SPEED)
    if not with_compass:
        path = path.holding(scn.robot.heading_deg)
    fields: dict[int, list] = {}  # each POSITION's window's mean field (nT), by seq

    def stream(link):
        for p, fp in demo.fix_stream(link):
            if fp is not None and fp["mag"] is not None:
                fields[p["seq"]] = list(fp["mag"]["mean_nt"])
            yield p, fp

    with SimBoard(scn, seed=WORLD_SEED, interpreter=interpreter) as board:
        robot = RobotClient(board.robot_url)
        robot.move(float(path.xy[0, 0]), float(path.xy[0, 1]), scn.robot.heading_deg)
        with BoardLink(board.port) as link:
            link.hello()
            # The reference models learnt the calibrated field: the node gets the robot's true iron.
            r = scn.robot
            link.set_calibration(np.linalg.inv(np.array(r.soft_iron)), np.array(r.hard_iron_ut))
            try:
                upload_model(link, art, board=board.profile, validate=not with_field)
            except UserError as exc:
                return [f"  node ({name}): not run: {exc}"]
            run = demo.drive_node(board, link, robot, art, stream(link), path)
            position_mode(link, 0)
        where = board.interpreter_text
    # The twin from the node's first filtered fix of the mode, over every fix after it, in order.
    starts = np.flatnonzero(run["flags"] & wirepos.FLAG_REINIT)
    if not len(starts):
        return [f"  node ({name}): the track's first fix (FLAG_REINIT) was not received: parity not checked"]
    first = int(starts[0])
    keep = np.arange(first, len(run["seq"]))
    gaps = int(np.count_nonzero(np.diff(run["seq"][keep]) != 1))
    m = mlpq.Model(art)
    f = track.filter_for(m)
    assert f is not None
    cp = trackcompass.of_model(m) if with_compass else None
    twin = []
    for k, i in enumerate(keep):
        dt_ms = wirepos.ticks_diff(int(run["ticks"][i]), int(run["ticks"][keep[k - 1]])) if k else 0
        dt = dt_ms / 1000
        odo = None
        if cp is not None:  # the compass's displacement of the window's field, as the node's Compass.feed
            b = fields.get(int(run["seq"][i]))
            if b is not None:
                cp.run(b[0], b[1], b[2], dt_ms)
            odo = None if not k else ((cp.out[0] / 1000, cp.out[1] / 1000) if b is not None else (0.0, 0.0))
        x, y = m.predict([float(v) for v in run["x"][i]])
        if isinstance(f, track.GridFilter):
            out = f.step(m.cell_logits(), dt, odo)
        elif with_field:  # as track.Tracker feeds the node's field filter
            b = fields.get(int(run["seq"][i]))
            fm = f.given(None if b is None else [v / 1000 for v in b], None)  # pyright: ignore[reportAttributeAccessIssue]
            fm[0], fm[1] = round(x * 1000), round(y * 1000)
            out = f.step(fm, dt, odo)  # pyright: ignore[reportCallIssue]
        else:
            grow = 1.0 + int(run["missing"][i])  # locate.estimate widens the model's covariance so
            out = f.step((x, y), tuple(c * grow for c in m.cov), dt, odo)
        twin.append(out[:2])
    diff = np.abs(np.array(twin) - run["filtered"][keep]).max()
    on = run["t_s"] >= 0
    e_fix = np.hypot(*(run["fix"][on] - run["truth"][on]).T)
    e_flt = np.hypot(*(run["filtered"][on] - run["truth"][on]).T)
    what = (
        f"models/{name}/model.json exported with the compass {part} (version {m.version})"
        if with_compass
        else f"models/{name}/model.mfq"
    )
    if with_field:
        what = (
            f"models/{name}/model.json exported with the field map (version {m.version}, beyond the budget)"
        )
    walk = "heading along it, the filter fed the compass" if with_compass else "at the survey's heading"
    return [
        f"  node ({name}, {what} on {where}): a {seconds:g} s walk {walk}, "
        f"no odometry, {int(on.sum())} fixes: per-fix mean {100 * e_fix.mean():.1f} cm, filtered "
        f"{100 * e_flt.mean():.1f} cm; the node's filtered fixes against the host twin on the same windows: "
        f"max |difference| {100 * diff:.2f} cm over {len(keep)} fixes ({gaps} gaps in the sequence; "
        "POSITION carries millimetres) "
        f"({time.perf_counter() - t0:.0f} s)"
    ]


def rtt6(quick: bool) -> list[str]:
    from magfuse.datasets import rtt6 as r6
    from magfuse.learn.registry import Sweep
    from magfuse.learn.splits import Split, SplitPlan
    from magfuse.records import PointRecord
    from magfuse.train import train

    root = Path(os.environ.get("MAGFUSE_DATASETS") or ROOT.parent / "shared" / "datasets") / r6.FOLDER
    if not root.is_dir():
        return [f"rtt6: the dataset is not at {root}: skipped"]
    out = [
        f"rtt6: {TILE_M:g} m tiles in a checkerboard; the even-indexed circles' walks in the white tiles train, "
        f"the other walks in the black tiles test, less every test sample within {APART_M:g} m of a training "
        f"one; test tracks: those walks' stretches of {MIN_STRETCH}+ samples; mlp-auto (hidden 10, 20, 30 x 2) "
        f"on rssi+bxbybz, every {EVERY}nd sample; no odometry"
    ]
    for scenario in ["Laboratory"] if quick else r6.scenarios(root):
        t0 = time.perf_counter()
        imp, walks = r6.read_walks(root, scenario, every=EVERY)
        pts: list[PointRecord] = imp.points
        circles = sorted({int(w.split("-")[0][1:]) for w, _ in walks.values()})
        train_c = set(circles[::2])
        d = _dataset(imp)
        tr_all = tk.Tracks.from_map([q.seq for q in pts], walks)
        walk_train = np.array([int(w.split("-")[0][1:]) in train_c for w in tr_all.label])
        colour = (np.floor(d.xy[:, 0] / TILE_M) + np.floor(d.xy[:, 1] / TILE_M)).astype(int) % 2
        train_rows = np.flatnonzero(walk_train & (colour == 0))
        cand = np.flatnonzero(~walk_train & (colour == 1))
        from scipy.spatial import cKDTree  # pyright: ignore[reportAttributeAccessIssue]

        far = cKDTree(d.xy[train_rows]).query(d.xy[cand])[0] >= APART_M
        te_tracks = _stretches(tr_all, cand[far])
        test = np.flatnonzero(te_tracks.label != "")
        if len(test) < 20:
            out.append(f"  {scenario}: {len(test)} test samples on stretches of {MIN_STRETCH}+: skipped")
            continue
        plan = SplitPlan("walks", "train on even circles' walks", [Split(train_rows, test)])
        trained = train(d, "rssi+bxbybz", "mlp-auto", plan, 0, Sweep((10, 20, 30), 2))
        x = d.features("rssi+bxbybz")
        z = trained.scaler.transform(x)
        head = tk.Head.of(trained.model, trained.bundle["report"]["error_cov_m2"])
        held = validation_residuals(trained.model, z[train_rows], d.xy[train_rows])
        params, _ = tk.fit_params(
            head, z[train_rows], d.xy[train_rows], held, z, d.xy, tr_all.only(train_rows)
        )
        ev = tk.evaluate(head, params, z, d.xy, te_tracks, name=f"rtt6 {scenario}")
        out.append(
            tk.table(
                [ev],
                f"  {scenario}: {len(train_rows)} train / {len(test)} test samples, "
                f"{len(ev.tracks)} test stretches; {trained.info.get('chosen')}",
            )
        )
        out.append(f"    parameters {params}; {tk.flags_summary(ev)} ({time.perf_counter() - t0:.0f} s)")
    return out


def _dataset(imp):
    """A Dataset of an rtt6 Imported, rows in its point order."""
    from magfuse.learn.dataset import Dataset

    ids = [a["id"] for a in imp.anchors]
    rssi = np.full((len(imp.points), len(ids)), np.nan)
    col = {a: j for j, a in enumerate(ids)}
    for i, q in enumerate(imp.points):
        for r in q.rssi:
            if r.mean_dbm is not None:
                rssi[i, col[r.anchor_id]] = r.mean_dbm
    magv = np.array([q.mag.mean_ut for q in imp.points], dtype=float)
    return Dataset(
        imp.meta.get("site", "rtt6"),
        np.array([(q.x, q.y) for q in imp.points]),
        np.array([q.kind for q in imp.points]),
        np.array([q.location for q in imp.points]),
        rssi,
        magv,
        tuple(ids),
    )


def _stretches(t: tk.Tracks, rows, gap_s: float = 2.0) -> tk.Tracks:
    """Each walk's rows among `rows` cut where more than gap_s passes between two: stretches of at least
    MIN_STRETCH rows, each a track; the other rows on none."""
    lab = np.full(len(t.label), "", dtype=object)
    for name, r in t.groups(rows):
        part = np.cumsum(np.r_[0, np.diff(t.t_s[r]) > gap_s])
        for k in np.unique(part):
            if np.count_nonzero(part == k) >= MIN_STRETCH:
                lab[r[part == k]] = f"{name}/{k}"
    return tk.Tracks.from_labels(lab, t.t_s)


def main() -> None:
    global FM_H_M
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="3 test and 2 training tracks; rtt6 Laboratory only")
    ap.add_argument(
        "--only",
        default="lab,lab-cells,room,room-cells,kidnap,node,rtt6",
        help="comma list of lab, lab-cells, room, room-cells, kidnap, node, rtt6, compass, fieldmatch (the "
        "last two: rows added to the simulated ones)",
    )
    ap.add_argument(
        "--interpreter",
        default="auto",
        choices=("auto", "32", "64"),
        help="the node's unix port (default auto)",
    )
    ap.add_argument(
        "--fieldmatch-lattice",
        type=float,
        default=FM_H_M,
        help=f"fieldmatch's lattice square, m (default {FM_H_M:g})",
    )
    a = ap.parse_args()
    FM_H_M = a.fieldmatch_lattice
    only = set(a.only.split(","))
    n_test, n_train = (3, 2) if a.quick else (TEST_TRACKS, TRAIN_TRACKS)
    print(f"bench_tracking{' --quick' if a.quick else ''}: world seed {WORLD_SEED}; {sys.version.split()[0]}")
    for name in ("lab", "room"):
        if name in only:
            print(
                "\n".join(
                    simulated(
                        name, n_test, n_train, "kidnap" in only, None, "compass" in only, "fieldmatch" in only
                    )
                ),
                flush=True,
            )
        if name in only and "node" in only:
            print("\n".join(node(name, 10.0 if a.quick else 20.0, a.interpreter)), flush=True)
            if "compass" in only:
                rows = node(name, 10.0 if a.quick else 20.0, a.interpreter, with_compass=True)
                print("\n".join(rows), flush=True)
            if "fieldmatch" in only:
                rows = node(name, 10.0 if a.quick else 20.0, a.interpreter, with_field=True)
                print("\n".join(rows), flush=True)
        if f"{name}-cells" in only:
            rows = simulated(
                name, n_test, n_train, "kidnap" in only, "mlp-cells", "compass" in only, "fieldmatch" in only
            )
            print("\n".join(rows), flush=True)
    if "rtt6" in only:
        print("\n".join(rtt6(a.quick)), flush=True)


if __name__ == "__main__":
    main()
