"""Signed beacons (issue #15): HMAC-SHA256 over hashlib held to CPython's hmac, the version-2 beacon, the
node's gate (unsigned, forged, replayed beacons dropped and counted) under CPython and both MicroPython
ports, the site key in board.json, and a rogue transmitter against a simulated node."""

from __future__ import annotations

import hashlib
import hmac
import json
import os
import re
import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT, VECTORS, micropython_binary, micropython_path, require_micropython32

from magfuse.fw import beacon, beaconauth, boardcfg, hmac256, wire

sys.path.insert(0, str(ROOT / "tools"))
import gen_beacon_vectors  # noqa: E402

DATA = json.loads((VECTORS / "beacon.json").read_text())
CHECK = ROOT / "tests" / "mpy" / "check_beacon_vectors.py"
ATTACK = ROOT / "tests" / "mpy" / "beacon_attack.py"
KEY = "00112233445566778899aabbccddeeff00112233445566778899aabbccddeeff"


def test_the_vectors_are_current():
    assert gen_beacon_vectors.build() == DATA, "run python tools/gen_beacon_vectors.py"


def test_hmac256_is_cpythons_hmac_for_keys_and_messages_of_every_length_around_a_block():
    rng = np.random.default_rng(4231)
    for klen in (0, 1, 16, 32, 63, 64, 65, 131):
        for mlen in (0, 1, 12, 55, 56, 63, 64, 65, 200):
            k, m = rng.bytes(klen), rng.bytes(mlen)
            want = hmac.new(k, m, hashlib.sha256).digest()
            assert hmac256.Key(k).digest(m) == want
            assert hmac256.Key(k).tag(m, 12) == want[:12]


def test_equal_compares_whole_strings():
    assert hmac256.equal(b"abc", b"abc") and not hmac256.equal(b"abc", b"abd")
    assert not hmac256.equal(b"abc", b"ab") and hmac256.equal(b"", b"")


def test_a_beacon_is_its_documented_layout():
    key = hmac256.Key(bytes.fromhex(KEY))
    msg = beacon.pack(3, 7, 1234, key)
    assert len(msg) == beacon.SIGNED_SIZE == 24 and msg[:4] == b"MB\x02\x03"
    assert msg[4:12] == (7).to_bytes(4, "little") + (1234).to_bytes(4, "little")
    assert msg[12:] == hmac.new(bytes.fromhex(KEY), msg[:12], hashlib.sha256).digest()[:12]
    assert beacon.unpack(msg) == (3, 7, 1234, True)
    assert beacon.unpack(beacon.pack(3, 7, 1234)) == (3, 7, 1234, False)
    v1 = b"MB\x01\x03\x07\x00\x00\x00"  # a version-1 anchor's beacon
    assert beacon.unpack(v1) is None and beacon.version_of(v1) == 1
    for bad in (None, b"", msg[:-1], msg + b"\x00", b"MX" + msg[2:]):
        assert beacon.unpack(bad) is None


def test_the_gate_drops_and_counts_each_kind():
    key = bytes.fromhex(KEY)
    k = hmac256.Key(key)
    gate = beaconauth.Gate(key, lambda a, b: a - b)
    # The anchor's first PROBATION_MS are only listened to; then its beacons are used.
    took = [gate.accept(beacon.pack(1, 2, s, k), 20 * s) for s in range(40)]
    first = beaconauth.PROBATION_MS // 20
    assert took[:first] == [None] * first and took[first:] == [1] * (40 - first)
    assert gate.accept(beacon.pack(1, 2, 39, k), 900) is None  # the same counter again
    assert gate.accept(beacon.pack(1, 1, 999, k), 900) is None  # an earlier boot
    assert gate.accept(beacon.pack(1, 2, 40) + bytes(12), 900) is None  # a made-up tag
    assert gate.accept(beacon.pack(1, 2, 41), 900) is None  # no tag
    assert gate.accept(b"MB\x01\x01\x00\x00\x00\x00", 900) is None  # version 1
    assert gate.accept(beacon.pack(1, 3, 0, k), 920) == 1  # the anchor restarted
    c = gate.counts()
    assert c["beacon_auth"] == 1 and c["beacon_replayed"] == 2 and c["beacon_forged"] == 1
    assert c["beacon_unsigned"] == 1 and c["beacon_malformed"] == 1
    assert c["beacon_accepted"] == 40 - first + 1 and c["beacon_probation"] == first
    # A forgery with a counter far ahead must not move the anchor's counter: the anchor goes on.
    assert gate.accept(beacon.pack(1, 999, 0) + bytes(12), 930) is None
    assert gate.accept(beacon.pack(1, 3, 1, k), 940) == 1


def test_without_a_key_every_wellformed_beacon_is_used_and_the_site_says_so():
    gate = beaconauth.Gate(None, lambda a, b: a - b)
    assert not gate.authenticated and gate.counts()["beacon_auth"] == 0
    assert gate.accept(beacon.pack(4, 1, 5), 0) == 4
    assert gate.accept(beacon.pack(4, 1, 5) + bytes(12), 0) == 4  # a tag is not checked: there is no key
    assert gate.accept(beacon.pack(4, 0, 0), 0) == 4  # nor the counter
    assert gate.accept(b"noise", 0) is None and gate.counts()["beacon_malformed"] == 1


@pytest.mark.parametrize("port", ["64", "32"])
def test_micropython_computes_the_same_digests_beacons_and_decisions(port, run_micropython, request):
    run = request.getfixturevalue("run_micropython32") if port == "32" else run_micropython
    proc = run(CHECK, str(VECTORS / "beacon.json"))
    out = proc.stdout.decode()
    assert proc.returncode == 0, out + proc.stderr.decode()
    assert re.search(r"^(\d+) passed, 0 failed$", out, re.M)
    assert int(out.split()[-4]) >= len(DATA["hmac"]) + 2 * len(DATA["beacons"]) + 2 * 395


@pytest.mark.parametrize("port", ["64", "32"])
def test_a_rogue_gets_no_beacon_past_a_node_with_a_key_and_moves_one_without(port, run_micropython, request):
    """16,000 replayed, forged and unsigned beacons claiming anchor 1 among the five anchors' own, through
    the node's gate on the board's heap (32-bit port at 110 KB): none accepted with the key, the anchors'
    beacons accepted exactly as without the rogue; without a key all accepted and anchor 1's mean moved."""
    if port == "32":
        run = request.getfixturevalue("run_micropython32")
        signed = run(ATTACK, KEY, "20", heapsize="110K")
        unsigned = run(ATTACK, "none", "20", heapsize="110K")
    else:
        signed = run_micropython(ATTACK, KEY, "20")
        unsigned = run_micropython(ATTACK, "none", "20")
    for proc in (signed, unsigned):
        assert proc.returncode == 0, proc.stdout.decode() + proc.stderr.decode()
    s, u = signed.stdout.decode(), unsigned.stdout.decode()
    sent, accepted = map(int, re.search(r"rogue sent (\d+) accepted (\d+)", s).groups())
    assert sent >= 10000 and accepted == 0
    assert re.search(r"genuine accepted (\d+) clean accepted \1 same True", s)
    att, clean = map(float, re.search(r"attacked (\S+) clean (\S+)", s).groups())
    assert att == clean
    counts = dict(kv.split("=") for kv in s.split("counts ")[1].split())
    assert int(counts["replayed"]) + int(counts["forged"]) + int(counts["unsigned"]) == sent
    sent_u, accepted_u = map(int, re.search(r"rogue sent (\d+) accepted (\d+)", u).groups())
    assert sent_u == sent and accepted_u == sent
    att_u, clean_u = map(float, re.search(r"attacked (\S+) clean (\S+)", u).groups())
    assert clean_u == clean and att_u - clean_u > 20  # the rogue at -30 dBm pulls anchor 1 up by 27 dB


ANCHOR = ROOT / "tests" / "mpy" / "anchor_beacons.py"


@pytest.mark.parametrize("port", ["64", "32"])
def test_an_anchor_signs_its_beacons_and_counts_its_starts_in_flash(port, tmp_path):
    """anchor.py's own loop, on a stand-in board: each start takes the next boot from boot.count (kept in
    its flash), seq counts from 0, the tag is CPython's HMAC; without a key it says so and sends no tag."""
    binary = require_micropython32() if port == "32" else micropython_binary()

    def start(key: str, n: int) -> list[str]:
        env = dict(os.environ, MICROPYPATH=micropython_path())
        proc = subprocess.run(
            [binary, str(ANCHOR), key, str(n)], env=env, cwd=tmp_path, capture_output=True, timeout=60
        )
        assert proc.returncode == 0, proc.stdout.decode() + proc.stderr.decode()
        return proc.stdout.decode().splitlines()

    for boot in (1, 2):
        lines = start(KEY, 3)
        assert not [ln for ln in lines if ln.startswith("log ")]
        msgs = [bytes.fromhex(ln.split()[1]) for ln in lines if ln.startswith("beacon ")]
        assert [beacon.unpack(m) for m in msgs] == [(4, boot, s, True) for s in range(3)]
        for m in msgs:
            assert m[12:] == hmac.new(bytes.fromhex(KEY), m[:12], hashlib.sha256).digest()[:12]
        assert (tmp_path / "boot.count").read_text() == str(boot)
    lines = start("none", 2)
    assert lines[0] == "log " + beacon.UNSIGNED_SITE
    assert [beacon.unpack(bytes.fromhex(ln.split()[1])) for ln in lines[1:]] == [
        (4, 3, 0, False),
        (4, 3, 1, False),
    ]


# ------------------------------------------------------------------------------------------ board.json


def test_board_json_carries_the_site_key_as_hex():
    cfg = boardcfg.validate({"schema": 1, "role": "anchor", "id": 1, "site_key": KEY})
    assert boardcfg.site_key(cfg) == bytes.fromhex(KEY)
    assert boardcfg.site_key(boardcfg.validate({"schema": 1, "role": "anchor", "id": 1})) is None
    assert '"site_key": "' + KEY + '"' in boardcfg.dumps(cfg)


@pytest.mark.parametrize(
    "bad",
    ["00" * 15, "00" * 65, "0" * 33, "zz" * 16, 1234, True, ["00" * 16]],
    ids=["15 bytes", "65 bytes", "odd", "not hex", "a number", "true", "a list"],
)
def test_a_bad_site_key_is_refused_without_being_echoed(bad):
    with pytest.raises(ValueError, match=r"^'site_key' must be null or a key of 16\.\.64 bytes") as e:
        boardcfg.validate({"schema": 1, "role": "mobile", "id": 1, "site_key": bad})
    if isinstance(bad, str):
        assert bad not in str(e.value)


# ------------------------------------------------------------------------------------- the simulator


def _read(server, n: int, now: int = 0) -> list:
    """n beacons read from the world server's ring as a node reads them, 1 ms apart: (anchor id, rssi, msg)."""
    out = []
    while len(out) < n:
        b = server.next_beacon(now, 5)
        now += 1 if b is None else max(1, b[1] - now)
        if b is not None:
            out.append((b[2], b[4], b[5]))
    return out


def test_the_world_signs_its_anchors_beacons_and_a_rogue_sends_what_its_mode_says():
    from magfuse.sim.boardsim import WorldServer
    from magfuse.sim.rogue import Rogue

    key = bytes.fromhex(KEY)
    rogues = [
        Rogue("replay", 1, 2.0, 1.8, rate_hz=100.0, lag_s=30.0),
        Rogue("spoof", 2, 2.0, 1.8, rate_hz=100.0),
        Rogue("unsigned", 3, 2.0, 1.8, rate_hz=100.0),
    ]
    server = WorldServer("room", seed=3, site_key=key, rogues=rogues)
    server.move(2.0, 1.8)
    got = _read(server, 2000)
    gate = beaconauth.Gate(key, lambda a, b: a - b)
    alone = _read(WorldServer("room", seed=3, site_key=key), 200)  # the anchors alone: all signed, right
    k = hmac256.Key(key)
    assert all(len(m) == beacon.SIGNED_SIZE and k.tag(m[:12], 12) == m[12:] for _a, _r, m in alone)
    assert {a for a, _r, _m in alone} == {1, 2, 3, 4, 5}
    for _aid, _r, m in got:
        gate.accept(m, 0)
    c = gate.counts()
    assert c["beacon_forged"] > 0 and c["beacon_unsigned"] > 0 and c["beacon_replayed"] > 0
    # Every rogue beacon is dropped as what it is, but for a replay heard before its anchor (probation).
    dropped = c["beacon_forged"] + c["beacon_unsigned"] + c["beacon_replayed"]
    assert 0 <= server.rogue_delivered - dropped <= 1
    assert server.rogue_sent >= server.rogue_delivered > 0
    # The replayer's beacons are the anchor's own bytes of 30 s before (1500 beacons at 50 Hz).
    replays = [beacon.unpack(m) for aid, r, m in got if aid == 1 and beacon.unpack(m)[2] < 180000 - 1000]
    assert replays and all(r[3] for r in replays)
    # Next to the node at -30 dBm at 1 m the rogue is louder than any anchor of the room.
    unsigned_rssi = [r for aid, r, m in got if aid == 3 and len(m) == beacon.HEADER]
    anchor_rssi = [r for aid, r, m in alone]
    assert np.median(unsigned_rssi) > np.median(anchor_rssi) + 10
    with pytest.raises(ValueError, match="mode is one of replay, spoof, unsigned"):
        Rogue("jam", 1, 0.0, 0.0)


def _run_site(key: str | None, rogues, model: bytes) -> dict:
    """A simulated room node surveying three points and positioning at one, with or without a key and
    rogues: anchor 1's mean RSSI per point and its samples at the first, the fixes' errors, the world's
    counts and the node's LOG lines."""
    from magfuse.link import BoardLink
    from magfuse.positioning import position_mode, positions, upload_model
    from magfuse.robot import RobotClient
    from magfuse.sim.boardsim import SimBoard

    config = {"site_key": key} if key else {}
    points = [(2.0, 1.8), (1.2, 1.0), (4.5, 2.6)]
    out: dict = {"rssi1": [], "err": []}
    with SimBoard("room", seed=1, config=config, rogues=rogues) as board:
        robot = RobotClient(board.robot_url)
        with BoardLink(board.port) as link:
            link.hello()
            # What the node says after HELLO (its LOG lines), read to the end of a second.
            link.send(wire.COMMAND, {"cmd": wire.CMD_HELLO_REQUEST})
            out["logs"] = [m["text"] for t, _s, m in link.messages(1.0) if t == wire.LOG]
            for i, (x, y) in enumerate(points):
                robot.move(x, y)
                fp = link.sample(i, n=10, timeout_ms=3000)
                out["rssi1"].append(fp["anchors"][0]["mean_ddbm"] / 10)
                if i == 0:
                    out["raw1"] = list(fp["anchors"][0]["samples"])
            robot.move(*points[0])
            upload_model(link, model)
            position_mode(link, 5.0)
            fixes = [p for _, p in zip(range(12), positions(link, 5.0), strict=False)][2:]
            position_mode(link, 0)
            out["err"] = [float(np.hypot(p["x_m"] - points[0][0], p["y_m"] - points[0][1])) for p in fixes]
        out["rogue_delivered"] = board.server.rogue_delivered
        out["rogue_sent"] = board.server.rogue_sent
    return out


@pytest.mark.slow
def test_a_rogue_in_the_simulated_room_moves_the_fixes_only_at_a_site_without_a_key(tmp_path):
    """Acceptance (issue #15): a replayer, a forger and an unsigned spoofer of anchor 1 at -30 dBm next to
    the robot, 200 Hz each. With the site key the node drops every one of their beacons and its survey and
    fixes are the clean run's; without a key the same attack pulls anchor 1's RSSI up and moves the fixes."""
    from magfuse.export import FloatMLP, int8_artifact
    from magfuse.features import MinMax
    from magfuse.learn.dataset import Dataset
    from magfuse.learn.lm import LMMLP
    from magfuse.sim import World, load_scenario
    from magfuse.sim.rogue import Rogue

    d = Dataset.from_sim(World(load_scenario("room"), seed=0).paper_survey())
    x = d.features("rssi")
    sc = MinMax.fit(x)
    m = LMMLP(8, seed=0).fit(sc.transform(x), d.xy)
    model = int8_artifact(FloatMLP.from_model(m, sc, "rssi", [1, 2, 3, 4, 5], cov=[0.25, 0.0, 0.2]))
    rogues = [Rogue(mode, 1, 2.0, 1.8, 0.3, -30.0, 200.0, 60.0) for mode in ("replay", "spoof", "unsigned")]

    clean = _run_site(KEY, [], model)
    signed = _run_site(KEY, rogues, model)
    open_site = _run_site(None, rogues, model)

    assert signed["rogue_delivered"] > 500 and open_site["rogue_delivered"] > 500
    # The rogue stands by the first point: louder there than any anchor. With the key none of its
    # beacons is among the node's samples there; without one they fill anchor 1's.
    loud = -40  # the rogue is heard near -17 dBm there, anchor 1 near -55
    assert sum(r > loud for r in signed["raw1"]) == 0 and sum(r > loud for r in open_site["raw1"]) >= 5
    assert any("unauthenticated" in t for t in open_site["logs"])
    assert not any("unauthenticated" in t for t in signed["logs"])
    # Survey: anchor 1's mean within the clean run's noise; without a key pulled towards the rogue.
    assert np.max(np.abs(np.subtract(signed["rssi1"], clean["rssi1"]))) < 2.5  # two clean runs: 1.3 dB
    assert np.min(np.subtract(open_site["rssi1"], clean["rssi1"])) > 5.0
    # Positioning: the same error as the clean run's; without a key the fixes move.
    assert abs(np.mean(signed["err"]) - np.mean(clean["err"])) < 0.15
    assert np.mean(open_site["err"]) > np.mean(clean["err"]) + 0.3


def test_the_node_reports_what_its_beacon_check_dropped_in_status():
    """A spoofer and a replayer against a node with the key, through a SAMPLE: STATUS counts every beacon
    of theirs the node read as forged or replayed (one replay may come before its anchor: probation)."""
    from magfuse.link import BoardLink
    from magfuse.sim.boardsim import SimBoard
    from magfuse.sim.rogue import Rogue

    rogues = [Rogue("spoof", 1, 2.0, 1.8), Rogue("replay", 2, 2.0, 1.8)]
    with SimBoard("room", seed=1, config={"site_key": KEY}, rogues=rogues) as board:
        with BoardLink(board.port) as link:
            link.hello()
            fp = link.sample(1, 10, 3000)
            c = link.status()["counters"]
        read = board.server.rogue_delivered
    assert [a["n"] for a in fp["anchors"]] == [10] * 5
    assert c["beacon_auth"] == 1 and c["beacon_accepted"] >= 50 and c["beacon_unsigned"] == 0
    assert c["beacon_forged"] > 0 and c["beacon_replayed"] > 0
    assert 0 <= read - (c["beacon_forged"] + c["beacon_replayed"]) <= 1


def test_a_scenario_file_can_hold_rogues_and_the_world_server_takes_them(tmp_path):
    from importlib import resources

    from magfuse.sim import load_scenario
    from magfuse.sim.boardsim import WorldServer
    from magfuse.sim.rogue import Rogue
    from magfuse.sim.scenario import ScenarioError

    text = resources.files("magfuse.sim").joinpath("scenarios", "room.toml").read_text()
    path = tmp_path / "room-rogue.toml"
    path.write_text(text + '\n[[rogues]]\nmode = "replay"\nanchor_id = 1\nx = 2.0\ny = 1.8\nrate_hz = 100\n')
    scn = load_scenario(path)
    assert scn.rogues == (Rogue("replay", 1, 2.0, 1.8, 1.0, -30.0, 100.0, 60.0),)
    assert WorldServer(scn).rogues == scn.rogues and WorldServer(scn, rogues=[]).rogues == ()
    for bad, why in (
        ('mode = "jam"', r"rogues\[0\]\.mode must be one of replay, spoof, unsigned, got 'jam'"),
        ("rate_hz = 0", r"rogues\[0\]\.rate_hz must be positive"),
        ("x = 99.0", r"rogues\[0\]\.x = 99\.0 is outside the room"),
        ("anchor_id = 0", r"rogues\[0\]\.anchor_id must be within 1\.\.254"),
    ):
        key = bad.split(" =")[0]
        fields = {"mode": '"spoof"', "anchor_id": "1", "x": "2.0", "y": "1.8", "rate_hz": "50"}
        fields[key] = bad.split("= ")[1]
        path.write_text(text + "\n[[rogues]]\n" + "".join(f"{k} = {v}\n" for k, v in fields.items()))
        with pytest.raises(ScenarioError, match=why):
            load_scenario(path)
