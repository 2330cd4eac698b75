"""Emulators: real vehicles' wire protocols on loopback, backed by the simulator, for tests and dry runs."""
