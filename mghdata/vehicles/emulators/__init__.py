"""Emulators: real vehicles' wire protocols on loopback, backed by the simulator, for tests and dry runs."""

from mghdata.vehicles.emulators.mavlink import MavlinkEmulator, MavlinkEmulatorConfig

__all__ = ["MavlinkEmulator", "MavlinkEmulatorConfig"]
