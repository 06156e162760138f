"""Floor-plan drawing shared by the app's figures (evaluate, deploy) and the simulator's (sim/render.py).

The plan is taken duck-typed through the `Plan` protocol (a `magfuse.sim.scenario.Scenario` satisfies it),
so this module imports nothing of the simulator and the simulator may use it as a shared leaf.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol

from matplotlib.patches import Rectangle

_MATERIAL_COLOURS = {
    "glass": "#7fc8f8",
    "concrete": "#8d8d8d",
    "metal_cabinet": "#5b6c8f",
    "robotic_cell": "#e07a5f",
    "linear_rail": "#c44536",
    "table": "#c9a66b",
    "machine": "#6d597a",
}


class _Named(Protocol):
    @property
    def name(self) -> str: ...


class PlanObstacle(Protocol):
    """A wall segment (x0,y0)-(x1,y1) or a rectangle, drawn in its material's colour."""

    @property
    def name(self) -> str: ...
    @property
    def material(self) -> _Named: ...
    @property
    def x0(self) -> float: ...
    @property
    def y0(self) -> float: ...
    @property
    def x1(self) -> float: ...
    @property
    def y1(self) -> float: ...
    @property
    def is_wall(self) -> bool: ...


class PlanAnchor(Protocol):
    @property
    def id(self) -> int: ...
    @property
    def x(self) -> float: ...
    @property
    def y(self) -> float: ...


class Plan(Protocol):
    """What a floor plan needs of a scenario: its extent, obstacles and anchors."""

    @property
    def width_m(self) -> float: ...
    @property
    def depth_m(self) -> float: ...
    @property
    def obstacles(self) -> Sequence[PlanObstacle]: ...
    @property
    def anchors(self) -> Sequence[PlanAnchor]: ...


def draw_plan(ax: Any, scn: Plan, label: bool = True) -> None:
    """Walls, obstacles (by material) and anchors (black squares, as in the paper) on an axis."""
    ax.add_patch(Rectangle((0, 0), scn.width_m, scn.depth_m, fill=False, lw=1.5, ec="black"))
    for ob in scn.obstacles:
        colour = _MATERIAL_COLOURS.get(ob.material.name, "#bbbbbb")
        if ob.is_wall:
            ax.plot([ob.x0, ob.x1], [ob.y0, ob.y1], color=colour, lw=4, solid_capstyle="butt")
        else:
            ax.add_patch(
                Rectangle((ob.x0, ob.y0), ob.x1 - ob.x0, ob.y1 - ob.y0, fc=colour, ec="black", lw=0.5)
            )
            if label:
                ax.text(
                    (ob.x0 + ob.x1) / 2, (ob.y0 + ob.y1) / 2, ob.name, ha="center", va="center", fontsize=6
                )
    for a in scn.anchors:
        ax.add_patch(Rectangle((a.x - 0.1, a.y - 0.1), 0.2, 0.2, fc="black"))
        if label:
            ax.annotate(f"AP{a.id}", (a.x, a.y), xytext=(4, 4), textcoords="offset points", fontsize=8)
    ax.set_xlim(-0.1, scn.width_m + 0.1)
    ax.set_ylim(-0.1, scn.depth_m + 0.1)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def covariance_ellipse(x: float, y: float, cov, n_sigma: float = 2.0) -> tuple[float, float, float]:
    """(width, height, angle in degrees) of the n_sigma ellipse of cov = (cxx, cxy, cyy) at (x, y)."""
    import numpy as np

    c = np.array([[cov[0], cov[1]], [cov[1], cov[2]]], dtype=float)
    w, v = np.linalg.eigh(c)
    w = np.sqrt(np.maximum(w, 0.0))
    return (
        2 * n_sigma * float(w[1]),
        2 * n_sigma * float(w[0]),
        float(np.degrees(np.arctan2(v[1, 1], v[0, 1]))),
    )


def draw_track(
    ax: Any,
    fixes=None,
    filtered=None,
    cov=None,
    truth=None,
    every: int = 4,
    n_sigma: float = 2.0,
) -> None:
    """A robot's track on an axis: the single-shot fixes (grey dots), the filtered track (a line), every
    `every`-th filtered position's n_sigma covariance ellipse (cov rows (cxx, cxy, cyy)) and the true path,
    each where given ((N, 2) arrays)."""
    from matplotlib.patches import Ellipse

    if truth is not None and len(truth):
        ax.plot(truth[:, 0], truth[:, 1], "-", color="black", lw=1.0, label="true path")
    if fixes is not None and len(fixes):
        ax.plot(fixes[:, 0], fixes[:, 1], ".", color="#999999", ms=3, label="fixes")
    if filtered is not None and len(filtered):
        ax.plot(filtered[:, 0], filtered[:, 1], "-", color="C1", lw=1.2, label="filtered")
        if cov is not None:
            for k in range(0, len(filtered), max(1, every)):
                w, h, ang = covariance_ellipse(filtered[k, 0], filtered[k, 1], cov[k], n_sigma)
                ax.add_patch(
                    Ellipse((filtered[k, 0], filtered[k, 1]), w, h, angle=ang, fill=False, ec="C1", lw=0.5)
                )
    ax.set_aspect("equal")
    ax.legend(fontsize=7, loc="upper right")
