"""The tactical simulator as a PettingZoo ``ParallelEnv`` (one scenario; see ``vec_env`` for many).

    from mghdata import tactical
    env = tactical.parallel_env(scenario="a2a-3v3")
    obs, infos = env.reset(seed=0)
    while env.agents:
        actions = {a: env.action_space(a).sample(mask=obs[a]["action_mask"]) for a in env.agents}
        obs, rewards, terminations, truncations, infos = env.step(actions)

Agents: the scenario's intelligent entities (``F-16_01``, ``F-16_02``). Each sees only its own
sensors and datalink: ``obs[agent] = {"observation": Box(D,), "action_mask": Box(0, 1, (n,), int8)}``
(features named by :meth:`TacticalParallelEnv.observation_names`); ``state()`` is the true global
state for a centralised critic. Actions: ``{"manoeuvre": Box(-1, 1, (3,)), "tactical": ...}`` with
``tactical`` one ``Discrete(n)`` action (``layout="single"``, hybrid PPO) or one action per group,
``MultiDiscrete([8, 1 + 3 nE, 1 + nF])`` (``layout="groups"``, four-worker PPO); see
:mod:`mghdata.tactical.actions`. Rewards and done are paper §5.2–5.3 (:mod:`mghdata.tactical.vec_env`):
every agent terminates together when an intelligent entity or all enemies are destroyed, and is
truncated after 250 steps. ``infos[agent]`` holds its own-hit and enemy-hit parts of the reward.
``render_mode="rgb_array"``: :meth:`render` returns the top-down picture of the logs' image topic
(:mod:`mghdata.tactical.render`), 480x480 RGB, with the step's events.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from mghdata.errors import BadArgumentError
from mghdata.tactical.actions import HybridActionSpace
from mghdata.tactical.observe import observation_names
from mghdata.tactical.scenario import BehaviourSpec, Scenario
from mghdata.tactical.sim import SimConfig
from mghdata.tactical.vec_env import TacticalVecEnv

if TYPE_CHECKING:
    from mghdata.tactical.log import TacticalScene


class TacticalParallelEnv(ParallelEnv):
    metadata = {"name": "mghdata_tactical_v0", "render_modes": ["rgb_array"], "render_fps": 10,
                "is_parallelizable": True}

    def __init__(self, scenario: str | Scenario = "a2a-3v3", *, layout: str = "single", random_start: bool = False,
                 behaviours: dict[str, str | BehaviourSpec] | None = None, enemy_hit_credit: str = "paper",
                 max_steps: int | None = None, config: SimConfig | None = None, render_mode: str | None = None) -> None:
        self.vec = TacticalVecEnv(scenario, 1, layout=layout, random_start=random_start, behaviours=behaviours,
                                  enemy_hit_credit=enemy_hit_credit, max_steps=max_steps, config=config,
                                  autoreset=False)
        self.scenario = self.vec.scenario
        if render_mode not in (None, "rgb_array"):
            raise BadArgumentError(f"render_mode must be None or 'rgb_array', not {render_mode!r}")
        self.render_mode = render_mode
        self._renderer = self._scene = None
        self._events: list[dict] = []
        self.possible_agents = list(self.vec.agents)
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        n_mask = self.vec.layout.mask_size(layout)
        self._observation_space = spaces.Dict({
            "observation": spaces.Box(-np.inf, np.inf, (self.vec.obs_size,), np.float32),
            "action_mask": spaces.Box(0, 1, (n_mask,), np.int8),
        })
        self._action_spaces = {a: HybridActionSpace(self.vec.layout, layout) for a in self.possible_agents}
        self.state_space = spaces.Box(-np.inf, np.inf, (self.vec.state_size,), np.float32)
        self._obs = self._mask = None

    def observation_space(self, agent: str) -> spaces.Space:
        return self._observation_space

    def action_space(self, agent: str) -> spaces.Space:
        return self._action_spaces[agent]

    def observation_names(self, agent: str) -> list[str]:
        return observation_names(self.vec.sim, int(self.vec.agent_idx[self._index[agent]]))

    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        self._obs, self._mask, _ = self.vec.reset(seed=seed)
        self.agents = list(self.possible_agents)
        self._renderer, self._events = None, []
        return self._observations(), {a: {} for a in self.agents}

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        """Agents missing from ``actions`` do nothing this step (no manoeuvre change, no tactical action)."""
        n = len(self.possible_agents)
        manoeuvre = np.zeros((1, n, 3))
        tactical = np.zeros((1, n) if self.vec.layout_kind == "single" else (1, n, 3), dtype=np.int64)
        for agent, action in actions.items():
            i = self._index[agent]
            manoeuvre[0, i] = np.asarray(action["manoeuvre"], dtype=float).reshape(3)
            tactical[0, i] = np.asarray(action["tactical"], dtype=np.int64)
        alive0 = self.vec.sim.alive.copy()
        self._obs, self._mask, reward, terminated, truncated, info = self.vec.step(manoeuvre, tactical)
        if self.render_mode is not None:
            self._events = self._render_scene().step_events(info["events"], alive0 & ~self.vec.sim.alive,
                                                            self.vec.sim.damage).get(0, [])
        agents = self.agents
        observations = self._observations()
        rewards = {a: float(reward[0, self._index[a]]) for a in agents}
        terminations = {a: bool(terminated[0]) for a in agents}
        truncations = {a: bool(truncated[0]) for a in agents}
        infos = {a: {"own_hit": float(info["own_hit"][0, self._index[a]]),
                     "enemy_hit": float(info["enemy_hit"][0, self._index[a]])} for a in agents}
        if terminated[0] or truncated[0]:
            for a in agents:
                infos[a]["outcome"] = str(info["outcome"][0])
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        return self.vec.state()[0]

    def rule_actions(self) -> dict[str, dict[str, np.ndarray]]:
        """The rule-based expert's action for every live agent now (for imitation data and baselines)."""
        manoeuvre, tactical = self.vec.rule_actions()
        return {a: {"manoeuvre": manoeuvre[0, self._index[a]].astype(np.float32),
                    "tactical": np.asarray(tactical[0, self._index[a]])} for a in self.agents}

    def render(self) -> np.ndarray | None:
        """The top-down picture now (``render_mode="rgb_array"``), else None."""
        if self.render_mode is None:
            return None
        from mghdata.tactical.log import StateSnapshot
        from mghdata.tactical.render import FrameRenderer

        scene, t = self._render_scene(), int(self.vec.sim.t[0])
        if self._renderer is None:
            self._renderer = FrameRenderer(480, [{"name": n, "radar_range_m": float(r), "radar_half_fov_rad": float(h)}
                                                 for n, r, h in zip(scene.names, self.vec.sim.radar_range,
                                                                    self.vec.sim.radar_half)], self.scenario.name)
        frame = scene.entities_body(StateSnapshot.take(self.vec, self._obs, self._mask), 0, 0, t)
        return self._renderer.render(frame, [{**e, "step": t, "time_s": t * scene.dt} for e in self._events])

    def _render_scene(self) -> TacticalScene:
        if self._scene is None:
            from mghdata.tactical.log import TacticalScene

            self._scene = TacticalScene(self.vec)
        return self._scene

    def close(self) -> None:
        pass

    def _observations(self) -> dict[str, dict[str, np.ndarray]]:
        return {a: {"observation": self._obs[0, self._index[a]], "action_mask": self._mask[0, self._index[a]]}
                for a in self.agents}


def parallel_env(scenario: str | Scenario = "a2a-3v3", **kwargs: Any) -> TacticalParallelEnv:
    """``TacticalParallelEnv(scenario, **kwargs)``: the PettingZoo entry point."""
    return TacticalParallelEnv(scenario, **kwargs)
