"""The position head's field-map filter on the node (firmware/lib/trackfield.py): its host twin
(magfuse.fieldmatch.NodeFilter, the same class under CPython) gives tests/vectors/track.json's field cases
exactly (the MicroPython ports: tests/test_track.py); what it does on a walk: the field brings the biased
fixes onto the path, as the numpy prototype's does; its bounds."""

from __future__ import annotations

import json
import struct
import sys
from binascii import crc32
from dataclasses import replace

import numpy as np
import pytest
from conftest import ROOT, VECTORS

from magfuse import fieldmatch as fm
from magfuse import track as twin
from magfuse.fw import mlpq, trackcompass, trackfield, trackfieldpart, trackheap, wirepos

sys.path.insert(0, str(ROOT / "tools"))
sys.path.insert(0, str(ROOT / "tests"))
import gen_track_vectors  # noqa: E402
from test_fieldmatch import floor, synthetic_tracks  # noqa: E402

DATA = json.loads((VECTORS / "track.json").read_text())


def test_the_host_twin_gives_the_vectors_field_cases_exactly():
    """NodeFilter builds the vectors' spec from the generator's map (node_spec) and, fed the fixes in metres
    and the fields in uT (NaN for a component not used), gives the node's integers step for step."""
    filt, fmap = gen_track_vectors._field_filter()
    assert filt == DATA["field_filter"]
    spec = DATA["field_filter"]["spec"]
    p = fm.MatchParams(temperature=0.5, field_temperature=spec[10], field_sigma_ut=tuple(spec[9]), q=0.01)
    for case in DATA["field_cases"]:
        twin = fm.NodeFilter(fmap, p, DATA["field_filter"]["cov"])
        for s, want in zip(case["steps"], case["expected"], strict=True):
            m = s["m"]
            b = [np.nan] * 3 if m[5] == 0 else [v / 1000 for v in m[2:5]]
            if m[5] == 1:
                b[0] = b[1] = np.nan
            odo = None if s["odo_mm"] is None else (s["odo_mm"][0] / 1000, s["odo_mm"][1] / 1000)
            x, y, cov, flags = twin.step((m[0] / 1000, m[1] / 1000), b, s["dt_ms"] / 1000, odo)
            assert list(twin.f.out) == want
            assert (x, y, flags) == (want[0] / 1000, want[1] / 1000, want[5])


def test_the_field_cases_cover_restarts_outliers_turns_and_odometry():
    flags = [o[5] for c in DATA["field_cases"] for o in c["expected"]]
    assert all(f & wirepos.FLAG_FILTERED for f in flags)
    assert any(f & wirepos.FLAG_OUTLIER for f in flags)
    assert any(
        i > 0 and o[5] & wirepos.FLAG_REINIT for c in DATA["field_cases"] for i, o in enumerate(c["expected"])
    )
    uses = {s["m"][5] for c in DATA["field_cases"] for s in c["steps"]}
    assert uses == {0, 1, 3}
    odo = [s["odo_mm"] is not None for c in DATA["field_cases"] for s in c["steps"]]
    assert any(odo) and not all(odo)


def test_the_node_filter_follows_the_path_the_biased_fixes_miss():
    """test_fieldmatch's biased walks with odometry on a 0.2 m lattice: the node's integer filter matching
    the field ends near the true path, as the numpy prototype does; without the field it stays on the bias."""
    survey = floor(4.0, 3.0, 0.2)
    lat = fm.Lattice.around(survey, 0.2, 0.2)
    fmap = fm.FieldMap.from_survey(lat, survey, gen_track_vectors.field_ut(survey))
    pred, xy, field, tracks, odo = synthetic_tracks(3, seed=1)
    field = gen_track_vectors.field_ut(xy) + np.random.default_rng(3).normal(0, 0.1, field.shape)
    fixes = fm.Fixes.position(pred, (0.2, 0.0, 0.2))
    p = fm.MatchParams(temperature=0.5, field_sigma_ut=fm.field_sigma(fmap, field, xy), field_temperature=0.5)
    p = replace(p, q=0.002)
    node = fm.evaluate(fmap, p, fixes, field, xy, tracks, odo, node=True)
    proto = fm.evaluate(fmap, p, fixes, field, xy, tracks, odo)
    alone = fm.evaluate(fmap, replace(p, field_temperature=0.0), fixes, field, xy, tracks, odo, node=True)
    assert node.per_fix["median"] > 0.5 and alone.filtered["median"] > 0.4
    assert node.filtered["median"] < 0.15 and proto.filtered["median"] < 0.15
    assert max(float(np.median(e[-10:])) for e in node.err_filt) < 0.15


def test_a_lattice_beyond_the_node_s_bounds_is_refused():
    spec = list(DATA["field_filter"]["spec"])
    spec[5], spec[6] = bytes.fromhex(spec[5]), spec[6]
    for nx, ny in ((trackfield.SIDE_MAX + 1, 4), (4, trackfield.SIDE_MAX + 1), (64, 41)):
        s = list(spec)
        s[3], s[4] = nx, ny
        with pytest.raises(ValueError, match="larger than the filter takes"):
            trackfield.FieldFilter(tuple(s), tuple(DATA["field_filter"]["params"]), (0.1, 0.0, 0.1))


def test_the_turn_rule_drops_the_horizontal_field_beyond_five_degrees():
    f = gen_track_vectors.field_filter(DATA["field_filter"])
    assert f.turned(1000)  # no previous heading
    assert not f.turned(1400)
    assert f.turned(2000)
    assert not f.turned(1700)
    assert f.turned(1700, 90) and not f.turned(1700, -80)  # the odometry's dtheta, mrad
    assert f.turned(35900) and not f.turned(200)  # then 359 -> 2 deg across 0: 3 deg
    assert f.turned(None) and f.turned(0)  # not known: a turn
    f.reset()
    assert f.turned(0)


# ------------------------------------------------------------------------------- the artifact's part


def _recrc(b: bytes) -> bytes:
    return b[:-4] + struct.pack("<I", crc32(b[:-4]) & 0xFFFFFFFF)


def _position_fm():
    rng = np.random.default_rng(20261218)
    return gen_track_vectors._models(rng)[4]


def test_the_field_part_is_version_10_and_the_spec_the_filter_takes():
    """A bundle's track["field"] makes export write version 10, its part read back (mlpq, the loader) as
    the spec node_spec made; without it the same model is version 7, with the compass alone version 9,
    and both parts keep the compass's part as version 9 has it."""
    pos = mlpq.Model(bytes.fromhex(DATA["models"]["position"]))
    comp = mlpq.Model(bytes.fromhex(DATA["models"]["position_compass"]))
    assert (pos.version, comp.version) == (mlpq.VERSION, trackcompass.VERSION) and pos.track[11] is None
    for name, has_compass in (("position_field", False), ("position_field_compass", True)):
        m = mlpq.Model(bytes.fromhex(DATA["models"][name]))
        assert m.version == trackfieldpart.VERSION == 10
        assert (m.track[10] is not None) == has_compass
        if has_compass:
            assert list(m.track[10]) == list(comp.track[10])
        spec = DATA["field_filter"]["spec"]
        f = m.track[11]
        assert [f[0], f[1], f[2], f[3], f[4]] == spec[:5] and f[5].hex() == spec[5] and list(f[6]) == spec[6]
        assert [list(f[7]), list(f[8]), list(f[9]), f[10]] == spec[7:]
        assert m.predict([-60.0] * 5 + [20.0, -40.0]) == pos.predict([-60.0] * 5 + [20.0, -40.0])


def test_the_heap_account_counts_the_field_filter_in_the_kalman_filter_s_place():
    m = mlpq.Model(bytes.fromhex(DATA["models"]["position_field"]))
    f = m.track[11]
    assert trackheap.of_model(m) == trackheap.field_bytes(f[3], f[4], len(f[6]) // 3)
    both = mlpq.Model(bytes.fromhex(DATA["models"]["position_field_compass"]))
    assert trackheap.of_model(both) == trackheap.of_model(m) + trackheap.compass_bytes(True)
    assert trackheap.of_model(m) > trackheap.of_model(mlpq.Model(bytes.fromhex(DATA["models"]["position"])))


def test_a_damaged_field_part_is_refused_in_one_sentence():
    art = bytes.fromhex(DATA["models"]["position_field"])
    n_free = len(mlpq.Model(art).track[11][6]) // 3
    at = art.index(struct.pack("<BBBH", 0, 31, 21, n_free))  # its header after the anchors
    body = len(art) - 4 - 3 * n_free - (31 * 21 + 7) // 8 - trackfieldpart.PART_BYTES
    mask = body + trackfieldpart.PART_BYTES
    assert art[mask] == 0xFF
    cases = [
        (art[:mask] + b"\xfe" + art[mask + 1 :], "free squares are not its header's"),  # one square less
        (art[: at + 1] + bytes([65]) + art[at + 2 :], "corrupt or truncated"),  # a lattice 65 wide
    ]
    for off, value, msg in (
        (0, struct.pack("<H", 5), "lattice out of range"),  # h_mm 5
        (22, struct.pack("<H", 0), "offset, scale or sigma out of range"),  # a scale of 0 nT
        (40, struct.pack("<f", 9.0), "temperature out of range"),
    ):
        cases.append((art[: body + off] + value + art[body + off + len(value) :], msg))
    for bad, msg in cases:
        with pytest.raises(ValueError, match=msg):
            mlpq.Model(_recrc(bad))


def test_export_refuses_a_field_map_the_node_cannot_take():
    from magfuse.errors import UserError
    from magfuse.export import int8_artifact

    fm_ = _position_fm()
    _, fmap = gen_track_vectors._field_filter()
    sec = fm.section(fmap, fm.MatchParams(field_sigma_ut=(0.3, 0.3, 0.3), field_temperature=0.5))
    big = dict(sec, nx=70, free=[i for i in sec["free"]])
    for track, msg in (
        ({"field": big}, "larger than the node's filter takes"),
        ({"field": {"nx": 3}}, "needs h_m, x0_m"),
        ({"field": dict(sec, free=sec["free"][::-1])}, "malformed"),
    ):
        fm_.track = track
        with pytest.raises(UserError, match=msg):
            int8_artifact(fm_)


# --------------------------------------------------------------------------------------------- the node


def _room_field_model() -> bytes:
    """test_track's seeded position model for the room with the field map's part: the map of the room's
    survey grid (world seed 1, _node_track's) on its 0.2 m lattice, in the plan frame, as the node's
    uncalibrated sensor measures it."""
    from test_track import _node_model

    from magfuse.learn.dataset import Dataset
    from magfuse.sim import World, load_scenario
    from magfuse.sim import magnetic as mag

    scn = load_scenario("room")
    d = Dataset.from_sim(World(scn, seed=1).paper_survey())  # the world _node_track's node is in
    lat = fm.Lattice.around(scn.grid_points(), 0.2, scn.survey.grid_step_m)
    # the field as the node's sensor gives it: _node_track's node has no calibration (its robot's iron in)
    seen = mag.apply_iron(
        np.asarray(d.mag), np.asarray(scn.robot.soft_iron), np.asarray(scn.robot.hard_iron_ut)
    )
    fmap = fm.FieldMap.from_survey(lat, d.xy, mag.to_world(seen, np.radians(scn.robot.heading_deg)))
    sec = fm.section(fmap, fm.MatchParams(field_sigma_ut=(0.5, 0.5, 0.3), field_temperature=0.5))
    return _node_model("room", False, field=sec)


def test_the_node_filters_its_fixes_with_the_field_map_as_the_twin_does():
    """A simulated node (room) running a version-10 position model with MODE_FILTER and odometry (its
    dtheta a turn: Bz alone at that fix; no SET_HEADING: the window's field is in the sensor frame, Bz
    alone throughout): every POSITION is what the host twin's field filter (the node's class, fed as
    positioning and track.Tracker feed it: given(), then the step) makes of the same fixes and fields (recomputed from their FINGERPRINTs), with
    the same dt and odometry; and the field moved the track (the same filter without the field differs)."""
    from test_track import _node_track

    from magfuse.fw import features as fwf

    art = _room_field_model()
    model = mlpq.Model(art)
    assert model.version == trackfieldpart.VERSION and model.track[11] is not None
    events = _node_track("room", art, (2.0, 1.8), 10, {3, 4, 7})
    f = twin.filter_for(model)
    blind = twin.filter_for(model)  # the same filter never given a field
    assert isinstance(f, trackfield.FieldFilter)
    odo, last, n, differ = None, None, 0, 0
    for ev in events:
        if ev[0] == "odo":
            odo = ev[1] if odo is None else (odo[0] + ev[1][0], odo[1] + ev[1][1])
            f.turn += 0.1  # _node_track's dtheta, as positioning sums it
            continue
        _, p, fp = ev
        rssi, mag = fwf.from_fingerprint(fp, model.anchor_ids)
        x, y = model.predict(fwf.vector(model.feature_set, rssi, mag, model.floor_dbm))
        dt_ms = 0 if last is None else wirepos.ticks_diff(p["t_ms"], last)
        last = p["t_ms"]
        m = f.given(mag, None)  # as positioning gives it, then track.Tracker's run()
        m[0], m[1] = round(x * 1000), round(y * 1000)
        got = f.step(m, dt_ms / 1000, odo)
        alone = blind.step(blind.measure(x, y, None, False), dt_ms / 1000, odo)
        differ += abs(got[0] - alone[0]) + abs(got[1] - alone[1]) > 0.01
        odo = None
        n += 1
        assert mag is not None
        assert p["flags"] & wirepos.FLAG_FILTERED and p["flags"] & 0x70 == got[3], (p, got)
        assert (round(got[0] * 1000), round(got[1] * 1000)) == (
            round(p["x_m"] * 1000),
            round(p["y_m"] * 1000),
        )
        assert np.float32(got[2]).tolist() == list(p["cov"]), (got, p)
    assert n == 10 and differ > 0
