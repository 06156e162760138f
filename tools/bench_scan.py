#!/usr/bin/env python3
"""What scan mode costs a stop-and-go survey: the same plan collected without and with --scan and with
--scan-only, side by side.

Every run goes through the real firmware under the unix port on a pty in the simulated one-floor office
(24 APs, world seed 0, one board per site, the same plan; a survey each), timed in this process, at two
sites:
  anchors      the office's 4 ESP-NOW anchors, the node configured for them
  no anchors   a building without anchors: the node configured for anchors 201..204, which are not there
               (a node always has 1..20 anchors configured, boardcfg), so every SAMPLE waits out its timeout
and in three modes:
  sample       magfuse collect: a FINGERPRINT per point (the baseline)
  sample+scan  magfuse collect --scan: the FINGERPRINT and a SCAN per point, stored in one transaction
  scan-only    magfuse collect --scan-only: a SCAN per point and no SAMPLE (a building without anchors)
Columns: the node's own times per point (SAMPLE: the FINGERPRINT's t_ms, which waits up to the 3 s timeout
where an anchor is out of reach; SCAN: the SCAN's t_ms), the board's clock per point (the world's board time
over the survey divided by its points: the robot's 1 s move between points, the SAMPLE, the SCAN), the
host's wall time per point, the access points a scan reported, and the board's and the host's time against
the site's baseline. In the simulator the robot's move ends at the board's first call to the world after
it: a SAMPLE's drain takes it before its clock starts, but a --scan-only point's SCAN is the first call, so
its SCAN s holds the move's 1 s (a real robot has arrived before the host sends the SCAN); the board clock
column holds the move in every row alike.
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

MODES = (("sample", False, False), ("sample+scan", True, False), ("scan-only", True, True))
SITES = (("anchors", None), ("no anchors", [201, 202, 203, 204]))  # (site, the node's anchors)
HEAD = ("mode", "points", "SAMPLE s", "SCAN s", "board s/pt", "x base", "host ms/pt", "x base", "APs/scan")


def site_rows(anchors: list[int] | None, plan: Path, tmp: Path) -> list[tuple]:
    """One survey per mode: (mode, points, SAMPLE s, SCAN s, board clock s, host s, APs) each."""
    config = {"anchors": anchors} if anchors is not None else None
    rows = []
    with SimBoard("office", seed=0, config=config) as board:
        for mode, scan, only in MODES:
            db = tmp / f"{len(rows)}-{anchors is None}.sqlite"
            t0, clock0 = time.perf_counter(), board.server.board_ms
            s = collect(
                board.port,
                plan,
                db,
                mode,
                board.robot_url,
                progress=False,
                scan=scan,
                scan_only=only,
            )
            wall = (time.perf_counter() - t0) / s.collected
            clock = (board.server.board_ms - clock0) / 1000 / s.collected
            sample_s = float(np.mean(s.board_ms)) / 1000 if s.board_ms else 0.0
            scan_s, aps = 0.0, float("nan")
            if scan:
                with Store.open(db, create=False) as st:
                    t = st.load_scans(mode)
                scan_s = float(np.mean(t.t_ms)) / 1000
                aps = float(np.mean((~np.isnan(t.rssi)).sum(axis=1)))
            rows.append((mode, s.collected, sample_s, scan_s, clock, wall, aps))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--points", type=int, default=30)
    args = ap.parse_args()
    grid = grid_plan(load_scenario("office"))
    with tempfile.TemporaryDirectory() as tmp:
        plan = Path(tmp) / "plan.csv"
        write_plan(plan, grid[:: max(1, len(grid) // args.points)][: args.points])
        for site, anchors in SITES:
            rows = site_rows(anchors, plan, Path(tmp))
            base = rows[0]
            print(f"\nscan mode, office, {site}, {base[1]} points, world seed 0, SAMPLE timeout 3 s")
            print(f"{HEAD[0]:<12} " + " ".join(f"{h:>10}" for h in HEAD[1:]))
            for mode, n, sample_s, scan_s, clock, wall, aps in rows:
                print(
                    f"{mode:<12} {n:>10} {sample_s:>10.3f} {scan_s:>10.3f} {clock:>10.3f} "
                    f"{clock / base[4]:>10.2f} {wall * 1000:>10.0f} {wall / base[5]:>10.2f} {aps:>10.1f}"
                )


if __name__ == "__main__":
    main()
