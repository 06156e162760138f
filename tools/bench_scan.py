#!/usr/bin/env python3
"""What scan mode costs a stop-and-go survey: the same plan collected without and with --scan, side by side.

Both runs go through the real firmware under the unix port on a pty, in the simulated one-floor office
(world seed 0, one board, the same plan; a survey each), timed in this process:
  sample       magfuse collect: a FINGERPRINT per point (the baseline)
  sample+scan  magfuse collect --scan: the FINGERPRINT and a SCAN per point, stored in one transaction
Columns: the board's time per point on its virtual clock (SAMPLE: the FINGERPRINT's t_ms, which waits up
to the 3 s timeout where an anchor is out of reach; SCAN: the SCAN's t_ms; their sum), the host's wall time
per point, the access points a scan reported, and the board's and the host's time against the baseline.
Usage: python tools/bench_scan.py [--points 30]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from magfuse.collect import collect
from magfuse.plan import grid_plan, write_plan
from magfuse.sim import load_scenario
from magfuse.sim.boardsim import SimBoard
from magfuse.store import Store


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--points", type=int, default=30)
    args = ap.parse_args()
    scn = load_scenario("office")
    points = grid_plan(scn)[:: max(1, len(grid_plan(scn)) // args.points)][: args.points]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        write_plan(tmp / "plan.csv", points)
        with SimBoard(scn, seed=0) as board:
            for mode, scan in (("sample", False), ("sample+scan", True)):
                db = tmp / f"{mode}.sqlite"
                t0 = time.perf_counter()
                s = collect(
                    board.port, tmp / "plan.csv", db, mode, board.robot_url, progress=False, scan=scan
                )
                wall = (time.perf_counter() - t0) / s.collected
                sample_s = float(np.mean(s.board_ms)) / 1000
                scan_s, aps = 0.0, float("nan")
                if scan:
                    with Store.open(db, create=False) as st:
                        t = st.load_scans(mode)
                    scan_s = float(np.mean(t.t_ms)) / 1000
                    aps = float(np.mean((~np.isnan(t.rssi)).sum(axis=1)))
                rows.append((mode, s.collected, sample_s, scan_s, wall, aps))
    base = rows[0]
    print(f"scan mode, office (24 APs, 4 anchors), {base[1]} points, world seed 0, SAMPLE timeout 3 s")
    head = (
        "mode",
        "points",
        "SAMPLE s",
        "SCAN s",
        "board s/pt",
        "x base",
        "host ms/pt",
        "x base",
        "APs/scan",
    )
    print(f"{head[0]:<12} " + " ".join(f"{h:>10}" for h in head[1:]))
    for mode, n, sample_s, scan_s, wall, aps in rows:
        total, base_total = sample_s + scan_s, base[2] + base[3]
        print(
            f"{mode:<12} {n:>10} {sample_s:>10.3f} {scan_s:>10.3f} {total:>10.3f} {total / base_total:>10.2f} "
            f"{wall * 1000:>10.0f} {wall / base[4]:>10.2f} {aps:>10.1f}"
        )


if __name__ == "__main__":
    main()
