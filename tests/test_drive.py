"""The simulated robot driving a path in board time (world server DRIVE, ODOM; magfuse.sim.drive)."""

import numpy as np
import pytest

from magfuse.sim import trajectory as tj
from magfuse.sim.boardsim import WorldServer


def _keyframes(path: tj.Trajectory) -> str:
    return " ".join(
        f"{t} {x} {y} {np.degrees(h)}" for t, (x, y), h in zip(path.t_s, path.xy, path.heading, strict=True)
    )


def _beacons(ws: WorldServer, t0: int, t1: int) -> list[tuple]:
    out, now = [], t0
    while now < t1:
        b = ws.next_beacon(now, 50)
        if b is None:
            now += 50
            continue
        out.append(b)
        now = b[1]
    return out


def test_a_driving_robot_is_heard_where_it_is_at_each_beacon():
    ws = WorldServer("room", seed=0)
    scn = ws.scn
    a = scn.anchors[0]
    # Straight away from anchor 0: its RSSI falls along the drive, beacon by beacon.
    start = np.array([a.x, a.y]) + np.sign([scn.width_m / 2 - a.x, scn.depth_m / 2 - a.y]) * 0.4
    end = start + np.sign([scn.width_m / 2 - a.x, 0.0]) * [4.0, 0.0]
    path = tj.waypoints(scn, [start, end], speed_mps=1.0)
    t0 = int(ws.handle("DRIVE 0.02 2.0 1 " + _keyframes(path)).split()[1])
    got = _beacons(ws, t0, t0 + int(1000 * path.duration_s))
    mine = [(b[0], b[4]) for b in got if b[2] == a.id]
    t = np.array([m[0] for m in mine], dtype=float)
    rssi = np.array([m[1] for m in mine], dtype=float)
    early, late = rssi[t < t0 + 2000].mean(), rssi[t > t0 + 1000 * path.duration_s - 2000].mean()
    assert early > late + 5  # some 4 m further away
    # Each beacon's mean is the world's where the drive had the robot at its arrival.
    xy, h = path.pose_at((t - t0) / 1000.0)
    expected = ws.world.mean_rssi(xy, h, 0.0)[:, 0]
    assert np.corrcoef(expected, rssi)[0, 1] > 0.8
    # WHERE and the magnetometer follow the drive too.
    ws._clock(t0 + int(1000 * path.duration_s))
    x, y = (float(v) for v in ws.handle("WHERE").split()[1:3])
    assert (x, y) == pytest.approx(tuple(end), abs=1e-3)
    # A POSE ends the drive: the robot stays where it is sent.
    ws.move(1.0, 1.0)
    assert ws.drive is None and ws.handle("ODOM").startswith("E")


def test_odometry_reports_the_drive_with_its_scale_error():
    ws = WorldServer("lab", seed=0)
    path = tj.random_walk(ws.scn, 3, duration_s=30.0)
    t0 = int(ws.handle("DRIVE 0.03 0.0 1 " + _keyframes(path)).split()[1])
    steps = []
    for k in range(1, 61):
        ws._clock(t0 + 500 * k)
        _, dx, dy, dth, t = ws.handle("ODOM").split()
        steps.append((float(dx), float(dy), float(dth)))
        assert int(t) == t0 + 500 * k
    steps = np.array(steps)
    reported = np.hypot(steps[:, 0], steps[:, 1]).sum()
    xy, _ = path.pose_at(np.arange(0, 61) * 0.5)
    true = np.hypot(*np.diff(xy, axis=0).T).sum()
    assert reported / true == pytest.approx(1.03, abs=0.01)
    # Dead-reckoned in the plan frame: the sum of the steps lands near where the path ends.
    end = path.pose_at([30.0])[0][0]
    assert np.hypot(*(xy[0] + steps[:, :2].sum(axis=0) - end)) < 0.1 * true
    with pytest.raises(ValueError):
        ws.start_drive(["0.02", "2", "0", "1", "0", "0", "0"])
