"""What `magfuse board install` puts on a board is import-closed, and the host-only modules stay off it.

On a stock ESP32_GENERIC image every module the firmware imports is bytecode on the heap (docs/board-profiles.md),
so the host's halves of shared code live in modules of their own (magfuse.board.HOST_ONLY). These checks read
the real firmware tree's source: every import a board module makes (at the top or inside a function, the
host's relative-import branches aside) resolves to a module installed beside it or to one the board has
built in, and none to a host-only module.
"""

from __future__ import annotations

import ast
from pathlib import Path

from magfuse import board


def _imports(source: Path, tree: Path) -> set[str]:
    """The absolute module names a file imports anywhere in it (relative imports are the host's package's)."""
    out = set()
    for node in ast.walk(ast.parse(source.read_text())):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add(node.module)
            # `from hal import esp32 as hal` imports the submodule hal.esp32 (hal.WATCHDOG_MS is a name)
            if node.module == "hal":
                out.update(f"hal.{a.name}" for a in node.names if (tree / "hal" / f"{a.name}.py").is_file())
    return out


def _installed(tree: Path) -> dict[str, Path]:
    files, _ = board.board_files(tree)
    # lib/x.mpy and x.mpy are both the top-level module x on the board (/lib is on its sys.path)
    return {
        f.remote.removeprefix("lib/").rsplit(".", 1)[0].replace("/", "."): f.source
        for f in files
        if f.remote.startswith(("lib/", "hal/")) or "/" not in f.remote
    }


def test_the_host_only_modules_exist_and_stay_off_the_board():
    tree = board.default_firmware_dir()
    _, left = board.board_files(tree)
    for name in board.HOST_ONLY:
        assert (tree / "lib" / f"{name}.py").is_file(), name
        assert tree / "lib" / f"{name}.py" in left, name


def test_every_import_on_the_board_is_installed_or_built_in_and_none_is_host_only():
    tree = board.default_firmware_dir()
    mods = _installed(tree)
    assert {"main", "mobile", "wire", "mlpq", "hal.esp32"} <= set(mods)
    missing = {}
    for name, source in mods.items():
        for imp in _imports(source, tree):
            assert imp.split(".")[0] not in board.HOST_ONLY, f"{source} imports the host-only {imp}"
            if imp not in mods and imp.split(".")[0] not in board._BOARD_MODULES and imp != "hal":
                missing.setdefault(imp, []).append(name)
    # main.py starts the simulated hardware layer when board.json says "hal": "sim" (never on a board)
    assert missing == {"hal.sim": ["main"]}, missing
