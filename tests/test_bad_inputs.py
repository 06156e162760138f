"""The host's bad-input table (tests/bad_inputs.py): every case ends with one sentence on standard error,
exit status 2, no traceback, and no file of its folder created, removed or changed."""

from __future__ import annotations

from collections import Counter

import pytest
from bad_input_runner import Fixtures, rofs_available, run_case
from bad_inputs import CASES
from conftest import skip_outside_ci

from magfuse.cli import build_parser


@pytest.fixture(scope="module")
def fixtures():
    fx = Fixtures()
    fx.build()
    yield fx
    fx.close()


def _rofs_or_skip() -> None:
    why = rofs_available()
    if why is None:
        return
    skip_outside_ci(f"a read-only mount cannot be made here: {why}")


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input_is_one_clear_sentence(case, fixtures, tmp_path):
    if case.needs == "rofs":
        _rofs_or_skip()
    outcome = run_case(case, tmp_path / "case", fixtures)
    assert outcome.clear, f"magfuse {case.argv}: {outcome.problem()}"
    assert outcome.lines[0].startswith("magfuse"), outcome.stderr
    assert case.expect.lower() in outcome.stderr.lower(), (
        f"magfuse {case.argv}: the message does not say {case.expect!r}: {outcome.stderr.strip()}"
    )


def test_the_table_covers_every_verb_and_the_issue_examples():
    verbs = Counter(c.verb.split()[0] for c in CASES if c.argv)
    sub = build_parser()._subparsers
    assert sub is not None
    listed = set(sub._group_actions[0].choices)  # what `magfuse --help` lists
    assert listed <= set(verbs), f"verbs without a bad input: {sorted(listed - set(verbs))}"
    assert len(CASES) >= 150
    assert len({c.id for c in CASES}) == len(CASES), "two cases share an id"
    ids = {c.id for c in CASES}
    examples = {  # the issue's examples (#15, "Why", the host's bad inputs)
        "collect-samples-0",
        "collect-timeout-70000",
        "check-seq-2e32",
        "collect-plan-seq-2e32",
        "collect-pose-inf",
        "upload-rate-1e6",
        "upload-rate-negative",
        "upload-rate-nan",
        "import-anchor-huge",
        "import-seq-1e23",
        "export-no-model",
        "export-scaler-shape",
        "export-cov-text",
        "export-anchor-300",
        "evaluate-methods-nope",
        "monitor-position-short",
        "train-db-corrupt",
        "import-rofs",
        "import-rofs-store",
        "grid-step-fine",
    }
    assert examples <= ids, sorted(examples - ids)


def test_a_store_on_a_read_only_mount_is_read(fixtures, tmp_path):
    """The other half of the read-only cases: reading a store from a read-only mount works (immutable)."""
    _rofs_or_skip()
    from bad_input_runner import Case, fixture

    case = Case(
        "rofs-read",
        "export-csv --db ro/survey.sqlite --out out.csv",
        "",
        (("ro/survey.sqlite", fixture("survey.sqlite")),),
        needs="rofs",
    )
    outcome = run_case(case, tmp_path / "case", fixtures)
    assert outcome.status == 0, outcome.stderr
    assert outcome.changed == ["out.csv"]
    assert (tmp_path / "case" / "out.csv").read_text().startswith("seq,kind,x,y")


def test_the_store_refuses_what_sqlite_or_the_board_cannot_hold(tmp_path):
    """The bounds hold in the store itself, whatever reader built the records (the table meets them first
    in the dataset readers): anchor ids 0..255, seqs within SQLite's 64-bit INTEGER; nothing is stored."""
    from magfuse.records import PointRecord
    from magfuse.store import FingerprintError, Store
    from magfuse.storefile import StoreError

    with Store.open(tmp_path / "s.sqlite") as st:
        with pytest.raises(StoreError, match=r"anchor id 300 is not one of 0\.\.255"):
            st.import_survey("a", "0" * 64, [1, 300], [PointRecord(0, "grid", 0.0, 0.0)])
        with pytest.raises(FingerprintError, match="SQLite's largest integer"):
            st.import_survey("b", "0" * 64, [1], [PointRecord(2**63, "grid", 0.0, 0.0)])
        assert st.surveys() == []
