"""tools/infer_datasets.py, bench_infer's datasets section, on small random models (no training): its
--datasets list; its export refuses what `magfuse export` refuses, in one sentence; its port check loads a
model under both unix ports (the 32-bit one at the board's heap), the plain and viper paths agree and the
node's outputs are the host's int8 reference; a port that fails is a failed column, not an aborted table."""

from __future__ import annotations

import sys

import numpy as np
import pytest
from conftest import ROOT, micropython_binary, require_micropython32

from magfuse.errors import UserError
from magfuse.export import FloatMLP, board_artifact, int8_predict
from magfuse.fw import boardprofile, mlpq, mlpqsize

sys.path.insert(0, str(ROOT / "tools"))
import infer_datasets as ids  # noqa: E402


def _random_mlp(h: int, cells: int = 0, seed: int = 3) -> tuple[FloatMLP, np.ndarray]:
    """A random tanh model on 5 anchors' RSSI and Bx, By, Bz, and 40 inputs in its range: the position head,
    or a cells head of `cells` cells with one output plane (as mlp-cells exports)."""
    rng = np.random.default_rng(seed)
    x = np.column_stack([rng.integers(-95, -40, (40, 5)), rng.normal([20, -5, -40], 8, (40, 3))])
    c = cells or 2
    lo, hi = (-np.ones(2), np.ones(2)) if cells else (np.zeros(2), np.array([12.0, 8.0]))
    fm = FloatMLP(
        "rssi+bxbybz", [1, 2, 3, 4, 5], -100.0, x.min(0), x.max(0), rng.normal(0, 0.6, (h, 8)),
        rng.normal(0, 0.3, h), rng.normal(0, 0.4, (c, h)), rng.normal(0, 0.1, c), lo, hi, np.zeros(3),
        rng.uniform([0, 0], [12, 8], (cells, 2)) if cells else None, 1 if cells else 2,
    )  # fmt: skip
    return fm, x


def test_the_datasets_list():
    assert ids.dataset_names("all") is None
    names = ids.dataset_names("room, rtt6/Library")
    assert names == ["room", "rtt6/Library"]
    assert ids.wanted("rtt6/Library", names) and not ids.wanted("rtt6/Canteen", names)
    assert not ids.wanted("lab", names) and ids.wanted("rtt6/Canteen", ["rtt6"])
    with pytest.raises(ValueError, match="not 'lab,kitchen'"):
        ids.dataset_names("lab,kitchen")


def test_export_refuses_a_model_beyond_the_boards_budget():
    fm, _ = _random_mlp(100, cells=150)  # one plane of 150 x 100 weights: beyond the 20 kB budget
    budget = boardprofile.get()["model_budget_bytes"]
    with pytest.raises(UserError, match=f"would hold [0-9]+ bytes .* model budget is {budget} bytes"):
        board_artifact(fm)


@pytest.mark.parametrize("cells", [0, 30])
def test_a_model_runs_alike_on_both_ports_and_the_host(cells):
    fm, x = _random_mlp(20, cells)
    art, resident, budget = board_artifact(fm)
    assert resident <= budget
    heap = str(boardprofile.get()["heap_bytes"])
    ports = {"64-bit": (micropython_binary(), None), "32-bit": (require_micropython32(), heap)}
    runs = {n: ids.port_check(b, h, ids.ARCH[n], art, x) for n, (b, h) in ports.items()}
    q = int8_predict(art, x)
    heaps, same, node = ids.port_columns(runs, q)
    assert same and node
    assert runs["32-bit"]["viper"].shape == (len(x), 2)
    # the resident heap measured on the board's word size is what the host counts (mlpq.resident_bytes,
    # held to the port by test_model_heap): never more, at most its 32-byte margin less (a process's first
    # FastModel load, as here, holds up to 16 bytes of it)
    want = mlpq.resident_bytes(**mlpq.header(art), fast=True)
    assert 0 <= want - int(heaps["32-bit"]) <= mlpqsize._MARGIN, (heaps, want)
    wrong = q.copy()
    wrong[7, 1] += 1e-6  # a micrometre off: not the host's
    assert not ids.port_columns(runs, wrong)[2]


def test_a_port_that_fails_is_a_failed_column():
    fm, x = _random_mlp(20)
    art = board_artifact(fm)[0]
    runs = {"64-bit": ids.port_check(micropython_binary(), "4K", "x64", art, x)}  # no room for the model
    assert "MemoryError" in runs["64-bit"]["error"]
    heaps, same, node = ids.port_columns(runs, int8_predict(art, x))
    assert heaps == {"64-bit": "failed", "32-bit": "absent"} and not same and not node
