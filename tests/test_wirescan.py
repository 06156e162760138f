"""The SCAN message and command (firmware/lib/wirescan.py, docs/protocol.md "Scans"): the golden vectors
under CPython and under MicroPython (source and xtensawin bytecode, the same lines), and a fuzz of the
decoder and the encoder."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from conftest import ROOT
from hypothesis import given, settings
from hypothesis import strategies as st

from magfuse.fw import boardprofile, wire, wirescan

VECTORS = ROOT / "tests" / "vectors" / "wire.json"
SCRIPT = ROOT / "tests" / "mpy" / "check_scan_vectors.py"
DOC = json.loads(VECTORS.read_text(encoding="utf-8"))


def _cpython_lines() -> list[str]:
    env = dict(os.environ, PYTHONPATH=str(ROOT / "firmware" / "lib"))
    proc = subprocess.run(
        [sys.executable, str(SCRIPT), str(VECTORS)], env=env, capture_output=True, timeout=60
    )
    assert proc.returncode == 0, proc.stdout.decode() + proc.stderr.decode()
    return proc.stdout.decode().splitlines()


def test_the_vectors_hold_under_cpython():
    lines = _cpython_lines()
    assert lines[-1] == "failed 0"
    assert len(lines) == len(DOC["scans"]["packed"]) + len(DOC["scans"]["rejects"]) + 1


def test_micropython_prints_the_same_lines_from_source_and_from_xtensawin_bytecode(run_micropython, tmp_path):
    want = _cpython_lines()
    src = run_micropython(SCRIPT, str(VECTORS))
    assert src.returncode == 0, src.stdout.decode() + src.stderr.decode()
    assert src.stdout.decode().splitlines() == want
    mpy_cross = os.path.join(os.path.dirname(sys.executable), "mpy-cross")
    for name in ("wire.py", "wirescan.py"):
        out = tmp_path / name.replace(".py", ".mpy")
        proc = subprocess.run(
            [mpy_cross, "-march=xtensawin", "-o", str(out), str(ROOT / "firmware" / "lib" / name)],
            capture_output=True,
            timeout=60,
        )
        assert proc.returncode == 0, proc.stderr.decode()
    where = run_micropython("import wirescan; print(wirescan.__file__)", extra_path=(tmp_path,))
    assert where.stdout.decode().strip() == str(tmp_path / "wirescan.mpy")
    byte = run_micropython(SCRIPT, str(VECTORS), extra_path=(tmp_path,))
    assert byte.stdout.decode().splitlines() == want


def test_the_largest_scan_frame_fits_the_boards_uart_buffer():
    many = [(bytes([2, 0, 0, 0, k, 7]), 1 + k % 13, -30 - k) for k in range(80)]
    frame = wire.encode(wire.SCAN, 65535, wirescan.pack_scan(0xFFFFFFFF, 0xFFFFFFFF, many))
    assert len(frame) <= boardprofile.get()["uart_rx_bytes"]  # 256 on ESP32_GENERIC, delimiter included
    d = wirescan.unpack_scan(wire.decode(frame[:-1])[2])
    assert d["n_seen"] == 80 and len(d["aps"]) == wirescan.MAX_APS
    assert [a[2] for a in d["aps"]] == [-30 - k for k in range(wirescan.MAX_APS)]  # the strongest kept


def test_the_command_argument_round_trips_and_a_wrong_length_is_refused():
    assert wirescan.unpack_command(wirescan.pack_command(0xFFFFFFFF)) == 0xFFFFFFFF
    for data in (b"", b"\x00" * 3, b"\x00" * 5):
        with pytest.raises(ValueError, match="4 bytes"):
            wirescan.unpack_command(data)
    with pytest.raises(ValueError):
        wirescan.pack_command(-1)


@pytest.mark.parametrize(
    "aps, match",
    [
        ([(bytes(5), 1, -50)], "6 bytes"),
        ([(bytes(6), 0, -50)], "channel"),
        ([(bytes(6), 15, -50)], "channel"),
        ([(bytes(6), 6, -129)], "rssi"),
        ([(bytes(6), 6, True)], "rssi"),
    ],
)
def test_the_encoder_refuses_what_the_layout_cannot_hold(aps, match):
    with pytest.raises(ValueError, match=match):
        wirescan.pack_scan(1, 1, aps)


RECORD = st.tuples(st.binary(min_size=6, max_size=6), st.integers(1, 14), st.integers(-128, 127))


@settings(max_examples=300, deadline=None)
@given(
    st.lists(RECORD, max_size=60, unique_by=lambda r: r[0]),
    st.integers(0, 2**32 - 1),
    st.integers(0, 2**32 - 1),
)
def test_any_scan_round_trips_keeping_the_strongest(aps, seq, t_ms):
    d = wirescan.unpack_scan(wirescan.pack_scan(seq, t_ms, aps))
    assert (d["scan_seq"], d["t_ms"], d["n_seen"]) == (seq, t_ms, min(len(aps), 255))
    assert d["aps"] == sorted(aps, key=lambda a: (-a[2], a[0]))[: wirescan.MAX_APS]


@settings(max_examples=500, deadline=None)
@given(st.binary(max_size=260))
def test_the_decoder_takes_any_bytes_and_refuses_them_as_a_bad_frame(p):
    try:
        d = wirescan.unpack_scan(p)
    except wire.FrameError as e:
        assert e.args[0] == wire.REJECT_PAYLOAD
        return
    assert (
        wirescan.pack_scan(d["scan_seq"], d["t_ms"], d["aps"])[10:] == p[10:]
    )  # only well-formed ones decode
