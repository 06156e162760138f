"""`magfuse serve fleet`: a simulated fleet through a real Mosquitto, the service and the live map.

    magfuse serve fleet --scenario room --nodes 5 --rate 2 --duration 20 --out out/fleet

    a survey of the scenario (the world simulator) -> a model fitted on its grid (K-ELM, like paper 004)
    -> a Mosquitto of its own on a free loopback port, one user per node (magfuse.serve.broker)
    -> the service (magfuse.serve.service) and the live map (magfuse.serve.web)
    -> N simulated robots (magfuse.sim.fleet: random walks round the furniture) publishing their nodes'
       fingerprints at the rate given
    -> a screenshot of the live map in headless Chromium (out/.../live-map.png) and the error per node

This module composes the simulated world with the app (like magfuse.demo), so it lives outside both.
"""

from __future__ import annotations

import argparse
import threading
import time
from pathlib import Path

from magfuse.serve.broker import MAP_USER, SERVICE_USER, Broker, site_users

SITE = "demo"


def node_names(n: int) -> list[str]:
    return [f"robot-{i + 1}" for i in range(n)]


def register(verbs) -> None:
    p = verbs.add_parser(
        "fleet",
        help="the fleet demo: simulated robots through Mosquitto, the service and the live map",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Example:\n  magfuse serve fleet --scenario room --nodes 5 --out out/fleet",
    )
    p.add_argument("--scenario", default="room", help="room, lab, or a scenario .toml file (default room)")
    p.add_argument("--nodes", type=int, default=5, help="simulated robots (default 5)")
    p.add_argument("--rate", type=float, default=2.0, help="fingerprints per second per node (default 2)")
    p.add_argument("--duration", type=float, default=15.0, help="seconds the fleet drives (default 15)")
    p.add_argument("--method", default="kelm", help="the registry method fitted on the survey (default kelm)")
    p.add_argument("--seed", type=int, default=0, help="world seed (default 0)")
    p.add_argument("--out", required=True, type=Path, help="folder for the screenshot and the broker's files")
    p.set_defaults(func=_fleet)


class FleetRun:
    """A fleet of simulated nodes publishing through a broker; truth kept per (node, point_seq)."""

    def __init__(self, fleet, broker: Broker, site: str, rate_hz: float, names=None):
        self.fleet, self.rate = fleet, rate_hz
        self.names = list(names or node_names(fleet.n))
        self.truth: dict[tuple[str, int], tuple[float, float]] = {}
        self.answers: dict[tuple[str, int], dict] = {}
        self._lock = threading.Lock()
        from magfuse.serve.node import NodeClient

        self.nodes = [
            NodeClient(broker.host, broker.port, n, broker.users[n], site, on_position=self._answer)
            for n in self.names
        ]

    def _answer(self, pos: dict) -> None:
        with self._lock:
            self.answers[(pos["node"], pos["point_seq"])] = pos

    def drive(self, duration_s: float, stop: threading.Event | None = None) -> int:
        """Publish every node's fingerprint at the rate for duration_s (fleet time = wall time)."""
        for n in self.nodes:
            n.start()
        t0, k, sent = time.monotonic(), 0, 0
        while k / self.rate < duration_s and not (stop is not None and stop.is_set()):
            t = k / self.rate
            xy = self.fleet.positions(t)
            for i, fp in enumerate(self.fleet.fingerprints(t)):
                self.truth[(self.names[i], fp["point_seq"])] = (float(xy[i, 0]), float(xy[i, 1]))
                self.nodes[i].send(fp)
                sent += 1
            k += 1
            time.sleep(max(0.0, t0 + k / self.rate - time.monotonic()))
        return sent

    def errors(self) -> dict[str, float]:
        """Mean error (m) of the answers per node, against where that node's robot was."""
        import numpy as np

        with self._lock:
            got = dict(self.answers)
        out = {}
        for name in self.names:
            e = [
                np.hypot(p["x"] - self.truth[k][0], p["y"] - self.truth[k][1])
                for k, p in got.items()
                if k[0] == name
            ]
            out[name] = float(np.mean(e)) if e else float("nan")
        return out

    def stop(self) -> None:
        for n in self.nodes:
            n.stop()


def _fleet(args) -> int:
    from magfuse.learn.dataset import Dataset
    from magfuse.serve.browser import map_page
    from magfuse.serve.positioner import Positioner
    from magfuse.serve.service import Service
    from magfuse.serve.web import MapServer, Tracks, scenario_layer, survey_layer
    from magfuse.sim import World, load_scenario
    from magfuse.sim.fleet import Fleet

    scn = load_scenario(args.scenario)
    args.out.mkdir(parents=True, exist_ok=True)
    d = Dataset.from_sim(World(scn, args.seed).paper_survey())
    positioner = Positioner.fit(d, "rssi+bxbybz", args.method, args.seed)
    print(f"{scn.name}: {args.method} fitted on {int((d.kind == 'grid').sum())} simulated survey points")
    fleet = Fleet(scn, args.nodes, args.seed, duration_s=args.duration + 1.0)
    users = site_users(SITE, node_names(args.nodes))
    with Broker(args.out / "broker", SITE, users) as broker:
        print(f"  mosquitto on {broker.host}:{broker.port}, {len(users)} users")
        svc = Service(broker.host, broker.port, SERVICE_USER, users[SERVICE_USER], SITE, positioner).start()
        tracks = Tracks(broker.host, broker.port, MAP_USER, users[MAP_USER], SITE).start()
        run = FleetRun(fleet, broker, SITE, args.rate)
        try:
            with MapServer(tracks, {**scenario_layer(scn), **survey_layer(d)}) as web:
                print(f"  live map on {web.url}")
                with map_page(web.url) as page:
                    sent = run.drive(args.duration)
                    time.sleep(0.5)
                    page.wait_for_function(f"window.magfuse.received >= {max(1, sent // 2)}")
                    shot = args.out / "live-map.png"
                    page.screenshot(path=str(shot))
        finally:
            run.stop()
            tracks.stop()
            svc.stop()
    st = svc.stats()
    errs = run.errors()
    print(
        f"  {sent} fingerprints published, {sum(st['answered'].values())} answered, "
        f"{sum(st['refused'].values())} refused"
    )
    print("  mean error per node: " + ", ".join(f"{n} {100 * e:.0f} cm" for n, e in errs.items()))
    print(f"  screenshot of the live map: {shot}")
    return 0
