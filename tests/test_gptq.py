"""The one-plane output layer's rounding (magfuse.gptq, docs/model-format.md "Arithmetic"): GPTQ on
activations of the training box follows the float model more closely than rounding each weight to its
nearest step, on inputs it was not fitted on, and through the whole int8 export."""

from __future__ import annotations

import numpy as np
import pytest
from test_export import _model

from magfuse import gptq
from magfuse.export import int8_artifact, int8_predict


def _merged(seed=0, h=16, members=5, cells=30):
    """test_export's random cells head (and inputs from its training range) reshaped like mlp-cells' merged
    network of one output plane: members noisy copies of one hidden layer (correlated activations), each
    with its own output weights, averaged."""
    m, x = _model(seed, h=members * h, cells=cells)
    rng = np.random.default_rng(seed + 50)
    w0, b0 = rng.normal(0, 1.0, (h, x.shape[1])), rng.normal(0, 0.3, h)
    m.w1 = np.vstack([w0 + rng.normal(0, 0.15, w0.shape) for _ in range(members)])
    m.b1 = np.concatenate([b0 + rng.normal(0, 0.05, h) for _ in range(members)])
    m.w2, m.out_planes = rng.normal(0, 2.0, (cells, members * h)) / members, 1
    return m, x


def _logit_rms(m, hi, bias, scale, z):
    return float(np.sqrt(np.mean((z @ (hi * scale[:, None] - m.w2).T + bias - m.b2) ** 2)))


def test_uncorrelated_activations_round_to_the_nearest_step():
    rng = np.random.default_rng(1)
    w = rng.normal(0, 1, (6, 10))
    s = np.abs(w).max(axis=1) / 127
    q = gptq.round_rows(w, s, np.eye(10) * 0.3)
    assert np.array_equal(q, np.round(w / s[:, None]).astype(np.int8))


def test_gptq_moves_the_logits_less_than_nearest_rounding_on_inputs_it_did_not_see():
    m, x = _merged()
    s = np.abs(m.w2).max(axis=1) / 127
    hi, bias = gptq.one_plane(m.w2, s, gptq.box_activations(m), m.b2)
    near, kept = gptq.one_plane(m.w2, s, gptq.box_activations(m), m.b2, free=np.zeros(len(s), bool))
    assert np.array_equal(near, np.round(m.w2 / s[:, None])) and np.array_equal(kept, m.b2)
    assert np.abs(hi.astype(int)).max() <= 127
    for z in (gptq.box_activations(m, seed=7), m.hidden(x)):  # another box sample; the inputs themselves
        assert _logit_rms(m, hi, bias, s, z) < 0.7 * _logit_rms(m, near, kept, s, z)


def test_a_row_whose_scale_was_raised_keeps_its_nearest_steps_and_bias():
    m, _ = _merged(seed=2)
    s = np.abs(m.w2).max(axis=1) / 127
    free = np.ones(len(s), bool)
    free[[0, 5]] = False
    hi, bias = gptq.one_plane(m.w2, s, gptq.box_activations(m), m.b2, free=free)
    assert np.array_equal(hi[~free], np.round(m.w2[~free] / s[~free, None]))
    assert np.array_equal(bias[~free], m.b2[~free]) and not np.array_equal(bias[free], m.b2[free])


def test_the_int8_export_follows_the_float_model_closer_than_nearest_rounding(monkeypatch):
    m, x = _merged(seed=3)
    art = int8_artifact(m)
    assert art == int8_artifact(m)  # seeded: the same bytes each time
    err = np.hypot(*(int8_predict(art, x) - m.predict(x)).T)
    real = gptq.one_plane
    monkeypatch.setattr(
        gptq, "one_plane", lambda w, s, z, b, free=None: real(w, s, z, b, np.zeros(len(w), bool))
    )
    near = np.hypot(*(int8_predict(int8_artifact(m), x) - m.predict(x)).T)
    assert np.percentile(err, 95) < 0.7 * np.percentile(near, 95)
    assert err.mean() < 0.7 * near.mean()


def test_two_output_planes_are_not_rounded_by_gptq(monkeypatch):
    m, x = _merged(seed=4)
    m.out_planes = 2
    monkeypatch.setattr(gptq, "one_plane", lambda *a, **k: pytest.fail("GPTQ ran on two planes"))
    err = np.hypot(*(int8_predict(int8_artifact(m), x) - m.predict(x)).T)
    assert err.max() < 0.005  # metres: 15-bit output weights
