"""The world simulator: the physics it claims, checked against closed forms and the datasheet."""

from __future__ import annotations

import copy
from dataclasses import replace

import numpy as np
import pytest

from magfuse.cli import main
from magfuse.sim import ScenarioError, World, load_scenario
from magfuse.sim import magnetic as mag
from magfuse.sim.radio import gaussian_field
from magfuse.sim.scenario import parse_scenario

BASE = {
    "scenario": {"schema_version": 1, "name": "t", "width_m": 10.0, "depth_m": 6.0},
    "site": {"name": "Szeged", "total_field_ut": 48.0, "inclination_deg": 64.0, "declination_deg": 5.0},
    "radio": {
        "tx_power_dbm": 19.5,
        "loss_at_1m_db": 65.0,
        "path_loss_exponent": 2.5,
        "shadowing_sigma_db": 0.0,
        "shadowing_decorrelation_m": 1.0,
        "fading_k_factor_db": 60.0,
        "noise_sigma_db": 0.0,
    },
    "robot": {"sensor_height_m": 0.04},
    "survey": {"grid_step_m": 0.2, "grid_margin_m": 0.2},
    "anchors": [{"id": 1, "x": 0.0, "y": 3.0, "z": 0.04}],
}


def scenario(**changes):
    """BASE with changes given as section=dict (merged) or anchors/obstacles=list (replaced)."""
    d = copy.deepcopy(BASE)
    for key, value in changes.items():
        if isinstance(value, dict):
            d.setdefault(key, {}).update(value)
        else:
            d[key] = value
    return parse_scenario(d, "test.toml")


def test_path_loss_falls_with_distance_as_log_distance_model():
    w = World(scenario(), seed=0)
    d = np.array([0.5, 1.0, 2.0, 4.0, 8.0])
    rssi = w.mean_rssi(np.column_stack([d, np.full(5, 3.0)]))[:, 0]
    assert np.all(np.diff(rssi) < 0)
    # 19.5 - 65 - 10 * 2.5 * log10(d), to the fading field's 60 dB K-factor residue.
    np.testing.assert_allclose(rssi, 19.5 - 65.0 - 25.0 * np.log10(d), atol=0.02)


def test_a_wall_on_the_direct_path_attenuates_by_its_material_loss():
    wall = {"name": "w", "material": "concrete", "kind": "wall", "x0": 3.0, "y0": 0.0, "x1": 3.0, "y1": 6.0}
    open_room, walled = World(scenario(), 0), World(scenario(obstacles=[wall]), 0)
    before, behind = np.array([[2.0, 3.0]]), np.array([[4.0, 3.0]])
    assert walled.mean_rssi(before)[0, 0] == pytest.approx(open_room.mean_rssi(before)[0, 0])
    loss = open_room.mean_rssi(behind)[0, 0] - walled.mean_rssi(behind)[0, 0]
    assert loss == pytest.approx(14.0)  # concrete, materials.py


def test_box_obstacles_attenuate_only_paths_through_them():
    box = {"name": "c", "material": "metal_cabinet", "x0": 3.0, "y0": 2.5, "x1": 3.5, "y1": 3.5}
    clear, blocked = World(scenario(), 0), World(scenario(obstacles=[box]), 0)
    pts = np.array([[5.0, 3.0], [5.0, 5.5]])  # the first is behind the cabinet, the second is not
    diff = clear.mean_rssi(pts)[:, 0] - blocked.mean_rssi(pts)[:, 0]
    np.testing.assert_allclose(diff, [18.0, 0.0], atol=1e-9)


def test_shadowing_correlation_decays_exponentially_with_the_configured_distance():
    sigma, corr_len, h = 4.0, 1.0, 0.05
    fields = [gaussian_field((120, 120), h, sigma, corr_len, np.random.default_rng(i)) for i in range(40)]
    f = np.stack(fields)
    assert f.std() == pytest.approx(sigma, rel=0.1)
    for lag_m in (0.25, 0.5, 1.0, 2.0):
        k = int(round(lag_m / h))
        a, b = f[:, :-k, :].ravel(), f[:, k:, :].ravel()
        rho = np.corrcoef(a, b)[0, 1]
        assert rho == pytest.approx(np.exp(-lag_m / corr_len), abs=0.08), lag_m


def test_small_scale_fading_decorrelates_within_half_a_wavelength():
    w = World(scenario(radio={"fading_k_factor_db": 0.0}), seed=3)
    rng = np.random.default_rng(0)
    p = rng.uniform([2, 1], [8, 5], (3000, 2))
    f0 = w.radio.fading(p)[:, 0]
    near = w.radio.fading(p + [0.005, 0.0])[:, 0]
    half_wave = w.radio.fading(p + [0.062, 0.0])[:, 0]
    assert np.corrcoef(f0, near)[0, 1] > 0.9
    assert abs(np.corrcoef(f0, half_wave)[0, 1]) < 0.3
    assert 2.0 < f0.std() < 8.0  # Rician K = 0 dB: a few dB of static fading


def test_drift_moves_the_rssi_between_survey_and_later_test():
    w = World(scenario(radio={"drift_sigma_db": 2.0}), seed=1)
    p = np.array([[5.0, 3.0]])
    t = np.linspace(0, 24 * 3600, 400)
    series = w.mean_rssi(np.repeat(p, len(t), axis=0), t_s=t)[:, 0]
    assert series.std() == pytest.approx(2.0, rel=0.35)
    still = World(scenario(), seed=1).mean_rssi(np.repeat(p, 3, axis=0), t_s=[0, 3600, 7200])[:, 0]
    assert np.ptp(still) == 0


def test_antenna_pattern_follows_the_robots_heading():
    w = World(scenario(radio={"antenna_pattern_db": [[3.0, 0.0]]}), seed=0)
    p = np.array([[5.0, 3.0]])  # the anchor is due -x of the robot (bearing 180 deg)
    facing = w.mean_rssi(p, heading=np.pi)[0, 0]
    away = w.mean_rssi(p, heading=0.0)[0, 0]
    assert facing - away == pytest.approx(6.0)


def test_samples_are_integer_dbm_and_a_far_anchor_is_missing_not_invented():
    s = World(
        scenario(
            anchors=[{"id": 1, "x": 0.0, "y": 3.0, "z": 0.04}, {"id": 2, "x": 10.0, "y": 3.0, "z": 0.04}],
            radio={"loss_at_1m_db": 100.0, "noise_sigma_db": 2.0},
        ),
        0,
    ).survey([[0.5, 3.0]])
    near, far = s.rssi[0, 0], s.rssi[0, 1]
    assert np.all(near == np.round(near)) and len(near) == 10
    assert np.isnan(far).all()  # -80.5 dBm - 25 log10(9.5) = -105 dBm, below the -97 dBm sensitivity
    assert np.isnan(s.mean_rssi()[0, 1])


def test_same_seed_same_survey_other_seed_other_world():
    scn = load_scenario("room")
    a, b = World(scn, 7).paper_survey(), World(scn, 7).paper_survey()
    np.testing.assert_array_equal(a.rssi, b.rssi)
    np.testing.assert_array_equal(a.mag_counts, b.mag_counts)
    c = World(scn, 8).paper_survey()
    assert not np.array_equal(np.nan_to_num(a.rssi), np.nan_to_num(c.rssi))


def test_a_site_without_ferrous_objects_reads_the_earths_field():
    w = World(scenario(), seed=0)  # no obstacles, no floor dipoles
    b = w.field_world(np.array([[1.0, 1.0], [7.0, 4.0]]))
    np.testing.assert_allclose(np.linalg.norm(b, axis=1), 48.0)
    incl = np.degrees(np.arctan2(-b[:, 2], np.hypot(b[:, 0], b[:, 1])))
    np.testing.assert_allclose(incl, 64.0)
    # Plan +x points to true north (bearing 0): the horizontal field is 5 deg east of it, i.e. towards -y.
    np.testing.assert_allclose(np.degrees(np.arctan2(-b[:, 1], b[:, 0])), 5.0)


def test_ferrous_objects_disturb_the_field_nearby_and_fade_with_distance():
    cab = {"name": "c", "material": "metal_cabinet", "x0": 4.0, "y0": 2.5, "x1": 5.0, "y1": 3.5}
    w = World(scenario(obstacles=[cab]), seed=0)
    earth = mag.earth_field_plan(48.0, 64.0, 5.0, 0.0)
    dev = [np.linalg.norm(w.field_world([[5.0 + r, 3.0]])[0] - earth) for r in (0.2, 0.5, 1.0, 3.0)]
    assert dev[0] > 1.0 and all(np.diff(dev) < 0) and dev[-1] < 0.1


def test_hmc5883l_quantisation_gain_and_overflow():
    rng = np.random.default_rng(0)
    b = np.array([50.0, -20.0, 0.046])  # uT
    # Gain code 1: 1090 LSB/Ga (datasheet Table 9); 50 uT = 0.5 Ga -> 545 counts.
    np.testing.assert_array_equal(mag.hmc_counts(b, 1, 0.0, rng), [545, -218, 1])
    np.testing.assert_array_equal(mag.hmc_counts(b, 7, 0.0, rng), [115, -46, 0])
    # Gain code 0 (1370 LSB/Ga) saturates past 2047 counts = 149 uT; the register then reads -4096.
    big = mag.hmc_counts(np.array([160.0, -160.0, 100.0]), 0, 0.0, rng)
    np.testing.assert_array_equal(big, [-4096, -4096, 1370])
    ut = mag.counts_to_ut(big, 0)
    assert np.isnan(ut[:2]).all() and ut[2] == pytest.approx(100.0)


def test_hard_and_soft_iron_apply_as_eq_1_in_the_body_frame():
    a = [[1.1, 0.05, 0.0], [0.05, 0.9, 0.02], [0.0, 0.02, 1.0]]
    b = [10.0, -5.0, 2.0]
    w = World(scenario(robot={"hard_iron_ut": b, "soft_iron": a}), seed=0)
    p = np.array([[3.0, 3.0]])
    m_world = w.field_world(p)[0]
    for heading in (0.0, np.pi / 2):
        c, s = np.cos(heading), np.sin(heading)
        m_body = np.array([c * m_world[0] + s * m_world[1], -s * m_world[0] + c * m_world[1], m_world[2]])
        np.testing.assert_allclose(w.field_sensor(p, heading)[0], np.array(a) @ m_body + b)
    # Turned 90 deg anticlockwise, the world's +x lies on the robot's -y.
    np.testing.assert_allclose(
        mag.to_body(np.array([1.0, 0.0, 0.0]), np.pi / 2), [0.0, -1.0, 0.0], atol=1e-12
    )


def test_calibrated_survey_undoes_the_robots_iron():
    scn = load_scenario("lab").without_visit_scatter()
    w = World(scn, 0)
    s = w.survey(w.grid_points()[:50])
    truth = mag.to_body(w.field_world(s.xy), s.heading)
    np.testing.assert_allclose(s.mag_calibrated_ut(), truth, atol=0.3)


def test_paper_scenarios_have_the_papers_point_counts():
    room, lab = World(load_scenario("room")), World(load_scenario("lab"))
    assert len(room.grid_points()) == 426
    assert len(lab.grid_points()) == 1408
    test = lab.test_points()
    assert len(test) == 20 and lab.reachable(test).all()
    gap = np.min(np.linalg.norm(test[:, None, :] - lab.grid_points()[None, :, :], axis=2), axis=1)
    assert (gap >= 0.03).all()


def test_the_lab_is_magnetically_much_busier_than_the_room():
    spread = {}
    for name in ("room", "lab"):
        s = World(load_scenario(name), 0).paper_survey()
        spread[name] = np.linalg.norm(s.mag_calibrated_ut(), axis=1).std()
    assert spread["lab"] > 3 * spread["room"]


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"anchors": []}, "anchors"),
        ({"anchors": [{"id": 1, "x": 12.0, "y": 1.0, "z": 0.0}]}, "anchors[0].x = 12.0 is outside the room"),
        ({"scenario": {"width_m": -3.0}}, "scenario.width_m must be positive"),
        (
            {"obstacles": [{"material": "unobtainium", "x0": 1, "y0": 1, "x1": 2, "y1": 2}]},
            "obstacles[0].material 'unobtainium' is not a known material",
        ),
        ({"obstacles": [{"material": "glass", "x0": 2, "y0": 1, "x1": 1, "y1": 2}]}, "obstacles[0].x1"),
        ({"radio": {"noise_sigma_db": "loud"}}, "radio.noise_sigma_db must be float"),
        ({"radio": {"colour": 3}}, "radio.colour is not a known field"),
    ],
)
def test_malformed_scenarios_are_refused_naming_the_field(change, field):
    with pytest.raises(ScenarioError, match=field.replace("[", r"\[").replace("]", r"\]")):
        scenario(**change)


def test_cli_refuses_unknown_and_malformed_scenarios_with_one_sentence(tmp_path, capsys):
    assert main(["sim", "render", "--scenario", "attic", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("magfuse: error: unknown scenario 'attic'") and "\n" not in err
    bad = tmp_path / "bad.toml"
    bad.write_text("[scenario]\nschema_version = 1\nname = 'x'\nwidth_m = 5.0\n")
    assert main(["sim", "render", "--scenario", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "scenario.depth_m is missing" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_render_writes_the_papers_figures(tmp_path):
    assert main(["sim", "render", "--scenario", "room", "--out", str(tmp_path)]) == 0
    names = {p.name for p in tmp_path.iterdir()}
    expected = {"plan.png", "mag_bxyz_hist.png"} | {f"rssi_ap{i}.png" for i in range(1, 6)}
    expected |= {f"mag_{c}.png" for c in ("bx", "by", "bz", "bxy", "bxyz")}
    assert expected <= names
    assert all((tmp_path / n).stat().st_size > 5000 for n in expected)


def test_each_visit_stands_off_its_commanded_pose_by_the_scenarios_scatter():
    exact = load_scenario("lab").without_visit_scatter()
    scn = replace(exact, robot=replace(exact.robot, heading_sigma_deg=5.0))
    pts = World(exact, 0).grid_points()[::4]
    s = World(scn, 0).survey(pts)
    np.testing.assert_array_equal(s.xy, pts)  # the survey records the commanded pose
    np.testing.assert_array_equal(s.heading, 0.0)
    truth = mag.to_body(World(exact, 0).field_world(pts), 0.0)
    got = s.mag_calibrated_ut()
    turn = np.degrees(np.arctan2(truth[:, 1], truth[:, 0]) - np.arctan2(got[:, 1], got[:, 0]))
    assert 4.0 < np.std(turn) < 6.0 and abs(np.mean(turn)) < 1.0  # the field turned by the heading error
    np.testing.assert_allclose(got[:, 2], truth[:, 2], atol=0.3)  # a level yaw leaves Bz alone
    # Without scatter the same survey reads the commanded pose's field.
    np.testing.assert_allclose(World(exact, 0).survey(pts).mag_calibrated_ut(), truth, atol=0.3)


def test_the_simulated_board_draws_a_new_scatter_on_every_move():
    from magfuse.sim.boardsim import WorldServer

    srv = WorldServer("lab", seed=0)
    fields = []
    for _ in range(20):
        srv.move(3.0, 2.0, 30.0)
        fields.append(srv._state()[1])
        assert srv.handle("WHERE").startswith("P 3.0000 2.0000 30.00")  # the robot reports the command
    assert np.ptp(np.array(fields)[:, :2], axis=0).max() > 0.1  # uT: the visits differ
    exact = WorldServer(load_scenario("lab").without_visit_scatter(), seed=0)
    exact.move(3.0, 2.0, 30.0)
    np.testing.assert_allclose(
        exact._state()[1], exact.world.field_sensor(np.array([[3.0, 2.0]]), np.radians(30))[0]
    )
