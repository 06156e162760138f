"""Figures of a scenario in the manner of the paper's Figs. 2-8: plan, RSSI and field heatmaps, |B| histogram."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from magfuse.plots import draw_plan  # noqa: E402
from magfuse.sim.scenario import Scenario  # noqa: E402


def grid_image(
    xy: np.ndarray, values: np.ndarray, step: float
) -> tuple[np.ndarray, tuple[float, float, float, float]]:
    """Lay point values on the survey grid as an image; cells without a point are NaN (white)."""
    ix = np.round((xy[:, 0] - xy[:, 0].min()) / step).astype(int)
    iy = np.round((xy[:, 1] - xy[:, 1].min()) / step).astype(int)
    img = np.full((iy.max() + 1, ix.max() + 1), np.nan)
    img[iy, ix] = values
    h = step / 2
    extent = (xy[:, 0].min() - h, xy[:, 0].max() + h, xy[:, 1].min() - h, xy[:, 1].max() + h)
    return img, extent


def heatmap(path: Path, scn: Scenario, xy, values, step: float, title: str, unit: str) -> None:
    fig, ax = plt.subplots(figsize=(7, 7 * scn.depth_m / scn.width_m + 0.8))
    img, extent = grid_image(xy, values, step)
    im = ax.imshow(img, origin="lower", extent=extent, cmap="viridis", interpolation="nearest")
    draw_plan(ax, scn, label=False)
    ax.set_title(title)
    fig.colorbar(im, ax=ax, label=unit, shrink=0.8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def render_survey(
    out: Path,
    scn: Scenario,
    xy: np.ndarray,
    rssi: np.ndarray,
    b_ut: np.ndarray,
    anchor_ids,
    step: float,
    source: str,
) -> list[Path]:
    """Write the paper-style figures of surveyed grid points: mean RSSI (N, A) dBm, field b_ut (N, 3) uT."""
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []

    fig, ax = plt.subplots(figsize=(7, 7 * scn.depth_m / scn.width_m + 0.6))
    draw_plan(ax, scn)
    ax.plot(xy[:, 0], xy[:, 1], ".", ms=1.5, color="#444444")
    if scn.building is not None:  # the building's Wi-Fi access points, a marker colour per floor
        for f in range(scn.building.floors):
            aps = [a for a in scn.building.access_points if a.floor == f]
            ax.plot([a.x for a in aps], [a.y for a in aps], "^", ms=5, label=f"Wi-Fi APs, floor {f}")
        ax.legend(loc="lower right", fontsize=6, framealpha=0.8)
    ax.set_title(f"{scn.name}: floor plan, anchors and {len(xy)} grid points ({source})")
    fig.tight_layout()
    written.append(out / "plan.png")
    fig.savefig(written[-1], dpi=110)
    plt.close(fig)

    for j, aid in enumerate(anchor_ids):
        written.append(out / f"rssi_ap{aid}.png")
        heatmap(written[-1], scn, xy, rssi[:, j], step, f"{scn.name}: mean RSSI of AP{aid} ({source})", "dBm")

    comps = {
        "bx": b_ut[:, 0],
        "by": b_ut[:, 1],
        "bz": b_ut[:, 2],
        "bxy": np.hypot(b_ut[:, 0], b_ut[:, 1]),
        "bxyz": np.linalg.norm(b_ut, axis=1),
    }
    for name, v in comps.items():
        written.append(out / f"mag_{name}.png")
        heatmap(written[-1], scn, xy, v, step, f"{scn.name}: {name.upper()} ({source})", "uT")

    fig, ax = plt.subplots(figsize=(6, 4))
    v = comps["bxyz"][np.isfinite(comps["bxyz"])]
    ax.hist(v, bins=40, color="#3d5a80")
    ax.set_xlabel("Bxyz [uT]")
    ax.set_ylabel("points")
    ax.set_title(f"{scn.name}: Bxyz histogram (mean {v.mean():.1f}, std {v.std():.2f} uT)")
    fig.tight_layout()
    written.append(out / "mag_bxyz_hist.png")
    fig.savefig(written[-1], dpi=110)
    plt.close(fig)
    return written
