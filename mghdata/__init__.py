"""mghdata: offline-data-first toolkit for drone and air-combat reinforcement learning."""

import gymnasium as _gym

__version__ = "0.1.0"

if "mghdata/QuadRoom-v0" not in _gym.registry:
    _gym.register(id="mghdata/QuadRoom-v0", entry_point="mghdata.quadroom.env:QuadRoomEnv")
if "mghdata/Coverage-v0" not in _gym.registry:
    _gym.register(id="mghdata/Coverage-v0", entry_point="mghdata.coverage.env:CoverageEnv")
