"""The heap a loaded model holds on a 32-bit board: mlpq.resident_bytes against the 32-bit unix port.

Artifacts of both heads and several sizes are loaded with mlpq.load (plain Model and FastModel) under the
32-bit port at the board profile's heap; gc.mem_alloc() after gc.collect() before and after the load is the
resident heap. Tolerance: the formula may over-predict by at most 96 bytes (its 32-byte margin, and on the
node the feature-set string can be an interned one) and never under-predict. Also held: loading holds no copy of the artifact
(what the load allocates beyond the model, collector off, stays under 4.25 KB for a 30 KB artifact: 4.1 KB
measured), and an
inference on the fast path allocates a constant few hundred bytes whatever the hidden and cell counts.
"""

from __future__ import annotations

import os
import subprocess

import numpy as np
import pytest
from conftest import ROOT, require_micropython32

from magfuse.export import FloatMLP, board_fit, int8_artifact
from magfuse.fw import boardprofile, mlpq, trackheap

TOLERANCE = 96  # bytes the formula may over-predict
# bytes a measurement may read above the formula: one GC block, which MicroPython's conservative collector
# can keep alive by chance (a stale word on the C stack that looks like a pointer into the heap): seen once
# in about a dozen runs (26384 measured against 26368), never twice in a run
STRAY = 16
SIZES = [  # d, h, cells (0: the position head), anchors, output planes (d: the feature set's width)
    (5, 8, 0, 5, 2),
    (8, 30, 0, 8, 2),
    (8, 100, 0, 8, 2),
    (3, 1, 0, 3, 2),
    (8, 20, 40, 5, 2),
    (8, 40, 150, 5, 2),
    (11, 100, 150, 8, 2),
    (6, 13, 7, 3, 2),
    (8, 20, 40, 5, 1),
    (8, 130, 110, 5, 1),
    (6, 13, 7, 3, 1),
    (5, 8, 0, 5, 1),
    # deeper networks: the widths of the hidden layers after the first, their activation
    (5, 8, 0, 5, 2, (6,), "tanh"),
    (8, 30, 0, 8, 2, (20, 20), "relu"),
    (8, 24, 0, 8, 2, (24, 24, 24, 24), "relu"),
    (8, 20, 40, 5, 1, (16, 16, 12), "tanh"),
    (8, 40, 110, 5, 1, (30,), "relu"),
    # the tracking section's compass part (version 9)
    (5, 8, 0, 5, 2, (), "tanh", True),
    (8, 20, 40, 5, 1, (), "tanh", True),
]


def _artifact(seed, d, h, cells, na, planes=2, deep=(), act="tanh", compass=False):
    rng = np.random.default_rng(seed)
    x = rng.normal(0, 10, (50, d))
    w1, b1 = rng.normal(0, 0.5, (h, d)), rng.normal(0, 0.3, h)
    layers = []
    for w in deep:
        layers.append((rng.normal(0, 0.5, (w, h)), rng.normal(0, 0.3, w)))
        h = w
    ids = list(range(1, na + 1))
    if cells:
        w2, b2, cent = (
            rng.normal(0, 1.5, (cells, h)),
            rng.normal(0, 0.5, cells),
            rng.uniform(0, 9, (cells, 2)),
        )
        fset, y_lo = "rssi+bxbybz", -np.ones(2)
    else:
        w2, b2 = rng.normal(0, 0.2, (2, h)), rng.normal(0, 0.1, 2)
        fset, y_lo, cent = "rssi", np.zeros(2), None
    m = FloatMLP(
        fset, ids, -100.0, x.min(0), x.max(0), w1, b1, w2, b2, y_lo, np.ones(2), np.zeros(3), cent, planes
    )
    m.deep, m.activation = layers, act
    if compass:
        m.track = {"compass": {"ref_rad": -1.2, "v_mps": 0.5, "still_ut": 0.25}}
    return int8_artifact(m)


@pytest.fixture(scope="module")
def artifacts(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("heap")
    paths = []
    for i, size in enumerate(SIZES):
        p = tmp / f"m{i}.mfq"
        p.write_bytes(_artifact(i, *size))
        paths.append(p)
    return paths


def test_the_formula_holds_to_the_32_bit_port(artifacts):
    from magfuse.sim.boardsim import compiled_firmware

    heap = boardprofile.get()["heap_bytes"]
    lib = compiled_firmware("x86") / "lib"  # the modules as the board gets them (mpy-cross)
    proc = subprocess.run(
        [require_micropython32(), "-X", f"heapsize={heap}", str(ROOT / "tests" / "mpy" / "model_heap.py")]
        + [str(p) for p in artifacts],
        env=dict(os.environ, MICROPYPATH=str(lib)),
        capture_output=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stdout.decode() + proc.stderr.decode()
    rows = [line.split() for line in proc.stdout.decode().splitlines()]
    assert len(rows) == 2 * len(artifacts)
    per_inference = {}
    for path, kind, resident, peak, per, check, *hd in rows:
        d, h, head, c, lut_n, na, name_len, planes = map(int, hd[:8])
        deep = [int(w) for w in hd[8].split("-") if w]
        fast = kind == "fast"
        compass = mlpq.Model(open(path, "rb").read()).track[10] is not None
        want = mlpq.resident_bytes(
            d, h, head, c, lut_n, na, name_len, fast=fast, out_planes=planes, deep=deep, compass=compass
        )
        assert -STRAY <= want - int(resident) <= TOLERANCE, (path, kind, resident, want)
        # no copy of the artifact: what a read leaves beside the model, its garbage included (the collector
        # is off): 2.6 KB, and some 50 bytes per array of the weights, biases, rescalings and tanh table
        # (the CRC's long int, each array of mlpq.CHUNK_BYTES at most)
        m = mlpq.Model(open(path, "rb").read())
        layers = [[m.w1, m.b1, m.m1, m.s1]] + m.deep
        arrays = sum(len(p) for layer in layers for p in layer[0]) + sum(
            len(a) for layer in layers for a in layer[1:]
        )
        arrays += len(m.w2) + (len(m.w2_lo) if m.w2_lo is not None else 0) + len(m.lut)
        assert int(peak) - int(resident) < 4096 + 64 * arrays, (path, kind, peak, resident, arrays)
        assert int(check) < 4608, (path, kind, check)  # the checks' module, let go after (4.3 KB measured)
        if fast:
            assert int(per) <= 32 * d + 256, (path, per)
            per_inference.setdefault((head, d), set()).add(int(per))
            data = open(path, "rb").read()
            assert board_fit(data)[0] == want + trackheap.of_model(mlpq.Model(data))  # its filter counts too
    # the same inputs, any hidden or cell count: the same allocation per inference
    assert len(per_inference[(0, 8)]) == len(per_inference[(1, 8)]) == 1, per_inference


def test_board_fit_gives_the_profile_budget():
    art = _artifact(0, 11, 100, 150, 8)
    resident, budget = board_fit(art, "esp32-generic")
    p = boardprofile.get("esp32-generic")
    assert budget == p["heap_bytes"] - p["firmware_heap_bytes"] - p["reserve_bytes"]
    assert resident == mlpq.resident_bytes(**mlpq.header(art))
    assert resident > budget  # 100 hidden x 150 cells (the old demo model's size) does not fit
