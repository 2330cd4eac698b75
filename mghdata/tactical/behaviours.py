"""Rule-based behaviours: the paper's HAVELSAN rules, rewritten as small batched Python classes.

FIVE's rule engine runs Python behaviour rules (paper §3); here a behaviour is a class with one
method, ``act(view) -> Command``, that maps a :class:`~mghdata.tactical.observe.Perception` of
its entities (batched over scenarios) to their orders. A scenario names each entity's behaviour
as ``package.module:Class`` (with optional ``params``), and an env can override it by entity
name; :func:`load_behaviour` imports it (never ``eval``). A new behaviour::

    # my_pkg/my_rules.py
    from mghdata.tactical import actions
    from mghdata.tactical.behaviours import Behaviour, Command
    class Circle(Behaviour):
        def act(self, view):
            cmd = Command.idle(view.B, view.n)
            cmd.self_action[:] = actions.ROUTE_OFF   # while its route is on, the autopilot flies an entity
            cmd.manoeuvre[..., 1] = 0.5              # a steady left turn
            return cmd

    parallel_env(scenario="a2a-3v3", behaviours={"MiG-29_1": "my_pkg.my_rules:Circle"})

The built-ins are deterministic given what they perceive ("competent but predictable"):

- :class:`EnemyFighterRules` — pursue the nearest known enemy, radar missile inside 80 % of its
  range, IR missile when the seeker sees the target; against a radar-missile warning: radar off,
  jammer on, chaff close in. No defence against IR (there is no warning of one).
- :class:`GroundDefenceRules` — radar on, lay the turret on the nearest radar track, fire when laid.
- :class:`CommanderRules` — the F-22: long-range radar on, fly the route, assign each wingman the
  nearest unassigned enemy and send it by datalink (one wingman per step, in turn); it does not fire.
- :class:`F16Rules` — the expert to imitate and to beat: follow the commander's assignment (else
  the nearest track), IR first, radar missile inside 70 % of its range, the same defence as the
  enemy; against a ground unit with a sight sector (ZSU-23-4), fly around to its rear and attack
  from behind, then turn away.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any

import numpy as np

from mghdata.errors import BadArgumentError
from mghdata.tactical import actions as A
from mghdata.tactical.observe import Perception
from mghdata.tactical.scenario import BehaviourSpec
from mghdata.tactical.sim import steer, wrap


@dataclass
class Command:
    """Orders for n entities, batched: manoeuvre (B, n, 3) in [-1, 1] and one id per tactical group (B, n)."""

    manoeuvre: np.ndarray
    self_action: np.ndarray
    fire: np.ndarray
    message: np.ndarray

    @classmethod
    def idle(cls, B: int, n: int) -> Command:
        zeros = np.zeros((B, n), dtype=np.int64)
        return cls(np.zeros((B, n, 3)), zeros.copy(), zeros.copy(), zeros.copy())

    @property
    def groups(self) -> np.ndarray:
        """(B, n, 3) tactical group ids."""
        return np.stack([self.self_action, self.fire, self.message], -1)


class Behaviour:
    """A rule-based behaviour; subclasses override :meth:`act` (and :meth:`reset` if they keep state)."""

    def __init__(self, **params: Any) -> None:
        self.params = params

    def reset(self, view: Perception, which: np.ndarray) -> None:
        """Called when scenarios ``which`` (B,) start; the built-ins keep no state."""

    def act(self, view: Perception) -> Command:
        raise NotImplementedError


def load_behaviour(spec: str | BehaviourSpec, **params: Any) -> Behaviour:
    """Import ``package.module:Class`` and instantiate it with ``params``."""
    if isinstance(spec, BehaviourSpec):
        params = {**spec.params, **params}
        spec = spec.name
    module_name, _, class_name = str(spec).partition(":")
    if not module_name or not class_name:
        raise BadArgumentError(f"behaviour {spec!r}: name it as 'package.module:Class'")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise BadArgumentError(f"behaviour {spec!r}: cannot import {module_name} ({exc})") from exc
    cls = getattr(module, class_name, None)
    if not (isinstance(cls, type) and issubclass(cls, Behaviour)):
        raise BadArgumentError(f"behaviour {spec!r}: {module_name} has no Behaviour subclass {class_name!r}")
    try:
        return cls(**params)
    except TypeError as exc:
        raise BadArgumentError(f"behaviour {spec!r}: bad params {params} ({exc})") from exc


# --- helpers -------------------------------------------------------------------------------------------

def take(x: np.ndarray, index: np.ndarray) -> np.ndarray:
    """x (B, n, E, ...) at per-entity indices (B, n) -> (B, n, ...); index -1 reads entry 0 (mask it)."""
    i = np.maximum(index, 0).reshape(*index.shape, 1, *([1] * (x.ndim - 3)))
    return np.take_along_axis(x, np.broadcast_to(i, (*index.shape, 1, *x.shape[3:])), 2)[:, :, 0]


def nearest_index(distance: np.ndarray) -> np.ndarray:
    """Argmin over the last axis, -1 where every distance is infinite."""
    return np.where(np.isfinite(distance).any(-1), distance.argmin(-1), -1)


def nearest(view: Perception, candidates: np.ndarray) -> np.ndarray:
    """Index (B, n) of the nearest candidate track (B, n, E), -1 where none."""
    d = np.linalg.norm(view.est_pos - view.pos[:, :, None, :], axis=-1)
    return nearest_index(np.where(candidates, d, np.inf))


def enemy_slot(view: Perception, target: np.ndarray) -> np.ndarray:
    """Fire-group enemy slot (B, n) of target entities (B, n); -1 where there is no target."""
    table = view.sim.enemy_slot[view.entities]                      # (n, E)
    return np.where(target >= 0, table[np.arange(view.n)[None, :], np.maximum(target, 0)], -1)


def enemy_tracks(view: Perception) -> np.ndarray:
    sim = view.sim
    enemy = sim.side[None, :] != sim.side[view.entities][:, None]
    return view.known & enemy[None] & ~view.destroyed[:, None, :]


def fly_to(view: Perception, goal: np.ndarray, speed: np.ndarray | float | None = None) -> np.ndarray:
    """Manoeuvre toward goal (B, n, 3) within the entity's own limits."""
    s = view.static
    return steer(view.pos, view.heading, view.speed, goal, s("cruise") if speed is None else speed, s("turn"),
                 s("climb_max"), s("accel"), view.sim.cfg.dt_s)


def first(conditions: list[np.ndarray], choices: list[int | np.ndarray], default: int = 0) -> np.ndarray:
    """The choice of the first true condition, element-wise (a rule's priority list)."""
    return np.select(conditions, choices, default).astype(np.int64)


def defend_or_restore(view: Perception, chaff_range_m: float) -> tuple[list[np.ndarray], list[int]]:
    """Self actions against radar missiles (radar off, jammer on, chaff close in) and back after."""
    threat = view.warn_count > 0
    sm = view.self_mask
    return ([threat & (view.warn_range < chaff_range_m) & ~view.chaff_active & sm[..., A.CHAFF],
             threat & sm[..., A.RADAR_OFF],
             threat & sm[..., A.JAMMER_ON],
             ~threat & sm[..., A.JAMMER_OFF],
             ~threat & sm[..., A.RADAR_ON]],
            [A.CHAFF, A.RADAR_OFF, A.JAMMER_ON, A.JAMMER_OFF, A.RADAR_ON])


# --- the built-in rules ------------------------------------------------------------------------------

class StraightAndLevel(Behaviour):
    """Holds course, speed and altitude and does nothing else (a target for tests)."""

    def act(self, view: Perception) -> Command:
        return Command.idle(view.B, view.n)


class RandomBehaviour(Behaviour):
    """Uniform manoeuvre and a uniformly chosen valid action of each group (the random baseline)."""

    def act(self, view: Perception) -> Command:
        cmd = Command.idle(view.B, view.n)
        cmd.manoeuvre = view.rng.uniform(-1.0, 1.0, (view.B, view.n, 3))
        fire = view.fire_mask.reshape(view.B, view.n, -1)
        for name, mask in (("self_action", view.self_mask[..., 1:]), ("fire", fire), ("message", view.message_mask)):
            full = np.concatenate([np.ones((view.B, view.n, 1), dtype=bool), mask], -1)
            score = np.where(full, view.rng.random(full.shape), -1.0)
            setattr(cmd, name, score.argmax(-1))
        return cmd


class FighterRules(Behaviour):
    """Pursue a target, shoot IR first then radar inside a fraction of its range, defend against radar missiles."""

    def __init__(self, radar_shot_fraction: float = 0.8, follow_assignment: bool = False,
                 chaff_range_m: float = 6000.0, lead_s: float = 10.0, drag_beyond_m: float = np.inf,
                 **params: Any) -> None:
        super().__init__(**params)
        self.radar_shot_fraction, self.follow_assignment = radar_shot_fraction, follow_assignment
        self.drag_beyond_m = drag_beyond_m
        self.chaff_range_m, self.lead_s = chaff_range_m, lead_s

    def choose_target(self, view: Perception) -> np.ndarray:
        tracks = enemy_tracks(view)
        target = nearest(view, tracks)
        if self.follow_assignment:
            a = view.assigned
            ok = (a >= 0) & take(tracks[..., None], a)[..., 0]
            target = np.where(ok, a, target)
        return target

    def act(self, view: Perception) -> Command:
        cmd = Command.idle(view.B, view.n)
        target = self.choose_target(view)
        has = target >= 0
        tpos, tvel = take(view.est_pos, target), take(view.track_vel, target)
        rng = np.linalg.norm(tpos - view.pos, axis=-1)

        conds, choices = defend_or_restore(view, self.chaff_range_m)
        sm = view.self_mask
        conds += [has & sm[..., A.ROUTE_OFF], ~has & sm[..., A.ROUTE_ON]]
        choices += [A.ROUTE_OFF, A.ROUTE_ON]
        cmd.self_action = first(conds, choices)

        cmd.fire = self.fire(view, target, rng)
        goal = self.goal(view, target, tpos, tvel, rng)
        # A long shot (missile still far out): turn tail until it is gone, so a semi-active missile loses its
        # launcher's lock beyond burn-through range. A short one: press on behind jammer and chaff.
        dragging = (view.warn_count > 0) & (view.warn_range > self.drag_beyond_m)
        away = view.warn_bearing + np.pi
        drag = view.pos + 10_000.0 * np.stack([np.cos(away), np.sin(away), np.zeros_like(away)], -1)
        drag[..., 2] = view.pos[..., 2]
        goal = np.where(dragging[..., None], drag, goal)
        cmd.manoeuvre = np.where((has | dragging)[..., None], fly_to(view, goal, self.speed(view, target)), 0.0)
        return cmd

    def speed(self, view: Perception, target: np.ndarray) -> np.ndarray:
        return np.broadcast_to(view.static("cruise"), target.shape)

    def fire(self, view: Perception, target: np.ndarray, rng: np.ndarray) -> np.ndarray:
        sim = view.sim
        slot = enemy_slot(view, target)
        fm = take(view.fire_mask, slot) & (slot >= 0)[..., None]          # (B, n, 3)
        free = take(view.own_missiles[..., None], target)[..., 0] == 0   # one missile at a time per target
        wi = np.maximum(view.static("w_idx")[:, 0], 0)
        in_radar_envelope = rng <= self.radar_shot_fraction * sim.w_range[wi]
        return first([fm[..., A.FIRE_IR] & free, fm[..., A.FIRE_RADAR] & free & in_radar_envelope,
                      fm[..., A.DESIGNATE] & (view.designated != target)],
                     [A.fire_id(A.FIRE_IR, slot), A.fire_id(A.FIRE_RADAR, slot), A.fire_id(A.DESIGNATE, slot)])

    def goal(self, view: Perception, target: np.ndarray, tpos: np.ndarray, tvel: np.ndarray,
             rng: np.ndarray) -> np.ndarray:
        """Lead pursuit at the target's altitude (kept within the platform's band)."""
        s = view.static
        lead = np.minimum(rng / 1000.0, self.lead_s)[..., None]
        goal = tpos + tvel * lead
        goal[..., 2] = np.clip(tpos[..., 2], np.maximum(s("hmin"), 1000.0), s("hmax"))
        return goal


class EnemyFighterRules(FighterRules):
    """The enemy fighters: :class:`FighterRules` at 80 % radar-missile range, no datalink assignments."""


class F16Rules(FighterRules):
    """The rule-based F-16: follows the commander, IR first, radar inside 70 %, attacks sector defences from behind."""

    def __init__(self, radar_shot_fraction: float = 0.7, follow_assignment: bool = True,
                 attack_altitude_m: float = 1000.0, flank_m: float = 8000.0, behind_m: float = 5000.0,
                 sector_margin_deg: float = 30.0, drag_beyond_m: float = 12_000.0,
                 ground_attack_speed_m_s: float = 340.0, **params: Any) -> None:
        super().__init__(radar_shot_fraction=radar_shot_fraction, follow_assignment=follow_assignment,
                         drag_beyond_m=drag_beyond_m, **params)
        self.attack_altitude_m, self.flank_m, self.behind_m = attack_altitude_m, flank_m, behind_m
        self.sector_margin = np.radians(sector_margin_deg)
        self.ground_attack_speed_m_s = ground_attack_speed_m_s

    def speed(self, view: Perception, target: np.ndarray) -> np.ndarray:
        ground = view.sim.ground[np.maximum(target, 0)] & (target >= 0)
        return np.where(ground, self.ground_attack_speed_m_s, super().speed(view, target))

    def goal(self, view: Perception, target: np.ndarray, tpos: np.ndarray, tvel: np.ndarray,
             rng: np.ndarray) -> np.ndarray:
        """Air targets: lead pursuit. Ground targets with a sight sector: from outside the sector
        (by a margin) run straight in, a line that keeps its bearing from the target and so never
        enters the sector; from inside it, first fly to a point on its flank and behind it."""
        sim = view.sim
        air_goal = super().goal(view, target, tpos, tvel, rng)
        ground = sim.ground[np.maximum(target, 0)] & (target >= 0)
        sight = sim.sight_half[np.maximum(target, 0)]
        hull = take(view.track_heading[..., None], target)[..., 0]
        fwd = np.stack([np.cos(hull), np.sin(hull), np.zeros_like(hull)], -1)
        perp = np.stack([-fwd[..., 1], fwd[..., 0], np.zeros_like(hull)], -1)
        rel = view.pos - tpos
        off_axis = np.abs(wrap(np.arctan2(rel[..., 1], rel[..., 0]) - hull))
        side = np.where((rel * perp).sum(-1) >= 0, 1.0, -1.0)[..., None]
        flank = tpos + side * self.flank_m * perp - self.behind_m * fwd
        clear = off_axis > sight + self.sector_margin
        launched = take(view.own_missiles[..., None], target)[..., 0] > 0
        egress = tpos - 2 * self.behind_m * fwd + side * self.flank_m * perp
        g = np.where(((sight < np.pi) & ~clear)[..., None], flank, tpos)
        g = np.where((launched & (rng < 3000.0))[..., None], egress, g)   # after a close launch, turn away
        g[..., 2] = self.attack_altitude_m
        return np.where(ground[..., None], g, air_goal)


class GroundDefenceRules(Behaviour):
    """Radar on; lay the turret on the nearest radar track; fire the gun when laid, missiles one at a time."""

    def __init__(self, missile_range_fraction: float = 0.8, **params: Any) -> None:
        super().__init__(**params)
        self.missile_range_fraction = missile_range_fraction

    def act(self, view: Perception) -> Command:
        sim = view.sim
        cmd = Command.idle(view.B, view.n)
        cmd.self_action = np.where(view.self_mask[..., A.RADAR_ON], A.RADAR_ON, 0)
        target = nearest(view, enemy_tracks(view) & view.radar_lock)
        tpos = take(view.est_pos, target)
        d = tpos - view.pos
        bearing = np.arctan2(d[..., 1], d[..., 0])
        slew = np.maximum(view.static("slew") * sim.cfg.dt_s, 1e-9)
        cmd.manoeuvre[..., 1] = np.where(target >= 0, np.clip(wrap(bearing - view.turret) / slew, -1, 1), 0.0)
        slot = enemy_slot(view, target)
        fm = take(view.fire_mask, slot) & (slot >= 0)[..., None]
        free = take(view.own_missiles[..., None], target)[..., 0] == 0
        wi = np.maximum(view.static("w_idx"), 0)
        gun = sim.w_gun[wi[:, 0]]
        inside = np.linalg.norm(d, axis=-1) <= self.missile_range_fraction * sim.w_range[wi[:, 0]]
        radar_ok = fm[..., A.FIRE_RADAR] & (gun | (free & inside))
        cmd.fire = first([radar_ok, fm[..., A.FIRE_IR] & free],
                         [A.fire_id(A.FIRE_RADAR, slot), A.fire_id(A.FIRE_IR, slot)])
        return cmd


class CommanderRules(Behaviour):
    """The F-22: radar on, route, assign the wingmen targets over the datalink; defends, never fires."""

    def __init__(self, chaff_range_m: float = 6000.0, **params: Any) -> None:
        super().__init__(**params)
        self.chaff_range_m = chaff_range_m

    def act(self, view: Perception) -> Command:
        sim = view.sim
        cmd = Command.idle(view.B, view.n)
        conds, choices = defend_or_restore(view, self.chaff_range_m)
        conds.append(view.self_mask[..., A.ROUTE_ON])
        choices.append(A.ROUTE_ON)
        cmd.self_action = first(conds, choices)
        tracks = enemy_tracks(view)
        for i, e in enumerate(view.entities):
            wingmen = [j for j in sim.friends[e] if j >= 0 and not sim.ground[j]]
            if not wingmen:
                continue
            free = tracks[:, i].copy()
            assignment = np.full((view.B, len(wingmen)), -1)
            for w, j in enumerate(wingmen):                      # greedy: nearest still-free enemy to each wingman
                dist = np.linalg.norm(view.est_pos[:, i] - view.est_pos[:, i, j][:, None], axis=-1)
                pick = nearest_index(np.where(free, dist, np.inf))
                shared = nearest_index(np.where(tracks[:, i], dist, np.inf))  # more wingmen than targets: share
                pick = np.where(pick >= 0, pick, shared)
                assignment[:, w] = pick
                free[np.arange(view.B), np.maximum(pick, 0)] &= pick < 0
            turn = view.t % len(wingmen)                          # one wingman per step, in turn
            pick = assignment[np.arange(view.B), turn]
            mate = np.array(wingmen)[turn]
            slot = np.where(pick >= 0, sim.enemy_slot[e][np.maximum(pick, 0)], -1)
            can_designate = view.fire_mask[np.arange(view.B), i, np.maximum(slot, 0), A.DESIGNATE] & (slot >= 0)
            cmd.fire[:, i] = np.where(can_designate, A.fire_id(A.DESIGNATE, slot), 0)
            fslot = sim.friend_slot[e][mate]
            can_send = view.message_mask[np.arange(view.B), i, fslot] & can_designate
            cmd.message[:, i] = np.where(can_send, A.message_id(fslot), 0)
        return cmd
