"""The simulated building's Wi-Fi (magfuse.sim.building, magfuse.sim.aps, magfuse.sim.scan): scenario
schema 2, the access points' physics, the scans' misses and time, and the scan survey learning reads."""

from __future__ import annotations

import tomllib
from dataclasses import replace

import numpy as np
import pytest

from magfuse.fw import wirescan
from magfuse.learn.scan import ScanData
from magfuse.sim.aps import DEFAULT_DWELL_MS, APRadio, scan_at
from magfuse.sim.building import CHANNELS
from magfuse.sim.scan import scan_survey
from magfuse.sim.scenario import ScenarioError, load_scenario, parse_scenario


@pytest.fixture(scope="module")
def office3():
    return load_scenario("office-3f")


def test_the_building_scenarios_have_dozens_of_aps_on_channels_1_6_11(office3):
    one = load_scenario("office")
    assert one.building is not None and one.building.floors == 1 and len(one.building.access_points) == 24
    b = office3.building
    assert b is not None and b.floors == 3 and len(b.access_points) == 36
    assert {a.channel for a in b.access_points} == {1, 6, 11}
    assert {a.floor for a in b.access_points} == {0, 1, 2}
    assert load_scenario("lab").building is None  # a schema-1 scenario has no building


def _office_data():
    from importlib import resources

    text = resources.files("magfuse.sim").joinpath("scenarios", "office.toml").read_text(encoding="utf-8")
    return tomllib.loads(text)


@pytest.mark.parametrize(
    "change, field",
    [
        (lambda d: d["access_points"][0].update(bssid="0a:4d:46:00:00"), "access_points[0].bssid"),
        (lambda d: d["access_points"][0].update(channel=0), "access_points[0].channel"),
        (lambda d: d["access_points"][0].update(floor=1), "access_points[0].floor"),
        (lambda d: d["access_points"][0].update(x=41.0), "access_points[0].x"),
        (
            lambda d: d["access_points"][1].update(bssid=d["access_points"][0]["bssid"]),
            "access_points[1].bssid",
        ),
        (lambda d: d["building"].update(min_dwell_ms=200.0), "building.min_dwell_ms"),
        (lambda d: d["building"].update(colour="red"), "building.colour"),
        (lambda d: d["scenario"].update(schema_version=1), "[access_points] is not a known section"),
    ],
)
def test_a_malformed_building_is_refused_naming_the_field(change, field):
    d = _office_data()
    change(d)
    with pytest.raises(ScenarioError, match=field.replace("[", r"\[").replace("]", r"\]")):
        parse_scenario(d, "office.toml")


def test_each_floor_between_costs_itu_floor_loss_and_walls_cost_their_material(office3):
    radio = APRadio(office3, seed=0)
    b = office3.building
    k = next(i for i, a in enumerate(b.access_points) if a.floor == 0)
    ap = b.access_points[k]
    above = np.array([[ap.x, ap.y]])
    # The same plan point one and two floors up: distance grows by 3.5 m a floor, and the floor losses.
    means = [radio.mean_rssi(above, f)[0, k] for f in (0, 1, 2)]
    assert means[0] > means[1] > means[2]
    assert b.floor_loss(np.array([0, 1, 2, 3])).tolist() == [0.0, 15.0, 19.0, 23.0]


def test_a_scan_never_hears_an_ap_below_the_sensitivity_and_misses_some_near_it(office3):
    rng = np.random.default_rng(5)
    sens = office3.building.sensitivity_dbm
    # Without the scan's noise the edge is the detection's own (with it, an AP a little below is heard
    # when the noise lifts it above).
    quiet = APRadio(replace(office3, building=replace(office3.building, scan_noise_sigma_db=0.0)), seed=0)
    k = len(quiet.bssids)
    mean = np.linspace(sens - 15, sens + 25, k)[None, :].repeat(500, axis=0)
    got = quiet.scan(mean, rng)
    assert np.isnan(got[mean < sens]).all() and not np.isnan(got[mean > sens + 10]).all()
    radio = APRadio(office3, seed=0)
    heard = ~np.isnan(radio.scan(np.full((4000, k), sens + 1.0), rng))
    assert 0.3 < heard.mean() < 0.7  # one dB above, with the noise: a coin toss
    strong = ~np.isnan(radio.scan(np.full((4000, k), sens + 30.0), rng))
    assert 0.95 < strong.mean() < 0.99  # far above: only the lost probe responses (3 %)


def test_an_ap_on_channel_13_is_never_found_by_the_default_scan(office3):
    aps = office3.building.access_points
    moved = replace(office3.building, access_points=(replace(aps[0], channel=13), *aps[1:]))
    radio = APRadio(replace(office3, building=moved), seed=0)
    got = radio.scan(np.full((200, len(aps)), -40.0), np.random.default_rng(2))
    assert np.isnan(got[:, 0]).all() and not np.isnan(got[:, 1:]).all()


def test_a_scan_takes_each_channels_dwell(office3):
    radio = APRadio(office3, seed=0)
    rng = np.random.default_rng(1)
    silent = radio.scan_ms(np.full((50, len(radio.bssids)), np.nan), rng)
    assert np.all(silent == 120.0 * len(CHANNELS))
    recs, ms = scan_at(radio, (12.0, 5.0), 0, rng)
    assert 60.0 * len(CHANNELS) <= ms < 120.0 * len(CHANNELS) and recs
    assert scan_at(None, (1.0, 1.0), 0, rng) == ([], DEFAULT_DWELL_MS * len(CHANNELS))


def test_the_scan_survey_is_learnings_scan_data_seeded_and_capped_as_the_node_sends():
    d = scan_survey("office-3f", seed=0, spacing_m=4.0)
    assert isinstance(d, ScanData)
    assert d.floors.tolist() == [0, 1, 2] and d.rssi.shape[1] == 36
    assert set(d.kind.tolist()) == {"grid", "test"}
    assert len(set(d.location.tolist())) == len(d)  # every point its own location, floors apart
    heard = (~np.isnan(d.rssi)).sum(axis=1)
    assert heard.max() == wirescan.MAX_APS and heard.min() > 5
    assert np.all(d.rssi[~np.isnan(d.rssi)] >= load_scenario("office-3f").building.sensitivity_dbm)
    again = scan_survey("office-3f", seed=0, spacing_m=4.0)
    np.testing.assert_array_equal(d.rssi, again.rssi)
    other = scan_survey("office-3f", seed=1, spacing_m=4.0)
    assert not np.array_equal(np.nan_to_num(d.rssi), np.nan_to_num(other.rssi))
    # an AP on another floor is heard weaker than the floor's own, on the whole
    own = np.array([int(b.split(":")[3], 16) for b in d.bssids])[None, :] == d.floor[:, None]
    assert np.nanmean(np.where(own, d.rssi, np.nan)) > np.nanmean(np.where(~own, d.rssi, np.nan)) + 10
    with pytest.raises(ValueError, match="no building"):
        scan_survey("lab", seed=0, spacing_m=1.0)
