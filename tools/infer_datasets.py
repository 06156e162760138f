"""tools/bench_infer.py's datasets section: the model mlp-auto chooses on each dataset of
tools/bench_accuracy.py, exported to int8 and run under the unix ports.

Each dataset as bench_accuracy makes it (sim_datasets: room, lab, lab-day, lab-200; real_datasets: ipin2016
and the six rtt6 scenarios, read in place), its split (magfuse.learn.splits.make_splits, bench_accuracy's
spec, seed 0), the first fold only, RSSI + Bx, By, Bz. mlp-auto is fitted as magfuse.evaluate.run fits a
method (MinMax on the training rows, a Context whose groups are their locations, magfuse.learn.methods.fit;
the sweep bench_accuracy uses by default), its network exported as `magfuse export --format int8` exports it
(export.FloatMLP.from_model, export.board_artifact: int8_artifact with its folding of degenerate neurons, and
the checks export makes before it writes), and measured on the fold's test rows:
  int8 vs float  position difference between the int8 reference (the firmware's mlpq under CPython) and
                 the float model, same inputs: mean, p95, max cm; p95 against issue #14's 2 cm
  MAE            test MAE of the float and of the int8 model, cm
  bytes          the .mfq artifact; board_fit: the model and its tracking filter (export.board_fit) against
                 esp32-generic's model budget
  heap           the FastModel's resident heap as mlpq.load leaves it (bytes, gc.mem_alloc) under the 64-bit
                 unix port and under the 32-bit one at the board profile's heap (the model must load there)
  p=v, =host     on every port, the plain Model's outputs on the test rows equal the viper path's (exactly),
                 and the node's equal the host's int8 reference (within 1e-9 relative)
The tracking parameters and the position covariance are export's defaults (zero covariance): neither
changes the network's outputs or the heap measured.
"""

from __future__ import annotations

import json
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SIM = ("room", "lab", "lab-day", "lab-200")  # bench_accuracy.sim_datasets' names, in its order
FSET = "rssi+bxbybz"  # the magnetic part left out where a dataset has none: RSSI alone
P95_TARGET_CM = 2.0  # issue #14: int8 against float at the 95th percentile
ARCH = {"64-bit": "x64", "32-bit": "x86"}  # each unix port's native code (bench_infer.unix_ports' names)

DATASET_SCRIPT = r"""
import gc, json, sys
import mlpq, mlpq_fast
# what the node holds by its first load (tests/mpy/model_heap.py): features, and the names the checks' module
# interns once per process
import features
mlpq.load(sys.argv[2])
gc.collect()
for name, cls in (("viper", mlpq_fast.FastModel), ("plain", mlpq.Model)):  # the board's first
    gc.collect(); a0 = gc.mem_alloc()
    m = mlpq.load(sys.argv[2], cls)
    gc.collect()
    held = gc.mem_alloc() - a0
    print(name + "_resident", held)
    with open(sys.argv[1]) as f:  # a row at a time: the heap holds the model, not the test rows
        for line in f:
            x, y = m.predict(json.loads(line))
            print(name, repr(x), repr(y))
    del m
"""


def dataset_names(spec: str) -> list[str] | None:
    """--datasets' comma list of names (room, lab, lab-day, lab-200, ipin2016, rtt6 for its six scenarios,
    rtt6/SCENARIO), None for all; ValueError, one sentence, for a name that is none of them."""
    names = [n.strip() for n in spec.split(",") if n.strip()]
    if names == ["all"]:
        return None
    bad = [n for n in names if n not in (*SIM, "ipin2016", "rtt6") and not n.startswith("rtt6/")]
    if bad or not names:
        raise ValueError(
            f"--datasets takes all or a comma list of {', '.join(SIM)}, ipin2016, rtt6 and rtt6/SCENARIO, "
            f"not {spec!r}"
        )
    return names


def wanted(name: str, names: list[str] | None) -> bool:
    """Whether the list names the dataset (None: every one; rtt6 names each of its scenarios)."""
    return names is None or name in names or (name.startswith("rtt6/") and "rtt6" in names)


def sources(names: list[str] | None, root: Path):
    """The datasets named (dataset_names), as bench_accuracy makes them, (name, Dataset, split spec): its
    simulated ones first, then its real ones from root (one line, and none of them, where root is absent;
    a line for each one named that root lacks). Nothing is simulated past the last simulated one named, and
    the rtt6 scenarios are imported only where one is named."""
    import bench_accuracy  # a sibling in tools/, as bench_accuracy imports accuracy_report

    left = [n for n in SIM if wanted(n, names)]
    if left:
        for name, d, split in bench_accuracy.sim_datasets():
            if name in left:
                yield name, d, split
                left.remove(name)
            if not left:
                break
    rtt = names is None or any(n == "rtt6" or n.startswith("rtt6/") for n in names)
    if not (rtt or "ipin2016" in names):  # names is a list here
        return
    if not root.is_dir():
        print(f"real datasets skipped: {root} is absent")
        return
    scen = None if names is None or "rtt6" in names else [n[5:] for n in names if n.startswith("rtt6/")]
    seen = set()
    for name, d, split in bench_accuracy.real_datasets(root, scen):
        seen.add(name)
        if wanted(name, names):
            yield name, d, split
        if name == "ipin2016" and not rtt:
            break  # the rtt6 scenarios are not named: not imported
    for n in names or ():
        if n not in SIM and n not in seen and not (n == "rtt6" and any(m.startswith("rtt6/") for m in seen)):
            print(f"{n} skipped: {root} does not hold it")


def port_run(binary: str, heap: str | None, path: str, *script: Path) -> subprocess.CompletedProcess:
    """A bench script (and its arguments) under a unix port of heap size heap (None: its default), its
    modules found on path (MICROPYPATH)."""
    cmd = [binary] + (["-X", f"heapsize={heap}"] if heap else [])
    return subprocess.run(
        [*cmd, *map(str, script)], capture_output=True, text=True, env={"MICROPYPATH": path}, timeout=900
    )


def port_check(binary: str, heap: str | None, arch: str, art: bytes, rows: np.ndarray) -> dict:
    """DATASET_SCRIPT under one unix port, the firmware's modules as the board gets them (mpy-cross, native
    code for arch: x64, x86; magfuse.sim.boardsim.compiled_firmware): the artifact loaded by mlpq.load as the
    node loads it, as a FastModel then as a plain Model: {"viper_resident", "plain_resident": resident heap bytes, "viper",
    "plain": outputs on the rows (N, 2)}, a row at a time; {"error": the port's last line} where it fails (a
    MemoryError at the board's heap)."""
    from magfuse.sim.boardsim import compiled_firmware

    lib = str(compiled_firmware(arch) / "lib")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (tmp / "x.jsonl").write_text("".join(json.dumps([float(v) for v in r]) + "\n" for r in rows))
        (tmp / "m.mfq").write_bytes(art)
        (tmp / "check.py").write_text(DATASET_SCRIPT)
        out = port_run(binary, heap, lib, tmp / "check.py", tmp / "x.jsonl", tmp / "m.mfq")
    if out.returncode:
        return {"error": ((out.stdout + out.stderr).strip().splitlines() or ["no output"])[-1]}
    got: dict = {"viper": [], "plain": []}
    for line in out.stdout.splitlines():
        key, *vals = line.split()
        if key in ("viper", "plain"):
            got[key].append([float(v) for v in vals])
        else:
            got[key] = int(vals[0])
    got["viper"], got["plain"] = np.array(got["viper"]), np.array(got["plain"])
    return got


def agrees(node: np.ndarray, host: np.ndarray) -> bool:
    """The node's outputs are the host's int8 reference's: the same shape, each within 1e-9 relative (the
    integers are the same; a 32-bit x86 build's x87 FPU can round the final division one ulp away)."""
    return node.shape == host.shape and bool(np.all(np.abs(node - host) <= 1e-9 * (1 + np.abs(host))))


def port_columns(runs: dict[str, dict], host: np.ndarray) -> tuple[dict[str, str], bool, bool]:
    """From port_check's results by port ("64-bit", "32-bit"; a port not run is absent): each port's
    FastModel resident heap ("absent", "failed"), whether plain == viper on every port and whether the node's
    outputs are the host's (host: the int8 reference's) on every port, both False unless both ports ran."""
    heap, same, node = {}, [], []
    for n in ("64-bit", "32-bit"):
        r = runs.get(n)
        if r is None or "error" in r:
            heap[n] = "absent" if r is None else "failed"
            same.append(False)
            node.append(False)
            continue
        heap[n] = str(r["viper_resident"])
        same.append(r["plain"].shape == host.shape and bool(np.array_equal(r["plain"], r["viper"])))
        node.append(agrees(r["viper"], host))
    return heap, all(same), all(node)


HEAD = (
    f"{'dataset':20} {'chosen: head on inputs, int8 hidden -> outputs':50} {'mean':>6} {'p95':>6} {'max':>6} "
    f"{'MAE f / q':>13} {'bytes':>6} {'board_fit':>11} {'heap 64':>8} {'heap 32':>8} {'p=v':>5} {'=host':>5} "
    f"{'fit s':>5}  p95 <= {P95_TARGET_CM:g} cm"
)


def row(name: str, d, split: str, sweep, ports: dict[str, tuple[str, str | None]]) -> bool:
    """The section's row of one dataset (module docstring), printed; whether every condition held."""
    from magfuse.errors import UserError
    from magfuse.export import FloatMLP, board_artifact, int8_predict
    from magfuse.features import MinMax
    from magfuse.fw import mlpq
    from magfuse.learn import methods
    from magfuse.learn.registry import Context
    from magfuse.learn.splits import make_splits

    s = make_splits(split, d.kind, d.xy, d.location, d.split, seed=0).splits[0]  # the first fold
    fset = FSET if d.mag is not None else "rssi"
    x = d.features(fset)
    scaler = MinMax.fit(x[s.train])
    ctx = Context(d, fset, 0, sweep, groups=d.location[s.train])
    t0 = time.perf_counter()
    try:
        model, info = methods.fit("mlp-auto", ctx, scaler.transform(x[s.train]), d.xy[s.train])
    except UserError as exc:
        print(f"{name:20} mlp-auto fitted no model: {exc}")
        return False
    fit_s = time.perf_counter() - t0
    fm = FloatMLP.from_model(model, scaler, fset, d.anchor_ids, d.not_heard)
    chosen = f"{info['chosen']} on {info['inputs']}"
    try:
        art, resident, budget = board_artifact(fm)
    except UserError as exc:
        print(f"{name:20} {chosen}: not exported: {exc}")
        return False
    hd = mlpq.header(art)
    widths = [hd["h"], *hd["deep"]]
    gone = sum(len(b) for _, b in fm.layers()) - sum(widths)  # folded by the export (magfuse.fold)
    out = "2" if hd["head"] == mlpq.HEAD_POSITION else f"{hd['c']} cells"
    chosen += f", {'-'.join(map(str, widths))}{f' ({gone} folded)' if gone else ''} -> {out}"
    test = x[s.test]
    q, f = int8_predict(art, test), fm.predict(test)
    diff = np.hypot(*(q - f).T) * 100
    p95 = float(np.percentile(diff, 95))
    mae = [np.hypot(*(p - d.xy[s.test]).T).mean() * 100 for p in (f, q)]
    runs = {n: port_check(b, h, ARCH[n], art, test) for n, (b, h) in ports.items()}
    heap, same, node = port_columns(runs, q)
    met = p95 <= P95_TARGET_CM
    print(
        f"{name:20} {chosen:50} {diff.mean():6.3f} {p95:6.3f} {diff.max():6.3f} {mae[0]:6.1f}/{mae[1]:6.1f} "
        f"{len(art):6d} {f'{resident}/{budget}':>11} {heap['64-bit']:>8} {heap['32-bit']:>8} {str(same):>5} "
        f"{str(node):>5} {fit_s:5.0f}  {'met' if met else 'NOT met'}",
        flush=True,
    )
    for n, r in runs.items():
        if "error" in r:
            print(f"  {name} under the {n} port: {r['error']}")
    return met and same and node


def bench(names: list[str] | None, root: Path, ports: dict[str, tuple[str, str | None]]) -> None:
    """The section: its table, a row per dataset named (dataset_names), and for how many every condition
    held."""
    import bench_accuracy

    from magfuse.fw import boardprofile
    from magfuse.learn.registry import Sweep

    sweep = Sweep(bench_accuracy.QUICK_HIDDEN, 3)  # bench_accuracy's default sweep
    heap = boardprofile.get()["heap_bytes"]
    print(
        f"\n### mlp-auto's choice on each dataset of bench_accuracy, {FSET}, the split's first fold, exported "
        "to int8\n"
    )
    print(
        f"seeds 0; sweep hidden {','.join(map(str, sweep.hidden))} x {sweep.restarts} restarts. int8 against "
        "float on the fold's test rows (mean, p95, max cm),\ntest MAE float / int8 (cm), .mfq bytes, board_fit "
        "(model and tracking filter) / esp32-generic's model budget,\nthe FastModel's resident heap measured "
        f"under the 64-bit port and the 32-bit one at {heap} bytes of heap (bytes),\nplain == viper outputs "
        "on both ports (p=v), the node's outputs = the host's int8 reference (=host), mlp-auto's fit (s)\n"
    )
    if "32-bit" not in ports:
        print("(the 32-bit port is absent: its column says so, and no dataset meets every condition)")
    print(HEAD)
    held = [row(name, d, split, sweep, ports) for name, d, split in sources(names, root)]
    print(
        f"every condition held for {sum(held)} of {len(held)} datasets: exported with export's checks (the "
        f"budget among them), int8 vs float p95 <= {P95_TARGET_CM:g} cm, loaded and run under both ports, "
        "p=v, =host"
    )
