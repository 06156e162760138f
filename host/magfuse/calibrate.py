"""`magfuse calibrate`: hard- and soft-iron calibration of the mobile node's HMC5883L from a rotation dance.

    magfuse calibrate --port /dev/ttyUSB0 --db survey.sqlite --plot calib.png     # the user turns the sensor
    magfuse calibrate --port /dev/pts/3 --robot sim://127.0.0.1:40123             # the simulator turns it

The board streams raw samples (MAG_STREAM) while the sensor is turned through every orientation; the host
fits an ellipsoid to them by least squares (the paper's eq. 1, B = A m + b: the measured field B lies on
the ellipsoid A S^2 + b when the true field m, of constant magnitude at one spot, turns through every
direction), optionally refines it with differential evolution, checks the quality (spread of |B| before
and after, coverage of directions), and only if all is well writes M = A^-1 and b to the board
(SET_CALIBRATION, which the board keeps in calib.json and applies to every sample before averaging) and
the calibration to the store. docs/calibration.md describes the fit, its conventions and the checks.

Conventions: A is symmetric positive definite (the rotation part of the soft iron cannot be seen from a
dance: A and A R give the same ellipsoid for any rotation R, and the symmetric choice equals the true A
whenever that is symmetric, as soft iron is commonly modelled); the scale of A is fixed by the radius of
the corrected sphere, |m| = r: r = the given local field strength (--field-ut), or by default the
geometric mean of the ellipsoid's semi-axes (det A = 1, so the correction neither grows nor shrinks the
field on average).
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from magfuse import checks
from magfuse.errors import UserError
from magfuse.fw import hmc5883l

MIN_SAMPLES = 50  # valid samples a fit needs at the least (10 unknowns; coverage needs far more)
DEFAULT_SAMPLES = 300
MIN_PER_DIRECTION = 1  # samples each of the 26 directions needs
MAX_SPREAD_AFTER = 0.02  # |m| may vary by at most 2 % (relative std) after the correction
MAX_OVERFLOW = 0.05  # at most 5 % of the samples may overflow (they are left out)
MAX_AXIS_RATIO = 3.0  # semi-axes of a plausible soft-iron ellipsoid differ by at most this factor
MIN_FLATNESS = 0.08  # smallest / largest principal spread of the samples: below it they lie in a plane

# The 26 directions of the sensor frame (x forward, y left, z up): the faces, edges and corners of a cube.
DIRECTIONS = np.array([d for d in itertools.product((-1, 0, 1), repeat=3) if any(d)], dtype=float)
DIRECTION_NAMES = tuple(
    "".join(("+" if v > 0 else "-") + ax for v, ax in zip(d, "xyz", strict=True) if v) for d in DIRECTIONS
)
_UNIT_DIRECTIONS = DIRECTIONS / np.linalg.norm(DIRECTIONS, axis=1, keepdims=True)


class CalibrationError(UserError):
    """A dance that gives no trustworthy calibration: one sentence, and nothing is written anywhere."""


@dataclass
class Fit:
    """m = A^-1 (B - b) maps the samples onto a sphere of radius radius_ut (A symmetric positive definite)."""

    A: np.ndarray  # (3, 3) soft iron, eq. 1
    b: np.ndarray  # (3,) hard iron, uT
    radius_ut: float
    method: str = "least squares"

    @property
    def A_inv(self) -> np.ndarray:
        return np.linalg.inv(self.A)

    def correct(self, b_ut: np.ndarray) -> np.ndarray:
        """m = A^-1 (B - b) for readings (..., 3), uT."""
        return (np.asarray(b_ut, dtype=float) - self.b) @ self.A_inv.T


@dataclass
class Result:
    fit: Fit
    quality: dict
    samples_ut: np.ndarray  # (N, 3) the valid raw samples, uT
    corrected_ut: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 3)))


# --------------------------------------------------------------------------------------------- the fit


# The board's own conversion (magfuse.fw.hmc5883l.counts_to_ut: OVERFLOW gives NaN), over arrays.
_counts_to_ut = np.vectorize(hmc5883l.counts_to_ut, otypes=[float])


def counts_to_ut(raw, gains) -> tuple[np.ndarray, int]:
    """Raw counts (N, 3) at gain codes (N,) or one code -> (valid samples in uT, number overflowed)."""
    c = np.asarray(raw, dtype=float).reshape(-1, 3)
    g = np.broadcast_to(np.asarray(gains, dtype=int), (len(c),))
    over = (c == hmc5883l.OVERFLOW).any(axis=1)
    ut = _counts_to_ut(c, g[:, None])
    return ut[~over], int(over.sum())


def _sym_power(s: np.ndarray, p: float) -> np.ndarray:
    w, v = np.linalg.eigh(s)
    return (v * w**p) @ v.T


def fit_ellipsoid(b_ut: np.ndarray, field_ut: float | None = None) -> Fit:
    """Least-squares ellipsoid through samples (N, 3), uT: a general quadric, then its centre and shape.

    The quadric a x^2 + b y^2 + c z^2 + 2d xy + 2e xz + 2f yz + 2g x + 2h y + 2i z + j = 0 is the unit
    vector that minimises the algebraic residual (the last right-singular vector of the design matrix, on
    centred and scaled data). CalibrationError when the samples lie in a plane, when the quadric is not
    determined by them, or when it is not an ellipsoid (or not a plausible one, MAX_AXIS_RATIO).
    """
    x = np.asarray(b_ut, dtype=float)
    if len(x) < 10:
        raise CalibrationError(f"{len(x)} samples cannot determine an ellipsoid (10 unknowns)")
    mu = x.mean(axis=0)
    spread = np.linalg.svd(x - mu, compute_uv=False) / math.sqrt(len(x))
    if spread[-1] < MIN_FLATNESS * spread[0]:
        raise CalibrationError(
            f"the samples do not outline an ellipsoid: they lie nearly in one plane (thickness "
            f"{spread[-1] / spread[0]:.1%} of their width), as when the sensor is turned about one axis "
            "only; "
            "tilt it through every orientation, each side up and down"
        )
    sc = float(np.sqrt(((x - mu) ** 2).sum(axis=1).mean()))
    u = (x - mu) / sc
    X, Y, Z = u.T
    d = np.column_stack(
        [X * X, Y * Y, Z * Z, 2 * X * Y, 2 * X * Z, 2 * Y * Z, 2 * X, 2 * Y, 2 * Z, np.ones(len(u))]
    )
    _, sv, vt = np.linalg.svd(d, full_matrices=False)
    if sv[-2] < 4.0 * sv[-1]:
        raise CalibrationError(
            "the samples do not outline an ellipsoid: several different quadrics fit them equally well "
            f"(singular values {sv[-2]:.3g} and {sv[-1]:.3g}); tilt the sensor through every orientation"
        )
    v = vt[-1]
    q = np.array([[v[0], v[3], v[4]], [v[3], v[1], v[5]], [v[4], v[5], v[2]]])
    g = v[6:9]
    j = v[9]
    w = np.linalg.eigvalsh(q)
    if not (np.all(w > 0) or np.all(w < 0)):
        raise CalibrationError(
            "the samples do not outline an ellipsoid: the best quadric through them is a "
            f"{'hyperboloid' if np.any(w > 0) and np.any(w < 0) else 'degenerate surface'} "
            "(a magnetometer that is turned traces an ellipsoid; is the field changing during the dance?)"
        )
    if w[0] < 0:
        q, g, j = -q, -g, -j
    c = -np.linalg.solve(q, g)
    k = float(c @ q @ c - j)
    if k <= 0:
        raise CalibrationError(
            "the samples do not outline an ellipsoid: the best quadric through them is empty"
        )
    s = q / k  # (u - c)^T s (u - c) = 1
    centre = mu + sc * c
    s_b = s / sc**2
    lam = np.linalg.eigvalsh(s_b)
    axes = 1.0 / np.sqrt(lam)
    if axes.max() > MAX_AXIS_RATIO * axes.min():
        raise CalibrationError(
            f"the fitted ellipsoid is implausible for soft iron: its axes are {axes.min():.1f} to "
            f"{axes.max():.1f} uT, more than {MAX_AXIS_RATIO:g} times apart"
        )
    return _fit_from_shape(centre, s_b, field_ut)


def _fit_from_shape(
    centre: np.ndarray, s_b: np.ndarray, field_ut: float | None, method="least squares"
) -> Fit:
    # (B - b)^T S (B - b) = 1  ->  A = S^-1/2 / r, so m = A^-1 (B - b) has |m| = r.
    r = float(field_ut) if field_ut else float(np.linalg.det(s_b) ** (-1.0 / 6.0))
    a = _sym_power(s_b, -0.5) / r
    return Fit(A=(a + a.T) / 2, b=np.asarray(centre, dtype=float), radius_ut=r, method=method)


def radial_rms(fit: Fit, b_ut: np.ndarray) -> float:
    """Root mean square of |m| - r over the samples, uT: the geometric residual."""
    return float(np.sqrt(np.mean((np.linalg.norm(fit.correct(b_ut), axis=1) - fit.radius_ut) ** 2)))


def refine(fit: Fit, b_ut: np.ndarray, field_ut: float | None = None, seed: int = 0) -> Fit:
    """Differential evolution (scipy) on the geometric residual, started around the least-squares fit.

    The unknowns are b (3) and the symmetric A^-1 (6); the cost is mean((|A^-1 (B - b)| - r)^2) with r
    fixed at the fit's radius; the search box is b +- max(2 uT, 5 % of r) and A^-1 +- 0.05 per entry. The
    result is put back in the same convention (symmetric A; det A = 1 unless field_ut is given) and kept
    only if its residual is lower.
    """
    from scipy.optimize import differential_evolution

    x = np.asarray(b_ut, dtype=float)
    r = fit.radius_ut
    m0 = fit.A_inv
    iu = np.triu_indices(3)
    p0 = np.concatenate([fit.b, m0[iu]])
    hb = max(2.0, 0.05 * r)
    half = np.concatenate([np.full(3, hb), np.full(6, 0.05 * max(1.0, float(np.abs(m0).max())))])
    bounds = list(zip(p0 - half, p0 + half, strict=True))

    def unpack(p):  # p (9, S) -> b (S, 3), M (S, 3, 3)
        p = np.atleast_2d(p.T).reshape(-1, 9)
        m = np.zeros((len(p), 3, 3))
        m[:, iu[0], iu[1]] = p[:, 3:]
        m[:, iu[1], iu[0]] = p[:, 3:]
        return p[:, :3], m

    def cost(p):
        b, m = unpack(p)
        corr = np.einsum("sij,snj->sni", m, x[None, :, :] - b[:, None, :])
        out = np.mean((np.linalg.norm(corr, axis=2) - r) ** 2, axis=1)
        return out if np.ndim(p) > 1 else float(out[0])

    res = differential_evolution(
        cost,
        bounds,
        x0=p0,
        # scipy >= 1.15 calls this argument rng and still takes seed= (which scipy 1.11, also supported,
        # needs) through a decorator that hides it from pyright.
        seed=seed,  # pyright: ignore[reportCallIssue]
        popsize=20,
        maxiter=400,
        tol=1e-10,
        polish=True,
        vectorized=True,
        updating="deferred",
    )
    b, m = unpack(np.asarray(res.x)[:, None])
    # |M (B - b)| = r is the ellipsoid (B - b)^T S (B - b) = 1 with S = M^T M / r^2; rebuild A from it.
    new = _fit_from_shape(
        b[0], m[0].T @ m[0] / r**2, field_ut, method="least squares + differential evolution"
    )
    return new if radial_rms(new, x) <= radial_rms(fit, x) else fit


# ------------------------------------------------------------------------------------------ quality


def coverage(directions: np.ndarray) -> dict[str, int]:
    """Samples per direction of the sensor frame: each unit vector counts for the nearest of the 26."""
    u = np.asarray(directions, dtype=float)
    u = u / np.linalg.norm(u, axis=1, keepdims=True)
    nearest = np.argmax(u @ _UNIT_DIRECTIONS.T, axis=1)
    counts = np.bincount(nearest, minlength=len(DIRECTIONS))
    return {name: int(n) for name, n in zip(DIRECTION_NAMES, counts, strict=True)}


def quality(fit: Fit, b_ut: np.ndarray, n_overflow: int = 0) -> dict:
    """The numbers a calibration is judged by (and stored with): spreads, coverage, residual, shape."""
    x = np.asarray(b_ut, dtype=float)
    before = np.linalg.norm(x, axis=1)
    m = fit.correct(x)
    after = np.linalg.norm(m, axis=1)
    cov = coverage(m)
    axes = np.sort(1.0 / np.sqrt(np.linalg.eigvalsh(np.linalg.inv(fit.A @ fit.A.T)))) * fit.radius_ut
    return {
        "n_samples": len(x),
        "n_overflow": n_overflow,
        "method": fit.method,
        "radius_ut": round(fit.radius_ut, 4),
        "field_before_ut": {
            "mean": float(before.mean()),
            "std": float(before.std()),
            "min": float(before.min()),
            "max": float(before.max()),
        },
        "field_after_ut": {
            "mean": float(after.mean()),
            "std": float(after.std()),
            "min": float(after.min()),
            "max": float(after.max()),
        },
        "spread_before": float(before.std() / before.mean()),
        "spread_after": float(after.std() / after.mean()),
        "radial_rms_ut": radial_rms(fit, x),
        "directions_covered": sum(1 for v in cov.values() if v >= MIN_PER_DIRECTION),
        "directions_missing": [k for k, v in cov.items() if v < MIN_PER_DIRECTION],
        "coverage": cov,
        "axes_ut": [float(a) for a in axes],
        "det_A": float(np.linalg.det(fit.A)),
    }


def _check_field(field_ut: float | None) -> None:
    if field_ut is not None and not (math.isfinite(field_ut) and 1.0 <= field_ut <= 1000.0):
        raise CalibrationError(f"--field-ut must be the local field strength in uT (1..1000), not {field_ut}")


def calibrate_samples(
    raw,
    gains,
    field_ut: float | None = None,
    do_refine: bool = False,
    seed: int = 0,
    min_samples: int = MIN_SAMPLES,
) -> Result:
    """Fit and check a dance's raw counts (N, 3) at gain code(s) `gains`; CalibrationError when unfit.

    The checks, in order: enough valid samples, an ellipsoid (fit_ellipsoid), every one of the 26
    directions seen (naming the missing ones), and the corrected field within MAX_SPREAD_AFTER.
    """
    _check_field(field_ut)
    x, n_over = counts_to_ut(raw, gains)
    n_all = len(x) + n_over
    if n_over > MAX_OVERFLOW * n_all:
        g = sorted({int(v) for v in np.ravel(gains)})
        raise CalibrationError(
            f"{n_over} of {n_all} samples overflowed the magnetometer's range (gain code "
            f"{', '.join(map(str, g))}): the field here is too strong; dance away from steel and magnets, "
            "or configure a lower gain (mag_gain)"
        )
    if len(x) < min_samples:
        more = f" ({n_over} overflowed the sensor's range)" if n_over else ""
        raise CalibrationError(
            f"only {len(x)} valid magnetometer samples{more}; a calibration needs at least {min_samples} "
            f"(take --samples {DEFAULT_SAMPLES})"
        )
    fit = fit_ellipsoid(x, field_ut)
    if do_refine:
        fit = refine(fit, x, field_ut, seed)
    q = quality(fit, x, n_over)
    missing = q["directions_missing"]
    if missing:
        raise CalibrationError(
            f"the dance missed {len(missing)} of {len(DIRECTIONS)} directions of the sensor "
            f"({', '.join(missing)}): turn it further, so that the field also points along those"
        )
    if q["spread_after"] > MAX_SPREAD_AFTER:
        raise CalibrationError(
            f"the corrected field still varies by {q['spread_after']:.1%} (limit {MAX_SPREAD_AFTER:.0%}): "
            "keep the sensor in one place, away from moving steel, and turn it slowly"
        )
    return Result(fit, q, x, fit.correct(x))


# --------------------------------------------------------------------------------------------- plot


def plot(result: Result, path: str | Path) -> None:
    """A PNG: raw and corrected samples (three projections), |B| before and after, coverage of directions."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fit, q, x, m = result.fit, result.quality, result.samples_ut, result.corrected_ut
    fig, ax = plt.subplots(2, 2, figsize=(11, 9))
    pairs = ((0, 1, "x-y"), (0, 2, "x-z"), (1, 2, "y-z"))
    colours = ("tab:blue", "tab:orange", "tab:green")
    for (i, j, label), col in zip(pairs, colours, strict=True):
        ax[0, 0].scatter(x[:, i], x[:, j], s=4, color=col, label=label)
        ax[0, 1].scatter(m[:, i], m[:, j], s=4, color=col, label=label)
    t = np.linspace(0, 2 * np.pi, 200)
    ax[0, 1].plot(
        fit.radius_ut * np.cos(t),
        fit.radius_ut * np.sin(t),
        "k--",
        lw=1,
        label=f"|m| = {fit.radius_ut:.1f} uT",
    )
    ax[0, 0].plot(*fit.b[:2], "k+", ms=12, label="b (x, y)")
    ax[0, 0].set_title("raw samples B, uT")
    ax[0, 1].set_title("corrected m = A^-1 (B - b), uT")
    for a in ax[0]:
        a.set_aspect("equal", "datalim")
        a.grid(alpha=0.3)
        a.legend(fontsize=8, loc="upper right")
    before = np.linalg.norm(x, axis=1)
    after = np.linalg.norm(m, axis=1)
    bins = np.linspace(min(before.min(), after.min()), max(before.max(), after.max()), 60)
    ax[1, 0].hist(before, bins=bins, alpha=0.6, label=f"|B| raw: spread {q['spread_before']:.1%}")
    ax[1, 0].hist(after, bins=bins, alpha=0.6, label=f"|m| corrected: spread {q['spread_after']:.2%}")
    ax[1, 0].set_xlabel("field strength, uT")
    ax[1, 0].legend(fontsize=8)
    ax[1, 0].set_title("field strength before and after")
    cov = q["coverage"]
    names = list(cov)
    counts = [cov[k] for k in names]
    ax[1, 1].bar(
        range(len(names)), counts, color=["tab:red" if c < MIN_PER_DIRECTION else "tab:blue" for c in counts]
    )
    ax[1, 1].set_xticks(range(len(names)), names, rotation=90, fontsize=7)
    ax[1, 1].set_title(f"samples per direction: {q['directions_covered']} of {len(names)} covered")
    fig.suptitle(
        f"magnetometer calibration ({fit.method}): b = ({fit.b[0]:.2f}, {fit.b[1]:.2f}, {fit.b[2]:.2f}) uT, "
        f"{q['n_samples']} samples"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ---------------------------------------------------------------------------------------- the dance


def random_attitudes(n: int, seed: int = 0) -> np.ndarray:
    """n attitudes (roll, pitch, yaw) in degrees, uniform over all rotations (Haar measure)."""
    rng = np.random.default_rng([seed, 60])
    yaw = rng.uniform(0.0, 360.0, n)
    pitch = np.degrees(np.arcsin(rng.uniform(-1.0, 1.0, n)))
    roll = rng.uniform(-180.0, 180.0, n)
    return np.column_stack([roll, pitch, yaw])


def dance(
    link, samples: int, robot: str | None = None, interval_ms: int = 50, seed: int = 0, out=print
) -> list[dict]:
    """The MAGRAW samples of one dance: the simulator turns the sensor (robot sim://...), or the user does."""
    if robot is None:
        secs = samples * max(interval_ms, 14) / 1000
        out(
            f"Turn the sensor slowly through every orientation for about {secs:.0f} s: each side up, then "
            "down, "
            "in a figure of eight, in one place away from moving steel."
        )
        return link.mag_stream(samples, interval_ms)
    from magfuse.robot import RobotClient, parse_spec

    client = RobotClient(parse_spec(robot, ("sim",)).target)
    try:
        _, _, heading, _ = client.where()
        got = []
        for roll, pitch, yaw in random_attitudes(samples, seed):
            client.attitude(float(roll), float(pitch), float(yaw))
            s = link.mag_stream(1, 0)[0]
            got.append(dict(s, index=len(got)))
        client.attitude(0.0, 0.0, heading)  # back on the floor, level, as it was
        return got
    finally:
        client.close()


def calibrate(
    port: str,
    robot: str | None = None,
    samples: int = DEFAULT_SAMPLES,
    db: str | Path | None = None,
    plot_path: str | Path | None = None,
    do_refine: bool = False,
    field_ut: float | None = None,
    interval_ms: int = 50,
    seed: int = 0,
    out=print,
) -> tuple[Result, int | None]:
    """Dance, fit, check; then write the board and the store. Returns (result, calibration id or None).

    Nothing is written to the board or the store unless every check passes (CalibrationError otherwise).
    """
    checks.whole("--samples", samples, 1, 65535)
    checks.whole("--interval-ms", interval_ms, 0, 65535)
    checks.seed(seed)
    _check_field(field_ut)
    if plot_path:
        checks.output_file(plot_path, "--plot")
    if robot is not None:
        from magfuse.robot import parse_spec

        parse_spec(robot, ("sim",))  # refused before the board is opened
    from magfuse.link import BoardLink
    from magfuse.store import Store
    from magfuse.storefile import check_writable

    with contextlib.ExitStack() as stack:
        store = None
        if db is not None:  # checked before the board and the dance; a new store is made only at the end
            db = Path(db)
            if db.exists():
                store = stack.enter_context(Store.open(db))
            else:
                check_writable(db)
        link = stack.enter_context(BoardLink(port))
        hello = link.hello()
        t0 = time.monotonic()
        raw = dance(link, samples, robot, interval_ms, seed, out)
        result = calibrate_samples(
            [s["raw"] for s in raw], [s["gain"] for s in raw], field_ut, do_refine, seed
        )
        if plot_path:
            plot(result, plot_path)
        fit = result.fit
        q = result.quality
        q["board_id"] = hello["board_id"]
        q["fw_version"] = hello["fw_version"]
        q["dance"] = "simulated " + robot if robot else f"by hand, {interval_ms} ms between samples"
        q["dance_s"] = round(time.monotonic() - t0, 2)
        link.set_calibration(fit.A_inv, fit.b)
        cal_id = None
        if db is not None:
            if store is None:
                store = stack.enter_context(Store.open(db))
            cal_id = store.add_calibration(str(hello["board_id"]), fit.A, fit.b, q)
        return result, cal_id


def summary(result: Result, board_id, cal_id: int | None) -> str:
    f, q = result.fit, result.quality
    where = f"written to board {board_id}" + (
        f" and stored as calibration {cal_id}" if cal_id is not None else ""
    )
    return (
        f"calibrated ({f.method}): b = ({f.b[0]:.2f}, {f.b[1]:.2f}, {f.b[2]:.2f}) uT, |B| spread "
        f"{q['spread_before']:.1%} -> {q['spread_after']:.2%}, radius {f.radius_ut:.2f} uT, "
        f"{q['directions_covered']} of {len(DIRECTIONS)} directions, {q['n_samples']} samples; {where}"
    )


def register(sub) -> None:
    p = sub.add_parser(
        "calibrate",
        help="calibrate the mobile node's magnetometer (hard and soft iron) from a rotation dance",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=(
            "Examples:\n"
            "  magfuse calibrate --port /dev/ttyUSB0 --db survey.sqlite --plot calib.png\n"
            "  magfuse calibrate --port /dev/pts/3 --robot sim://127.0.0.1:40123 --refine\n"
            "docs/calibration.md explains the dance, the fit and the checks."
        ),
    )
    p.add_argument("--port", required=True, help="serial port of the mobile node (or a pyserial URL)")
    p.add_argument("--robot", help="sim://HOST:PORT: the simulated world turns the sensor (default: you do)")
    p.add_argument(
        "--samples",
        type=int,
        default=DEFAULT_SAMPLES,
        help=f"samples in the dance (default {DEFAULT_SAMPLES})",
    )
    p.add_argument("--interval-ms", type=int, default=50, help="ms between samples by hand (default 50)")
    p.add_argument("--db", help="fingerprint store (SQLite) to keep the calibration in")
    p.add_argument("--plot", help="write a PNG of the samples, the fit and its quality")
    p.add_argument("--refine", action="store_true", help="refine the fit by differential evolution")
    p.add_argument(
        "--field-ut",
        type=float,
        help="local field strength, uT, for the corrected sphere's radius (default: keep det A = 1)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the simulated dance and of the refinement")
    p.set_defaults(func=_main)


def _main(args) -> int:
    result, cal_id = calibrate(
        args.port,
        args.robot,
        args.samples,
        args.db,
        args.plot,
        args.refine,
        args.field_ut,
        args.interval_ms,
        args.seed,
    )
    print(summary(result, result.quality["board_id"], cal_id))
    return 0
