"""Scenarios as data: platforms, weapons and entities read from YAML with ``yaml.safe_load``.

The built-in scenarios live in ``scenarios/*.yaml`` beside this module and the platform and
weapon catalogue in ``platforms.yaml``; both files say where their numbers come from. A new
scenario is one more YAML file: give its path (or drop it in ``scenarios/``). A scenario may
define ``platforms:``/``weapons:`` of its own (merged over the catalogue), override fields of one
entity (``overrides:``), or derive from another (``based_on:`` + ``remove:``). Behaviours are
named as ``package.module:Class`` and imported, never evaluated. Every file is held to the schema
declared here (``ScenarioYaml``, ``EntityYaml``, ``PlatformYaml``, ``WeaponYaml`` ...: types, ranges,
required keys, no unknown ones) by :mod:`mghdata.schema`; all its problems are named in one error, each
by its key.

Conventions: metres, seconds; YAML angles in degrees, headings as compass headings (0 = north,
clockwise). Here they become radians and ENU yaw (0 = east, counter-clockwise), the project's frame.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml

from mghdata.errors import BadArgumentError, BadInputError
from mghdata.schema import (
    Bounds,
    NonNegativeFloat,
    NonNegativeInt,
    PositiveFloat,
    PositiveInt,
    Probability,
    check,
    check_fields,
    key_label,
)

HERE = Path(__file__).parent
SCENARIO_DIR = HERE / "scenarios"
CATALOGUE = HERE / "platforms.yaml"

SIDES = ("blue", "red")


@dataclass(frozen=True)
class Weapon:
    name: str
    guidance: str
    """``radar`` (chaff and jamming work on it) or ``ir`` (nothing does)."""
    kind: str
    """``missile`` (flies, sub-stepped) or ``gun`` (a burst resolved in the step it is fired)."""
    homing: str
    """``active`` (fire-and-forget) or ``semi_active`` (lost without the launcher's radar lock)."""
    targets: str
    """``air``, ``ground`` or ``any``."""
    max_range_m: float
    min_range_m: float
    speed_m_s: float
    max_flight_s: float
    max_g: float
    fuse_radius_m: float
    pk: tuple[float, ...]
    """P(hit) at launch range 0, 1/4, 1/2, 3/4, 1 x max_range (linear in between)."""
    damage: tuple[float, float, float]
    """P(+1, +2, +3 damage levels) given a hit."""
    interval_s: float
    aim_tolerance_rad: float


@dataclass(frozen=True)
class Sensor:
    range_m: float
    half_fov_rad: float
    pd: float = 1.0


@dataclass(frozen=True)
class Loadout:
    weapon: Weapon
    rounds: int


@dataclass(frozen=True)
class Platform:
    name: str
    kind: str
    """``air`` (point-mass kinematics) or ``ground`` (static hull, slewing turret)."""
    speed_m_s: tuple[float, float] = (0.0, 0.0)
    cruise_m_s: float = 0.0
    accel_m_s2: float = 0.0
    turn_rate_rad_s: float = 0.0
    max_g: float = 9.0
    climb_m_s: float = 0.0
    altitude_m: tuple[float, float] = (0.0, 0.0)
    rcs_factor: float = 1.0
    ir_signature: float = 1.0
    radar: Sensor | None = None
    ir: Sensor | None = None
    jammer: bool = False
    chaff: int = 0
    radar_weapon: Loadout | None = None
    ir_weapon: Loadout | None = None
    turret_slew_rad_s: float = 0.0
    fire_sector_half_rad: float = math.pi


@dataclass(frozen=True)
class Start:
    x: float
    y: float
    alt: float
    heading: float
    """ENU yaw in radians (the YAML gives a compass heading in degrees)."""
    speed: float
    radar: bool = False
    jammer: bool = False
    route: bool = False


@dataclass(frozen=True)
class BehaviourSpec:
    name: str
    """``package.module:Class``."""
    params: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class EntitySpec:
    name: str
    side: str
    platform: Platform
    behaviour: BehaviourSpec
    start: Start
    intelligent: bool = False
    """An agent's entity: its behaviour is the rule-based expert, the learner flies it."""
    route: tuple[tuple[float, float, float], ...] = ()


@dataclass(frozen=True)
class Randomise:
    position_m: float = 0.0
    heading_rad: float = 0.0
    altitude_m: float = 0.0


@dataclass(frozen=True)
class Scenario:
    name: str
    entities: tuple[EntitySpec, ...]
    max_steps: int = 250
    description: str = ""
    randomise: Randomise = Randomise()

    @property
    def names(self) -> list[str]:
        return [e.name for e in self.entities]

    @property
    def intelligent(self) -> list[str]:
        return [e.name for e in self.entities if e.intelligent]


def compass_to_yaw(heading_deg: float) -> float:
    """Compass heading (deg, 0 = north, clockwise) -> ENU yaw (rad, 0 = east, counter-clockwise)."""
    return math.atan2(math.cos(math.radians(heading_deg)), math.sin(math.radians(heading_deg)))


def yaw_to_compass(yaw: float) -> float:
    return (90.0 - math.degrees(yaw)) % 360.0


def builtin_scenarios() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))


def load_scenario(scenario: str | Path | Scenario) -> Scenario:
    """A built-in scenario by name (``a2a-3v3``), or a YAML file by path."""
    if isinstance(scenario, Scenario):
        return scenario
    path = Path(scenario)
    if str(scenario) in builtin_scenarios():
        path = SCENARIO_DIR / f"{scenario}.yaml"
    elif not path.is_file():
        raise BadArgumentError(f"unknown scenario {str(scenario)!r}: give one of {', '.join(builtin_scenarios())} "
                               "or the path of a scenario YAML file")
    return scenario_from_dict(_read_yaml(path), source=path)


# --- the YAML schema: what a scenario file (and the catalogue) may say, held to it by mghdata.schema ------------

Degrees = Annotated[float, Bounds(0, 180)]


@dataclass(frozen=True)
class WeaponYaml:
    guidance: Literal["radar", "ir"]
    max_range_m: PositiveFloat
    pk: tuple[Probability, Probability, Probability, Probability, Probability]
    damage: tuple[Probability, Probability, Probability]
    kind: Literal["missile", "gun"] = "missile"
    homing: Literal["active", "semi_active"] = "active"
    targets: Literal["air", "ground", "any"] = "air"
    min_range_m: NonNegativeFloat = 0.0
    speed_m_s: NonNegativeFloat = 0.0
    max_flight_s: NonNegativeFloat = 0.0
    max_g: NonNegativeFloat = 0.0
    fuse_radius_m: NonNegativeFloat = 0.0
    interval_s: NonNegativeFloat = 1.0
    aim_tolerance_deg: Degrees = 180.0


@dataclass(frozen=True)
class SensorYaml:
    range_m: PositiveFloat
    half_fov_deg: Degrees = 180.0
    pd: Probability = 1.0


@dataclass(frozen=True)
class LoadoutYaml:
    type: str
    """A weapon's name."""
    rounds: NonNegativeInt


@dataclass(frozen=True)
class PlatformYaml:
    kind: Literal["air", "ground"]
    speed_m_s: tuple[NonNegativeFloat, NonNegativeFloat] = (0.0, 0.0)
    cruise_m_s: NonNegativeFloat | None = None
    """None: the top speed."""
    accel_m_s2: NonNegativeFloat = 0.0
    turn_rate_deg_s: NonNegativeFloat = 0.0
    max_g: NonNegativeFloat = 9.0
    climb_m_s: NonNegativeFloat = 0.0
    altitude_m: tuple[NonNegativeFloat, NonNegativeFloat] = (0.0, 0.0)
    rcs_factor: NonNegativeFloat = 1.0
    ir_signature: NonNegativeFloat = 1.0
    radar: SensorYaml | None = None
    ir: SensorYaml | None = None
    jammer: bool = False
    chaff: NonNegativeInt = 0
    radar_weapon: LoadoutYaml | None = None
    ir_weapon: LoadoutYaml | None = None
    turret_slew_deg_s: NonNegativeFloat = 0.0
    fire_sector_half_deg: Degrees = 180.0


@dataclass(frozen=True)
class StartYaml:
    x: float = 0.0
    y: float = 0.0
    alt: NonNegativeFloat = 0.0
    heading_deg: float = 0.0
    """A compass heading."""
    speed: NonNegativeFloat | None = None
    """None: the platform's cruise speed."""
    radar: bool = False
    jammer: bool = False
    route: bool = False


@dataclass(frozen=True)
class BehaviourYaml:
    name: str
    params: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class EntityYaml:
    name: str
    side: Literal[SIDES]
    platform: str
    behaviour: str | BehaviourYaml
    intelligent: bool = False
    start: StartYaml = StartYaml()
    route: tuple[tuple[float, float, NonNegativeFloat], ...] = ()
    overrides: dict[str, Any] = field(default_factory=dict)
    """Fields of the platform for this entity alone (merged over it, then held to ``PlatformYaml``)."""


@dataclass(frozen=True)
class RandomiseYaml:
    position_m: NonNegativeFloat = 0.0
    heading_deg: NonNegativeFloat = 0.0
    altitude_m: NonNegativeFloat = 0.0


@dataclass(frozen=True)
class ScenarioYaml:
    entities: list[Any] = field(default_factory=list)
    """Each held to ``EntityYaml`` on its own, so that every entity's problem is named."""
    name: str | None = None
    description: str = ""
    max_steps: PositiveInt = 250
    randomise: RandomiseYaml = RandomiseYaml()
    platforms: dict[str, Any] = field(default_factory=dict)
    weapons: dict[str, Any] = field(default_factory=dict)
    based_on: str | None = None
    remove: list[str] = field(default_factory=list)
    defaults: Any = None
    """YAML anchors for reuse inside the file; the loader reads nothing else from it."""


SCENARIO_KEYS = {f.name for f in fields(ScenarioYaml)}
ENTITY_KEYS = {f.name for f in fields(EntityYaml)}
START_KEYS = {f.name for f in fields(StartYaml)}


def scenario_from_dict(data: dict[str, Any], source: str | Path | None = None) -> Scenario:
    """Build a scenario from its YAML mapping, held to the schema above; every problem found is named in one
    error, by its key (``F-16_01.start.alt: expected a non-negative number, got -5``)."""
    problems: list[str] = []
    try:
        data = _based(data, source)
    except BadArgumentError as exc:
        raise BadInputError(f"bad scenario: {exc}", path=source) from None
    top = ScenarioYaml(**check_fields(ScenarioYaml, data, problems=problems))
    catalogue = _read_yaml(CATALOGUE)
    weapons = {}
    for name, raw in {**catalogue.get("weapons", {}), **top.weapons}.items():
        try:
            weapons[name] = _weapon(name, check(WeaponYaml, raw, f"weapons.{key_label(name)}"))
        except (BadArgumentError, ValueError) as exc:
            problems.append(str(exc))
    platforms_raw, bad_platforms = {**catalogue.get("platforms", {}), **top.platforms}, set()
    for name, raw in platforms_raw.items():
        try:
            check(PlatformYaml, raw, f"platforms.{key_label(name)}")
        except BadArgumentError as exc:
            problems.append(str(exc))
            bad_platforms.add(name)
    entities = []
    for i, raw in enumerate(top.entities):
        name = raw.get("name") if isinstance(raw, dict) else None
        label = name if isinstance(name, str) and name.isprintable() and len(name) <= 40 else f"entities[{i}]"
        try:
            entity = check(EntityYaml, raw, label)
            if entity.platform not in bad_platforms:  # named once, above
                entities.append(_entity(entity, label, platforms_raw, weapons))
        except (BadArgumentError, ValueError) as exc:
            problems.append(str(exc))
    if not top.entities:
        problems.append("no entities")
    raw_entities = [r for r in top.entities if isinstance(r, dict)]
    names = [str(r.get("name")) for r in raw_entities]
    if len(set(names)) != len(names):
        problems.append("entity names must be unique")
    if raw_entities and not any(r.get("intelligent") is True for r in raw_entities):
        problems.append("no entity is marked intelligent: true (the agents)")
    if raw_entities and len({str(r.get("side")) for r in raw_entities}) < 2:
        problems.append("a scenario needs entities on both sides")
    if problems:
        raise BadInputError("bad scenario: " + "; ".join(problems), path=source)
    rnd = top.randomise
    return Scenario(name=top.name or (Path(source).stem if source else "custom"), entities=tuple(entities),
                    max_steps=top.max_steps, description=top.description,
                    randomise=Randomise(rnd.position_m, math.radians(rnd.heading_deg), rnd.altitude_m))


# --- parsing ---------------------------------------------------------------------------------------

def _read_yaml(path: Path) -> dict[str, Any]:
    try:
        data = yaml.safe_load(Path(path).read_text())
    except FileNotFoundError:
        raise BadInputError("scenario file not found", path=path) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise BadInputError(f"unreadable scenario file ({exc.__class__.__name__})", path=path) from None
    except (yaml.YAMLError, RecursionError) as exc:  # RecursionError: a hostile file's thousands of nested [
        problem = " ".join(str(exc).split()) if isinstance(exc, yaml.YAMLError) else "nested too deeply"
        raise BadInputError(f"not valid YAML ({problem})", path=path) from None
    if not isinstance(data, dict):
        raise BadInputError("a scenario file must hold a mapping", path=path)
    return data


def _based(data: Any, source: str | Path | None, depth: int = 0) -> Any:
    """``data`` with the scenario it is ``based_on`` (itself resolved so) merged under it, the entities named in
    ``remove`` left out."""
    if not isinstance(data, dict) or "based_on" not in data:
        return data
    if depth >= 8:
        raise BadArgumentError("based_on: more than 8 scenarios deep (does a scenario derive from itself?)")
    data = copy.deepcopy(data)
    based_on = check(str, data.pop("based_on"), "based_on")
    removed = check(list[str], data.pop("remove", []), "remove")
    path = SCENARIO_DIR / f"{based_on}.yaml" if based_on in builtin_scenarios() \
        else Path(source).parent / based_on if source else Path(based_on)
    try:
        base = _based(_read_yaml(path), path, depth + 1)
    except BadInputError as exc:  # the base file's problem, named from the file that names it
        raise BadArgumentError(f"based_on: {exc}") from None
    entities = check(list, base.get("entities", []), f"{based_on}: entities")
    base["entities"] = [e for e in entities if not (isinstance(e, dict) and e.get("name") in removed)]
    return {**base, **data}


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for key, value in over.items():
        out[key] = _merge(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def _weapon(name: str, w: WeaponYaml) -> Weapon:
    if abs(sum(w.damage) - 1.0) > 1e-6:
        raise ValueError(f"weapons.{key_label(name)}.damage: the 3 probabilities (+1, +2, +3 levels) must sum to 1")
    if w.min_range_m > w.max_range_m:
        raise ValueError(f"weapons.{key_label(name)}: min_range_m {w.min_range_m:g} is beyond max_range_m "
                         f"{w.max_range_m:g}")
    return Weapon(name=name, guidance=w.guidance, kind=w.kind, homing=w.homing, targets=w.targets,
                  max_range_m=w.max_range_m, min_range_m=w.min_range_m, speed_m_s=w.speed_m_s,
                  max_flight_s=w.max_flight_s, max_g=w.max_g, fuse_radius_m=w.fuse_radius_m, pk=w.pk, damage=w.damage,
                  interval_s=w.interval_s, aim_tolerance_rad=math.radians(w.aim_tolerance_deg))


def _platform(name: str, p: PlatformYaml, weapons: dict[str, Weapon], where: str) -> Platform:
    def sensor(s: SensorYaml | None) -> Sensor | None:
        return None if s is None else Sensor(s.range_m, math.radians(s.half_fov_deg), s.pd)

    def loadout(slot: LoadoutYaml | None, key: str, guidance: str) -> Loadout | None:
        if slot is None:
            return None
        if slot.type not in weapons:
            raise ValueError(f"{where}.{key}.type: unknown weapon {slot.type[:40]!r}")
        weapon = weapons[slot.type]
        if weapon.guidance != guidance:
            raise ValueError(f"{where}.{key}: must be {guidance}-guided, {weapon.name} is {weapon.guidance}")
        return Loadout(weapon, slot.rounds)

    (lo, hi), (floor, ceiling) = p.speed_m_s, p.altitude_m
    if lo > hi or floor > ceiling:
        raise ValueError(f"{where}: speed_m_s and altitude_m are [lowest, highest]")
    return Platform(name=name, kind=p.kind, speed_m_s=(lo, hi), cruise_m_s=hi if p.cruise_m_s is None else p.cruise_m_s,
                    accel_m_s2=p.accel_m_s2, turn_rate_rad_s=math.radians(p.turn_rate_deg_s), max_g=p.max_g,
                    climb_m_s=p.climb_m_s, altitude_m=(floor, ceiling), rcs_factor=p.rcs_factor,
                    ir_signature=p.ir_signature, radar=sensor(p.radar), ir=sensor(p.ir), jammer=p.jammer,
                    chaff=p.chaff, radar_weapon=loadout(p.radar_weapon, "radar_weapon", "radar"),
                    ir_weapon=loadout(p.ir_weapon, "ir_weapon", "ir"),
                    turret_slew_rad_s=math.radians(p.turret_slew_deg_s),
                    fire_sector_half_rad=math.radians(p.fire_sector_half_deg))


def _entity(e: EntityYaml, label: str, platforms_raw: dict, weapons: dict[str, Weapon]) -> EntitySpec:
    if e.platform not in platforms_raw:
        raise ValueError(f"{label}.platform: unknown platform {e.platform[:40]!r}")
    raw = platforms_raw[e.platform]
    where = f"{label}.overrides" if e.overrides else f"platforms.{key_label(e.platform)}"
    merged = _merge(raw, e.overrides) if isinstance(raw, dict) else raw
    platform = _platform(e.platform, check(PlatformYaml, merged, where), weapons, where)
    behaviour = BehaviourYaml(e.behaviour) if isinstance(e.behaviour, str) else e.behaviour
    if ":" not in behaviour.name:
        raise ValueError(f"{label}.behaviour: expected 'package.module:Class' or {{name: ..., params: {{...}}}}")
    s = e.start
    start = Start(x=s.x, y=s.y, alt=s.alt, heading=compass_to_yaw(s.heading_deg),
                  speed=platform.cruise_m_s if s.speed is None else s.speed, radar=s.radar, jammer=s.jammer,
                  route=s.route)
    if start.route and not e.route:
        raise ValueError(f"{label}.start.route: true, but the entity has no route")
    return EntitySpec(name=e.name, side=e.side, platform=platform,
                      behaviour=BehaviourSpec(behaviour.name, dict(behaviour.params)), start=start,
                      intelligent=e.intelligent, route=e.route)
