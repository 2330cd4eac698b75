"""LeRobot datasets: the folder reader (codebase v2.x and v3.0), the MCAP <-> LeRobot bridge and the transitions
every train stage loads."""
