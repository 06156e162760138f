"""The node-faults section of tools/bench_robustness.py: faults injected, node restarts, fixes lost.

A simulated mobile node of the room (the real firmware on the simulated board's default port) positions at
RATE_HZ with a small RSSI model for `seconds` of wall time, once with a fault plan (I2C errors at 1 % of
transfers in bursts of two, a 5-second magnetometer outage, 2 % ESP-NOW receive errors, a reset 20 s into
the run: firmware/hal/simfaults.py) and once without (the control). Fixes lost = what the rate promises over
the board time that passed (the world's clock, which runs on across the reset) less the POSITION frames the
host received. The simulated reboot charges no board time (a real ESP32 takes about a second to boot, not
modelled), so a reset costs only the fixes of the windows that fill again. Seeds: the world 1, the fault
plan 11, the model's training 0.

    python tools/bench_robustness.py --only node-faults --fault-seconds 20
"""

from __future__ import annotations

import time

RATE_HZ = 5.0
PLAN = {
    "seed": 11,
    "i2c_error_rate": 0.01,
    "i2c_burst": 2,
    "mag_outages": [[6000, 5000]],
    "espnow_recv_error_rate": 0.02,
    "resets_at_ms": [20000],
}


def _model() -> bytes:
    from magfuse.export import FloatMLP, int8_artifact
    from magfuse.features import MinMax
    from magfuse.learn.dataset import Dataset
    from magfuse.learn.lm import LMMLP
    from magfuse.sim import World, load_scenario

    d = Dataset.from_sim(World(load_scenario("room"), seed=0).paper_survey())
    x = d.features("rssi")
    sc = MinMax.fit(x)
    m = LMMLP(8, seed=0).fit(sc.transform(x), d.xy)
    return int8_artifact(FloatMLP.from_model(m, sc, "rssi", [1, 2, 3, 4, 5], cov=[0.25, 0.0, 0.2]))


def _run(artifact: bytes, faults: dict | None, seconds: float) -> dict:
    from magfuse.fw import wire
    from magfuse.link import BoardLink
    from magfuse.positioning import position_mode, upload_model
    from magfuse.robot import RobotClient
    from magfuse.sim.boardsim import SimBoard

    with SimBoard("room", seed=1, faults=faults) as sim:
        RobotClient(sim.robot_url).move(2.0, 1.8)
        with BoardLink(sim.port) as link:
            link.hello()
            upload_model(link, artifact)
            position_mode(link, RATE_HZ)
            t0 = sim.server.board_ms
            fixes = 0
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                for mtype, _seq, _msg in link.messages(0.2):
                    fixes += mtype == wire.POSITION
            t1 = sim.server.board_ms
            c = link.status()["counters"]
        injected = sum(sim.server.faults.values())
    promised = int((t1 - t0) / 1000 * RATE_HZ)
    return {
        "injected": injected,
        "restarts": c.get("boots", 1) - 1 + c.get("restarts", 0),
        "fixes": fixes,
        "lost": max(0, promised - fixes),
        "i2c": c.get("i2c_errors", 0),
        "radio": c.get("radio_errors", 0),
        "board_s": round((t1 - t0) / 1000, 1),
    }


def node_faults(seconds: float) -> list[tuple]:
    """(section, measure, hostile, control) rows: the run with the fault plan against the clean one."""
    artifact = _model()
    bad = _run(artifact, PLAN, seconds)
    clean = _run(artifact, None, seconds)
    sec = f"node faults ({RATE_HZ:g} Hz fixes, {seconds:g} s)"
    return [
        (sec, "faults injected", bad["injected"], clean["injected"]),
        (sec, "node restarts (boots - 1)", bad["restarts"], clean["restarts"]),
        (sec, "I2C / radio errors counted since the last boot", f"{bad['i2c']} / {bad['radio']}", None),
        (sec, "board seconds", bad["board_s"], clean["board_s"]),
        (sec, "fixes received", bad["fixes"], clean["fixes"]),
        (sec, "fixes lost", bad["lost"], clean["lost"]),
    ]
