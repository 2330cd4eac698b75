"""A coverage step as Foxglove 3D-panel entities on ``/scene``, in the ``arena`` frame (metres, x east, y north,
z up; the origin at cell (0, 0)): the arena floor, each UAV base station as a box at its height with a line down
to the ground and its name, each user as a ball, green when served and red in outage (SINR at or below the
outage threshold). Every message is the whole scene of its step (see :mod:`mghdata.log.foxglove`).
"""

from __future__ import annotations

from collections.abc import Sequence

from mghdata.coverage.sim import CoverageConfig
from mghdata.log import foxglove as fx

FRAME = "arena"
UAV_RGB = (0.16, 0.37, 0.84)
SERVED_RGB = (0.15, 0.65, 0.3)
OUTAGE_RGB = (0.85, 0.2, 0.15)


def scene_message(cfg: CoverageConfig, uav_cells: Sequence[Sequence[float]], user_cells: Sequence[Sequence[float]],
                  sinr_db: Sequence[float], t_ns: int) -> dict:
    """The ``/scene`` body of one step (cells as in ``/coverage/state``)."""
    cell, side, height = cfg.cell_size_m, cfg.grid_size * cfg.cell_size_m, cfg.uav_height_m
    box = max(cell * 1.6, 4.0)
    floor = fx.entity(t_ns, "arena", FRAME, {"side_m": side, "cell_m": cell},
                      cubes=[{"pose": fx.pose(side / 2, side / 2, -0.25), "size": fx.vector(side, side, 0.5),
                              "color": fx.rgba(0.85, 0.84, 0.8, 0.5)}])
    things = [floor]
    for i, (cx, cy) in enumerate(uav_cells):
        x, y = cx * cell, cy * cell
        colour = fx.rgba(*UAV_RGB)
        things.append(fx.entity(
            t_ns, f"uav{i}", FRAME, {"cell": f"{cx:g},{cy:g}"},
            cubes=[{"pose": fx.pose(x, y, height), "size": fx.vector(box, box, box / 3), "color": colour}],
            lines=[fx.segments([(x, y, height), (x, y, 0.0)], fx.rgba(*UAV_RGB, 0.4), 1.0)],
            texts=[fx.text(x, y, height + box, f"uav{i}", colour)]))
    balls = []
    for (cx, cy), sinr in zip(user_cells, sinr_db):
        rgb = OUTAGE_RGB if sinr <= cfg.outage_sinr_db else SERVED_RGB
        balls.append({"pose": fx.pose(cx * cell, cy * cell, box / 4), "size": fx.vector(box / 2, box / 2, box / 2),
                      "color": fx.rgba(*rgb)})
    outages = sum(1 for s in sinr_db if s <= cfg.outage_sinr_db)
    things.append(fx.entity(t_ns, "users", FRAME, {"users": len(balls), "outages": outages}, spheres=balls))
    return fx.scene_update(t_ns, things)
