"""board.json (firmware/lib/boardcfg.py): defaults, unknown keys and bad values, under CPython and the unix port."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from magfuse.fw import boardcfg

MINIMAL = {"schema": 1, "role": "anchor", "id": 3}

EXPECTED_DEFAULTS = {
    "schema": 1,
    "role": "anchor",
    "id": 3,
    "hal": "esp32",
    "channel": 1,
    "tx_power_dbm": 19.5,
    "beacon_hz": 50,
    "samples": 10,
    "anchor_timeout_ms": 1500,
    "anchors": [1, 2, 3, 4, 5],
    "i2c": {"id": 0, "scl": 22, "sda": 21, "freq": 400000},
    "mag_gain": 1,
    "uart": {"id": 0, "baud": 115200},
    "robot_uart": {"id": 2, "tx": 17, "rx": 16, "baud": 115200},
    "site_key": None,
}

# (override, the key the error must name)
BAD = [
    ({"schema": 2}, "schema"),
    ({"role": "robot"}, "role"),
    ({"id": 0}, "id"),
    ({"id": 255}, "id"),
    ({"id": True}, "id"),
    ({"id": "3"}, "id"),
    ({"hal": "qemu"}, "hal"),
    ({"channel": 14}, "channel"),
    ({"channel": 0}, "channel"),
    ({"tx_power_dbm": 25}, "tx_power_dbm"),
    ({"tx_power_dbm": "max"}, "tx_power_dbm"),
    ({"beacon_hz": 0}, "beacon_hz"),
    ({"samples": 0}, "samples"),
    ({"anchor_timeout_ms": 10}, "anchor_timeout_ms"),
    ({"anchors": []}, "anchors"),
    ({"anchors": [1, 1]}, "anchors"),
    ({"anchors": [0, 2]}, "anchors"),
    ({"anchors": "1,2"}, "anchors"),
    ({"mag_gain": 8}, "mag_gain"),
    ({"i2c": 5}, "i2c"),
    ({"i2c": {"scl": 34}}, "i2c.scl"),  # input-only pin
    ({"i2c": {"sda": 7}}, "i2c.sda"),  # SPI flash pin
    ({"i2c": {"freq": 1000000}}, "i2c.freq"),
    ({"i2c": {"id": 2}}, "i2c.id"),
    ({"uart": {"baud": 0}}, "uart.baud"),
    ({"robot_uart": {"id": 0}}, "robot_uart.id"),  # the REPL's UART
    ({"robot_uart": {"tx": 21}}, "robot_uart.tx"),  # already i2c.sda
    ({"robot_uart": {"rx": 3}}, "robot_uart.rx"),  # UART0 RX, the USB REPL
]


def test_defaults_fill_everything_but_the_required_keys():
    assert boardcfg.validate(MINIMAL) == EXPECTED_DEFAULTS


def test_defaults_are_fresh_copies():
    boardcfg.validate(MINIMAL)["i2c"]["scl"] = 99
    boardcfg.defaults()["anchors"].append(9)
    assert boardcfg.validate(MINIMAL) == EXPECTED_DEFAULTS


def test_a_nested_table_merges_with_its_defaults():
    cfg = boardcfg.validate({**MINIMAL, "i2c": {"freq": 100000}, "robot_uart": {"rx": 36}})
    assert cfg["i2c"] == {"id": 0, "scl": 22, "sda": 21, "freq": 100000}
    assert cfg["robot_uart"] == {"id": 2, "tx": 17, "rx": 36, "baud": 115200}


@pytest.mark.parametrize("key", boardcfg.REQUIRED)
def test_missing_required_key(key):
    raw = {k: v for k, v in MINIMAL.items() if k != key}
    with pytest.raises(ValueError, match=f"missing key '{key}'"):
        boardcfg.validate(raw)


@pytest.mark.parametrize("raw, key", [({"chanel": 6}, "chanel"), ({"i2c": {"speed": 1}}, "i2c.speed")])
def test_unknown_key_is_named(raw, key):
    with pytest.raises(ValueError, match=f"unknown key '{key}'"):
        boardcfg.validate({**MINIMAL, **raw})


@pytest.mark.parametrize("override, key", BAD, ids=[f"{k}={json.dumps(o)}" for o, k in BAD])
def test_bad_value_names_the_key(override, key):
    with pytest.raises(ValueError, match=f"^'{key}' must be"):
        boardcfg.validate({**MINIMAL, **override})


def test_not_an_object():
    with pytest.raises(ValueError, match="must be a JSON object"):
        boardcfg.validate([1])


def test_dumps_round_trips_in_fixed_key_order(tmp_path):
    raw = {**MINIMAL, "role": "mobile", "id": 10, "channel": 6, "anchors": [3, 1, 2]}
    text = boardcfg.dumps(raw)
    assert [line.split('"')[1] for line in text.splitlines()[1:-1]] == list(boardcfg.KEYS)
    (tmp_path / "board.json").write_text(text)
    assert boardcfg.load(str(tmp_path / "board.json")) == boardcfg.validate(raw)
    assert json.loads(text) == boardcfg.validate(raw)


def test_load_names_the_file_for_bad_json_and_bad_values(tmp_path):
    path = tmp_path / "board.json"
    path.write_text("{not json")
    with pytest.raises(ValueError, match=r"board\.json: not valid JSON"):
        boardcfg.load(str(path))
    path.write_text(json.dumps({**MINIMAL, "channel": 99}))
    with pytest.raises(ValueError, match=r"board\.json: 'channel' must be an integer 1\.\.13, got 99"):
        boardcfg.load(str(path))


# The same cases on the MicroPython unix port: identical results, identical dumps text.
_MP_SCRIPT = """
import sys, json, boardcfg
for raw in json.loads(sys.stdin.read()):
    try:
        print("ok " + boardcfg.dumps(raw).replace("\\n", " "))
    except ValueError as exc:
        print("error " + str(exc))
"""


def _cpython_results(cases):
    out = []
    for raw in cases:
        try:
            out.append("ok " + boardcfg.dumps(raw).replace("\n", " "))
        except ValueError as exc:
            out.append(f"error {exc}")
    return out


def test_same_results_under_the_unix_port(run_micropython):
    cases = [MINIMAL, {**MINIMAL, "i2c": {"freq": 100000}}, {**MINIMAL, "chanel": 1}, {**MINIMAL, "id": 1}]
    cases += [{**MINIMAL, **override} for override, _ in BAD]
    cases += [{k: v for k, v in MINIMAL.items() if k != "role"}]
    proc = run_micropython(_MP_SCRIPT, input=json.dumps(cases).encode())
    assert proc.returncode == 0, proc.stderr.decode()
    assert proc.stdout.decode().splitlines() == _cpython_results(cases)


def test_load_reads_board_json_from_the_cwd_under_the_unix_port(run_micropython, tmp_path):
    (tmp_path / "board.json").write_text(boardcfg.dumps({**MINIMAL, "id": 7, "hal": "sim"}))
    proc = run_micropython(
        "import boardcfg; c = boardcfg.load(); print(c['id'], c['hal'], c['i2c']['sda'])", cwd=tmp_path
    )
    assert proc.returncode == 0, proc.stderr.decode()
    assert proc.stdout.decode().split() == ["7", "sim", "21"]


def test_compiles_for_the_esp32(tmp_path):
    src = boardcfg.__file__
    proc = subprocess.run(
        [sys.executable, "-m", "mpy_cross", "-march=xtensawin", "-o", str(tmp_path / "boardcfg.mpy"), src],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "boardcfg.mpy").read_bytes()[:2] == b"M\x06"
