"""The import direction of docs/architecture.md ("Import direction"), checked on the source by parsing it.

Every import counts, at module level or inside a function (a lazy import is still a dependency):

- the simulator is a leaf: magfuse.sim.* imports only itself and the shared leaves in SIM_MAY_IMPORT;
- app modules import from the simulator only its scenario file format (magfuse.sim.scenario), except the
  composition modules in COMPOSITION, which put the simulated world and the app together;
- no import cycle among the modules of host/magfuse.
"""

from __future__ import annotations

import ast
from pathlib import Path

from conftest import ROOT

HOST = ROOT / "host" / "magfuse"
FW = ROOT / "firmware" / "lib"  # imported by the host as magfuse.fw

# What the simulator may import besides itself: the firmware's shared logic, and leaves of the app that
# know nothing of the app (one-sentence errors, atomic writes, the floor-plan drawing).
SIM_MAY_IMPORT = ("magfuse.fw", "magfuse.errors", "magfuse.atomic", "magfuse.plots")
# The one part of the simulator the app may read: the documented scenario file format (docs/scenarios.md).
APP_MAY_IMPORT_FROM_SIM = ("magfuse.sim.scenario",)
# Modules that compose the app with the simulated world: the command (which registers `magfuse sim`'s
# verbs), the simulated end-to-end demo, the simulated fleet's demo of `magfuse serve`, and the simulated
# drives and re-drives of magfuse.mapping.
COMPOSITION = ("magfuse.cli", "magfuse.demo", "magfuse.serve.demo", "magfuse.mapping.simdrive")
COMPOSITION += ("magfuse.mapping.simchange",)
# The simulated building's Wi-Fi survey handed to learning as its ScanData (magfuse.learn.scan).
COMPOSITION += ("magfuse.sim.scan",)
# The sim-tracks verb: the simulator's walks written as a tracks CSV, with the app's argument checks.
COMPOSITION += ("magfuse.sim.trackscsv",)


def _name(path: Path, root: Path, package: str) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join([package, *parts])


def _modules() -> dict[str, Path]:
    mods = {_name(p, HOST, "magfuse"): p for p in HOST.rglob("*.py") if "__pycache__" not in p.parts}
    mods.update({_name(p, FW, "magfuse.fw"): p for p in FW.glob("*.py")})
    return mods


MODULES = _modules()


def _within(name: str, prefixes) -> bool:
    return any(name == p or name.startswith(p + ".") for p in prefixes)


def _known(name: str) -> str:
    """The most specific module of ours that importing `name` names (itself, or the package holding it)."""
    while name not in MODULES and "." in name:
        name = name.rpartition(".")[0]
    return name


def _imports(module: str) -> set[str]:
    """Every module of ours that `module` imports, anywhere in its source."""
    path = MODULES[module]
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            found.update(_known(a.name) for a in node.names if _within(a.name, ("magfuse",)))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                name = ".".join([*base, node.module] if node.module else base)
            else:
                name = node.module or ""
            if not _within(name, ("magfuse",)):
                continue
            for a in node.names:
                sub = f"{name}.{a.name}"
                found.add(sub if sub in MODULES else _known(name))
    found.discard(module)
    return found


GRAPH = {m: _imports(m) for m in MODULES if not m.startswith("magfuse.fw")}


def test_the_check_sees_the_package():
    assert "magfuse.cli" in GRAPH and "magfuse.sim.scenario" in GRAPH and "magfuse.fw.wire" in MODULES
    assert "magfuse.sim.scenario" in GRAPH["magfuse.plan"]  # a lazy import inside a function counts


def test_the_simulator_is_a_leaf():
    bad = sorted(
        f"{m} -> {t}"
        for m, targets in GRAPH.items()
        if _within(m, ("magfuse.sim",)) and m not in COMPOSITION
        for t in targets
        if not _within(t, ("magfuse.sim", *SIM_MAY_IMPORT))
    )
    assert not bad, "the simulator imports the app: " + "; ".join(bad)


def test_the_app_reads_only_the_scenario_format_of_the_simulator():
    bad = sorted(
        f"{m} -> {t}"
        for m, targets in GRAPH.items()
        if not _within(m, ("magfuse.sim", *COMPOSITION))
        for t in targets
        if _within(t, ("magfuse.sim",)) and not _within(t, APP_MAY_IMPORT_FROM_SIM)
    )
    assert not bad, "app modules import the simulator's internals: " + "; ".join(bad)


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in graph:
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(out)


def test_the_cycle_check_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_cycle_in_the_host_package():
    cycles = _cycles(GRAPH)
    detail = [
        " <-> ".join(comp)
        + " ("
        + ", ".join(f"{m} -> {t}" for m in comp for t in sorted(GRAPH[m]) if t in comp)
        + ")"
        for comp in cycles
    ]
    assert not cycles, "import cycles: " + "; ".join(detail)
