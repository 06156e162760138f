"""`magfuse serve` through a real Mosquitto: answers per node, authentication and the ACL, garbage from a
node, two workers on one shared subscription, a broker restarted mid-run (docs/serve.md)."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from mqtt_helpers import NODES, SITE, positioner, site_broker, wait_for  # noqa: F401

from magfuse.errors import UserError
from magfuse.fw import sampling, wire
from magfuse.serve import topics
from magfuse.serve.broker import SERVICE_USER
from magfuse.serve.client import Client
from magfuse.serve.node import NodeClient
from magfuse.serve.service import Service
from magfuse.sim import load_scenario, trajectory
from magfuse.sim.fleet import Fleet


def fleet_fps(n_nodes: int, ticks: int, seed: int = 0) -> list[list[dict]]:
    """fps[tick][node]: the simulated room fleet's fingerprints, 0.2 s apart."""
    f = Fleet(load_scenario("room"), n_nodes, seed)
    return [f.fingerprints(0.2 * k) for k in range(ticks)]


class Answers:
    """Every answer a node got, by point_seq, and its refusals."""

    def __init__(self):
        self.pos: dict[str, list[dict]] = {}
        self.refused: dict[str, list[bytes]] = {}
        self.lock = threading.Lock()

    def node(self, b, name: str) -> NodeClient:
        def got(p, name=name):
            with self.lock:
                self.pos.setdefault(name, []).append(p)

        def ref(raw, name=name):
            with self.lock:
                self.refused.setdefault(name, []).append(raw)

        return NodeClient(b.host, b.port, name, b.users[name], SITE, on_position=got, on_refused=ref).start()

    def count(self, name: str) -> int:
        with self.lock:
            return len(self.pos.get(name, []))


# ------------------------------------------------------------------------------------- no broker needed


def test_a_fingerprint_payload_is_the_wire_frame_and_garbage_is_refused_with_its_reason():
    fp = {"point_seq": 7, "t_ms": 100, "anchors": [sampling.anchor_record(1, [-60, -62])], "mag": None}
    payload = topics.fingerprint_payload(fp, 300)
    assert payload == wire.encode(wire.FINGERPRINT, 300, fp)
    assert topics.read_fingerprint(payload) == (300, wire.decode(payload[:-1])[2])
    assert topics.read_fingerprint(payload[:-1])[0] == 300  # the delimiter may be left off
    bad = {
        b"": "empty payload",
        b"hello world": "bad frame",
        payload[:-3] + b"\x01\x00": "bad frame",
        payload + payload: "more than one frame",
        wire.encode(wire.LOG, 1, {"level": 1, "text": "hi"}): "a LOG frame",
    }
    for raw, why in bad.items():
        with pytest.raises(topics.Refused, match=why):
            topics.read_fingerprint(raw)
    assert topics.node_of("magfuse/t/n1/fingerprint", "t", "fingerprint") == "n1"
    assert topics.node_of("magfuse/t/n1/position", "t", "fingerprint") is None
    assert topics.node_of("magfuse/other/n1/fingerprint", "t", "fingerprint") is None
    assert topics.shared("g", "magfuse/t/+/fingerprint") == "$share/g/magfuse/t/+/fingerprint"
    with pytest.raises(UserError, match="node id"):
        topics.fingerprint_topic("t", "a/b")


def test_the_simulated_fleet_sends_what_a_calibrated_node_sends_from_where_each_robot_is():
    scn = load_scenario("room")
    f = Fleet(scn, 4, seed=1)
    a, b = f.positions(0.0), f.positions(2.0)
    assert a.shape == (4, 2) and len({tuple(p) for p in a}) == 4  # four robots, four places
    assert trajectory.drivable(scn, np.concatenate([a, b])).all()  # on the floor, clear of the furniture
    step = np.linalg.norm(b - a, axis=1)
    assert np.all((step > 0.2) & (step <= 0.4 * 2.0 + 1e-9))  # moving, at 0.4 m/s at most
    for k in range(3):
        fps = f.fingerprints(0.2 * k)
        for fp in fps:
            seq, back = topics.read_fingerprint(topics.fingerprint_payload(fp, k))
            assert back == wire.decode(wire.encode(wire.FINGERPRINT, k, fp)[:-1])[2] and seq == k
            assert back["point_seq"] == k and [x["id"] for x in back["anchors"]] == list(scn.anchor_ids)
            assert back["mag"]["calibrated"] and not back["mag"]["world_frame"] and back["mag"]["n"] == 10
    # the same seed, the same fleet: the fingerprints are the simulator's, seeded
    assert Fleet(scn, 4, seed=1).fingerprints(0.0) == Fleet(scn, 4, seed=1).fingerprints(0.0)


def test_a_bayesian_model_gives_each_fix_its_own_covariance_and_bad_fingerprints_are_refused():
    from magfuse.learn.dataset import Dataset
    from magfuse.serve.positioner import Positioner
    from magfuse.sim import World

    scn = load_scenario("room")
    p = Positioner.fit(Dataset.from_sim(World(scn, 0).paper_survey()), "rssi+bxbybz", "bayes")
    fps = Fleet(scn, 3, seed=0).fingerprints(1.0)
    covs = [p.locate(fp)[1] for fp in fps]
    assert len(set(covs)) == 3  # the posterior's spread differs from fix to fix
    assert all(c[0] >= p.cov[0] and c[2] >= p.cov[2] for c in covs)  # never below the model's own error
    with pytest.raises(topics.Refused, match="none of the model's anchors"):
        p.locate({**fps[0], "anchors": [sampling.anchor_record(99, [-60])]})
    with pytest.raises(topics.Refused, match="needs a magnetometer reading"):
        p.locate({**fps[0], "mag": None})


# ------------------------------------------------------------------------------------ through Mosquitto


def test_an_unauthenticated_client_or_a_wrong_password_is_refused(site_broker):  # noqa: F811
    b = site_broker
    with pytest.raises(UserError, match="did not accept the client: Not authorized"):
        Client(b.host, b.port, None, None, "anon").start(timeout_s=3)
    with pytest.raises(UserError, match="did not accept the client: Not authorized"):
        Client(b.host, b.port, "n1", "not-the-password", "wrong").start(timeout_s=3)
    ok = Client(b.host, b.port, "n1", b.users["n1"], "right").start(timeout_s=3)
    ok.stop()


def test_every_node_gets_its_own_answers_and_a_node_sending_garbage_is_refused_alone(site_broker):  # noqa: F811
    b, ans = site_broker, Answers()
    with Service(b.host, b.port, SERVICE_USER, b.users[SERVICE_USER], SITE, positioner()) as svc:
        nodes = {n: ans.node(b, n) for n in NODES}
        overheard: list[str] = []  # n3 listening to every node's answers: the ACL lets it read only its own
        spy = Client(
            b.host,
            b.port,
            "n3",
            b.users["n3"],
            "spy",
            [(topics.topic(SITE, "+", "position"), 1)],
            lambda t, _p: overheard.append(t),
        ).start()
        try:
            fps = fleet_fps(2, 10)
            garbage = [b"\x00", b"not a frame", wire.encode(wire.LOG, 1, {"level": 1, "text": "x"})]
            for k, tick in enumerate(fps):
                nodes["n1"].send(tick[0])
                nodes["n2"].send(tick[1])
                if k < len(garbage):
                    nodes["n3"].send_raw(garbage[k])
            # n1 also writes on n2's topic: the broker's ACL drops it, so n2 is never answered for it
            nodes["n1"].client.publish(
                topics.fingerprint_topic(SITE, "n2"), topics.fingerprint_payload(fps[0][0], 9)
            )
            wait_for(lambda: ans.count("n1") == 10 and ans.count("n2") == 10, what="20 answers")
            wait_for(lambda: len(ans.refused.get("n3", [])) == 3, what="3 refusals")
        finally:
            spy.stop()
            for n in nodes.values():
                n.stop()
        st = svc.stats()
    for i, name in enumerate(("n1", "n2")):
        got = ans.pos[name]
        assert [p["point_seq"] for p in got] == [fps[k][i]["point_seq"] for k in range(10)]
        assert all(p["node"] == name and p["model"] == "wknn" for p in got)
        assert all(0 <= p["x"] <= 6.6 and 0 <= p["y"] <= 3.6 and len(p["cov"]) == 3 for p in got)
    assert overheard == []
    assert st["answered"] == {"n1": 10, "n2": 10}
    assert st["refused"] == {"n3": 3} and "n3" not in st["answered"]
    assert st["reasons"]["n3"] == {"empty payload": 1, "bad frame": 1, "a LOG frame, not a FINGERPRINT": 1}
    assert "refused" in ans.refused["n3"][-1].decode() and '"refused":3' in ans.refused["n3"][-1].decode()


def test_two_workers_on_one_shared_subscription_split_the_fingerprints_none_twice_none_lost(site_broker):  # noqa: F811
    b, ans = site_broker, Answers()
    pw = b.users[SERVICE_USER]
    w1 = Service(b.host, b.port, SERVICE_USER, pw, SITE, positioner(), group="workers", worker="w1").start()
    w2 = Service(b.host, b.port, SERVICE_USER, pw, SITE, positioner(), group="workers", worker="w2").start()
    nodes = [ans.node(b, n) for n in NODES]
    try:
        for tick in fleet_fps(3, 20):
            for node, fp in zip(nodes, tick, strict=True):
                node.send(fp)
        wait_for(lambda: all(ans.count(n) >= 20 for n in NODES), what="60 answers")
    finally:
        for n in nodes:
            n.stop()
        w1.stop()
        w2.stop()
    s1, s2 = w1.stats(), w2.stats()
    for n in NODES:
        seqs = [p["point_seq"] for p in ans.pos[n]]
        assert sorted(seqs) == list(range(20)), f"{n}: answered {seqs}"  # each once, none lost
        assert s1["answered"].get(n, 0) + s2["answered"].get(n, 0) == 20
    assert sum(s1["answered"].values()) > 10 and sum(s2["answered"].values()) > 10  # both took a share
    assert {p["worker"] for n in NODES for p in ans.pos[n]} == {"w1", "w2"}


def test_broker_restarted_mid_run_all_reconnect_no_answer_to_another_node(site_broker):  # noqa: F811
    """The nodes publish at 10 Hz all along; the broker goes down and comes back (empty: no persistence).
    Every client reconnects and subscribes again; what was in flight may be lost, but every answer a node
    gets is for a fingerprint it sent, and everything sent once all are back is answered."""
    b, ans = site_broker, Answers()
    fps = fleet_fps(3, 60)
    sent: dict[str, set[int]] = {n: set() for n in NODES}
    after: dict[str, set[int]] = {n: set() for n in NODES}  # sent once every client was back
    back, stop = threading.Event(), threading.Event()
    with Service(b.host, b.port, SERVICE_USER, b.users[SERVICE_USER], SITE, positioner()) as svc:
        nodes = [ans.node(b, n) for n in NODES]
        clients = [svc.client] + [n.client for n in nodes]

        def publish():
            for tick in fps:
                if stop.is_set():
                    return
                ready = back.is_set()
                for name, node, fp in zip(NODES, nodes, tick, strict=True):
                    node.send(fp)
                    sent[name].add(fp["point_seq"])
                    if ready:
                        after[name].add(fp["point_seq"])
                time.sleep(0.1)

        sender = threading.Thread(target=publish)
        sender.start()
        try:
            wait_for(lambda: all(ans.count(n) >= 5 for n in NODES), what="answers before the restart")
            b.restart()
            wait_for(
                lambda: all(c.connected.is_set() for c in clients), timeout_s=15, what="every client back"
            )
            back.set()
            assert svc.client.connects == 2 and all(n.client.connects == 2 for n in nodes)
            sender.join()
            wait_for(
                lambda: all(after[n] <= {p["point_seq"] for p in ans.pos[n]} for n in NODES), what="answers"
            )
        finally:
            stop.set()
            sender.join()
            for n in nodes:
                n.stop()
    assert all(len(after[n]) >= 10 for n in NODES)  # the run went on well past the restart
    for n in NODES:
        assert all(p["node"] == n for p in ans.pos[n])
        assert {p["point_seq"] for p in ans.pos[n]} <= sent[n]  # only what this node sent
