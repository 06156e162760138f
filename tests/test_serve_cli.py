"""The `magfuse serve` verbs: broker-config, run (a `magfuse train` bundle) and gateway (a simulated board
running the real firmware), through a real Mosquitto; bad input ends in one sentence and exit 2."""

from __future__ import annotations

import threading

from mqtt_helpers import SITE, positioner, require_mosquitto, site_broker, wait_for  # noqa: F401

from magfuse.cli import main
from magfuse.learn.bundle import save_bundle
from magfuse.learn.dataset import Dataset
from magfuse.learn.registry import Sweep
from magfuse.learn.splits import make_splits
from magfuse.link import BoardLink
from magfuse.serve.broker import SERVICE_USER
from magfuse.serve.gateway import run_gateway
from magfuse.serve.node import NodeClient
from magfuse.serve.service import Service
from magfuse.sim import World, load_scenario
from magfuse.sim.fleet import Fleet
from magfuse.train import train


def test_broker_config_writes_a_config_mosquitto_accepts_and_refuses_a_used_folder(tmp_path, capsys):
    require_mosquitto()
    out = tmp_path / "broker"
    assert (
        main(
            [
                "serve",
                "broker-config",
                "--site",
                "lab",
                "--nodes",
                "r1,r2",
                "--listen",
                "127.0.0.1:0",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    assert sorted(p.name for p in (out / "passwords").iterdir()) == ["map", "r1", "r2", "serve"]
    assert "pattern write magfuse/lab/%u/fingerprint" in (out / "acl").read_text()
    assert "allow_anonymous false" in (out / "mosquitto.conf").read_text()
    pw = (out / "passwords" / "r1").read_text().strip()
    assert pw and pw not in (out / "passwd").read_text()  # hashed by mosquitto_passwd
    assert main(["serve", "broker-config", "--site", "lab", "--nodes", "r3", "--out", str(out)]) == 2
    assert "is not empty" in capsys.readouterr().err
    assert (
        main(["serve", "broker-config", "--site", "lab", "--nodes", "bad/id", "--out", str(tmp_path / "b2")])
        == 2
    )
    assert "node id" in capsys.readouterr().err and not (tmp_path / "b2").exists()


def test_serve_run_answers_with_a_trained_bundle(site_broker, tmp_path, capsys):  # noqa: F811
    b = site_broker
    d = Dataset.from_sim(World(load_scenario("room"), 0).paper_survey())
    plan = make_splits("all-grid", d.kind, d.xy, d.location, d.split, 0)
    model = tmp_path / "model.json"
    save_bundle(model, train(d, "rssi+bxbybz", "mlp-lm", plan, 0, Sweep((6,), 1, n_jobs=1)).bundle)
    pw = tmp_path / "serve.pw"
    pw.write_text(b.users[SERVICE_USER] + "\n")
    argv = ["serve", "run", "--broker", f"{b.host}:{b.port}", "--site", SITE, "--password-file", str(pw)]
    rc: list[int] = []
    service = threading.Thread(
        target=lambda: rc.append(main([*argv, "--model", str(model), "--duration", "4"]))
    )
    got: list[dict] = []
    service.start()
    node = NodeClient(b.host, b.port, "n1", b.users["n1"], SITE, on_position=got.append).start()
    try:
        wait_for(lambda: "serving" in capsys.readouterr().out or rc, what="the service to start")
        fleet = Fleet(load_scenario("room"), 1, seed=0)
        for k in range(5):
            node.send(fleet.fingerprints(0.2 * k)[0])
        wait_for(lambda: len(got) == 5, what="5 answers")
    finally:
        node.stop()
        service.join()
    assert rc == [0]
    assert [p["point_seq"] for p in got] == list(range(5))
    assert {p["model"] for p in got} == {"mlp-lm"}
    assert '"answered": {"n1": 5}' in capsys.readouterr().out
    # bad input: one sentence, exit 2
    assert main([*argv]) == 2
    assert "give the model" in capsys.readouterr().err
    argv[-1] = str(tmp_path / "missing.pw")
    assert main([*argv, "--model", str(model)]) == 2
    assert "cannot read the password file" in capsys.readouterr().err


def test_the_gateway_publishes_a_simulated_boards_fingerprints_and_gets_positions(site_broker, node_port):  # noqa: F811
    b, got = site_broker, []
    with Service(b.host, b.port, SERVICE_USER, b.users[SERVICE_USER], SITE, positioner()):
        node = NodeClient(b.host, b.port, "n2", b.users["n2"], SITE, on_position=got.append).start()
        try:
            with BoardLink(node_port) as link:
                assert run_gateway(link, node, rate_hz=10.0, count=3) == 3
            wait_for(lambda: len(got) == 3, what="3 answers")
        finally:
            node.stop()
    assert [p["point_seq"] for p in got] == [0, 1, 2] and {p["node"] for p in got} == {"n2"}
