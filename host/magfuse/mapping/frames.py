"""Frames: the 2D Helmert (similarity) transform from a robot's local map frame to the site's plan frame.

    h = fit_helmert(local_xy, site_xy)       # two or more control points, each known in both frames
    h.scale, h.rotation_deg, h.shift         # site = scale R(rotation) local + shift
    h.residuals_m, h.rms_m                   # per control point, after the fit
    site = h.apply(local)                    # (N, 2)
    h = read_control_points("control.csv")   # local_x,local_y,site_x,site_y per line, then fit

The model (seed 002, Tang et al., eq. 2, the four-parameter similarity): site = s R(theta) local + t, with
R(theta) the anticlockwise rotation (the plan's heading convention; eq. 2's alpha is -theta and its 1 + m
is s). It is linear in a = s cos theta, b = s sin theta, tx, ty:

    x' = a x - b y + tx,   y' = b x + a y + ty

so the least-squares fit over N control points is one linear solve of 2N equations in 4 unknowns. With two
points the fit is exact (residuals 0); with more the residuals say how well the frames agree.

Degenerate control points are refused in one sentence (HelmertError): fewer than two points, or two
points that coincide in either frame (within COINCIDENT_M; a duplicate point adds no information and two
distinct points are the minimum). Collinear points are fine: a similarity has no shear to be undetermined.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from magfuse.errors import UserError

COINCIDENT_M = 1e-3


class HelmertError(UserError):
    """Control points from which no similarity transform can be fitted."""


@dataclass(frozen=True)
class Helmert:
    """A fitted 2D similarity: site = scale R(rotation) local + shift."""

    scale: float
    rotation_rad: float
    shift: tuple[float, float]
    residuals_m: np.ndarray  # (N,) the distance between each control point's site position and its fit
    n_points: int

    @property
    def rotation_deg(self) -> float:
        return math.degrees(self.rotation_rad)

    @property
    def rms_m(self) -> float:
        return float(np.sqrt(np.mean(self.residuals_m**2)))

    def apply(self, xy) -> np.ndarray:
        """(N, 2) local positions in the site frame."""
        p = np.atleast_2d(np.asarray(xy, dtype=float))
        c, s = math.cos(self.rotation_rad), math.sin(self.rotation_rad)
        x, y = p[:, 0], p[:, 1]
        k = self.scale
        return np.column_stack([k * (c * x - s * y) + self.shift[0], k * (s * x + c * y) + self.shift[1]])

    def describe(self) -> str:
        """One line: the parameters and the residuals."""
        return (
            f"scale {self.scale:.6f}, rotation {self.rotation_deg:.4f} deg, shift ({self.shift[0]:.4f}, "
            f"{self.shift[1]:.4f}) m; {self.n_points} control points, residual rms {self.rms_m:.4f} m, "
            f"max {float(self.residuals_m.max()):.4f} m"
        )

    def to_text(self) -> str:
        """The frame note a survey made through this transform carries (docs/mapping.md, "Frames")."""
        return (
            f"frame: site (from local by helmert scale={self.scale!r} rotation_deg={self.rotation_deg!r} "
            f"shift=({self.shift[0]!r}, {self.shift[1]!r}) rms_m={self.rms_m!r} points={self.n_points})"
        )


def fit_helmert(local_xy, site_xy) -> Helmert:
    """The least-squares similarity taking local_xy (N, 2) onto site_xy (N, 2); HelmertError if degenerate."""
    lo = np.atleast_2d(np.asarray(local_xy, dtype=float))
    si = np.atleast_2d(np.asarray(site_xy, dtype=float))
    if lo.shape != si.shape or lo.ndim != 2 or lo.shape[1] != 2:
        raise HelmertError(f"control points pair local and site (x, y); got {lo.shape} and {si.shape}")
    n = len(lo)
    if not (np.isfinite(lo).all() and np.isfinite(si).all()):
        raise HelmertError("every control point's coordinates must be finite numbers")
    if n < 2:
        raise HelmertError(f"a Helmert transform needs at least 2 control points, not {n}")
    for name, p in (("local", lo), ("site", si)):
        d = np.hypot(*(p[:, None, :] - p[None, :, :]).transpose(2, 0, 1))
        i, j = np.triu_indices(n, 1)
        close = d[i, j] < COINCIDENT_M
        if close.any():
            k = int(np.argmax(close))
            raise HelmertError(
                f"control points {i[k] + 1} and {j[k] + 1} coincide in the {name} frame (within "
                f"{COINCIDENT_M * 1000:g} mm); every control point must be a distinct place"
            )
    x, y = lo[:, 0], lo[:, 1]
    one, zero = np.ones(n), np.zeros(n)
    A = np.vstack([np.column_stack([x, -y, one, zero]), np.column_stack([y, x, zero, one])])
    rhs = np.r_[si[:, 0], si[:, 1]]
    (a, b, tx, ty), *_ = np.linalg.lstsq(A, rhs, rcond=None)
    h = Helmert(float(math.hypot(a, b)), float(math.atan2(b, a)), (float(tx), float(ty)), np.zeros(n), n)
    res = np.hypot(*(h.apply(lo) - si).T)
    return Helmert(h.scale, h.rotation_rad, h.shift, res, n)


def read_control_points(path: str | os.PathLike) -> Helmert:
    """Fit the transform of a control-point CSV: a header `local_x,local_y,site_x,site_y`, one point a line
    (metres; blank lines and lines starting with # skipped); one sentence for a malformed file."""
    import csv

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise HelmertError(f"there is no control-point file {path}") from None
    except (IsADirectoryError, UnicodeDecodeError, OSError):
        raise HelmertError(f"cannot read {path} as a control-point CSV (UTF-8 text)") from None
    rows = [
        (k, r)
        for k, r in enumerate(csv.reader(text.splitlines()), start=1)
        if r and any(c.strip() for c in r) and not r[0].lstrip().startswith("#")
    ]
    want = ["local_x", "local_y", "site_x", "site_y"]
    if not rows or [c.strip().lower() for c in rows[0][1]] != want:
        raise HelmertError(f"{path} must begin with the header {','.join(want)}")
    pts = []
    for k, r in rows[1:]:
        try:
            vals = [float(c) for c in r]
        except ValueError:
            vals = []
        if len(vals) != 4 or not all(math.isfinite(v) for v in vals):
            raise HelmertError(f"{path} line {k}: a control point is four finite numbers, not {','.join(r)}")
        pts.append(vals)
    p = np.array(pts, dtype=float).reshape(-1, 4)
    return fit_helmert(p[:, :2], p[:, 2:])


def survey_frame(notes: str | None) -> str:
    """The frame a survey's notes name ("site" or "local"); a survey without a frame note is in the site
    frame (every survey magfuse made before mapping was: plans are drawn on the site's plan)."""
    for line in (notes or "").splitlines():
        if line.startswith("frame: "):
            return line[len("frame: ") :].split(" ", 1)[0]
    return "site"
