#!/usr/bin/env python3
"""Robustness: hostile input to every parser of the link and the node, and what escapes it.

Each section is one function `section(args) -> list[Row]` listed in SECTIONS; a Row is one measure of the
hostile run next to the same measure of a control run (clean input of the same size, in the same process),
and the table prints their ratio where both are numbers. Sections:

  frames (host)       random, mutated and interleaved byte streams (tests/fuzzing.py, the stream makers and
                      the oracle of tests/test_wire_fuzz.py) through the host's Deframer (CPython): streams,
                      crashes (feed() raised), false accepts (a message the oracle did not expect), frames
                      miscounted; the control is the same number of streams of intact frames
  frames (firmware)   the same kind of streams through the firmware's Deframer under each MicroPython unix
                      port here (tests/mpy/fuzz_deframer.py): the 64-bit one, and the 32-bit one at the board
                      profile's heap where present; each stream's outcome held to the same oracle
  artifacts           CRC-valid int8 artifacts, each a good one (a position and a cells head) with one to four
                      random mutations (tests/artifact_cases.py), through the host's parser (mlpq.Model) and
                      the node's loader under each unix port (tests/mpy/check_artifacts.py): refused with a
                      sentence, accepted and runs, false accepts (accepted, then an inference that raises
                      or a fix no POSITION carries), crashes; the control is the unmutated artifacts; and
                      the curated malformed ones of tests/test_artifact_validation.py
  beacon cost         signing and checking a beacon (us each) under CPython and each port, the unsigned
                      beacon and the keyless site as controls; an ESP32 estimate (the 32-bit port's times
                      the profile's cpu_slowdown: an estimate, not a board measurement)
  beacons forged      a rogue's replayed, forged and unsigned beacons through the node's beacon check under
                      each port (tests/mpy/beacon_attack.py): accepted with the site key, and without one
  node faults         a positioning node with I2C errors, a magnetometer outage, ESP-NOW errors and a reset
                      injected (tools/bench_faults.py): faults injected, restarts, fixes lost; the control
                      is the same run without faults
  bad inputs          the host's bad-input table (tests/bad_inputs.py): cases, clear errors (exit 2, one
                      line, no traceback), tracebacks, silent accepts

Seeds are fixed (--seed, default 0): a run prints the same table on any machine, only the times differ.
Usage: python tools/bench_robustness.py [--streams 50000] [--mpy-streams 5000] [--only frames-host,...]
The defaults take about a minute of CPU (measured: 48 s user, 10 s system; 3 min 51 s of wall time on 2
cores under a load of 12); more streams and artifacts for a longer run.
"""

from __future__ import annotations

import argparse
import math
import os
import random
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TESTS = ROOT / "tests"
MPY = TESTS / "mpy"
sys.path.insert(0, str(TESTS))  # the shared fuzzing helpers and the bad-input table live with the tests
sys.path.append(str(MPY))  # fuzz_deframer.digest: how the firmware side names each message it accepted

import fuzzing  # noqa: E402  (after the path above)
from fuzz_deframer import digest as _digest  # noqa: E402

from magfuse.fw import boardprofile, mlpq, wire  # noqa: E402
from magfuse.sim import boardsim  # noqa: E402

CHUNKS = (1, 2, 5, 17, 64, 255, 1 << 20)
BUFFERS = (16, 100, wire.MAX_ENCODED)


@dataclass
class Row:
    section: str
    measure: str
    value: float | int | str
    control: float | int | str | None = None  # the same measure on clean input, or None


# ------------------------------------------------------------------------------------------ frames


def _streams(seed: int, n: int):
    """n (stream, chunk, max_encoded) from the shared makers; empty streams left out (nothing to feed)."""
    rng = random.Random(seed)
    out = []
    while len(out) < n:
        for _, s in fuzzing.random_streams(rng, n - len(out)):
            if s:
                out.append((s, rng.choice(CHUNKS), rng.choice(BUFFERS)))
    return out


def _clean_streams(seed: int, n: int):
    """n streams of up to six intact frames back to back: the control."""
    rng = random.Random(seed + 1)
    out = []
    for _ in range(n):
        frames = [fuzzing.POOL[rng.randrange(len(fuzzing.POOL))] for _ in range(rng.randrange(1, 7))]
        out.append((b"".join(f + b"\x00" for f in frames), rng.choice(CHUNKS), wire.MAX_ENCODED))
    return out


@dataclass
class FrameTally:
    streams: int = 0
    runs: int = 0  # non-empty runs between delimiters: the frames offered
    accepted: int = 0
    expected: int = 0  # valid frames the oracle says must come out
    rejected: int = 0
    crashes: int = 0
    false_accepts: int = 0  # accepted messages the oracle did not expect
    missed: int = 0  # expected messages that did not come out
    miscounted: int = 0  # streams whose frames_bad or bytes_dropped differ from the oracle's
    seconds: float = 0.0

    def rows(self, section: str, control: FrameTally) -> list[Row]:
        pairs = (
            ("streams", "streams"),
            ("frames offered", "runs"),
            ("frames accepted", "accepted"),
            ("frames rejected and counted", "rejected"),
            ("crashes", "crashes"),
            ("false accepts", "false_accepts"),
            ("valid frames lost", "missed"),
            ("streams miscounted", "miscounted"),
        )
        rows = [Row(section, m, getattr(self, k), getattr(control, k)) for m, k in pairs]
        rows.append(Row(section, "seconds", round(self.seconds, 1), round(control.seconds, 1)))
        return rows


def _hold(t: FrameTally, stream: bytes, max_encoded: int, got: list, bad: int, dropped: int) -> None:
    """Hold one stream's outcome (messages or their digests, frames_bad, bytes_dropped) to the oracle."""
    good, o_bad, o_dropped, _ = fuzzing.oracle(stream, max_encoded)
    if got and isinstance(got[0], str):
        good = [_digest(*m) for m in good]
    t.streams += 1
    t.runs += sum(1 for r in stream.split(b"\x00")[:-1] if r)
    t.accepted += len(got)
    t.expected += len(good)
    t.rejected += bad
    want = list(good)
    for m in got:
        if m in want:
            want.remove(m)
        else:
            t.false_accepts += 1
    t.missed += len(want)
    if (bad, dropped) != (o_bad, o_dropped):
        t.miscounted += 1


def _host_run(streams) -> FrameTally:
    t = FrameTally()
    t0 = time.perf_counter()
    for stream, chunk, max_encoded in streams:
        d = wire.Deframer(max_encoded)
        got = []
        try:
            for i in range(0, len(stream), chunk):
                got += d.feed(stream[i : i + chunk])
        except Exception:  # noqa: BLE001  (what the bench counts)
            t.crashes += 1
            t.streams += 1
            continue
        _hold(t, stream, max_encoded, got, d.frames_bad, d.bytes_dropped)
    t.seconds = time.perf_counter() - t0
    return t


def frames_host(args) -> list[Row]:
    fuzzed = _host_run(_streams(args.seed, args.streams))
    control = _host_run(_clean_streams(args.seed, args.streams))
    return fuzzed.rows("frames (host, CPython)", control)


def ports() -> list[tuple[str, list[str]]]:
    """(name, command) of each unix port here: the 64-bit one, and the 32-bit one at the board's heap."""
    out = [("MicroPython 64-bit", [boardsim.micropython64()])]
    m32 = boardsim.micropython32()
    if m32:
        heap = boardprofile.get()["heap_bytes"] // 1024
        out.append((f"MicroPython 32-bit, {heap} KB heap", [m32, "-X", f"heapsize={heap}K"]))
    return out


def _mpy_run(command: list[str], streams) -> FrameTally:
    """The streams through tests/mpy/fuzz_deframer.py; each line of its output held to the oracle."""
    t = FrameTally()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "streams.txt"
        path.write_text("".join(f"{c} {m} {s.hex()}\n" for s, c, m in streams))
        env = dict(os.environ, MICROPYPATH=f"{MPY}:{ROOT / 'firmware' / 'lib'}")
        t0 = time.perf_counter()
        proc = subprocess.run(
            [*command, str(MPY / "fuzz_deframer.py"), str(path)], env=env, capture_output=True, text=True
        )
        t.seconds = time.perf_counter() - t0
    lines = proc.stdout.splitlines()
    if proc.returncode != 0 or not lines or lines[-1] != f"done {len(streams)}":
        raise SystemExit(f"fuzz_deframer.py under {command[0]} failed: {proc.stderr.strip()[-300:]}")
    for (stream, _, max_encoded), line in zip(streams, lines[:-1], strict=True):
        if line.startswith("crash"):
            t.crashes += 1
            t.streams += 1
            continue
        _, bad, dropped, digests = line.split()
        got = [] if digests == "-" else digests.split(",")
        _hold(t, stream, max_encoded, got, int(bad), int(dropped))
    return t


def frames_firmware(args) -> list[Row]:
    rows = []
    for name, command in ports():
        fuzzed = _mpy_run(command, _streams(args.seed + 100, args.mpy_streams))
        control = _mpy_run(command, _clean_streams(args.seed + 100, args.mpy_streams))
        rows += fuzzed.rows(f"frames (firmware, {name})", control)
    return rows


# --------------------------------------------------------------------------------------- artifacts


def _safe(x, y) -> bool:
    """Whether a prediction is one a POSITION frame can carry: finite, within its int32 millimetres."""
    return all(math.isfinite(v) and abs(v) <= 2147483 for v in (x, y))


def _judge_host(data: bytes) -> str:
    """refused, accepted, false accept (accepted, then an inference that raises or no POSITION could carry)
    or crash (anything but ValueError from the parser) for one artifact under the host's mlpq."""
    try:
        m = mlpq.Model(data)
    except ValueError:
        return "refused"
    except Exception:  # noqa: BLE001  (what the bench counts)
        return "crash"
    try:
        ok = all(_safe(*m.predict([v] * m.d)) for v in (-60.0, -100.0, -30.0, 40.0))
    except Exception:  # noqa: BLE001
        ok = False
    return "accepted" if ok else "false accept"


def _judge_node(command: list[str], arts: list[bytes]) -> list[str]:
    """The same verdicts from the node's loader (tests/mpy/check_artifacts.py: mlpq.load, FastModel)."""
    with tempfile.TemporaryDirectory() as tmp:
        paths = [Path(tmp) / f"{i}.mfq" for i in range(len(arts))]
        for p, a in zip(paths, arts, strict=True):
            p.write_bytes(a)
        env = dict(os.environ, MICROPYPATH=str(ROOT / "firmware" / "lib"))
        cmd = [*command, str(MPY / "check_artifacts.py"), *map(str, paths)]
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True)
    lines = proc.stdout.rstrip("\n").split("\n")  # lines end in \n alone (splitlines also cuts at \x85)
    if proc.returncode != 0 or not lines or lines[-1] != f"done {len(arts)}":
        raise SystemExit(f"check_artifacts.py under {command[0]} failed: {proc.stderr.strip()[-300:]}")
    out = []
    for line in lines[:-1]:
        word, _, rest = line.partition(" ")
        if word == "accepted":
            word = "accepted" if _safe(*(float(v) for v in rest.split())) else "false accept"
        out.append(word)
    return out


def _artifact_rows(section: str, got: list[str], control: list[str], seconds: float) -> list[Row]:
    rows = [Row(section, "artifacts (CRC-valid)", len(got), len(control))]
    for measure, verdict in (
        ("refused with a sentence", "refused"),
        ("accepted, and runs", "accepted"),
        ("false accepts (accepted, then no usable fix)", "false accept"),
        ("crashes", "crash"),
    ):
        rows.append(Row(section, measure, got.count(verdict), control.count(verdict)))
    return [*rows, Row(section, "seconds", round(seconds, 1), None)]


def artifacts(args) -> list[Row]:
    """Mutated CRC-valid artifacts (tests/artifact_cases.py) through the host's parser and the node's loader
    under each unix port; the control is the unmutated artifacts, as many times. Also the curated set."""
    import artifact_cases as ac

    rng = random.Random(args.seed)
    goods = [ac.base_artifact(0), ac.base_artifact(1, cells=6)]  # a position head and a cells head
    arts = [a for g in goods for a in ac.mutated(g, rng, args.artifacts // 2)]
    clean = [goods[k % 2] for k in range(len(arts))]
    curated = [d for _, d, _ in ac.malformed(goods[0])]
    t0 = time.perf_counter()
    host = [_judge_host(a) for a in arts]
    section = "artifacts (host, CPython)"
    rows = _artifact_rows(section, host, [_judge_host(a) for a in clean], time.perf_counter() - t0)
    got = [_judge_host(a) for a in curated]
    rows.append(Row(section, "curated malformed refused", got.count("refused"), len(curated)))
    checks, mlpq.validate = mlpq.validate, lambda m, profile=None: None  # what the parser alone lets by
    try:
        bare = [_judge_host(a) for a in arts + curated]
    finally:
        mlpq.validate = checks
    for measure, verdict in (("false accepts", "false accept"), ("crashes", "crash")):
        rows.append(Row(section, f"{measure} without the validation (mlpqcheck)", bare.count(verdict), None))
    some = slice(0, args.mpy_artifacts // 2)  # as many of each head
    mine = arts[some] + arts[len(arts) // 2 :][some]
    theirs = host[some] + host[len(arts) // 2 :][some]
    for name, command in ports():
        section = f"artifacts (node loader, {name})"
        t0 = time.perf_counter()
        node = _judge_node(command, mine)
        seconds = time.perf_counter() - t0
        rows += _artifact_rows(section, node, _judge_node(command, clean[: len(mine)]), seconds)
        same = sum(1 for a, b in zip(node, theirs, strict=True) if (a == "refused") == (b == "refused"))
        rows.append(Row(section, "the host's verdict (refused or not)", same, len(node)))
        got = _judge_node(command, curated)
        rows.append(Row(section, "curated malformed refused", got.count("refused"), len(curated)))
    return rows


# -------------------------------------------------------------------------------------- bad inputs


def bad_inputs(args) -> list[Row]:
    """The host's bad-input table (tests/bad_inputs.py, its CASES and its run_case), case by case."""
    try:
        import bad_inputs as table  # type: ignore[import-not-found]
    except ImportError:
        return [Row("bad inputs", "not run", "tests/bad_inputs.py (the host's bad-input table) is absent")]
    return table.bench_rows(Row)


# ----------------------------------------------------------------------------------------- beacons

BEACON_KEY = "5a" * 32
BEACON_COST_N = 250  # beacons per timed run: 1000 signed ones do not fit the 32-bit port's 110 KB with room


def _mpy(command: list[str], script: str, *args: str) -> dict[str, str]:
    """Run tests/mpy/<script> under a port on the firmware's lib; its `name value...` lines as a dict."""
    lib = str(ROOT / "firmware" / "lib")  # MICROPYPATH for the ports, PYTHONPATH for CPython
    env = dict(os.environ, MICROPYPATH=lib, PYTHONPATH=lib)
    proc = subprocess.run([*command, str(MPY / script), *args], env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"{script} under {command[0]} failed: {proc.stderr.strip()[-300:]}")
    return {ln.split(" ", 1)[0]: ln.split(" ", 1)[1] for ln in proc.stdout.splitlines() if " " in ln}


_COST_PAIRS = (  # (measure, operation, its control) of tests/mpy/beacon_cost.py
    ("sign (anchor) vs unsigned", "pack_signed", "pack"),
    ("check a signed beacon vs no key", "accept_signed", "accept_open"),
    ("refuse a replay vs no key", "accept_replay", "accept_open"),
    ("refuse a forgery vs no key", "accept_forged", "accept_open"),
)


def beacon_cost(args) -> list[Row]:
    """Signing (anchor) and checking (node) a beacon, in us per beacon, under CPython and each unix port
    (tests/mpy/beacon_cost.py), against the unsigned beacon and the site without a key as controls; the
    ESP32 figure is an estimate: the 32-bit port's times the profile's cpu_slowdown."""
    rows = []
    slow = boardprofile.get()["cpu_slowdown"]
    runs = [("CPython", [sys.executable])] + ports()
    for name, command in runs:
        got = _mpy(command, "beacon_cost.py", str(BEACON_COST_N))
        if got.get("counts") != "ok":
            raise SystemExit(f"beacon_cost.py under {name}: the gate miscounted ({got.get('counts')})")
        t = {k: float(v) for k, v in got.items() if k != "counts"}
        scales = [(name, 1.0)]
        if "32-bit" in name:
            scales.append((f"ESP32 estimate: {name} x {slow}", float(slow)))
        for label, k in scales:
            sec = f"beacon cost, us ({label})"
            rows += [Row(sec, m, round(k * t[a], 1), round(k * t[b], 1)) for m, a, b in _COST_PAIRS]
    return rows


def beacons_forged(args) -> list[Row]:
    """A rogue's replayed, forged and unsigned beacons among five anchors' (tests/mpy/beacon_attack.py,
    args.beacon_seconds of beacons at full speed) through the node's gate under each port: accepted with the
    site key, and with none (the control); anchor 1's mean RSSI against the clean run's."""
    import re

    rows = []
    for name, command in ports():
        signed = _mpy(command, "beacon_attack.py", BEACON_KEY, str(args.beacon_seconds))
        open_ = _mpy(command, "beacon_attack.py", "none", str(args.beacon_seconds))
        sent, acc = map(int, re.findall(r"\d+", signed["rogue"]))
        _, acc_open = map(int, re.findall(r"\d+", open_["rogue"]))
        mean = re.compile(r"attacked (\S+) clean (\S+)")
        att, clean = mean.search(signed["anchor"]).groups()
        att_open, _ = mean.search(open_["anchor"]).groups()
        sec = f"beacons forged ({name})"
        rows += [
            Row(sec, "rogue beacons sent", sent),
            Row(sec, "accepted: site key vs no key", acc, acc_open),
            Row(sec, "anchor 1 mean dBm, site key vs clean", float(att), float(clean)),
            Row(sec, "anchor 1 mean dBm, no key vs clean", float(att_open), float(clean)),
            Row(sec, "anchors' beacons as the clean run's", signed["genuine"].split()[-1]),
        ]
    return rows


def node_faults(args) -> list[Row]:
    """Faults injected, node restarts and fixes lost on a positioning node (tools/bench_faults.py)."""
    import bench_faults

    return [Row(*r) for r in bench_faults.node_faults(args.fault_seconds)]


# -------------------------------------------------------------------------------------------- table

# One entry per section: (name for --only, function). Add a section with one line here and its function
# above it; the function returns Rows (measure on hostile input, and on clean input as the control).
SECTIONS = [
    ("frames-host", frames_host),
    ("frames-firmware", frames_firmware),
    ("artifacts", artifacts),
    ("node-faults", node_faults),
    ("beacon-cost", beacon_cost),
    ("beacons-forged", beacons_forged),
    ("bad-inputs", bad_inputs),
]


def _ratio(value, control) -> str:
    if isinstance(value, (int, float)) and isinstance(control, (int, float)) and control:
        return f"{value / control:.2f}"
    return ""


def print_table(rows: list[Row]) -> None:
    cols = ("section", "measure", "hostile", "control", "ratio")
    cells = [
        (
            r.section,
            r.measure,
            str(r.value),
            "" if r.control is None else str(r.control),
            _ratio(r.value, r.control),
        )
        for r in rows
    ]
    width = [max(len(c[i]) for c in [cols, *cells]) for i in range(len(cols))]
    for k, c in enumerate([cols, *cells]):
        print("| " + " | ".join(x.ljust(w) for x, w in zip(c, width, strict=True)) + " |")
        if k == 0:
            print("|" + "|".join("-" * (w + 2) for w in width) + "|")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n")[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--streams", type=int, default=50000, help="fuzzed streams through the host's Deframer")
    ap.add_argument("--mpy-streams", type=int, default=5000, help="fuzzed streams under MicroPython")
    ap.add_argument("--artifacts", type=int, default=4000, help="mutated artifacts through the host's parser")
    ap.add_argument("--mpy-artifacts", type=int, default=1000, help="of them, through the node's loader")
    ap.add_argument(
        "--beacon-seconds", type=int, default=20, help="seconds of beacons (800 rogue ones a second) per port"
    )
    ap.add_argument("--fault-seconds", type=float, default=20, help="wall seconds of each node-faults run")
    ap.add_argument(
        "--only", default="", help="comma-separated sections: " + ",".join(n for n, _ in SECTIONS)
    )
    args = ap.parse_args(argv)
    only = {s for s in args.only.split(",") if s}
    unknown = only - {n for n, _ in SECTIONS}
    if unknown:
        ap.error(f"unknown section(s): {', '.join(sorted(unknown))}")
    rows: list[Row] = []
    for name, fn in SECTIONS:
        if not only or name in only:
            rows += fn(args)
    print(f"seed {args.seed}; hostile = fuzzed or malformed input, control = clean input of the same size")
    print_table(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
