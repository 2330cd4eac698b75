"""Build the vehicle a recording flies, by source name: the simulator, or a real one behind the safety guard."""

from __future__ import annotations

from dataclasses import replace

from mghdata.errors import BadArgumentError
from mghdata.vehicles.base import Vehicle

SOURCES = ("sim", "tello", "mavlink")


def make_vehicle(source: str, *, camera_size: tuple[int, int] = (320, 240), camera_fps: float = 15.0,
                 wind: float = 0.0, gust: float = 0.0, realtime: bool = False, tello_host: str = "192.168.10.1",
                 mavlink_url: str = "tcp:127.0.0.1:5760", camera: str = "render") -> Vehicle:
    """``sim`` (the QuadRoom quadcopter: camera, wind; ``realtime`` paces it to the clock for a person),
    ``tello`` (over its SDK at ``tello_host``) or ``mavlink`` (an autopilot at ``mavlink_url``, its camera
    rendered or streamed); the real ones wrapped in :func:`~mghdata.vehicles.guard.guarded`."""
    if source == "tello":
        from mghdata.vehicles.guard import guarded
        from mghdata.vehicles.tello import TelloConfig, TelloVehicle

        return guarded(TelloVehicle(TelloConfig(host=tello_host)))
    if source == "mavlink":
        from mghdata.vehicles.guard import guarded
        from mghdata.vehicles.mavlink import MavlinkConfig, MavlinkVehicle

        return guarded(MavlinkVehicle(MavlinkConfig(url=mavlink_url, camera=camera, camera_size=camera_size,
                                                    camera_fps=camera_fps)))
    if source != "sim":
        raise BadArgumentError(f"--source {source!r}: vehicles are {', '.join(SOURCES)}")
    from mghdata.quadroom.quad import QuadSpec
    from mghdata.quadroom.room import CameraSpec
    from mghdata.vehicles.sim import SimConfig, SimQuad

    try:
        config = SimConfig(quad=replace(QuadSpec(), wind_speed=wind, wind_gust=gust), camera=CameraSpec(*camera_size),
                           camera_fps=camera_fps, realtime=realtime)
    except ValueError as exc:
        raise BadArgumentError(str(exc)) from None
    return SimQuad(config)
