"""Shared fixtures: a small simulated flight log and its LeRobot dataset, made once per session."""

from __future__ import annotations

import os
import signal
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import pytest

if TYPE_CHECKING:
    from selenium.webdriver.remote.webdriver import WebDriver

# Hugging Face must never reach the network, and its caches stay out of the home folder.
os.environ["HF_HUB_OFFLINE"] = "1"
os.environ.setdefault("HF_HOME", tempfile.mkdtemp(prefix="mghdata-hf-"))
cv2.setNumThreads(1)
if os.environ.get("PYTEST_XDIST_WORKER"):
    # Two test workers on two cores: one thread each (and in the processes they start), or the torch tests'
    # thread pools fight over the cores and the suite is no faster than one worker.
    os.environ["OMP_NUM_THREADS"] = os.environ["MKL_NUM_THREADS"] = "1"
    import torch

    torch.set_num_threads(1)

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


@pytest.fixture(autouse=True)
def ctrl_c_raises() -> Iterator[None]:
    """Tests send SIGINT as a person's Ctrl-C; where the runner was started in the background by a shell
    without job control, SIGINT is ignored (and so in every child), so give it Python's handler back."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


def shared_data(*parts: str) -> Path:
    """A third-party sample file; skips (with the reason) where shared/ is not beside the checkout."""
    path = SHARED_DATA.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"third-party sample {path} is not present")
    return path


@pytest.fixture(scope="session")
def sim_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Eight expert episodes at 160x120, 10 fps camera (two frames per control tick)."""
    from mghdata.quadroom.pilots import ExpertPilot
    from mghdata.quadroom.room import CameraSpec
    from mghdata.recorder import RecordBudget, record
    from mghdata.vehicles.sim import SimConfig, SimQuad

    path = tmp_path_factory.mktemp("logs") / "room.mcap"
    vehicle = SimQuad(SimConfig(camera=CameraSpec(160, 120), camera_fps=10.0))
    record(vehicle, ExpertPilot(), path, RecordBudget(episodes=8), seed=5, progress=False)
    return path


@pytest.fixture(scope="session")
def quad_dataset(sim_log: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    from mghdata.lerobot.bridge import mcap_to_lerobot

    out = tmp_path_factory.mktemp("datasets") / "room"
    mcap_to_lerobot(sim_log, out, image_size=32, progress=False)
    return out


@pytest.fixture(scope="session")
def gan_run(quad_dataset: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small world model of ``quad_dataset`` (12 epochs)."""
    from eval.world_model import score_run
    from train.gan import GanConfig, train

    out = tmp_path_factory.mktemp("runs") / "gan"
    run = train(GanConfig(dataset=str(quad_dataset), output=str(out), epochs=12, batch_size=16, width=16,
                          eval_pairs=32, seed=0), progress=False)
    score_run(run)
    return run


@pytest.fixture(scope="session")
def cgf_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """40 a2g-3v2 engagements of the rule-based F-16 from random starts, as the BC view (LeRobot)."""
    from mghdata.lerobot.bridge import tactical_to_lerobot
    from mghdata.tactical.log import record_tactical

    log = tmp_path_factory.mktemp("logs") / "cgf-a2g.mcap"
    record_tactical("a2g-3v2", log, 40, "rules", seed=11, random_start=True, num_envs=20, image_every=0,
                    progress=False)
    out = tmp_path_factory.mktemp("datasets") / "cgf-a2g"
    tactical_to_lerobot(log, out, progress=False)
    return out


@pytest.fixture(scope="session")
def browser() -> Iterator[WebDriver]:
    """One headless Chromium (Selenium WebDriver) for the session's page checks; skips, saying what to install,
    where Chromium, chromedriver or selenium is missing (``make test`` installs them when run as root)."""
    from browser import missing_reason, start_browser

    reason = missing_reason()
    if reason:
        pytest.skip(reason)
    driver = start_browser()
    yield driver
    driver.quit()
