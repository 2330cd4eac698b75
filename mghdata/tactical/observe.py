"""What an entity knows (:class:`Perception`) and the vectors learners see.

Decentralised as the paper's agents (§5.2): an entity knows its own state, its own sensors'
tracks, what friends told it over the datalink (their positions every step, tracks and target
assignments when they send a message), its radar-warning receiver, and public kill reports. The
rule-based behaviours and the agents' observations are both built from a :class:`Perception`, so
neither can read the true state of an enemy it does not track. :func:`global_state` is the true
state of everything, for a centralised critic.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mghdata.tactical.sim import TacticalSim, wrap

POS_SCALE, ALT_SCALE, SPEED_SCALE, MISSILE_SPEED_SCALE = 100_000.0, 10_000.0, 400.0, 1_000.0

OWN_FEATURES = ("x", "y", "alt", "speed", "cos_heading", "sin_heading", "damage", "radar_on", "jammer_on",
                "route_on", "chaff_active", "chaff_left", "radar_rounds", "ir_rounds", "time", "rwr_lock",
                "missile_warning", "warning_range", "warning_cos", "warning_sin", "assigned_known")
SLOT_FEATURES = ("enemy", "ground", "destroyed", "known", "age", "radar_lock", "ir_lock", "via_link", "range",
                 "cos_bearing", "sin_bearing", "rel_alt", "cos_heading", "sin_heading", "speed", "assigned",
                 "designated", "own_missiles")


@dataclass
class Perception:
    """What entities ``entities`` (n,) know, batched: arrays are (B, n, ...), track arrays (B, n, E, ...)."""

    sim: TacticalSim
    """For static scenario facts only (limits, layout, intel); rules must not read its state."""
    entities: np.ndarray
    t: np.ndarray
    pos: np.ndarray
    vel: np.ndarray
    speed: np.ndarray
    heading: np.ndarray
    turret: np.ndarray
    damage: np.ndarray
    alive: np.ndarray
    radar_on: np.ndarray
    jammer_on: np.ndarray
    route_on: np.ndarray
    chaff_left: np.ndarray
    chaff_active: np.ndarray
    rounds: np.ndarray
    """(B, n, 2): radar and IR weapon rounds left."""
    known: np.ndarray
    age: np.ndarray
    est_pos: np.ndarray
    """Track positions extrapolated to now with the track's velocity."""
    track_vel: np.ndarray
    track_heading: np.ndarray
    radar_lock: np.ndarray
    ir_lock: np.ndarray
    via_link: np.ndarray
    own_missiles: np.ndarray
    destroyed: np.ndarray
    """(B, E): public kill reports."""
    assigned: np.ndarray
    """(B, n): the target a friend assigned by datalink (-1 none)."""
    designated: np.ndarray
    rwr_lock: np.ndarray
    warn_count: np.ndarray
    warn_range: np.ndarray
    warn_bearing: np.ndarray
    self_mask: np.ndarray
    fire_mask: np.ndarray
    message_mask: np.ndarray
    rng: np.random.Generator

    @property
    def B(self) -> int:
        return self.pos.shape[0]

    @property
    def n(self) -> int:
        return len(self.entities)

    def static(self, name: str) -> np.ndarray:
        """A per-entity constant of the controlled entities, e.g. ``static("cruise")`` -> (n,)."""
        return getattr(self.sim, name)[self.entities]


def perceive(sim: TacticalSim, entities: np.ndarray | list[int]) -> Perception:
    idx = np.asarray(entities, dtype=np.int64)
    now = sim.now
    age = now[:, None, None] - sim.trk_t[:, idx]
    known = age <= sim.cfg.track_timeout_s
    est = sim.trk_pos[:, idx] + sim.trk_vel[:, idx] * np.where(known, age, 0.0)[..., None]
    s, f, m = sim._masks
    return Perception(
        sim=sim, entities=idx, t=sim.t.copy(), pos=sim.pos[:, idx], vel=sim.vel[:, idx], speed=sim.speed[:, idx],
        heading=sim.heading[:, idx], turret=sim.turret[:, idx], damage=sim.damage[:, idx], alive=sim.alive[:, idx],
        radar_on=sim.radar_on[:, idx], jammer_on=sim.jammer_on[:, idx], route_on=sim.route_on[:, idx],
        chaff_left=sim.chaff_left[:, idx], chaff_active=now[:, None] < sim.chaff_until[:, idx],
        rounds=sim.rounds[:, idx], known=known, age=np.where(known, age, np.inf), est_pos=est,
        track_vel=sim.trk_vel[:, idx], track_heading=sim.trk_heading[:, idx], radar_lock=sim.radar_fresh[:, idx],
        ir_lock=sim.ir_fresh[:, idx], via_link=sim.via_link[:, idx] & known, own_missiles=sim.own_missiles()[:, idx],
        destroyed=~sim.alive, assigned=sim.assigned[:, idx], designated=sim.designated[:, idx],
        rwr_lock=sim.rwr_lock[:, idx], warn_count=sim.warn_count[:, idx], warn_range=sim.warn_range[:, idx],
        warn_bearing=sim.warn_bearing[:, idx], self_mask=s[:, idx], fire_mask=f[:, idx], message_mask=m[:, idx],
        rng=sim.rng)


def other_slots(sim: TacticalSim, entities: np.ndarray) -> np.ndarray:
    """(n, E-1): for each entity, every other entity in scenario order (the observation's slots)."""
    return np.array([[j for j in range(sim.E) if j != e] for e in entities], dtype=np.int64)


def observation_size(n_entities: int) -> int:
    return len(OWN_FEATURES) + (n_entities - 1) * len(SLOT_FEATURES)


def observation_names(sim: TacticalSim, entity: int) -> list[str]:
    names = [f"own.{f}" for f in OWN_FEATURES]
    for j in other_slots(sim, np.array([entity]))[0]:
        names += [f"{sim.names[j]}.{f}" for f in SLOT_FEATURES]
    return names


def local_observation(view: Perception) -> np.ndarray:
    """(B, n, D) float32 from a perception alone: own block, then one block per other entity."""
    sim, B, n = view.sim, view.B, view.n
    idx = view.entities
    rmax, vmax = np.maximum(sim.rounds_max[idx], 1), sim.vmax[idx]
    warned = view.warn_count > 0
    rel_warn = wrap(view.warn_bearing - view.heading)
    assigned_known = np.take_along_axis(view.known, np.maximum(view.assigned, 0)[..., None], 2)[..., 0] \
        & (view.assigned >= 0)
    own = np.stack([
        view.pos[..., 0] / POS_SCALE, view.pos[..., 1] / POS_SCALE, view.pos[..., 2] / ALT_SCALE,
        view.speed / np.maximum(vmax, 1.0), np.cos(view.heading), np.sin(view.heading), view.damage / 3.0,
        view.radar_on, view.jammer_on, view.route_on, view.chaff_active,
        view.chaff_left / np.maximum(sim.chaff_max[idx], 1), view.rounds[..., 0] / rmax[:, 0],
        view.rounds[..., 1] / rmax[:, 1], view.t[:, None] / sim.scenario.max_steps * np.ones(n), view.rwr_lock,
        np.minimum(view.warn_count / 4.0, 1.0), np.where(warned, np.minimum(view.warn_range / 50_000.0, 1.0), 1.0),
        np.where(warned, np.cos(rel_warn), 0.0), np.where(warned, np.sin(rel_warn), 0.0), assigned_known,
    ], -1)
    slots = other_slots(sim, idx)                                     # (n, S)
    rows = np.arange(n)[:, None]
    known = view.known[:, rows, slots]
    d = view.est_pos[:, rows, slots] - view.pos[:, :, None, :]
    rng_ = np.linalg.norm(d, axis=-1)
    bearing = wrap(np.arctan2(d[..., 1], d[..., 0]) - view.heading[..., None])
    theading = wrap(view.track_heading[:, rows, slots] - view.heading[..., None])
    tspeed = np.linalg.norm(view.track_vel[:, rows, slots], axis=-1)

    def k(x: np.ndarray) -> np.ndarray:
        return np.where(known, x, 0.0)

    enemy = np.broadcast_to(sim.side[slots] != sim.side[idx][:, None], known.shape)
    slot = np.stack([
        enemy, np.broadcast_to(sim.ground[slots], known.shape), view.destroyed[:, slots], known,
        k(np.minimum(view.age[:, rows, slots] / sim.cfg.track_timeout_s, 1.0)), view.radar_lock[:, rows, slots],
        view.ir_lock[:, rows, slots], view.via_link[:, rows, slots], k(rng_ / POS_SCALE), k(np.cos(bearing)),
        k(np.sin(bearing)), k(d[..., 2] / ALT_SCALE), k(np.cos(theading)), k(np.sin(theading)),
        k(tspeed / SPEED_SCALE), view.assigned[..., None] == slots[None], view.designated[..., None] == slots[None],
        np.minimum(view.own_missiles[:, rows, slots] / 2.0, 1.0),
    ], -1)
    return np.concatenate([own, slot.reshape(B, n, -1)], -1).astype(np.float32)


ENTITY_STATE = ("side", "ground", "alive", "damage", "x", "y", "alt", "speed", "cos_heading", "sin_heading",
                "cos_turret", "sin_turret", "radar_on", "jammer_on", "route_on", "chaff_active", "chaff_left",
                "radar_rounds", "ir_rounds")
MISSILE_STATE = ("active", "x", "y", "alt", "vx", "vy", "vz", "target", "flight_time")


def state_size(sim: TacticalSim) -> int:
    return 1 + sim.E * len(ENTITY_STATE) + sim.M * len(MISSILE_STATE)


def global_state(sim: TacticalSim) -> np.ndarray:
    """(B, S) float32: time, every entity's true state, every missile slot (for a centralised critic)."""
    B, now = sim.B, sim.now
    rmax = np.maximum(sim.rounds_max, 1)
    ent = np.stack([
        np.broadcast_to(sim.side, (B, sim.E)), np.broadcast_to(sim.ground, (B, sim.E)), sim.alive, sim.damage / 3.0,
        sim.pos[..., 0] / POS_SCALE, sim.pos[..., 1] / POS_SCALE, sim.pos[..., 2] / ALT_SCALE, sim.speed / SPEED_SCALE,
        np.cos(sim.heading), np.sin(sim.heading), np.cos(sim.turret), np.sin(sim.turret), sim.radar_on,
        sim.jammer_on, sim.route_on, now[:, None] < sim.chaff_until, sim.chaff_left / np.maximum(sim.chaff_max, 1),
        sim.rounds[..., 0] / rmax[:, 0], sim.rounds[..., 1] / rmax[:, 1],
    ], -1).reshape(B, -1)
    speed = sim.w_speed[sim.slot_w][None, :, None]
    act = sim.m_active[..., None]
    mis = np.concatenate([
        sim.m_active[..., None], np.where(act, sim.m_pos / np.array([POS_SCALE, POS_SCALE, ALT_SCALE]), 0.0),
        np.where(act, sim.m_dir * speed / MISSILE_SPEED_SCALE, 0.0),
        np.where(act, sim.m_target[..., None] / max(sim.E - 1, 1), 0.0),
        np.where(act, sim.m_t[..., None] / np.maximum(sim.w_tmax[sim.slot_w][None, :, None], 1.0), 0.0),
    ], -1).reshape(B, -1)
    return np.concatenate([(sim.t / sim.scenario.max_steps)[:, None], ent, mis], -1).astype(np.float32)
