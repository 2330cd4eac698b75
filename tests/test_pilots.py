"""Pilots: the keyboard pilot reads real key presses from a file descriptor."""

from __future__ import annotations

import os
import time

import numpy as np
import pytest

from mghdata.errors import BadArgumentError
from mghdata.quadroom.pilots import KeyboardPilot, make_pilot
from mghdata.vehicles.base import Observation

OBS = Observation(0, [], np.zeros(6, np.float32))


def test_keyboard_pilot_holds_a_pressed_stick_then_releases() -> None:
    read, write = os.pipe()
    pilot = KeyboardPilot(fd=read, level=0.5, hold=0.2)
    try:
        assert np.array_equal(pilot.act(OBS), np.zeros(4))
        os.write(write, b"wd")
        action = pilot.act(OBS)
        assert action[1] == 0.5 and action[0] == 0.5  # forward and right
        os.write(write, b"f")
        assert pilot.act(OBS)[2] == -0.5  # down, while forward still held
        time.sleep(0.25)
        assert np.array_equal(pilot.act(OBS), np.zeros(4))
        os.write(write, b"q ")
        assert np.array_equal(pilot.act(OBS), np.zeros(4))  # space cancels everything
    finally:
        pilot.close()
        os.close(read)
        os.close(write)


def test_unknown_pilot_is_a_user_error() -> None:
    with pytest.raises(BadArgumentError, match="unknown pilot"):
        make_pilot("autopilot")
