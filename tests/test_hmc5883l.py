"""HMC5883L driver (firmware/lib/hmc5883l.py) against its register model (firmware/hal/hmc5883l_model.py).

The checks live in tests/mpy/hmc5883l_checks.py and run twice: here under CPython, one pytest case each, and
as a script under the MicroPython unix port. Plus: the driver's tables agree with the simulator's, and both
files compile with mpy-cross for the ESP32 (xtensawin) and still work as .mpy.
"""

from __future__ import annotations

import importlib.util
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from magfuse.fw import hmc5883l
from magfuse.sim import magnetic

ROOT = Path(__file__).resolve().parent.parent
HAL = ROOT / "firmware" / "hal"
DRIVER_FILE = ROOT / "firmware" / "lib" / "hmc5883l.py"
MODEL_FILE = HAL / "hmc5883l_model.py"
CHECKS_FILE = Path(__file__).resolve().parent / "mpy" / "hmc5883l_checks.py"


def _load(name: str, path: Path):
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


model = _load("hmc5883l_model", MODEL_FILE)
checks = _load("hmc5883l_checks", CHECKS_FILE)


@pytest.mark.parametrize("check", checks.CHECKS, ids=lambda c: c.__name__)
def test_cpython(check):
    check(hmc5883l, model)


def test_micropython(run_micropython):
    proc = run_micropython(CHECKS_FILE, extra_path=(HAL,))
    out = proc.stdout.decode()
    assert proc.returncode == 0, out + proc.stderr.decode()
    for check in checks.CHECKS:
        assert f"ok {check.__name__}\n" in out, out
    assert f"{len(checks.CHECKS)} passed, 0 failed" in out


def test_micropython_reports_failure(run_micropython, tmp_path):
    """The script's exit code means something: a model whose bias is out of limits makes it fail."""
    broken = tmp_path / "hmc5883l_model.py"
    broken.write_text(MODEL_FILE.read_text().replace("(1.16, 1.16, 1.08)", "(0.5, 1.16, 1.08)"))
    proc = run_micropython(CHECKS_FILE, extra_path=(tmp_path, HAL))
    out = proc.stdout.decode()
    assert proc.returncode == 1, out
    assert "FAIL check_self_test_pass" in out and "ok check_self_test_fail" in out, out


def test_tables_match_simulator():
    """The driver's units are the datasheet's, and the register model and the simulator take them from it."""
    assert hmc5883l.GAIN_LSB_PER_GAUSS == checks.GOLDEN_LSB
    assert model.GAIN_LSB_PER_GAUSS == magnetic.GAIN_LSB_PER_GAUSS == hmc5883l.GAIN_LSB_PER_GAUSS
    assert magnetic.OVERFLOW == -4096 == hmc5883l.OVERFLOW == model.OVERFLOW
    assert magnetic.UT_PER_GAUSS == 100.0 == hmc5883l.UT_PER_GAUSS == model.UT_PER_GAUSS
    assert (magnetic.ADC_MIN, magnetic.ADC_MAX) == (model.ADC_MIN, model.ADC_MAX)


def test_simulator_counts_feed_the_model():
    """The world simulator's quantised counts (numpy int16, X, Y, Z) go through the model and driver as is."""
    import numpy as np

    rng = np.random.default_rng(1)
    here = {"b_ut": np.zeros(3)}  # the field "at the robot's pose", as the simulated hardware layer sets it

    def source(gain):
        return tuple(magnetic.hmc_counts(here["b_ut"], gain, 0.0, rng))

    bus = model.FakeI2C()
    chip = bus.attach(model.HMC5883LModel(source=source))
    mag = hmc5883l.HMC5883L(bus, sleep_ms=chip.sleep_ms, gain=1)
    for b_ut in ([20.0, -5.0, -40.0], [-3.0, 7.5, 60.0], [150.0, 0.0, 0.0]):
        here["b_ut"] = np.array(b_ut)
        for gain in (1, 7):
            mag.set_gain(gain)
            raw = mag.read_raw()
            assert raw == tuple(int(v) for v in magnetic.hmc_counts(here["b_ut"], gain, 0.0, rng))
            back = magnetic.counts_to_ut(np.array(raw), gain)
            assert np.allclose(np.array(mag.to_ut(raw)), back, equal_nan=True)
    # 150 uT on X: 1635 counts at gain 1, but 2055 at gain 0, beyond 2047: overflow, as in the simulator.
    mag.set_gain(0)
    raw = mag.read_raw()
    assert raw[0] == -4096 and hmc5883l.overflowed(raw)


def test_field_conversion_matches_simulator():
    """The model's field_ut path rounds as the simulator's hmc_counts does (half to even)."""
    import numpy as np

    rng = np.random.default_rng(0)
    chip = model.HMC5883LModel()
    for b in rng.uniform(-180.0, 180.0, (200, 3)):
        for gain in range(8):
            chip.field_ut = tuple(float(v) for v in b)
            chip.crb = gain << 5
            chip._gain_active = gain
            chip._measure()
            assert chip.last_counts == tuple(int(v) for v in magnetic.hmc_counts(b, gain, 0.0, rng)), (
                b,
                gain,
            )


def _mpy_cross() -> str:
    beside = Path(sys.executable).with_name("mpy-cross")
    found = str(beside) if beside.exists() else shutil.which("mpy-cross")
    if not found:
        pytest.skip("mpy-cross is not installed")
    return found


def test_mpy_cross_xtensawin(tmp_path, run_micropython):
    """Both files compile for the ESP32 and, being bytecode only, the .mpy files still pass the checks."""
    for src in (DRIVER_FILE, MODEL_FILE):
        out = tmp_path / (src.stem + ".mpy")
        proc = subprocess.run(
            [_mpy_cross(), "-march=xtensawin", "-o", str(out), str(src)], capture_output=True, text=True
        )
        assert proc.returncode == 0, proc.stderr
        assert out.read_bytes()[:2] == b"M\x06"
    proc = run_micropython(CHECKS_FILE, extra_path=(tmp_path, HAL))
    out = proc.stdout.decode()
    assert proc.returncode == 0, out + proc.stderr.decode()
    assert "hmc5883l.mpy" in out and "hmc5883l_model.mpy" in out, out
    assert f"{len(checks.CHECKS)} passed, 0 failed" in out
