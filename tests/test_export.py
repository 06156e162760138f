"""Export: the board's int8 model computes what the host computes; ONNX equals the float model; bad
artifacts are refused."""

from __future__ import annotations

import json
import struct
from binascii import unhexlify

import numpy as np
import onnxruntime as ort
import pytest
from conftest import ROOT, VECTORS

from magfuse.export import FloatMLP, int8_artifact, int8_predict, onnx_model
from magfuse.fw import mlpq


def _model(seed=0, d=8, h=20, cells=0):
    """A random float model on a random input range: the position head, or `cells` cells."""
    rng = np.random.default_rng(seed)
    x = np.column_stack([rng.uniform(-95, -40, (200, 5)), rng.normal(0, 10, (200, d - 5))])
    if cells:
        one = np.ones(2)
        cent = rng.uniform([0.2, 0.2], [11.8, 7.8], (cells, 2))
        args = (rng.normal(0, 1.5, (cells, h)), rng.normal(0, 0.5, cells), -one, one, np.zeros(3), cent)
        return FloatMLP(
            "rssi+bxbybz", [1, 2, 3, 4, 5], -100.0, x.min(0), x.max(0), *_hidden(rng, h, d), *args
        ), x
    m = FloatMLP(
        "rssi+bxbybz",
        [1, 2, 3, 4, 5],
        -100.0,
        x.min(0),
        x.max(0),
        *_hidden(rng, h, d),
        rng.normal(0, 0.2, (2, h)),
        rng.normal(0, 0.1, 2),
        np.array([0.2, 0.2]),
        np.array([11.8, 7.8]),
        np.array([0.3, 0.0, 0.2]),
    )
    return m, x


def _hidden(rng, h, d):
    return rng.normal(0, 0.5, (h, d)), rng.normal(0, 0.3, h)


@pytest.mark.parametrize("cells", [0, 40])
def test_onnx_output_equals_the_float_model(cells):
    m, x = _model(cells=cells)
    sess = ort.InferenceSession(onnx_model(m).SerializeToString())
    out = sess.run(None, {"features": x.astype(np.float32)})[0]
    assert out.shape == (len(x), 2)
    assert np.abs(out - m.predict(x)).max() < 1e-5


@pytest.mark.parametrize("cells", [0, 40])
def test_int8_follows_the_float_model_closely(cells):
    m, x = _model(cells=cells)
    err = np.hypot(*(int8_predict(int8_artifact(m), x) - m.predict(x)).T)
    assert err.max() < 0.005 and err.mean() < 0.001  # metres; tools/bench_infer.py measures trained models


def test_the_vectors_are_what_the_code_produces():
    data = json.loads((VECTORS / "mlpq.json").read_text())
    assert sorted(data) == ["cells", "position"]
    for head, part in data.items():
        model = mlpq.Model(unhexlify(part["artifact_hex"]))
        assert model.head == (mlpq.HEAD_CELLS if head == "cells" else mlpq.HEAD_POSITION)
        for v in part["vectors"]:
            acc = model.outputs(model.hidden(model.quantize(v["x"])))
            assert acc == v["acc"]
            assert list(model.position(acc)) == v["pos"]


def test_the_unix_port_equals_the_host_int8_reference_exactly(run_micropython):
    proc = run_micropython(ROOT / "tests" / "mpy" / "check_mlpq_vectors.py", str(VECTORS / "mlpq.json"))
    out = proc.stdout.decode()
    assert proc.returncode == 0, out + proc.stderr.decode()
    assert "160 passed, 0 failed" in out  # 40 vectors, two heads, plain and viper


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        (lambda b: b[:-9], "CRC mismatch"),
        (lambda b: b[:40] + bytes([b[40] ^ 0x10]) + b[41:], "CRC mismatch"),
        (lambda b: b"XXXX" + b[4:], "bad magic"),
        (lambda b: _recrc(b[:4] + b"\x02" + b[5:]), "version 2; this firmware reads 3"),
        (lambda b: _recrc(b[:-4] + b"\x00\x00"), "unexpected bytes"),
    ],
)
def test_a_damaged_artifact_is_refused(damage, message):
    m, _ = _model()
    with pytest.raises(ValueError, match=message):
        mlpq.Model(damage(int8_artifact(m)))


def test_an_unknown_output_head_is_refused():
    m, _ = _model()
    art = int8_artifact(m)
    at = 4 + 1 + 1 + len(m.feature_set) + 1 + len(m.anchor_ids) + 4 + 1 + 2  # the head byte
    assert art[at] == mlpq.HEAD_POSITION
    with pytest.raises(ValueError, match="unknown output head 7"):
        mlpq.Model(_recrc(art[:at] + b"\x07" + art[at + 1 :]))


def test_a_trained_cell_mlp_exports_to_what_it_predicts():
    from magfuse.features import MinMax
    from magfuse.models.cells import CellMLP

    rng = np.random.default_rng(3)
    xy = rng.uniform(0, 6, (300, 2))
    raw = np.column_stack(
        [-40 - 20 * np.log10(0.3 + np.hypot(*(xy - a).T)) for a in ((0, 0), (6, 0), (3, 6))]
    )
    raw = np.column_stack([raw, np.sin(xy[:, 0]) * 5 + 20, np.cos(xy[:, 1]) * 5 - 40, -xy.sum(1)])
    sc = MinMax.fit(raw)
    model = CellMLP(hidden=8, members=3, seed=0, n_jobs=1).fit(sc.transform(raw), xy)
    fm = FloatMLP.from_model(model, sc, "rssi+bxbybz", [1, 2, 3])
    assert np.abs(fm.predict(raw) - model.predict(sc.transform(raw))).max() < 1e-9
    err = np.hypot(*(int8_predict(int8_artifact(fm), raw) - fm.predict(raw)).T)
    assert err.max() < 0.01  # metres


def test_a_model_the_board_cannot_feed_is_refused():
    m, _ = _model()
    model = mlpq.Model(int8_artifact(m))
    model.check([1, 2, 3, 4, 5], has_mag=True)
    with pytest.raises(ValueError, match=r"for anchors \[1, 2, 3, 4, 5\], the board has \[1, 2, 3\]"):
        model.check([1, 2, 3], has_mag=True)
    with pytest.raises(ValueError, match="no magnetometer"):
        model.check([1, 2, 3, 4, 5], has_mag=False)


def _recrc(b: bytes) -> bytes:
    from binascii import crc32

    body = b[:-4]
    return body + struct.pack("<I", crc32(body) & 0xFFFFFFFF)


def test_an_artifact_too_large_for_the_board_is_refused_at_export(tmp_path, capsys):
    from magfuse.cli import main
    from magfuse.features import MinMax
    from magfuse.models.cells import CellMLP

    rng = np.random.default_rng(0)
    m = CellMLP()
    m.W1, m.b1 = rng.normal(size=(600, 8)), np.zeros(600)  # 2 planes x 60 cells x 600 neurons: 72 kB
    m.W2, m.b2 = rng.normal(size=(60, 600)), np.zeros(60)
    m.centroids, m.cell_m = rng.uniform(0, 5, (60, 2)), 0.8
    bundle = {
        "format": "magfuse-model",
        "version": 1,
        "feature_set": "rssi+bxbybz",
        "anchor_ids": [1, 2, 3, 4, 5],
        "floor_dbm": -100.0,
        "scaler": MinMax.fit(rng.normal(size=(50, 8))).to_dict(),
        "method": "mlp-cells",
        "model": m.to_dict(),
        "report": {},
    }
    (tmp_path / "big.json").write_text(json.dumps(bundle))
    out = tmp_path / "big.mfq"
    assert main(["export", "--model", str(tmp_path / "big.json"), "--format", "int8", "--out", str(out)]) == 2
    assert f"a board accepts at most {mlpq.MAX_BYTES}" in capsys.readouterr().err
    assert not out.exists()
    assert main(["export", "--model", str(tmp_path / "big.json"), "--format", "onnx", "--out", str(out)]) == 0
