"""tools/bench_accuracy.py's report and its --merge (tools/accuracy_report.py): a partial rerun replaces
its datasets' sections and summary and targets rows and keeps every other dataset's byte for byte, the
header names each dataset's run, and a report --merge cannot read back is refused with the file untouched.
Small fake runs in the bench's printed layout; no training."""

from __future__ import annotations

import subprocess
import sys

import pytest
from conftest import ROOT

from magfuse.errors import UserError

sys.path.insert(0, str(ROOT / "tools"))
import accuracy_report as ar  # noqa: E402
import bench_accuracy  # noqa: E402

WHAT = "What the bench measures, in one line.\n\n  room   an indented list, as a fixed-width block"
OLD = ar.Run("python tools/bench_accuracy.py --only lab,lab-200,rtt6 --folds 1", "1111111", "2026-12-01")
NEW = ar.Run(
    "python tools/bench_accuracy.py --only lab-200 --report docs/accuracy.md --merge", "2222222", "2026-12-18"
)
TARGETS_HEAD = bench_accuracy.targets({})[0]


def printed(names: list[str], tag: str) -> list[str]:
    """The lines a bench run over names prints (as its out() keeps them), each figure marked with tag."""
    lines = ["magfuse accuracy bench; MLP sweep hidden 2..50 (8 sizes) x 3 restarts; seeds 0"]
    for n in names:
        lines += ["", f"## {n}: a split ({tag}); 10 train / 5 test points, 5 anchors; 3 s"]
        lines += [
            "used data          method          MAE ± STD [cm]",
            f"RSSI               mlp-lm   {tag} {n}",
        ]
    lines += ["", ar.SUMMARY, bench_accuracy.SUMMARY_HEAD]
    lines += [f"{n:22} summary of {n} ({tag})" for n in names]
    lines += ["train wall s, CPU s: a note under the summary", "", ar.TARGETS, TARGETS_HEAD]
    lines += [f"{n:22} targets of {n} ({tag})" for n in names]
    lines += ["one fit: a note under the targets"]
    return lines


def section(text: str, name: str) -> str:
    """A dataset's section of a report, from its heading to its block's closing fence."""
    start = text.index(f"\n## {name}: ") + 1
    return text[start : text.index("\n```\n", start) + 5]


def row(text: str, table: str, name: str) -> str:
    block = text[text.index(f"\n{table}\n") :]
    return next(line for line in block.splitlines() if line.startswith(f"{name} "))


@pytest.fixture
def old_text() -> str:
    """A report covering lab, lab-200 and rtt6/Shopping Mall from one run."""
    return ar.render(ar.from_lines(printed(["lab", "lab-200", "rtt6/Shopping Mall"], "old"), OLD), WHAT)


def merged(old_text: str) -> str:
    new = ar.from_lines(printed(["lab-200"], "new"), NEW)
    return ar.render(ar.merge(ar.parse(old_text), new), WHAT)


def test_a_merge_replaces_the_runs_datasets_and_keeps_the_others_byte_for_byte(old_text):
    text = merged(old_text)
    for kept in ("lab", "rtt6/Shopping Mall"):
        assert section(text, kept) == section(old_text, kept)
        assert "(old)" in section(text, kept)
        for table in (ar.SUMMARY, ar.TARGETS):
            assert row(text, table, kept) == row(old_text, table, kept)
    assert "(new)" in section(text, "lab-200") and "(old)" not in section(text, "lab-200")
    assert row(text, ar.SUMMARY, "lab-200") == f"{'lab-200':22} summary of lab-200 (new)"
    assert row(text, ar.TARGETS, "lab-200") == f"{'lab-200':22} targets of lab-200 (new)"
    # the bench's order of datasets, one row each, and the sweep's line left to the command
    assert [text.index(f"## {n}: ") for n in ("lab", "lab-200", "rtt6/Shopping Mall")] == sorted(
        text.index(f"## {n}: ") for n in ("lab", "lab-200", "rtt6/Shopping Mall")
    )
    assert text.count("summary of lab-200") == 1 and "MLP sweep" not in text


def test_the_header_names_each_datasets_run(old_text):
    header = merged(old_text).split(ar.DESCRIPTION)[0].splitlines()
    assert f"- lab, rtt6/Shopping Mall: `{OLD.command}`; commit {OLD.commit}; date {OLD.date} (UTC)" in header
    assert f"- lab-200: `{NEW.command}`; commit {NEW.commit}; date {NEW.date} (UTC)" in header
    assert any(line.startswith("- not in this report: room, lab-day, ipin2016, the rtt6") for line in header)
    assert ar.parse(merged(old_text)).runs == {"lab": OLD, "lab-200": NEW, "rtt6/Shopping Mall": OLD}


def test_a_report_reads_back_as_it_was_written(old_text):
    again = ar.render(ar.parse(old_text), WHAT)
    assert again == old_text
    assert ar.render(ar.parse(merged(old_text)), WHAT) == merged(old_text)


def test_a_merge_adds_a_dataset_the_report_lacked(old_text):
    new = ar.from_lines(printed(["room", "ipin2016"], "new"), NEW)
    r = ar.merge(ar.parse(old_text), new)
    assert list(r.sections) == ["room", "lab", "lab-200", "ipin2016", "rtt6/Shopping Mall"]
    assert r.summary is not None and list(r.summary.rows) == list(r.sections)


def test_a_layout_1_report_is_read_as_one_run():
    """The layout the bench wrote before --merge: one command, commit and date for every section."""
    text = ar.render(ar.from_lines(printed(["lab-200", "ipin2016"], "old"), OLD), WHAT)
    head = [
        "# Accuracy",
        "",
        *ar.LAYOUT1_GENERATED,
        "",
        f"- command: `{OLD.command}`",
        f"- commit: {OLD.commit}; date: {OLD.date} (UTC)",
        "- datasets in this run: lab-200, ipin2016",
        "- not in this run: room, lab",
        "",
    ]
    layout1 = "\n".join([*head, ""]) + text[text.index(ar.DESCRIPTION) :]
    r = ar.parse(layout1)
    assert r.runs == {"lab-200": OLD, "ipin2016": OLD}
    assert ar.render(r, WHAT) == text


GARBLED = {
    "a header line edited": lambda t: t.replace(
        "- lab, lab-200, rtt6/Shopping Mall: `", "- lab, lab-200, rtt6/Shopping Mall: rerun `"
    ),
    "a line added to the header": lambda t: t.replace("\n\n## What", "\n- lab-200 rerun by hand\n\n## What"),
    "a section of prose": lambda t: t.replace(
        "\n## lab-200: ", "\n## lab and lab-day: a second run\n\nprose\n\n## lab-200: "
    ),
    "a summary row deleted": lambda t: t.replace(row(t, ar.SUMMARY, "lab-200") + "\n", ""),
    "a section deleted": lambda t: t.replace(section(t, "lab-200") + "\n", ""),
    "a second summary": lambda t: t + "\n## summary (second run)\n\n```text\nx\n```\n",
    "a block left open": lambda t: t.replace("old lab\n```\n\n## lab-200", "old lab\n\n## lab-200"),
    "an older layout": lambda t: t.replace("Generated by", "Written by"),
    "other summary columns": lambda t: t.replace(bench_accuracy.SUMMARY_HEAD, "dataset  mae"),
}


@pytest.mark.parametrize("edit", GARBLED)
def test_a_report_merge_cannot_read_is_refused_and_left_as_it_was(old_text, tmp_path, edit):
    path = tmp_path / "accuracy.md"
    garbled = GARBLED[edit](old_text)
    assert garbled != old_text
    path.write_text(garbled, encoding="utf-8")
    with pytest.raises(UserError, match=r"^--merge refuses .*accuracy\.md, left as it was: "):
        bench_accuracy.prepare(path, merge=True)
    assert path.read_text(encoding="utf-8") == garbled
    assert sorted(p.name for p in tmp_path.iterdir()) == ["accuracy.md"]


def test_the_bench_refuses_a_garbled_report_in_one_sentence_before_any_work(old_text, tmp_path):
    path = tmp_path / "accuracy.md"
    garbled = GARBLED["a section of prose"](old_text)
    path.write_text(garbled, encoding="utf-8")
    cmd = [
        sys.executable,
        str(ROOT / "tools" / "bench_accuracy.py"),
        "--only",
        "lab-200",
        "--report",
        str(path),
    ]
    proc = subprocess.run([*cmd, "--merge"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.count("\n") == 1 and "lab and lab-day: a second run" in proc.stderr
    assert path.read_text(encoding="utf-8") == garbled
    assert sorted(p.name for p in tmp_path.iterdir()) == ["accuracy.md"]


def test_merge_needs_a_report_and_a_missing_report_starts_afresh(tmp_path):
    with pytest.raises(UserError, match="--merge needs --report PATH"):
        bench_accuracy.prepare(None, merge=True)
    assert bench_accuracy.prepare(tmp_path / "new.md", merge=True) is None
    with pytest.raises(UserError, match="does not exist"):
        bench_accuracy.prepare(tmp_path / "no" / "such.md", merge=True)
