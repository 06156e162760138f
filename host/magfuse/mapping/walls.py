"""The plan's obstacles in a radio map: a multi-wall log-distance model (Motley-Keenan) fitted to the map.

    model = fit_walls(cm, boxes)                 # boxes: the plan's obstacles, (x0, y0, x1, y1) each
    rssi = model.predict(xy, a, pos)             # anchor column a's modelled RSSI at xy with it at pos
    pos = model.locate(xy, rssi, a, bounds)      # where anchor a stands, from the RSSI it gave at xy

The model of anchor a at a cell c is P0_a - 10 n_a log10(d_ac / 1 m) - sum_k L_k X_ack: d the 3D distance
from the anchor to the node's sensor (node_z above the floor, floored at 0.1 m), X_ack whether the direct
path in the plan crosses obstacle k (an anchor standing against or inside a box does not send through
it), L_k >= 0 the obstacle's loss, shared by every anchor. It is fitted to every measured cell and heard
anchor of the map at once by bounded linear least squares (scipy.optimize.lsq_linear), so the losses are
learnt from the map, not taken from any material table. `magfuse map update` uses it to move a moved
anchor's radio map: what the walls took at the old position is given back and what they take at the new
one is taken (docs/mapping.md, "Change detection and repair").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import lsq_linear

from magfuse.mapping.binning import CellMap

LOCATE_STEP_M = 0.1  # locate(): the candidate positions' lattice


def plan_boxes(scn) -> tuple:
    """A site plan's (magfuse.sim.scenario.Scenario's) obstacles as the boxes (x0, y0, x1, y1) this takes."""
    return tuple((o.x0, o.y0, o.x1, o.y1) for o in scn.obstacles)


def crossings(xy: np.ndarray, pos: np.ndarray, boxes) -> np.ndarray:
    """(N, K) bool: the plan path from each point xy (N, 2) to the transmitter at pos (3,) crosses box k."""
    out = np.zeros((len(xy), len(boxes)), dtype=bool)
    for k, (x0, y0, x1, y1) in enumerate(boxes):
        if x0 - 1e-9 <= pos[0] <= x1 + 1e-9 and y0 - 1e-9 <= pos[1] <= y1 + 1e-9:
            continue
        out[:, k] = _through(xy, pos[:2], (x0, y0), (x1, y1))
    return out


def _through(p: np.ndarray, q: np.ndarray, lo, hi) -> np.ndarray:
    """(N,) bool: the segment from each p (N, 2) to q (2,) meets the box [lo, hi]."""
    return _through_many(p, np.asarray(q)[None, :], lo, hi)[0]


def _through_many(p: np.ndarray, q: np.ndarray, lo, hi) -> np.ndarray:
    """(M, N) bool: the segment from each p (N, 2) to each q (M, 2) meets the box [lo, hi]: the parameter
    range t in [0, 1] in which the segment lies between the box's faces, intersected over both axes, is
    not empty."""
    d = q[:, None, :] - p[None, :, :]
    lo, hi = np.asarray(lo)[None, None, :], np.asarray(hi)[None, None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        a, b = (lo - p[None]) / d, (hi - p[None]) / d
    flat = np.abs(d) < 1e-12  # parallel to the faces: inside their slab for every t, or for none
    inside = (p[None] >= lo) & (p[None] <= hi)
    enter = np.where(flat, np.where(inside, -np.inf, np.inf), np.minimum(a, b)).max(axis=-1)
    leave = np.where(flat, np.where(inside, np.inf, -np.inf), np.maximum(a, b)).min(axis=-1)
    return np.maximum(enter, 0.0) <= np.minimum(leave, 1.0)


def _log_d(xy: np.ndarray, pos: np.ndarray, node_z: float) -> np.ndarray:
    d = np.sqrt(((xy - pos[:2]) ** 2).sum(axis=-1) + (pos[2] - node_z) ** 2)
    return np.log10(np.maximum(d, 0.1))


@dataclass
class WallModel:
    boxes: tuple  # the plan's obstacles, (x0, y0, x1, y1)
    p0: np.ndarray  # (A,) dBm at 1 m
    n: np.ndarray  # (A,) path-loss exponent
    loss_db: np.ndarray  # (K,) each obstacle's loss
    node_z: float
    rms_db: float  # the fit's residual rms over the map's cells

    def predict(self, xy: np.ndarray, a: int, pos: np.ndarray, p0: float | None = None) -> np.ndarray:
        """(N,) anchor column a's model at xy with the anchor at pos (its P0 unless p0 is given)."""
        walls = crossings(xy, pos, self.boxes).astype(float) @ self.loss_db
        return (self.p0[a] if p0 is None else p0) - 10 * self.n[a] * _log_d(xy, pos, self.node_z) - walls

    def fit_p0(self, xy: np.ndarray, rssi: np.ndarray, a: int, pos: np.ndarray) -> float:
        """Anchor column a's P0 that best fits rssi at xy with the anchor at pos (its n and the walls kept)."""
        return float(np.mean(rssi - self.predict(xy, a, pos, p0=0.0)))

    def locate(self, xy: np.ndarray, rssi: np.ndarray, a: int, z: float, bounds) -> tuple[np.ndarray, float]:
        """((x, y, z), P0): the position on a LOCATE_STEP_M lattice over bounds (x0, y0, x1, y1), at height
        z, whose model (P0 and n fitted there, sse_lattice) leaves the least squared residual to rssi at
        xy, and the P0 that fits there with the map's n (what predict takes)."""
        cand, sse = self.sse_lattice(xy, rssi, a, z, bounds)
        pos = np.array([*cand[int(np.argmin(sse))], z])
        return pos, self.fit_p0(xy, rssi, a, pos)

    def sse_lattice(
        self, xy: np.ndarray, rssi: np.ndarray, a: int, z: float, bounds
    ) -> tuple[np.ndarray, np.ndarray]:
        """(positions (M, 2), SSE (M,)) over the LOCATE_STEP_M lattice of bounds: for each candidate position
        of anchor column a at height z, the squared residual to rssi at xy of its model with P0 and n fitted
        there (the walls' losses kept). n is fitted, not kept from the map, because the map's n was fitted
        at the old position: near the new one it is wrong by the multipath there, and with it kept the
        cells nearest a candidate outweighed the rest (lab-anchor-moved's follow-up drive round its new
        place put it 0.4 m off, with n fitted 0.15 m). magfuse.mapping.followup draws its uncertainty
        region on these."""
        gx = np.arange(bounds[0], bounds[2] + 1e-9, LOCATE_STEP_M)
        gy = np.arange(bounds[1], bounds[3] + 1e-9, LOCATE_STEP_M)
        cand = np.array([(x, y) for x in gx for y in gy]).reshape(-1, 2)
        sse = np.empty(len(cand))
        for s in range(0, len(cand), 512):  # candidates in chunks, each a least-squares line in log d
            c = cand[s : s + 512]
            walls = np.zeros((len(c), len(xy)))
            for k, (x0, y0, x1, y1) in enumerate(self.boxes):
                away = ~(
                    (c[:, 0] >= x0 - 1e-9)
                    & (c[:, 0] <= x1 + 1e-9)
                    & (c[:, 1] >= y0 - 1e-9)
                    & (c[:, 1] <= y1 + 1e-9)
                )
                walls += self.loss_db[k] * (_through_many(xy, c, (x0, y0), (x1, y1)) & away[:, None])
            d2 = ((xy[None, :, :] - c[:, None, :]) ** 2).sum(axis=-1) + (z - self.node_z) ** 2
            u = -10 * np.log10(np.maximum(np.sqrt(d2), 0.1))
            v = rssi[None, :] + walls
            uc, vc = u - u.mean(axis=1, keepdims=True), v - v.mean(axis=1, keepdims=True)
            suu = (uc**2).sum(axis=1)
            slope = np.where(suu > 0, (uc * vc).sum(axis=1) / np.where(suu > 0, suu, 1.0), 0.0)
            sse[s : s + 512] = ((vc - slope[:, None] * uc) ** 2).sum(axis=1)
        return cand, sse


def fit_walls(cm: CellMap, boxes, node_z: float = 0.1) -> WallModel:
    """The multi-wall model of the module docstring, fitted to cm's measured cells (every anchor's
    position must be known)."""
    boxes = tuple(tuple(float(v) for v in b) for b in boxes)
    m = cm.measured
    xy, rssi = cm.xy[m], cm.rssi_mean[m]
    n_a, n_k = len(cm.anchor_ids), len(boxes)
    rows, y = [], []
    for a in range(n_a):
        heard = ~np.isnan(rssi[:, a])
        pos = cm.anchor_xyz[a]
        block = np.zeros((int(heard.sum()), 2 * n_a + n_k))
        block[:, a] = 1.0
        block[:, n_a + a] = -10 * _log_d(xy[heard], pos, node_z)
        block[:, 2 * n_a :] = -crossings(xy[heard], pos, boxes).astype(float)
        rows.append(block)
        y.append(rssi[heard, a])
    A, b = np.vstack(rows), np.concatenate(y)
    lo = np.r_[np.full(2 * n_a, -np.inf), np.zeros(n_k)]
    fit = lsq_linear(A, b, bounds=(lo, np.full(2 * n_a + n_k, np.inf)))
    rms = float(np.sqrt(np.mean((A @ fit.x - b) ** 2)))
    return WallModel(boxes, fit.x[:n_a], fit.x[n_a : 2 * n_a], fit.x[2 * n_a :], node_z, rms)


__all__ = ["WallModel", "crossings", "fit_walls", "plan_boxes"]
