#!/usr/bin/env python3
"""On-device inference: int8 against float, artifact size, speed and heap under the unix port.

Models, each exported to the int8 artifact: on the simulated lab (world seed 0), RSSI + Bx, By, Bz
(calibrated), trained on the grid (seed 0): the LM-trained MLP (the position head, chosen from a sweep of
hidden sizes --hidden x --restarts) and magfuse's mlp-cells (the cells head, its defaults).
Rows, per model:
  int8 vs float  position difference on the 20 lab test points and on all 1408 grid points
  artifact       bytes of the .mfq file, and of the float bundle's weights for comparison
  speed          microseconds per inference under each unix port: plain Python and the viper path; and the
                 host's numpy float model per row (each the fastest of 7 rounds over the 20 test rows)
  heap           under the 64-bit unix port and the 32-bit one (the ESP32's word size, at the board profile's
                 heap; ../shared/tools/micropython32 or $MAGFUSE_MICROPYTHON32): resident heap of the model
                 loaded with mlpq.load (plain and FastModel), peak heap during the load (all it allocated, the
                 collector off), bytes allocated per inference (gc.mem_alloc deltas, collector off), and
                 mlpq.resident_bytes against the esp32-generic model budget
  tracking       the filter of the model's head (firmware/lib/track.py: the grid filter of the cells head,
                 the Kalman filter of the position head) under each port: the heap its modules' code takes
                 (compiled by mpy-cross, as the board holds it) and its state, bytes allocated
                 per step (step(): floats in and out, as the POSITION frame takes them; run(): the
                 integer step the node's Tracker makes), microseconds per step without and with odometry (the fastest of 7 rounds over the
                 test rows taken as one track at 2 Hz), and whether its outputs equal the host twin's
                 (magfuse.track) on the same fixes
  ESP32 estimate unix-port time x (host clock / 240 MHz) x 2 (an in-order LX6 against an out-of-order x86
                 core): an estimate from the clock ratio, not a measurement; time it on a board with ticks_us
  field map      the position head's field-map filter (firmware/lib/trackfield.py) on the room's and the
                 lab's 0.2 m lattice with its survey's map: code, state, bytes per run(), us per step, node =
                 host twin (--field-only: this section alone)
  depth          position MLPs of 1, 2 and 3 hidden layers of --depth-width neurons, tanh and ReLU (trained
                 by scikit-learn's MLPRegressor, adam, seed 0, on the same grid): int8 against float p95 on
                 the test and grid points, test MAE, artifact and resident bytes, us per inference (viper)
                 under each port, and each beside its activation's one-layer row as a ratio
  datasets       the model mlp-auto (the default method) chooses on each dataset of tools/bench_accuracy.py
                 (room, lab, lab-day, lab-200, ipin2016 and the six rtt6 scenarios, the real ones read in place
                 from --datasets-root and skipped, in one line, where absent), on RSSI + Bx, By, Bz and its
                 split's first fold, exported as `magfuse export --format int8` exports it: a row per dataset
                 of int8 against float on the fold's test rows (mean, p95, max) against the 2 cm target, test
                 MAE, artifact bytes, board_fit against the budget, the FastModel's resident heap measured
                 under each port (the 32-bit one at the board's heap), plain == viper and node == host
                 outputs, then for how many every condition held (tools/infer_datasets.py; --datasets LIST:
                 this section alone on the comma list LIST; all of them took 9 minutes on 2 cores)
Usage: python tools/bench_infer.py [--hidden 10,20,30] [--restarts 3] [--depth-width 24] [--depth-only | --no-depth]
                                  [--field-only] [--datasets [room,lab,...,ipin2016,rtt6,rtt6/S] | --no-datasets]
                                  [--datasets-root PATH]
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
import time
from array import array
from pathlib import Path

import infer_datasets
import numpy as np

ROOT = Path(__file__).resolve().parents[1]

MPY_SCRIPT = r"""
import gc, json, sys, time
import mlpq, mlpq_fast
rows = json.load(open(sys.argv[1]))["x"]
path = sys.argv[2]
outs = {}
for name, cls in (("viper", mlpq_fast.FastModel), ("plain", mlpq.Model)):  # the board's first
    gc.collect(); a0 = gc.mem_alloc()
    gc.disable()
    m = mlpq.load(path, cls)
    peak = gc.mem_alloc() - a0  # everything the load allocated, the collector off: its peak
    gc.enable(); gc.collect()
    print(name + "_resident", gc.mem_alloc() - a0)
    print(name + "_peak", peak)
    m.predict(rows[0])
    n = 10 if name == "viper" else 1  # the plain path's big ints on a 32-bit port: one at a time
    gc.collect(); gc.disable(); b0 = gc.mem_alloc()
    for _ in range(n):
        m.predict(rows[0])
    print(name + "_alloc", (gc.mem_alloc() - b0) // n)
    gc.enable()
    best = None
    for _ in range(7):  # the fastest of 7 rounds: the least disturbed by the rest of the machine
        t = time.ticks_us()
        for _ in range(5):
            for r in rows:
                m.predict(r)
        us = time.ticks_diff(time.ticks_us(), t) / (5 * len(rows))
        best = us if best is None or us < best else best
    print(name + "_us", best)
    outs[name] = [m.predict(r) for r in rows]
    if name == "viper":
        track_bench(m)
    del m
    gc.collect()
print("same", outs["plain"] == outs["viper"])
"""

TRACK_SCRIPT = r"""
def track_bench(m):
    # The tracking filter of the model's head (track.py) on the node: its heap, per-step allocation and
    # time, and its outputs on the test rows taken as one track at 2 Hz, odometry every other fix.
    cells = m.head == mlpq.HEAD_CELLS
    import wirepos  # the node has it loaded already (positioning): not the filter's cost
    gc.collect(); a0 = gc.mem_alloc()
    import track
    if cells:
        import trackgrid
    else:
        import trackkf
    gc.collect(); a1 = gc.mem_alloc()
    print("track_code", a1 - a0)  # the modules' code, as the board loads them (.mpy)
    f = track.for_model(m)
    gc.collect(); a2 = gc.mem_alloc()
    print("track_held", a2 - a1)
    # trackcompass.py's code and its Compass's state, beside the filter (sampling, which it imports, the
    # node has loaded already: locate's)
    import sampling
    gc.collect(); c0 = gc.mem_alloc()
    import trackcompass
    gc.collect(); c1 = gc.mem_alloc()
    print("compass_code", c1 - c0)
    cp = trackcompass.Compass(-14750, 7130, 486, 251)
    gc.collect(); print("compass_held", gc.mem_alloc() - c1)
    fixes = []
    for r in rows:
        x, y = m.predict(r)
        fixes.append((x, y, list(m.cell_logits()) if cells else None))
    def run(odo_every):
        f.reset()
        out = []
        for i in range(len(fixes)):
            fx = fixes[i]
            odo = (0.1, -0.05) if odo_every and i % odo_every == 0 else None
            if cells:
                out.append(f.step(fx[2], 0.5, odo))
            else:
                out.append(f.step((fx[0], fx[1]), m.cov, 0.5, odo))
        return out
    run(0)
    gc.collect(); gc.disable(); b0 = gc.mem_alloc()
    run(2)
    print("track_alloc", (gc.mem_alloc() - b0) // len(fixes))
    gc.enable()
    # run(): the same steps in integers (mm, mm^2, ms), their arguments made before the count
    c = m.cov
    args = [(fx[2],) if cells else (round(fx[0] * 1000), round(fx[1] * 1000), round(c[0] * 1000000),
             round(c[1] * 1000000), round(c[2] * 1000000)) for fx in fixes]
    if hasattr(f, "run"):
        f.reset()
        gc.collect(); gc.disable(); b0 = gc.mem_alloc()
        for i in range(len(args)):
            a = args[i]
            o = i % 2 == 0
            if cells:
                f.run(a[0], 500, 100 if o else 0, -50 if o else 0, o)
            else:
                f.run(a[0], a[1], a[2], a[3], a[4], 500, 100 if o else 0, -50 if o else 0, o)
        print("track_run_alloc", (gc.mem_alloc() - b0) / len(args))
        gc.enable()
    else:
        print("track_run_alloc nan")  # a filter without an integer step
    for odo_every, key in ((0, "track_us"), (1, "track_odo_us")):
        best = None
        for _ in range(7):
            t = time.ticks_us()
            run(odo_every)
            us = time.ticks_diff(time.ticks_us(), t) / len(fixes)
            best = us if best is None or us < best else best
        print(key, best)
    print("track_out", json.dumps([[o[0], o[1], list(o[2]), o[3]] for o in run(2)]))
    # The compass (an artifact's version-9 part): one run() per fix on a field turning 7 degrees a fix
    # (the lab's field, nT), the time and what it allocates
    import math
    fields = [(round(22000 * math.cos(0.122 * i)), round(22000 * math.sin(0.122 * i)), -38000) for i in range(40)]
    cp.run(fields[0][0], fields[0][1], fields[0][2], 0)
    gc.collect(); gc.disable(); b0 = gc.mem_alloc()
    for b in fields:
        cp.run(b[0], b[1], b[2], 500)
    print("compass_alloc", (gc.mem_alloc() - b0) / len(fields))
    gc.enable()
    best = None
    for _ in range(7):
        t = time.ticks_us()
        for b in fields:
            cp.run(b[0], b[1], b[2], 500)
        us = time.ticks_diff(time.ticks_us(), t) / len(fields)
        best = us if best is None or us < best else best
    print("compass_us", best)
"""


def _compiled(tmp: Path, names) -> Path:
    """firmware/lib's modules names compiled by mpy-cross into tmp/mpy, as a board holds them."""
    mpy = tmp / "mpy"
    mpy.mkdir()
    for name in names:
        subprocess.run(
            [str(Path(sys.executable).with_name("mpy-cross")), "-o", str(mpy / f"{name}.mpy"),
             str(ROOT / "firmware" / "lib" / f"{name}.py")],
            check=True,
        )  # fmt: skip
    return mpy


def run_port(binary: str, heap: str | None, rows, art: bytes) -> dict:
    """The MPY_SCRIPT figures of one unix port for one artifact."""
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (tmp / "x.json").write_text(json.dumps({"x": rows}))
        (tmp / "m.mfq").write_bytes(art)
        (tmp / "bench.py").write_text(MPY_SCRIPT.replace("outs = {}", TRACK_SCRIPT + "\nouts = {}"))
        mpy = _compiled(tmp, ("track", "trackgrid", "trackkf", "trackcompass"))
        return _figures(binary, heap, mpy, tmp / "bench.py", tmp / "x.json", tmp / "m.mfq")


def _figures(binary: str, heap: str | None, mpy: Path, *script: Path) -> dict:
    """A bench script's `key value` lines under a unix port (heap size heap), mpy's modules first."""
    out = infer_datasets.port_run(binary, heap, f"{mpy}:{ROOT / 'firmware' / 'lib'}", *script)
    if out.returncode:
        raise SystemExit(out.stdout + out.stderr)
    return dict(line.split(" ", 1) for line in out.stdout.strip().splitlines())


def _twin_outputs(art: bytes, rows) -> list:
    """The host twin's filter (magfuse.track) on the rows as the node's bench runs them: one track at 2 Hz,
    odometry (0.1, -0.05) m every other fix, the int8 reference's fixes and logits."""
    from magfuse.fw import mlpq
    from magfuse.track import filter_for

    model = mlpq.Model(art)
    f = filter_for(model)
    assert f is not None
    out = []
    for i, r in enumerate(rows):
        x, y = model.predict(r)
        odo = (0.1, -0.05) if i % 2 == 0 else None
        if model.head == mlpq.HEAD_CELLS:
            out.append(f.step(np.asarray(model.cell_logits()), 0.5, odo))
        else:
            out.append(f.step((x, y), tuple(model.cov), 0.5, odo))
    return out


def _same(node: list, twin: list) -> bool:
    """The node's outputs equal the twin's: flags exactly, the numbers within 1e-9 (both filters compute the same
    integers; MicroPython prints their floats to fewer digits)."""
    for a, b in zip(node, twin, strict=True):
        va, vb = [a[0], a[1], *a[2]], [b[0], b[1], *b[2]]
        if a[3] != b[3] or any(abs(u - v) > 1e-9 * (1 + abs(v)) for u, v in zip(va, vb, strict=True)):
            return False
    return True


FIELD_SCRIPT = r"""
import gc, json, sys, time
from binascii import unhexlify
import mlpq
d = json.load(open(sys.argv[1]))
import wirepos, tracklattice  # the node holds wirepos; tracklattice (with track.py) is counted apart: trackfield's own cost
gc.collect(); a0 = gc.mem_alloc()
import trackfield
gc.collect(); a1 = gc.mem_alloc()
print("field_code", a1 - a0)
s = d["spec"]
fmap = mlpq.new_array("b", len(s[6]))
for i in range(len(s[6])):
    fmap[i] = s[6][i]
spec = (s[0], s[1], s[2], s[3], s[4], unhexlify(s[5]), fmap, s[7], s[8], s[9], s[10])
gc.collect(); a1 = gc.mem_alloc()
f = trackfield.FieldFilter(spec, tuple(d["params"]), tuple(d["cov"]))
gc.collect(); print("field_held", gc.mem_alloc() - a1)  # its state (the map itself: the artifact's)
ms = []
for st in d["steps"]:
    a = mlpq.new_array("i", 6)
    for j in range(6):
        a[j] = st[j]
    ms.append(a)
def run(odo):
    f.reset()
    out = []
    for i in range(len(ms)):
        o = odo and i % 2 == 0
        f.run(ms[i], 500, 100 if o else 0, -50 if o else 0, o)
        out.append(list(f.out))
    return out
run(True)
gc.collect(); gc.disable(); b0 = gc.mem_alloc()
f.reset()
for i in range(len(ms)):
    f.run(ms[i], 500, 100, -50, i % 2 == 0)
print("field_run_alloc", (gc.mem_alloc() - b0) / len(ms))
gc.enable()
for odo, key in ((False, "field_us"), (True, "field_odo_us")):
    rounds = []
    for _ in range(3):
        t = time.ticks_us()
        run(odo)
        rounds.append(time.ticks_diff(time.ticks_us(), t))
    print(key, min(rounds) / len(ms))
print("field_out", json.dumps(run(True)))
"""


def field_bench(ports: dict[str, tuple[str, str | None]]) -> None:
    """The position head's field-map filter (firmware/lib/trackfield.py) on the lattice `train --field-map`
    takes for each scenario's reachable floor (magfuse.fieldtrain.lattice on esp32-generic's budget: the
    room 0.2 m, the lab 0.4 m) and the map of its survey grid's field (world seed 0): its code and state on each
    port, bytes allocated per run(), us per step without and with odometry (every other fix), the fastest of
    3 rounds over the survey's first 60 grid rows taken as one track at 2 Hz (each fix the truth plus 0.5 m
    of seeded noise, each field the row's own), and whether its outputs equal the host twin's (magfuse.fieldmatch.NodeFilter)."""
    from magfuse import fieldmatch as fmatch
    from magfuse import fieldtrain
    from magfuse.fw import boardprofile, trackfield, trackheap
    from magfuse.learn.dataset import Dataset
    from magfuse.sim import World, load_scenario
    from magfuse.sim import magnetic as mag

    print(
        "\n### field-map filter (trackfield.py, the position head), train --field-map's lattice, world seed 0\n"
    )
    names = list(ports)
    print(f"{'':52}" + "".join(f"{n:>12}" for n in names))
    factor = host_mhz() / 1000 / 0.24 * 2
    for scenario in ("room", "lab"):
        scn = load_scenario(scenario)
        d = Dataset.from_sim(World(scn, seed=0).paper_survey())
        grid = d.kind == "grid"
        n = len(scn.anchor_ids)
        budget = boardprofile.get()["model_budget_bytes"]
        lat = fieldtrain.lattice(scn.grid_points(), budget, n + 3, n, "rssi+bxbybz")
        rot = np.radians(scn.robot.heading_deg)
        fmap = fmatch.FieldMap.from_survey(lat, d.xy[grid], mag.to_world(d.mag[grid], rot))
        p = fmatch.MatchParams(
            temperature=0.25, field_temperature=0.5, field_sigma_ut=(0.4, 0.4, 0.4), q=0.0125
        )
        spec = fmatch.node_spec(fmap, p)
        cov = (0.25, 0.0, 0.25)
        track = np.flatnonzero(grid)[:60]  # the survey's first 60 grid rows, in the order it drove them
        truth = d.xy[track]
        fix = truth + np.random.default_rng(0).normal(0, 0.5, truth.shape)
        field = mag.to_world(d.mag[track], rot)
        twin = trackfield.FieldFilter(spec, fmatch.node_params(p), cov)
        steps = [
            twin.measure(float(a[0]), float(a[1]), [float(v) for v in b], True)
            for a, b in zip(fix, field, strict=True)
        ]
        steps = [list(m) for m in steps]
        want = []
        for i, m in enumerate(steps):
            o = i % 2 == 0
            twin.run(array("i", m), 500, 100 if o else 0, -50 if o else 0, o)
            want.append(list(twin.out))
        doc = {
            "spec": [*spec[:5], bytes(spec[5]).hex(), list(spec[6]), *spec[7:]],
            "params": list(fmatch.node_params(p)),
            "cov": list(cov),
            "steps": steps,
        }
        got = {}
        with tempfile.TemporaryDirectory() as tmp:
            tmp = Path(tmp)
            (tmp / "f.json").write_text(json.dumps(doc))
            (tmp / "bench.py").write_text(FIELD_SCRIPT)
            mpy = _compiled(tmp, ("trackfield", "tracklattice", "track"))
            for n, (binary, heap) in ports.items():
                got[n] = _figures(binary, heap, mpy, tmp / "bench.py", tmp / "f.json")
        title = f"{scenario} {lat.nx} x {lat.ny} of {lat.h:g} m, {lat.size} free"
        for key, label in (
            ("field_code", "its code, .mpy (bytes)"),
            ("field_held", "its state (bytes)"),
            ("field_run_alloc", "allocated per run() (bytes)"),
            ("field_us", "us per step, no odometry"),
            ("field_odo_us", "us per step, odometry"),
        ):
            print(f"{title + ': ' + label:52}" + "".join(f"{float(got[n][key]):12.0f}" for n in names))
        same = [json.loads(got[n]["field_out"]) == want for n in names]
        print(f"{title + ': node = host twin':52}" + "".join(f"{str(v):>12}" for v in same))
        us = float(got["64-bit"]["field_us"]), float(got["64-bit"]["field_odo_us"])
        print(
            f"  ESP32 estimate at 240 MHz: {us[0] * factor / 1000:.0f} ms per step without odometry, "
            f"{us[1] * factor / 1000:.0f} ms with (64-bit unix-port time x the clock ratio x 2, as above; an "
            f"estimate, not a measurement)"
        )
        print(
            f"  {scenario}: the map {3 * lat.size} bytes int8 (+ {(lat.nx * lat.ny + 7) // 8} of free-square mask), "
            f"the filter with its map {trackheap.field_bytes(lat.nx, lat.ny, lat.size)} bytes on a 32-bit board "
            f"(trackheap.field_bytes: its code with track.py's and tracklattice.py's, state, map)"
        )


def host_mhz() -> float:
    try:
        text = Path("/proc/cpuinfo").read_text()
        return float(re.search(r"cpu MHz\s*:\s*([\d.]+)", text).group(1))
    except (OSError, AttributeError):
        return float("nan")


def bench(title: str, fm, art: bytes, float_bytes: int, x: np.ndarray, truth: np.ndarray, grid, test) -> None:
    """One model's table: int8 against float, size, speed and heap."""
    from magfuse.export import int8_predict

    print(f"\n### {title}\n")
    print(f"{'rows':12} {'mean cm':>8} {'p95 cm':>8} {'max cm':>8}   int8 against float, same inputs")
    for name, rows in ((f"test ({test.sum()})", test), (f"grid ({grid.sum()})", grid)):
        diff = np.hypot(*(int8_predict(art, x[rows]) - fm.predict(x[rows])).T) * 100
        print(f"{name:12} {diff.mean():8.3f} {np.percentile(diff, 95):8.3f} {diff.max():8.3f}")
    err_f = np.hypot(*(fm.predict(x[test]) - truth[test]).T) * 100
    err_q = np.hypot(*(int8_predict(art, x[test]) - truth[test]).T) * 100
    print(
        f"test MAE: float {err_f.mean():.2f} cm, int8 {err_q.mean():.2f} cm (ratio {err_q.mean() / err_f.mean():.4f})"
    )
    print(f"artifact: {len(art)} bytes (float32 weights alone would be {float_bytes} bytes)")

    from magfuse.export import board_fit
    from magfuse.fw import boardprofile, mlpq

    rows = x[test].tolist()
    ports = {n: run_port(binary, heap, rows, art) for n, (binary, heap) in unix_ports().items()}
    prof = boardprofile.get()
    if "32-bit" not in ports:
        print("(the 32-bit port is absent: its column is left out)")
    rounds = []
    for _ in range(7):
        t0 = time.perf_counter()
        for r in x[test]:
            fm.predict(r[None, :])
        rounds.append((time.perf_counter() - t0) / test.sum() * 1e6)
    numpy_us = min(rounds)
    resident, budget = board_fit(art)
    names = list(ports)
    heap_note = f"32-bit at {prof['heap_bytes']} bytes of heap" if "32-bit" in ports else ""
    print(
        f"\n{'unix port (' + ', '.join(names) + ')':46}"
        + "".join(f"{n:>12}" for n in names)
        + f"   {heap_note}"
    )
    for key, label in (
        ("plain_resident", "resident heap, plain Model (bytes)"),
        ("viper_resident", "resident heap, FastModel (bytes)"),
        ("viper_peak", "peak heap during a load, FastModel (bytes)"),
        ("plain_alloc", "allocated per inference, plain (bytes)"),
        ("viper_alloc", "allocated per inference, viper (bytes)"),
        ("plain_us", "us per inference, plain"),
        ("viper_us", "us per inference, viper"),
    ):
        print(f"{label:46}" + "".join(f"{float(ports[n][key]):12.0f}" for n in names))
    print(f"{'same outputs plain and viper':46}" + "".join(f"{ports[n]['same']:>12}" for n in names))
    kind = "grid filter" if mlpq.Model(art).head == mlpq.HEAD_CELLS else "Kalman filter"
    for key, label in (
        ("track_code", f"{kind}: its code, .mpy (bytes)"),
        ("track_held", f"{kind}: its state (bytes)"),
        ("track_alloc", f"{kind}: allocated per step() (bytes)"),
        ("track_run_alloc", f"{kind}: allocated per run() (bytes)"),
        ("track_us", f"{kind}: us per step, no odometry"),
        ("track_odo_us", f"{kind}: us per step, odometry"),
        ("compass_code", "compass: its code, .mpy (bytes)"),
        ("compass_held", "compass: its state (bytes)"),
        ("compass_alloc", "compass: allocated per run() (bytes)"),
        ("compass_us", "compass: us per run()"),
    ):
        print(f"{label:46}" + "".join(f"{float(ports[n][key]):12.0f}" for n in names))
    twin = _twin_outputs(art, rows)
    print(
        f"{kind + ': node = host twin (magfuse.track)':46}"
        + "".join(f"{str(_same(json.loads(ports[n]['track_out']), twin)):>12}" for n in names)
    )
    print(f"host numpy float: {numpy_us:.1f} us per inference")
    print(
        f"board_fit: {resident} bytes (mlpq.resident_bytes, FastModel, 32-bit, and the tracking filter's "
        f"trackheap.of_model); esp32-generic model budget {budget} bytes: "
        + ("fits" if resident <= budget else "DOES NOT FIT")
    )
    ghz = host_mhz() / 1000
    factor = ghz / 0.24 * 2
    viper = float(ports["64-bit"]["viper_us"])
    plain = float(ports["64-bit"]["plain_us"])
    print(
        f"ESP32 estimate at 240 MHz: plain {plain * factor / 1000:.1f} ms, viper {viper * factor / 1000:.1f} ms per "
        f"inference (64-bit unix-port time x {ghz:.2f} GHz / 0.24 GHz x 2; an estimate, not a measurement)"
    )
    step, odo = float(ports["64-bit"]["track_us"]), float(ports["64-bit"]["track_odo_us"])
    print(
        f"ESP32 estimate at 240 MHz: {kind} step {step * factor / 1000:.1f} ms without odometry, "
        f"{odo * factor / 1000:.1f} ms with (the same estimate)"
    )


def _deep_model(z, y, layers: int, act: str, width: int):
    """A position MLP of `layers` hidden layers trained by sklearn (adam, seed 0) on scaled inputs z and
    targets y, as magfuse's network (magfuse.learn.network: W1, b1, deep, W2, b2, act_max)."""
    import warnings

    from sklearn.exceptions import ConvergenceWarning
    from sklearn.neural_network import MLPRegressor

    from magfuse.learn.mlp import scale_targets

    lo, hi = y.min(axis=0), y.max(axis=0)
    est = MLPRegressor(
        hidden_layer_sizes=(width,) * layers, activation=act, solver="adam", max_iter=600, random_state=0
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        est.fit(z, scale_targets(y, lo, hi))
    ws = [w.T for w in est.coefs_]
    bs = list(est.intercepts_)
    return ws, bs, lo, hi


def depth_table(x, truth, grid, test, scaler, fset, anchor_ids, width: int) -> None:
    """The depth section (module docstring): 1, 2, 3 hidden layers of tanh and ReLU side by side."""
    from magfuse.export import FloatMLP, int8_artifact, int8_predict
    from magfuse.fw import mlpq
    from magfuse.learn.network import activate

    z = scaler.transform(x[grid])
    ports = unix_ports()
    print(f"\n### depth: position MLPs of {width} neurons a layer (sklearn adam, seed 0)\n")
    cols = ["p95 test", "p95 grid", "MAE float", "MAE int8", "artifact", "resident", "us 64", "us 32"]
    print("int8 against float p95, test MAE, .mfq bytes, mlpq.resident_bytes (FastModel, 32-bit, no filter),")
    print("us per inference on the viper path under the 64-bit and the 32-bit unix port")
    print(f"{'model':12}" + "".join(f"{c:>10}" for c in cols) + "   (cm, cm, cm, cm, bytes, bytes, us, us)")
    for act in ("tanh", "relu"):
        base = None
        for layers in (1, 2, 3):
            ws, bs, lo, hi = _deep_model(z, truth[grid], layers, act, width)
            fm = FloatMLP(fset, list(anchor_ids), -100.0, scaler.lo, scaler.hi, ws[0], bs[0], ws[-1], bs[-1],
                          lo, hi, np.zeros(3), deep=list(zip(ws[1:-1], bs[1:-1], strict=True)), activation=act)  # fmt: skip
            h, fm.act_max = np.clip(z, -2, 2), []
            for w, b in fm.layers():  # network.record_ranges' figures, on the training rows
                h = activate(h @ w.T + b, act)
                fm.act_max.append(np.abs(h).max(axis=0))
            art = int8_artifact(fm)
            p95 = [
                np.percentile(np.hypot(*(int8_predict(art, x[r]) - fm.predict(x[r])).T), 95) * 100
                for r in (test, grid)
            ]
            mae = [
                np.hypot(*(p - truth[test]).T).mean() * 100
                for p in (fm.predict(x[test]), int8_predict(art, x[test]))
            ]
            rows = x[test].tolist()
            us = [
                float(run_port(*ports[n], rows, art)["viper_us"]) if n in ports else float("nan")
                for n in ("64-bit", "32-bit")
            ]
            vals = [*p95, *mae, len(art), mlpq.resident_bytes(**mlpq.header(art)), *us]
            print(
                f"{act + ' x ' + str(layers):12}"
                + "".join(f"{v:10.2f}" if i < 4 else f"{v:10.0f}" for i, v in enumerate(vals))
            )
            if base is None:
                base = vals
            else:
                ratio = [v / b if b else float("nan") for v, b in zip(vals, base, strict=True)]
                print(f"{'  / 1 layer':12}" + "".join(f"{r:10.2f}" for r in ratio))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--hidden", default="10,20,30")
    ap.add_argument("--restarts", type=int, default=3)
    ap.add_argument("--depth-width", type=int, default=24)
    ap.add_argument("--depth-only", action="store_true", help="only the depth section")
    ap.add_argument("--no-depth", action="store_true", help="leave the depth section out")
    ap.add_argument("--field-only", action="store_true", help="only the field-map filter's section")
    ap.add_argument(
        "--datasets",
        nargs="?",
        const="all",
        metavar="LIST",
        help="only the datasets section, on the comma list LIST (room, lab, lab-day, lab-200, ipin2016, rtt6, "
        "rtt6/SCENARIO; default all)",
    )
    ap.add_argument("--no-datasets", action="store_true", help="leave the datasets section out")
    ap.add_argument(
        "--datasets-root",
        type=Path,
        default=ROOT.parent / "shared" / "datasets",
        help="where the real datasets are (default ../shared/datasets, as bench_accuracy's)",
    )
    args = ap.parse_args()
    try:
        names = infer_datasets.dataset_names(args.datasets or "all")
    except ValueError as exc:
        ap.error(str(exc))
    if args.field_only:
        field_bench(unix_ports())
        return
    if args.datasets:
        infer_datasets.bench(names, args.datasets_root, unix_ports())
        return

    from magfuse.export import FloatMLP, int8_artifact
    from magfuse.features import MinMax
    from magfuse.learn.cells import CellMLP
    from magfuse.learn.dataset import Dataset
    from magfuse.learn.sweep import sweep
    from magfuse.sim import World, load_scenario

    d = Dataset.from_sim(World(load_scenario("lab"), seed=0).paper_survey())
    fset = "rssi+bxbybz"
    x = d.features(fset)
    grid, test = d.kind == "grid", d.kind == "test"
    scaler = MinMax.fit(x[grid])
    z = scaler.transform(x[grid])
    print("int8 inference bench: lab (world seed 0), RSSI + Bx, By, Bz, trained on the grid (seed 0)")
    if not args.no_depth:
        depth_table(x, d.xy, grid, test, scaler, fset, d.anchor_ids, args.depth_width)
    if args.depth_only:
        return
    hidden = [int(h) for h in args.hidden.split(",")]
    m = sweep(z, d.xy[grid], hidden=hidden, restarts=args.restarts, seed=0).best
    fm = FloatMLP.from_model(m, scaler, fset, d.anchor_ids)
    size = sum(a.size for a in (m.W1, m.b1, m.W2, m.b2)) * 4
    bench(
        f"LM MLP (mlp-lm), hidden {m.hidden} (sweep {hidden} x {args.restarts})",
        fm,
        int8_artifact(fm),
        size,
        x,
        d.xy,
        grid,
        test,
    )
    c = CellMLP(seed=0).fit(z, d.xy[grid], groups=d.location[grid])
    fc = FloatMLP.from_model(c, scaler, fset, d.anchor_ids)
    size = sum(a.size for a in (c.W1, c.b1, c.W2, c.b2, c.centroids)) * 4
    h = c.history["member_hidden"]
    title = f"magfuse MLP (mlp-cells), {c.members} x {h} hidden, {len(c.centroids)} cells of {c.cell_m:.2f} m"
    bench(title, fc, int8_artifact(fc), size, x, d.xy, grid, test)
    field_bench(unix_ports())
    if not args.no_datasets:
        infer_datasets.bench(None, args.datasets_root, unix_ports())


def unix_ports() -> dict[str, tuple[str, str | None]]:
    """The unix ports the sections run on, (binary, heap size) by column: the 64-bit one, then the 32-bit one
    at the board profile's heap where present."""
    from magfuse.fw import boardprofile
    from magfuse.sim.boardsim import micropython32

    ports: dict[str, tuple[str, str | None]] = {
        "64-bit": (str(Path(sys.executable).with_name("micropython")), None)
    }
    mpy32 = micropython32()
    if mpy32:
        ports["32-bit"] = (mpy32, str(boardprofile.get()["heap_bytes"]))
    return ports


if __name__ == "__main__":
    main()
