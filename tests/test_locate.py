"""The node's positioning estimate (firmware/lib/locate.py): one answer under CPython, both MicroPython
ports (plain and viper inference) and the host's numpy twin (magfuse.locate), on tests/vectors/locate.json."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest
from conftest import ROOT, VECTORS

from magfuse import locate as twin
from magfuse.fw import mlpq, wirepos

sys.path.insert(0, str(ROOT / "tools"))
import gen_locate_vectors  # noqa: E402

DATA = json.loads((VECTORS / "locate.json").read_text())
CHECK = ROOT / "tests" / "mpy" / "check_locate_vectors.py"


def test_the_vectors_are_current():
    assert gen_locate_vectors.build() == DATA, "run python tools/gen_locate_vectors.py"


def test_the_vectors_cover_the_wrap_missing_anchors_a_filling_window_the_heading_and_no_field():
    flags = [c["expected"][3] for c in DATA["cases"] if c["expected"]]
    assert any(f & wirepos.FLAG_ANCHOR_MISSING for f in flags)
    assert any(f & wirepos.FLAG_WINDOW_FILLING for f in flags)
    assert any(f & wirepos.FLAG_HEADING_STALE for f in flags)
    assert any(c["expected"] is None for c in DATA["cases"])
    spans_wrap = [c for c in DATA["cases"] if any(b[2] > c["now"] for b in c["beacons"])]
    assert spans_wrap, "no window spans the 2**30 ticks wrap"


@pytest.mark.parametrize("port", ["64", "32"])
def test_micropython_gives_the_same_fixes(port, run_micropython, request):
    if port == "32":
        run = request.getfixturevalue("run_micropython32")
        proc = run(CHECK, str(VECTORS / "locate.json"))
    else:
        proc = run_micropython(CHECK, str(VECTORS / "locate.json"))
    out = proc.stdout.decode()
    assert proc.returncode == 0, out + proc.stderr.decode()
    assert f"{2 * len(DATA['cases'])} passed, 0 failed" in out


def test_the_numpy_twin_gives_the_same_fixes():
    for c in DATA["cases"]:
        model = mlpq.Model(bytes.fromhex(DATA["models"][c["model"]]))
        rssi, times = [], []
        for a in DATA["anchors"]:
            mine = [b for b in c["beacons"] if b[0] == a][-DATA["n"] :]  # the window keeps the last n
            rssi.append([b[1] for b in mine])
            times.append([b[2] for b in mine])
        mag = np.array(c["mag"][-DATA["n"] :], dtype=float).reshape(-1, 3)
        cal = None if c["cal"] is None else (np.reshape(c["cal"][0], (3, 3)), c["cal"][1])
        heading = None if c["heading_cdeg"] is None else c["heading_cdeg"] / 100.0
        got = twin.estimate(
            rssi,
            times,
            mag,
            model,
            c["now"],
            c["horizon_ms"],
            c["gain"],
            DATA["n"],
            cal,
            heading,
            c["heading_stale"],
        )
        want = c["expected"]
        if want is None:
            assert got is None
            continue
        assert abs(got[0] - want[0]) < 1e-3 and abs(got[1] - want[1]) < 1e-3, (c["model"], got, want)
        assert list(got[2]) == pytest.approx(want[2]) and got[3:] == tuple(want[3:])
