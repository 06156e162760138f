"""tools/bench_robustness.py's frame and artifact sections in a short configuration, held to zero escapes.

The bench measures; this holds the same runs (seed 0, a few hundred inputs) to what it must show: under
each unix port, the firmware's Deframer lets no fuzzed frame by, loses no valid one and counts every bad
one (tests/mpy/fuzz_deframer.py against the oracle of tests/fuzzing.py); mutated CRC-valid artifacts are
refused or run, never crash and never yield a fix no POSITION carries, on the host and in the node's
loader, which agree on every verdict.
"""

from __future__ import annotations

import sys
from argparse import Namespace

from conftest import ROOT

sys.path.insert(0, str(ROOT / "tools"))
import artifact_cases  # noqa: E402
import bench_robustness as bench  # noqa: E402

CURATED = len(artifact_cases.malformed(artifact_cases.base_artifact()))


def _by(rows):
    out = {}
    for r in rows:
        out.setdefault(r.section, {})[r.measure] = (r.value, r.control)
    return out


def test_fuzzed_frames_escape_neither_firmware_deframer():
    sections = _by(bench.frames_firmware(Namespace(seed=0, mpy_streams=300)))
    assert len(sections) == len(bench.ports()) >= 1
    for name, s in sections.items():
        assert s["streams"] == (300, 300), name
        for measure in ("crashes", "false accepts", "valid frames lost", "streams miscounted"):
            assert s[measure] == (0, 0), (name, measure)
        assert s["frames rejected and counted"][0] > 300 and s["frames rejected and counted"][1] == 0
        assert s["frames accepted"][1] == s["frames offered"][1] > 0  # the control: all intact, all taken


def test_mutated_artifacts_are_refused_or_run_never_worse():
    sections = _by(bench.artifacts(Namespace(seed=0, artifacts=200, mpy_artifacts=60)))
    for name, s in sections.items():
        total = s["artifacts (CRC-valid)"][0]
        refused, ran = s["refused with a sentence"][0], s["accepted, and runs"][0]
        assert refused + ran == total and refused > 0 and ran > 0, (name, s)
        assert s["false accepts (accepted, then no usable fix)"] == (0, 0), name
        assert s["crashes"] == (0, 0), name
        assert s["accepted, and runs"][1] == s["artifacts (CRC-valid)"][1]  # the control: all run
        assert s["curated malformed refused"] == (CURATED, CURATED), name
        if "node loader" in name:
            assert s["the host's verdict (refused or not)"] == (total, total), name
