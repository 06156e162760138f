"""The people and robots moving about (docs/simulator.md, "People"): a shadowing field per anchor with the
stated rms, decorrelating over its time scale, continuous in space and time, absent at 0.

The lab with 5 dB of people (the size that brings its RSSI-only error to the paper's): the built-in
lab-day, the lab by day, a variant whose [variant.radio] adds them (magfuse.sim.variant). Seeds fixed: world
seeds 0-5, point sets from default_rng(7), default_rng(8).
"""

from __future__ import annotations

import copy
import tomllib
from dataclasses import replace
from importlib import resources

import numpy as np
import pytest

from magfuse.errors import UserError
from magfuse.sim import ScenarioError, World, load_scenario
from magfuse.sim.radio import RadioModel
from magfuse.sim.scenario import parse_scenario

_lab = load_scenario("lab")
LAB = replace(_lab, radio=replace(_lab.radio, people_db=5.0))
R = LAB.radio


def points(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(0, LAB.width_m, n), rng.uniform(0, LAB.depth_m, n)])


def test_the_room_has_no_people():
    room = load_scenario("room")
    assert room.radio.people_db == 0
    assert np.all(RadioModel(room, 0).people(points(50, 7), 123.0) == 0)


def test_rms_is_people_db_over_space_and_time():
    radio = RadioModel(LAB, 0)
    xy = points(2000, 7)
    times = np.arange(12) * 20 * R.people_time_s  # far apart: independent looks at the field
    h = np.stack([radio.people(xy, t) for t in times])
    rms = float(np.sqrt((h**2).mean()))
    # The bilinear 10 cm lattice loses a few per cent of the variance between its nodes.
    assert 0.9 * R.people_db < rms < 1.05 * R.people_db
    assert abs(float(h.mean())) < 0.1 * R.people_db


def test_it_decorrelates_over_its_time_scale():
    xy = points(1500, 8)
    tau_s = R.people_time_s * np.array([0.1, 1.0, 6.0, 10.0, 15.0])
    rho = np.zeros((6, len(tau_s)))
    for seed in range(6):
        radio = RadioModel(LAB, seed)
        h0 = radio.people(xy, 1000.0)
        for j, tau in enumerate(tau_s):
            h1 = radio.people(xy, 1000.0 + tau)
            rho[seed, j] = np.mean(h0 * h1) / np.sqrt(np.mean(h0**2) * np.mean(h1**2))
    mean = rho.mean(axis=0)
    assert mean[0] > 0.97  # 6 s on: the same people in the same places
    assert 0.4 < mean[1] < 0.8  # exp(-1/2) = 0.61 over realisations
    assert np.all(np.abs(mean[2:]) < 0.25)  # minutes on: others, elsewhere


def test_continuous_in_space_and_time():
    radio = RadioModel(LAB, 1)
    xy = points(400, 7)
    h = radio.people(xy, 500.0)
    step = radio.people(xy + [0.001, 0.0], 500.0) - h
    later = radio.people(xy, 500.1) - h
    assert np.abs(step).max() < 0.25  # dB over 1 mm
    assert np.abs(later).max() < 0.1  # dB over 0.1 s
    # and one point at a time reads the same world as a batch of them
    assert np.allclose([radio.people(p[None], 500.0)[0] for p in xy[:5]], h[:5])


def test_absent_at_zero_and_leaves_every_other_part_alone():
    none = RadioModel(replace(LAB, radio=replace(R, people_db=0.0)), 2)
    some = RadioModel(LAB, 2)
    xy = points(300, 7)
    t = np.linspace(0, 3600, len(xy))
    assert np.all(none.people(xy, t) == 0)
    with_people = some.mean_rssi(xy, 0.3, t, 0.108)
    assert np.allclose(with_people - some.people(xy, t), none.mean_rssi(xy, 0.3, t, 0.108))
    assert np.std(with_people - none.mean_rssi(xy, 0.3, t, 0.108)) > 0.5 * R.people_db


def test_survey_and_test_points_see_different_people():
    """The lab's test points, half an hour after the survey, meet the people somewhere else."""
    world = World(LAB, 0)
    xy = world.test_points()
    h_survey = world.radio.people(xy, 0.0)
    h_test = world.radio.people(xy, 1800.0)
    assert np.sqrt(np.mean((h_test - h_survey) ** 2)) > R.people_db


def lab_data() -> dict:
    return tomllib.loads(resources.files("magfuse.sim").joinpath("scenarios", "lab.toml").read_text("utf-8"))


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda d: d["scenario"].update(schema_version=2), "radio.people_db needs scenario.schema_version 3"),
        (lambda d: d["radio"].update(people_db=-1.0), "radio.people_db must not be negative"),
        (lambda d: d["radio"].update(people_time_s=0.0), "radio.people_time_s must be positive"),
        (lambda d: d["radio"].update(people_corr_m="1"), "radio.people_corr_m must be float"),
    ],
)
def test_bad_people_fields_are_refused_by_name(change, message):
    d = copy.deepcopy(lab_data())
    change(d)
    with pytest.raises(ScenarioError, match=message):
        parse_scenario(d, "lab.toml")


def test_version_2_files_without_people_still_read():
    d = copy.deepcopy(lab_data())
    d["scenario"]["schema_version"] = 2
    for key in ("people_db", "people_time_s", "people_corr_m"):
        del d["radio"][key]
    assert parse_scenario(d, "lab.toml").radio.people_db == 0


def test_lab_day_is_the_lab_with_people_and_nothing_else():
    day, lab = load_scenario("lab-day"), load_scenario("lab")
    assert day.radio.people_db == 5.0 and lab.radio.people_db == 0.0
    assert (day.radio.people_time_s, day.radio.people_corr_m) == (60.0, 1.0)
    assert replace(day, name="lab", description=lab.description, source=lab.source) == LAB
    assert (day.anchors, day.obstacles, day.radio.drift_sigma_db) == (lab.anchors, lab.obstacles, 0.7)
    # so the worlds differ by the people field alone: the same shadowing, fading, drift and magnetic field
    xy, t = points(300, 7), np.linspace(0, 8 * 3600, 300)
    w_day, w_lab = World(day, 3), World(lab, 3)
    people = w_day.radio.people(xy, t)
    assert np.sqrt(np.mean(people**2)) > 4.0
    assert np.allclose(
        w_day.radio.mean_rssi(xy, 0.3, t, 0.108) - people, w_lab.radio.mean_rssi(xy, 0.3, t, 0.108)
    )
    assert np.array_equal(
        w_day.field_sensor(xy, np.zeros(len(xy))), w_lab.field_sensor(xy, np.zeros(len(xy)))
    )


def _variant(tmp_path, version: int, radio: str):
    p = tmp_path / "v.toml"
    p.write_text(
        f'[variant]\nschema_version = {version}\nname = "v"\nbase = "lab"\n[variant.radio]\n{radio}\n'
    )
    return p


def test_a_variant_changes_the_people_of_its_base(tmp_path):
    v = load_scenario(_variant(tmp_path, 2, "people_db = 3\npeople_time_s = 120.0"))
    assert (v.radio.people_db, v.radio.people_time_s, v.radio.people_corr_m) == (3.0, 120.0, 1.0)
    assert replace(v.radio, people_db=0.0, people_time_s=60.0) == load_scenario("lab").radio
    # a variant of lab-day keeps lab-day's people where it changes none of them
    p = tmp_path / "w.toml"
    p.write_text(
        '[variant]\nschema_version = 2\nname = "w"\nbase = "lab-day"\n[variant.radio]\npeople_corr_m = 2.0\n'
    )
    w = load_scenario(p)
    assert (w.radio.people_db, w.radio.people_corr_m) == (5.0, 2.0)


@pytest.mark.parametrize(
    "version, radio, message",
    [
        (1, "people_db = 5.0", "variant.radio needs variant.schema_version 2"),
        (3, "people_db = 5.0", "variant.schema_version is 3; this magfuse reads variant versions 1 and 2"),
        (2, "shadowing_sigma_db = 3.0", "variant.radio.shadowing_sigma_db is not a key a variant may change"),
        (2, "people_db = -1.0", "variant.radio.people_db must not be negative"),
        (2, "people_time_s = 0", "variant.radio.people_time_s must be positive"),
        (2, 'people_corr_m = "1"', "variant.radio.people_corr_m must be float"),
    ],
)
def test_bad_variant_radio_is_refused_in_one_sentence(tmp_path, version, radio, message):
    with pytest.raises(UserError, match=message) as exc:
        load_scenario(_variant(tmp_path, version, radio))
    assert "\n" not in str(exc.value)


def test_a_radio_that_is_not_a_table_is_refused(tmp_path):
    p = tmp_path / "v.toml"
    p.write_text('[variant]\nschema_version = 2\nname = "v"\nbase = "lab"\nradio = 5\n')
    with pytest.raises(UserError, match=r"\[variant.radio\] must be a table"):
        load_scenario(p)


def test_the_cli_refuses_a_bad_variant_radio_in_one_sentence_and_writes_nothing(tmp_path, capsys):
    from magfuse.cli import main

    bad = _variant(tmp_path, 2, "drift_sigma_db = 2.0")
    out = tmp_path / "plan.csv"
    assert main(["plan", "grid", "--scenario", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "variant.radio.drift_sigma_db is not a key a variant may change" in err and "\n" not in err
    assert not out.exists()
    assert main(["plan", "grid", "--scenario", "lab-day", "--out", str(out)]) == 0 and out.is_file()
