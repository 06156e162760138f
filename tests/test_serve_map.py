"""The live map of `magfuse serve` in a real headless Chromium (the system's, driven by Playwright): the page
loads its layers, the simulated fleet's positions arrive by server-sent events and move, a screenshot is
written."""

from __future__ import annotations

import json
import threading
import urllib.request

from mqtt_helpers import NODES, SITE, positioner, require_chromium, site_broker  # noqa: F401

from magfuse.serve.broker import MAP_USER, SERVICE_USER
from magfuse.serve.demo import FleetRun
from magfuse.serve.service import Service
from magfuse.serve.web import MapServer, Tracks, scenario_layer, survey_layer
from magfuse.sim import load_scenario
from magfuse.sim.fleet import Fleet

LATEST = "Object.fromEntries(Object.entries(window.magfuse.tracks).map(([n, t]) => [n, t[t.length - 1]]))"


def test_the_live_map_shows_the_fleet_moving_in_headless_chromium(site_broker, tmp_path):  # noqa: F811
    require_chromium()
    from magfuse.learn.dataset import Dataset
    from magfuse.serve.browser import map_page
    from magfuse.sim import World

    b, scn = site_broker, load_scenario("room")
    d = Dataset.from_sim(World(scn, 0).paper_survey())
    layers = {**scenario_layer(scn), **survey_layer(d)}
    svc = Service(b.host, b.port, SERVICE_USER, b.users[SERVICE_USER], SITE, positioner()).start()
    tracks = Tracks(b.host, b.port, MAP_USER, b.users[MAP_USER], SITE).start()
    run = FleetRun(Fleet(scn, len(NODES), seed=3, speed_m_s=0.8, duration_s=20.0), b, SITE, 5.0, names=NODES)
    stop = threading.Event()
    driver = threading.Thread(target=run.drive, args=(20.0, stop))
    try:
        with MapServer(tracks, layers) as web:
            state = json.loads(urllib.request.urlopen(web.url + "state.json", timeout=5).read())
            assert len(state["coverage"]) == len(d.xy) and set(state["heatmaps"]) == {"1", "2", "3", "4", "5"}
            with map_page(web.url) as page:
                assert page.evaluate("window.magfuse.layers.width") == scn.width_m
                driver.start()
                page.wait_for_function(f"Object.keys(window.magfuse.tracks).length === {len(NODES)}")
                page.wait_for_function("window.magfuse.received >= 9")
                first = page.evaluate(LATEST)
                page.wait_for_function("window.magfuse.received >= 30")
                later = page.evaluate(LATEST)
                page.screenshot(path=str(tmp_path / "live-map.png"))
                status = page.inner_text("#status")
                page.select_option("#layer", "1")  # anchor 1's RSSI at the surveyed points
                page.screenshot(path=str(tmp_path / "live-map-anchor1.png"))
    finally:
        stop.set()
        if driver.is_alive():
            driver.join()
        run.stop()
        tracks.stop()
        svc.stop()
    assert set(first) == set(later) == set(NODES)
    served = tracks.snapshot()
    for n in NODES:
        assert later[n]["point_seq"] > first[n]["point_seq"]
        moved = abs(later[n]["track"]["x"] - first[n]["track"]["x"]) + abs(
            later[n]["track"]["y"] - first[n]["track"]["y"]
        )
        assert moved > 0.05, f"{n} did not move on the page"
        assert later[n] in served[n]  # what the page shows is what the broker carried for that node
    assert "3 nodes" in status
    png = (tmp_path / "live-map.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    assert (tmp_path / "live-map-anchor1.png").read_bytes() != png  # the heatmap layer drew something else
