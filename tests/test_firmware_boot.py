"""The firmware process itself, driven by pytest-embedded: boot, HELLO, a command, both roles."""

from __future__ import annotations

import os
import re
import time

import pytest
from conftest import FIRMWARE, micropython_binary, micropython_path
from pytest_embedded.log import DuplicateStdoutPopen

from magfuse.fw import boardcfg, wire
from magfuse.sim.boardsim import WorldServer, board_mac


@pytest.fixture
def world():
    server = WorldServer("room", seed=0)
    srv, addr = server.serve()
    yield server, addr
    srv.shutdown()
    srv.server_close()


def start_board(msg_queue, tmp_path, addr, **cfg):
    conf = dict({"schema": 1, "hal": "sim", "role": "mobile", "id": 100}, **cfg)
    (tmp_path / "board.json").write_text(boardcfg.dumps(boardcfg.validate(conf)))
    env = dict(os.environ, MICROPYPATH=micropython_path(), MAGFUSE_SIM=addr)
    return DuplicateStdoutPopen(
        msg_queue, [micropython_binary(), str(FIRMWARE / "main.py")], env=env, cwd=tmp_path
    )


def test_mobile_boots_says_hello_and_answers_a_sample(msg_queue, dut, tmp_path, world):
    server, addr = world
    proc = start_board(msg_queue, tmp_path, addr)
    try:
        hello = wire.encode(
            wire.HELLO,
            0,
            {"fw_version": "magfuse-fw 0.1.0", "role": "mobile", "board_id": 100, "mac": board_mac(100)},
        )
        dut.expect_exact(hello, timeout=10)
        proc.stdin.write(
            wire.encode(
                wire.COMMAND,
                5,
                {"cmd": wire.CMD_SAMPLE, "n_samples": 10, "timeout_ms": 2000, "point_seq": 42},
            )
        )
        proc.stdin.flush()
        # Frame 0 is HELLO, frame 1 the LOG line of a site without a key (beacons unauthenticated).
        dut.expect_exact(wire.encode(wire.ACK, 2, {"ref_seq": 5, "code": wire.OK}), timeout=10)
        m = dut.expect(re.compile(rb"([^\x00]+)\x00"), timeout=10)  # the next frame
        mtype, _seq, fp = wire.decode(m.group(1))
        assert mtype == wire.FINGERPRINT and fp["point_seq"] == 42
        assert [a["n"] for a in fp["anchors"]] == [10] * 5 and fp["mag"]["n"] == 10
    finally:
        proc.terminate()


def test_anchor_boots_and_beacons(msg_queue, dut, tmp_path, world):
    server, addr = world
    proc = start_board(msg_queue, tmp_path, addr, role="anchor", id=3)
    try:
        dut.expect_exact(
            wire.encode(
                wire.HELLO,
                0,
                {"fw_version": "magfuse-fw 0.1.0", "role": "anchor", "board_id": 3, "mac": board_mac(3)},
            ),
            timeout=10,
        )
        deadline = time.monotonic() + 10
        while server.beacons_sent < 50 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert server.beacons_sent >= 50
    finally:
        proc.terminate()
