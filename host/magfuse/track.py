"""The node's tracking filters on the host: the twin of firmware/lib/track.py (magfuse.fw.track).

    from magfuse import track
    params = track.TrackParams.from_dict(bundle.get("track"))    # defaults for what is absent
    spec = track.GridSpec.from_cells(centroids_m, cell_m)          # an mlp-cells model's cells
    f = track.GridFilter(spec, params)
    x, y, (cxx, cxy, cyy), flags = f.step(logits, dt_s, odo=None)   # one fix of the cells head
    k = track.KalmanFilter(params)
    x, y, cov, flags = k.step((x_m, y_m), (cxx, cxy, cyy), dt_s, odo=None)   # one fix of the position head
    f.reset()                                                      # a new track: the next step restarts

    logits = track.logits_from_probs(p)          # a float model's softmax probabilities -> integer logits
    logits = track.logits_from_logits(z)         # ... or its float logits (natural log units)
    f = track.filter_for(mlpq_model)             # an int8 artifact's filter, its tracking section's parameters

Arguments as on the node: `logits` the C integer cell logits of the int8 model (1/1024 of a base-2 exponent,
`mlpq.Model.cell_logits()`), or those of a float model through logits_from_probs / logits_from_logits;
`dt_s` the seconds since the previous fix; `odo` = (dx_m, dy_m), the robot's displacement since the
previous fix in the plan (world) frame, or None. flags are wirepos.FLAG_FILTERED, FLAG_REINIT (the filter
started from this fix: the first one, or after `reinit_after` outliers in a row) and FLAG_OUTLIER (the fix
was gated out; the output is the prediction).

The parameters (TrackParams, the bundle's "track" dict, the artifact's tracking section,
docs/model-format.md): `temperature` (the cells' probabilities are raised to it), `v_max_mps` (the random
walk without odometry, and the Kalman filter's speed bound), `q` (process noise: m^2/s of random walk on
the grid, m^2/s^3 of white acceleration for the Kalman filter), `gate` (a Mahalanobis distance^2), and
`odo_sigma_frac` (odometry's displacement error per metre travelled), `reinit_after` (outliers in a row
before a restart).

Both filters are the node's own classes (magfuse.fw.trackgrid.GridFilter and magfuse.fw.trackkf.KalmanFilter,
integers only), the grid's built from a GridSpec and fed numpy logits, so they give the node's numbers
exactly. tests/test_track.py holds them to tests/vectors/track.json, and tests/test_trackkf.py the Kalman
filter's integers to the same filter in floats (its 4 x 4 matrices, docs/model-format.md "Tracking").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from magfuse.errors import UserError
from magfuse.fw import mlpq, trackgrid, trackkf
from magfuse.fw.track import DEFAULTS, LATTICE_MAX

__all__ = [
    "GridFilter",
    "GridSpec",
    "KalmanFilter",
    "TrackParams",
    "filter_for",
    "logits_from_logits",
    "logits_from_probs",
]


@dataclass(frozen=True)
class TrackParams:
    temperature: float = DEFAULTS[0]
    v_max_mps: float = DEFAULTS[1]
    q: float = DEFAULTS[2]
    gate: float = DEFAULTS[3]
    odo_sigma_frac: float = DEFAULTS[4]
    reinit_after: int = DEFAULTS[5]

    @classmethod
    def from_dict(cls, d: dict | None) -> TrackParams:
        """The parameters of a bundle's "track" dict; a key absent takes its default, "fitted" (a note of
        how they were fitted), "compass" (the compass's part, compasstrack.section) and "field" (the field map's,
        fieldmatch.section) are not the filter's. UserError for a key not known or a value out of range."""
        d = dict(d or {})
        d.pop("fitted", None)  # how they were fitted: a note, no parameter
        d.pop("compass", None)  # the compass's part (magfuse.compasstrack.section): the artifact's version 9
        d.pop("field", None)  # the field map's part (magfuse.fieldmatch.section): the artifact's version 10
        known = {f.name for f in fields(cls)}
        extra = sorted(set(d) - known)
        if extra:
            raise UserError(f"the model's track section has unknown keys: {', '.join(extra)}")
        try:
            vals = {k: float(v) for k, v in d.items()}
        except (TypeError, ValueError):
            raise UserError("the model's track parameters must be numbers") from None
        reinit = vals.pop("reinit_after", float(DEFAULTS[5]))
        if reinit != int(reinit):
            raise UserError("the model's track parameter reinit_after must be a whole number")
        p = cls(**vals, reinit_after=int(reinit))
        p.check()
        return p

    def check(self) -> None:
        ok = (
            0 < self.temperature <= 4
            and 0 < self.v_max_mps <= 20
            and 0 <= self.q <= 100
            and 0 < self.gate <= 1000
            and 0 <= self.odo_sigma_frac <= 1
            and 1 <= self.reinit_after <= 255
        )
        if not ok:
            raise UserError(
                "the model's track parameters are out of range (temperature in (0, 4], v_max_mps in (0, 20], "
                "q in [0, 100], gate in (0, 1000], odo_sigma_frac in [0, 1], reinit_after in 1..255)"
            )

    def as_tuple(self) -> tuple:
        return (self.temperature, self.v_max_mps, self.q, self.gate, self.odo_sigma_frac, self.reinit_after)


@dataclass(frozen=True)
class GridSpec:
    """The cells on their lattice: cell o is lattice square `lattice[o]` (ix + nx iy) of cell_m metres,
    its centre at centres_cm[o] (whole centimetres)."""

    cell_m: float
    nx: int
    ny: int
    lattice: np.ndarray  # (C,) int
    centres_cm: np.ndarray  # (C, 2) int

    @classmethod
    def from_cells(cls, centroids, cell_m: float) -> GridSpec:
        """The spec of an mlp-cells model's cells (squares of cell_m on the floor's grid, each centroid
        inside its square: magfuse.learn.cells.cells_of). UserError when the lattice is too large for the
        node's filter or two centroids share a square."""
        cen = np.asarray(centroids, dtype=float).reshape(-1, 2)
        ij = np.floor(cen / float(cell_m)).astype(np.int64)
        ij -= ij.min(axis=0)
        nx, ny = (int(v) + 1 for v in ij.max(axis=0))
        if nx * ny > LATTICE_MAX:
            raise UserError(
                f"the cells span a {nx} x {ny} grid of {cell_m:.2f} m; the node's tracking filter takes at most "
                f"{LATTICE_MAX} squares"
            )
        lattice = ij[:, 0] + nx * ij[:, 1]
        if len(np.unique(lattice)) != len(lattice):
            raise UserError(
                "two of the model's cells lie in one grid square; its cell size is not its grid's"
            )
        return cls(float(cell_m), nx, ny, lattice, np.round(cen * 100).astype(np.int64))

    @classmethod
    def from_model(cls, model) -> GridSpec:
        """The spec of a cells-head mlpq.Model from its tracking section, the centres as the node has them."""
        t, g = model.track, model.grid
        cen = np.asarray(model.centroids, dtype=float).reshape(-1, 2)
        cm = np.column_stack(
            [np.round(100 * (g[0] + g[2] * cen[:, 0])), np.round(100 * (g[1] + g[3] * cen[:, 1]))]
        )
        return cls(
            float(t[6]), int(t[7]), int(t[8]), np.asarray(model.track[9], dtype=np.int64), cm.astype(np.int64)
        )


def logits_from_probs(p) -> np.ndarray:
    """Integer cell logits (1/1024 of a base-2 exponent) of probabilities p (C,): what the node's model
    gives, for a float model."""
    p = np.maximum(np.asarray(p, dtype=float), 1e-300)
    return np.round(1024 * np.log2(p / p.max())).astype(np.int64)


def logits_from_logits(z) -> np.ndarray:
    """Integer cell logits of a float model's logits z (C,) in natural-log units."""
    z = np.asarray(z, dtype=float)
    return np.round((z - z.max()) * (1024 / math.log(2))).astype(np.int64)


class GridFilter(trackgrid.GridFilter):
    """The cells head's grid (HMM forward) filter: the node's own (firmware/lib/trackgrid.py, integers only),
    built from a GridSpec and fed numpy logits."""

    def __init__(self, spec: GridSpec, params: TrackParams | tuple = TrackParams()):
        self.spec = spec
        p = params.as_tuple() if isinstance(params, TrackParams) else tuple(params)
        lat = [int(v) for v in np.asarray(spec.lattice).ravel()]
        cen = [int(v) for v in np.asarray(spec.centres_cm).ravel()]
        super().__init__((float(spec.cell_m), int(spec.nx), int(spec.ny), lat, cen), p)

    def step(self, logits, dt_s: float, odo=None):
        lg = [int(v) for v in np.asarray(logits).ravel()]
        o = None if odo is None else (float(odo[0]), float(odo[1]))
        return super().step(lg, float(dt_s), o)


class KalmanFilter(trackkf.KalmanFilter):
    """The position head's Kalman filter: the node's own (firmware/lib/trackkf.py, integers only), fed
    numpy numbers."""

    def __init__(self, params: TrackParams | tuple = TrackParams()):
        super().__init__(params.as_tuple() if isinstance(params, TrackParams) else tuple(params))

    def step(self, z, r, dt_s: float, odo=None):
        o = None if odo is None else (float(odo[0]), float(odo[1]))
        return super().step(
            (float(z[0]), float(z[1])), (float(r[0]), float(r[1]), float(r[2])), float(dt_s), o
        )


def filter_for(model):
    """The filter of an int8 artifact's head (an mlpq.Model), with its tracking section's parameters; None
    for a cells model whose cells have no grid (nx = ny = 0). A position model with the field map's part
    (version 10) gets the node's field filter (magfuse.fw.trackfield.FieldFilter, fed as track.Tracker
    feeds it: turned(), measure(), step())."""
    params = tuple(model.track[:6])
    if model.head == mlpq.HEAD_CELLS:
        if not model.track[7]:
            return None
        return GridFilter(GridSpec.from_model(model), params)
    if model.track[11] is not None:  # a version-10 artifact's field map: the node's field filter itself
        from magfuse.fw import track as node_track

        return node_track.for_model(model)
    return KalmanFilter(params)
