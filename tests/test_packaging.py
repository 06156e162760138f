"""The wheel carries every package of the host, the firmware tree and the scenario files (pyproject.toml).

tools/check_install.sh installs the wheel into a fresh venv and runs it; this is the fast half: a new
subpackage missing from pyproject's explicit list would be left out of the wheel (and work only editable).
"""

from __future__ import annotations

import tomllib

from conftest import ROOT


def _setuptools() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]


def test_every_host_package_is_in_the_wheel():
    host = ROOT / "host"
    found = {
        ".".join(p.parent.relative_to(host).parts)
        for p in (host / "magfuse").rglob("__init__.py")
        if "__pycache__" not in p.parts
    }
    assert found - set(_setuptools()["packages"]) == set()


def test_the_firmware_tree_and_the_scenarios_travel_as_package_data():
    cfg = _setuptools()
    assert cfg["package-dir"]["magfuse.firmware"] == "firmware"
    fw = ROOT / "host" / "magfuse" / "fw"  # magfuse.fw: the very files of firmware/lib, through a symlink
    assert fw.is_symlink() and fw.resolve() == (ROOT / "firmware" / "lib").resolve()
    assert {"magfuse.fw", "magfuse.firmware", "magfuse.firmware.hal", "magfuse.firmware.lib"} <= set(
        cfg["packages"]
    )
    assert (ROOT / "firmware" / "__init__.py").is_file() and (
        ROOT / "firmware" / "hal" / "__init__.py"
    ).is_file()
    assert cfg["package-data"]["magfuse.sim.scenarios"] == ["*.toml"]
    assert {"lab.toml", "room.toml"} <= {
        p.name for p in (ROOT / "host" / "magfuse" / "sim" / "scenarios").glob("*.toml")
    }
