"""Scenario variants: a scenario file that names a base scenario and the changes made to it since.

    >>> scn = load_scenario("lab-anchor-moved")     # lab with anchor 3 moved 2 m along the north wall
    >>> [(a.id, a.x) for a in scn.anchors][2]
    (3, 9.95)

A variant keeps everything of its base that it does not change, and keeps its anchors and obstacles in
the base's order, so World(variant, seed) is World(base, seed) with only the changes made: the same
shadowing, fading, drift and per-anchor power spread (they are drawn per anchor index), the same magnetic
dipoles for every obstacle (a moved obstacle keeps its size, so its dipoles and their remanent directions
are the base's, moved with it). This is what a map made in the base world, checked in the variant's,
should find changed (magfuse.mapping.change). docs/scenarios.md, "Variants", has the schema:

    [variant]
    schema_version = 2                 # 1 still reads: it has no [variant.radio]
    name = "lab-anchor-moved"
    base = "lab"                       # a built-in name or a path relative to this file
    description = "..."

    [[variant.anchors]]                # any number: one anchor each
    id = 3
    dx = -2.0                          # metres (dx, dy, dz default 0)
    tx_db = -6.0                       # transmit power change, dB (default 0)
    off = true                         # switched off: never heard (default false)

    [[variant.obstacles]]
    name = "metal cabinets (west)"     # the base obstacle's name
    dx = 0.0
    dy = 1.5

    [variant.radio]                    # schema_version 2: the people about (RADIO_KEYS), the rest the base's
    people_db = 5.0

A [variant.radio] table changes what a site's hour changes, the people and robots moving about
(docs/simulator.md, "People"), not the site's own physics: its other radio keys are refused. The people
field draws from its own streams, so World(variant, seed) still has the base's shadowing, fading and drift.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from types import ModuleType
from typing import Any

OFF_DB = -300.0  # a switched-off anchor: its power this far down is never above any receiver's sensitivity
SCHEMA_VERSION = 2  # 2: [variant.radio]
READS = (1, 2)
# The radio keys a [variant.radio] may change (the people about, docs/simulator.md "People"), with the
# bounds parse_scenario holds them to.
RADIO_KEYS = {
    "people_db": {"nonneg": True},
    "people_time_s": {"positive": True},
    "people_corr_m": {"positive": True},
}


def parse_variant(data: dict, source: str, folder: Path | None, sc: ModuleType) -> Any:
    """The scenario a [variant] table describes (see the module docstring); sc is magfuse.sim.scenario,
    which calls this for a file holding [variant] (passed in, so the two modules import in one direction)."""
    top = sc._Fields(source, "variant", data.get("variant"))
    version = top.get("schema_version", int)
    if version not in READS:
        raise top.err("schema_version", f"is {version}; this magfuse reads variant versions 1 and 2")
    name = top.get("name", str)
    description = top.get("description", str, "")
    base_name = top.get("base", str)
    anchors_t = top.get("anchors", list, [])
    obstacles_t = top.get("obstacles", list, [])
    if version < 2 and "radio" in top.table:
        raise top.err("radio", "needs variant.schema_version 2")
    top.used.add("radio")
    radio_t = top.table.get("radio", {})
    top.done()
    extra = sorted(set(data) - {"variant"})
    if extra:
        raise sc.ScenarioError(f"scenario {source}: [{extra[0]}] is not a known section of a variant")
    base_path = base_name
    if base_name not in sc.BUILTIN and folder is not None:
        base_path = str(folder / base_name)
    base = sc.load_scenario(base_path)
    if base_name == name:
        raise top.err("base", "names the variant itself")

    anchors = list(base.anchors)
    for i, t in enumerate(anchors_t):
        f = sc._Fields(source, f"variant.anchors[{i}]", t)
        aid = f.get("id", int)
        k = _find(f, "id", [a.id for a in anchors], aid, f"= {aid} is not an anchor of {base.name}")
        a = anchors[k]
        moved = replace(
            a,
            x=a.x + f.get("dx", float, 0.0),
            y=a.y + f.get("dy", float, 0.0),
            z=a.z + f.get("dz", float, 0.0),
            tx_offset_db=a.tx_offset_db
            + f.get("tx_db", float, 0.0)
            + (OFF_DB if f.get("off", bool, False) else 0.0),
        )
        f.done()
        if not (0 <= moved.x <= base.width_m and 0 <= moved.y <= base.depth_m and moved.z >= 0):
            raise f.err(
                "dx", f"moves anchor {aid} to ({moved.x:g}, {moved.y:g}, {moved.z:g}), outside the room"
            )
        anchors[k] = moved

    obstacles = list(base.obstacles)
    for i, t in enumerate(obstacles_t):
        f = sc._Fields(source, f"variant.obstacles[{i}]", t)
        oname = f.get("name", str)
        k = _find(
            f, "name", [o.name for o in obstacles], oname, f"'{oname}' is not an obstacle of {base.name}"
        )
        dx, dy = f.get("dx", float, 0.0), f.get("dy", float, 0.0)
        f.done()
        o = obstacles[k]
        moved_o = replace(o, x0=o.x0 + dx, x1=o.x1 + dx, y0=o.y0 + dy, y1=o.y1 + dy)
        if min(moved_o.x0, moved_o.y0) < 0 or moved_o.x1 > base.width_m or moved_o.y1 > base.depth_m:
            raise f.err("dx", f"moves '{oname}' outside the room")
        obstacles[k] = moved_o

    return replace(
        base,
        name=name,
        description=description or base.description,
        source=source,
        radio=_radio(sc._Fields(source, "variant.radio", radio_t), base.radio),
        anchors=tuple(anchors),
        obstacles=tuple(obstacles),
    )


def _radio(f: Any, radio: Any) -> Any:
    """The base's radio with the [variant.radio] keys changed, each checked as parse_scenario checks it;
    any other key is refused in one sentence naming the keys a variant may change."""
    extra = sorted(set(f.table) - set(RADIO_KEYS))
    if extra:
        raise f.err(extra[0], f"is not a key a variant may change (it may change {', '.join(RADIO_KEYS)})")
    changed = {k: f.get(k, float, getattr(radio, k), **bound) for k, bound in RADIO_KEYS.items()}
    f.done()
    return replace(radio, **changed)


def _find(f: Any, key: str, have: list, value, missing: str) -> int:
    """The index of value in have; the field's error saying missing when it is not there."""
    if value not in have:
        raise f.err(key, missing)
    return have.index(value)


__all__ = ["OFF_DB", "READS", "SCHEMA_VERSION", "parse_variant"]
