"""Many copies of a tactical scenario as one batched multi-agent env: rewards and done of paper §5.2–5.3.

The agents are the scenario's intelligent entities (the F-16s); every other entity is flown by its
rule-based behaviour. Arrays are (B, A, ...) for B scenarios and A agents. With ``autoreset`` (the
default) a finished scenario starts again inside the same ``step``: the returned observation is
the new episode's first, and ``info`` carries the finished episode's totals where
``info["episode_done"]`` is true (the Stable-Baselines3 vector-env convention), and the finished
episodes' last observation, mask and global state in ``final_observation`` / ``final_mask`` /
``final_state`` (for bootstrapping a value at the horizon).

Rewards, per agent and step (:func:`hit_rewards`):

- own hit: -500 for the agent's total destruction, linear in damage levels (-500/3 a level);
- enemy hit: +200 per enemy destroyed, linear in damage levels (+200/3 a level). With
  ``enemy_hit_credit="paper"`` every agent is credited with every enemy hit an agent scores,
  except on the step that ends the episode, when only the shooter is: the episode is over before
  the others collect (§5.3). That is how the paper's maxima arise: 3 x 200 = 600 with one agent,
  2 x 2 x 200 + 200 = 1000 with two, when every kill is one hit. With damage spread over several
  hits the same rule lets two agents exceed 1000: the levels a last enemy took before the final step
  were credited to both (the bound is 1200 - 200/3 x the levels dealt on the final step, so 1133 at
  most). ``"shooter"`` credits only the shooter (at most 600 for any team).

Done (:func:`done_flags`): terminated when any intelligent entity is destroyed or every enemy is;
truncated after ``max_steps`` (250) steps.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from mghdata.errors import BadArgumentError
from mghdata.tactical import actions as A
from mghdata.tactical.behaviours import Behaviour, Command, load_behaviour
from mghdata.tactical.observe import global_state, local_observation, observation_size, perceive, state_size
from mghdata.tactical.scenario import BehaviourSpec, Scenario, load_scenario
from mghdata.tactical.sim import SimConfig, TacticalSim

OWN_HIT_DESTROYED = -500.0
"""Paper §5.3: punishment for the total destruction of an intelligent entity."""
ENEMY_HIT_DESTROYED = 200.0
"""Paper §5.3: reward for the total destruction of an enemy entity."""
DAMAGE_LEVELS = 3
"""Paper §5.3: damage scale 0-3, 3 = total destruction; rewards are linear in it."""
CREDITS = ("paper", "shooter")


def hit_rewards(own_damage: np.ndarray, inflicted: np.ndarray, terminal: np.ndarray,
                credit: str = "paper") -> tuple[np.ndarray, np.ndarray]:
    """Own-hit and enemy-hit rewards (B, A) from damage levels taken and inflicted on enemies (B, A).

    ``terminal`` (B,) marks the step that ends the episode (see the module docstring for ``credit``).
    """
    own = OWN_HIT_DESTROYED / DAMAGE_LEVELS * np.asarray(own_damage, dtype=float) + 0.0   # no -0.0
    inflicted = np.asarray(inflicted, dtype=float)
    if credit == "paper":
        team = inflicted.sum(-1, keepdims=True) * np.ones_like(inflicted)
        inflicted = np.where(np.asarray(terminal)[:, None], inflicted, team)
    elif credit != "shooter":
        raise BadArgumentError(f"enemy_hit_credit must be one of {CREDITS}, not {credit!r}")
    return own, ENEMY_HIT_DESTROYED / DAMAGE_LEVELS * inflicted


def done_flags(alive: np.ndarray, intelligent: np.ndarray, enemies: np.ndarray, t: np.ndarray,
               max_steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Terminated / truncated (B,): an intelligent entity destroyed or all enemies destroyed; else the horizon."""
    terminated = (~alive[:, intelligent]).any(-1) | (~alive[:, enemies]).all(-1)
    return terminated, ~terminated & (t >= max_steps)


class TacticalVecEnv:
    def __init__(self, scenario: str | Scenario = "a2a-3v3", num_envs: int = 1, *, layout: str = "single",
                 random_start: bool = False, behaviours: dict[str, str | BehaviourSpec] | None = None,
                 enemy_hit_credit: str = "paper", max_steps: int | None = None, config: SimConfig | None = None,
                 autoreset: bool = True) -> None:
        if layout not in A.LAYOUTS:
            raise BadArgumentError(f"layout must be one of {A.LAYOUTS}, not {layout!r}")
        if enemy_hit_credit not in CREDITS:
            raise BadArgumentError(f"enemy_hit_credit must be one of {CREDITS}, not {enemy_hit_credit!r}")
        sc = load_scenario(scenario)
        if max_steps is not None:
            sc = replace(sc, max_steps=int(max_steps))
        overrides = dict(behaviours or {})
        unknown = sorted(set(overrides) - set(sc.names))
        if unknown:
            raise BadArgumentError(f"behaviours for unknown entities {unknown}; the scenario has {sc.names}")
        self.scenario, self.layout_kind, self.credit, self.autoreset = sc, layout, enemy_hit_credit, autoreset
        self.sim = sim = TacticalSim(sc, num_envs, config, random_start)
        self.num_envs = num_envs
        self.agent_idx = np.nonzero(sim.intelligent)[0]
        self.agents = [sim.names[i] for i in self.agent_idx]
        if len({int(sim.side[i]) for i in self.agent_idx}) != 1:
            raise BadArgumentError("all intelligent entities must be on one side")
        self.enemy_idx = np.nonzero(sim.side != sim.side[self.agent_idx[0]])[0]
        n_enemies = int((sim.enemies[self.agent_idx] >= 0).sum(1).max())
        n_friends = int((sim.friends[self.agent_idx] >= 0).sum(1).max())
        self.layout = A.TacticalLayout(n_enemies, n_friends)
        self.obs_size, self.state_size = observation_size(sim.E), state_size(sim)
        # One behaviour instance per distinct spec, driving all its entities together.
        self._groups: list[tuple[Behaviour, np.ndarray]] = []
        self._experts: list[tuple[Behaviour, np.ndarray, np.ndarray]] = []
        specs: dict[tuple, tuple[BehaviourSpec, list[int]]] = {}
        for e, ent in enumerate(sc.entities):
            spec = overrides.get(ent.name, ent.behaviour)
            spec = BehaviourSpec(spec) if isinstance(spec, str) else spec
            specs.setdefault((spec.name, repr(sorted(spec.params.items())), ent.intelligent), (spec, []))[1].append(e)
        for (_, _, intelligent), (spec, ents) in specs.items():
            behaviour, idx = load_behaviour(spec), np.array(ents)
            if intelligent:
                self._experts.append((behaviour, idx, np.searchsorted(self.agent_idx, idx)))
            else:
                self._groups.append((behaviour, idx))
        self._rng = np.random.default_rng()
        self._ep_own = np.zeros((num_envs, len(self.agents)))
        self._ep_enemy = np.zeros((num_envs, len(self.agents)))

    # --- gym-like interface ---------------------------------------------------------------------------

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self.sim.reset(self._rng)
        self._reset_behaviours(np.ones(self.num_envs, dtype=bool))
        self._ep_own[:] = 0.0
        self._ep_enemy[:] = 0.0
        obs, mask = self.observe()
        return obs, mask, {}

    def reset_where(self, which: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Start scenarios ``which`` (B,) again, the others untouched (what autoreset does); observations and masks."""
        which = np.asarray(which, dtype=bool)
        self.sim.reset(which=which)
        self._reset_behaviours(which)
        self._ep_own[which] = 0.0
        self._ep_enemy[which] = 0.0
        return self.observe()

    def observe(self) -> tuple[np.ndarray, np.ndarray]:
        """Agents' observations (B, A, D) float32 and tactical masks (B, A, n) int8, from their perceptions."""
        view = perceive(self.sim, self.agent_idx)
        nE, nF = self.layout.n_enemies, self.layout.n_friends
        mask = self.layout.flat_mask(view.self_mask, view.fire_mask[:, :, :nE], view.message_mask[:, :, :nF],
                                     self.layout_kind)
        return local_observation(view), mask

    def state(self) -> np.ndarray:
        return global_state(self.sim)

    def step(self, manoeuvre: np.ndarray, tactical: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                                         np.ndarray, np.ndarray, dict[str, Any]]:
        """Agents' manoeuvres (B, A, 3) and tactical actions ((B, A) ``single`` or (B, A, 3) ``groups``)."""
        sim, B = self.sim, self.num_envs
        tactical = np.asarray(tactical, dtype=np.int64)
        groups = self.layout.single_to_groups(tactical) if self.layout_kind == "single" else tactical
        man = np.zeros((B, sim.E, 3))
        ids = np.zeros((B, sim.E, 3), dtype=np.int64)
        man[:, self.agent_idx] = np.asarray(manoeuvre, dtype=float).reshape(B, len(self.agents), 3)
        ids[:, self.agent_idx] = groups.reshape(B, len(self.agents), 3)
        for behaviour, idx in self._groups:
            cmd = behaviour.act(perceive(sim, idx))
            man[:, idx], ids[:, idx] = cmd.manoeuvre, cmd.groups
        result = sim.step(man, ids[..., 0], ids[..., 1], ids[..., 2])
        terminated, truncated = done_flags(sim.alive, sim.intelligent, self.enemy_idx, sim.t, self.scenario.max_steps)
        inflicted = result.inflicted[:, self.agent_idx][:, :, self.enemy_idx].sum(-1)
        own, enemy = hit_rewards(result.damage_delta[:, self.agent_idx], inflicted, terminated, self.credit)
        self._ep_own += own
        self._ep_enemy += enemy
        info = {"own_hit": own, "enemy_hit": enemy, "inflicted": inflicted, "events": result.events,
                "damage": sim.damage.copy()}
        done = terminated | truncated
        if done.any():
            info.update(self._episode_info(done, terminated))
        if self.autoreset and done.any():
            info["final_observation"], info["final_mask"] = self.observe()
            info["final_state"] = self.state()
            self.reset_where(done)
        obs, mask = self.observe()
        return obs, mask, own + enemy, terminated, truncated, info

    def _episode_info(self, done: np.ndarray, terminated: np.ndarray) -> dict[str, Any]:
        sim = self.sim
        enemies_destroyed = (~sim.alive[:, self.enemy_idx]).sum(-1)
        agents_destroyed = (~sim.alive[:, self.agent_idx]).sum(-1)
        all_enemies, agent_lost = enemies_destroyed == len(self.enemy_idx), agents_destroyed > 0
        outcome = np.select([all_enemies & ~agent_lost, all_enemies & agent_lost, agent_lost],
                            ["win", "draw", "loss"], "timeout")
        return {"episode_done": done, "episode_own_hit": self._ep_own.copy(),
                "episode_enemy_hit": self._ep_enemy.copy(), "episode_length": sim.t.copy(),
                "enemies_destroyed": enemies_destroyed, "agents_destroyed": agents_destroyed, "outcome": outcome,
                "enemies_alive": sim.alive[:, self.enemy_idx].copy()}

    def _reset_behaviours(self, which: np.ndarray) -> None:
        for behaviour, idx in self._groups:
            behaviour.reset(perceive(self.sim, idx), which)
        for behaviour, idx, _ in self._experts:
            behaviour.reset(perceive(self.sim, idx), which)

    # --- baselines ------------------------------------------------------------------------------------

    def rule_actions(self) -> tuple[np.ndarray, np.ndarray]:
        """What the scenario's rule-based expert (F16Rules) would do now, in this env's layout."""
        B, n = self.num_envs, len(self.agents)
        cmd = Command.idle(B, n)
        for behaviour, idx, pos in self._experts:
            c = behaviour.act(perceive(self.sim, idx))
            cmd.manoeuvre[:, pos], cmd.self_action[:, pos], cmd.fire[:, pos], cmd.message[:, pos] = (
                c.manoeuvre, c.self_action, c.fire, c.message)
        tactical = cmd.groups
        if self.layout_kind == "single":
            tactical = self.layout.groups_to_single(tactical)
        return cmd.manoeuvre, tactical

    def random_actions(self, rng: np.random.Generator, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Uniform manoeuvres and a uniformly chosen valid tactical action (per group for ``groups``)."""
        B, n = self.num_envs, len(self.agents)
        manoeuvre = rng.uniform(-1.0, 1.0, (B, n, 3))
        if self.layout_kind == "single":
            return manoeuvre, np.where(mask > 0, rng.random(mask.shape), -1.0).argmax(-1)
        parts = self.layout.split_mask(mask)
        return manoeuvre, np.stack([np.where(p > 0, rng.random(p.shape), -1.0).argmax(-1) for p in parts], -1)


Policy = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


def first_episodes(env: TacticalVecEnv, policy: str | Policy = "rules", seed: int = 0) -> dict[str, np.ndarray]:
    """Play every scenario of the batch to the end of its first episode; per-episode results (B,).

    ``policy`` flies the agents: ``"rules"`` (the scenario's expert, F16Rules), ``"random"``, or a
    callable ``(obs, mask) -> (manoeuvre, tactical)``. The env must auto-reset (the default).
    """
    obs, mask, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed + 1)
    B = env.num_envs
    done = np.zeros(B, dtype=bool)
    out = {"enemy_hit": np.zeros(B), "own_hit": np.zeros(B), "length": np.zeros(B, dtype=np.int64),
           "enemies_destroyed": np.zeros(B, dtype=np.int64), "agents_destroyed": np.zeros(B, dtype=np.int64),
           "outcome": np.full(B, "", dtype=object), "enemies_alive": np.zeros((B, len(env.enemy_idx)), dtype=bool)}
    while not done.all():
        if policy == "rules":
            action = env.rule_actions()
        elif policy == "random":
            action = env.random_actions(rng, mask)
        else:
            action = policy(obs, mask)
        obs, mask, _, _, _, info = env.step(*action)
        if "episode_done" in info:
            new = info["episode_done"] & ~done
            out["enemy_hit"][new] = info["episode_enemy_hit"][new].sum(-1)
            out["own_hit"][new] = info["episode_own_hit"][new].sum(-1)
            out["length"][new] = info["episode_length"][new]
            for key in ("enemies_destroyed", "agents_destroyed", "outcome", "enemies_alive"):
                out[key][new] = info[key][new]
            done |= info["episode_done"]
    return out
