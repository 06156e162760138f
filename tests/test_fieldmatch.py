"""magfuse.fieldmatch: the field-matching grid filter (the host prototype) on synthetic floors."""

from __future__ import annotations

import sys
from dataclasses import replace

import numpy as np
import pytest
from conftest import ROOT

from magfuse import fieldmatch as fm
from magfuse.fw import wirepos
from magfuse.learn import tracks as tk

sys.path.insert(0, str(ROOT / "tools"))
import gen_track_vectors  # noqa: E402


def floor(w_m: float, d_m: float, step_m: float) -> np.ndarray:
    xs, ys = np.meshgrid(np.arange(step_m / 2, w_m, step_m), np.arange(step_m / 2, d_m, step_m))
    return np.column_stack([xs.ravel(), ys.ravel()])


field_of = gen_track_vectors.field_ut  # a static field varying over decimetres (uT), three components


def test_a_fix_alone_is_the_plain_gaussian_update():
    """Without the field, the first fix gives its Gaussian (mean, covariance / T, plus a square's own
    h^2/12), and a second fix with the robot at rest (no spread beyond the filter's least) the product of
    the two Gaussians."""
    h = 0.02
    lat = fm.Lattice.around(floor(4.0, 4.0, h), h, h / 2)
    fmap = fm.FieldMap(lat, np.zeros((lat.size, 3)))
    p = fm.MatchParams(temperature=0.5, field_temperature=0.0, q=0.0, odo_sigma_frac=0.0, gate=1000.0)
    f = fm.FieldMatchFilter(fmap, p)
    c1, c2 = np.array([[0.04, 0.01], [0.01, 0.02]]), np.array([[0.03, -0.005], [-0.005, 0.05]])
    z1, z2 = np.array([1.9, 2.1]), np.array([2.15, 1.95])
    fx = fm.Fixes.position(np.array([z1]), (c1[0, 0], c1[0, 1], c1[1, 1]))
    x, y, cov, flags = f.step(fx.loglik(lat, 0), None, 0.0)
    assert flags & wirepos.FLAG_REINIT
    own = h * h / 12
    assert (x, y) == pytest.approx(tuple(z1), abs=1e-4)
    assert cov == pytest.approx((2 * c1[0, 0] + own, 2 * c1[0, 1], 2 * c1[1, 1] + own), rel=2e-3)
    fx2 = fm.Fixes.position(np.array([z2]), (c2[0, 0], c2[0, 1], c2[1, 1]))
    x, y, cov, flags = f.step(fx2.loglik(lat, 0), None, 0.5, (0.0, 0.0))
    assert not flags & (wirepos.FLAG_REINIT | wirepos.FLAG_OUTLIER)
    a, b = np.linalg.inv(2 * c1), np.linalg.inv(2 * c2)
    s = np.linalg.inv(a + b)
    m = s @ (a @ z1 + b @ z2)
    assert (x, y) == pytest.approx(tuple(m), abs=2e-4)
    assert cov == pytest.approx((s[0, 0] + own, s[0, 1], s[1, 1] + own), rel=0.02, abs=2e-5)


def walk(n: int, seed: int) -> np.ndarray:
    """A path of n fixes 0.25 m apart through the 4 x 3 m floor, turning now and then, inside it."""
    rng = np.random.default_rng(seed)
    xy, a = [np.array([0.8, 0.8])], rng.uniform(0, 2 * np.pi)
    for _ in range(n - 1):
        for _ in range(50):
            a2 = a + rng.normal(0, 0.3)
            nxt = xy[-1] + 0.25 * np.array([np.cos(a2), np.sin(a2)])
            if 0.3 < nxt[0] < 3.7 and 0.3 < nxt[1] < 2.7:
                break
            a = rng.uniform(0, 2 * np.pi)
        a = a2
        xy.append(nxt)
    return np.array(xy)


def synthetic_tracks(n_tracks: int, seed: int, n: int = 40):
    """Tracks of fixes on the synthetic floor: each fix 0.6 m off the truth in a direction that holds over
    the track (the fixes' bias) plus noise; the field measured with 0.1 uT of noise; exact odometry."""
    rng = np.random.default_rng(seed)
    xys, preds, labels, ts, odos = [], [], [], [], []
    for k in range(n_tracks):
        xy = walk(n, seed * 100 + k)
        bias = 0.6 * np.array([np.cos(k * 2.1), np.sin(k * 2.1)])
        preds.append(xy + bias + rng.normal(0, 0.2, xy.shape))
        xys.append(xy)
        labels += [f"t{k}"] * n
        ts.append(0.5 * np.arange(n))
        odos.append(np.vstack([[0.0, 0.0], np.diff(xy, axis=0)]))
    xy = np.vstack(xys)
    field = field_of(xy) + rng.normal(0, 0.1, (len(xy), 3))
    return np.vstack(preds), xy, field, tk.Tracks.from_labels(labels, np.concatenate(ts)), np.vstack(odos)


def synthetic_map() -> fm.FieldMap:
    survey = floor(4.0, 3.0, 0.2)
    lat = fm.Lattice.around(survey, 0.1, 0.2)
    return fm.FieldMap.from_survey(lat, survey, field_of(survey))


def test_the_field_map_recovers_a_known_path_the_fixes_miss():
    """Biased fixes (0.6 m off, the same way along each track) with odometry: the filter matching the field
    follows the true path, the same filter without the field stays on the fixes' bias."""
    fmap = synthetic_map()
    pred, xy, field, tracks, odo = synthetic_tracks(3, seed=1)
    fixes = fm.Fixes.position(pred, (0.2, 0.0, 0.2))
    sigma = fm.field_sigma(fmap, field, xy)
    p = fm.MatchParams(temperature=0.5, field_sigma_ut=sigma, field_temperature=0.5, q=0.002)
    got = fm.evaluate(fmap, p, fixes, field, xy, tracks, odo)
    alone = fm.evaluate(fmap, replace(p, field_temperature=0.0), fixes, field, xy, tracks, odo)
    assert got.per_fix["median"] > 0.5
    assert alone.filtered["median"] > 0.4
    assert got.filtered["median"] < 0.15
    # its last 10 fixes of each track: on the path
    assert max(float(np.median(e[-10:])) for e in got.err_filt) < 0.15


def test_a_fix_the_map_does_not_explain_rules_out_nothing_beyond_the_cut():
    """The field's likelihood is cut at the chi-square's 99th percentile of the components given; a NaN
    component is not used."""
    fmap = synthetic_map()
    f = fm.FieldMatchFilter(fmap, fm.MatchParams(field_sigma_ut=(0.1, 0.1, 0.1)))
    far = f._field_loglik([500.0, 500.0, 500.0])
    assert np.all(far == -0.5 * fm.CUT_CHI2[3])
    only_z = f._field_loglik([np.nan, np.nan, float(fmap.field[7, 2])])
    assert only_z.max() == 0.0 and only_z.min() == -0.5 * fm.CUT_CHI2[1]


def test_the_fit_sees_the_training_walks_only():
    """The map holds its survey rows' field exactly (the training rows are all it is built from), and the
    fit's field sigma and v_max are those of the training walks it is given: the test walks are no argument
    of either."""
    survey = floor(4.0, 3.0, 0.2)
    train_rows, held_out = survey[::2], survey[1::2]
    lat = fm.Lattice.around(survey, 0.2, 0.1)  # one square per survey point, centred on it
    fmap = fm.FieldMap.from_survey(lat, train_rows, field_of(train_rows))
    assert np.allclose(fmap.at(train_rows), field_of(train_rows), atol=1e-9)
    assert np.abs(fmap.at(held_out) - field_of(held_out)).max() > 0.1  # interpolated, not their own
    pred, xy, field, tracks, odo = synthetic_tracks(2, seed=5, n=12)
    fixes = fm.Fixes.position(pred, (0.2, 0.0, 0.2))
    best, alone, how = fm.fit(fmap, fixes, field, xy, tracks, odo, temperatures=(0.5,))
    assert best.field_sigma_ut == fm.field_sigma(fmap, field, xy) == alone.field_sigma_ut
    r = field - fmap.at(xy)
    assert best.field_sigma_ut[2] == pytest.approx(1.4826 * np.median(np.abs(r[:, 2])), abs=1e-4)
    assert best.v_max_mps == pytest.approx(1.25 * np.percentile(tracks.speeds(xy), 99), abs=1e-3)
    assert alone.field_temperature == 0.0 and "training walks" in how
