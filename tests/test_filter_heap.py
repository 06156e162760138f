"""The tracking filter's heap beside its model (magfuse.fw.trackheap) against the 32-bit unix port: the code
of track.py and the model's filter module, and the filter's state, as a node allocates them when
POSITION_MODE first asks for filtering (tests/mpy/filter_heap.py). The state is predicted to the byte; the
code within the steps in which the interpreter's string pool grows."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest
from conftest import VECTORS

from magfuse.export import FloatMLP, board_fit, int8_artifact
from magfuse.fw import mlpq, trackheap
from magfuse.fw.mlpqsize import _arr
from magfuse.learn.budget import tracking_bytes

VECTOR_MODELS = json.loads((VECTORS / "track.json").read_text())["models"]  # their field-map artifacts

LO = np.r_[np.full(5, -100.0), [-40.0, -40.0, -60.0]]


COMPASS = {"compass": {"ref_rad": 2.7, "v_mps": 0.486, "still_ut": 0.251}}  # the artifact's compass part


def _cells(centres: np.ndarray, cell: float, h: int = 30, track: dict | None = None) -> bytes:
    """A cells model of the given cell centres (random weights: for its size alone)."""
    rng = np.random.default_rng(1)
    c = len(centres)
    return int8_artifact(
        FloatMLP(
            "rssi+bxbybz", [1, 2, 3, 4, 5], -100.0, LO, LO + 60, rng.normal(0, 0.7, (h, 8)),
            rng.normal(0, 0.3, h), rng.normal(0, 1, (c, h)), rng.normal(0, 0.3, c), -np.ones(2), np.ones(2),
            np.array([0.3, 0.0, 0.3]), centres, out_planes=1, cell_m=cell, track=track,
        )
    )  # fmt: skip


def _grid(nx: int, ny: int, cell: float = 0.8, every: int = 1) -> np.ndarray:
    """The centres of every `every`-th square of an nx x ny lattice (both corners kept: the lattice's span)."""
    sq = [(i, j) for j in range(ny) for i in range(nx)]
    keep = sq[::every] + ([sq[-1]] if (len(sq) - 1) % every else [])
    return (np.array(keep, dtype=float) + 0.5) * cell


def _position(track: dict | None = None) -> bytes:
    rng = np.random.default_rng(0)
    return int8_artifact(
        FloatMLP(
            "rssi", [1, 2, 3, 4, 5], -100.0, np.full(5, -100.0), np.full(5, -20.0), rng.normal(0, 1, (30, 5)),
            rng.normal(0, 1, 30), rng.normal(0, 0.1, (2, 30)), np.zeros(2), -np.ones(2), np.ones(2),
            np.array([0.3, 0.0, 0.3]), track=track,
        )
    )  # fmt: skip


def _measure(tmp_path, art: bytes) -> tuple[int, int, tuple[int, int] | None]:
    from conftest import ROOT, require_micropython32

    from magfuse.sim import boardsim

    require_micropython32()
    cmd, arch, _ = boardsim.interpreter("32")
    fw = boardsim.compiled_firmware(arch)
    (tmp_path / "model.mfq").write_bytes(art)
    field = ["field"] if mlpq.Model(art).track[11] is not None else []
    p = subprocess.run(
        [*cmd, str(ROOT / "tests" / "mpy" / "filter_heap.py"), "model.mfq", *field],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env={"MICROPYPATH": f"{fw / 'lib'}:{fw}"},
        timeout=60,
    )
    assert p.returncode == 0, p.stdout + p.stderr
    out = p.stdout.split()
    assert out[-2:] == ["why", "None"], p.stdout  # the filter was made
    if out[0] == "compass_code":
        return int(out[5]), int(out[7]), (int(out[1]), int(out[3]))
    return int(out[1]), int(out[3]), None


@pytest.mark.parametrize(
    "name, art",
    [
        ("kalman", _position()),
        ("grid 15x10, every square", _cells(_grid(15, 10), 0.8)),
        ("grid 20x12, every third square", _cells(_grid(20, 12, 0.5, every=3), 0.5)),
        ("grid 6x4", _cells(_grid(6, 4, 1.0), 1.0)),
        ("kalman with the compass", _position(COMPASS)),
        ("grid 6x4 with the compass", _cells(_grid(6, 4, 1.0), 1.0, track=COMPASS)),
        ("field map 31x21 (the vectors')", bytes.fromhex(VECTOR_MODELS["position_field"])),
        ("field map 31x21 with the compass", bytes.fromhex(VECTOR_MODELS["position_field_compass"])),
    ],
)
def test_the_filters_heap_is_what_trackheap_predicts(tmp_path, name, art):
    _holds_to_the_prediction(tmp_path, name, art)


def test_the_room_s_field_filter_heap_is_what_trackheap_predicts(tmp_path):
    """The field map of the room's survey grid on its 0.2 m lattice (33 x 18, 498 free squares)."""
    from test_trackfield import _room_field_model

    _holds_to_the_prediction(tmp_path, "field map of the room", _room_field_model())


def _holds_to_the_prediction(tmp_path, name: str, art: bytes) -> None:
    m = mlpq.Model(art)
    code, state, compass = _measure(tmp_path, art)
    assert (compass is not None) == (m.track[10] is not None)
    want = trackheap.of_model(m)
    want_code = trackheap.GRID_CODE_BYTES if m.head == mlpq.HEAD_CELLS else trackheap.KALMAN_CODE_BYTES
    f = m.track[11]
    if f is not None:  # the field filter's code; its map and mask are the model's, loaded before
        want_code = trackheap.FIELD_CODE_BYTES
        want -= _arr("b", len(f[6])) + _arr("B", len(f[5]))
    if compass is not None:  # the compass's code and state beside the filter's
        want -= trackheap.COMPASS_CODE_BYTES + trackheap.COMPASS_STATE_BYTES
        assert compass[1] == trackheap.COMPASS_STATE_BYTES, (name, compass)
        c = trackheap.COMPASS_CODE_BYTES
        assert c - 512 <= compass[0] <= c + 128, (name, compass)
    assert state == want - want_code, (name, state, want - want_code)
    # The measured code holds the compiled modules' source paths (longer in a deep checkout than the board's
    # lib/track*.mpy): up to 256 bytes over the prediction is the path, not the code.
    assert want_code - 1024 <= code <= want_code + 256, (name, code, want_code)


def test_the_budget_counts_the_filter_with_its_model():
    cen = _grid(15, 10)
    art = _cells(cen, 0.8)
    resident, _ = board_fit(art)
    m = mlpq.Model(art)
    assert resident == mlpq.resident_bytes(**mlpq.header(art)) + trackheap.of_model(m)
    assert tracking_bytes(cen, 0.8) == trackheap.of_model(m) > trackheap.GRID_CODE_BYTES
    assert tracking_bytes() == trackheap.of_model(mlpq.Model(_position()))
    # cells no lattice of the filter's size separates: export writes no grid, and there is no filter to count
    # the compass's part: its code and state beside the filter, its 4 i16 in the model
    for plain, with_compass in ((_position(), _position(COMPASS)), (art, _cells(cen, 0.8, track=COMPASS))):
        more = board_fit(with_compass)[0] - board_fit(plain)[0]
        assert more == trackheap.COMPASS_CODE_BYTES + trackheap.COMPASS_STATE_BYTES + 32
    far = np.array([[0.0, 0.0], [0.5, 0.0], [40.0, 30.0]])
    assert tracking_bytes(far, 0.5) == 0 == trackheap.of_model(mlpq.Model(_cells(far, 0.5)))
