"""Anchor ranking by permutation importance on held-out tiles (magfuse.mapping.rank, `magfuse map rank`)."""

import numpy as np
import pytest

from magfuse import cli
from magfuse.errors import UserError
from magfuse.learn.dataset import Dataset
from magfuse.mapping.rank import format_ranking, rank_inputs
from magfuse.records import MagReading, PointRecord, RssiReading
from magfuse.store import Store


def _site(seed=0):
    """An 8 x 6 m floor on a 0.4 m grid: anchors 1-3 follow log-distance path loss from three corners,
    anchor 4 is noise that says nothing of position; the field is the same everywhere."""
    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(np.arange(0.2, 8.0, 0.4), np.arange(0.2, 6.0, 0.4), indexing="ij"), -1).reshape(
        -1, 2
    )
    corners = np.array([[0.0, 0.0], [8.0, 0.0], [0.0, 6.0]])
    d = np.maximum(np.linalg.norm(g[:, None, :] - corners[None], axis=2), 0.1)
    rssi = np.column_stack(
        [-40.0 - 25.0 * np.log10(d) + rng.normal(0, 1.0, d.shape), rng.normal(-70, 3, len(g))]
    )
    mag = np.tile([20.0, 0.0, -40.0], (len(g), 1)) + rng.normal(0, 0.05, (len(g), 3))
    return g, rssi, mag


def test_the_informative_anchors_rank_above_the_noise_and_k_best_keeps_them():
    g, rssi, mag = _site()
    d = Dataset(
        "site",
        g,
        np.full(len(g), "grid"),
        np.array([f"p{i}" for i in range(len(g))]),
        rssi,
        mag,
        (1, 2, 3, 4),
    )
    r = rank_inputs(d, "rssi+bxbybz", "knn", tile_m=2.0, folds=4, repeats=2, seed=0)
    imp = dict(zip(r.inputs, r.importance_m, strict=True))
    assert min(imp["anchor 1"], imp["anchor 2"], imp["anchor 3"]) > 0.2
    assert abs(imp["anchor 4"]) < 0.1 and max(abs(imp["Bx"]), abs(imp["By"]), abs(imp["Bz"])) < 0.1
    assert r.kbest[-1][1][-1] == 4 and set(r.kbest[2][1]) == {1, 2, 3}
    assert r.kbest[2][2] < r.kbest[0][2]  # three good anchors place better than one
    table = format_ranking(r)
    assert "4-fold cross-validation over 2 m tiles" in table
    assert {ln.split()[1] for ln in table.splitlines()[2:5]} == {"1", "2", "3"}  # the three that matter first
    with pytest.raises(UserError, match="needs RSSI inputs"):
        rank_inputs(d, "bxbybz")


def test_map_rank_prints_the_tables_of_a_stored_survey(tmp_path, capsys):
    g, rssi, mag = _site(1)
    pts = [
        PointRecord(i, "grid", x, y, rssi=tuple(RssiReading(a + 1, 1, float(rssi[i, a])) for a in range(4)),
                    mag=MagReading(1, tuple(float(v) for v in mag[i])))
        for i, (x, y) in enumerate(g)
    ]  # fmt: skip
    db = tmp_path / "s.sqlite"
    with Store.open(db) as st:
        st.import_survey("site", "0" * 64, [1, 2, 3, 4], pts)
    assert (
        cli.main(["map", "rank", "--db", str(db), "--features", "rssi", "--repeats", "2", "--folds", "3"])
        == 0
    )
    out = capsys.readouterr().out
    assert "permutation importance, wknn on rssi" in out and " 4 " in out.splitlines()[-1]
    assert cli.main(["map", "rank", "--db", str(db), "--method", "nope"]) == 2
    assert "unknown method 'nope'" in capsys.readouterr().err
    assert cli.main(["map", "rank", "--db", str(tmp_path / "none.sqlite")]) == 2
