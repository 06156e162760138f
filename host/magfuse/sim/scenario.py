"""Scenario files: the floor plan, anchors, obstacles and physics parameters of one site (TOML).

    >>> scn = load_scenario("lab")          # a built-in name, or a path to a .toml file
    >>> len(scn.anchors), scn.width_m
    (5, 12.0)
    >>> len(scn.grid_points()), len(scn.test_points())   # where a survey stands; no world seed involved
    (1408, 20)

The schema is documented in docs/scenarios.md. Every error names the offending field and is raised as
ScenarioError, a UserError, so the CLI prints one sentence and exits non-zero.
"""

from __future__ import annotations

import math
import sys
import tomllib
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any, TypeVar, overload

import numpy as np

from magfuse.errors import UserError
from magfuse.sim.building import Building, parse_building
from magfuse.sim.materials import MATERIALS, Material, material_names
from magfuse.sim.rogue import MODES as ROGUE_MODES
from magfuse.sim.rogue import Rogue

# 2: a building's floors and Wi-Fi access points ([building], [[access_points]]); 3: people (radio.people_*)
SCHEMA_VERSION = 3
READS = (1, 2, 3)  # a version-1 file is read as before (it has no building), a version-2 one has no people
PEOPLE_KEYS = ("people_db", "people_time_s", "people_corr_m")  # [radio] keys of schema version 3
BUILTIN = ("room", "lab", "lab-day", "office", "office-3f")  # lab-day: the lab by day, a variant (people)
# lab with one change each (magfuse.sim.variant; docs/scenarios.md, "Variants")
VARIANTS = ("lab-anchor-moved", "lab-anchor-off", "lab-anchor-weak", "lab-cabinet-moved")

T = TypeVar("T")
D = TypeVar("D")


class ScenarioError(UserError):
    """A scenario that cannot be loaded; the message names the file and the field."""


@dataclass(frozen=True)
class Anchor:
    id: int
    x: float
    y: float
    z: float
    tx_offset_db: float = 0.0  # hardware spread of this anchor's output power


@dataclass(frozen=True)
class Obstacle:
    name: str
    material: Material
    x0: float
    y0: float
    x1: float
    y1: float
    blocks_grid: bool  # the robot cannot stand on it (white in the paper's heatmaps)
    is_wall: bool  # a thin wall segment (x0,y0)-(x1,y1) rather than a rectangle

    def contains(self, x, y, margin: float = 0.0):
        """True where (x, y) lies in the rectangle grown by margin (numpy-friendly)."""
        return (
            (x >= self.x0 - margin)
            & (x <= self.x1 + margin)
            & (y >= self.y0 - margin)
            & (y <= self.y1 + margin)
        )

    @property
    def area_m2(self) -> float:
        return 0.0 if self.is_wall else (self.x1 - self.x0) * (self.y1 - self.y0)


@dataclass(frozen=True)
class Site:
    name: str
    total_field_ut: float
    inclination_deg: float
    declination_deg: float
    plan_x_bearing_deg: float  # compass bearing of the plan's +x axis, clockwise from true north


@dataclass(frozen=True)
class Radio:
    tx_power_dbm: float
    loss_at_1m_db: float  # tx power minus this is the mean RSSI at 1 m
    path_loss_exponent: float
    anchor_tx_spread_db: float
    shadowing_sigma_db: float
    shadowing_decorrelation_m: float
    fading_k_factor_db: float  # Rician K: direct-to-scattered power ratio of the static multipath
    frequency_mhz: float
    noise_sigma_db: float
    drift_sigma_db: float  # slow drift of each anchor's output over the day (its temperature)
    sensitivity_dbm: float
    base_packet_loss: float  # loss of beacons heard well above sensitivity (collisions)
    antenna_pattern_db: tuple[tuple[float, float], ...]  # (amplitude dB, phase deg) per harmonic of bearing
    people_db: float = 0.0  # rms shadowing of the people and robots moving about (simulator.md, "People")
    people_time_s: float = 60.0  # its time scale
    people_corr_m: float = 1.0  # its correlation length

    @property
    def rssi_at_1m_dbm(self) -> float:
        return self.tx_power_dbm - self.loss_at_1m_db

    @property
    def wavelength_m(self) -> float:
        return 299.792458 / self.frequency_mhz


@dataclass(frozen=True)
class Magnetics:
    floor_dipole_spacing_m: float  # rebar / steel in the floor slab, as a lattice of dipoles
    floor_dipole_depth_m: float  # depth below the floor surface
    floor_remanent_am2: float  # remanent moment per floor dipole (random direction)
    floor_induced_am2: float  # induced moment per floor dipole, along the Earth's field
    object_dipole_spacing_m: float  # lattice spacing of the dipoles standing for one obstacle


@dataclass(frozen=True)
class Robot:
    sensor_height_m: float
    hard_iron_ut: tuple[float, float, float]  # b of eq. 1
    soft_iron: tuple[tuple[float, float, float], ...]  # A of eq. 1 (3x3)
    heading_deg: float  # heading kept during the survey (the paper keeps it as constant as possible)
    heading_sigma_deg: float = (
        0.0  # per-visit scatter of that heading: "as constant as possible" is not exact
    )
    placement_sigma_m: float = 0.0  # per-visit scatter of where the robot stands around the commanded point


@dataclass(frozen=True)
class Sensor:
    gain_code: int  # HMC5883L CRB GN bits (0..7); 1 is the power-up default
    noise_ut: float  # rms noise per axis per sample


@dataclass(frozen=True)
class Survey:
    grid_step_m: float
    grid_margin_m: float  # distance of the outermost grid lines from the walls
    clearance_m: float  # how close to an obstacle the sensor can be placed
    expected_grid_points: int | None
    test_points: int
    test_points_seed: int
    samples_per_point: int
    beacon_rate_hz: float
    seconds_per_point: float  # survey pace; sets the clock that drift follows
    move_s: float  # board time one move between points takes (beacons keep arriving meanwhile)
    test_delay_h: float  # time between the end of the grid survey and the test points


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    source: str
    width_m: float
    depth_m: float
    site: Site
    radio: Radio
    magnetics: Magnetics
    robot: Robot
    sensor: Sensor
    survey: Survey
    anchors: tuple[Anchor, ...]
    obstacles: tuple[Obstacle, ...] = field(default_factory=tuple)
    rogues: tuple[Rogue, ...] = field(default_factory=tuple)  # hostile transmitters (sim/rogue.py)
    building: Building | None = None  # floors and Wi-Fi access points (sim/building.py), schema 2

    def without_visit_scatter(self) -> Scenario:
        """The same world with every visit exactly at its commanded pose (to check a pipeline against truth)."""
        return replace(self, robot=replace(self.robot, heading_sigma_deg=0.0, placement_sigma_m=0.0))

    @property
    def anchor_ids(self) -> tuple[int, ...]:
        return tuple(a.id for a in self.anchors)

    def reachable(self, xy: np.ndarray) -> np.ndarray:
        """Points the sensor can be put on: inside the plan and clear of every blocking obstacle."""
        xy = np.atleast_2d(np.asarray(xy, dtype=float))
        x, y = xy[:, 0], xy[:, 1]
        ok = (x >= 0) & (x <= self.width_m) & (y >= 0) & (y <= self.depth_m)
        for ob in self.obstacles:
            if ob.blocks_grid and not ob.is_wall:
                ok &= ~ob.contains(x, y, self.survey.clearance_m)
        return ok

    def grid_points(self, step_m: float | None = None) -> np.ndarray:
        """The survey grid: step grid_step_m (or step_m), grid_margin_m from the walls, reachable only; (N, 2)."""
        sv = self.survey
        step = step_m or sv.grid_step_m
        xs = _axis(self.width_m, sv.grid_margin_m, step)
        ys = _axis(self.depth_m, sv.grid_margin_m, step)
        xx, yy = np.meshgrid(xs, ys, indexing="ij")
        pts = np.column_stack([xx.ravel(), yy.ravel()])
        return pts[self.reachable(pts)]

    def test_points(self) -> np.ndarray:
        """Random off-grid reachable points (seeded by the scenario), at least 3 cm from any grid point."""
        sv = self.survey
        if sv.test_points == 0:
            return np.zeros((0, 2))
        rng = np.random.default_rng([sv.test_points_seed, 20])
        grid = self.grid_points()
        out: list[np.ndarray] = []
        m = sv.grid_margin_m
        while len(out) < sv.test_points:
            p = rng.uniform([m, m], [self.width_m - m, self.depth_m - m])
            near_grid = np.min(np.hypot(*(grid - p).T)) < 0.03
            if self.reachable(p)[0] and not near_grid:
                out.append(p)
        return np.array(out)


def _axis(length: float, margin: float, step: float) -> np.ndarray:
    n = int(np.floor((length - 2 * margin) / step + 1e-9)) + 1
    return np.round(margin + step * np.arange(n), 6)


# ---------------------------------------------------------------------------------------------- loading


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a built-in scenario by name ("room", "lab") or a scenario TOML file by path."""
    text, source = _read(name_or_path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"scenario {source} is not valid TOML: {exc}") from None
    if "variant" in data:
        from magfuse.sim.variant import parse_variant

        builtin = str(name_or_path) in BUILTIN + VARIANTS
        folder = None if builtin else Path(str(name_or_path)).parent
        return parse_variant(data, source, folder, sys.modules[__name__])
    return parse_scenario(data, source)


def _read(name_or_path: str | Path) -> tuple[str, str]:
    s = str(name_or_path)
    if s in BUILTIN or s in VARIANTS:
        res = resources.files("magfuse.sim").joinpath("scenarios", f"{s}.toml")
        return res.read_text(encoding="utf-8"), f"{s}.toml"
    path = Path(s)
    if path.suffix != ".toml" or not path.is_file():
        raise ScenarioError(
            f"unknown scenario '{s}': give one of {', '.join(BUILTIN)} or the path of a .toml file"
        )
    return path.read_text(encoding="utf-8"), str(path)


class _Fields:
    """Reads one table of the TOML file, naming `where.key` in every error and rejecting unknown keys."""

    def __init__(self, source: str, where: str, table: Any):
        if not isinstance(table, dict):
            raise ScenarioError(f"scenario {source}: [{where}] must be a table")
        self.source, self.where, self.table = source, where, table
        self.used: set[str] = set()

    def err(self, key: str, msg: str) -> ScenarioError:
        return ScenarioError(f"scenario {self.source}: {self.where}.{key} {msg}")

    @overload
    def get(self, key: str, kind: type[T], *, positive=False, nonneg=False, lo=None, hi=None) -> T: ...

    @overload
    def get(
        self, key: str, kind: type[T], default: D, *, positive=False, nonneg=False, lo=None, hi=None
    ) -> T | D: ...

    def get(
        self, key: str, kind: type, default: Any = ..., *, positive=False, nonneg=False, lo=None, hi=None
    ) -> Any:
        """The field `key` as a `kind` (an int taken for a float), checked against the bounds; `default`
        when the field is absent, a missing field when there is no default."""
        self.used.add(key)
        if key not in self.table:
            if default is ...:
                raise self.err(key, "is missing")
            return default
        v = self.table[key]
        if kind is float and isinstance(v, int) and not isinstance(v, bool):
            v = float(v)
        if not isinstance(v, kind) or (kind is int and isinstance(v, bool)):
            raise self.err(key, f"must be {kind.__name__}, got {v!r}")
        if kind in (int, float):
            if not math.isfinite(v):
                raise self.err(key, f"must be finite, got {v!r}")
            if positive and v <= 0:
                raise self.err(key, f"must be positive, got {v!r}")
            if nonneg and v < 0:
                raise self.err(key, f"must not be negative, got {v!r}")
            if lo is not None and v < lo or hi is not None and v > hi:
                raise self.err(key, f"must be within {lo}..{hi}, got {v!r}")
        return v

    def done(self) -> None:
        extra = sorted(set(self.table) - self.used)
        if extra:
            raise self.err(extra[0], "is not a known field")


def parse_scenario(data: dict, source: str = "<scenario>") -> Scenario:
    """Validate a decoded scenario table; see docs/scenarios.md for the schema."""
    top = _Fields(source, "scenario", data.get("scenario"))
    version = top.get("schema_version", int)
    if version not in READS:
        raise top.err("schema_version", f"is {version}; this magfuse reads versions 1 to {SCHEMA_VERSION}")
    name = top.get("name", str)
    description = top.get("description", str, "")
    width = top.get("width_m", float, positive=True)
    depth = top.get("depth_m", float, positive=True)
    top.done()

    f = _Fields(source, "site", data.get("site"))
    site = Site(
        name=f.get("name", str),
        total_field_ut=f.get("total_field_ut", float, positive=True),
        inclination_deg=f.get("inclination_deg", float, lo=-90.0, hi=90.0),
        declination_deg=f.get("declination_deg", float, lo=-180.0, hi=180.0),
        plan_x_bearing_deg=f.get("plan_x_bearing_deg", float, 0.0, lo=-360.0, hi=360.0),
    )
    f.done()

    f = _Fields(source, "radio", data.get("radio"))
    if version < 3:
        for key in PEOPLE_KEYS:
            if key in f.table:
                raise f.err(key, "needs scenario.schema_version 3")
    pattern = f.get("antenna_pattern_db", list, [])
    for i, h in enumerate(pattern):
        if not (isinstance(h, list) and len(h) == 2 and all(isinstance(v, (int, float)) for v in h)):
            raise f.err("antenna_pattern_db", f"[{i}] must be [amplitude_db, phase_deg], got {h!r}")
    radio = Radio(
        tx_power_dbm=f.get("tx_power_dbm", float, lo=-10.0, hi=30.0),
        loss_at_1m_db=f.get("loss_at_1m_db", float, positive=True),
        path_loss_exponent=f.get("path_loss_exponent", float, lo=1.0, hi=6.0),
        anchor_tx_spread_db=f.get("anchor_tx_spread_db", float, 0.0, nonneg=True),
        shadowing_sigma_db=f.get("shadowing_sigma_db", float, nonneg=True),
        shadowing_decorrelation_m=f.get("shadowing_decorrelation_m", float, positive=True),
        fading_k_factor_db=f.get("fading_k_factor_db", float, lo=-30.0, hi=60.0),
        frequency_mhz=f.get("frequency_mhz", float, 2412.0, positive=True),
        noise_sigma_db=f.get("noise_sigma_db", float, nonneg=True),
        drift_sigma_db=f.get("drift_sigma_db", float, 0.0, nonneg=True),
        sensitivity_dbm=f.get("sensitivity_dbm", float, -97.0, hi=0.0),
        base_packet_loss=f.get("base_packet_loss", float, 0.0, lo=0.0, hi=0.9),
        antenna_pattern_db=tuple((float(a), float(p)) for a, p in pattern),
        people_db=f.get("people_db", float, 0.0, nonneg=True),
        people_time_s=f.get("people_time_s", float, 60.0, positive=True),
        people_corr_m=f.get("people_corr_m", float, 1.0, positive=True),
    )
    f.done()

    f = _Fields(source, "magnetics", data.get("magnetics", {}))
    magnetics = Magnetics(
        floor_dipole_spacing_m=f.get("floor_dipole_spacing_m", float, 0.6, positive=True),
        floor_dipole_depth_m=f.get("floor_dipole_depth_m", float, 0.3, positive=True),
        floor_remanent_am2=f.get("floor_remanent_am2", float, 0.0, nonneg=True),
        floor_induced_am2=f.get("floor_induced_am2", float, 0.0, nonneg=True),
        object_dipole_spacing_m=f.get("object_dipole_spacing_m", float, 0.4, positive=True),
    )
    f.done()

    f = _Fields(source, "robot", data.get("robot"))
    hard = f.get("hard_iron_ut", list, [0.0, 0.0, 0.0])
    soft = f.get("soft_iron", list, [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    if len(hard) != 3 or not all(isinstance(v, (int, float)) for v in hard):
        raise f.err("hard_iron_ut", f"must be three numbers, got {hard!r}")
    if len(soft) != 3 or not all(
        isinstance(r, list) and len(r) == 3 and all(isinstance(v, (int, float)) for v in r) for r in soft
    ):
        raise f.err("soft_iron", "must be a 3x3 matrix of numbers")
    det = _det3(soft)
    if abs(det) < 1e-6:
        raise f.err("soft_iron", "is singular")
    robot = Robot(
        sensor_height_m=f.get("sensor_height_m", float, positive=True),
        hard_iron_ut=(float(hard[0]), float(hard[1]), float(hard[2])),
        soft_iron=tuple((float(r[0]), float(r[1]), float(r[2])) for r in soft),
        heading_deg=f.get("heading_deg", float, 0.0, lo=-360.0, hi=360.0),
        heading_sigma_deg=f.get("heading_sigma_deg", float, 0.0, lo=0.0, hi=90.0),
        placement_sigma_m=f.get("placement_sigma_m", float, 0.0, lo=0.0, hi=1.0),
    )
    f.done()

    f = _Fields(source, "sensor", data.get("sensor", {}))
    sensor = Sensor(
        gain_code=f.get("gain_code", int, 1, lo=0, hi=7),
        noise_ut=f.get("noise_ut", float, 0.2, nonneg=True),
    )
    f.done()

    f = _Fields(source, "survey", data.get("survey"))
    survey = Survey(
        grid_step_m=f.get("grid_step_m", float, positive=True),
        grid_margin_m=f.get("grid_margin_m", float, nonneg=True),
        clearance_m=f.get("clearance_m", float, 0.0, nonneg=True),
        expected_grid_points=f.get("expected_grid_points", int, None, nonneg=True),
        test_points=f.get("test_points", int, 0, nonneg=True),
        test_points_seed=f.get("test_points_seed", int, 0),
        samples_per_point=f.get("samples_per_point", int, 10, positive=True),
        beacon_rate_hz=f.get("beacon_rate_hz", float, 50.0, positive=True),
        seconds_per_point=f.get("seconds_per_point", float, 20.0, positive=True),
        move_s=f.get("move_s", float, 1.0, nonneg=True),
        test_delay_h=f.get("test_delay_h", float, 0.5, nonneg=True),
    )
    f.done()

    def inside(fl: _Fields, key: str, v: float, hi: float) -> None:
        if not 0.0 <= v <= hi:
            raise fl.err(key, f"= {v} is outside the room (0..{hi} m)")

    raw_anchors = data.get("anchors")
    if not isinstance(raw_anchors, list) or not raw_anchors:
        raise ScenarioError(f"scenario {source}: anchors: at least one [[anchors]] entry is required")
    anchors = []
    for i, t in enumerate(raw_anchors):
        f = _Fields(source, f"anchors[{i}]", t)
        a = Anchor(
            id=f.get("id", int, lo=0, hi=255),
            x=f.get("x", float),
            y=f.get("y", float),
            z=f.get("z", float, nonneg=True),
            tx_offset_db=f.get("tx_offset_db", float, 0.0),
        )
        f.done()
        inside(f, "x", a.x, width)
        inside(f, "y", a.y, depth)
        if any(b.id == a.id for b in anchors):
            raise f.err("id", f"= {a.id} is used by another anchor")
        anchors.append(a)

    obstacles = []
    for i, t in enumerate(data.get("obstacles", [])):
        f = _Fields(source, f"obstacles[{i}]", t)
        mat_name = f.get("material", str)
        if mat_name not in MATERIALS:
            raise f.err("material", f"'{mat_name}' is not a known material (known: {material_names()})")
        is_wall = f.get("kind", str, "box")
        if is_wall not in ("box", "wall"):
            raise f.err("kind", f"must be 'box' or 'wall', got {is_wall!r}")
        x0, y0 = f.get("x0", float), f.get("y0", float)
        x1, y1 = f.get("x1", float), f.get("y1", float)
        for key, v, hi in (("x0", x0, width), ("x1", x1, width), ("y0", y0, depth), ("y1", y1, depth)):
            inside(f, key, v, hi)
        if is_wall == "box" and (x1 <= x0 or y1 <= y0):
            raise f.err("x1", "and y1 must exceed x0 and y0 (a box has a positive size)")
        if is_wall == "wall" and (x0, y0) == (x1, y1):
            raise f.err("x1", "a wall needs two distinct end points")
        obstacles.append(
            Obstacle(
                name=f.get("name", str, f"{mat_name} {i}"),
                material=MATERIALS[mat_name],
                x0=x0,
                y0=y0,
                x1=x1,
                y1=y1,
                blocks_grid=f.get("blocks_grid", bool, is_wall == "box"),
                is_wall=is_wall == "wall",
            )
        )
        f.done()

    rogues = []
    for i, t in enumerate(data.get("rogues", [])):
        f = _Fields(source, f"rogues[{i}]", t)
        mode = f.get("mode", str)
        if mode not in ROGUE_MODES:
            raise f.err("mode", f"must be one of {', '.join(ROGUE_MODES)}, got {mode!r}")
        r = Rogue(
            mode=mode,
            anchor_id=f.get("anchor_id", int, lo=1, hi=254),
            x=f.get("x", float),
            y=f.get("y", float),
            z=f.get("z", float, 1.0, nonneg=True),
            power_dbm=f.get("power_dbm", float, -30.0, lo=-100.0, hi=20.0),
            rate_hz=f.get("rate_hz", float, 200.0, positive=True, hi=2000.0),
            lag_s=f.get("lag_s", float, 60.0, nonneg=True),
        )
        f.done()
        inside(f, "x", r.x, width)
        inside(f, "y", r.y, depth)
        rogues.append(r)

    building = None
    if version >= 2:
        building = parse_building(
            data, source, lambda where, table: _Fields(source, where, table), inside, width, depth
        )
    unknown = sorted(
        set(data)
        - {"scenario", "site", "radio", "magnetics", "robot", "sensor", "survey", "anchors", "obstacles"}
        - {"rogues"}
        - ({"building", "access_points"} if version >= 2 else set())
    )
    if unknown:
        raise ScenarioError(f"scenario {source}: [{unknown[0]}] is not a known section")
    return Scenario(
        name=name,
        description=description,
        source=source,
        width_m=width,
        depth_m=depth,
        site=site,
        radio=radio,
        magnetics=magnetics,
        robot=robot,
        sensor=sensor,
        survey=survey,
        anchors=tuple(anchors),
        obstacles=tuple(obstacles),
        rogues=tuple(rogues),
        building=building,
    )


def _det3(m) -> float:
    return (
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    )
