"""Tactical air combat in the spirit of HAVELSAN's FIVE (paper ``001_…``): simulator, scenarios, rules, envs.

- :mod:`~mghdata.tactical.scenario` — scenarios and the platform/weapon catalogue, as YAML data;
- :mod:`~mghdata.tactical.sim` — the numpy simulator, vectorised over many copies of a scenario;
- :mod:`~mghdata.tactical.actions` — the action groups of §4 and their two encodings;
- :mod:`~mghdata.tactical.observe` — what an entity knows, and the observation / global-state vectors;
- :mod:`~mghdata.tactical.behaviours` — rule-based behaviours and how to load one by name;
- :mod:`~mghdata.tactical.vec_env` — rewards and done of §5.2–5.3 over a batch of scenarios;
- :mod:`~mghdata.tactical.pettingzoo_env` — one scenario as a PettingZoo ``ParallelEnv``.
"""

from mghdata.tactical.behaviours import Behaviour, Command, load_behaviour
from mghdata.tactical.pettingzoo_env import TacticalParallelEnv, parallel_env
from mghdata.tactical.scenario import Scenario, builtin_scenarios, load_scenario
from mghdata.tactical.sim import SimConfig, TacticalSim
from mghdata.tactical.vec_env import TacticalVecEnv, done_flags, first_episodes, hit_rewards

__all__ = ["Behaviour", "Command", "Scenario", "SimConfig", "TacticalParallelEnv", "TacticalSim", "TacticalVecEnv",
           "builtin_scenarios", "done_flags", "first_episodes", "hit_rewards", "load_behaviour", "load_scenario",
           "parallel_env"]
