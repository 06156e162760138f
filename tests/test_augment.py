"""mlp-mix's virtual fingerprints (magfuse.learn.augment): rows interpolated between spatial neighbours, and
LM networks that learn from them on their training part alone."""

from __future__ import annotations

import numpy as np

from magfuse.learn.augment import interpolated
from magfuse.learn.ensemble import merge
from magfuse.learn.lm import LMMLP


def survey(n=60, seed=0):
    """Places on a line, an input that is a smooth function of the place, a constant input, targets."""
    rng = np.random.default_rng(seed)
    pos = np.column_stack([np.sort(rng.uniform(0, 10, n)), np.zeros(n)])
    X = np.column_stack([np.tanh(pos[:, 0] / 5 - 1), np.full(n, 0.5)])
    return X, pos.copy(), pos


def test_virtual_rows_lie_between_a_row_and_one_of_its_neighbours():
    X, T, pos = survey()
    Xa, Ta = interpolated(X, T, pos, copies=2, noise=0.0, neighbours=3, seed=0)
    assert Xa.shape == (3 * len(X), 2) and Ta.shape == (3 * len(X), 2)
    np.testing.assert_array_equal(Xa[: len(X)], X)  # the surveyed rows first, as they were
    np.testing.assert_array_equal(Ta[: len(X)], T)
    near = np.argsort(np.abs(T[:, 0][:, None] - T[:, 0][None, :]), axis=1)[:, 1:4]  # 3 nearest others
    for c in range(2):
        vx, vt = Xa[(c + 1) * len(X) : (c + 2) * len(X)], Ta[(c + 1) * len(X) : (c + 2) * len(X)]
        np.testing.assert_allclose(vx[:, 1], 0.5)  # a constant input stays constant: no noise on it
        for i in range(len(X)):
            # one of row i's 3 nearest others j, and one weight lam for inputs and targets alike
            fits = []
            for j in near[i]:
                lam = (vt[i, 0] - T[j, 0]) / (T[i, 0] - T[j, 0])
                fits.append(0 <= lam <= 1 and abs(lam * X[i, 0] + (1 - lam) * X[j, 0] - vx[i, 0]) < 1e-9)
            assert any(fits), i


def test_noise_goes_on_the_varying_inputs_only_and_the_seed_fixes_the_rows():
    X, T, pos = survey()
    a = interpolated(X, T, pos, copies=1, noise=0.1, neighbours=5, seed=3)
    b = interpolated(X, T, pos, copies=1, noise=0.1, neighbours=5, seed=3)
    c = interpolated(X, T, pos, copies=1, noise=0.1, neighbours=5, seed=4)
    np.testing.assert_array_equal(a[0], b[0])
    assert not np.array_equal(a[0], c[0])
    np.testing.assert_allclose(a[0][len(X) :, 1], 0.5)
    # the varying input carries noise beyond what mixing alone gives: off the smooth curve of its target
    off = a[0][len(X) :, 0] - np.tanh(a[1][len(X) :, 0] / 5 - 1)
    assert np.std(off) > 0.05


def test_nothing_to_mix_leaves_the_rows_as_they_are():
    X, T, pos = survey(n=1)
    Xa, Ta = interpolated(X, T, pos, copies=3, noise=0.1, neighbours=5, seed=0)
    np.testing.assert_array_equal(Xa, X)
    Xa, Ta = interpolated(*survey(), copies=0, noise=0.1, neighbours=5, seed=0)
    assert len(Xa) == 60


def test_an_lm_network_mixes_its_training_part_and_keeps_its_validation_rows():
    X, _, pos = survey(n=80)
    Y = pos + np.column_stack([np.zeros(80), X[:, 0]])
    plain = LMMLP(4, seed=1).fit(X, Y)
    mixed = LMMLP(4, seed=1, mix=3).fit(X, Y)
    # the same 70/30 split: the validation rows are surveyed rows neither network learnt from
    for a, b in zip(plain.split_, mixed.split_, strict=True):
        np.testing.assert_array_equal(a, b)
    assert mixed.history["n_train"] == plain.history["n_train"]
    assert not np.array_equal(plain.predict(X), mixed.predict(X))
    # its training settings travel with it: a merged ensemble and a reloaded bundle say it mixed
    assert mixed.params()["mix"] == 3 and "mix" not in plain.params()
    assert merge([mixed, LMMLP(3, seed=2, mix=3).fit(X, Y)]).params()["mix"] == 3
    again = LMMLP.from_dict(mixed.to_dict())
    np.testing.assert_allclose(again.predict(X), mixed.predict(X))


def test_an_anchor_is_dropped_to_the_weakest_reading_on_virtual_rows_only():
    X, T, pos = survey(n=400)
    X = np.column_stack([X[:, 0], X[:, 0] / 2, X[:, 1]])  # two RSSI columns, then a field column
    Xa, _ = interpolated(X, T, pos, copies=2, noise=0.0, neighbours=5, seed=0, drop=0.3, drop_cols=2)
    virtual = Xa[len(X) :]
    assert (Xa[: len(X)] != -1.0).all()  # the surveyed rows as they were
    for c in (0, 1):
        share = np.mean(virtual[:, c] == -1.0)
        assert 0.25 < share < 0.35, share  # each RSSI column on its own, about 30 % of the virtual rows
    assert (virtual[:, 2] == 0.5).all()  # the field is no anchor: never dropped
