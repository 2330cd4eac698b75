"""The QuadRoom task (paper ``000_…``): a room with a target marker, the quadcopter's physics and camera, the
goal-conditioned gymnasium env, the pilots that fly it and the held-out evaluation protocol."""
