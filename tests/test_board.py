"""`magfuse board flash` and `magfuse board install`, without a board.

Install runs for real: mpremote copies into the MicroPython unix port behind a TcpBridge, whose working
directory is the "board's" filesystem. Flash runs esptool against a missing port and a silent pty, and
on a hand-made image (the ESP32 image format from esptool's docs, "Firmware Image Format").
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import FIRMWARE, micropython_binary

from magfuse import board, boardtools, cli
from magfuse.errors import UserError
from magfuse.fw import boardcfg
from magfuse.sim.serialbridge import PtyBridge, TcpBridge


@pytest.fixture
def magfuse(monkeypatch, capsys):
    """Run `magfuse ARGS...` with only the board verbs; returns (exit code, stdout, stderr)."""
    monkeypatch.setattr(cli, "_VERB_MODULES", ("magfuse.board",))

    def run(*argv: str):
        code = cli.main(list(argv))
        out, err = capsys.readouterr()
        return code, out, err

    return run


@pytest.fixture
def firmware(tmp_path) -> Path:
    """A small firmware tree with everything a real one may hold, board code or not."""
    fw = tmp_path / "firmware"
    files = {
        "main.py": "import boardcfg\nprint('main', boardcfg.load()['role'])\n",
        "anchor.py": "ROLE = 'anchor'\n",
        "mobile.py": "ROLE = 'mobile'\n",
        "lib/__init__.py": "",
        "lib/wire.py": "def version():\n    return 1\n",
        "hal/esp32.py": "NAME = 'esp32'\n",
        "hal/sim.py": "NAME = 'sim'\n",
        "hostfakes/machine.py": "class Pin: pass\n",
        "tests/test_wire.py": "def test(): pass\n",
    }
    for name, text in files.items():
        (fw / name).parent.mkdir(parents=True, exist_ok=True)
        (fw / name).write_text(text)
    shutil.copy(FIRMWARE / "lib" / "boardcfg.py", fw / "lib" / "boardcfg.py")
    return fw


def esp32_image(chip_id: int = 0, partition_table: bool = True) -> bytes:
    """A valid one-segment ESP32 image, padded like MicroPython's .bin to its partition table (0x8000)."""
    seg = bytes(range(32))
    extended = struct.pack("<B3sHBHH4sB", 0xEE, b"\0\0\0", chip_id, 0, 0, 0xFFFF, b"\0" * 4, 1)
    body = struct.pack("<BBBBI", 0xE9, 1, 2, 0x20, 0x40080400) + extended
    body += struct.pack("<II", 0x40080400, len(seg)) + seg
    checksum = 0xEF
    for byte in seg:
        checksum ^= byte
    body += b"\0" * (15 - len(body) % 16) + bytes([checksum])
    image = body + hashlib.sha256(body).digest()
    if partition_table:
        image += b"\xff" * (0x8000 - 0x1000 - len(image)) + b"\xaa\x50" + b"\xff" * 30
    return image


@pytest.fixture
def image(tmp_path) -> Path:
    path = tmp_path / "ESP32_GENERIC-20260101-v1.29.0.bin"
    path.write_bytes(esp32_image())
    return path


def device_env() -> dict:
    # sys.path as on a booted ESP32 ('', '.frozen', '/lib'), relative to the cwd that stands for "/".
    return dict(os.environ, MICROPYPATH=":.frozen:lib")


# ---------------------------------------------------------------------------------------------- install


def test_only_board_code_is_chosen(firmware):
    files, left = board.board_files(firmware)
    assert [f.remote for f in files] == [
        "lib/boardcfg.mpy",
        "lib/wire.mpy",
        "hal/esp32.mpy",
        "anchor.mpy",
        "mobile.mpy",
        "main.py",
    ]
    assert sorted(str(p.relative_to(firmware)) for p in left) == [
        "hal/sim.py",
        "hostfakes/machine.py",
        "lib/__init__.py",
        "tests/test_wire.py",
    ]


def test_the_real_tree_leaves_out_only_the_simulators_hardware_layer():
    """Every module the firmware runs goes on the board (positioning.py was once left behind, and the
    mobile node would not have booted); only the simulated hardware layer and the host's package marker stay."""
    tree = board.default_firmware_dir()
    files, left = board.board_files(tree)
    assert sorted(str(p.relative_to(tree)) for p in left) == [
        "hal/hmc5883l_model.py",
        "hal/sim.py",
        "hal/simfaults.py",
        "lib/__init__.py",
        *(f"lib/{m}.py" for m in sorted(board.HOST_ONLY)),
    ]
    remote = {f.remote for f in files}
    assert {"main.py", "anchor.mpy", "mobile.mpy", "positioning.mpy", "lib/locate.mpy"} <= remote


def test_a_module_named_like_a_board_builtin_is_refused(firmware):
    (firmware / "lib" / "machine.py").write_text("")
    with pytest.raises(UserError, match="machine.py has the name of the board's own machine module"):
        board.board_files(firmware)


def test_a_tree_without_main_is_refused(firmware, magfuse):
    (firmware / "main.py").unlink()
    code, _, err = magfuse(
        "board",
        "install",
        "--port",
        "/dev/null",
        "--role",
        "anchor",
        "--id",
        "1",
        "--firmware",
        str(firmware),
    )
    assert code == 2 and "main.py does not exist" in err


def test_a_module_micropython_cannot_compile_is_named(firmware, tmp_path, magfuse):
    (firmware / "lib" / "bad.py").write_text("x = 1\nmatch x:\n    case 1:\n        pass\n")
    code, _, err = magfuse(
        "board",
        "install",
        "--build-only",
        "--build",
        str(tmp_path / "b"),
        "--role",
        "anchor",
        "--id",
        "1",
        "--firmware",
        str(firmware),
    )
    assert code == 2 and "bad.py line 2 does not compile for the ESP32: SyntaxError: invalid syntax" in err


def test_install_to_a_simulated_board(firmware, tmp_path, magfuse):
    device = tmp_path / "device"
    (device / "lib").mkdir(parents=True)
    (device / "lib" / "wire.py").write_text("def version():\n    return 0\n")  # a stale source twin
    extra = tmp_path / "extra.json"
    extra.write_text(json.dumps({"channel": 6, "anchors": [1, 2, 3], "role": "mobile"}))
    with TcpBridge([micropython_binary()], env=device_env(), cwd=device) as b:
        code, out, err = magfuse(
            "board",
            "install",
            "--port",
            b.url,
            "--role",
            "anchor",
            "--id",
            "3",
            "--config",
            str(extra),
            "--hal",
            "sim",
            "--no-reset",
            "--firmware",
            str(firmware),
            "--build",
            str(tmp_path / "build"),
        )
        assert code == 0, err
        assert "not for the board: hal/sim.py, hostfakes/machine.py" in out

        on_board = sorted(str(p.relative_to(device)) for p in device.rglob("*") if p.is_file())
        assert on_board == [
            "anchor.mpy",
            "board.json",
            "hal/esp32.mpy",
            "lib/boardcfg.mpy",
            "lib/wire.mpy",
            "main.py",
            "mobile.mpy",
        ]
        for mpy in device.rglob("*.mpy"):
            assert mpy.read_bytes()[:2] == b"M\x06"  # mpy format version 6
        assert (device / "main.py").read_text() == (firmware / "main.py").read_text()
        cfg = boardcfg.load(str(device / "board.json"))
        assert cfg == board.board_config("anchor", 3, extra, "sim")
        assert (cfg["role"], cfg["id"], cfg["channel"], cfg["hal"]) == ("anchor", 3, 6, "sim")

        # The compiled modules import on the "board" and read board.json from its root.
        proc = subprocess.run(
            [
                sys.executable,
                "-m",
                "mpremote",
                "connect",
                b.url,
                "resume",
                "exec",
                "import boardcfg, wire, anchor; c = boardcfg.load(); print(c['role'], c['id'], wire.version())",
            ],
            capture_output=True,
            text=True,
            timeout=30,
        )
        assert proc.stdout.split() == ["anchor", "3", "1"], proc.stdout + proc.stderr
        assert b.connections == 3  # the REPL command (a fresh REPL: no answer), the install, the check


def test_install_commands_for_a_real_board(firmware, monkeypatch, magfuse):
    calls = []
    real_run = boardtools.run

    def fake_run(argv, echo=True):
        if "mpremote" in argv:
            calls.append(argv)
            return 0, ""
        return real_run(argv, echo)

    monkeypatch.setattr(boardtools, "run", fake_run)
    code, _, err = magfuse(
        "board",
        "install",
        "--port",
        "/dev/ttyUSB0",
        "--role",
        "mobile",
        "--id",
        "10",
        "--firmware",
        str(firmware),
    )
    assert code == 0, err
    (argv,) = calls
    assert argv[3:5] == ["connect", "/dev/ttyUSB0"] and "resume" not in argv  # soft reset first: clean heap
    copies = [argv[i + 2] for i, a in enumerate(argv) if a == "cp"]
    assert copies[-2:] == [":board.json", ":main.py"] and argv[-2:] == ["+", "reset"]


def test_build_only_merges_config_file_under_the_command_line(firmware, tmp_path, magfuse):
    extra = tmp_path / "extra.json"
    extra.write_text(json.dumps({"i2c": {"freq": 100000}, "id": 9, "hal": "sim"}))
    code, _, err = magfuse(
        "board",
        "install",
        "--build-only",
        "--build",
        str(tmp_path / "b"),
        "--role",
        "mobile",
        "--id",
        "12",
        "--config",
        str(extra),
        "--firmware",
        str(firmware),
    )
    assert code == 0, err
    cfg = boardcfg.load(str(tmp_path / "b" / "board.json"))
    assert (cfg["id"], cfg["hal"], cfg["i2c"]["freq"], cfg["i2c"]["scl"]) == (12, "sim", 100000, 22)


@pytest.mark.parametrize(
    "text, message",
    [
        ('{"chanel": 6}', "extra.json: unknown key 'chanel'"),
        ('{"channel": 20}', "extra.json: 'channel' must be an integer 1..13, got 20"),
        ("[1]", "extra.json must hold a JSON object"),
        ("{", "extra.json is not valid JSON"),
    ],
)
def test_bad_config_file(firmware, tmp_path, magfuse, text, message):
    (tmp_path / "extra.json").write_text(text)
    code, _, err = magfuse(
        "board",
        "install",
        "--port",
        "/dev/null",
        "--role",
        "anchor",
        "--id",
        "1",
        "--config",
        str(tmp_path / "extra.json"),
        "--firmware",
        str(firmware),
    )
    assert code == 2 and message in err


def test_install_without_a_board_fails_fast(firmware, tmp_path, magfuse):
    port = str(tmp_path / "ttyUSB0")
    start = time.monotonic()
    code, _, err = magfuse(
        "board", "install", "--port", port, "--role", "anchor", "--id", "1", "--firmware", str(firmware)
    )
    assert code == 2 and f"no board answers on {port}: mpremote could not open it" in err
    assert time.monotonic() - start < 5


# ---------------------------------------------------------------------------------------------- flash


def test_flash_without_a_board_fails_fast(image, tmp_path, magfuse):
    port = str(tmp_path / "ttyUSB0")
    start = time.monotonic()
    code, _, err = magfuse("board", "flash", "--port", port, "--image", str(image))
    assert code == 2 and f"no board answers on {port}: the port does not exist or is busy" in err
    assert time.monotonic() - start < 5


def test_flash_against_a_silent_port(image, magfuse):
    with PtyBridge([sys.executable, "-c", "import sys; sys.stdin.buffer.read()"]) as b:
        code, _, err = magfuse(
            "board", "flash", "--port", b.port, "--image", str(image), "--connect-attempts", "1"
        )
    assert code == 2
    assert f"no board answers on {b.port}: the ESP32 bootloader sent nothing back" in err
    assert "No serial data received" in err and "Traceback" not in err


@pytest.mark.parametrize(
    "content, message",
    [
        (
            b"not a firmware image\n" * 10,
            "is not an ESP32 firmware image (esptool image-info: This is not a valid image",
        ),
        (esp32_image(chip_id=9), "is a firmware image for ESP32-S3, not for esp32"),
        (
            esp32_image(partition_table=False),
            "not a whole MicroPython firmware (no partition table at flash 0x8000)",
        ),
    ],
)
def test_flash_refuses_what_is_not_an_esp32_micropython_image(tmp_path, magfuse, content, message):
    path = tmp_path / "firmware.bin"
    path.write_bytes(content)
    code, _, err = magfuse("board", "flash", "--port", "/dev/ttyUSB0", "--image", str(path))
    assert code == 2 and message in err


def test_flash_refuses_a_missing_image(tmp_path, magfuse):
    code, _, err = magfuse("board", "flash", "--port", "/dev/ttyUSB0", "--image", str(tmp_path / "none.bin"))
    assert code == 2 and "none.bin does not exist" in err


def test_flash_erases_then_writes_at_0x1000(image, monkeypatch, magfuse):
    calls = []
    real_run = boardtools.run

    def fake_run(argv, echo=True):
        if "image-info" in argv:
            return real_run(argv, echo)
        calls.append(argv[3:])
        return 0, ""

    monkeypatch.setattr(boardtools, "run", fake_run)
    monkeypatch.setattr(board, "FIRST_BOOT_S", 0)
    code, _, err = magfuse("board", "flash", "--port", "/dev/ttyUSB0", "--image", str(image), "--erase")
    assert code == 0, err
    assert calls == [
        ["--chip", "esp32", "--port", "/dev/ttyUSB0", "erase-flash"],
        [
            "--chip",
            "esp32",
            "--port",
            "/dev/ttyUSB0",
            "--baud",
            "460800",
            "write-flash",
            "0x1000",
            str(image),
        ],
    ]


@pytest.mark.parametrize(
    "output, sentence",
    [
        (
            "ERROR: A fatal error occurred: Could not open /dev/ttyUSB0, the port is busy or doesn't exist.",
            "no board answers on /dev/ttyUSB0: the port does not exist or is busy",
        ),
        (
            "ERROR: A fatal error occurred: Failed to connect to ESP32: No serial data received.",
            "no board answers on /dev/ttyUSB0: the ESP32 bootloader sent nothing back",
        ),
        (
            "A fatal error occurred: Failed to connect to ESP32: Wrong boot mode detected (0x13).",
            "the ESP32 on /dev/ttyUSB0 is not in download mode",
        ),
        (
            "A fatal error occurred: This chip is ESP32-S3, not ESP32. Wrong chip argument?",
            "esptool write-flash failed on /dev/ttyUSB0: This chip is ESP32-S3, not ESP32. Wrong chip argument?",
        ),
    ],
)
def test_esptool_failures_become_one_sentence(output, sentence):
    assert boardtools.esptool_failure("/dev/ttyUSB0", output, "write-flash").startswith(sentence)


@pytest.mark.parametrize(
    "output, sentence",
    [
        (
            "mpremote: failed to access /dev/ttyUSB0 (it may be in use by another program)",
            "no board answers on /dev/ttyUSB0: mpremote could not open it",
        ),
        (
            "b''\nmpremote: could not enter raw repl",
            "no board answers on /dev/ttyUSB0: mpremote could not reach",
        ),
        (
            "cp x :x\nmpremote: cp: x: No space left on device.",
            "mpremote failed on /dev/ttyUSB0: cp: x: No space left on device.",
        ),
    ],
)
def test_mpremote_failures_become_one_sentence(output, sentence):
    assert boardtools.mpremote_failure("/dev/ttyUSB0", output).startswith(sentence)
