"""The int8 artifact is validated once (firmware/lib/mlpqcheck.py) and refused everywhere it could do harm.

22 malformed artifacts with a valid CRC (tests/artifact_cases.py: the issue's four, truncated sections,
wrong shapes, duplicate anchors, floats and integers the board cannot run) are each refused:
- by the firmware's loader under CPython, the 64-bit unix port and the 32-bit one, with the same sentence;
- by `magfuse upload-model` before it opens the port (exit 2, one line);
- by a simulated node at MODEL_COMMIT, which answers MODEL_MISMATCH and keeps reporting positions with
  its old model, and at boot, where a stored one leaves the node up without positioning, saying why.
`magfuse export` refuses, writing nothing, bundles whose artifact would be refused.
"""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
from binascii import crc32

import pytest
from artifact_cases import base_artifact, malformed
from conftest import FIRMWARE, ROOT, micropython_binary, require_micropython32

from magfuse.cli import main
from magfuse.errors import UserError
from magfuse.fw import boardprofile, mlpq
from magfuse.link import BoardLink
from magfuse.positioning import position_mode, positions, upload_model
from magfuse.sim.boardsim import SimBoard

GOOD = base_artifact()
CASES = malformed(GOOD)
CHECK = ROOT / "tests" / "mpy" / "check_artifacts.py"


def test_there_are_enough_cases_and_the_good_artifact_passes():
    assert len(CASES) >= 10 and len({n for n, _, _ in CASES}) == len(CASES)
    m = mlpq.Model(GOOD)
    mlpq.validate(m, boardprofile.get())
    x, y = m.predict([-60.0] * m.d)
    assert 0 <= x <= 4.5 and 0 <= y <= 3.5


@pytest.mark.parametrize(("name", "data", "fragment"), CASES, ids=[c[0] for c in CASES])
def test_the_host_parser_refuses_each_with_one_sentence(name, data, fragment):
    assert struct.unpack("<I", data[-4:])[0] == crc32(data[:-4])  # CRC-valid: only the checks stand
    with pytest.raises(ValueError) as exc:
        mlpq.Model(data)
    text = str(exc.value)
    assert fragment in text and "\n" not in text and text.startswith("model artifact")


def test_the_budget_is_refused_with_a_profile_only():
    """The board knows its heap by MemoryError; the host holds a model to the profile's budget."""
    tight = dict(boardprofile.get(), model_budget_bytes=1000, name="tight")
    m = mlpq.Model(GOOD)
    with pytest.raises(ValueError, match=r"on tight and its model budget is 1000 bytes"):
        mlpq.validate(m, tight)


def _files(tmp_path):
    paths = []
    for name, data, _ in CASES:
        p = tmp_path / f"{name}.mfq"
        p.write_bytes(data)
        paths.append(p)
    (tmp_path / "good.mfq").write_bytes(GOOD)
    return [*paths, tmp_path / "good.mfq"]


def _run(cmd, env_path):
    env = dict(os.environ, MICROPYPATH=str(FIRMWARE / "lib"), PYTHONPATH=str(FIRMWARE / "lib"))
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[-1] == f"done {len(env_path)}"
    return lines[:-1]


def test_the_node_loader_refuses_the_same_under_every_interpreter(tmp_path):
    paths = _files(tmp_path)
    args = [str(CHECK), *map(str, paths)]
    ports = {
        "cpython": [sys.executable, *args],
        "64-bit": [micropython_binary(), *args],
        "32-bit": [require_micropython32(), "-X", f"heapsize={boardprofile.get()['heap_bytes']}", *args],
    }
    got = {k: _run(cmd, paths) for k, cmd in ports.items()}
    for (name, _, fragment), line in zip(CASES, got["cpython"], strict=False):
        assert line.startswith("refused ") and fragment in line, (name, line)
    assert got["cpython"][-1].startswith("accepted ")
    # The same sentence on the board's interpreter; the good model's position may differ in the last digit.
    n = len(CASES)
    assert got["64-bit"][:n] == got["32-bit"][:n] == got["cpython"][:n]
    assert got["64-bit"][n].startswith("accepted ") and got["32-bit"][n].startswith("accepted ")


def test_upload_model_refuses_each_before_opening_the_port(tmp_path, capsys):
    for path in _files(tmp_path)[:-1]:
        assert main(["upload-model", "--port", "/dev/nonexistent", "--model", str(path)]) == 2
        err = capsys.readouterr().err.strip()
        assert err.count("\n") == 0 and f"{path} not sent: model artifact" in err, err
    with pytest.raises(UserError, match="not sent: model artifact has an unknown feature set"):
        upload_model(None, CASES[1][1])  # type: ignore[arg-type]  # refused before the link is used


def _bundle(tmp_path, change) -> str:
    b = json.loads((ROOT / "models" / "room" / "model.json").read_text())
    change(b)
    p = tmp_path / "model.json"
    p.write_text(json.dumps(b))
    return str(p)


def _w(key, value):
    def change(b):
        b["model"][key][0][0] = value

    return change


EXPORTS = [  # the issue's: each written with exit 0 before, and refused by the node
    ("six-anchors", lambda b: b.update(anchor_ids=[1, 2, 3, 4, 5, 6])),
    ("feature-set-bogus", lambda b: b.update(feature_set="bogus")),
    ("nan-weights", _w("W1", float("nan"))),
    ("1e300-weights", _w("W2", 1e300)),
    ("nan-scaler", lambda b: b["scaler"]["hi"].__setitem__(0, float("nan"))),
]


@pytest.mark.parametrize(("name", "change"), EXPORTS, ids=[e[0] for e in EXPORTS])
def test_export_refuses_to_write_what_the_board_would_refuse(name, change, tmp_path, capsys):
    model = _bundle(tmp_path, change)
    out = tmp_path / "m.mfq"
    assert main(["export", "--model", model, "--format", "int8", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("magfuse: error: ") and "\n" not in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.json"]  # nothing written, not even a temp


def test_a_node_refuses_each_at_commit_and_keeps_positioning():
    with SimBoard("room", seed=1) as board, BoardLink(board.port) as link:
        link.hello()
        upload_model(link, GOOD)
        position_mode(link, 5.0)
        before = [p for _, p in zip(range(2), positions(link, 5.0), strict=False)]
        assert len(before) == 2
        for name, data, _ in CASES:
            with pytest.raises(UserError, match="MODEL_MISMATCH: .*previous model kept") as exc:
                upload_model(link, data, validate=False)
            assert "model artifact" in str(exc.value), (name, str(exc.value))
            got = [p for _, p in zip(range(1), positions(link, 5.0), strict=False)]
            assert len(got) == 1, f"no position after {name}"
        last = got[0]
        assert last["seq"] > before[-1]["seq"] and last["cov"][0] == pytest.approx(0.25, rel=1e-6)
        position_mode(link, 0)


BOOT = ["feature-set-bogus", "nan-input-scaling", "six-anchors-for-eight-inputs"]


@pytest.mark.parametrize("name", BOOT)
def test_a_stored_malformed_model_leaves_the_node_up_without_positioning(name, tmp_path):
    data = next(d for n, d, _ in CASES if n == name)
    (tmp_path / "model.mfq").write_bytes(data)
    with SimBoard("room", seed=1, workdir=tmp_path) as board, BoardLink(board.port) as link:
        link.hello()
        with pytest.raises(UserError, match="stored model not used: model artifact"):
            position_mode(link, 5.0)
        upload_model(link, GOOD)  # and it takes a good one
        position_mode(link, 5.0)
        assert len([p for _, p in zip(range(1), positions(link, 5.0), strict=False)]) == 1
        position_mode(link, 0)
