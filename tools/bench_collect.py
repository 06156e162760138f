#!/usr/bin/env python3
"""Cost of collecting a survey: host decode + store per point, and the simulated board's time per point.

Rows:
  decode  wire.Deframer on FINGERPRINT frames of the lab (5 anchors x 10 samples, 10 magnetometer samples)
  store   Store.add_point, one WAL transaction per point (a committed point survives kill -9)
  e2e     magfuse collect through the real firmware under the unix port on a pty (lab, world seed 0):
          wall time per point on the host, and the board's own sampling time per point (virtual clock)
The ratio column compares each host cost with the board's sampling time per point: below 1 the host keeps up
with a real board. Usage: python tools/bench_collect.py [--points 100]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from magfuse.collect import collect
from magfuse.fw import wire
from magfuse.link import BoardLink
from magfuse.plan import grid_plan, write_plan
from magfuse.records import from_fingerprint
from magfuse.sim import load_scenario
from magfuse.sim.boardsim import SimBoard
from magfuse.store import Store


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--points", type=int, default=100)
    args = ap.parse_args()
    scn = load_scenario("lab")
    points = grid_plan(scn)[: args.points]
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        write_plan(tmp / "plan.csv", points)
        with SimBoard(scn, seed=0) as board:
            with BoardLink(board.port) as link:  # a handful of real fingerprints to decode and store
                link.hello()
                fps = [link.sample(i) for i in range(20)]
            t0 = time.perf_counter()
            summary = collect(
                board.port,
                tmp / "plan.csv",
                tmp / "e2e.sqlite",
                "lab",
                board.robot_url,
                scenario=scn,
                progress=False,
            )
            e2e_s = (time.perf_counter() - t0) / summary.collected
        board_s = sum(summary.board_ms) / len(summary.board_ms) / 1000

        frames = [wire.encode(wire.FINGERPRINT, i & 0xFFFF, fps[i % len(fps)]) for i in range(2000)]
        stream = b"".join(frames)
        d = wire.Deframer()
        t0 = time.perf_counter()
        got = d.feed(stream)
        decode_s = (time.perf_counter() - t0) / len(got)

        with Store.open(tmp / "store.sqlite") as st:
            sid = st.create_or_resume_survey("bench", "0" * 64, scn.anchors)
            n = 300
            t0 = time.perf_counter()
            for i in range(n):
                p = points[i % len(points)]
                st.add_point(sid, from_fingerprint(fps[i % len(fps)], i, "grid", p.x, p.y))
            store_s = (time.perf_counter() - t0) / n

    print(f"Collect cost per point (lab, world seed 0, {summary.collected} points end to end)\n")
    print(f"{'step':8} {'per point':>12} {'vs board sampling':>18}")
    for name, s in (("decode", decode_s), ("store", store_s), ("e2e", e2e_s)):
        print(f"{name:8} {s * 1000:9.3f} ms {s / board_s:18.4f}")
    print(f"{'board':8} {board_s * 1000:9.1f} ms {'1.0000':>18}  (simulated sampling time per point)")
    print(
        f"\nframe bytes: {len(stream) / len(frames):.0f} per FINGERPRINT; corrupt frames: {summary.frames_bad}"
    )


if __name__ == "__main__":
    main()
