"""Redeploy in place (issue #15): `magfuse board install` (make deploy) to a running node, and `board flash`
keeping the board's calib.json, model.mfq and positioning settings, against a simulated board over its pty
with the real mpremote. Only esptool is a stand-in here (it needs an ESP32's ROM bootloader): its erase
empties the simulated board's filesystem, as erase-flash does."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from test_board import esp32_image

from magfuse import board, boardtools
from magfuse.cli import main
from magfuse.link import BoardLink
from magfuse.sim.boardsim import FIRMWARE, SimBoard

KEPT = {
    "calib.json": b'{"schema": 1, "f32": "", "m": [], "b_ut": []}',
    "model.mfq": b"MFQ\x01" + bytes(range(200)),
    "position.json": json.dumps({"rate_dhz": 0, "text": True, "fingerprints": False}).encode(),
}


def board_files(sim) -> list[str]:
    """The simulated board's root listing, asked of its REPL through mpremote."""
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "mpremote",
            "connect",
            sim.port,
            "resume",
            "exec",
            "import os; print(sorted(os.listdir()))",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 0, out.stdout + out.stderr
    return eval(out.stdout.strip().splitlines()[-1])


def test_install_reaches_a_running_node(tmp_path, capsys):
    with SimBoard("room", seed=1) as sim:
        with BoardLink(sim.port) as link:
            link.hello()  # the firmware runs: it ignores Ctrl-C, so mpremote alone could not reach its REPL
        (sim.workdir / "main.py").write_text("stale\n")
        argv = ["board", "install", "--port", sim.port, "--role", "mobile", "--id", "100", "--hal", "sim"]
        assert main([*argv, "--no-reset", "--firmware", str(FIRMWARE)]) == 0, capsys.readouterr().err
        on_board = set(board_files(sim))
        assert {"main.py", "mobile.mpy", "positioning.mpy", "board.json", "lib", "hal"} <= on_board
        assert (sim.workdir / "main.py").read_text() == (FIRMWARE / "main.py").read_text()
        assert json.loads((sim.workdir / "board.json").read_text())["hal"] == "sim"


@pytest.fixture
def fake_esptool(monkeypatch):
    """esptool's erase-flash and write-flash, on the simulated board whose folder is set in `target`."""
    real = boardtools.run
    target: dict = {}

    def run(argv, echo=True):
        if "esptool" in argv and "image-info" not in argv:
            if "erase-flash" in argv:
                for p in target["dir"].iterdir():
                    if p.is_file():
                        p.unlink()
            return 0, ""
        return real(argv, echo)

    monkeypatch.setattr(boardtools, "run", run)
    monkeypatch.setattr(board, "FIRST_BOOT_S", 0)
    return target


@pytest.mark.parametrize("erase", [False, True])
def test_flash_keeps_the_boards_files_unless_asked_to_erase_them(tmp_path, fake_esptool, capsys, erase):
    image = tmp_path / "ESP32_GENERIC-20260101-v1.29.0.bin"
    image.write_bytes(esp32_image())
    work = tmp_path / "board"
    work.mkdir()
    for name, data in KEPT.items():
        (work / name).write_bytes(data)
    with SimBoard("room", seed=1, workdir=work) as sim:
        fake_esptool["dir"] = work
        with BoardLink(sim.port) as link:
            link.hello()
        argv = ["board", "flash", "--port", sim.port, "--image", str(image)]
        assert main(argv + (["--erase"] if erase else [])) == 0, capsys.readouterr().err
    out = capsys.readouterr().out
    kept = {p.name: p.read_bytes() for p in work.iterdir() if p.name in KEPT}
    if erase:
        assert kept == {}
    else:
        assert kept == KEPT and "kept calib.json, model.mfq, position.json" in out
