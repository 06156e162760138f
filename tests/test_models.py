"""The reference models in models/ (tools/build_models.py, `make models`): each card matches its files, the
int8 artifact and the ONNX graph are what exporting the committed bundle gives, and the committed files
reproduce the card's accuracy on their scenario's test points; the slow tier rebuilds them all and compares
byte for byte."""

from __future__ import annotations

import hashlib
import json
import re
import sys

import pytest
from conftest import ROOT, require_micropython32

from magfuse.learn.bundle import load_bundle

sys.path.insert(0, str(ROOT / "tools"))
import build_models  # noqa: E402

MODELS = ROOT / "models"
REFS = {r.name: r for r in build_models.REFERENCES}


def card_files(text: str) -> dict[str, tuple[int, str]]:
    """file -> (bytes, sha256) from a card's Files table."""
    rows = re.findall(r"^\| (model\.\w+) \| .* \| (\d+) \| ([0-9a-f]{64}) \|$", text, re.M)
    return {name: (int(size), digest) for name, size, digest in rows}


@pytest.mark.parametrize("name", REFS)
def test_the_card_names_the_size_and_sha256_of_each_file(name):
    folder = MODELS / name
    text = (folder / "card.md").read_text()
    files = card_files(text)
    assert sorted(files) == ["model.json", "model.mfq", "model.onnx"]
    for f, (size, digest) in files.items():
        data = (folder / f).read_bytes()
        assert (len(data), hashlib.sha256(data).hexdigest()) == (size, digest), f"{name}/{f}: run make models"


@pytest.mark.parametrize("name", REFS)
def test_the_artifact_and_the_onnx_graph_are_the_committed_bundle_exported(name):
    folder = MODELS / name
    b, model, scaler = load_bundle(folder / "model.json")
    mfq, onnx = build_models.exports(b, model, scaler)
    assert mfq == (folder / "model.mfq").read_bytes()
    assert onnx == (folder / "model.onnx").read_bytes()


@pytest.mark.parametrize("name", REFS)
def test_the_committed_files_reproduce_the_cards_accuracy(name):
    ref = REFS[name]
    folder = MODELS / name
    text = (folder / "card.md").read_text()
    acc = build_models.accuracy(folder, ref)
    for row in build_models.accuracy_rows(acc):
        assert row in text, f"{name}: the card lacks {row!r}"
    # the float figures are the ones training reported on the same test points
    b, _model, _scaler = load_bundle(folder / "model.json")
    assert b["report"]["test"]["n"] == acc["float (model.json)"]["n"]
    assert b["report"]["test"]["mae"] == pytest.approx(acc["float (model.json)"]["mae"], abs=1e-9)
    assert b["report"]["protocol"] == ref.split and b["feature_set"] == ref.features


def test_the_index_lists_every_model_with_its_cards_figures():
    assert (MODELS / "README.md").read_text() == build_models.index(MODELS)


def test_the_bundle_holds_no_time():
    def times(obj):  # every value of a TIME_KEYS key, at any depth (a dict of times: each of them)
        if isinstance(obj, dict):
            for k, v in obj.items():
                if k in build_models.TIME_KEYS:
                    yield from v.values() if isinstance(v, dict) else [v]
                else:
                    yield from times(v)
        elif isinstance(obj, list):
            for v in obj:
                yield from times(v)

    for name in REFS:
        got = list(times(json.loads((MODELS / name / "model.json").read_text())))
        assert got and all(t == 0.0 for t in got), name


@pytest.mark.slow
def test_a_rebuild_gives_the_committed_files_byte_for_byte():
    require_micropython32()  # the cards' measured heap needs it (skips outside CI, fails in CI)
    assert build_models.main(["--check"]) == 0, "run make models"
