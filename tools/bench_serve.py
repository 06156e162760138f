#!/usr/bin/env python3
"""`magfuse serve` under load: simulated nodes at 5 Hz each through a real Mosquitto on loopback.

Rows (one run each, in this process, the same model and broker settings):
  N nodes      N simulated robots of the room (magfuse.sim.fleet, world seed 0, random walks round the
               furniture at 0.4 m/s) publishing their nodes' FINGERPRINT frames at --rate Hz each for --seconds, answered by one worker (`magfuse serve
               run` in a process of its own, an mlp-lm bundle trained here on the simulated room's grid)
  2 workers    50 nodes split between two workers on one shared subscription ($share/bench/...)
Columns: positions/s answered; lost (published, never answered) and answered twice; latency from publishing
a fingerprint to its node receiving the position, p50 and p99; CPU per position of the worker(s) and of the
broker (from /proc, over the measured window); and the ratios of p99 and worker CPU per position to the
1-node run's: how they grow with the nodes. Goal: 50 nodes at 5 Hz with p99 under 100 ms on 2 cores.

Bounded: every run lasts --seconds (then waits at most 5 s for the last answers); loopback only
(127.0.0.1); the broker and the workers are stopped at the end. Usage:
  python tools/bench_serve.py [--seconds 10] [--nodes 1,10,50] [--rate 5]
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from magfuse.learn.bundle import save_bundle
from magfuse.learn.dataset import Dataset
from magfuse.learn.registry import Sweep
from magfuse.learn.splits import make_splits
from magfuse.serve.broker import SERVICE_USER, Broker, site_users
from magfuse.serve.node import NodeClient
from magfuse.sim import World, load_scenario
from magfuse.sim.fleet import Fleet
from magfuse.train import train

SITE = "bench"
TICK_S = os.sysconf("SC_CLK_TCK")


def cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process so far (/proc/PID/stat)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK_S


class Worker:
    """`magfuse serve run` in its own process; ready when it says it is serving."""

    def __init__(self, broker: Broker, model: Path, pwfile: Path, name: str, group: str | None):
        cmd = [sys.executable, "-m", "magfuse", "serve", "run", "--broker", f"{broker.host}:{broker.port}"]
        cmd += ["--site", SITE, "--password-file", str(pwfile), "--model", str(model), "--worker", name]
        cmd += ["--group", group] if group else []
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert self.proc.stdout is not None and self.proc.stderr is not None
        line = self.proc.stdout.readline()
        if not line.startswith("serving"):
            raise RuntimeError(f"worker {name} did not start: {line!r} {self.proc.stderr.read()}")

    def stop(self) -> dict:
        self.proc.send_signal(signal.SIGINT)
        out, _ = self.proc.communicate(timeout=20)
        return json.loads(out.strip().splitlines()[-1])


def run(broker: Broker, model: Path, pwfile: Path, n: int, rate: float, seconds: float, workers: int) -> dict:
    ws = [
        Worker(broker, model, pwfile, f"w{i + 1}", "bench" if workers > 1 else None) for i in range(workers)
    ]
    fleet = Fleet(load_scenario("room"), n, seed=0, duration_s=seconds + 1.0)
    names = [f"node-{i + 1}" for i in range(n)]
    sent_at: dict[tuple[str, int], float] = {}
    got: dict[tuple[str, int], list[float]] = {}
    lock = threading.Lock()

    def answer(pos: dict) -> None:
        t = time.perf_counter()
        with lock:
            got.setdefault((pos["node"], pos["point_seq"]), []).append(t)

    nodes = [
        NodeClient(broker.host, broker.port, m, broker.users[m], SITE, on_position=answer) for m in names
    ]
    for node in nodes:
        node.start()
    cpu0 = [cpu_s(w.proc.pid) for w in ws] + [cpu_s(broker.proc.pid)]  # type: ignore[union-attr]
    t0, k = time.perf_counter(), 0
    while k / rate < seconds:
        fps = fleet.fingerprints(k / rate)
        for node, fp in zip(nodes, fps, strict=True):
            sent_at[(node.node, fp["point_seq"])] = time.perf_counter()
            node.send(fp)
        k += 1
        time.sleep(max(0.0, t0 + k / rate - time.perf_counter()))
    deadline = time.perf_counter() + 5.0
    while time.perf_counter() < deadline:
        with lock:
            if len(got) >= len(sent_at):
                break
        time.sleep(0.05)
    window = time.perf_counter() - t0
    cpu1 = [cpu_s(w.proc.pid) for w in ws] + [cpu_s(broker.proc.pid)]  # type: ignore[union-attr]
    for node in nodes:
        node.stop()
    stats = [w.stop() for w in ws]
    with lock:
        answered = dict(got)
    lat = np.array([(ts[0] - sent_at[key]) * 1000 for key, ts in answered.items() if key in sent_at])
    n_pos = sum(len(ts) for ts in answered.values())
    return {
        "nodes": n,
        "workers": workers,
        "sent": len(sent_at),
        "pos_per_s": n_pos / window,
        "lost": len(set(sent_at) - set(answered)),
        "twice": sum(len(ts) - 1 for ts in answered.values()),
        "p50": float(np.percentile(lat, 50)) if len(lat) else float("nan"),
        "p99": float(np.percentile(lat, 99)) if len(lat) else float("nan"),
        "worker_ms": 1000 * sum(b - a for a, b in zip(cpu0[:-1], cpu1[:-1], strict=True)) / max(1, n_pos),
        "broker_ms": 1000 * (cpu1[-1] - cpu0[-1]) / max(1, n_pos),
        "split": [sum(s["answered"].values()) for s in stats],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=10.0, help="how long each run publishes (default 10)")
    ap.add_argument("--nodes", default="1,10,50", help="node counts to run, comma list (default 1,10,50)")
    ap.add_argument("--rate", type=float, default=5.0, help="fingerprints per second per node (default 5)")
    args = ap.parse_args()
    counts = [int(c) for c in args.nodes.split(",")]
    scn = load_scenario("room")
    d = Dataset.from_sim(World(scn, 0).paper_survey())
    plan = make_splits("all-grid", d.kind, d.xy, d.location, d.split, 0)
    trained = train(d, "rssi+bxbybz", "mlp-lm", plan, 0, Sweep((10,), 2, n_jobs=1))
    names = [f"node-{i + 1}" for i in range(max(max(counts), 50))]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        model = tmp / "model.json"
        save_bundle(model, trained.bundle)
        users = site_users(SITE, names)
        pwfile = tmp / "serve.pw"
        pwfile.write_text(users[SERVICE_USER])
        with Broker(tmp / "broker", SITE, users) as broker:
            for n in counts:
                rows.append(run(broker, model, pwfile, n, args.rate, args.seconds, 1))
            rows.append(run(broker, model, pwfile, 50, args.rate, args.seconds, 2))
    base = rows[0]
    print(
        f"magfuse serve through Mosquitto on 127.0.0.1: room fleet (world seed 0), {args.rate:g} Hz per node, "
        f"{args.seconds:g} s per run, model mlp-lm (rssi+bxbybz, hidden 10)\n"
    )
    head = (
        f"{'run':14} {'sent':>6} {'pos/s':>7} {'lost':>5} {'twice':>5} {'p50 ms':>7} {'p99 ms':>7} "
        f"{'worker ms/pos':>13} {'broker ms/pos':>13} {'p99 ratio':>9} {'cpu ratio':>9}  split"
    )
    print(head)
    for r in rows:
        label = f"{r['nodes']} nodes" + (f", {r['workers']} wkr" if r["workers"] > 1 else "")
        print(
            f"{label:14} {r['sent']:6d} {r['pos_per_s']:7.1f} {r['lost']:5d} {r['twice']:5d} {r['p50']:7.1f} "
            f"{r['p99']:7.1f} {r['worker_ms']:13.3f} {r['broker_ms']:13.3f} {r['p99'] / base['p99']:9.2f} "
            f"{r['worker_ms'] / base['worker_ms']:9.2f}  {'/'.join(str(s) for s in r['split'])}"
        )
    print(f"\nratios: against the {base['nodes']}-node run above (same process, same broker)")


if __name__ == "__main__":
    main()
