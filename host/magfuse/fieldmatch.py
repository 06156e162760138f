"""Magnetic map matching along a track: a grid (histogram) filter over a fine lattice of the floor whose
update multiplies the fix's likelihood by the likelihood of the field the node measured against the survey's
field map. The host prototype in numpy (FieldMatchFilter), and the node's integer port of it for the
position head (magfuse.fw.trackfield.FieldFilter: NodeFilter runs it here in FieldMatchFilter's place, and
node_spec makes its lattice and int8 map; evaluate(..., node=True)).

    lat = Lattice.around(scenario_grid_points, h_m=0.1, reach_m=0.2)   # the squares the robot can stand on
    fmap = FieldMap.from_survey(lat, xy_train, field_train)              # the training rows' plan-frame field
    fx = Fixes.position(pred, error_cov)  or  Fixes.cells(pred, logits, cell_of_square(lat, cen, cell_m))
    params, no_field, how = fit(fmap, fx_walks, field_walks, xy_walks, tracks_walks, odo_walks)  # training walks
    ev = evaluate(fmap, params, fx_test, field_test, xy_test, tracks_test, odo=None, name="lab: field map")
    f = FieldMatchFilter(fmap, params)                                   # or step by step:
    x, y, (cxx, cxy, cyy), flags = f.step(fx.loglik(lat, i), field_i, dt_s, odo=None)

field: each fix's plan-frame field (3,) uT as the node's features take it, NaN for a component not to be
used (tools/bench_tracking.py drops Bx, By where the robot turned); odo: (dx, dy) m in the plan frame since
the previous fix, or None.

The filter (FieldMatchFilter.step, one fix):
- predict: the posterior shifted by the odometry's plan-frame displacement and blurred by a Gaussian of
  variance q dt + (odo_sigma_frac |d|)^2, or without odometry a bounded random walk of variance
  q dt + (v_max dt / 2)^2, as the node's grid filter models its motion (firmware/lib/trackgrid.py); what
  leaves the lattice or falls off the free squares is lost, and the rest renormalised;
- update: the product of the fix's likelihood raised to `temperature` (the position head: a Gaussian around
  the fix with the model's error covariance; the cells head: each cell's softmax probability spread to the
  lattice squares inside its cell, the squares of no cell taking the least of them) and the field's
  likelihood raised to `field_temperature` (a Gaussian in each of the field's plan-frame components the fix
  gives, NaN for one it does not, around the map's value at the square, with sigma `field_sigma_ut`: the
  map's error plus the sensor's noise; its exponent cut at the chi-square's 99th percentile, so that a
  field the map does not explain, near steel or in a turn, rules out no square beyond that);
- a fix whose likelihood under the prediction falls below exp(-gate / 2) of its peak is gated out (the field
  update alone is applied), and after `reinit_after` such fixes in a row the filter restarts from the
  update's likelihood alone, as the node's filters do;
- out: the posterior's mean and covariance (plus a square's own h^2 / 12), and the node's flags.

The map (FieldMap.from_survey): the field of the survey's training rows interpolated linearly between them
(scipy's Delaunay-based LinearNDInterpolator, what griddata 'linear' does), the squares outside their hull
taking the nearest row's. The survey grid is 0.2 m, finer than the field's structure above the floor, so
a linear interpolant is exact at the rows, has no parameter to fit (a GP would fit a kernel, IDW a power)
and its error is measured into field_sigma_ut on the training walks.

Parameters (fit) from training data only: field_sigma_ut per component 1.4826 x the median absolute
residual of the training walks' field less the map at their true positions (the inliers' sigma: the tail is
the cut's); v_max 1.25 x the 99th percentile of the training walks' speeds;
temperature, q and field_temperature the triple with the lowest mean filtered error on the training walks
among those whose filtered p90 there is no worse than the fixes' (as magfuse.learn.tracks.fit_params
chooses q and the temperature).
"""

from __future__ import annotations

from array import array
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from magfuse.fw import wirepos
from magfuse.learn import tracks as tk
from magfuse.learn.metrics import errors_m, metrics

Q_FACTORS = (1 / 16, 0.25, 1.0, 4.0)  # x the node's default q, tried on the training walks
CUT_CHI2 = (0.0, 6.63, 9.21, 11.34)  # the chi-square's 99th percentile for 0..3 components: the field's cut
SD_MIN = 0.25  # squares: the motion's least spread per step and axis (a fractional shift stays smooth)
FIELD_TEMPERATURES = (0.0, 0.125, 0.25, 0.5, 1.0)  # 0: the fix alone on the lattice (the field not used)


@dataclass(frozen=True)
class Lattice:
    """The free squares of a regular lattice of side h: square k is row iy[k], column ix[k] of an ny x nx
    lattice whose first square's lower-left corner is (x0, y0)."""

    h: float
    x0: float
    y0: float
    nx: int
    ny: int
    ix: np.ndarray  # (N,) int
    iy: np.ndarray  # (N,) int

    @classmethod
    def around(cls, points, h_m: float, reach_m: float) -> Lattice:
        """The squares of side h_m whose centres lie within reach_m of one of points (N, 2): for the
        scenario's reachable survey grid, the floor the robot can stand on."""
        from scipy.spatial import cKDTree  # pyright: ignore[reportAttributeAccessIssue]

        p = np.asarray(points, dtype=float).reshape(-1, 2)
        lo = p.min(axis=0) - reach_m
        n = np.ceil((p.max(axis=0) + reach_m - lo) / h_m).astype(int)
        ix, iy = np.meshgrid(np.arange(n[0]), np.arange(n[1]))
        ix, iy = ix.ravel(), iy.ravel()
        c = np.column_stack([lo[0] + (ix + 0.5) * h_m, lo[1] + (iy + 0.5) * h_m])
        near = cKDTree(p).query(c, distance_upper_bound=reach_m)[0] <= reach_m
        return cls(float(h_m), float(lo[0]), float(lo[1]), int(n[0]), int(n[1]), ix[near], iy[near])

    @property
    def size(self) -> int:
        return len(self.ix)

    def node_takes(self) -> bool:
        """Whether the node's field filter takes a lattice of this shape (trackfield.SIDE_MAX squares a side,
        SQUARES_MAX in all), as its constructor checks it."""
        from magfuse.fw import trackfield

        return (
            self.nx <= trackfield.SIDE_MAX
            and self.ny <= trackfield.SIDE_MAX
            and (self.nx * self.ny <= trackfield.SQUARES_MAX)
        )

    @cached_property
    def centres(self) -> np.ndarray:
        return np.column_stack([self.x0 + (self.ix + 0.5) * self.h, self.y0 + (self.iy + 0.5) * self.h])


@dataclass(frozen=True)
class FieldMap:
    """The survey's plan-frame field (uT) at each of the lattice's squares."""

    lattice: Lattice
    field: np.ndarray  # (N, 3)

    @classmethod
    def from_survey(cls, lattice: Lattice, xy, field) -> FieldMap:
        """The map of the survey's rows xy (M, 2) with their plan-frame field (M, 3) uT (the training rows
        only): linear between them, the nearest row's outside their hull."""
        from scipy.interpolate import LinearNDInterpolator, NearestNDInterpolator

        xy, field = np.asarray(xy, dtype=float), np.asarray(field, dtype=float)
        c = lattice.centres
        out = LinearNDInterpolator(xy, field)(c)
        bad = np.isnan(out).any(axis=1)
        out[bad] = NearestNDInterpolator(xy, field)(c[bad])
        return cls(lattice, out)

    def at(self, xy) -> np.ndarray:
        """The map's field (n, 3) at points xy (n, 2): the square's they fall in, the nearest square's
        off the lattice."""
        from scipy.spatial import cKDTree  # pyright: ignore[reportAttributeAccessIssue]

        return self.field[cKDTree(self.lattice.centres).query(np.asarray(xy, dtype=float))[1]]

    def int8_bytes(self) -> int:
        """What the map would take on a node as int8 per axis: 3 bytes a square, each axis's offset and
        scale (2 float32), and the lattice's free squares as a bit mask."""
        return 3 * self.lattice.size + 3 * 8 + (self.lattice.nx * self.lattice.ny + 7) // 8


@dataclass(frozen=True)
class Fixes:
    """A model's fixes as the filter's likelihood sees them: the single-shot positions pred (n, 2), and
    either the position head's error covariance (cxx, cxy, cyy) or the cells head's logits (n, C) with each
    square's cell (cell_of_square)."""

    pred: np.ndarray
    cov: tuple | None = None
    logits: np.ndarray | None = None
    cell: np.ndarray | None = None  # (N,) the cell of each square, -1 for none

    @classmethod
    def position(cls, pred, cov) -> Fixes:
        return cls(np.asarray(pred, dtype=float), tuple(float(c) for c in cov))

    @classmethod
    def cells(cls, pred, logits, cell) -> Fixes:
        return cls(np.asarray(pred, dtype=float), None, np.asarray(logits, dtype=float), np.asarray(cell))

    def rows(self, r) -> Fixes:
        return replace(self, pred=self.pred[r], logits=None if self.logits is None else self.logits[r])

    def loglik(self, lattice: Lattice, i: int) -> np.ndarray:
        """Fix i's natural-log likelihood at each square (N,), its peak 0, not yet tempered."""
        if self.logits is None:
            assert self.cov is not None
            cxx, cxy, cyy = self.cov
            d = lattice.centres - self.pred[i]
            det = cxx * cyy - cxy * cxy
            m = (cyy * d[:, 0] ** 2 - 2 * cxy * d[:, 0] * d[:, 1] + cxx * d[:, 1] ** 2) / det
            return -0.5 * (m - m.min())
        assert self.cell is not None
        z = self.logits[i] - self.logits[i].max()
        z = z - np.log(np.exp(z).sum())
        return np.where(self.cell >= 0, z[np.maximum(self.cell, 0)], z.min()) - z.max()


def cell_of_square(lattice: Lattice, centroids, cell_m: float) -> np.ndarray:
    """The cell of each square (N,) for an mlp-cells model's cells (squares of cell_m on the floor's grid,
    each centroid inside its own: magfuse.learn.cells.cells_of), -1 where the square is in none."""
    cen = np.asarray(centroids, dtype=float).reshape(-1, 2)
    key = {tuple(k): o for o, k in enumerate(np.floor(cen / cell_m).astype(int).tolist())}
    sq = np.floor(lattice.centres / cell_m).astype(int).tolist()
    return np.array([key.get(tuple(k), -1) for k in sq], dtype=int)


@dataclass(frozen=True)
class MatchParams:
    temperature: float = 1.0  # the fix's likelihood is raised to it
    field_temperature: float = 1.0  # the field's likelihood is raised to it; 0: the field is not used
    field_sigma_ut: tuple = (1.0, 1.0, 1.0)  # per plan-frame component
    v_max_mps: float = 1.0
    q: float = 0.05  # m^2/s of random walk
    odo_sigma_frac: float = 0.03
    gate: float = 13.8
    reinit_after: int = 3


class FieldMatchFilter:
    """The grid filter over a FieldMap's lattice (module docstring)."""

    def __init__(self, fmap: FieldMap, params: MatchParams = MatchParams()):
        self.map, self.p = fmap, params
        lat = fmap.lattice
        self.c = lat.centres
        self.flat = lat.iy * lat.nx + lat.ix
        self.shape = (lat.ny, lat.nx)
        self.reset()

    def reset(self) -> None:
        self.post: np.ndarray | None = None
        self.outliers = 0

    def _field_loglik(self, b) -> np.ndarray:
        """The field's tempered log likelihood at each square: a Gaussian in the components b measured
        (NaN: not measured), its exponent cut at CUT_CHI2 of their number (a fix the map does not explain
        is no evidence against a square beyond that)."""
        b = None if b is None else np.asarray(b, dtype=float)
        if b is None or self.p.field_temperature == 0 or np.isnan(b).all():
            return np.zeros(len(self.c))
        k = ~np.isnan(b)
        u = (self.map.field[:, k] - b[k]) / np.asarray(self.p.field_sigma_ut, dtype=float)[k]
        return -0.5 * self.p.field_temperature * np.minimum(np.sum(u * u, axis=1), CUT_CHI2[int(k.sum())])

    def _predict(self, dt: float, odo) -> np.ndarray:
        assert self.post is not None
        p, h = self.p, self.map.lattice.h
        var = p.q * dt
        d = (0.0, 0.0) if odo is None else (float(odo[0]) / h, float(odo[1]) / h)
        if odo is None:
            var += (p.v_max_mps * dt / 2) ** 2
        else:
            var += (p.odo_sigma_frac * np.hypot(*odo)) ** 2
        grid = np.zeros(self.shape[0] * self.shape[1])
        grid[self.flat] = self.post
        grid = _blur(_blur(grid.reshape(self.shape), d[0], var / h**2, 1), d[1], var / h**2, 0)
        return grid.ravel()[self.flat]

    def step(self, fix_loglik: np.ndarray, field, dt_s: float, odo=None):
        """One fix: fix_loglik (N,) its untempered log likelihood at each square (Fixes.loglik), field the
        fix's plan-frame field (3,) uT or None, dt_s the seconds since the previous fix, odo the robot's
        plan-frame displacement since it (m) or None. (x_m, y_m, (cxx, cxy, cyy) m^2, flags)."""
        lf = self.p.temperature * np.asarray(fix_loglik, dtype=float)
        lb = self._field_loglik(field)
        flags = wirepos.FLAG_FILTERED
        if self.post is None:
            return self._restart(lf + lb, flags)
        prior = self._predict(max(0.0, float(dt_s)), odo)
        total = prior.sum()
        if not total > 0:
            return self._restart(lf + lb, flags)
        prior /= total
        if float(prior @ np.exp(lf - lf.max())) < np.exp(-self.p.gate / 2):
            self.outliers += 1
            if self.outliers >= self.p.reinit_after:
                return self._restart(lf + lb, flags)
            flags |= wirepos.FLAG_OUTLIER
            lf = np.zeros_like(lf)  # the fix gated out: the field's update alone
        else:
            self.outliers = 0
        post = prior * np.exp(lf + lb - (lf + lb).max())
        if not post.sum() > 0:
            return self._restart(lf + lb, flags)
        self.post = post / post.sum()
        return self._moments(flags)

    def _restart(self, loglik: np.ndarray, flags: int):
        w = np.exp(loglik - loglik.max())
        self.post = w / w.sum()
        self.outliers = 0
        return self._moments(flags | wirepos.FLAG_REINIT)

    def _moments(self, flags: int):
        assert self.post is not None
        w = self.post
        m = w @ self.c
        d = self.c - m
        own = self.map.lattice.h**2 / 12
        cxx, cxy, cyy = w @ (d[:, 0] ** 2) + own, w @ (d[:, 0] * d[:, 1]), w @ (d[:, 1] ** 2) + own
        return float(m[0]), float(m[1]), (float(cxx), float(cxy), float(cyy)), int(flags)


def node_spec(fmap: FieldMap, params: MatchParams) -> tuple:
    """The node's field filter's spec (magfuse.fw.trackfield.FieldFilter) of a map and its parameters: the
    lattice in whole millimetres, its free squares as a bit mask, the map int8 per axis with the axis's
    offset (its range's middle) and scale (the least whole nT per step that keeps it within +-127), the
    sigmas and temperature in float32 (as the artifact holds them: the filter's constants are the same)."""
    lat = fmap.lattice
    n = lat.nx * lat.ny
    order = np.argsort(lat.iy * lat.nx + lat.ix, kind="stable")
    idx = (lat.iy * lat.nx + lat.ix)[order]
    free = bytearray((n + 7) // 8)
    for i in idx.tolist():
        free[i >> 3] |= 1 << (i & 7)
    f_nt = fmap.field[order] * 1000
    lo, hi = f_nt.min(axis=0), f_nt.max(axis=0)
    off = np.round((lo + hi) / 2).astype(int)
    scale = np.maximum(1, np.ceil((hi - lo) / 254)).astype(int)
    q = np.clip(np.round((f_nt - off) / scale), -127, 127).astype(np.int8)
    return (
        round(lat.h * 1000),
        round(lat.x0 * 1000),
        round(lat.y0 * 1000),
        lat.nx,
        lat.ny,
        bytes(free),
        array("b", q.ravel().tolist()),
        tuple(int(v) for v in off),
        tuple(int(v) for v in scale),
        tuple(float(np.float32(v)) for v in params.field_sigma_ut),  # as the artifact's float32 holds them
        float(np.float32(params.field_temperature)),
    )


def section(fmap: FieldMap, params: MatchParams) -> dict:
    """The bundle's track["field"] (docs/model-format.md, "Tracking"): the lattice (h_m, x0_m, y0_m, nx,
    ny and its free squares, each iy nx + ix, ascending), the map at each free square in that order (uT,
    plan frame), the field's sigma per component and its temperature."""
    lat = fmap.lattice
    flat = lat.iy * lat.nx + lat.ix
    order = np.argsort(flat, kind="stable")
    return {
        "h_m": float(lat.h),
        "x0_m": round(float(lat.x0), 6),
        "y0_m": round(float(lat.y0), 6),
        "nx": int(lat.nx),
        "ny": int(lat.ny),
        "free": [int(v) for v in flat[order]],
        "map_ut": np.round(fmap.field[order], 4).tolist(),
        "sigma_ut": [float(v) for v in params.field_sigma_ut],
        "field_temperature": float(params.field_temperature),
    }


def from_section(d) -> tuple[FieldMap, MatchParams]:
    """The map and the field's parameters (field_sigma_ut, field_temperature; the rest MatchParams' defaults)
    of a bundle's track["field"]; ValueError, one sentence, for one that is not section()'s."""
    try:
        nx, ny, free = int(d["nx"]), int(d["ny"]), np.asarray(d["free"], dtype=int)
        field = np.asarray(d["map_ut"], dtype=float).reshape(len(free), 3)
        sigma = tuple(float(v) for v in d["sigma_ut"])
        lat = Lattice(
            float(d["h_m"]), float(d["x0_m"]), float(d["y0_m"]), nx, ny, free % max(nx, 1), free // max(nx, 1)
        )
        ft = float(d["field_temperature"])
    except (KeyError, TypeError, ValueError):
        raise ValueError(
            "the model's track field needs h_m, x0_m, y0_m, nx, ny, free, map_ut (3 per free square), sigma_ut and field_temperature"
        ) from None
    if (
        len(sigma) != 3
        or not len(free)
        or np.any(np.diff(free) <= 0)
        or free[0] < 0
        or free[-1] >= nx * ny
        or not np.all(np.isfinite(field))
        or not lat.h > 0
    ):
        raise ValueError(
            "the model's track field is malformed (free squares ascending within nx x ny, a finite map, 3 sigmas, h_m > 0)"
        )
    return FieldMap(lat, field), MatchParams(field_sigma_ut=sigma, field_temperature=ft)


def part(fmap: FieldMap, params: MatchParams) -> tuple[int, int, int, bytes]:
    """The artifact's field-map part (docs/model-format.md, version 10) of node_spec: (nx, ny, n_free, its
    bytes after the tracking section: h_mm ... field_temperature, the mask, the map)."""
    import struct

    s = node_spec(fmap, params)
    body = struct.pack("<HiiiiiHHHffff", s[0], s[1], s[2], *s[7], *s[8], *s[9], s[10])
    return s[3], s[4], fmap.lattice.size, body + bytes(s[5]) + bytes(s[6])


def node_params(params: MatchParams) -> tuple:
    """The node filters' parameter tuple (magfuse.fw.track.DEFAULTS's order) of MatchParams."""
    p = params
    return (p.temperature, p.v_max_mps, p.q, p.gate, p.odo_sigma_frac, p.reinit_after)


class NodeFilter:
    """The node's field filter (magfuse.fw.trackfield.FieldFilter, its integers under CPython) in
    FieldMatchFilter's place: the position head's fixes (their single-shot xy, the model's covariance cov)
    and each fix's plan-frame field (NaN: a component not used; Bx, By NaN: Bz alone)."""

    takes_xy = True

    def __init__(self, fmap: FieldMap, params: MatchParams, cov):
        from magfuse.fw import trackfield

        self.f = trackfield.FieldFilter(node_spec(fmap, params), node_params(params), tuple(cov))

    def reset(self) -> None:
        self.f.reset()

    def step(self, xy, field, dt_s: float, odo=None):
        b = None if field is None else np.asarray(field, dtype=float)
        if b is not None and np.isnan(b[2]):
            b = None
        use_xy = b is not None and not np.isnan(b[:2]).any()
        if b is not None and not use_xy:
            b = np.where(np.isnan(b), 0.0, b)
        m = self.f.measure(float(xy[0]), float(xy[1]), None if b is None else b.tolist(), use_xy)
        return self.f.step(m, dt_s, None if odo is None else (float(odo[0]), float(odo[1])))


def _blur(a: np.ndarray, shift: float, var: float, axis: int) -> np.ndarray:
    """a (2-D) convolved along axis with a Gaussian of variance var (squares^2, at least SD_MIN^2) centred
    at shift squares, each tap the Gaussian's mass over its square (a fractional shift is kept): mass moves
    by +shift; what leaves the array is lost."""
    from scipy.ndimage import convolve1d
    from scipy.special import ndtr

    sd = max(SD_MIN, float(np.sqrt(max(var, 0.0))))
    r = int(np.ceil(abs(shift) + 4 * sd))
    # tap j (j = -r..r) is the mass the Gaussian puts on square j; convolve1d: out[i] = sum_j g[j] a[i - j]
    g = np.diff(ndtr((np.arange(-r, r + 2) - 0.5 - shift) / sd))
    return convolve1d(a, g / g.sum(), axis=axis, mode="constant", cval=0.0)


# ------------------------------------------------------------------------------------------- evaluation


def run(fmap: FieldMap, params: MatchParams, fixes: Fixes, field, t_s, odo=None, filt=None) -> tk.FilterRun:
    """The filter over one track's fixes in time order; field (n, 3) or None (the field not used), odo
    (n, 2) the displacement since the previous fix or None."""
    f = filt if filt is not None else FieldMatchFilter(fmap, params)
    f.reset()
    n = len(fixes.pred)
    xy, cov, flags = np.zeros((n, 2)), np.zeros((n, 3)), np.zeros(n, dtype=int)
    for i in range(n):
        dt = float(t_s[i] - t_s[i - 1]) if i else 0.0
        o = None if odo is None or i == 0 else odo[i]
        fix = fixes.pred[i] if getattr(f, "takes_xy", False) else fixes.loglik(fmap.lattice, i)
        x, y, c, fl = f.step(fix, None if field is None else field[i], dt, o)
        xy[i], cov[i], flags[i] = (x, y), c, fl
    return tk.FilterRun(xy, cov, flags)


def evaluate(
    fmap: FieldMap,
    params: MatchParams,
    fixes: Fixes,
    field,
    truth,
    tracks: tk.Tracks,
    odo=None,
    name="",
    node=False,
) -> tk.TrackEval:
    """Per-fix and filtered errors over each track (magfuse.learn.tracks.TrackEval, for tracks.table);
    node: through the node's integer filter (NodeFilter: the position head's fixes) rather than numpy's."""
    ev = tk.TrackEval(name, {}, {})
    filt = NodeFilter(fmap, params, fixes.cov) if node else FieldMatchFilter(fmap, params)
    for label, r in tracks.groups():
        b = None if field is None else field[r]
        fr = run(fmap, params, fixes.rows(r), b, tracks.t_s[r], None if odo is None else odo[r], filt)
        e_fix, e_f = errors_m(fixes.pred[r], truth[r]), errors_m(fr.xy, truth[r])
        ev.tracks.append({"track": label, "n": len(r), "per_fix": metrics(e_fix), "filtered": metrics(e_f)})
        ev.t_s.append(tracks.t_s[r] - tracks.t_s[r][0])
        ev.err_fix.append(e_fix)
        ev.err_filt.append(e_f)
        ev.runs.append(fr)
    ev.per_fix = metrics(np.concatenate(ev.err_fix))
    ev.filtered = metrics(np.concatenate(ev.err_filt))
    return ev


def field_sigma(fmap: FieldMap, field, xy) -> tuple:
    """The spread per component of the measured field (n, 3; NaN: not measured) less the map's at the true
    positions xy (n, 2): the map's error and the sensor's noise together (uT), as 1.4826 x the median
    absolute residual (the Gaussian's sigma of the inliers; the likelihood's cut takes the tail)."""
    r = np.asarray(field, dtype=float) - fmap.at(xy)
    return tuple(round(float(1.4826 * np.nanmedian(np.abs(r[:, k]))), 4) for k in range(r.shape[1]))


def fit(
    fmap: FieldMap,
    fixes: Fixes,
    field,
    xy,
    tracks: tk.Tracks,
    odo=None,
    temperatures=(0.125, 0.25, 0.5, 1.0),
    base: MatchParams = MatchParams(),
) -> tuple[MatchParams, MatchParams, str]:
    """(the parameters, those with the field not used, how they were fitted) from the training walks
    alone: fixes, field (n, 3), true xy (n, 2), tracks and odo (None: a robot without odometry) are theirs
    (module docstring). The second: the best of the same search among field_temperature 0 (the fix alone on
    the lattice), what the field adds measured against it."""
    p = replace(base, field_sigma_ut=field_sigma(fmap, field, xy))
    v = tracks.speeds(xy)
    if len(v):
        p = replace(p, v_max_mps=round(float(min(20.0, 1.25 * np.percentile(v, 99))), 3))
    tried = []
    for t in temperatures:
        for qf in Q_FACTORS:
            for ft in FIELD_TEMPERATURES:
                c = replace(p, temperature=t, q=base.q * qf, field_temperature=ft)
                ev = evaluate(fmap, c, fixes, field, xy, tracks, odo)
                tried.append((ev.filtered["p90"] > ev.per_fix["p90"], ev.filtered["mae"], len(tried), c))
    best = min(tried)[3]
    alone = min(t for t in tried if t[3].field_temperature == 0)[3]
    return (
        best,
        alone,
        (
            "field_sigma_ut from the training walks' field less the map's at their positions (1.4826 x its median "
            "absolute value), v_max from their speeds; "
            "temperature, q and field_temperature chosen on them (the lowest mean filtered error among "
            "those whose p90 is no worse than the fixes')"
        ),
    )
