"""Static gates on all firmware: it compiles for the ESP32 (xtensawin) and imports under the unix port."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import FIRMWARE, ROOT

SOURCES = sorted(p for p in FIRMWARE.rglob("*.py"))


def _module(p: Path) -> str:
    """The name a board imports a file by: lib/ is on the board's path, hal/ is a package."""
    if p.parent.name == "lib":
        return p.stem
    return ".".join(p.relative_to(FIRMWARE).with_suffix("").parts)


# main.py runs the board; the hardware layers need their hardware (the ESP32 one is checked with stand-ins).
MODULES = [
    _module(p) for p in SOURCES if p.stem != "__init__" and _module(p) not in ("main", "hal.esp32", "hal.sim")
]


def _mpy_cross() -> str:
    beside = Path(sys.executable).with_name("mpy-cross")
    return str(beside) if beside.exists() else shutil.which("mpy-cross") or "mpy-cross"


@pytest.mark.parametrize("src", SOURCES, ids=lambda p: str(p.relative_to(FIRMWARE)))
def test_every_firmware_file_compiles_for_the_esp32(src, tmp_path):
    out = tmp_path / (src.stem + ".mpy")
    proc = subprocess.run([_mpy_cross(), "-march=xtensawin", "-o", str(out), str(src)], capture_output=True)
    assert proc.returncode == 0, proc.stderr.decode()
    assert out.read_bytes()[:2] == b"M\x06"


def test_firmware_modules_import_under_the_unix_port(run_micropython):
    script = "".join(f"import {m}\n" for m in MODULES) + f"print('imported', {len(MODULES)})\n"
    proc = run_micropython(script)
    assert proc.returncode == 0, proc.stderr.decode() + proc.stdout.decode()
    assert f"imported {len(MODULES)}" in proc.stdout.decode()


def test_the_esp32_hardware_layer_drives_the_documented_api(run_micropython):
    fakes = ROOT / "tests" / "mpy" / "fakes"
    proc = run_micropython(ROOT / "tests" / "mpy" / "esp32_hal_check.py", extra_path=(fakes,))
    assert proc.returncode == 0, proc.stderr.decode() + proc.stdout.decode()
    assert "esp32 hal ok" in proc.stdout.decode()
