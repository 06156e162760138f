"""The Bayesian baseline (magfuse.learn.bayes, paper 004's BYS): its Gaussians, posterior and CV, and the
`magfuse evaluate` verb running it on a stored survey."""

from __future__ import annotations

import numpy as np
import pytest
from test_baselines import CTX, synthetic_layout
from test_evaluate import store  # noqa: F401  (the module-scoped room survey in a store)

from magfuse.cli import main
from magfuse.learn.bayes import Bayes
from magfuse.learn.methods import make, names


def test_bayes_is_a_registered_baseline_made_from_the_context():
    assert "bayes" in names("baseline")
    m = make("bayes", CTX)
    assert isinstance(m, Bayes) and m.seed == CTX.seed


def test_a_query_at_a_location_mean_is_placed_there_and_the_posterior_is_sharp():
    """Three locations, five noisy rows each: a query equal to one location's mean fingerprint gets that
    location's position, with a posterior covariance far below the locations' own spread."""
    rng = np.random.default_rng(1)
    pos = np.array([[0.0, 0.0], [4.0, 0.0], [0.0, 3.0]])
    means = np.array([[-0.8, 0.1], [0.3, 0.9], [0.7, -0.6]])
    X = np.concatenate([m + rng.normal(0, 0.03, (5, 2)) for m in means])
    Y = np.repeat(pos, 5, axis=0)
    model = Bayes(tau=0.02).fit(X, Y)
    assert model.chosen_["locations"] == 3
    q = np.array([X[Y[:, 0] == 4.0].mean(axis=0)])
    P, C = model.posterior(q)
    assert np.allclose(P, [[4.0, 0.0]], atol=1e-3)
    assert np.allclose(C[0], C[0].T) and np.all(np.linalg.eigvalsh(C[0]) >= -1e-12)
    assert np.trace(C[0]) < 1e-3
    # Halfway between two means in signal space, the estimate lies between their positions.
    mid = Bayes(tau=0.5).fit(X, Y).predict((means[0] + means[1])[None, :] / 2)[0]
    assert 0.5 < mid[0] < 3.5


def test_a_location_whose_feature_varies_is_forgiving_in_that_feature():
    """Two locations, the query off both means by the same amount in feature 0: the location whose rows
    spread widely in feature 0 explains it better, so the estimate goes there (the per-location variance)."""
    rng = np.random.default_rng(2)
    wide = np.column_stack([rng.normal(0.0, 0.5, 40), rng.normal(0.0, 0.02, 40)])
    tight = np.column_stack([rng.normal(0.0, 0.02, 40), rng.normal(0.5, 0.02, 40)])
    wide[:, 0] -= wide[:, 0].mean()
    tight[:, 0] -= tight[:, 0].mean()
    X = np.concatenate([wide, tight])
    Y = np.repeat(np.array([[1.0, 1.0], [5.0, 1.0]]), 40, axis=0)
    model = Bayes(tau=0.02, prior_rows=0.0).fit(X, Y)
    q = np.array([[0.4, 0.25]])  # 0.4 off both in feature 0, equidistant in feature 1
    assert model.predict(q)[0, 0] < 1.5


def test_cv_picks_tau_on_the_training_rows_and_one_seed_gives_one_model():
    Xtr, Ytr, Xte, Yte = synthetic_layout()
    a = make("bayes", CTX).fit(Xtr, Ytr)
    b = make("bayes", CTX).fit(Xtr, Ytr)
    assert a.params()["chosen"]["tau"] in Bayes.TAU_GRID
    assert set(a.params()["chosen"]["cv_error_m"]) == {str(t) for t in Bayes.TAU_GRID}
    assert np.array_equal(a.predict(Xte), b.predict(Xte))
    err = np.linalg.norm(a.predict(Xte) - Yte, axis=1).mean()
    assert err < 0.6, f"{err:.2f} m on the synthetic layout"


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="tau must be > 0"):
        Bayes(tau=0.0)


def test_evaluate_runs_the_bayesian_baseline_on_a_stored_survey(store, capsys):  # noqa: F811
    _tmp, db = store
    rc = main(
        ["evaluate", "--db", str(db), "--survey", "room", "--split", "every-second", "--features", "rssi"]
        + ["--methods", "bayes,centroid"]
    )
    assert rc == 0
    rows = {
        line.split()[1]: line
        for line in capsys.readouterr().out.splitlines()
        if " bayes " in line or " centroid " in line
    }
    assert set(rows) == {"bayes", "centroid"}
    mae = {k: float(v.split()[2]) for k, v in rows.items()}
    assert mae["bayes"] < 0.5 * mae["centroid"], mae
