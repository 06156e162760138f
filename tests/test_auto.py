"""mlp-auto, the default method: head and inputs chosen by the error in held-out tiles of the training rows."""

from __future__ import annotations

import numpy as np
import pytest

from magfuse.errors import UserError
from magfuse.learn.mlp_methods import AUTO_CANDIDATES, auto_inputs, check_tile_m, check_tiles, zero_inputs


def _field(n_side=12, repeats=2, seed=0, step=0.2):
    """A square grid at `step` m, each point scanned `repeats` times: three smooth RSSI-like inputs and one
    magnetic-like input that is pure noise."""
    rng = np.random.default_rng(seed)
    g = np.arange(n_side) * step
    xy = np.array([(x, y) for x in g for y in g])
    loc = np.repeat(np.arange(len(xy)), repeats)
    xy = xy[loc]
    s = 2.2 / (step * (n_side - 1))
    f = np.column_stack([np.sin(2 * s * xy[:, 0]), np.cos(2 * s * xy[:, 1]), np.sin(s * xy.sum(1))])
    noise = rng.uniform(-1, 1, (len(xy), 1))
    return np.column_stack([f + rng.normal(0, 0.01, f.shape), noise]), xy, loc


def test_check_tiles_scale_with_the_site_and_keep_locations_whole():
    _, Y, loc = _field()  # 2.2 m square at 0.2 m: 3 spacings (0.6 m) are more than 1/16 of the site
    assert check_tile_m(Y, loc) == pytest.approx(0.6)
    _, Y2, loc2 = _field(n_side=81, repeats=1, step=0.25)  # 20 m square at 0.25 m: 1/16 of it, 1.25 m
    assert check_tile_m(Y2, loc2) == pytest.approx(1.25)
    tiles, size = check_tiles(Y2, loc2)
    # 16 x 16 tiles of 5 x 5 points, and the far edges' row and column
    assert size == pytest.approx(1.25) and len(np.unique(tiles)) == 17 * 17
    tiles, size = check_tiles(Y, loc, 1.0)  # settable
    assert size == 1.0 and len(np.unique(tiles)) == 9
    for g in np.unique(loc):  # a location in one tile
        assert len(set(tiles[loc == g])) == 1
    with pytest.raises(UserError, match="cannot hold out 2.00 m tiles .* 4 tiles, .* at least 5"):
        check_tiles(Y, loc, 2.0)


def test_input_choices_and_zeroed_inputs():
    assert auto_inputs("rssi+bxbybz", 9) == {"rssi": [6, 7, 8], "rssi+bxbybz": []}
    assert auto_inputs("rssi+bxyz", 4) == {"rssi": [3], "rssi+bxyz": []}
    assert auto_inputs("rssi", 6) == {"rssi": []} and auto_inputs("bxy_bz", 2) == {"bxy_bz": []}
    from magfuse.learn.ensemble import merge
    from magfuse.learn.lm import LMMLP

    X, Y, loc = _field()
    nets = [LMMLP(h, seed=h).fit(X, Y, groups=loc) for h in (3, 4)]
    model = merge(nets)
    zero_inputs(model, [3])
    assert (model.W1[:, 3] == 0).all() and all((m.W1[:, 3] == 0).all() for m in model.members_)
    other = X.copy()
    other[:, 3] = -X[:, 3]
    np.testing.assert_array_equal(model.predict(X), model.predict(other))


@pytest.mark.slow
def test_mlp_auto_chooses_head_and_inputs_by_the_error_in_held_out_tiles():
    from magfuse.learn.methods import fit
    from magfuse.learn.registry import Context, Sweep

    X, Y, loc = _field(n_side=10, repeats=1)  # 100 rows in 9 check tiles: ten fits of a few seconds
    ctx = Context(None, "rssi+bxyz", 0, Sweep((3,), 1), groups=loc)
    model, info = fit("mlp-auto", ctx, X, Y)
    tiles, size = check_tiles(Y, loc)
    assert info["check_tile_m"] == size
    expect = {}
    for inputs, off in (("rssi", [3]), ("rssi+bxyz", [])):
        x = X.copy()
        x[:, off] = 0.0
        for head in AUTO_CANDIDATES:
            # each candidate holds out whole check tiles itself and is scored on the rows it held out
            sub = Context(None, "rssi+bxyz", 0, ctx.sweep, groups=loc, tiles=tiles)
            _, cinfo = fit(head, sub, x, Y)
            expect[f"{head} on {inputs}"] = cinfo["held_out_mae_m"]
    assert info["candidates_mae_m"] == pytest.approx(expect)
    assert f"{info['chosen']} on {info['inputs']}" == min(expect, key=lambda k: expect[k])
    # the chosen candidate, refitted on every training row, is the model returned
    x = X.copy()
    if info["inputs"] == "rssi":
        x[:, 3] = 0.0
    again, _ = fit(info["chosen"], ctx, x, Y)
    zero_inputs(again, [3] if info["inputs"] == "rssi" else [])
    np.testing.assert_allclose(model.predict(X), again.predict(X))
    if info["inputs"] == "rssi":  # the fourth input did not lower the check's error: it has no weight
        assert (model.W1[:, 3] == 0).all()
    assert info["architecture"].endswith(f"inputs {info['inputs']}")


def test_mlp_auto_considers_only_candidates_that_fit_the_board(monkeypatch):
    from magfuse.fw import boardprofile
    from magfuse.learn.methods import fit
    from magfuse.learn.registry import Context, Sweep

    X, Y, loc = _field()
    # an LM network fits beside its Kalman filter (trackheap: 7360 bytes), a cells head beside its grid filter does not
    tiny = dict(boardprofile.get(), name="tiny", model_budget_bytes=12000)
    monkeypatch.setitem(boardprofile.PROFILES, "tiny", tiny)
    ctx = Context(None, "rssi", 0, Sweep((3, 6), 1, n_jobs=1), "tiny", groups=X[:, 0] * 0 + loc)
    _, info = fit("mlp-auto", ctx, X[:, :3], Y)
    # the two position heads fit, the cells head does not
    assert info["chosen"] in ("mlp-lm-ens", "mlp-mix")
    assert list(info["candidates_mae_m"]) == ["mlp-lm-ens on rssi", "mlp-mix on rssi"]
    assert (
        "mlp-cells on rssi" in info["too_large_bytes"]
        and "not considered, too large for the board" in info["choice"]
    )
    assert info["resident_bytes"] <= 12000 and info["board"] == "tiny"
