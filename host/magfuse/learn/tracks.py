"""Evaluation as tracks: a model's fixes along each test track, on their own and through the node's filter.

    tr = Tracks.from_labels(labels, t_s)                     # rows grouped into tracks, in time order
    head = Head.of(model, scaler, cov)                        # what the model gives per fix
    params, how = fit_params(head, z_train, y_train, held)    # bundle["track"], from training data only
    ev = evaluate(head, params, X, truth, tr, odo=None)       # per-fix vs filtered, per track and pooled
    print(table([ev], "lab: 10 test tracks"))

The filter is the node's, in its numpy twin (magfuse.track): the grid (HMM forward) filter over an mlp-cells
model's cells, fed the float model's cell logits, or the constant-velocity Kalman filter for a position
model, fed its fix and the model's error covariance (bundle report "error_cov_m2"). Each track starts the
filter afresh; its first fix is the filter's start (FLAG_REINIT).

Tuning nothing on test tracks (docs/datasets.md, "Tracks"; fit_params): the filter's parameters come from
the training rows, and from training tracks where there are some:
- temperature (cells head): the cells' probabilities are calibrated so that the spread they give matches
  the model's error on data it did not learn from: the temperature T at which the mean trace of the
  tempered posterior's covariance (p^T normalised, over the cells' centroids, plus the cell's own
  cell_m^2/6) equals the mean squared error there. The data: the training rows mlp-cells held out
  (their out-of-fold residuals, magfuse.learn.ensemble.validation_residuals; the merged model's
  probabilities on them, sharper than on new rows, so T errs towards flattening), else the training
  tracks (fixes the model never saw), else the training rows themselves;
- v_max: 1.25 x the 99th percentile of the speeds along the training tracks (the default, 1 m/s, the
  simulated robot's top speed, without them);
- q and the temperature's final value: where training tracks are given, the pair among q x {1/64, 1/16, 1/4, 1, 4, 16, 32, 64}
  and T x {1/8, 1/4, 1/2, 1, 2} or T = 1 (the model's own softmax) with the lowest mean filtered error on
  the training tracks among the pairs whose filtered p90 there is no worse than the fixes' (the lowest
  mean error of all where none is); the defaults otherwise. For the position head the same choice among
  q x {1/1024, 1/256, 1/64, 1/16, 1/4, 1, 4, 16} and T in {1/16, 1/8, 1/4, 1/2, 1, 2}, the Kalman filter's
  noise being the model's error covariance / T (a Gaussian likelihood raised to T). Its mean track
  depends on q and the noise only through q T, so T moves the gate (and the first fix's spread) more
  than the track.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from magfuse import track
from magfuse.fw import wirepos
from magfuse.learn.metrics import errors_m, metrics

TEMPERATURES = (0.125, 0.25, 0.5, 1.0, 2.0)  # x the calibrated temperature, tried on training tracks
Q_FACTORS = (
    1 / 64,
    1 / 16,
    0.25,
    1.0,
    4.0,
    16.0,
    32.0,
    64.0,
)  # x the default process noise, tried on training tracks
KF_TEMPERATURES = (0.0625, 0.125, 0.25, 0.5, 1.0, 2.0)  # the Kalman filter's (its noise / temperature)
KF_Q_FACTORS = (1 / 1024, 1 / 256, 1 / 64, 1 / 16, 0.25, 1.0, 4.0, 16.0)  # x the default q


@dataclass
class Tracks:
    """Rows grouped into tracks: label (N,) ('' for a row on no track) and t_s (N,) seconds."""

    label: np.ndarray
    t_s: np.ndarray

    @classmethod
    def from_labels(cls, labels, t_s) -> Tracks:
        return cls(np.asarray(labels, dtype=str), np.asarray(t_s, dtype=float))

    @classmethod
    def from_map(cls, seqs, tracks: dict) -> Tracks:
        """The tracks of rows with these seqs, from {seq: (track, t)} (generic.read_tracks, rtt6.read_walks)."""
        got = [tracks.get(int(s)) for s in seqs]
        return cls.from_labels(
            ["" if g is None else g[0] for g in got], [np.nan if g is None else g[1] for g in got]
        )

    def only(self, rows) -> Tracks:
        """These tracks with every row not among rows on none."""
        label = np.full(len(self.label), "", dtype=self.label.dtype)
        label[rows] = self.label[rows]
        return Tracks(label, self.t_s)

    def groups(self, rows=None) -> list[tuple[str, np.ndarray]]:
        """(label, its rows in time order) of every track among rows (default all)."""
        rows = np.arange(len(self.label)) if rows is None else np.asarray(rows)
        out = []
        for name in sorted(set(self.label[rows]) - {""}):
            r = rows[self.label[rows] == name]
            out.append((name, r[np.argsort(self.t_s[r], kind="stable")]))
        return out

    def speeds(self, xy: np.ndarray, rows=None) -> np.ndarray:
        """Speeds between consecutive rows of each track (m/s)."""
        v = [
            np.hypot(*np.diff(xy[r], axis=0).T) / np.maximum(np.diff(self.t_s[r]), 1e-6)
            for _, r in self.groups(rows)
            if len(r) > 1
        ]
        return np.concatenate(v) if v else np.zeros(0)


@dataclass
class Head:
    """A trained model as the filter sees it: positions and, for mlp-cells, cell logits and centroids."""

    model: object
    cov: tuple  # (cxx, cxy, cyy) m^2: the model's error covariance (the Kalman filter's noise)
    spec: track.GridSpec | None = None  # the cells' lattice (mlp-cells)

    @classmethod
    def of(cls, model, cov) -> Head:
        cells = getattr(model, "centroids", None)
        spec = None if cells is None else track.GridSpec.from_cells(cells, float(model.cell_m))
        return cls(model, tuple(float(c) for c in cov), spec)

    def logits(self, z: np.ndarray) -> np.ndarray | None:
        """(N, C) natural-log cell logits of scaled inputs z, or None for a position model."""
        if self.spec is None:
            return None
        from magfuse.learn.network import hidden_layer, trained_weights

        _, _, w2, b2 = trained_weights(self.model, "fit it first")
        return hidden_layer(self.model, z) @ w2.T + b2

    def predict(self, z: np.ndarray) -> np.ndarray:
        return self.model.predict(z)  # pyright: ignore[reportAttributeAccessIssue]

    def make_filter(self, params: dict | None):
        p = track.TrackParams.from_dict(params)
        return track.GridFilter(self.spec, p) if self.spec is not None else track.KalmanFilter(p)


@dataclass
class FilterRun:
    """One filter's pass over a track's fixes."""

    xy: np.ndarray  # (n, 2) filtered positions
    cov: np.ndarray  # (n, 3) their covariance (cxx, cxy, cyy)
    flags: np.ndarray  # (n,) wirepos flags


def run(head: Head, params: dict | None, z: np.ndarray, t_s: np.ndarray, odo=None, filt=None) -> FilterRun:
    """The filter over one track's fixes (scaled inputs z in time order); odo (n, 2): the plan-frame
    displacement since the previous fix, as the robot reports it (None: no odometry)."""
    f = filt if filt is not None else head.make_filter(params)
    f.reset()
    logits = head.logits(z)
    pred = head.predict(z) if logits is None else None
    xy, cov, flags = np.zeros((len(z), 2)), np.zeros((len(z), 3)), np.zeros(len(z), dtype=int)
    for i in range(len(z)):
        dt = float(t_s[i] - t_s[i - 1]) if i else 0.0
        o = None if odo is None or i == 0 else (float(odo[i, 0]), float(odo[i, 1]))
        if isinstance(f, track.GridFilter):
            assert logits is not None
            x, y, c, fl = f.step(track.logits_from_logits(logits[i]), dt, o)
        else:
            assert pred is not None
            x, y, c, fl = f.step((float(pred[i, 0]), float(pred[i, 1])), head.cov, dt, o)
        xy[i], cov[i], flags[i] = (x, y), c, fl
    return FilterRun(xy, cov, flags)


@dataclass
class TrackEval:
    """Per-fix and filtered errors of a model over test tracks."""

    name: str
    per_fix: dict  # metrics of the single-shot fixes, pooled over the tracks
    filtered: dict
    tracks: list[dict] = field(default_factory=list)  # {"track", "n", "per_fix": metrics, "filtered": ...}
    t_s: list[np.ndarray] = field(default_factory=list)  # per track: fix times, errors
    err_fix: list[np.ndarray] = field(default_factory=list)
    err_filt: list[np.ndarray] = field(default_factory=list)
    runs: list[FilterRun] = field(default_factory=list)


def evaluate(
    head: Head,
    params: dict | None,
    z: np.ndarray,
    truth: np.ndarray,
    tracks: Tracks,
    rows=None,
    odo=None,
    name: str = "",
) -> TrackEval:
    """The model's fixes on each track among rows (scaled inputs z, (N, F)), alone and filtered; odo (N, 2)
    plan-frame displacement of each row since its track's previous row (None: without odometry)."""
    ev = TrackEval(name, {}, {})
    filt = head.make_filter(params)
    for label, r in tracks.groups(rows):
        fr = run(head, params, z[r], tracks.t_s[r], None if odo is None else odo[r], filt)
        e_fix = errors_m(head.predict(z[r]), truth[r])
        e_f = errors_m(fr.xy, truth[r])
        ev.tracks.append({"track": label, "n": len(r), "per_fix": metrics(e_fix), "filtered": metrics(e_f)})
        ev.t_s.append(tracks.t_s[r] - tracks.t_s[r][0])
        ev.err_fix.append(e_fix)
        ev.err_filt.append(e_f)
        ev.runs.append(fr)
    if not ev.tracks:
        from magfuse.errors import UserError

        raise UserError("no test row is on a track: nothing to evaluate as tracks")
    ev.per_fix = metrics(np.concatenate(ev.err_fix))
    ev.filtered = metrics(np.concatenate(ev.err_filt))
    return ev


def recovery_fixes(err: np.ndarray, flags: np.ndarray, after: int, within_m: float) -> int | None:
    """Fixes from index `after` (the first fix after a kidnapping) until the filtered error is below
    within_m and stays so for three fixes; None if it never does."""
    ok = err[after:] < within_m
    for k in range(len(ok) - 2):
        if ok[k : k + 3].all():
            return k + 1
    return None


# ------------------------------------------------------------------------------------------- fitting


def calibrated_temperature(head: Head, z: np.ndarray, residuals: np.ndarray) -> float:
    """The temperature whose tempered cell probabilities on rows z (scaled inputs the model did not learn
    from, or its training rows) spread as far as the model's errors there, residuals (n, 2) (module
    docstring); 1.0 for a position model."""
    logits = head.logits(z)
    if logits is None or head.spec is None:
        return 1.0
    target = float(np.mean(np.sum(np.asarray(residuals) ** 2, axis=1)))
    cen = head.model.centroids  # pyright: ignore[reportAttributeAccessIssue]
    own = head.spec.cell_m**2 / 6  # a square cell's own spread, both axes (as the node's filter adds it)

    def spread(t: float) -> float:
        a = t * (logits - logits.max(axis=1, keepdims=True))
        p = np.exp(a)
        p /= p.sum(axis=1, keepdims=True)
        m = p @ cen
        return float(np.mean(p @ np.sum(cen**2, axis=1) - np.sum(m**2, axis=1))) + own

    lo, hi = np.log(0.05), np.log(4.0)  # spread falls as T grows: bisect on log T within the node's range
    if spread(np.exp(lo)) <= target:
        return 0.05
    if spread(np.exp(hi)) >= target:
        return 4.0
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if spread(np.exp(mid)) > target else (lo, mid)
    return float(np.exp(0.5 * (lo + hi)))


def fit_params(
    head: Head,
    z: np.ndarray,
    y: np.ndarray,
    held,
    train_z: np.ndarray | None = None,
    train_xy: np.ndarray | None = None,
    train_tracks: Tracks | None = None,
    train_odo: np.ndarray | None = None,
) -> tuple[dict, str]:
    """(bundle["track"], how it was fitted) from training data only (module docstring): z, y the model's
    training rows (scaled), held its held-out residuals (rows, residuals) or None; train_* the training
    tracks, if any, and train_odo their odometry (as evaluate() takes it) for a robot that reports it. The keys absent take the filter's defaults (magfuse.track.TrackParams)."""
    d = dict(zip(track.TrackParams.__dataclass_fields__, track.DEFAULTS, strict=True))
    tracked = train_tracks is not None and train_z is not None and train_xy is not None
    if held is not None:
        rows, res = held
        temp, source = calibrated_temperature(head, z[rows], res), "the held-out training rows"
    elif tracked:
        assert train_z is not None and train_xy is not None
        res = head.predict(train_z) - train_xy
        temp, source = calibrated_temperature(head, train_z, res), "the training tracks"
    else:
        temp, source = calibrated_temperature(head, z, head.predict(z) - y), "the training rows"
    if head.spec is not None:
        out = {"temperature": round(temp, 4)}
        source = "temperature calibrated on " + source
    else:
        out, source = {}, "the position head: the fix's noise is the model's error covariance / temperature"
    if tracked:
        assert train_tracks is not None and train_z is not None and train_xy is not None
        v = train_tracks.speeds(train_xy)
        if len(v):
            out["v_max_mps"] = round(float(min(20.0, 1.25 * np.percentile(v, 99))), 3)
        # the position head: the noise's scale (1 / temperature: the model's covariance is its error on rows
        # it was not fitted to, which the fixes of a track repeat in part) over KF_TEMPERATURES, q over
        # KF_Q_FACTORS
        temps, qfs = KF_TEMPERATURES, KF_Q_FACTORS
        if "temperature" in out:  # the calibrated one's multiples, and the model's own softmax (1)
            temps = sorted({round(min(4.0, out["temperature"] * tf), 4) for tf in TEMPERATURES} | {1.0})
            qfs = Q_FACTORS
        tried = []
        for t in temps:
            for qf in qfs:
                p = {**out, "q": d["q"] * qf, "temperature": t}
                ev = evaluate(head, p, train_z, train_xy, train_tracks, odo=train_odo)
                tried.append((ev.filtered["p90"] > ev.per_fix["p90"], ev.filtered["mae"], len(tried), p))
        out = min(tried)[3]  # the lowest mean error among those whose p90 is no worse than the fixes
        source += (
            "; v_max from the training tracks' speeds, q and the temperature chosen on the training tracks"
        )
    else:
        source += "; v_max, q and the gate the defaults (no training tracks)"
    return out, source


# ------------------------------------------------------------------------------------------- reports


def table(evals: list[TrackEval], title: str) -> str:
    """Per-fix beside filtered, in centimetres, with the ratio filtered / per-fix."""
    head = f"{'tracks':34} {'fixes':>6} " + " ".join(
        f"{k + ' fix/filt':>17} {'ratio':>5}" for k in ("median", "mean", "p90", "max")
    )
    lines = [title, head]
    for ev in evals:
        cells = []
        for k, key in (("median", "median"), ("mean", "mae"), ("p90", "p90"), ("max", "max")):
            a = ev.per_fix[key] if key != "max" else float(np.concatenate(ev.err_fix).max())
            b = ev.filtered[key] if key != "max" else float(np.concatenate(ev.err_filt).max())
            cells.append(f"{100 * a:8.1f}/{100 * b:8.1f} {b / a:5.2f}")
            del k
        lines.append(f"{ev.name:34} {ev.per_fix['n']:6d} " + " ".join(cells))
    return "\n".join(lines)


def flags_summary(ev: TrackEval) -> str:
    fl = np.concatenate([r.flags for r in ev.runs])
    return (
        f"{int(np.count_nonzero(fl & wirepos.FLAG_OUTLIER))} outliers gated, "
        f"{int(np.count_nonzero(fl & wirepos.FLAG_REINIT)) - len(ev.runs)} re-initialisations"
    )


def plot(ev: TrackEval, path, title: str) -> None:
    """Two panels: the CDFs of per-fix and filtered errors, and the errors over time of every track."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.2))
    for e, lab in ((np.concatenate(ev.err_fix), "per fix"), (np.concatenate(ev.err_filt), "filtered")):
        s = np.sort(e) * 100
        a.plot(s, np.arange(1, len(s) + 1) / len(s), label=lab)
    a.set_xlabel("error [cm]")
    a.set_ylabel("CDF")
    a.grid(alpha=0.3)
    a.legend()
    for k, (t, e1, e2) in enumerate(zip(ev.t_s, ev.err_fix, ev.err_filt, strict=True)):
        b.plot(t, e1 * 100, color="#bbbbbb", lw=0.6, label="per fix" if k == 0 else None)
        b.plot(t, e2 * 100, color="C1", lw=0.8, label="filtered" if k == 0 else None)
    b.set_xlabel("time on the track [s]")
    b.set_ylabel("error [cm]")
    b.grid(alpha=0.3)
    b.legend()
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
