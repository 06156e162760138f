"""A real Mosquitto for the serve tests: its own config and users, on a free loopback port, stopped after.

    def test_x(site_broker): ...       # a Broker (magfuse.serve.broker) of SITE with NODES, for the module
    positioner()                       # a K-NN model of the simulated room, fitted once per session

Skips where mosquitto (or for the page, chromium) is absent, and fails under CI=true (conftest.require_system).
"""

from __future__ import annotations

import shutil
import time
from functools import cache

import pytest
from conftest import require_system

SITE = "t"
NODES = ("n1", "n2", "n3")


def require_mosquitto() -> None:
    found = shutil.which("mosquitto") or shutil.which("mosquitto", path="/usr/sbin")
    require_system("mosquitto", bool(found), "apt-get install mosquitto")


def require_chromium() -> None:
    require_system("chromium", bool(shutil.which("chromium")), "apt-get install chromium")


@pytest.fixture(scope="module")
def site_broker(tmp_path_factory):
    require_mosquitto()
    from magfuse.serve.broker import Broker, site_users

    users = site_users(SITE, NODES)
    with Broker(tmp_path_factory.mktemp("broker"), SITE, users) as b:
        yield b


@cache
def positioner():
    """wknn on the simulated room's grid (world seed 0), rssi+bxbybz: quick to fit, deterministic."""
    from magfuse.learn.dataset import Dataset
    from magfuse.serve.positioner import Positioner
    from magfuse.sim import World, load_scenario

    d = Dataset.from_sim(World(load_scenario("room"), 0).paper_survey())
    return Positioner.fit(d, "rssi+bxbybz", "wknn")


def wait_for(cond, timeout_s: float = 10.0, what: str = "the condition") -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.02)
