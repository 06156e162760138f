"""The node's grid filter allocates nothing per step (firmware/lib/trackgrid.py, GridFilter.run): measured
with gc.mem_alloc() across 200 steps with the collector off (tests/mpy/track_alloc.py), with and without
odometry, under both MicroPython unix ports (the 32-bit one's small integers are 31-bit, as the ESP32's)."""

from __future__ import annotations

import pytest
from conftest import ROOT, VECTORS

SCRIPT = ROOT / "tests" / "mpy" / "track_alloc.py"


def _figures(proc) -> dict:
    out = proc.stdout.decode()
    assert proc.returncode == 0, out + proc.stderr.decode()
    got = {}
    for line in out.splitlines():
        if "bytes/step" in line:
            name, value = line.split(" bytes/step ")
            got[name] = float(value)
        elif line.startswith("flags seen"):
            got["flags"] = int(line.split()[-1])
    return got


@pytest.mark.parametrize("port", ["64", "32"])
def test_the_grid_filter_allocates_nothing_per_step(port, run_micropython, request):
    if port == "32":
        proc = request.getfixturevalue("run_micropython32")(SCRIPT, str(VECTORS / "track.json"))
    else:
        proc = run_micropython(SCRIPT, str(VECTORS / "track.json"))
    got = _figures(proc)
    assert got["grid run"] == 0.0, got
    # the measurement sees allocation where there is some: the float interface and the Kalman filter box
    # their floats
    assert got["grid step"] > 0 and got["kalman step"] > 0, got
    from magfuse.fw import wirepos

    # gated and restarted steps among those counted
    every = wirepos.FLAG_FILTERED | wirepos.FLAG_OUTLIER | wirepos.FLAG_REINIT
    assert got["flags"] & every == every, got
