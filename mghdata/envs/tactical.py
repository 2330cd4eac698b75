"""PettingZoo tactical env (paper ``001_…``): ``from mghdata.envs import tactical; tactical.parallel_env(...)``."""

from mghdata.tactical.pettingzoo_env import TacticalParallelEnv, parallel_env

__all__ = ["TacticalParallelEnv", "parallel_env"]
