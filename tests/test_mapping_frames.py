"""The 2D Helmert transform between a robot's local frame and the site frame (magfuse.mapping.frames)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from magfuse import cli
from magfuse.mapping.drive import DriveSamples
from magfuse.mapping.frames import Helmert, HelmertError, fit_helmert, read_control_points, survey_frame


def _truth(scale, rot_deg, shift) -> Helmert:
    return Helmert(scale, math.radians(rot_deg), shift, np.zeros(1), 1)


@settings(max_examples=40, deadline=None)
@given(
    rot=st.floats(-179.0, 179.0),
    scale=st.floats(0.5, 2.0),
    tx=st.floats(-50.0, 50.0),
    ty=st.floats(-50.0, 50.0),
    n=st.integers(4, 12),
    seed=st.integers(0, 2**32 - 1),
)
def test_recovers_rotation_scale_and_shift_from_noisy_control_points(rot, scale, tx, ty, n, seed):
    rng = np.random.default_rng(seed)
    local = rng.uniform(-6.0, 6.0, (n, 2))
    local[:2] = [[-5.0, -4.0], [5.0, 4.0]]  # the control points span the site, as a surveyor picks them
    truth = _truth(scale, rot, (tx, ty))
    site = truth.apply(local) + rng.normal(0.0, 0.002, (n, 2))  # 2 mm noise on the site coordinates
    h = fit_helmert(local, site)
    assert abs(h.scale - scale) < 1e-3
    assert abs((h.rotation_deg - rot + 180.0) % 360.0 - 180.0) < 0.1
    assert math.hypot(h.shift[0] - tx, h.shift[1] - ty) < 0.01
    # what matters for a map: every local point lands within 1 cm of where it belongs
    probe = rng.uniform(-6.0, 6.0, (50, 2))
    assert np.hypot(*(h.apply(probe) - truth.apply(probe)).T).max() < 0.01
    assert h.residuals_m.shape == (n,) and h.rms_m < 0.01


def test_two_points_fit_exactly_and_collinear_points_are_fine():
    truth = _truth(1.25, 30.0, (3.0, -2.0))
    local = np.array([[0.0, 0.0], [4.0, 0.0]])
    h = fit_helmert(local, truth.apply(local))
    assert h.residuals_m == pytest.approx([0.0, 0.0], abs=1e-9)
    assert h.rotation_deg == pytest.approx(30.0) and h.scale == pytest.approx(1.25)
    line = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [5.0, 5.0]])
    h = fit_helmert(line, truth.apply(line) + [[0.01, 0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]])
    assert h.scale == pytest.approx(1.25, abs=0.01) and h.rms_m > 0  # the residual shows the bad point


@pytest.mark.parametrize(
    "local, site, says",
    [
        ([[1.0, 2.0]], [[3.0, 4.0]], "at least 2 control points"),
        ([[1.0, 2.0], [1.0, 2.0]], [[0.0, 0.0], [5.0, 0.0]], "points 1 and 2 coincide in the local frame"),
        ([[0.0, 0.0], [3.0, 0.0], [0.0, 0.0]], [[0.0, 0.0], [3.0, 0.0], [1.0, 1.0]], "points 1 and 3"),
        ([[0.0, 0.0], [3.0, 0.0]], [[1.0, 1.0], [1.0, 1.0]], "coincide in the site frame"),
        ([[0.0, 0.0], [np.nan, 0.0]], [[1.0, 1.0], [2.0, 1.0]], "finite"),
    ],
)
def test_degenerate_control_points_are_refused(local, site, says):
    with pytest.raises(HelmertError, match=says):
        fit_helmert(local, site)


def test_control_point_file_and_the_frame_verb(tmp_path, capsys):
    good = tmp_path / "control.csv"
    good.write_text("local_x,local_y,site_x,site_y\n# corner marks\n0,0,10,5\n4,0,10,9\n0,3,7,5\n")
    h = read_control_points(good)
    assert h.rotation_deg == pytest.approx(90.0) and h.scale == pytest.approx(1.0)
    assert cli.main(["map", "frame", "--control", str(good)]) == 0
    out = capsys.readouterr().out
    assert "rotation 90.0000 deg" in out and "3 control points" in out
    bad = tmp_path / "bad.csv"
    bad.write_text("x,y\n1,2\n")
    assert cli.main(["map", "frame", "--control", str(bad)]) == 2
    assert "must begin with the header local_x,local_y,site_x,site_y" in capsys.readouterr().err
    dup = tmp_path / "dup.csv"
    dup.write_text("local_x,local_y,site_x,site_y\n0,0,1,1\n0,0,2,2\n")
    assert cli.main(["map", "frame", "--control", str(dup)]) == 2
    assert "coincide in the local frame" in capsys.readouterr().err


def test_a_local_drive_moves_into_the_site_frame_with_its_headings_and_field():
    h = _truth(1.0, 90.0, (10.0, 0.0))
    d = DriveSamples(
        anchor_ids=(1,),
        anchor_xyz=[[0.0, 0.0, 0.0]],
        rssi_t_s=[0.0],
        rssi_xy=[[1.0, 0.0]],
        rssi_heading_deg=[0.0],
        rssi_anchor=[1],
        rssi_dbm=[-50],
        mag_t_s=[0.0, 0.1],
        mag_xy=[[1.0, 0.0], [1.0, 0.0]],
        mag_heading_deg=[0.0, 0.0],
        mag_ut=[[20.0, 0.0, -40.0], [20.0, 0.0, -40.0]],
        mag_calibrated=[True, True],
        mag_world_frame=[False, True],
        frame="local",
    )
    s = d.moved(h.apply, h.rotation_deg)
    assert s.frame == "site"
    assert s.rssi_xy[0] == pytest.approx([10.0, 1.0])
    assert s.mag_heading_deg == pytest.approx([90.0, 90.0])
    assert s.mag_ut[0] == pytest.approx([20.0, 0.0, -40.0])  # the body frame turns with the robot
    assert s.mag_ut[1] == pytest.approx([0.0, 20.0, -40.0])  # a local-frame vector turns with the frame
    assert s.mag_world_ut()[0] == pytest.approx(s.mag_world_ut()[1])


def test_the_frame_a_survey_names():
    assert survey_frame(None) == "site"
    assert survey_frame("frame: local\nmap: rule bin") == "local"
    assert survey_frame(_truth(1.0, 0.0, (0.0, 0.0)).to_text()) == "site"
