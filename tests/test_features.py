"""Features and scaling: one definition for board and host, and scaling that never sees test data."""

from __future__ import annotations

import numpy as np
import pytest

from magfuse.errors import UserError
from magfuse.features import FEATURE_SETS, MinMax, features_from_arrays
from magfuse.fw import features as fw


def _data(n=40, a=5, seed=0):
    rng = np.random.default_rng(seed)
    rssi = np.round(rng.uniform(-95, -40, (n, a)))
    rssi[rng.random((n, a)) < 0.2] = np.nan
    mag = rng.normal([10, -15, -42], 8, (n, 3))
    return rssi, mag


@pytest.mark.parametrize("fset", FEATURE_SETS)
def test_host_features_equal_the_firmware_definition_row_by_row(fset):
    rssi, mag = _data()
    x = features_from_arrays(rssi, mag, fset)
    assert x.shape == (40, fw.width(fset, 5))
    for i in range(len(x)):
        row = fw.vector(fset, [None if np.isnan(v) else float(v) for v in rssi[i]], tuple(mag[i]))
        np.testing.assert_allclose(x[i], row, rtol=0, atol=1e-12)
    lo, hi = x.min(axis=0), x.max(axis=0)
    z = MinMax(lo, hi).transform(x)
    np.testing.assert_allclose(z[3], fw.scale(list(x[3]), list(lo), list(hi)), atol=1e-12)


def test_the_paper_magnitudes_and_the_missing_anchor_floor():
    v = fw.vector("rssi+bxy_bz", [-61.0, None], (3.0, 4.0, -40.0))
    assert v == [-61.0, -100.0, 5.0, -40.0]  # eq. 3: Bxy = sqrt(3^2 + 4^2)
    assert fw.vector("bxyz", [], (2.0, 3.0, 6.0)) == [7.0]  # eq. 2


def test_bad_feature_requests_are_one_sentence():
    rssi, mag = _data()
    with pytest.raises(UserError, match=r"unknown feature set 'rssi\+bz'"):
        features_from_arrays(rssi, mag, "rssi+bz")
    no_mag = np.full_like(mag, np.nan)
    with pytest.raises(UserError, match="needs magnetometer data, and 40 points have none"):
        features_from_arrays(rssi, no_mag, "rssi+bxyz")


def test_scaling_is_fitted_on_training_rows_only():
    rssi, mag = _data()
    x = features_from_arrays(rssi, mag, "rssi+bxbybz")
    train, test = np.arange(0, 40, 2), np.arange(1, 40, 2)
    before = MinMax.fit(x[train])
    poisoned = x.copy()
    poisoned[test] = 1e6  # whatever the test rows hold, the training constants do not move
    after = MinMax.fit(poisoned[train])
    np.testing.assert_array_equal(before.lo, after.lo)
    np.testing.assert_array_equal(before.hi, after.hi)
    assert MinMax.fit(poisoned).hi.max() == 1e6  # ...whereas fitting on all rows would have leaked
