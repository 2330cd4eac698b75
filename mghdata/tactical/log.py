"""Tactical engagements as MCAP flight logs: ``record --source tactical``, and reading them back.

Episodes are flown on a :class:`~mghdata.tactical.vec_env.TacticalVecEnv` batch (``num_envs``
scenarios step together; a finished slot starts the next episode) and each is written whole when
it ends, so the log reads episode by episode like any other. Log time advances ``dt_s`` (1 s) per
step. A message's ``step`` is the sim clock at its log time: the state and observation at step k,
the action chosen there (k), the reward and the events of the step that led to k (k).

Topics (schemas in :mod:`mghdata.log.schemas`):

- ``/tactical/entities`` (``mghdata.TacticalEntities``), per step: every entity's side, type,
  kind, position, heading, speed, damage, alive, radar/jammer, stores; missiles in flight;
- ``/tactical/observation`` (``mghdata.TacticalObservation``), per step and agent: the agent's own
  observation vector and its tactical action mask (the ``groups`` layout, flat);
- ``/pilot/action`` (``mghdata.TacticalAction``), per step and agent: manoeuvre (3 floats in
  [-1, 1]) and one id per tactical group (self, fire, message), with readable names;
- ``/tactical/reward`` (``mghdata.TacticalReward``), per step and agent: reward, own hit, enemy hit;
- ``/tactical/events`` (``mghdata.TacticalEvent``): launches, gun bursts, hits, misses (and why), kills;
- ``/tactical/image`` (``foxglove.CompressedImage``): a top-down picture (see :mod:`.render`);
- ``/scene`` and ``/scene/sensors`` (``foxglove.SceneUpdate``), at the steps of the pictures: the entities,
  missiles and radar volumes for Foxglove's 3D panel (see :mod:`.scene`; ``mghdata foxglove-layout --kind
  tactical``);
- ``/episode``: start, and end with the outcome (win, draw, loss, timeout or interrupted).

Ctrl-C (or SIGTERM) stops after the step in progress; episodes in progress are written as they
are, with outcome ``interrupted``, and the file is closed, so it stays readable.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable, Iterable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from mghdata import __version__
from mghdata.errors import BadArgumentError, BadInputError
from mghdata.log.reader import FlightLogReader
from mghdata.log.schemas import (
    TOPIC_ACTION,
    TOPIC_EPISODE,
    TOPIC_SCENE,
    TOPIC_SCENE_SENSORS,
    TOPIC_TACTICAL_ENTITIES,
    TOPIC_TACTICAL_EVENTS,
    TOPIC_TACTICAL_IMAGE,
    TOPIC_TACTICAL_OBSERVATION,
    TOPIC_TACTICAL_REWARD,
)
from mghdata.log.writer import FlightLogWriter
from mghdata.recorder import StopRequest
from mghdata.tactical import actions as A
from mghdata.tactical.observe import OWN_FEATURES, SLOT_FEATURES
from mghdata.tactical.render import FrameRenderer, encode_png
from mghdata.tactical.scenario import SIDES, Scenario
from mghdata.tactical.scene import flight_path_angles, scene_messages
from mghdata.tactical.vec_env import TacticalVecEnv

MANOEUVRE_NAMES = ("speed_rate", "heading_rate", "altitude_rate")
"""The manoeuvre's components: rates as fractions of the platform's limits (see ``actions``)."""
GROUP_NAMES = ("self", "fire", "message")
TERMINAL_OUTCOMES = ("win", "draw", "loss")
"""Outcomes that end an episode by the rules of the game (not the horizon, not Ctrl-C)."""
TACTICAL_PILOTS = ("rules", "random")
ACTION_SCHEMA = "mghdata.TacticalAction"

TacticalPilot = Callable[[np.ndarray, np.ndarray, TacticalVecEnv], tuple[np.ndarray, np.ndarray]]
"""``(obs (B, A, D), mask (B, A, n), env) -> (manoeuvre (B, A, 3), group ids (B, A, 3))``, ``groups`` layout."""


def rules_or_random_pilot(name: str, seed: int | None = None) -> TacticalPilot:
    """``rules`` (alias ``expert``: the scenario's rule-based F-16s) or ``random`` (uniform, masked); a trained
    ``policy:RUN`` is resolved by ``train.pilots.tactical_pilot``."""
    name = {"expert": "rules"}.get(name, name)
    if name == "rules":
        return lambda obs, mask, env: env.rule_actions()
    if name == "random":
        rng = np.random.default_rng(None if seed is None else seed + 1)
        return lambda obs, mask, env: env.random_actions(rng, mask)
    raise BadArgumentError(f"--pilot {name!r}: tactical pilots are {', '.join(TACTICAL_PILOTS)} or policy:RUN")


# --- what an episode is, in message bodies -------------------------------------------------------------

@dataclass
class TacticalEpisode:
    """One episode as message bodies: what is written to the log and what is read back from it."""

    index: int
    start: dict
    end: dict | None = None
    frames: list[dict] = field(default_factory=list)
    """``/tactical/entities`` bodies, steps 0..n."""
    observations: dict[str, list[list[float]]] = field(default_factory=dict)
    """agent -> observation vectors, steps 0..n."""
    masks: dict[str, list[list[int]]] = field(default_factory=dict)
    """agent -> flat ``groups`` masks, steps 0..n."""
    actions: dict[str, list[dict]] = field(default_factory=dict)
    """agent -> ``/pilot/action`` bodies, steps 0..n-1."""
    rewards: dict[str, list[dict]] = field(default_factory=dict)
    """agent -> ``/tactical/reward`` bodies, steps 1..n."""
    events: list[dict] = field(default_factory=list)

    @property
    def outcome(self) -> str:
        return (self.end or {}).get("outcome", "interrupted")

    @property
    def steps(self) -> int:
        return max(len(self.frames) - 1, 0)


def observation_feature_names(n_entities: int) -> list[str]:
    """Names of an observation's entries, the same for every agent: ``own.*``, then ``other{k}.*``
    for the k-th other entity in scenario order (which entity that is, per agent, is in the
    recording's ``agent_observation_names``)."""
    names = [f"own.{f}" for f in OWN_FEATURES]
    for k in range(n_entities - 1):
        names += [f"other{k}.{f}" for f in SLOT_FEATURES]
    return names


def mask_names(layout: A.TacticalLayout) -> list[str]:
    """Names of the flat ``groups`` mask: ``self:*``, ``fire:none``, ``fire:<kind>@enemy<j>``, ``message:*``."""
    names = [f"self:{n}" for n in A.SELF_NAMES] + ["fire:none"]
    names += [f"fire:{A.FIRE_NAMES[k]}@enemy{j}" for j in range(layout.n_enemies) for k in range(3)]
    return names + ["message:none"] + [f"message:friend{i}" for i in range(layout.n_friends)]


def tactical_features(recording: dict) -> dict:
    """The LeRobot feature spec of a tactical log's training view (one LeRobot episode per episode and agent)."""
    obs_names, masks = list(recording["observation_names"]), list(recording["mask_names"])
    return {
        "observation.state": {"dtype": "float32", "shape": (len(obs_names),), "names": obs_names},
        "action": {"dtype": "float32", "shape": (3,), "names": list(MANOEUVRE_NAMES)},
        "action.tactical": {"dtype": "int64", "shape": (3,), "names": list(GROUP_NAMES)},
        "action.mask": {"dtype": "bool", "shape": (len(masks),), "names": masks},
        "next.reward": {"dtype": "float32", "shape": (1,), "names": None},
        "next.done": {"dtype": "bool", "shape": (1,), "names": None},
        "agent_index": {"dtype": "int64", "shape": (1,), "names": None},
        "log_episode": {"dtype": "int64", "shape": (1,), "names": None},
    }


class TacticalScene:
    """Static facts of the env (names, sides, types, slots) and how to turn its arrays into bodies."""

    def __init__(self, env: TacticalVecEnv) -> None:
        sim = env.sim
        self.env, self.sim = env, sim
        self.names = list(sim.names)
        self.sides = [SIDES[int(s)] for s in sim.side]
        ents = env.scenario.entities
        self.types = [e.platform.name for e in ents]
        self.kinds = [e.platform.kind for e in ents]
        self.intelligent = [bool(e.intelligent) for e in ents]
        self.agents = list(env.agents)
        self.missile_weapon = [sim.weapons[int(w)].name for w in sim.slot_w]
        self.missile_owner = [self.names[int(o)] for o in sim.slot_owner]
        nE, nF = env.layout.n_enemies, env.layout.n_friends
        self.enemy_names = {a: [self.names[j] for j in sim.enemies[e][:nE] if j >= 0]
                            for a, e in zip(self.agents, env.agent_idx)}
        self.friend_names = {a: [self.names[j] for j in sim.friends[e][:nF] if j >= 0]
                             for a, e in zip(self.agents, env.agent_idx)}
        self.dt = sim.cfg.dt_s

    def entities_body(self, s: StateSnapshot, b: int, episode: int, step: int) -> dict:
        pos, heading = np.round(s.pos[b], 1).tolist(), np.round(s.heading[b], 4).tolist()
        speed, turret = np.round(s.speed[b], 2).tolist(), np.round(s.turret[b], 4).tolist()
        damage, alive, radar, jammer = s.damage[b].tolist(), s.alive[b].tolist(), s.radar_on[b].tolist(), \
            s.jammer_on[b].tolist()
        chaff, rounds = s.chaff_left[b].tolist(), s.rounds[b].tolist()
        ents = []
        for e, name in enumerate(self.names):
            body = {"name": name, "side": self.sides[e], "type": self.types[e], "kind": self.kinds[e],
                    "intelligent": self.intelligent[e], "position": pos[e], "heading": heading[e], "speed": speed[e],
                    "damage": damage[e], "alive": alive[e], "radar_on": radar[e], "jammer_on": jammer[e],
                    "chaff_left": chaff[e], "rounds": rounds[e]}
            if self.kinds[e] == "ground":
                body["turret"] = turret[e]
            ents.append(body)
        active = np.nonzero(s.m_active[b])[0]
        m_pos, m_t = np.round(s.m_pos[b, active], 1).tolist(), np.round(s.m_t[b, active], 2).tolist()
        missiles = [{"id": int(m), "shooter": self.missile_owner[m], "target": self.names[int(s.m_target[b, m])],
                     "weapon": self.missile_weapon[m], "position": m_pos[i], "flight_time_s": m_t[i]}
                    for i, m in enumerate(active)]
        return {"episode": episode, "step": step, "time_s": step * self.dt, "entities": ents, "missiles": missiles}

    def action_body(self, a: int, manoeuvre: np.ndarray, groups: np.ndarray, episode: int, step: int) -> dict:
        agent = self.agents[a]
        self_id, fire, msg = (int(g) for g in groups)
        fire_name = "none"
        if fire > 0:
            slot, kind = divmod(fire - 1, 3)
            enemies = self.enemy_names[agent]
            fire_name = f"{A.FIRE_NAMES[kind]}@{enemies[slot] if slot < len(enemies) else f'enemy{slot}'}"
        friends = self.friend_names[agent]
        msg_name = "none" if msg == 0 else f"message@{friends[msg - 1] if msg - 1 < len(friends) else msg - 1}"
        return {"episode": episode, "step": step, "agent": agent, "manoeuvre": manoeuvre.tolist(),
                "manoeuvre_names": list(MANOEUVRE_NAMES), "tactical": [self_id, fire, msg],
                "tactical_names": [A.SELF_NAMES[self_id] if 0 <= self_id < A.N_SELF else str(self_id), fire_name,
                                   msg_name]}

    def step_events(self, raw: list[dict], killed: np.ndarray, damage: np.ndarray) -> dict[int, list[dict]]:
        """Event bodies (without episode and step) of one batched step, by batch slot."""
        out: dict[int, list[dict]] = {}
        last_hit: dict[tuple[int, int], dict] = {}
        for ev in raw:
            b, target = int(ev["b"]), int(ev["target"])
            base = {"shooter": self.names[int(ev["shooter"])], "target": self.names[target], "weapon": ev["weapon"]}
            bodies = out.setdefault(b, [])
            if ev["type"] == "launch":
                bodies.append({"type": "launch", **base, "range_m": round(float(ev["range_m"]), 1)})
                continue
            if ev["type"] == "burst":
                bodies.append({"type": "burst", **base})
                hit, reason = bool(ev["hit"]), "miss"
            else:   # a missile fused (or lost its guidance)
                hit, reason = ev["outcome"] == "hit", ev["outcome"]
            if hit:
                body = {"type": "hit", **base, "damage": int(damage[b, target])}
                last_hit[(b, target)] = body
            else:
                body = {"type": "miss", **base, "reason": reason}
            bodies.append(body)
        for b, target in zip(*np.nonzero(killed)):
            hit = last_hit.get((int(b), int(target)), {})
            out.setdefault(int(b), []).append({"type": "kill", "shooter": hit.get("shooter"),
                                               "target": self.names[int(target)], "weapon": hit.get("weapon")})
        return out


@dataclass
class StateSnapshot:
    """The batched state at one step (copies), enough to write every per-step message."""

    pos: np.ndarray
    heading: np.ndarray
    speed: np.ndarray
    turret: np.ndarray
    damage: np.ndarray
    alive: np.ndarray
    radar_on: np.ndarray
    jammer_on: np.ndarray
    chaff_left: np.ndarray
    rounds: np.ndarray
    m_active: np.ndarray
    m_pos: np.ndarray
    m_target: np.ndarray
    m_t: np.ndarray
    obs: np.ndarray
    mask: np.ndarray

    @classmethod
    def take(cls, env: TacticalVecEnv, obs: np.ndarray, mask: np.ndarray) -> StateSnapshot:
        s = env.sim
        return cls(s.pos.copy(), s.heading.copy(), s.speed.copy(), s.turret.copy(), s.damage.copy(), s.alive.copy(),
                   s.radar_on.copy(), s.jammer_on.copy(), s.chaff_left.copy(), s.rounds.copy(), s.m_active.copy(),
                   s.m_pos.copy(), s.m_target.copy(), s.m_t.copy(), np.asarray(obs, np.float32).copy(),
                   np.asarray(mask, np.int8).copy())


@dataclass
class _Running:
    """An episode in progress in one batch slot: references to the batched arrays of its steps."""

    slot: int
    snapshots: list[StateSnapshot]
    actions: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)
    rewards: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=list)
    events: list[list[dict]] = field(default_factory=list)

    @property
    def steps(self) -> int:
        return min(len(self.snapshots) - 1, len(self.actions), len(self.rewards), len(self.events))


class TacticalRunner:
    """Plays episodes on a batch of scenarios and hands each one over, whole, when it ends."""

    def __init__(self, env: TacticalVecEnv, pilot: TacticalPilot, seed: int | None = None) -> None:
        if env.layout_kind != "groups" or env.autoreset:
            raise BadArgumentError("the tactical recorder needs a TacticalVecEnv with layout='groups', autoreset=False")
        self.env, self.pilot, self.seed = env, pilot, seed
        self.scene = TacticalScene(env)
        self.running: dict[int, _Running] = {}
        self.next_index = 0

    def run(self, episodes: int, stop: StopRequest | None = None) -> Iterator[TacticalEpisode]:
        """Yield ``episodes`` finished episodes (fewer if ``stop`` is requested; then see :meth:`running_episodes`)."""
        env, B = self.env, self.env.num_envs
        n_agents = len(self.scene.agents)
        obs, mask, _ = env.reset(seed=self.seed)
        started = min(B, episodes)
        first = StateSnapshot.take(env, obs, mask)
        self.running = {b: _Running(b, [first]) for b in range(started)}
        while self.running and not (stop is not None and stop.requested):
            manoeuvre, tactical = self.pilot(obs, mask, env)
            manoeuvre = np.clip(np.asarray(manoeuvre, dtype=float).reshape(B, n_agents, 3), -1, 1).astype(np.float32)
            tactical = np.asarray(tactical, dtype=np.int64).reshape(B, n_agents, 3)
            alive0 = env.sim.alive.copy()
            obs, mask, reward, terminated, truncated, info = env.step(manoeuvre, tactical)
            after = StateSnapshot.take(env, obs, mask)
            events = self.scene.step_events(info["events"], alive0 & ~env.sim.alive, env.sim.damage)
            rewards = (np.asarray(reward, float), np.asarray(info["own_hit"], float),
                       np.asarray(info["enemy_hit"], float))
            for b, run in self.running.items():
                run.events.append(events.get(b, []))
                run.actions.append((manoeuvre, tactical))
                run.rewards.append(rewards)
                run.snapshots.append(after)
            done = terminated | truncated
            finished = [b for b in self.running if done[b]]
            restart = np.zeros(B, dtype=bool)
            for b in finished:
                run = self.running.pop(b)
                if started < episodes:
                    restart[b] = True
                    started += 1
                yield self.episode(run, str(info["outcome"][b]))
            if restart.any():
                obs, mask = env.reset_where(restart)
                snap = StateSnapshot.take(env, obs, mask)
                for b in np.nonzero(restart)[0]:
                    self.running[int(b)] = _Running(int(b), [snap])

    def running_episodes(self) -> Iterator[TacticalEpisode]:
        """Episodes in progress (at least one step flown), as ``interrupted`` episodes; empties the batch."""
        running, self.running = self.running, {}
        for b in sorted(running):
            if running[b].steps > 0:
                yield self.episode(running[b], "interrupted")

    def episode(self, run: _Running, outcome: str) -> TacticalEpisode:
        """The message bodies of an episode (numbered in the order episodes are handed over)."""
        sc, env, b, n = self.scene, self.env, run.slot, run.steps
        index, self.next_index = self.next_index, self.next_index + 1
        ep = TacticalEpisode(index, {"episode": index, "event": "start", "scenario": env.scenario.name,
                                     "agents": sc.agents})
        for k in range(n + 1):
            s = run.snapshots[k]
            ep.frames.append(sc.entities_body(s, b, index, k))
            for a, agent in enumerate(sc.agents):
                ep.observations.setdefault(agent, []).append(s.obs[b, a].tolist())
                ep.masks.setdefault(agent, []).append(s.mask[b, a].tolist())
        for k in range(n):
            manoeuvre, tactical = run.actions[k]
            reward, own, enemy = run.rewards[k]
            for a, agent in enumerate(sc.agents):
                ep.actions.setdefault(agent, []).append(sc.action_body(a, manoeuvre[b, a], tactical[b, a], index, k))
                ep.rewards.setdefault(agent, []).append({
                    "episode": index, "step": k + 1, "agent": agent, "reward": float(reward[b, a]),
                    "own_hit": float(own[b, a]), "enemy_hit": float(enemy[b, a])})
            for ev in run.events[k]:
                ep.events.append({"episode": index, "step": k + 1, "time_s": (k + 1) * sc.dt, **ev})
        alive = run.snapshots[n].alive[b]
        returns = {agent: float(sum(r["reward"] for r in ep.rewards.get(agent, []))) for agent in sc.agents}
        ep.end = {"episode": index, "event": "end", "outcome": outcome, "steps": n,
                  "enemies_destroyed": int((~alive[env.enemy_idx]).sum()),
                  "agents_destroyed": int((~alive[env.agent_idx]).sum()), "returns": returns}
        return ep


# --- recording ------------------------------------------------------------------------------------------

def recording_metadata(env: TacticalVecEnv, pilot: str, seed: int | None, random_start: bool,
                       scenario_path: str | None = None) -> dict:
    """The ``mghdata.recording`` record of a tactical log (also what a replay needs)."""
    sim, sc = env.sim, TacticalScene(env)
    radar_range = np.where(sim.has_radar, sim.radar_range, 0.0)
    recording = {
        "source": "tactical", "vehicle": "tactical-sim", "scenario": env.scenario.name,
        "scenario_description": env.scenario.description, "seed": seed, "pilot": pilot,
        "random_start": random_start, "num_envs": env.num_envs, "control_rate_hz": 1.0 / sim.cfg.dt_s,
        "dt_s": sim.cfg.dt_s, "max_steps": env.scenario.max_steps, "software_version": __version__,
        "layout": "groups", "enemy_hit_credit": env.credit, "agents": sc.agents,
        "entities": [{"name": n, "side": sc.sides[e], "type": sc.types[e], "kind": sc.kinds[e],
                      "intelligent": sc.intelligent[e], "radar_range_m": float(radar_range[e]),
                      "radar_half_fov_rad": float(sim.radar_half[e])} for e, n in enumerate(sc.names)],
        "observation_names": observation_feature_names(sim.E),
        "agent_observation_names": {a: [f"{sim.names[j]}.{f}" for j in range(sim.E) if j != e for f in SLOT_FEATURES]
                                    for a, e in zip(sc.agents, env.agent_idx)},
        "manoeuvre_names": list(MANOEUVRE_NAMES), "tactical_groups": list(GROUP_NAMES),
        "group_sizes": list(env.layout.group_sizes), "mask_names": mask_names(env.layout),
        "agent_slots": {a: {"enemies": sc.enemy_names[a], "friends": sc.friend_names[a]} for a in sc.agents},
        "sim_config": asdict(sim.cfg),
    }
    if scenario_path:
        recording["scenario_path"] = scenario_path
    recording["features"] = {k: {**v, "shape": list(v["shape"])} for k, v in tactical_features(recording).items()}
    return recording


class TacticalLogWriter:
    """Writes whole episodes of one recording, one after another on one clock."""

    def __init__(self, log: FlightLogWriter, recording: dict, image_every: int = 1, image_size: int = 320) -> None:
        self.log, self.image_every, self.image_size = log, image_every, image_size
        self.scene = recording.get("entities", [])
        self.title = recording.get("scenario", "")
        self.dt = float(recording.get("dt_s", 1.0))
        self.step_ns = round(self.dt * 1e9)
        self.t = 0
        self.open_episode: int | None = None
        self.images = 0

    def write(self, ep: TacticalEpisode) -> None:
        log, t0, n = self.log, self.t, ep.steps
        self.open_episode = ep.index
        log.write_json(TOPIC_EPISODE, t0, ep.start)
        renderer = None if self.image_every == 0 else \
            FrameRenderer(self.image_size, self.scene, self.title, antialias=False)
        events: dict[int, list[dict]] = {}
        for ev in ep.events:
            events.setdefault(ev["step"], []).append(ev)
        for k, frame in enumerate(ep.frames):
            t = t0 + k * self.step_ns
            log.write_json(TOPIC_TACTICAL_ENTITIES, t, frame)
            if self.image_every and (k % self.image_every == 0 or k == n):   # the 3-D view, with the pictures
                pitch = flight_path_angles(ep.frames[k - 1] if k else None, frame,
                                           ep.frames[k + 1] if k + 1 < len(ep.frames) else None, self.dt)
                things, sensors = scene_messages(frame, t, self.scene, pitch)
                log.write_json(TOPIC_SCENE, t, things)
                log.write_json(TOPIC_SCENE_SENSORS, t, sensors)
            for ev in events.get(k, ()):
                log.write_json(TOPIC_TACTICAL_EVENTS, t, ev)
            for agent, observations in ep.observations.items():
                if k >= 1 and k - 1 < len(ep.rewards.get(agent, ())):
                    log.write_json(TOPIC_TACTICAL_REWARD, t, ep.rewards[agent][k - 1])
                log.write_json(TOPIC_TACTICAL_OBSERVATION, t, {"episode": ep.index, "step": k, "agent": agent,
                                                               "values": observations[k],
                                                               "action_mask": ep.masks[agent][k]})
                if k < len(ep.actions.get(agent, ())):
                    log.write_json(TOPIC_ACTION, t, ep.actions[agent][k], schema=ACTION_SCHEMA)
            if renderer is not None:
                image = renderer.render(frame, events.get(k, ()))
                if k % self.image_every == 0 or k == n:
                    log.write_image(t, encode_png(image, 3), topic=TOPIC_TACTICAL_IMAGE, frame_id="map", fmt="png")
                    self.images += 1
        self.t = t0 + n * self.step_ns
        log.write_json(TOPIC_EPISODE, self.t, ep.end or {"episode": ep.index, "event": "end",
                                                         "outcome": "interrupted", "steps": n})
        self.open_episode = None
        self.t += self.step_ns

    def close_cut_episode(self) -> None:
        """After an interruption inside :meth:`write`: end that episode, so readers see where it stops."""
        if self.open_episode is not None:
            self.log.write_json(TOPIC_EPISODE, self.t, {"episode": self.open_episode, "event": "end",
                                                        "outcome": "interrupted"})
            self.open_episode = None


@dataclass
class TacticalRecording:
    path: Path
    episodes: int = 0
    steps: int = 0
    """Scenario steps logged (each has one sample per agent)."""
    samples: int = 0
    """Agent transitions logged: (observation, action, reward, next observation) of one agent."""
    outcomes: Counter = field(default_factory=Counter)
    interrupted: bool = False
    wall_s: float = 0.0

    @property
    def samples_per_s(self) -> float:
        return self.samples / self.wall_s if self.wall_s > 0 else 0.0


def make_env(scenario: str | Path | Scenario, num_envs: int = 1, random_start: bool = False,
             max_steps: int | None = None) -> TacticalVecEnv:
    """The env the tactical recorder flies: ``groups`` layout, no autoreset."""
    if num_envs < 1:
        raise BadArgumentError(f"--num-envs must be at least 1, got {num_envs}")
    if max_steps is not None and max_steps < 1:
        raise BadArgumentError("--max-steps must be at least 1")
    return TacticalVecEnv(scenario, num_envs, layout="groups", random_start=random_start, max_steps=max_steps,
                          autoreset=False)


def record_tactical(scenario: str | Path | Scenario, output: str | Path, episodes: int,
                    pilot: str | TacticalPilot = "rules", seed: int | None = None, random_start: bool = False,
                    num_envs: int = 16, max_steps: int | None = None, image_every: int = 1, image_size: int = 320,
                    progress: bool = True, pilot_name: str | None = None) -> TacticalRecording:
    """Fly ``episodes`` episodes of ``scenario`` (``num_envs`` at a time) and log them to ``output``.

    ``pilot`` flies the agents: ``rules``, ``random`` or a :data:`TacticalPilot`. ``image_every``
    writes the top-down picture and the 3-D scene every that many steps (0: neither, for bulk data). Always
    leaves a finished MCAP.
    """
    if episodes < 1:
        raise BadArgumentError(f"--episodes must be at least 1, got {episodes}")
    if image_every < 0:
        raise BadArgumentError("--image-every must be 0 (no pictures) or more")
    if not 64 <= image_size <= 2048:
        raise BadArgumentError(f"--image-size must be between 64 and 2048, got {image_size}")
    name = pilot_name or (pilot if isinstance(pilot, str) else getattr(pilot, "__name__", "policy"))
    flyer = rules_or_random_pilot(pilot, seed) if isinstance(pilot, str) else pilot
    env = make_env(scenario, min(num_envs, episodes), random_start, max_steps)
    path = None if isinstance(scenario, Scenario) or str(scenario) == env.scenario.name else str(scenario)
    meta = recording_metadata(env, name, seed, random_start, path)
    summary = TacticalRecording(Path(output))
    runner = TacticalRunner(env, flyer, seed)
    start = time.perf_counter()
    with FlightLogWriter(output, meta) as log, StopRequest() as stop, _progress(progress, episodes) as bar:
        writer = TacticalLogWriter(log, meta, image_every, image_size)

        def write(ep: TacticalEpisode) -> None:
            writer.write(ep)
            summary.episodes += 1
            summary.steps += ep.steps
            summary.samples += ep.steps * len(env.agents)
            summary.outcomes[ep.outcome] += 1
            bar(summary, time.perf_counter() - start)

        try:
            for ep in runner.run(episodes, stop):
                write(ep)
            summary.interrupted = stop.requested
        except KeyboardInterrupt:
            summary.interrupted = True
            writer.close_cut_episode()
        if summary.interrupted:
            for ep in runner.running_episodes():
                write(ep)
    summary.wall_s = time.perf_counter() - start
    return summary


class _progress:
    """A rich progress bar over episodes with the sample rate; a no-op when disabled."""

    def __init__(self, enabled: bool, total: int) -> None:
        self.enabled, self.total = enabled, total

    def __enter__(self) -> Callable[[TacticalRecording, float], None]:
        if not self.enabled:
            return lambda summary, elapsed: None
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        self.progress = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                                 TextColumn("{task.fields[rate]}"), TimeRemainingColumn())
        self.progress.__enter__()
        task = self.progress.add_task("recording episodes", total=self.total, rate="")

        def update(summary: TacticalRecording, elapsed: float) -> None:
            rate = summary.samples / elapsed if elapsed > 0 else 0.0
            self.progress.update(task, completed=summary.episodes, rate=f"{rate:,.0f} samples/s")

        return update

    def __exit__(self, *exc: object) -> None:
        if self.enabled:
            self.progress.__exit__(*exc)


# --- reading back ---------------------------------------------------------------------------------------

TACTICAL_TOPICS = (TOPIC_EPISODE, TOPIC_TACTICAL_ENTITIES, TOPIC_TACTICAL_OBSERVATION, TOPIC_ACTION,
                   TOPIC_TACTICAL_REWARD, TOPIC_TACTICAL_EVENTS)


def check_tactical_log(reader: FlightLogReader) -> dict:
    """The recording metadata of a tactical log; a one-line error for any other file."""
    recording = reader.recording()
    if recording.get("source") != "tactical":
        what = f"source {recording['source']!r}" if recording.get("source") else "no mghdata.recording metadata"
        raise BadInputError(f"not a tactical log ({what}); record one with `mghdata record --source tactical`",
                            reader.path)
    return recording


def iter_tactical_episodes(reader: FlightLogReader, topics: Iterable[str] = TACTICAL_TOPICS,
                           episodes: Iterable[int] | None = None) -> Iterator[TacticalEpisode]:
    """Group a tactical log's messages into episodes (streams: one episode in memory at a time).

    ``topics`` limits what is gathered; ``episodes`` which episodes (the others are not decoded).
    """
    wanted = None if episodes is None else set(episodes)
    current: TacticalEpisode | None = None
    for msg in reader.messages(set(topics) | {TOPIC_EPISODE}):
        if msg.topic == TOPIC_EPISODE:
            body = msg.json()
            if body["event"] == "start":
                current = TacticalEpisode(body["episode"], body) if wanted is None or body["episode"] in wanted \
                    else None
            elif current is not None:
                current.end = body
                yield current
                current = None
            continue
        if current is None:
            continue
        body = msg.json()
        if body.get("episode") != current.index:
            continue
        if msg.topic == TOPIC_TACTICAL_ENTITIES:
            current.frames.append(body)
        elif msg.topic == TOPIC_TACTICAL_OBSERVATION:
            current.observations.setdefault(body["agent"], []).append(body["values"])
            current.masks.setdefault(body["agent"], []).append(body["action_mask"])
        elif msg.topic == TOPIC_ACTION and msg.schema_name == ACTION_SCHEMA:
            current.actions.setdefault(body["agent"], []).append(body)
        elif msg.topic == TOPIC_TACTICAL_REWARD:
            current.rewards.setdefault(body["agent"], []).append(body)
        elif msg.topic == TOPIC_TACTICAL_EVENTS:
            current.events.append(body)
    if current is not None:   # the log ends inside an episode
        yield current


def read_tactical_episode(path: str | Path, episode: int) -> tuple[TacticalEpisode, dict]:
    """One episode of a tactical log (and the log's recording metadata)."""
    reader = FlightLogReader(path)
    recording = check_tactical_log(reader)
    for ep in iter_tactical_episodes(reader, (TOPIC_TACTICAL_ENTITIES, TOPIC_TACTICAL_EVENTS), episodes=[episode]):
        return ep, recording
    seen = [ep.index for ep in iter_tactical_episodes(reader, ())]
    have = f"episodes {min(seen)}..{max(seen)}" if seen else "no episodes"
    raise BadArgumentError(f"{reader.path}: no episode {episode} (the log has {have})")
