"""The node tier: a mobile node checked over its serial link with the host API alone (docs/testing.md).

The same checks run against a real board (`pytest tests/hardware --port /dev/ttyUSB0`) and, without
--port, against a simulated board running the real firmware (the `node_port` fixture, tests/conftest.py):
HELLO, SAMPLE, the calibration stored, applied and cleared, the magnetometer stream, a model uploaded (and
one for other anchors refused) and the positions it computes. Tests marked `hardware` need a real board and
skip without --port.

On a real board these checks clear its magnetometer calibration and leave a test model on it: use a bench
board, or run `magfuse calibrate` and `magfuse upload-model` again after.
"""

from __future__ import annotations

import math
import re
import subprocess
import sys

import numpy as np
import pytest

from magfuse.errors import UserError
from magfuse.export import FloatMLP, int8_artifact
from magfuse.link import BoardLink
from magfuse.positioning import position_mode, positions, upload_model

COV = (0.25, 0.0, 0.2)  # the test model's error covariance, m^2: the node reports it with every fix


@pytest.fixture
def link(node_port):
    with BoardLink(node_port) as link:
        link.hello()
        yield link


def _heard(fp: dict) -> list[dict]:
    return [a for a in fp["anchors"] if a["n"]]


def _field_ut(fp: dict) -> np.ndarray:
    return np.array(fp["mag"]["mean_nt"]) / 1000.0


def _artifact(anchor_ids: list[int]) -> bytes:
    """An RSSI-only int8 model for these anchors, with fixed random weights: for the format, not accuracy."""
    rng = np.random.default_rng(0)
    d, h = len(anchor_ids), 8
    return int8_artifact(
        FloatMLP(
            "rssi",
            list(anchor_ids),
            -100.0,
            np.full(d, -100.0),
            np.full(d, -20.0),
            rng.normal(0, 0.7, (h, d)),
            rng.normal(0, 0.3, h),
            rng.normal(0, 0.7, (2, h)),
            rng.normal(0, 0.3, 2),
            np.zeros(2),
            np.array([6.0, 4.0]),
            np.array(COV),
        )
    )


def test_the_node_says_hello(link):
    hello = link.hello()
    assert hello["role"] == "mobile"
    assert isinstance(hello["board_id"], int) and hello["fw_version"].startswith("magfuse-fw")
    assert len(hello["mac"]) == 6


def test_a_sample_averages_the_anchors_and_the_magnetometer(link):
    fp = link.sample(point_seq=7)
    assert fp["point_seq"] == 7
    ids = [a["id"] for a in fp["anchors"]]
    assert ids and len(set(ids)) == len(ids)
    assert _heard(fp), f"no anchor heard among {ids}: are the anchors on and on the node's channel?"
    for a in _heard(fp):
        assert 1 <= a["n"] <= 10 and len(a["samples"]) == a["n"]
        assert all(-110 <= s <= 0 for s in a["samples"])
        assert min(a["samples"]) - 0.05 <= a["mean_ddbm"] / 10 <= max(a["samples"]) + 0.05
    mag = fp["mag"]
    assert mag is not None, "no magnetometer: is the HMC5883L wired (docs/hardware.md)?"
    assert mag["n"] == 10 and not mag["overflow"]
    assert 10.0 < np.linalg.norm(_field_ut(fp)) < 150.0  # the Earth's field, give or take a robot's iron


def test_a_calibration_is_stored_applied_and_cleared(link):
    link.clear_calibration()
    before = link.sample(1)
    assert not before["mag"]["calibrated"]
    b_ut = np.array([10.0, -8.0, 6.0])
    link.set_calibration(np.eye(3), b_ut)  # m = B - b: the field moves by -b
    after = link.sample(2)
    assert after["mag"]["calibrated"] and not after["mag"]["world_frame"]  # no heading given
    np.testing.assert_allclose(_field_ut(after), _field_ut(before) - b_ut, atol=1.5)
    link.clear_calibration()
    cleared = link.sample(3)
    assert not cleared["mag"]["calibrated"]
    np.testing.assert_allclose(_field_ut(cleared), _field_ut(before), atol=1.5)


def test_the_magnetometer_streams_raw_samples(link):
    got = link.mag_stream(20, interval_ms=20)
    assert [m["index"] for m in got] == list(range(20))


def test_an_uploaded_model_positions_and_one_for_other_anchors_is_refused(link):
    ids = [a["id"] for a in link.sample(1)["anchors"]]
    stats = upload_model(link, _artifact(ids))
    assert stats["chunks"] >= 1
    position_mode(link, 5.0)
    try:
        got = [p for _, p in zip(range(6), positions(link, 5.0), strict=False)]
        assert len(got) == 6, "the node stopped reporting positions"
        seqs = [p["seq"] for p in got]
        assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
        for p in got:
            assert math.isfinite(p["x_m"]) and math.isfinite(p["y_m"])
            grow = 1 + p["missing"]  # each anchor not heard widens the reported uncertainty (locate.py)
            assert p["cov"] == pytest.approx([c * grow for c in COV], rel=1e-6, abs=1e-9)
        other = [*ids[:-1], max(ids) + 1]
        with pytest.raises(UserError, match=r"for anchors .*previous model kept"):
            upload_model(link, _artifact(other))
        assert len([p for _, p in zip(range(2), positions(link, 5.0), strict=False)]) == 2
    finally:
        position_mode(link, 0)


# ---------------------------------------------------------------------------------- a real board only


@pytest.mark.hardware
def test_esptool_reaches_the_bootloader_and_the_board_comes_back(node_port):
    """esptool (what `magfuse board flash` uses) reads the chip's MAC on the port, the MAC the node reports
    in HELLO; its reset reboots the board into the firmware, which says HELLO again."""
    if "://" in node_port:
        pytest.skip(f"esptool needs a serial device, not {node_port}")
    with BoardLink(node_port) as link:
        mac = link.hello()["mac"]
    proc = subprocess.run(
        [sys.executable, "-m", "esptool", "--chip", "esp32", "--port", node_port, "read-mac"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    found = re.search(r"^MAC:\s*([0-9a-f:]{17})", proc.stdout, re.MULTILINE | re.IGNORECASE)
    assert found, proc.stdout
    assert found.group(1).lower() == mac.hex(":")
    with BoardLink(node_port) as link:
        assert link.hello(timeout_s=15.0)["role"] == "mobile"
