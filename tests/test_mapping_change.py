"""Keeping the map true: the scenario variants, change detection and repair (magfuse.sim.variant,
magfuse.mapping.change, .update, `magfuse map check` and `map update`).

The map: the simulated lab (world seed 0) driven at 0.5 m lanes and 1 m/s, 0.3 m cells. Re-drives cover
a quarter of the floor (25 %) likewise with other sample seeds, within an hour or a day later (the anchors'
own drift, docs/simulator.md; tools/bench_survey.py measures ten re-drives over two days).
"""

from dataclasses import replace

import numpy as np
import pytest

from magfuse import cli
from magfuse.errors import UserError
from magfuse.mapping.binning import bin_samples
from magfuse.mapping.change import cellmap_from_table, check_map
from magfuse.mapping.simchange import QUARTERS, redrive
from magfuse.mapping.simdrive import scenario_drive
from magfuse.mapping.update import update_map
from magfuse.mapping.walls import fit_walls, plan_boxes
from magfuse.sim.scenario import load_scenario
from magfuse.sim.world import World
from magfuse.store import Store

CELL = 0.3
WEST = QUARTERS[0]


@pytest.fixture(scope="module")
def old():
    return bin_samples(
        scenario_drive(load_scenario("lab"), 0, "lawnmower", 1.0, 1.0, 0), CELL, "bin", frame="world"
    )


def _new(name, seed=7, at_h=0.5, box=WEST):
    return bin_samples(redrive(name, 0, seed, box, at_h, 0.5, 1.0), CELL, "bin", frame="world")


def test_variants_change_one_thing_each_and_keep_the_rest_of_the_world():
    lab = load_scenario("lab")
    moved, off, weak, cab = (
        load_scenario(f"lab-{n}") for n in ("anchor-moved", "anchor-off", "anchor-weak", "cabinet-moved")
    )
    assert (moved.anchors[2].x, moved.anchors[2].y) == (lab.anchors[2].x - 2.0, lab.anchors[2].y)
    assert moved.anchors[:2] == lab.anchors[:2] and moved.obstacles == lab.obstacles
    assert weak.anchors[3].tx_offset_db == lab.anchors[3].tx_offset_db - 6.0
    cabinet = next(o for o in cab.obstacles if o.name == "metal cabinets (west)")
    assert (cabinet.y0, cabinet.y1) == (3.0, 5.0) and cab.anchors == lab.anchors
    xy = np.array([[6.0, 2.0], [10.0, 6.0]])
    b, v = World(lab, 0).radio.mean_rssi(xy, 0.0, 0.0, 0.1), World(weak, 0).radio.mean_rssi(xy, 0.0, 0.0, 0.1)
    assert np.allclose(v[:, 3], b[:, 3] - 6.0) and np.allclose(np.delete(v, 3, 1), np.delete(b, 3, 1))
    far = World(off, 0).radio.beacons(
        World(off, 0).radio.mean_rssi(xy, 0.0, 0.0, 0.1), 50, np.random.default_rng(0)
    )
    assert np.isnan(far[:, 1]).all() and not np.isnan(far[:, 0]).all()
    f_lab, f_cab = World(lab, 0).field_sensor(xy, np.zeros(2)), World(cab, 0).field_sensor(xy, np.zeros(2))
    near = World(cab, 0).field_sensor(np.array([[0.8, 4.0]]), np.zeros(1)) - World(lab, 0).field_sensor(
        np.array([[0.8, 4.0]]), np.zeros(1)
    )
    assert np.abs(f_lab - f_cab).max() < 0.05 and np.linalg.norm(near) > 1.0


def test_a_variant_naming_what_its_base_lacks_is_refused_in_one_sentence(tmp_path):
    p = tmp_path / "v.toml"
    p.write_text(
        '[variant]\nschema_version = 1\nname = "v"\nbase = "lab"\n[[variant.anchors]]\nid = 9\ndx = 1.0\n'
    )
    with pytest.raises(UserError, match=r"variant.anchors\[0\].id = 9 is not an anchor of lab"):
        load_scenario(p)
    p.write_text(
        '[variant]\nschema_version = 1\nname = "v"\nbase = "lab"\n[[variant.anchors]]\nid = 3\ndx = 5.0\n'
    )
    with pytest.raises(UserError, match="outside the room"):
        load_scenario(p)


@pytest.mark.parametrize(
    "name, kind, anchor",
    [("lab-anchor-moved", "moved", 3), ("lab-anchor-off", "off", 2), ("lab-anchor-weak", "level", 4)],
)
def test_each_anchor_change_is_flagged_with_its_anchor(old, name, kind, anchor):
    rep = check_map(old, _new(name))
    assert kind in rep.flagged_anchors().get(anchor, set()), rep.findings
    assert not rep.areas()
    others = {a: k for a, k in rep.flagged_anchors().items() if a != anchor}
    assert not others, others


def test_a_moved_cabinet_is_flagged_as_an_area_where_it_was_or_is():
    old = bin_samples(
        scenario_drive(load_scenario("lab"), 0, "lawnmower", 0.5, 1.0, 0), CELL, "bin", frame="world"
    )
    rep = check_map(
        old, bin_samples(redrive("lab-cabinet-moved", 0, 7, WEST, 0.5, 0.5, 1.0), CELL, "bin", frame="world")
    )
    areas = rep.areas()
    assert areas, rep.findings
    assert all(a[0] < 1.5 and 1.0 <= a[3] and a[1] <= 6.0 for a in areas), areas  # by the west wall, y 1-6 m
    assert not any(f.kind in ("moved", "off", "level") for f in rep.findings), rep.findings


@pytest.mark.parametrize("seed, box, at_h", [(11, QUARTERS[0], 0.5), (12, QUARTERS[2], 0.5)])
def test_no_flag_on_an_unchanged_redrive(old, seed, box, at_h):
    rep = check_map(old, _new("lab", seed, at_h, box))
    assert rep.matched >= 30 and not rep.findings, rep.findings


def test_a_6_db_weaker_anchor_is_flagged_a_day_later_and_the_unchanged_floor_is_not(old):
    weak, same = _new("lab-anchor-weak", 7, 24.0), _new("lab", 7, 24.0)
    rep = check_map(old, weak)
    assert {f.kind for f in rep.findings if f.anchor == 4} == {"level"}, rep.findings
    assert -8.0 < rep.anchors[4]["rel"] < -4.0 and not [f for f in rep.findings if f.anchor != 4]
    assert not check_map(old, same).findings


def test_a_shift_of_every_anchor_alike_is_the_receivers_not_a_level_change(old):
    new = _new("lab", 7, 24.0)
    base = check_map(old, new)
    other_node = replace(new, rssi_mean=new.rssi_mean + 4.0)  # a node whose receiver reads 4 dB higher
    rep = check_map(old, other_node)
    assert rep.common_db == pytest.approx(base.common_db + 4.0, abs=0.3)
    assert not rep.findings, rep.findings
    weak = _new("lab-anchor-weak", 7, 24.0)
    rep = check_map(old, replace(weak, rssi_mean=weak.rssi_mean + 4.0))
    assert [(f.kind, f.anchor) for f in rep.findings] == [("level", 4)], rep.findings


def test_a_coverage_redrive_beside_the_rail_is_no_magnetic_change_and_a_moved_cabinet_is():
    # the map's cells beside the rail hold a lane and a leg routed along the rail's edge, the quarter's
    # re-drive the lane alone: microtesla apart, within the map cell's own spread
    lab = load_scenario("lab")
    old = bin_samples(scenario_drive(lab, 0, "coverage", 0.5, 1.0, 0), CELL, "bin", frame="world")

    def again(name, seed, box, at_h):
        return bin_samples(
            redrive(name, 0, seed, box, at_h, 0.5, 1.0, "coverage"), CELL, "bin", frame="world"
        )

    rep = check_map(old, again("lab", 12, QUARTERS[1], 11.0))  # x 3-6 m, the rail's middle
    assert rep.matched >= 60 and not rep.findings, rep.findings
    rep = check_map(old, again("lab-cabinet-moved", 7, WEST, 24.0))
    assert any(a[0] < 1.5 for a in rep.areas()), rep.findings


def test_update_moves_a_moved_obstacles_fitted_loss_with_it(old):
    then, now = plan_boxes(load_scenario("lab")), plan_boxes(load_scenario("lab-cabinet-moved"))
    k = next(i for i, (a, b) in enumerate(zip(then, now, strict=True)) if a != b)
    new = _new("lab-cabinet-moved")
    rep = check_map(old, new)
    kept, kept_notes = update_map(old, new, rep, obstacles=then)
    moved, notes = update_map(old, new, rep, obstacles=then, obstacles_now=now)
    assert update_map(old, new, rep, obstacles=then, obstacles_now=then)[1] == kept_notes  # nothing moved
    # the map's cells where the cabinet stands now, not driven again, are dropped; none elsewhere
    x0, y0, x1, y1 = now[k]
    gone = {tuple(c) for c in kept.ij.tolist()} - {tuple(c) for c in moved.ij.tolist()}
    inside = {
        tuple(c) for c, (x, y) in zip(kept.ij.tolist(), kept.xy, strict=True) if x0 < x < x1 and y0 < y < y1
    }
    assert gone and gone == inside and any("dropped" in n for n in notes), notes
    rows = [k_ for k_, c in enumerate(kept.ij.tolist()) if tuple(c) not in gone]
    kept = replace(kept, rssi_mean=kept.rssi_mean[rows])
    d = (moved.rssi_mean - kept.rssi_mean)[~np.isnan(kept.rssi_mean)]
    loss = fit_walls(old, then).loss_db[k]
    assert loss > 3.0 and (np.abs(d) > loss - 1e-6).sum() >= 5, notes  # paths now through it, or no longer
    assert np.allclose(np.minimum(np.abs(d), np.abs(np.abs(d) - loss)), 0.0, atol=1e-6)


def test_update_replaces_the_driven_cells_and_mends_the_rest(old):
    new = _new("lab-anchor-off")
    rep = check_map(old, new)
    fixed, notes = update_map(old, new, rep)
    a2 = list(old.anchor_ids).index(2)
    assert np.isnan(fixed.rssi_mean[:, a2]).all() and not np.isnan(old.rssi_mean[:, a2]).all()
    key = {tuple(c): k for k, c in enumerate(fixed.ij.tolist())}
    rows = [key[tuple(c)] for c in new.ij.tolist()]
    assert np.allclose(fixed.mag_ut[rows], new.mag_ut, equal_nan=True)
    assert len(fixed) >= len(old) and any("anchor 2: off" in n for n in notes)
    und = [k for k, c in enumerate(old.ij.tolist()) if tuple(c) not in {tuple(x) for x in new.ij.tolist()}]
    a1 = list(old.anchor_ids).index(1)
    # an unchanged anchor's cells not driven again follow its level now (the drift since the map)
    level = rep.anchors[1]["level"]
    assert level != 0.0
    assert np.allclose(
        fixed.rssi_mean[[key[tuple(old.ij[k])] for k in und], a1],
        old.rssi_mean[und, a1] + level,
        equal_nan=True,
    )


def test_map_check_and_update_verbs_keep_the_old_survey(tmp_path, capsys):
    db = tmp_path / "s.sqlite"
    base = [
        "map",
        "bin",
        "--db",
        str(db),
        "--survey",
        "m",
        "--from-sim",
        "lab",
        "--spacing",
        "1",
        "--speed",
        "1",
    ]
    assert cli.main([*base, "--cell", "0.3"]) == 0
    with Store.open(db) as st:
        before = st.load_survey("m")
    redo = [
        "--db",
        str(db),
        "--survey",
        "m",
        "--from-sim",
        "lab-anchor-off",
        "--box",
        "0,0,3,8",
        "--at",
        "0.5",
    ]
    redo += ["--spacing", "1", "--speed", "1"]
    png = tmp_path / "changed.png"
    capsys.readouterr()
    assert cli.main(["map", "check", *redo, "--png", str(png)]) == 0
    out = capsys.readouterr().out
    assert "CHANGED: anchor 2 off" in out and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert cli.main(["map", "update", *redo, "--out", "m-2"]) == 0
    with Store.open(db) as st:
        after, rev = st.load_survey("m"), st.load_survey("m-2")
    assert np.array_equal(before.rssi_mean, after.rssi_mean, equal_nan=True)
    assert "revision of 'm'" in rev.meta.notes and rev.meta.notes.startswith("frame: site")
    assert (rev.rssi_n[:, list(rev.anchor_ids).index(2)] == 0).all()
    assert cellmap_from_table(rev).cell_m == CELL
    assert cli.main(["map", "update", *redo, "--out", "m-2"]) == 2  # the revision's name is taken
    assert cli.main(["map", "update", *redo, "--out", "m-3", "--scenario", "no-such-plan"]) == 2
    with Store.open(db) as st:
        assert "m-3" not in {s.name for s in st.surveys()}
    assert cli.main(["map", "check", *redo[:-4], "--box", "3,0,1,8"]) == 2
    assert "--box is x0,y0,x1,y1" in capsys.readouterr().err


def test_update_moves_a_moved_anchors_walls_with_it(old):
    new = _new("lab-anchor-moved")
    rep = check_map(old, new)
    lab = load_scenario("lab")
    boxes = plan_boxes(lab)
    a3 = list(old.anchor_ids).index(3)
    truth = World(load_scenario("lab-anchor-moved"), 0).radio.mean_rssi(
        old.xy, 0.0, 3600.0 * 0.5, lab.robot.sensor_height_m
    )[:, a3]
    far = old.xy[:, 0] > 3.5  # the cells the re-drive did not reach

    def err(**kw):
        fixed, notes = update_map(old, new, rep, anchor_at={3: (9.95, 7.95)}, **kw)
        key = {tuple(c): k for k, c in enumerate(fixed.ij.tolist())}
        got = fixed.rssi_mean[[key[tuple(c)] for c in old.ij[far].tolist()], a3]
        return float(np.sqrt(np.nanmean((got - truth[far]) ** 2))), notes

    e_walls, notes = err(obstacles=boxes)
    e_trend, _ = err()
    assert any("multi-wall model moved" in n for n in notes)
    # the walls the anchor now sends through are taken from its map: far nearer the changed world
    assert e_walls < 0.75 * e_trend


def test_update_moves_a_moved_anchors_trend_to_its_given_position(old):
    new = _new("lab-anchor-moved")
    rep = check_map(old, new)
    fixed, notes = update_map(old, new, rep, anchor_at={3: (9.95, 7.95)})
    a3 = list(old.anchor_ids).index(3)
    assert tuple(fixed.anchor_xyz[a3, :2]) == (9.95, 7.95) and any(
        "now given at (9.95, 7.95)" in n for n in notes
    )
    key = {tuple(c): k for k, c in enumerate(fixed.ij.tolist())}
    near = [k for k, c in enumerate(old.ij.tolist()) if np.hypot(*(old.xy[k] - (9.95, 7.5))) < 0.5]
    # the anchor came 2 m nearer these cells, far from the re-driven quarter: its trend raised them
    assert near and all(fixed.rssi_mean[key[tuple(old.ij[k])], a3] > old.rssi_mean[k, a3] for k in near)
