"""The guided follow-up of a change found (magfuse.mapping.followup): where `map check` says to drive next,
and `map update` from the re-drive and its follow-up together (magfuse.mapping.update.latest).

The map and re-drives are test_mapping_change's: the simulated lab (world seed 0) driven at 1 m lanes and
1 m/s, 0.3 m cells; the first re-drive covers the west quarter (x 0-3 m, 25 %) half an hour later.
"""

import numpy as np
import pytest

from magfuse import cli
from magfuse.mapping.binning import bin_samples
from magfuse.mapping.change import check_map
from magfuse.mapping.followup import format_follow_up, propose_follow_up
from magfuse.mapping.simchange import QUARTERS, redrive
from magfuse.mapping.simdrive import scenario_drive
from magfuse.mapping.update import latest, update_map
from magfuse.mapping.walls import plan_boxes
from magfuse.sim.scenario import load_scenario
from magfuse.store import Store

CELL = 0.3
FLOOR = (0.0, 0.0, 12.0, 8.0)
MOVED_TO = (9.95, 7.95)  # lab-anchor-moved: anchor 3, 2 m west along the north wall


@pytest.fixture(scope="module")
def old():
    return bin_samples(
        scenario_drive(load_scenario("lab"), 0, "lawnmower", 1.0, 1.0, 0), CELL, "bin", frame="world"
    )


def _new(name, seed=7, at_h=0.5, box=QUARTERS[0]):
    return bin_samples(redrive(name, 0, seed, box, at_h, 0.5, 1.0), CELL, "bin", frame="world")


def _holds(box, xy) -> bool:
    return box[0] <= xy[0] <= box[2] and box[1] <= xy[1] <= box[3]


@pytest.fixture(scope="module")
def moved(old):
    """The moved anchor's west-quarter re-drive, its report and the follow-up proposed."""
    new = _new("lab-anchor-moved")
    rep = check_map(old, new)
    return new, rep, propose_follow_up(old, new, rep, FLOOR, plan_boxes(load_scenario("lab")))


def test_a_moved_anchors_follow_up_box_holds_its_new_position(moved):
    _, rep, follow = moved
    assert "moved" in rep.flagged_anchors().get(3, set()), rep.findings
    assert len(follow) == 1 and _holds(follow[0].box, MOVED_TO), follow
    assert follow[0].area_m2() / 96.0 <= 0.25 and not _holds(
        follow[0].box, (11.95, 7.95)
    )  # not the old place
    text = format_follow_up(follow, FLOOR)
    assert follow[0].arg() in text and "% of the floor" in text and "anchor 3 moved" in text


def test_update_from_the_redrive_and_its_follow_up_relocates_the_anchor(old, moved):
    new, _, follow = moved
    both = latest([new, _new("lab-anchor-moved", 9, 0.8, follow[0].box)])
    fixed, notes = update_map(
        old, both, check_map(old, both), floor_box=FLOOR, obstacles=plan_boxes(load_scenario("lab"))
    )
    a3 = list(old.anchor_ids).index(3)
    assert np.hypot(*(fixed.anchor_xyz[a3, :2] - MOVED_TO)) < 0.5, notes


def test_no_follow_up_on_an_unchanged_redrive_nor_for_an_anchor_off(old):
    boxes = plan_boxes(load_scenario("lab"))
    same = _new("lab", 11)
    rep = check_map(old, same)
    assert not rep.findings and propose_follow_up(old, same, rep, FLOOR, boxes) == []
    assert format_follow_up([], FLOOR) == "follow-up drive: none needed"
    off = _new("lab-anchor-off")
    rep = check_map(old, off)
    assert (
        "off" in rep.flagged_anchors().get(2, set()) and propose_follow_up(old, off, rep, FLOOR, boxes) == []
    )


def test_a_changed_area_is_followed_up_with_its_margin(old):
    cab = _new("lab-cabinet-moved")
    rep = check_map(old, cab)
    areas = rep.areas()
    assert areas, rep.findings
    boxes = [f.box for f in propose_follow_up(old, cab, rep, FLOOR) if "field changed" in f.why]
    assert len(boxes) == 1
    lo, hi = np.min([a[:2] for a in areas], axis=0), np.max([a[2:] for a in areas], axis=0)
    grown = (
        max(lo[0] - 1.0, 0.0),
        max(lo[1] - 1.0, 0.0),
        hi[0] + 1.0,
        hi[1] + 1.0,
    )  # the 1 m margin, clipped
    assert _holds(boxes[0], grown[:2]) and _holds(boxes[0], grown[2:]), (boxes, areas)
    # the cabinet's old and new places (y 1.5-3.5 and 3-5 m by the west wall) inside it
    assert _holds(boxes[0], (0.0, 1.5)) and _holds(boxes[0], (0.5, 5.0))


def test_latest_takes_the_later_drives_cells(old):
    first, later = _new("lab", 7, 0.5, (0.0, 0.0, 3.0, 8.0)), _new("lab", 8, 0.8, (2.0, 0.0, 5.0, 8.0))
    both = latest([first, later])
    key_f = {tuple(c): k for k, c in enumerate(first.ij.tolist())}
    key_l = {tuple(c): k for k, c in enumerate(later.ij.tolist())}
    assert set(map(tuple, both.ij.tolist())) == set(key_f) | set(key_l) and len(both) == len(
        set(key_f) | set(key_l)
    )
    shared = set(key_f) & set(key_l)
    assert len(shared) >= 10
    for k, c in enumerate(both.ij.tolist()):
        src, row = (later, key_l[tuple(c)]) if tuple(c) in key_l else (first, key_f[tuple(c)])
        assert np.array_equal(both.rssi_mean[k], src.rssi_mean[row], equal_nan=True)
        assert np.array_equal(both.mag_ut[k], src.mag_ut[row], equal_nan=True)
    fixed, _ = update_map(old, both, check_map(old, both))  # and the repaired map holds the later drive's
    key = {tuple(c): k for k, c in enumerate(fixed.ij.tolist())}
    for c in shared:
        assert np.array_equal(fixed.rssi_mean[key[c]], later.rssi_mean[key_l[c]], equal_nan=True)
    assert not all(  # the shared cells really differ between the drives, so the winner is seen
        np.array_equal(first.rssi_mean[key_f[c]], later.rssi_mean[key_l[c]], equal_nan=True) for c in shared
    )


def test_map_check_prints_the_follow_up_and_update_takes_it(tmp_path, capsys):
    db = tmp_path / "s.sqlite"
    bin_ = ["map", "bin", "--db", str(db), "--survey", "m", "--from-sim", "lab"]
    bin_ += "--spacing 1 --speed 1".split()
    assert cli.main([*bin_, "--cell", "0.3"]) == 0
    redo = ["--db", str(db), "--survey", "m", "--from-sim", "lab-anchor-moved", "--at", "0.5"]
    redo += ["--spacing", "1", "--speed", "1", "--box", "0,0,3,8"]
    capsys.readouterr()
    png = tmp_path / "changed.png"
    assert cli.main(["map", "check", *redo, "--png", str(png)]) == 0  # the follow-up box drawn too
    out = capsys.readouterr().out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    line = next(ln for ln in out.splitlines() if ln.strip().startswith("--box"))
    box = line.split()[1]
    x0, y0, x1, y1 = (float(v) for v in box.split(","))
    assert "follow-up drive (" in out and _holds((x0, y0, x1, y1), MOVED_TO), out
    assert cli.main(["map", "update", *redo, "--box", box, "--out", "m-2"]) == 0
    out = capsys.readouterr().out
    assert "anchor 3: moved, now estimated at" in out
    with Store.open(db) as st:
        rev = st.load_survey("m-2")
    a3 = list(rev.anchor_ids).index(3)
    assert np.hypot(*(rev.anchor_xyz[a3, :2] - MOVED_TO)) < 0.5, rev.meta.notes
    # a box off the floor is refused in one sentence, and nothing is stored
    assert cli.main(["map", "update", *redo, "--box", "20,0,25,8", "--out", "m-3"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--box 20,0,25,8 lies outside the floor" in err, err
    with Store.open(db) as st:
        assert "m-3" not in {s.name for s in st.surveys()}
