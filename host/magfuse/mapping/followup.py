"""Where to drive next: the follow-up drive a change report calls for, before the map is repaired.

    rep = check_map(old, new)                                      # magfuse.mapping.change
    boxes = propose_follow_up(old, new, rep, floor=(0, 0, 12, 8), obstacles=plan_boxes(scn))
    print(format_follow_up(boxes, floor))                          # `--box x0,y0,x1,y1` per drive

A partial re-drive measures what changed in the part it drove; two findings need the robot elsewhere
(docs/mapping.md, "The follow-up drive"):

- **an anchor moved**: its new position is located from the re-drive (magfuse.mapping.update's locator:
  the multi-wall model with the plan's obstacles, else the log-distance trend), often metres away from
  where the robot drove, and the map near the new position, its multipath, is only measured by driving
  there. The box holds the located position's uncertainty region (with the wall model: the lattice
  positions whose squared residual is within the chi-square quantile CHI2_LEVEL of 2 degrees of freedom
  of the best, scaled by the best's residual variance) and at least ANCHOR_RADIUS_M round the position:
  far enough to reach the obstacles whose shadow the anchor now casts (in the lab, 1.5 m stopped short of
  the steel workbench south of the moved anchor, and the re-location from both drives was 0.35 m off).
- **an area changed** (an obstacle moved): the flagged tiles and AREA_MARGIN_M round them, since the
  field of a moved obstacle and the radio shadow it casts reach beyond the cells whose test flagged.

Each box is clipped to the floor; boxes that overlap are merged into their bounding box. An anchor found
off or re-powered changes everywhere alike: the re-drive measured that, and no follow-up is proposed for
it; nothing is proposed when nothing was flagged.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2

from magfuse.mapping.binning import CellMap
from magfuse.mapping.change import ChangeReport
from magfuse.mapping.update import _rows, evidence, locate_anchor
from magfuse.mapping.walls import fit_walls

ANCHOR_RADIUS_M = 2.5  # a moved anchor's box reaches at least this far round its located position
AREA_MARGIN_M = 1.0  # a changed area's box: this much beyond its flagged tiles
CHI2_LEVEL = 0.99  # the located position's uncertainty region


@dataclass
class FollowUp:
    box: tuple[float, float, float, float]  # x0, y0, x1, y1 m, clipped to the floor
    why: str

    def area_m2(self) -> float:
        return (self.box[2] - self.box[0]) * (self.box[3] - self.box[1])

    def arg(self) -> str:
        """The box as the drive options take it (`map check` / `map update --from-sim ... --box`)."""
        return "--box " + ",".join(f"{v:.2f}".rstrip("0").rstrip(".") for v in self.box)


def _clip(box, floor) -> tuple[float, float, float, float]:
    return (
        float(max(box[0], floor[0])),
        float(max(box[1], floor[1])),
        float(min(box[2], floor[2])),
        float(min(box[3], floor[3])),
    )


def _grow(box, m: float) -> tuple[float, float, float, float]:
    return (box[0] - m, box[1] - m, box[2] + m, box[3] + m)


def _round_out(box, step: float = 0.1) -> tuple[float, float, float, float]:
    lo = np.floor(np.asarray(box[:2]) / step + 1e-9) * step
    hi = np.ceil(np.asarray(box[2:]) / step - 1e-9) * step
    return (round(float(lo[0]), 6), round(float(lo[1]), 6), round(float(hi[0]), 6), round(float(hi[1]), 6))


def locate_region(
    old: CellMap, new: CellMap, a: int, floor, obstacles=None, node_z: float = 0.1
) -> tuple[np.ndarray, tuple[float, float, float, float] | None]:
    """(x, y, z) of anchor column a located from new's cells that hear it, and the bounding box of its
    uncertainty region (module docstring; None without the wall model, which gives no residual surface)."""
    z, was = float(old.anchor_xyz[a, 2]), old.anchor_xyz[a]
    if obstacles and np.isfinite(old.anchor_xyz).all():
        walls = fit_walls(old, obstacles, node_z)
        xy, rssi, _, _ = evidence(old, new, a, walls, node_z)
        cand, sse = walls.sse_lattice(xy, rssi, a, z, floor)
        k = int(np.argmin(sse))
        var = sse[k] / max(len(rssi) - 4, 1)
        inside = cand[sse <= sse[k] + var * chi2.isf(1 - CHI2_LEVEL, 2)]
        lo, hi = inside.min(axis=0), inside.max(axis=0)
        return np.array([*cand[k], z]), (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))
    xy, rssi, _, n_exp = evidence(old, new, a, None, node_z)
    pos, _ = locate_anchor(xy, rssi, was, n_exp, node_z, floor)
    return pos, None


def propose_follow_up(
    old: CellMap, new: CellMap, rep: ChangeReport, floor, obstacles=None, node_z: float = 0.1
) -> list[FollowUp]:
    """The follow-up drives rep's findings call for (module docstring), each a box on floor (x0, y0, x1,
    y1); obstacles: the plan's, for the wall model's location of a moved anchor."""
    out: list[FollowUp] = []
    measured = old.measured
    if not measured.all():
        old = _rows(old, measured)
    for f in rep.findings:
        if f.kind != "moved" or f.anchor is None:
            continue
        a = list(old.anchor_ids).index(f.anchor)
        if not np.isfinite(old.anchor_xyz[a]).all():
            continue  # the map does not say where it stood: no model to locate it with
        pos, region = locate_region(old, new, a, floor, obstacles, node_z)
        r = ANCHOR_RADIUS_M
        box = (pos[0] - r, pos[1] - r, pos[0] + r, pos[1] + r)
        if region is not None:
            box = (
                min(box[0], region[0]),
                min(box[1], region[1]),
                max(box[2], region[2]),
                max(box[3], region[3]),
            )
        out.append(
            FollowUp(
                _clip(_round_out(box), floor),
                f"anchor {f.anchor} moved, located at ({pos[0]:.2f}, {pos[1]:.2f}) m: drive where it stands now",
            )
        )
    areas = rep.areas()
    if areas:
        lo, hi = np.min([a[:2] for a in areas], axis=0), np.max([a[2:] for a in areas], axis=0)
        box = _grow((*lo, *hi), AREA_MARGIN_M)
        out.append(
            FollowUp(
                _clip(_round_out(box), floor),
                f"the field changed at x {lo[0]:.1f}-{hi[0]:.1f} m, y {lo[1]:.1f}-{hi[1]:.1f} m: drive it and "
                f"{AREA_MARGIN_M:g} m round it",
            )
        )
    return _merge(out)


def _merge(boxes: list[FollowUp]) -> list[FollowUp]:
    """Overlapping boxes as one, their bounding box, their reasons joined."""
    out: list[FollowUp] = []
    for b in boxes:
        for k, o in enumerate(out):
            if b.box[0] < o.box[2] and o.box[0] < b.box[2] and b.box[1] < o.box[3] and o.box[1] < b.box[3]:
                lo = (min(b.box[0], o.box[0]), min(b.box[1], o.box[1]))
                hi = (max(b.box[2], o.box[2]), max(b.box[3], o.box[3]))
                out[k] = FollowUp((*lo, *hi), f"{o.why}; {b.why}")
                break
        else:
            out.append(b)
    return out


def floor_area(floor) -> float:
    return (floor[2] - floor[0]) * (floor[3] - floor[1])


def format_follow_up(boxes: list[FollowUp], floor) -> str:
    """One line per proposed drive: its box as the drive options take it, its share of the floor, why."""
    if not boxes:
        return "follow-up drive: none needed"
    total = sum(b.area_m2() for b in boxes) / floor_area(floor)
    lines = [
        f"follow-up drive ({100 * total:.0f} % of the floor), then map update with it beside this drive:"
    ]
    for b in boxes:
        lines.append(f"  {b.arg()}  ({100 * b.area_m2() / floor_area(floor):.0f} % of the floor): {b.why}")
    return "\n".join(lines)


__all__ = [
    "ANCHOR_RADIUS_M",
    "AREA_MARGIN_M",
    "CHI2_LEVEL",
    "FollowUp",
    "floor_area",
    "format_follow_up",
    "locate_region",
    "propose_follow_up",
]
