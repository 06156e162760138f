"""Survey plans: the scenario grid, validation of hand-written plans, canonical identity, atomic writes."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from magfuse import cli
from magfuse.errors import UserError
from magfuse.plan import PlanError, PlanPoint, load_plan, parse_plan, plan_text, write_plan
from magfuse.sim.scenario import load_scenario


@pytest.fixture
def main(monkeypatch):
    monkeypatch.setattr(cli, "_VERB_MODULES", ("magfuse.plan", "magfuse.datasets"))
    return cli.main


def test_lab_grid_plan_has_the_papers_1408_points(tmp_path, main, capsys):
    out = tmp_path / "plan.csv"
    assert main(["plan", "grid", "--scenario", "lab", "--step", "0.2", "--out", str(out)]) == 0
    assert "1408 points (1408 grid, 0 test)" in capsys.readouterr().out
    lines = out.read_text().splitlines()
    assert lines[0] == "seq,kind,x,y" and len(lines) == 1 + 1408
    plan = load_plan(out)
    assert [p.seq for p in plan.points] == list(range(1408))
    assert {p.kind for p in plan.points} == {"grid"}
    grid = load_scenario("lab").grid_points()
    assert np.array_equal(np.array([(p.x, p.y) for p in plan.points]), grid)
    assert plan.sha256 == hashlib.sha256(out.read_bytes()).hexdigest()  # sha256sum of a written plan matches


def test_with_test_appends_the_20_test_points(tmp_path, main):
    out = tmp_path / "plan.csv"
    assert main(["plan", "grid", "--scenario", "lab", "--with-test", "--out", str(out)]) == 0
    plan = load_plan(out)
    assert len(plan.points) == 1428
    assert [p.kind for p in plan.points] == ["grid"] * 1408 + ["test"] * 20
    assert [p.seq for p in plan.points] == list(range(1428))
    test = load_scenario("lab").test_points()
    np.testing.assert_allclose([(p.x, p.y) for p in plan.points[1408:]], test, atol=1e-6)


def test_step_and_heading_options(tmp_path, main):
    out = tmp_path / "plan.csv"
    assert (
        main(["plan", "grid", "--scenario", "lab", "--step", "0.5", "--heading", "90", "--out", str(out)])
        == 0
    )
    plan = load_plan(out)
    assert out.read_text().splitlines()[0] == "seq,kind,x,y,heading_deg"
    assert all(p.heading_deg == 90.0 for p in plan.points)
    assert 100 < len(plan.points) < 1408
    assert main(["plan", "grid", "--scenario", "lab", "--step", "-1", "--out", str(out)]) == 2
    assert main(["plan", "grid", "--scenario", "nowhere", "--out", str(out)]) == 2


def test_plan_is_written_atomically(tmp_path, main, capsys):
    missing = tmp_path / "no" / "plan.csv"
    assert main(["plan", "grid", "--scenario", "room", "--out", str(missing)]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert not missing.parent.exists()
    out = tmp_path / "plan.csv"
    assert write_plan(out, [PlanPoint(0, "grid", 1.0, 2.0)]) == load_plan(out).sha256
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test_write_plan_failing_mid_write_leaves_the_old_file(tmp_path, monkeypatch):
    import os

    out = tmp_path / "plan.csv"
    out.write_text("old\n")

    def no_space(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", no_space)  # fails after the text is written, before the rename
    with pytest.raises(OSError):
        write_plan(out, [PlanPoint(0, "grid", 1.0, 2.0)])
    monkeypatch.undo()
    assert out.read_text() == "old\n"
    assert [p.name for p in tmp_path.iterdir()] == ["plan.csv"]


def test_a_plan_is_identified_by_its_points_not_its_formatting(tmp_path):
    a = tmp_path / "a.csv"
    b = tmp_path / "b.csv"
    a.write_text("seq,kind,x,y\n0,grid,1,2\n1,test,0.5,0.25\n")
    b.write_bytes(
        b"\xef\xbb\xbf# made by hand\r\nSEQ, kind, x, y, heading_deg\r\n\r\n0,grid,1.0,2.00,\r\n"
        b"1,test,.5,0.250,\r\n"
    )
    pa, pb = load_plan(a), load_plan(b)
    assert pa.points == pb.points == [PlanPoint(0, "grid", 1.0, 2.0), PlanPoint(1, "test", 0.5, 0.25)]
    assert pa.sha256 == pb.sha256
    c = tmp_path / "c.csv"
    c.write_text("seq,kind,x,y,heading_deg\n0,grid,1,2,45\n1,test,0.5,0.25,\n")
    pc = load_plan(c)
    assert pc.points[0].heading_deg == 45.0 and pc.points[1].heading_deg is None
    assert pc.sha256 != pa.sha256
    assert plan_text(pc.points) == "seq,kind,x,y,heading_deg\n0,grid,1.0,2.0,45.0\n1,test,0.5,0.25,\n"


def test_seqs_need_not_be_contiguous_but_keep_file_order():
    plan = parse_plan("seq,kind,x,y\n10,grid,0,0\n3,grid,1,0\n")
    assert [p.seq for p in plan.points] == [10, 3]


BAD = [
    ("", "is empty; a plan starts with the header line seq,kind,x,y[,heading_deg]"),
    ("0,grid,1,2\n", "line 1: the header is missing"),
    ("seq,kind,x\n0,grid,1\n", "line 1: the header must be seq,kind,x,y[,heading_deg], found 'seq,kind,x'"),
    ("seq,kind,x,y\n", "has a header but no points"),
    ("seq,kind,x,y\n0,grid,1,2\n1,grid,abc,2\n", "line 3: x 'abc' is not a number"),
    ("seq,kind,x,y\n0,grid,1,nan\n", "line 2: y is nan; it must be a finite number"),
    ("seq,kind,x,y\n0,grid,inf,1\n", "line 2: x is inf; it must be a finite number"),
    ("seq,kind,x,y,heading_deg\n0,grid,1,1,north\n", "line 2: heading_deg 'north' is not a number"),
    ("seq,kind,x,y\n0,grid,1,2\n\n0,test,3,4\n", "line 4: seq 0 is already used on line 2"),
    ("seq,kind,x,y\n0,walk,1,2\n", "line 2: kind 'walk' is neither grid nor test"),
    ("seq,kind,x,y\n0,grid,1\n", "line 2: expected 4 columns (seq,kind,x,y), found 3"),
    ("seq,kind,x,y\n0,grid,1,2,3\n", "line 2: expected 4 columns (seq,kind,x,y), found 5"),
    (
        "seq,kind,x,y,heading_deg\n0,grid,1,2\n",
        "line 2: expected 5 columns (seq,kind,x,y,heading_deg), found 4",
    ),
    ("seq,kind,x,y\n1.5,grid,1,2\n", "line 2: seq '1.5' is not a whole number"),
    ("seq,kind,x,y\nx,grid,1,2\n", "line 2: seq 'x' is not a whole number"),
    ("seq,kind,x,y\n-1,grid,1,2\n", "line 2: seq -1 is negative"),
]


@pytest.mark.parametrize("text, message", BAD, ids=[m.split(":")[-1].strip()[:30] for _, m in BAD])
def test_bad_plans_are_refused_naming_the_line(tmp_path, main, capsys, text, message):
    path = tmp_path / "plan.csv"
    path.write_text(text)
    with pytest.raises(PlanError) as err:
        load_plan(path)
    assert message in str(err.value) and str(path) in str(err.value)
    assert isinstance(err.value, UserError)
    assert main(["plan", "check", str(path)]) == 2
    assert message in capsys.readouterr().err


def test_unreadable_plans_are_refused(tmp_path, main, capsys):
    assert main(["plan", "check", str(tmp_path / "absent.csv")]) == 2
    assert "does not exist" in capsys.readouterr().err
    binary = tmp_path / "bin.csv"
    binary.write_bytes(b"seq,kind,x,y\n\xff\xfe\n")
    assert main(["plan", "check", str(binary)]) == 2
    assert "is not UTF-8 text" in capsys.readouterr().err


def test_plan_check_prints_size_and_sha(tmp_path, main, capsys):
    path = tmp_path / "plan.csv"
    path.write_text("seq,kind,x,y\n0,grid,1,2\n1,test,3,4\n")
    assert main(["plan", "check", str(path)]) == 0
    out = capsys.readouterr().out
    assert "2 points (1 grid, 1 test)" in out and load_plan(path).sha256 in out
