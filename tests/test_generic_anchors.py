"""The generic CSV's anchors side file: anchor positions for imported data (so pathloss_knn runs on it)."""

from __future__ import annotations

import numpy as np
import pytest

from magfuse.cli import main
from magfuse.learn.dataset import Dataset
from magfuse.store import Store


def _survey(tmp, anchors_text: str | None):
    """A 4 x 4 m grid at 0.5 m heard by three anchors (log-distance RSSI), with or without a side file."""
    at = {1: (0.0, 0.0), 2: (4.0, 0.0), 3: (2.0, 4.0)}
    rows = ["x,y,rssi_1,rssi_2,rssi_3"]
    for x in np.arange(0, 4.01, 0.5):
        for y in np.arange(0, 4.01, 0.5):
            r = [-40 - 20 * np.log10(max(np.hypot(x - ax, y - ay), 0.1)) for ax, ay in at.values()]
            rows.append(",".join([f"{x:g}", f"{y:g}", *(f"{v:.1f}" for v in r)]))
    src = tmp / "fp.csv"
    src.write_text("\n".join(rows) + "\n")
    if anchors_text is not None:
        (tmp / "fp.anchors.csv").write_text(anchors_text)
    return src


def test_the_side_file_gives_anchor_positions_and_pathloss_knn_runs(tmp_path, capsys):
    src = _survey(tmp_path, "# anchor positions, metres\nid,x,y,z\n1,0,0,2.5\n2,4,0,2.5\n3,2,4,2.5\n")
    db = tmp_path / "s.sqlite"
    assert main(["import", "--format", "generic", "--db", str(db), "--survey", "s", str(src)]) == 0
    with Store.open(db, create=False) as st:
        t = st.load_survey("s")
    np.testing.assert_allclose(t.anchor_xyz, [[0, 0, 2.5], [4, 0, 2.5], [2, 4, 2.5]])
    d = Dataset.from_store(db)
    np.testing.assert_allclose(d.anchor_xy, [[0, 0], [4, 0], [2, 4]])
    args = ["evaluate", "--db", str(db), "--split", "blocks:1:3", "--features", "rssi"]
    assert main([*args, "--methods", "pathloss_knn"]) == 0
    assert "pathloss_knn" in capsys.readouterr().out


def test_without_a_side_file_positions_are_unknown(tmp_path):
    src = _survey(tmp_path, None)
    db = tmp_path / "s.sqlite"
    assert main(["import", "--format", "generic", "--db", str(db), "--survey", "s", str(src)]) == 0
    assert Dataset.from_store(db).anchor_xy is None


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("id,x\n1,0\n", "header is id,x,y or id,x,y,z"),
        ("id,x,y\n7,0,0\n", "anchor 7 has no rssi_<id> column in fp.csv"),
        ("id,x,y\n1,0,0\n1,1,1\n", "anchor 1 is given twice"),
        ("id,x,y\n1,zero,0\n", "line 2"),
        ("id,x,y\n1,0\n", "the row has 2 cells"),
        ("", "is empty"),
    ],
)
def test_a_bad_side_file_is_one_sentence_and_nothing_written(tmp_path, capsys, text, message):
    src = _survey(tmp_path, text)
    db = tmp_path / "s.sqlite"
    assert main(["import", "--format", "generic", "--db", str(db), "--survey", "s", str(src)]) == 2
    err = capsys.readouterr().err
    assert message in err and "fp.anchors.csv" in err and err.count("\n") == 1, err
    assert not db.exists()


def test_top_anchors_are_chosen_on_training_rows_only(tmp_path, capsys):
    import json

    from magfuse.errors import UserError
    from magfuse.learn.dataset import anchors_option

    xy = np.column_stack([np.arange(6.0), np.zeros(6)])
    nan = np.nan
    # anchor 10 is heard in every training row (0-3), anchor 30 in every test row (4-5) and nowhere else
    rssi = np.array([[-50, -60, nan]] * 2 + [[-50, nan, nan]] * 2 + [[nan, -60, -70]] * 2, dtype=float)
    d = Dataset(
        "t", xy, np.array(["grid"] * 6), np.array([f"p{i}" for i in range(6)]), rssi, None, (10, 20, 30)
    )
    top = d.top_anchors(np.arange(4), 2)
    assert top.anchor_ids == (10, 20) and top.rssi.shape == (6, 2)
    assert d.top_anchors(np.arange(4, 6), 1).anchor_ids == (20,)  # ties to the lower column
    assert d.top_anchors(np.arange(4), 5) is d
    assert anchors_option("top:8") == 8 and anchors_option(None) is None
    with pytest.raises(UserError, match="--anchors takes all or top:K"):
        anchors_option("best:3")
    # through evaluate: each fold's anchors are its training rows' choice, and named in results.json
    src = _survey(tmp_path, None)
    db = tmp_path / "s.sqlite"
    assert main(["import", "--format", "generic", "--db", str(db), "--survey", "s", str(src)]) == 0
    out = tmp_path / "eval"
    args = ["evaluate", "--db", str(db), "--split", "blocks:1:3", "--features", "rssi", "--methods", "wknn"]
    assert main([*args, "--anchors", "top:2", "--out", str(out)]) == 0
    folds = json.loads((out / "results.json").read_text())[0]["info"]["folds"]
    assert len(folds) == 3 and all(len(f["anchors"]) == 2 for f in folds)
    capsys.readouterr()
    assert main([*args, "--anchors", "top:0"]) == 2
    assert "--anchors takes all or top:K" in capsys.readouterr().err
