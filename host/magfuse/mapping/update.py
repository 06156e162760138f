"""Repair a stale map from a new drive: the cells it drove replaced, the rest mended per changed anchor.

    rep = check_map(old, new)                     # magfuse.mapping.change
    fixed, notes = update_map(old, new, rep)       # a CellMap: store it as a new survey, the old one stays

What update_map does (docs/mapping.md, "Change detection and repair"):

- every cell the new drive measured takes the new drive's fingerprint (each anchor and the field), and cells
  the new drive reached that the map lacked are added;
- in the cells the new drive did not reach, every anchor follows its level now (its median residual, the
  drift since the map and any power change), an anchor found off is not heard, and an anchor found moved
  gets the change of its radio model from its old position to its new one (given, or located from what
  the new drive's cells say of its new model, toward(): their RSSI less the map's local offset there):
  the multi-wall model fitted to the map (magfuse.mapping.walls) when the plan's obstacles
  are given, else the log-distance trend (least squares over x, y and P0 with the map's n, scipy), so
  the map keeps its local offsets (walls, clutter) and moves the model; the anchor's new position is
  returned. With the plan as it is now (obstacles_now: an obstacle moved), every anchor's cells take
  the change of the wall model's losses from the plan then to the plan now, and the map's cells not
  driven again whose centre lies where a moved obstacle stands now are dropped: the robot can no longer
  be there, and their stale field and radio would teach the model a place that is now steel.
  The field changes only where the robot drove again (an area test flags only driven cells).

Several new drives (a partial re-drive, then the follow-up drive magfuse.mapping.followup proposes) are
one new drive to check_map and update_map once merged by latest(): per cell, the later drive's
fingerprint wins.
"""

from __future__ import annotations

from dataclasses import replace
from functools import partial

import numpy as np
from scipy.optimize import least_squares

from magfuse.errors import UserError
from magfuse.mapping.binning import CellMap
from magfuse.mapping.change import ChangeReport, match_cells
from magfuse.mapping.walls import fit_walls


def _distance(xy: np.ndarray, pos: np.ndarray, node_z: float) -> np.ndarray:
    return np.maximum(np.sqrt(((xy - pos[:2]) ** 2).sum(axis=1) + (pos[2] - node_z) ** 2), 0.1)


def trend(xy: np.ndarray, p0: float, n: float, pos: np.ndarray, node_z: float) -> np.ndarray:
    """The log-distance trend P0 - 10 n log10(d) at xy of an anchor at pos."""
    return p0 - 10 * n * np.log10(_distance(xy, pos, node_z))


def _fit_fixed(xy, rssi, pos, node_z) -> tuple[float, float]:
    """(P0, n) of P = P0 - 10 n log10(d) at a known anchor position, least squares."""
    a = np.column_stack([np.ones(len(xy)), -10 * np.log10(_distance(xy, pos, node_z))])
    (p0, n), *_ = np.linalg.lstsq(a, rssi, rcond=None)
    return float(p0), float(n)


def locate_anchor(
    xy, rssi, start: np.ndarray, n_exp: float, node_z: float, bounds
) -> tuple[np.ndarray, float]:
    """An anchor's (x, y, z) (z kept from start) and P0 from the RSSI it gave at cell centres xy (or what
    toward() makes of it), with its path-loss exponent n_exp kept from the map (a part of the floor seldom
    spans the distances to fit n)."""

    def res(p):
        return p[2] - 10 * n_exp * np.log10(_distance(xy, np.array([p[0], p[1], start[2]]), node_z)) - rssi

    p0, _ = _fit_fixed(xy, rssi, start, node_z)
    lo, hi = [bounds[0], bounds[1], -200.0], [bounds[2], bounds[3], 50.0]
    fit = least_squares(res, np.clip([start[0], start[1], p0], lo, hi), bounds=(lo, hi), loss="soft_l1")
    return np.array([fit.x[0], fit.x[1], start[2]]), float(fit.x[2])


def update_map(
    old: CellMap,
    new: CellMap,
    rep: ChangeReport,
    node_z: float = 0.1,
    floor_box=None,
    anchor_at=None,
    obstacles=None,
    obstacles_now=None,
) -> tuple[CellMap, list[str]]:
    """The repaired map (measured cells of old and new; old's predicted cells are dropped) and one line
    per repair made. floor_box (x0, y0, x1, y1) bounds a moved anchor's estimated position (default: the
    maps' cells' extent); anchor_at {id: (x, y)} gives a moved anchor's new position instead (its P0 is
    then fitted to the new drive with the map's n). obstacles: the plan's obstacles (x0, y0, x1, y1); with
    them and every anchor's position known, a moved anchor is mended by the multi-wall model fitted to the
    map (magfuse.mapping.walls) instead of its log-distance trend alone. obstacles_now: the plan as it is
    now, the same obstacles in the same order, some moved since the map (a cabinet): every anchor's cells
    not driven again then take the change of the wall model's losses from the plan then to the plan now."""
    anchor_at = anchor_at or {}
    old = _rows(old, old.measured)
    n_measured = len(old)
    walls = None
    plan_moved = (
        obstacles_now is not None
        and obstacles is not None
        and tuple(map(tuple, obstacles_now)) != tuple(map(tuple, obstacles))
    )
    if (
        obstacles
        and np.isfinite(old.anchor_xyz).all()
        and (plan_moved or any("moved" in k for k in rep.flagged_anchors().values()))
    ):
        walls = fit_walls(old, obstacles, node_z)
    flags = rep.flagged_anchors()
    if plan_moved and obstacles is not None and obstacles_now is not None:
        old = _rows(old, ~_now_blocked(old, new, obstacles, obstacles_now))
    io, jn = match_cells(old, new)
    new_only = np.setdiff1d(np.flatnonzero(new.measured), jn)
    driven_old = np.zeros(len(old), dtype=bool)
    driven_old[io] = True
    notes = [f"{len(io)} cells replaced and {len(new_only)} added from the new drive"]
    if len(old) < n_measured:
        notes.append(
            f"{n_measured - len(old)} cells not driven again dropped: a moved obstacle stands there now"
        )

    rssi_new = new.rssi_mean.copy()
    anchor_xyz = old.anchor_xyz.copy()
    rssi_old = old.rssi_mean.copy()
    rssi_n, rssi_spread = old.rssi_n.copy(), old.rssi_spread.copy()
    und = ~driven_old
    xy_all = np.vstack([old.xy, new.xy])
    box = floor_box or (*xy_all.min(axis=0), *xy_all.max(axis=0))
    if plan_moved and walls is not None and obstacles_now is not None:
        now = replace(walls, boxes=tuple(tuple(float(v) for v in b) for b in obstacles_now))
        q = old.xy[und]
        for a in range(len(old.anchor_ids)):
            rssi_old[und, a] += now.predict(q, a, anchor_xyz[a]) - walls.predict(q, a, anchor_xyz[a])
        notes.append(
            f"obstacles moved in the plan: their fitted losses moved with them in the {int(und.sum())} cells "
            "not driven again"
        )
    for a, aid in enumerate(old.anchor_ids):
        kinds = flags.get(aid, set())
        level = rep.anchors.get(aid, {}).get("level", 0.0)
        if not kinds & {"level", "moved", "off"}:
            rssi_old[und, a] += level  # the map follows the anchor's level now (its drift since)
            continue
        if "off" in kinds:
            rssi_old[und, a], rssi_n[und, a], rssi_spread[und, a] = np.nan, 0, np.nan
            notes.append(f"anchor {aid}: off, not heard in the {int(und.sum())} cells not driven again")
        elif "moved" in kinds and walls is not None:
            xy_h, rssi_h, _, _ = evidence(old, new, a, walls, node_z)
            if aid in anchor_at:
                pos = np.array([*anchor_at[aid][:2], anchor_xyz[a, 2]])
                p0n = walls.fit_p0(xy_h, rssi_h, a, pos)
            else:
                pos, p0n = walls.locate(xy_h, rssi_h, a, anchor_xyz[a, 2], box)
            q = old.xy[und]
            rssi_old[und, a] += walls.predict(q, a, pos, p0n) - walls.predict(q, a, anchor_xyz[a])
            notes.append(
                f"anchor {aid}: moved, now {'given' if aid in anchor_at else 'estimated'} at ({pos[0]:.2f}, "
                f"{pos[1]:.2f}) m; its multi-wall model moved in the {int(und.sum())} cells not driven again"
            )
            anchor_xyz[a] = pos
        elif "moved" in kinds and np.isfinite(anchor_xyz[a]).all():
            xy_h, rssi_h, p0o, no = evidence(old, new, a, None, node_z)
            if aid in anchor_at:
                pos = np.array([*anchor_at[aid][:2], anchor_xyz[a, 2]])
                p0n = float(np.mean(rssi_h + 10 * no * np.log10(_distance(xy_h, pos, node_z))))
            else:
                pos, p0n = locate_anchor(xy_h, rssi_h, anchor_xyz[a], no, node_z, box)
            how = "given" if aid in anchor_at else "estimated"
            q = old.xy[und]
            shift = trend(q, p0n, no, pos, node_z) - trend(q, p0o, no, anchor_xyz[a], node_z)
            rssi_old[und, a] += shift
            notes.append(
                f"anchor {aid}: moved, now {how} at ({pos[0]:.2f}, {pos[1]:.2f}) m; its log-distance trend "
                f"moved in the {int(und.sum())} cells not driven again"
            )
            anchor_xyz[a] = pos
        else:
            rssi_old[und, a] += level
            notes.append(
                f"anchor {aid}: level {level:+.1f} dB added in the {int(und.sum())} cells not driven again"
            )

    def merged(o: np.ndarray, n_: np.ndarray) -> np.ndarray:
        out = o.copy()
        out[io] = n_[jn]
        return np.concatenate([out, n_[new_only]])

    fixed = replace(
        old,
        anchor_xyz=anchor_xyz,
        ij=merged(old.ij, new.ij),
        rssi_mean=merged(rssi_old, rssi_new),
        rssi_n=merged(rssi_n, new.rssi_n),
        rssi_spread=merged(rssi_spread, new.rssi_spread),
        mag_ut=merged(old.mag_ut, new.mag_ut),
        mag_n=merged(old.mag_n, new.mag_n),
        mag_spread_ut=merged(old.mag_spread_ut, new.mag_spread_ut),
        mag_overflow=merged(old.mag_overflow, new.mag_overflow),
        heading_deg=merged(old.heading_deg, new.heading_deg),
        t_ms=merged(old.t_ms, new.t_ms),
        predicted=np.full(len(old) + len(new_only), "", dtype=object),
    )
    return _rows(fixed, np.lexsort((fixed.ij[:, 1], fixed.ij[:, 0]))), notes


def heard(cm: CellMap, a: int) -> tuple[np.ndarray, np.ndarray]:
    """(xy, rssi) of cm's measured cells that hear anchor column a: what a moved anchor is located from."""
    h = ~np.isnan(cm.rssi_mean[:, a]) & cm.measured
    return cm.xy[h], cm.rssi_mean[h, a]


def evidence(
    old: CellMap, new: CellMap, a: int, walls=None, node_z: float = 0.1
) -> tuple[np.ndarray, np.ndarray, float, float]:
    """(xy, values, P0, n) a moved anchor column a is located from: toward() against the map's model of it
    at its old position, the multi-wall model walls (magfuse.mapping.walls) when given, else the
    log-distance trend fitted to the map's cells that hear it, whose P0 and n come with it (NaN with
    walls). update_map and magfuse.mapping.followup both locate on these."""
    was = old.anchor_xyz[a].copy()
    if walls is not None:
        return (*toward(old, new, a, partial(walls.predict, a=a, pos=was)), np.nan, np.nan)
    p0, n = _fit_fixed(*heard(old, a), was, node_z)
    return (*toward(old, new, a, partial(trend, p0=p0, n=n, pos=was, node_z=node_z)), p0, n)


def toward(old: CellMap, new: CellMap, a: int, model_then) -> tuple[np.ndarray, np.ndarray]:
    """(xy, values) from new's cells that hear anchor column a, what each says of a moved anchor's model at
    its new position: a cell the map heard it in too gives new - old + model_then(xy) (the map's local
    offset there, its fit's residual to model_then, taken out: much of it is the cell's, not the
    position's), a cell the map did not hear it in its RSSI. A moved anchor is located and its P0 fitted
    on these (located on the raw RSSI instead, lab-anchor-moved's west-quarter re-drive put it 2.5 m off;
    on these, 0.25 m)."""
    h = ~np.isnan(new.rssi_mean[:, a]) & new.measured
    xy, rssi = new.xy[h], new.rssi_mean[h, a]
    key = {tuple(c): k for k, c in enumerate(old.ij.tolist()) if old.measured[k]}
    rows = np.array([key.get(tuple(c), -1) for c in new.ij[h].tolist()], dtype=np.int64)
    was = np.where(rows >= 0, old.rssi_mean[np.maximum(rows, 0), a], np.nan)
    both = ~np.isnan(was)
    out = rssi.copy()
    out[both] = rssi[both] - was[both] + model_then(xy[both])
    return xy, out


def _now_blocked(old: CellMap, new: CellMap, obstacles, obstacles_now) -> np.ndarray:
    """(C,) bool: old's cells the new drive did not measure whose centre lies inside an obstacle's new
    place (the boxes of obstacles_now that differ from obstacles')."""
    io, _ = match_cells(old, new)
    out = np.zeros(len(old), dtype=bool)
    xy = old.xy
    for then, now in zip(obstacles, obstacles_now, strict=True):
        if tuple(then) != tuple(now):
            x0, y0, x1, y1 = now
            out |= (xy[:, 0] > x0) & (xy[:, 0] < x1) & (xy[:, 1] > y0) & (xy[:, 1] < y1)
    out[io] = False
    return out


def latest(drives: list[CellMap]) -> CellMap:
    """Several new drives of the same cells and anchors as one: each cell's fingerprint from the last drive
    that measured it (a follow-up after a re-drive), the cells in the order of the drive they come from."""
    last = drives[-1]
    for d in drives[:-1]:
        if abs(d.cell_m - last.cell_m) > 1e-9 or tuple(d.anchor_ids) != tuple(last.anchor_ids):
            raise UserError("the new drives are not binned alike: their cell sizes or anchors differ")
        if d.frame != last.frame:
            raise UserError(f"the new drives' fields are in different frames ({d.frame}, {last.frame})")
    seen: set = set()
    parts = []
    for d in reversed(drives):
        rows = [k for k, c in enumerate(d.ij.tolist()) if d.measured[k] and tuple(c) not in seen]
        seen.update(tuple(c) for c in d.ij[rows].tolist())
        parts.append(_rows(d, np.array(rows, dtype=np.int64)))
    parts.reverse()
    merged = {k: np.concatenate([getattr(p, k) for p in parts]) for k in ROW_FIELDS}
    return replace(last, **merged)


ROW_FIELDS = ("ij", "rssi_mean", "rssi_n", "rssi_spread", "mag_ut", "mag_n", "mag_spread_ut", "mag_overflow")
ROW_FIELDS += ("heading_deg", "t_ms", "predicted")


def _rows(cm: CellMap, rows: np.ndarray) -> CellMap:
    """cm with only the cells rows (a mask or indices), in that order."""
    return replace(cm, **{k: getattr(cm, k)[rows] for k in ROW_FIELDS})


__all__ = ["heard", "latest", "locate_anchor", "toward", "trend", "update_map"]
