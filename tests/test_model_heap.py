"""The heap a loaded model holds on a 32-bit board: mlpq.resident_bytes against the 32-bit unix port.

Artifacts of both heads, several sizes and depths and every feature set are loaded with mlpq.load's steps
(plain Model and FastModel) under the 32-bit port at the board profile's heap; gc.mem_alloc() after
gc.collect() before and after the load is the resident heap (each class loaded and run once before: what a
process's first load interns once is not the model's). The formula is exact to the block: it is
mlpqsize._MARGIN (32 bytes, room for that once and a stray block) above what each load holds (a stray
block of the measurement aside, STRAY). The feature-set name costs nothing where the
node holds it interned (mlpqsize.INTERNED) and a str and its data where not: on the 64-bit port too, where
every object is twice the size. Also held: loading holds no copy of the artifact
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
from magfuse.fw import boardprofile, features, mlpq, mlpqsize, trackheap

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
# every feature set on 5 anchors (d: its width), the position head, a deeper one and the cells head
SIZES += [
    (features.width(fs, 5), h, cells, 5, planes, deep, act, False, fs)
    for fs in features.SETS
    for h, cells, planes, deep, act in (
        (20, 0, 2, (), "tanh"),
        (12, 0, 2, (10,), "relu"),
        (20, 30, 1, (), "tanh"),
    )
]


def _artifact(seed, d, h, cells, na, planes=2, deep=(), act="tanh", compass=False, fset=None):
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
        fset, y_lo = fset or "rssi+bxbybz", -np.ones(2)
    else:
        w2, b2 = rng.normal(0, 0.2, (2, h)), rng.normal(0, 0.1, 2)
        fset, y_lo, cent = fset or "rssi", np.zeros(2), None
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


def _measured(binary, arch, paths, heap=None):
    """tests/mpy/model_heap.py's rows for the artifacts at paths under a unix port (the firmware compiled
    for its arch, as the board gets it: mpy-cross): path, class, what it held, ... (its header fields)."""
    from magfuse.sim.boardsim import compiled_firmware

    lib = compiled_firmware(arch) / "lib"
    proc = subprocess.run(
        [binary, *(["-X", f"heapsize={heap}"] if heap else []), str(ROOT / "tests" / "mpy" / "model_heap.py")]
        + [str(p) for p in paths],
        env=dict(os.environ, MICROPYPATH=str(lib)),
        capture_output=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stdout.decode() + proc.stderr.decode()
    rows = [line.split() for line in proc.stdout.decode().splitlines()]
    assert [r[1] for r in rows] == ["plain", "fast"] * len(paths), rows
    return rows


def _formula(path, fast=True, exact=True):
    """resident_bytes of the artifact at path: with its feature set's name (exact), or from header() alone."""
    data = open(path, "rb").read()
    name = {"feature_set": mlpq.Model(data).feature_set} if exact else {}
    return mlpq.resident_bytes(**mlpq.header(data), fast=fast, **name)


def test_the_formula_holds_to_the_32_bit_port(artifacts):
    rows = _measured(require_micropython32(), "x86", artifacts, boardprofile.get()["heap_bytes"])
    margin = mlpqsize._MARGIN
    per_inference = {}
    for path, kind, resident, peak, per, check, *hd in rows:
        d, head = int(hd[0]), int(hd[2])
        fast = kind == "fast"
        want = _formula(path, fast)
        # exact to the block: every feature set, head, depth and output plane count alike
        assert margin - STRAY <= want - int(resident) <= margin, (path, kind, resident, want)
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
            # export's count: the model by its header (the name by its length) and its filter
            upper = _formula(path, exact=False)
            assert upper - want == (32 if mlpq.Model(data).feature_set in mlpqsize.INTERNED else 0)
            assert board_fit(data)[0] == upper + trackheap.of_model(mlpq.Model(data))
    # the same inputs, any hidden or cell count: the same allocation per inference
    assert len(per_inference[(0, 8)]) == len(per_inference[(1, 8)]) == 1, per_inference


# Feature sets of one input width d, each on as many anchors as gives it (anchor lists of the same blocks
# on both word sizes): models of one shape whose heaps differ by their names alone.
NAME_GROUPS = [
    [("rssi", 8), ("rssi+bxbybz", 5), ("rssi+bxy_bz", 6), ("rssi+bxyz", 7)],
    [("rssi", 3), ("bxbybz", 3), ("rssi+bxyz", 2)],
    [("rssi", 2), ("bxy_bz", 2), ("rssi+bxyz", 1)],
    [("rssi", 1), ("bxyz", 1)],
]


def test_the_feature_set_names_cost_the_same_on_the_64_bit_port(tmp_path):
    """The name term (none for an interned name, a str and its data else) holds on the 64-bit unix port
    too, where each object and GC block is twice its 32-bit size: within a group of one shape, the heaps
    differ by twice what the formula's do."""
    from conftest import micropython_binary

    paths, groups = [], []
    for g in NAME_GROUPS:
        for cells, planes in ((0, 2), (30, 1)):
            group = []
            for fs, na in g:
                p = tmp_path / f"{fs}-{na}-{cells}.mfq"
                p.write_bytes(_artifact(7, features.width(fs, na), 20, cells, na, planes, fset=fs))
                group.append(p)
            paths += group
            groups.append(group)
    rows = _measured(micropython_binary(), "x64", paths)
    held = {(r[0], r[1]): int(r[2]) for r in rows}
    for group in groups:
        base = group[0]
        for p in group[1:]:
            for kind in ("plain", "fast"):
                want = _formula(p, kind == "fast") - _formula(base, kind == "fast")
                assert held[(str(p), kind)] - held[(str(base), kind)] == 2 * want, (p, kind, held)
    # a name the node does not hold interned costs its str and data: 32 bytes more on the 32-bit board
    rssi, fused = groups[0][0], groups[0][1]
    assert _formula(fused) - _formula(rssi) == 32, (rssi, fused)


def test_a_name_given_only_by_its_length_counts_as_not_interned():
    """Callers that know only the name's length (header(), export's board_fit, training's sizing) get an
    upper bound: one str more for an interned name, the exact count for any other."""
    for fset, want in (("rssi", 32), ("bxyz", 32), ("rssi+bxyz", 0), ("rssi+bxbybz", 0)):
        hd = mlpq.header(_artifact(0, features.width(fset, 5), 20, 0, 5, fset=fset))
        assert mlpq.resident_bytes(**hd) - mlpq.resident_bytes(**hd, feature_set=fset) == want, fset


def test_board_fit_gives_the_profile_budget():
    art = _artifact(0, 11, 100, 150, 8)
    resident, budget = board_fit(art, "esp32-generic")
    p = boardprofile.get("esp32-generic")
    assert budget == p["heap_bytes"] - p["firmware_heap_bytes"] - p["reserve_bytes"]
    assert resident == mlpq.resident_bytes(**mlpq.header(art))
    assert resident > budget  # 100 hidden x 150 cells (the old demo model's size) does not fit
