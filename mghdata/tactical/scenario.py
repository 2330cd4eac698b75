"""Scenarios as data: platforms, weapons and entities read from YAML with ``yaml.safe_load``.

The built-in scenarios live in ``scenarios/*.yaml`` beside this module and the platform and
weapon catalogue in ``platforms.yaml``; both files say where their numbers come from. A new
scenario is one more YAML file: give its path (or drop it in ``scenarios/``). A scenario may
define ``platforms:``/``weapons:`` of its own (merged over the catalogue), override fields of one
entity (``overrides:``), or derive from another (``based_on:`` + ``remove:``). Behaviours are
named as ``package.module:Class`` and imported, never evaluated.

Conventions: metres, seconds; YAML angles in degrees, headings as compass headings (0 = north,
clockwise). Here they become radians and ENU yaw (0 = east, counter-clockwise), the project's frame.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from mghdata.errors import BadArgumentError, BadInputError

HERE = Path(__file__).parent
SCENARIO_DIR = HERE / "scenarios"
CATALOGUE = HERE / "platforms.yaml"

SIDES = ("blue", "red")
SCENARIO_KEYS = {"name", "description", "max_steps", "randomise", "entities", "platforms", "weapons", "based_on",
                 "remove", "defaults"}
"""``defaults`` holds YAML anchors for reuse inside the file; the loader reads nothing else from it."""
ENTITY_KEYS = {"name", "side", "platform", "behaviour", "intelligent", "start", "route", "overrides"}
START_KEYS = {"x", "y", "alt", "heading_deg", "speed", "radar", "jammer", "route"}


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


def scenario_from_dict(data: dict[str, Any], source: str | Path | None = None) -> Scenario:
    """Build a scenario from its YAML mapping; every problem found is named in one error."""
    data = copy.deepcopy(data)
    if "based_on" in data:
        base = _read_yaml(SCENARIO_DIR / f"{data['based_on']}.yaml") if data["based_on"] in builtin_scenarios() \
            else _read_yaml(Path(source).parent / data["based_on"] if source else Path(data["based_on"]))
        removed = set(data.pop("remove", []))
        base["entities"] = [e for e in base.get("entities", []) if e.get("name") not in removed]
        data.pop("based_on")
        base.update(data)
        data = base
    catalogue = _read_yaml(CATALOGUE)
    weapons_raw = {**catalogue.get("weapons", {}), **data.get("weapons", {})}
    platforms_raw = {**catalogue.get("platforms", {}), **data.get("platforms", {})}
    problems: list[str] = []
    unknown = sorted(set(data) - SCENARIO_KEYS)
    if unknown:
        problems.append(f"unknown keys {unknown} (known: {sorted(SCENARIO_KEYS)})")
    weapons = {}
    for name, raw in weapons_raw.items():
        try:
            weapons[name] = _weapon(name, raw)
        except (KeyError, TypeError, ValueError) as exc:
            problems.append(f"weapon {name}: {exc}")
    raw_entities = [r for r in data.get("entities") or [] if isinstance(r, dict)]
    entities = []
    for i, raw in enumerate(data.get("entities") or []):
        label = raw.get("name", f"entity #{i}") if isinstance(raw, dict) else f"entity #{i}"
        try:
            entities.append(_entity(raw, platforms_raw, weapons))
        except (KeyError, TypeError, ValueError) as exc:
            problems.append(f"{label}: {exc}")
    if not raw_entities:
        problems.append("no entities")
    names = [r.get("name") for r in raw_entities]
    if len(set(names)) != len(names):
        problems.append("entity names must be unique")
    if raw_entities and not any(r.get("intelligent") for r in raw_entities):
        problems.append("no entity is marked intelligent: true (the agents)")
    if raw_entities and len({r.get("side") for r in raw_entities}) < 2:
        problems.append("a scenario needs entities on both sides")
    if problems:
        raise BadInputError("bad scenario: " + "; ".join(problems), path=source)
    rnd = data.get("randomise") or {}
    return Scenario(name=str(data.get("name", Path(source).stem if source else "custom")),
                    entities=tuple(entities), max_steps=int(data.get("max_steps", 250)),
                    description=str(data.get("description", "")),
                    randomise=Randomise(float(rnd.get("position_m", 0.0)), math.radians(rnd.get("heading_deg", 0.0)),
                                        float(rnd.get("altitude_m", 0.0))))


# --- parsing ---------------------------------------------------------------------------------------

def _read_yaml(path: Path) -> dict[str, Any]:
    try:
        data = yaml.safe_load(Path(path).read_text())
    except FileNotFoundError as exc:
        raise BadInputError("scenario file not found", path=path) from exc
    except yaml.YAMLError as exc:
        raise BadInputError(f"not valid YAML ({exc})", path=path) from exc
    if not isinstance(data, dict):
        raise BadInputError("a scenario file must hold a mapping", path=path)
    return data


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for key, value in over.items():
        out[key] = _merge(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def _weapon(name: str, raw: dict) -> Weapon:
    guidance, kind, targets = raw["guidance"], raw.get("kind", "missile"), raw.get("targets", "air")
    homing = raw.get("homing", "active")
    if homing not in ("active", "semi_active"):
        raise ValueError(f"homing must be active or semi_active, not {homing!r}")
    if guidance not in ("radar", "ir"):
        raise ValueError(f"guidance must be radar or ir, not {guidance!r}")
    if kind not in ("missile", "gun"):
        raise ValueError(f"kind must be missile or gun, not {kind!r}")
    if targets not in ("air", "ground", "any"):
        raise ValueError(f"targets must be air, ground or any, not {targets!r}")
    pk, damage = tuple(float(p) for p in raw["pk"]), [float(p) for p in raw["damage"]]
    if len(pk) != 5 or not all(0 <= p <= 1 for p in pk):
        raise ValueError("pk must be 5 probabilities (launch range 0, 1/4, 1/2, 3/4, 1 x max_range)")
    if len(damage) != 3 or abs(sum(damage) - 1.0) > 1e-6:
        raise ValueError("damage must be 3 probabilities (+1, +2, +3 levels) summing to 1")
    return Weapon(name=name, guidance=guidance, kind=kind, homing=homing, targets=targets,
                  max_range_m=float(raw["max_range_m"]), min_range_m=float(raw.get("min_range_m", 0.0)),
                  speed_m_s=float(raw.get("speed_m_s", 0.0)), max_flight_s=float(raw.get("max_flight_s", 0.0)),
                  max_g=float(raw.get("max_g", 0.0)), fuse_radius_m=float(raw.get("fuse_radius_m", 0.0)),
                  pk=pk, damage=(damage[0], damage[1], damage[2]), interval_s=float(raw.get("interval_s", 1.0)),
                  aim_tolerance_rad=math.radians(raw.get("aim_tolerance_deg", 180.0)))


def _platform(name: str, raw: dict, weapons: dict[str, Weapon]) -> Platform:
    kind = raw["kind"]
    if kind not in ("air", "ground"):
        raise ValueError(f"platform {name}: kind must be air or ground, not {kind!r}")

    def sensor(key: str) -> Sensor | None:
        s = raw.get(key)
        return None if not s else Sensor(float(s["range_m"]), math.radians(s.get("half_fov_deg", 180.0)),
                                         float(s.get("pd", 1.0)))

    def loadout(key: str, guidance: str) -> Loadout | None:
        slot = raw.get(key)
        if not slot:
            return None
        if slot["type"] not in weapons:
            raise ValueError(f"platform {name}: unknown weapon {slot['type']!r}")
        weapon = weapons[slot["type"]]
        if weapon.guidance != guidance:
            raise ValueError(f"platform {name}: {key} must be {guidance}-guided, {weapon.name} is {weapon.guidance}")
        return Loadout(weapon, int(slot["rounds"]))

    lo, hi = (float(v) for v in raw.get("speed_m_s", (0.0, 0.0)))
    floor, ceiling = (float(v) for v in raw.get("altitude_m", (0.0, 0.0)))
    return Platform(name=name, kind=kind, speed_m_s=(lo, hi), cruise_m_s=float(raw.get("cruise_m_s", hi)),
                    accel_m_s2=float(raw.get("accel_m_s2", 0.0)),
                    turn_rate_rad_s=math.radians(raw.get("turn_rate_deg_s", 0.0)), max_g=float(raw.get("max_g", 9.0)),
                    climb_m_s=float(raw.get("climb_m_s", 0.0)), altitude_m=(floor, ceiling),
                    rcs_factor=float(raw.get("rcs_factor", 1.0)), ir_signature=float(raw.get("ir_signature", 1.0)),
                    radar=sensor("radar"), ir=sensor("ir"), jammer=bool(raw.get("jammer", False)),
                    chaff=int(raw.get("chaff", 0)), radar_weapon=loadout("radar_weapon", "radar"),
                    ir_weapon=loadout("ir_weapon", "ir"),
                    turret_slew_rad_s=math.radians(raw.get("turret_slew_deg_s", 0.0)),
                    fire_sector_half_rad=math.radians(raw.get("fire_sector_half_deg", 180.0)))


def _entity(raw: dict, platforms_raw: dict, weapons: dict[str, Weapon]) -> EntitySpec:
    for keys, known, what in ((raw, ENTITY_KEYS, "entity"), (raw.get("start") or {}, START_KEYS, "start")):
        if set(keys) - known:
            raise ValueError(f"unknown {what} keys {sorted(set(keys) - known)} (known: {sorted(known)})")
    if raw.get("side") not in SIDES:
        raise ValueError(f"side must be one of {SIDES}")
    if raw.get("platform") not in platforms_raw:
        raise ValueError(f"unknown platform {raw.get('platform')!r}")
    platform = _platform(raw["platform"], _merge(platforms_raw[raw["platform"]], raw.get("overrides") or {}),
                         weapons)
    behaviour = raw.get("behaviour")
    if isinstance(behaviour, str):
        behaviour = {"name": behaviour}
    if not isinstance(behaviour, dict) or ":" not in str(behaviour.get("name", "")):
        raise ValueError("behaviour must be 'package.module:Class' or {name: ..., params: {...}}")
    s = raw.get("start") or {}
    start = Start(x=float(s.get("x", 0.0)), y=float(s.get("y", 0.0)), alt=float(s.get("alt", 0.0)),
                  heading=compass_to_yaw(float(s.get("heading_deg", 0.0))),
                  speed=float(s.get("speed", platform.cruise_m_s)), radar=bool(s.get("radar", False)),
                  jammer=bool(s.get("jammer", False)), route=bool(s.get("route", False)))
    points = [[float(c) for c in point] for point in raw.get("route") or ()]
    if any(len(p) != 3 for p in points):
        raise ValueError("route points are [x, y, alt]")
    route = tuple((p[0], p[1], p[2]) for p in points)
    if start.route and not route:
        raise ValueError("start.route is true but the entity has no route")
    return EntitySpec(name=str(raw["name"]), side=raw["side"], platform=platform,
                      behaviour=BehaviourSpec(str(behaviour["name"]), dict(behaviour.get("params") or {})),
                      start=start, intelligent=bool(raw.get("intelligent", False)), route=route)
