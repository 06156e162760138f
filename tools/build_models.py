#!/usr/bin/env python3
"""Rebuild the reference models in models/ (`make models`), or check that the committed ones are current.

    python tools/build_models.py                 # rebuild models/ (what `make models` runs)
    python tools/build_models.py --check         # rebuild into a temporary folder and compare, byte for byte
    python tools/build_models.py --only lab      # one model

Each reference model (REFERENCES) is trained on one simulated scenario's paper survey with the method a user
gets from `magfuse train --method mlp-auto` (magfuse.train.train), on the feature set the paper found best
for that scenario and under the paper's split, and written to models/<name>/ as
  model.json   the bundle (magfuse.learn.bundle), timing fields zeroed so that a rebuild is byte-identical
  model.mfq    the int8 artifact the board loads (magfuse.export.int8_artifact)
  model.onnx   the float ONNX graph (magfuse.export.onnx_model)
  card.md      the model card: data, split, features, method and its choice, accuracy on the test points
               (float, int8, ONNX), sizes and sha256 of the files, heap on the board, seeds, versions
and models/README.md lists them. Every seed is fixed and no file holds a time, so two rebuilds on one machine
give the same bytes (another CPU or BLAS may change the last bits of the weights; --check says which file
differs). tests/test_models.py checks the committed files against their cards and against a rebuild.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from bench_accuracy import QUICK_HIDDEN

import magfuse
from magfuse.atomic import atomic_write
from magfuse.export import board_fit, from_bundle, int8_artifact, int8_predict, onnx_model
from magfuse.features import LABELS
from magfuse.fw import boardprofile, mlpq
from magfuse.learn.budget import DEFAULT_BOARD
from magfuse.learn.bundle import BUNDLE_FORMAT, BUNDLE_VERSION, TIME_KEYS, load_bundle, save_bundle
from magfuse.learn.dataset import Dataset
from magfuse.learn.metrics import errors_m, metrics
from magfuse.learn.registry import Sweep
from magfuse.learn.splits import SplitPlan, make_splits
from magfuse.train import train

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT / "models"
HEAP_SCRIPT = ROOT / "tests" / "mpy" / "model_heap.py"

METHOD = "mlp-auto"  # magfuse's MLP (docs/baselines.md)
SWEEP = Sweep(QUICK_HIDDEN, 3)  # tools/bench_accuracy.py's default sweep: minutes, not hours
WORLD_SEED = 0  # the simulated world (shadowing, magnetics, noise)
SEED = 0  # splits, mlp-auto's check tiles, initial weights
BOARD = DEFAULT_BOARD
REBUILD_TIME = (
    "two to three minutes on 2 cores for both models"  # measured once, stated, never written by a run
)
FILES = ("model.json", "model.mfq", "model.onnx", "card.md")


@dataclass(frozen=True)
class Reference:
    """One reference model: where its data comes from and how it is split and trained."""

    name: str  # the folder under models/
    scenario: str  # a simulated scenario (magfuse.sim.scenarios)
    split: str  # the paper's split for it (magfuse.learn.splits)
    features: str  # the feature set the paper found best there
    why: str  # the paper's figure that chose the feature set


REFERENCES = (
    Reference(
        "room",
        "room",
        "every-second",
        "rssi+bxy_bz",
        "the lowest test MAE of the paper's Table 2 (room, every second point): 75.03 cm",
    ),
    Reference(
        "lab",
        "lab",
        "grid-test",
        "rssi+bxbybz",
        "the lowest test MAE of the paper's Table 3 (laboratory, test points): 77.27 cm",
    ),
)


def reference(name: str) -> Reference:
    for ref in REFERENCES:
        if ref.name == name:
            return ref
    raise SystemExit(f"no reference model {name!r} (known: {', '.join(r.name for r in REFERENCES)})")


def dataset(ref: Reference) -> tuple[Dataset, SplitPlan]:
    """The survey a reference model learns from (the simulator's paper survey) and its split."""
    from magfuse.sim import World, load_scenario

    d = Dataset.from_sim(World(load_scenario(ref.scenario), seed=WORLD_SEED).paper_survey())
    return d, make_splits(ref.split, d.kind, d.xy, d.location, d.split, SEED)


def exports(b: dict, model, scaler) -> tuple[bytes, bytes]:
    """The int8 artifact and the ONNX file of a bundle, as `magfuse export` writes them."""
    fm = from_bundle(b, model, scaler)
    return int8_artifact(fm), onnx_model(fm).SerializeToString()


def accuracy(folder: Path, ref: Reference) -> dict[str, dict]:
    """The test metrics (magfuse.learn.metrics, metres) of a model folder's bundle (float), int8 artifact
    (the board's own code, export.int8_predict) and ONNX file (onnxruntime) on its scenario's test points."""
    import onnxruntime as ort

    d, plan = dataset(ref)
    b, model, scaler = load_bundle(folder / "model.json")
    test = plan.splits[0].test
    x, truth = d.features(b["feature_set"])[test], d.xy[test]
    art = (folder / "model.mfq").read_bytes()
    opts = ort.SessionOptions()
    opts.log_severity_level = 3  # the cells graph keeps the position head's unused de-scaling: no warning
    sess = ort.InferenceSession(str(folder / "model.onnx"), opts, providers=["CPUExecutionProvider"])
    onnx_pred = np.asarray(sess.run(None, {"features": x.astype(np.float32)})[0], dtype=float)
    return {
        "float (model.json)": metrics(errors_m(model.predict(scaler.transform(x)), truth)),
        "int8 (model.mfq)": metrics(errors_m(int8_predict(art, x), truth)),
        "ONNX (model.onnx, float32)": metrics(errors_m(onnx_pred, truth)),
    }


def accuracy_rows(acc: dict[str, dict]) -> list[str]:
    """The card's accuracy table: one row per form of the model, figures in cm."""
    rows = ["| model | test points | MAE | STD | RMSE | median | p90 |", "|---|---|---|---|---|---|---|"]
    for what, m in acc.items():
        cm = [f"{100 * m[k]:.2f}" for k in ("mae", "std", "rmse", "median", "p90")]
        rows.append(f"| {what} | {m['n']} | " + " | ".join(cm) + " |")
    return rows


def measured_heap(artifact: Path) -> tuple[int, int] | None:
    """The resident heap (FastModel, plain Model) of the artifact loaded under the 32-bit MicroPython unix
    port at the board's heap (tests/mpy/model_heap.py), or None where the port is absent."""
    from magfuse.sim.boardsim import micropython32

    binary = micropython32()
    if binary is None:
        return None
    heap = boardprofile.get(BOARD)["heap_bytes"]
    env = dict(os.environ, MICROPYPATH=f"{ROOT / 'firmware' / 'lib'}:{ROOT / 'firmware'}")
    out = subprocess.run(
        [binary, "-X", f"heapsize={heap}", str(HEAP_SCRIPT), str(artifact)],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        check=True,
    ).stdout
    resident = {line.split()[1]: int(line.split()[2]) for line in out.splitlines()}
    return resident["fast"], resident["plain"]


def sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def card(ref: Reference, folder: Path, d: Dataset, plan: SplitPlan) -> str:
    """The model card of a built folder (its model.json, model.mfq, model.onnx)."""
    import onnx

    from magfuse.sim import load_scenario

    scn = load_scenario(ref.scenario)
    sv = scn.survey
    b, _model, _scaler = load_bundle(folder / "model.json")
    r = b["report"]
    data = {f: (folder / f).read_bytes() for f in FILES[:3]}
    resident, budget = board_fit(data["model.mfq"], BOARD)
    measured = measured_heap(folder / "model.mfq")
    onnx_m = onnx.load_from_string(data["model.onnx"])
    grid, test = int((d.kind == "grid").sum()), int((d.kind == "test").sum())
    split = plan.splits[0]
    unused = test if ref.split != "grid-test" else 0
    candidates = [*r["candidates_mae_m"], *r["too_large_bytes"]]  # scored, and too large for the board
    lines = [
        f"# Reference model: {ref.name}",
        "",
        f"magfuse's MLP ({METHOD}) for the simulated {ref.scenario} ({scn.description}), trained and exported "
        "by `make models` (tools/build_models.py). Do not edit: the card is rebuilt with the model.",
        "",
        "## Files",
        "",
        "| file | what | bytes | sha256 |",
        "|---|---|---|---|",
        f"| model.json | the bundle ({BUNDLE_FORMAT} version {BUNDLE_VERSION}; network format "
        f"{b['model']['format']} version {b['model']['version']}) | {len(data['model.json'])} | "
        f"{sha256(data['model.json'])} |",
        f"| model.mfq | the int8 artifact for the board (version {mlpq.VERSION}) | {len(data['model.mfq'])} | "
        f"{sha256(data['model.mfq'])} |",
        f"| model.onnx | the float ONNX graph (opset {onnx_m.opset_import[0].version}, IR {onnx_m.ir_version}) | "
        f"{len(data['model.onnx'])} | {sha256(data['model.onnx'])} |",
        "",
        "All three take the raw feature vector and output x, y in metres (docs/model-format.md). The bundle's "
        f"timing fields ({', '.join(TIME_KEYS)}) are zeroed so that a rebuild gives the same bytes.",
        "",
        "## Data",
        "",
        f"- scenario: `{ref.scenario}` (host/magfuse/sim/scenarios/{ref.scenario}.toml, docs/scenarios.md), "
        f"{len(d.anchor_ids)} anchors",
        f"- world seed {WORLD_SEED}; collected by the simulator's paper survey "
        "(`World(load_scenario(...), seed).paper_survey()`): every point of the "
        f"{sv.grid_step_m:g} m grid in order, then {sv.test_points} random off-grid test points "
        f"{sv.test_delay_h:g} h later; {sv.samples_per_point} samples per point averaged; the magnetometer "
        "calibrated with the robot's true iron (the paper calibrates before each survey)",
        f"- points: {grid} grid, {test} test",
        "",
        "## Split",
        "",
        f"`{plan.name}` (the paper's split for this scenario): {plan.description}; "
        f"{len(split.train)} training points, {len(split.test)} test points"
        + (f"; the survey's {unused} off-grid test points are not used" if unused else "")
        + ". No test point takes part in training, model selection or mlp-auto's choice.",
        "",
        "## Features",
        "",
        f"`{b['feature_set']}` ({LABELS[b['feature_set']]}; {len(b['scaler']['lo'])} inputs, min-max scaled "
        f"on the training points): {ref.why}.",
        "",
        "## Method and hyperparameters",
        "",
        f"`{METHOD}` (`magfuse train --method {METHOD}`) chooses between {' and '.join(candidates)}: "
        f"{r['choice']}.",
        "",
        "| candidate | MAE in the held-out tiles (cm) |",
        "|---|---|",
        *(f"| {m} | {100 * e:.2f} |" for m, e in r["candidates_mae_m"].items()),
        "",
        f"- chosen: `{r['chosen']}`, {r['hidden']} hidden neurons (one tanh layer)",
        f"- its fit: {r['sweep']}",
        f"- MLP sweep given: hidden {', '.join(map(str, SWEEP.hidden))} x {SWEEP.restarts} restarts "
        "(tools/bench_accuracy.py's default; `magfuse train`'s default is hidden 1..100 x 10 restarts)",
        *(
            [f"- parameters: {', '.join(f'{k} {v}' for k, v in r['params'].items())}"]
            if "params" in r
            else []
        ),
        f"- MAE on the training rows the model held out: {100 * r['held_out_mae_m']:.2f} cm",
        "",
        "## Accuracy on the test points",
        "",
        f"Split `{plan.name}`: {len(split.test)} test points; errors are Euclidean distances, in cm.",
        "",
        *accuracy_rows(accuracy(folder, ref)),
        "",
        "## Size and heap on the board",
        "",
        f"- files: model.json {len(data['model.json'])} bytes, model.mfq {len(data['model.mfq'])} bytes, "
        f"model.onnx {len(data['model.onnx'])} bytes",
        f"- resident heap on {BOARD} with its tracking filter (export.board_fit: mlpq.resident_bytes, the fast "
        f"path, and trackheap.of_model): {resident} bytes of its "
        f"{budget}-byte model budget",
        (
            f"- measured: {measured[0]} bytes resident (FastModel; plain Model {measured[1]}), loaded under the "
            f"32-bit MicroPython unix port at {BOARD}'s {boardprofile.get(BOARD)['heap_bytes']}-byte heap "
            "(tests/mpy/model_heap.py)"
            if measured
            else "- measured: not measured (the 32-bit MicroPython unix port was absent)"
        ),
        "",
        "## Seeds, versions and rebuild",
        "",
        f"- seeds: world {WORLD_SEED}; split, mlp-auto's check tiles and initial weights {SEED}",
        f"- magfuse {magfuse.__version__}; bundle {BUNDLE_FORMAT} version {BUNDLE_VERSION}; int8 artifact "
        f"version {mlpq.VERSION}; ONNX opset {onnx_m.opset_import[0].version}",
        f"- rebuilt by `make models` (`python tools/build_models.py`; this model alone: `--only {ref.name}`), "
        f"{REBUILD_TIME}; `python tools/build_models.py --check` compares a rebuild with these files",
    ]
    return "\n".join(lines) + "\n"


def index(out: Path) -> str:
    """models/README.md: what the folder holds, one row per model built in it."""
    lines = [
        "# Reference models",
        "",
        "The project's trained reference models, one folder each: the bundle (model.json), the int8 artifact "
        "for the board (model.mfq), the ONNX graph (model.onnx) and the model card (card.md: data, split, "
        "features, method, accuracy, size, heap, seeds, versions). Rebuilt by `make models` "
        "(tools/build_models.py), deterministically; `python tools/build_models.py --check` compares a "
        "rebuild with the committed files, and tests/test_models.py checks each card against its files. "
        "Every file here is generated: do not edit.",
        "",
        "| model | scenario | split | features | method | float MAE (cm) | int8 MAE (cm) | heap / budget (bytes) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for ref in REFERENCES:
        folder = out / ref.name
        if not (folder / "model.json").is_file():
            continue
        b, _m, _s = load_bundle(folder / "model.json")
        acc = accuracy(folder, ref)
        resident, budget = board_fit((folder / "model.mfq").read_bytes(), BOARD)
        fl, q8 = (100 * acc[k]["mae"] for k in ("float (model.json)", "int8 (model.mfq)"))
        lines.append(
            f"| [{ref.name}]({ref.name}/card.md) | {ref.scenario} | {ref.split} | {b['feature_set']} | "
            f"{METHOD} ({b['report']['chosen']}) | {fl:.2f} | {q8:.2f} | {resident} / {budget} |"
        )
    lines += ["", "How they were chosen and measured: each card; all methods side by side: docs/accuracy.md."]
    return "\n".join(lines) + "\n"


def build(ref: Reference, out: Path) -> Path:
    """Train, export and describe one reference model into out/<name>/."""
    folder = out / ref.name
    folder.mkdir(parents=True, exist_ok=True)
    d, plan = dataset(ref)
    t = train(d, ref.features, METHOD, plan, SEED, SWEEP, BOARD)
    save_bundle(folder / "model.json", t.bundle)  # train zeroed its times (bundle.zero_times)
    b, model, scaler = load_bundle(folder / "model.json")  # export what was written, as `magfuse export` does
    for name, data in zip(("model.mfq", "model.onnx"), exports(b, model, scaler), strict=True):
        with atomic_write(folder / name, "wb") as f:
            f.write(data)
    with atomic_write(folder / "card.md") as f:
        f.write(card(ref, folder, d, plan))
    return folder


def build_all(out: Path, names: list[str]) -> dict[str, Path]:
    built = {}
    for ref in REFERENCES:
        if ref.name in names:
            print(f"building {ref.name} into {out / ref.name}", flush=True)
            built[ref.name] = build(ref, out)
    with atomic_write(out / "README.md") as f:
        f.write(index(out))
    return built


def differences(a: Path, b: Path, names: list[str]) -> list[str]:
    """The files of the named models (and README.md when all are named) that differ between two folders."""
    rel = [f"{n}/{f}" for n in names for f in FILES]
    rel += ["README.md"] if set(names) == {r.name for r in REFERENCES} else []
    return [
        p
        for p in rel
        if not (a / p).is_file() or not (b / p).is_file() or (a / p).read_bytes() != (b / p).read_bytes()
    ]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--check", action="store_true", help="rebuild into a temporary folder and compare")
    ap.add_argument("--only", default=",".join(r.name for r in REFERENCES), help="comma list of models")
    ap.add_argument("--out", type=Path, default=MODELS, help="the models folder (default models/)")
    args = ap.parse_args(argv)
    names = [reference(n).name for n in args.only.split(",")]
    if not args.check:
        build_all(args.out, names)
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        build_all(Path(tmp), names)
        diff = differences(args.out, Path(tmp), names)
    if diff:
        print(f"{args.out} is not what a rebuild gives: {', '.join(diff)} differ; run make models")
        return 1
    print(f"{args.out}: {', '.join(names)} match a rebuild")
    return 0


if __name__ == "__main__":
    sys.exit(main())
