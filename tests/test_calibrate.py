"""Magnetometer calibration (docs/calibration.md): the ellipsoid fit, its checks, the simulated dance, and
`magfuse calibrate` end to end against a simulated board running the real firmware."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from magfuse import calibrate as cal
from magfuse.errors import UserError
from magfuse.link import BoardLink
from magfuse.robot import RobotClient
from magfuse.sim import load_scenario
from magfuse.sim import magnetic as mag
from magfuse.sim.boardsim import SimBoard, WorldServer
from magfuse.store import Store

LAB_A = np.array([[1.06, 0.03, -0.02], [0.03, 0.95, 0.02], [-0.02, 0.02, 1.02]])  # lab.toml robot.soft_iron
LAB_B = np.array([14.0, -9.5, 6.0])  # lab.toml robot.hard_iron_ut
FIELD = np.array([21.0, -9.0, -42.5])  # a local field of 47.9 uT in the plan frame


def dance_counts(a, b, n=300, seed=0, noise_ut=0.2, keep=None, field=FIELD):
    """HMC5883L counts (gain 1) of a dance through n uniformly random attitudes, as the simulator's."""
    att = np.radians(cal.random_attitudes(n, seed))
    body = mag.to_body_attitude(np.broadcast_to(field, (n, 3)), att[:, 0], att[:, 1], att[:, 2])
    if keep is not None:
        body = body[keep(body)]
    return mag.hmc_counts(mag.apply_iron(body, a, b), 1, noise_ut, np.random.default_rng([seed, 1]))


# ---------------------------------------------------------------------------------------------- the fit

# Tolerances for 300 samples with 0.2 uT noise and 0.09 uT quantisation (gain 1), a 48 uT field: the fit
# recovers every entry of A within 0.005, b within 0.1 uT, and the corrected field within 0.3 uT.
A_TOL, B_TOL, FIELD_TOL = 0.005, 0.1, 0.3
# Through the firmware a point's 10-sample mean carries 0.06 uT of noise per axis on top of the fit's error
# (0.005 x a field of up to 60 uT in the lab): the reported field is within 0.5 uT of the truth.
E2E_FIELD_TOL = 0.5


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fit_recovers_a_known_symmetric_soft_iron_and_hard_iron(seed):
    counts = dance_counts(LAB_A, LAB_B, seed=seed)
    r = cal.calibrate_samples(counts, 1, field_ut=float(np.linalg.norm(FIELD)))
    assert np.abs(r.fit.A - LAB_A).max() < A_TOL
    assert np.abs(r.fit.b - LAB_B).max() < B_TOL
    np.testing.assert_allclose(r.fit.A, r.fit.A.T)
    assert np.all(np.linalg.eigvalsh(r.fit.A) > 0)
    assert r.quality["spread_before"] > 0.1 and r.quality["spread_after"] < 0.01
    assert r.quality["directions_covered"] == 26 and r.quality["directions_missing"] == []


def test_fit_of_a_general_soft_iron_is_right_up_to_a_rotation():
    # A = R S with a rotation R: a dance sees only A A^T; the corrected field is the true one turned by R^T.
    rot = Rotation.from_euler("xyz", [8, -5, 12], degrees=True).as_matrix()
    a = rot @ LAB_A
    counts = dance_counts(a, LAB_B, seed=4)
    r = cal.calibrate_samples(counts, 1, field_ut=float(np.linalg.norm(FIELD)))
    np.testing.assert_allclose(r.fit.A @ r.fit.A.T, a @ a.T, atol=2 * A_TOL)
    assert np.abs(r.fit.b - LAB_B).max() < B_TOL
    # the symmetric fit is the polar factor of the true A: fit.A = A R^T with R orthogonal
    q = np.linalg.solve(r.fit.A, a)
    np.testing.assert_allclose(q @ q.T, np.eye(3), atol=0.01)


def test_default_convention_keeps_det_a_one_and_the_mean_radius():
    counts = dance_counts(LAB_A, LAB_B, seed=5)
    r = cal.calibrate_samples(counts, 1)
    assert abs(np.linalg.det(r.fit.A) - 1) < 1e-9
    np.testing.assert_allclose(r.fit.A, LAB_A / np.linalg.det(LAB_A) ** (1 / 3), atol=A_TOL)
    # the corrected sphere's radius is the geometric mean of the semi-axes: |B| times det(A_true)^(1/3)
    assert abs(r.fit.radius_ut - np.linalg.norm(FIELD) * np.linalg.det(LAB_A) ** (1 / 3)) < 0.1
    after = np.linalg.norm(r.corrected_ut, axis=1)
    assert abs(after.mean() - r.fit.radius_ut) < 0.05


def test_corrected_field_is_the_true_body_field():
    counts = dance_counts(LAB_A, LAB_B, seed=6)
    r = cal.calibrate_samples(counts, 1, field_ut=float(np.linalg.norm(FIELD)))
    att = np.radians(cal.random_attitudes(50, 99))
    body = mag.to_body_attitude(np.broadcast_to(FIELD, (50, 3)), att[:, 0], att[:, 1], att[:, 2])
    measured = mag.apply_iron(body, LAB_A, LAB_B)
    assert np.abs(r.fit.correct(measured) - body).max() < FIELD_TOL


@pytest.mark.slow
def test_refinement_by_differential_evolution_is_no_worse():
    counts = dance_counts(LAB_A, LAB_B, n=200, seed=7)
    x, _ = cal.counts_to_ut(counts, 1)
    ls = cal.fit_ellipsoid(x, 47.9)
    de = cal.refine(ls, x, 47.9, seed=0)
    assert cal.radial_rms(de, x) <= cal.radial_rms(ls, x)
    assert np.abs(de.A - LAB_A).max() < 2 * A_TOL and np.abs(de.b - LAB_B).max() < 2 * B_TOL
    r = cal.calibrate_samples(counts, 1, field_ut=47.9, do_refine=True)
    assert r.quality["method"] in ("least squares", "least squares + differential evolution")


# ---------------------------------------------------------------------------------------- bad dances


def test_too_few_orientations_names_the_missing_directions():
    # only attitudes in which the field points up in the sensor's frame: the lower half is never seen
    counts = dance_counts(LAB_A, LAB_B, n=400, seed=8, keep=lambda body: body[:, 2] > 5.0)
    with pytest.raises(cal.CalibrationError) as e:
        cal.calibrate_samples(counts, 1)
    text = str(e.value)
    assert "missed" in text and "-z" in text and "+x-y-z" in text
    assert "+z" not in text.replace("-z", "")  # the upward directions were covered
    assert "\n" not in text


def test_a_robot_that_only_spins_on_the_floor_is_not_an_ellipsoid():
    # yaw only: the body field traces a circle, i.e. planar data; no ellipsoid can be fitted
    n = 300
    yaw = np.linspace(0, 2 * np.pi, n, endpoint=False)
    body = mag.to_body(np.broadcast_to(FIELD, (n, 3)), yaw)
    counts = mag.hmc_counts(mag.apply_iron(body, LAB_A, LAB_B), 1, 0.2, np.random.default_rng(0))
    with pytest.raises(
        cal.CalibrationError, match="do not outline an ellipsoid: they lie nearly in one plane"
    ):
        cal.calibrate_samples(counts, 1)


def test_a_hyperboloid_is_not_an_ellipsoid():
    rng = np.random.default_rng(1)
    u = rng.normal(size=(400, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    # x^2 + y^2 - z^2 = 1: points of a one-sheet hyperboloid in every direction of the cube
    h = u / np.sqrt(np.abs(u[:, 0] ** 2 + u[:, 1] ** 2 - u[:, 2] ** 2))[:, None]
    h = h[np.abs(h).max(axis=1) < 4] * 30 + 10
    with pytest.raises(cal.CalibrationError, match="not outline an ellipsoid|implausible"):
        cal.fit_ellipsoid(h)


def test_a_field_that_changes_during_the_dance_is_refused():
    counts = dance_counts(LAB_A, LAB_B, seed=9).astype(float)
    wobble = 1 + 0.08 * np.sin(np.arange(len(counts)) / 7.0)  # the sensor carried past steel
    counts = np.round(counts * wobble[:, None]).astype(int)
    with pytest.raises(cal.CalibrationError, match="still varies|not outline an ellipsoid"):
        cal.calibrate_samples(counts, 1)


def test_too_few_samples_and_overflow():
    counts = dance_counts(LAB_A, LAB_B, n=40, seed=10)
    with pytest.raises(cal.CalibrationError, match="only 40 valid magnetometer samples"):
        cal.calibrate_samples(counts, 1)
    # a field too strong for the gain: the HMC5883L reports -4096, and those samples cannot be used
    counts = dance_counts(LAB_A, LAB_B, n=300, seed=10, field=FIELD * 4.5)
    with pytest.raises(cal.CalibrationError, match=r"^\d+ of 300 samples overflowed .*\(gain code 1\)"):
        cal.calibrate_samples(counts, 1)
    counts = dance_counts(LAB_A, LAB_B, n=300, seed=10)
    counts[:10, 2] = -4096  # a few overflows are left out
    r = cal.calibrate_samples(counts, 1)
    assert r.quality["n_overflow"] == 10 and r.quality["n_samples"] == 290


def test_plot_is_a_png(tmp_path):
    r = cal.calibrate_samples(dance_counts(LAB_A, LAB_B, seed=11), 1)
    cal.plot(r, tmp_path / "c.png")
    assert (tmp_path / "c.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_coverage_names_the_26_directions():
    assert len(cal.DIRECTION_NAMES) == 26 and len(set(cal.DIRECTION_NAMES)) == 26
    c = cal.coverage(np.array([[0.0, 0.0, 1.0], [1.0, 1.0, -1.0], [0.1, -0.9, 0.0]]))
    assert c["+z"] == 1 and c["+x+y-z"] == 1 and c["-y"] == 1 and sum(c.values()) == 3


# ------------------------------------------------------------------------------ the simulated attitude


def test_attitude_rotation_is_zyx_intrinsic_and_reduces_to_the_heading():
    rng = np.random.default_rng(2)
    roll, pitch, yaw = rng.uniform(-3, 3, (3, 20))
    r = mag.body_to_plan(roll, pitch, yaw)
    want = Rotation.from_euler("ZYX", np.column_stack([yaw, pitch, roll])).as_matrix()
    np.testing.assert_allclose(r, want, atol=1e-12)
    v = rng.normal(size=(20, 3))
    np.testing.assert_allclose(mag.to_body_attitude(v, 0.0, 0.0, yaw), mag.to_body(v, yaw), atol=1e-12)
    np.testing.assert_allclose(mag.to_world(mag.to_body(v, yaw), yaw), v, atol=1e-12)
    # by hand: heading 90 deg maps body (1, 0, z) to plan (0, 1, z); positive pitch lowers the nose
    np.testing.assert_allclose(
        mag.to_world(np.array([1.0, 0.0, 0.3]), np.pi / 2), [0.0, 1.0, 0.3], atol=1e-12
    )
    assert mag.body_to_plan(0.0, 0.2, 0.0)[2, 0] < 0 and mag.body_to_plan(0.2, 0.0, 0.0)[2, 1] > 0


def test_world_server_attitude_request_turns_the_sensor_in_place():
    srv = WorldServer(load_scenario("lab").without_visit_scatter(), seed=0)
    srv.move(3.0, 2.0, 30.0)
    level = srv.world.field_sensor(np.array([[3.0, 2.0]]), np.radians(30.0))[0]
    assert srv.handle("ATTITUDE 10 -20 45") == "OK"
    want = srv.world.field_sensor(np.array([[3.0, 2.0]]), np.radians(45.0), np.radians(10), np.radians(-20))[
        0
    ]
    np.testing.assert_allclose(srv._state()[1], want)
    assert srv.handle("WHERE").startswith("P 3.0000 2.0000 45.00")
    srv.move(3.0, 2.0, 30.0)  # a move levels the robot again
    np.testing.assert_allclose(srv._state()[1], level)
    assert srv.handle("ATTITUDE 1 2").startswith("E bad request")
    assert srv.handle("ATTITUDE nan 0 0").startswith("E bad request")


# ----------------------------------------------------------------------------------------- end to end


def clean_spot(world) -> tuple[float, float]:
    """A grid point whose field is closest to the site's Earth field: away from steel, as a user picks."""
    g = world.grid_points(1.0)
    f = np.linalg.norm(world.field_world(g), axis=1)
    i = int(np.argmin(np.abs(f - world.scenario.site.total_field_ut)))
    return float(g[i, 0]), float(g[i, 1])


def _wired(monkeypatch):
    import magfuse.cli

    assert "magfuse.calibrate" in magfuse.cli._VERB_MODULES  # the verb is wired into the one command
    return magfuse.cli.main


@pytest.fixture(scope="module")
def lab_board():
    with SimBoard(load_scenario("lab").without_visit_scatter(), seed=3) as board:  # checked against truth
        yield board


def test_magfuse_calibrate_recovers_the_robot_iron_and_the_board_reports_the_true_field(
    lab_board, tmp_path, monkeypatch, capsys
):
    main = _wired(monkeypatch)
    board = lab_board
    scn, world = board.server.scn, board.server.world
    robot = RobotClient(board.robot_url)
    spot = clean_spot(world)
    robot.move(*spot, 75.0)  # the dance happens here, in the local field of this spot
    local = float(np.linalg.norm(world.field_world(np.array([spot]))[0]))
    db, png = tmp_path / "s.sqlite", tmp_path / "calib.png"
    argv = [
        "calibrate",
        "--port",
        board.port,
        "--robot",
        board.robot_url,
        "--db",
        str(db),
        "--plot",
        str(png),
    ]
    assert main([*argv, "--field-ut", f"{local:.4f}"]) == 0
    out = capsys.readouterr().out
    assert "calibrated (least squares)" in out and "26 of 26 directions" in out and "calibration 1" in out
    assert png.read_bytes()[:4] == b"\x89PNG"
    with Store.open(db, create=False) as st:
        (c,) = st.calibrations(str(board.board_id))
    # the scenario's robot iron, within the fit's tolerances
    assert np.abs(c.A - np.array(scn.robot.soft_iron)).max() < A_TOL
    assert np.abs(c.b - np.array(scn.robot.hard_iron_ut)).max() < B_TOL
    assert c.quality["spread_after"] < 0.01 and c.quality["directions_missing"] == []

    with BoardLink(board.port) as link:
        link.hello()
        for i, (x, y, h) in enumerate([(2.0, 5.0, 0.0), (7.5, 1.5, 200.0), (10.0, 6.0, 300.0)]):
            robot.move(x, y, h)
            link.clear_heading()  # the robot turned on its way here: no heading until it gives the new one
            fp = link.sample(100 + i)
            m = fp["mag"]
            assert m["calibrated"] and not m["world_frame"]
            truth_body = mag.to_body(world.field_world(np.array([[x, y]])), np.radians(h))[0]
            assert np.abs(np.array(m["mean_nt"]) / 1000 - truth_body).max() < E2E_FIELD_TOL
            # the raw counts stay raw: the host recomputes the uncorrected reading from them
            raw_ut, _ = cal.counts_to_ut(m["raw"], m["gain"])
            sensor = world.field_sensor(np.array([[x, y]]), np.radians(h))[0]
            assert np.abs(raw_ut.mean(axis=0) - sensor).max() < E2E_FIELD_TOL
            link.set_heading(h, age_ms=5)  # the robot's heading: the next point is in the plan's frame
            fp = link.sample(200 + i)
            m = fp["mag"]
            assert m["calibrated"] and m["world_frame"]
            truth = world.field_world(np.array([[x, y]]))[0]
            assert np.abs(np.array(m["mean_nt"]) / 1000 - truth).max() < E2E_FIELD_TOL
    robot.close()


def test_a_failed_dance_writes_nothing_to_the_board_or_the_store(lab_board, tmp_path, monkeypatch, capsys):
    main = _wired(monkeypatch)
    board = lab_board
    with BoardLink(board.port) as link:
        link.hello()
        link.clear_calibration()
    db = tmp_path / "s.sqlite"
    rc = main(
        ["calibrate", "--port", board.port, "--robot", board.robot_url, "--samples", "20", "--db", str(db)]
    )
    err = capsys.readouterr().err
    assert (
        rc == 2
        and err.startswith("magfuse: error: only 20 valid magnetometer samples")
        and err.count("\n") == 1
    )
    assert not db.exists()  # not even an empty store: it is made only for a calibration to keep
    with BoardLink(board.port) as link:
        link.hello()
        assert not link.sample(1)["mag"]["calibrated"]
        # and without a calibration the node will not take a heading
        with pytest.raises(UserError, match="NOT_SUPPORTED: no calibration on this board"):
            link.set_heading(90.0)


def test_heading_errors_are_one_sentence_and_never_reach_the_board(lab_board, monkeypatch):
    board = lab_board
    with BoardLink(board.port) as link:
        link.hello()
        sent = []
        monkeypatch.setattr(link, "send", lambda *a: sent.append(a) or 0)
        for deg, age, text in [
            (float("nan"), 0, "finite number of degrees"),
            (400.0, 0, "outside -360..360"),
            (10.0, 2001, "stale: measured 2001 ms ago"),
            (10.0, -1, "whole number of milliseconds"),
        ]:
            with pytest.raises(UserError, match=text):
                link.set_heading(deg, age)
        with pytest.raises(UserError, match="not a finite number"):
            link.set_calibration(np.eye(3) * np.nan, [0, 0, 0])
        with pytest.raises(UserError, match="singular or mirrors"):
            link.set_calibration(np.zeros((3, 3)), [0, 0, 0])
        assert sent == []


def test_calibrate_refuses_bad_options_before_touching_anything(tmp_path, monkeypatch, capsys):
    main = _wired(monkeypatch)
    db = tmp_path / "s.sqlite"
    assert main(["calibrate", "--port", "/nonexistent/tty", "--field-ut", "-3", "--db", str(db)]) == 2
    assert "--field-ut must be the local field strength" in capsys.readouterr().err
    assert main(["calibrate", "--port", "/nonexistent/tty", "--robot", "tcp://x", "--db", str(db)]) == 2
    assert "--robot must be sim://HOST:PORT" in capsys.readouterr().err
    assert main(["calibrate", "--port", "/nonexistent/tty", "--db", str(db)]) == 2
    assert "cannot open serial port /nonexistent/tty" in capsys.readouterr().err
    assert not db.exists()
