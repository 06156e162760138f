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
