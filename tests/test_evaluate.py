"""Train, evaluate, export, report from the command line, on a survey in the store."""

from __future__ import annotations

import json

import numpy as np
import pytest

from magfuse.cli import main
from magfuse.learn.mlp_methods import AUTO_CANDIDATES
from magfuse.sim import World, load_scenario


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    """A room survey (every fourth grid point) imported through the generic CSV."""
    tmp = tmp_path_factory.mktemp("eval")
    s = World(load_scenario("room"), seed=0).paper_survey()
    rssi, mag = s.mean_rssi(), s.mag_calibrated_ut()
    rows = ["x,y," + ",".join(f"rssi_{a}" for a in s.anchor_ids) + ",bx,by,bz"]
    for i in range(0, len(s.xy), 4):
        cells = [f"{v:.3f}" for v in s.xy[i]] + ["" if np.isnan(v) else f"{v:.1f}" for v in rssi[i]]
        rows.append(",".join(cells + [f"{v:.3f}" for v in mag[i]]))
    (tmp / "room.csv").write_text("\n".join(rows) + "\n")
    no_mag = [",".join(r.split(",")[:7]) for r in rows]
    (tmp / "nomag.csv").write_text("\n".join(no_mag) + "\n")
    db = tmp / "s.sqlite"
    assert (
        main(["import", "--format", "generic", "--db", str(db), "--survey", "room", str(tmp / "room.csv")])
        == 0
    )
    assert (
        main(["import", "--format", "generic", "--db", str(db), "--survey", "nomag", str(tmp / "nomag.csv")])
        == 0
    )
    return tmp, db


def test_evaluate_prints_the_papers_table_and_writes_figures(store, capsys):
    tmp, db = store
    out = tmp / "eval"
    rc = main(
        [
            "evaluate",
            "--db",
            str(db),
            "--survey",
            "room",
            "--split",
            "every-second",
            "--features",
            "rssi,rssi+bxbybz",
            "--methods",
            "mlp-lm,wknn",
            "--hidden",
            "4,6",
            "--restarts",
            "2",
            "--out",
            str(out),
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert "split every-second" in text and "MAE ± STD [cm]" in text and "wall s" in text and "CPU s" in text
    assert text.count("mlp-lm") == 2 and text.count("wknn") == 2
    assert "MLP sweep hidden 4,6 x 2 restarts" in text
    results = json.loads((out / "results.json").read_text())
    assert all(r["mae"] < 2.0 for r in results)  # metres: far better than guessing in a 6.6 x 3.6 m room
    # each method's cost: the MLP's sweep (joblib workers) costs CPU, more than the neighbour search
    by = {(r["features"], r["method"]): r for r in results}
    assert all(r["seconds"] > 0 and r["cpu_seconds"] > 0 for r in results)
    assert by["rssi", "mlp-lm"]["cpu_seconds"] > by["rssi", "wknn"]["cpu_seconds"]
    assert "CPU s" in (out / "table.txt").read_text()
    assert (out / "cdf.png").stat().st_size > 5000 and (out / "error_map.png").stat().st_size > 5000
    assert main(["report", "--eval", str(out), "--out", str(tmp / "report.md")]) == 0
    report = (tmp / "report.md").read_text()
    assert "split every-second" in report and "cdf.png" in report


@pytest.mark.parametrize("method", ["mlp-lm", "mlp-cells", None])
def test_train_writes_a_bundle_that_exports_and_evaluates(store, capsys, method):
    tmp, db = store
    model = tmp / f"{method}.json"
    assert (
        main(
            [
                "train",
                *(["--method", method] if method else []),  # the default: mlp-auto
                "--db",
                str(db),
                "--survey",
                "room",
                "--features",
                "rssi+bxy_bz",
                "--split",
                "every-second",
                "--hidden",
                "5",
                "--restarts",
                "2",
                "--out",
                str(model),
            ]
        )
        == 0
    )
    b = json.loads(model.read_text())
    assert (
        b["format"] == "magfuse-model"
        and b["method"] == (method or "mlp-auto")
        and b["feature_set"] == "rssi+bxy_bz"
        and b["anchor_ids"] == [1, 2, 3, 4, 5]
    )
    assert b["report"]["protocol"] == "every-second" and "test" in b["report"]
    printed = capsys.readouterr().out
    assert b["report"]["architecture"] in printed  # the real architecture, not the merged width alone
    if method is None:
        r = b["report"]
        assert r["chosen"] in AUTO_CANDIDATES and r["inputs"] in ("rssi", "rssi+bxy_bz")
        assert b["model"]["class"] == ("CellMLP" if r["chosen"] == "mlp-cells" else "LMMLP")
        assert set(r["candidates_mae_m"]) == {
            f"{h} on {i}" for h in AUTO_CANDIDATES for i in ("rssi", "rssi+bxy_bz")
        }
        assert f"check MAE in held-out {r['check_tile_m']:.2f} m tiles" in printed
        W1 = np.asarray(b["model"]["W1"])
        assert (W1[:, 5:] == 0).all() == (r["inputs"] == "rssi")  # RSSI alone: no weight on Bxy, Bz
    assert len(b["report"]["error_cov_m2"]) == 3 and b["report"]["error_cov_m2"][0] > 0
    assert main(["export", "--model", str(model), "--format", "int8", "--out", str(tmp / "m.mfq")]) == 0
    assert main(["export", "--model", str(model), "--format", "onnx", "--out", str(tmp / "m.onnx")]) == 0
    assert (tmp / "m.mfq").read_bytes()[:4] == b"MFQM"
    capsys.readouterr()
    # the bundle loads back; the imported room has no test points to evaluate it on
    assert main(["evaluate", "--db", str(db), "--survey", "room", "--model", str(model)]) == 2
    assert "has no test points" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--features", "rssi+bq"], "unknown feature set 'rssi+bq'"),
        (["--survey", "nomag", "--features", "rssi+bxyz"], "needs magnetometer data"),
        (["--split", "grid-test"], "too small"),  # the imported room has no test points
        (["--split", "thirds"], "unknown split"),
        (["--hidden", "ten"], "--hidden takes sizes N and ranges LO-HI"),
        (["--hidden", "5,600"], "at most 511"),
        (["--check-tile", "0"], "--check-tile takes a positive size"),
        (["--not-heard", "-300"], "--not-heard takes a level from -200 to 0 dBm"),
        (["--tile-origin", "1"], "--tile-origin takes X,Y"),
        (["--split", "blocks:1:5", "--fold-seed", "-1"], "seed"),
    ],
)
def test_bad_requests_are_one_sentence_and_exit_2(store, capsys, args, message):
    _, db = store
    base = [
        "evaluate",
        "--db",
        str(db),
        "--survey",
        "room",
        "--split",
        "every-second",
        "--methods",
        "wknn",
    ]
    # later flags win in argparse, so the parametrised ones override the defaults above
    assert main(base + args) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and err.count("\n") == 0


def test_evaluate_help_names_every_method(capsys):
    from magfuse.learn.methods import names

    with pytest.raises(SystemExit):
        main(["evaluate", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert all(f" {m}," in text or f" {m})" in text or f" {m};" in text for m in names())


def test_the_not_heard_value_fills_training_inputs_and_goes_into_the_model(store, tmp_path):
    from magfuse.learn.dataset import Dataset

    _, db = store
    d = Dataset.from_store(db, "room")
    d.rssi[::3, 0] = np.nan  # anchor 1 unheard at every third point
    assert d.features("rssi")[::3, 0].tolist() == [-100.0] * len(d.rssi[::3])
    model = tmp_path / "m.json"
    args = ["train", "--method", "mlp-lm", "--db", str(db), "--survey", "nomag", "--features", "rssi"]
    args += ["--split", "every-second", "--hidden", "3", "--restarts", "1", "--not-heard", "-95.5"]
    assert main([*args, "--out", str(model)]) == 0
    b = json.loads(model.read_text())
    assert b["floor_dbm"] == -95.5  # the board fills an anchor it does not hear with the same value
    assert main(["export", "--model", str(model), "--format", "int8", "--out", str(tmp_path / "m.mfq")]) == 0
