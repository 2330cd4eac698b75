"""Every report kind and the tactical replay, opened in headless Chromium: no console error, every image loads,
and the page fits a 1,400 px window. Each report is a small real one made by the project's own functions; the
screenshots stay in its folder (``screenshots/1400.png``, ``screenshots/1024.png``) for a person to look at.

Chromium is Debian's (``make test`` installs it as root); elsewhere the ``browser`` fixture skips with the reason.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import pytest
from browser import PageCheck, check_page, inspect

if TYPE_CHECKING:
    from selenium.webdriver.remote.webdriver import WebDriver

WIDE, NARROW = 1400, 1024
MGH_TINY = {"pretrain_updates": 10, "updates_per_episode": 5, "encoder_epochs": 1, "model_rollouts": 4, "horizon": 2,
            "gan_batch": 8, "eval_every": 30, "eval_episodes": 2, "max_steps": 30, "batch_size": 32,
            "hidden": (32, 32), "threads": 1}
"""``train ddpg`` settings that fly a run in seconds (as tests/test_mgh.py's)."""


@pytest.fixture(autouse=True)
def one_torch_thread() -> Iterator[None]:
    """Tiny networks on a busy two-core machine: two intra-op threads made the tactical evaluation 7x slower."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def check_report(browser: WebDriver, page: Path) -> list[PageCheck]:
    """Both widths; fails on any console error or broken image (also after the legend toggles are clicked), and on
    a page wider than its window, at 1,400 px and at 1,024 px."""
    assert page.is_file(), page
    shots = page.parent / "screenshots"
    wide = check_page(browser, page, WIDE, shots / f"{WIDE}.png")
    assert not wide.problems(), "\n".join(wide.problems())
    narrow = check_page(browser, page, NARROW, shots / f"{NARROW}.png")
    assert not narrow.problems(), "\n".join(narrow.problems())
    # The charts' legend entries hide and show their series (a script): click each off and on again.
    browser.execute_script("document.querySelectorAll('.legend li').forEach(li => { li.click(); li.click(); });")
    clicked = inspect(browser, page, NARROW)
    assert not clicked.problems(), "\n".join(clicked.problems())
    assert wide.screenshot is not None and wide.screenshot.stat().st_size > 1000
    return [wide, narrow]


def test_the_checks_catch_a_broken_page(browser: WebDriver, tmp_path: Path) -> None:
    """The harness itself: a missing image, a console.error and a 2000 px div are each reported."""
    page = tmp_path / "broken.html"
    page.write_text('<!doctype html><html><head><meta charset="utf-8"><title>broken</title></head><body>'
                    '<img src="missing.png" alt="missing"><div id="banner" style="width:2000px;height:20px"></div>'
                    '<script>console.error("drawn wrong")</script></body></html>')
    check = check_page(browser, page, WIDE, tmp_path / "screenshots" / "1400.png")
    assert check.broken_images == ["missing.png"]
    assert any("drawn wrong" in e for e in check.console_errors)
    assert any("missing.png" in e for e in check.console_errors)  # the failed request is logged too
    assert check.too_wide and check.scroll_width >= 2000 and check.inner_width == WIDE
    assert any(w.startswith("div#banner") for w in check.wide_elements)
    assert len(check.problems()) == 4 and check.screenshot and check.screenshot.stat().st_size > 1000
    fine = tmp_path / "fine.html"
    fine.write_text('<!doctype html><html><body><p>fits</p><img src="screenshots/1400.png" width="200"></body></html>')
    assert check_page(browser, fine, WIDE).problems() == []


def test_world_model_report(browser: WebDriver, gan_run: Path, quad_dataset: Path, tmp_path: Path) -> None:
    from eval.world_model import eval_homography

    out = tmp_path / "report"
    eval_homography([gan_run], quad_dataset, out, pairs=16)
    check_report(browser, out / "report.html")


def test_rq3_study_report(browser: WebDriver, quad_dataset: Path, tmp_path: Path) -> None:
    from eval.studies.rq3 import study

    out = tmp_path / "rq3"
    # Scored on its own dataset (no split to make): the page, not the figures, is under test; 180 samples are
    # three episodes, one of them each model's held-out one.
    study(quad_dataset, out, sizes=[180], val=quad_dataset, epochs=1, pairs=16, progress=False)
    check_report(browser, out / "report.html")


def test_mgh_study_report(browser: WebDriver, quad_dataset: Path, gan_run: Path, tmp_path: Path) -> None:
    """The study's own path makes the MGH run (RQ1); a DDPG run beside it gives the RQ2 section two variants."""
    from eval.policy import eval_policy
    from eval.studies.mgh import study, summarise, write_report
    from train.mgh import MghConfig, train

    work, out = tmp_path / "work", tmp_path / "study"
    work.mkdir()
    (work / "data-100").symlink_to(quad_dataset)
    (work / "gan-100").symlink_to(gan_run)
    study(quad_dataset, out, rq1=True, rq2=False, seeds=1, sizes=(100,), work=work, real_samples=30, jobs=1,
          overrides=MGH_TINY, test_episodes=2)
    ddpg = out / "runs" / "ddpg-100-seed0"
    train(MghConfig(dataset=str(quad_dataset), output=str(ddpg), variant="ddpg", real_samples=30, **MGH_TINY),
          progress=False)
    eval_policy(ddpg, 2, ddpg / "test", max_steps=MGH_TINY["max_steps"])
    metrics = summarise(out / "runs", rq1=True, rq2=True, sizes=(100,))
    assert [g["label"] for g in metrics["rq2"]] == ["ddpg", "mgh"]
    write_report(metrics, out)
    check_report(browser, out / "report.html")


def test_coverage_report(browser: WebDriver, tmp_path: Path) -> None:
    from eval.coverage import eval_coverage
    from train import a2c
    from train.discrete import RLConfig

    run = a2c.train(RLConfig(algo="a2c", output=str(tmp_path / "a2c"), episodes=8, workers=2, update_every=20,
                             lr=1e-3, env_options={"grid_size": 24, "users_per_group": 3, "episode_steps": 40}),
                    progress=False)
    out = tmp_path / "report"
    eval_coverage([run], out, baseline_runs=2, warmup=10, steps=40)
    check_report(browser, out / "report.html")


def test_tactical_report(browser: WebDriver, cgf_dataset: Path, tmp_path: Path) -> None:
    from eval.tactical import eval_tactical
    from train.bc import BCConfig, train

    run = train(BCConfig(dataset=str(cgf_dataset), output=str(tmp_path / "bc"), epochs=2, batch_size=128,
                         threads=1),
                progress=False)
    out = tmp_path / "report"
    eval_tactical([run], out, episodes=4)
    check_report(browser, out / "report.html")


def test_tactical_replay(browser: WebDriver, tmp_path: Path) -> None:
    from mghdata.tactical.replay import simulate, write_replay

    engagement = simulate("a2a-3v3", "rules", seed=3, max_steps=150)  # launches, misses and a kill in 150 s
    assert engagement.episode.events
    page = write_replay(engagement, tmp_path / "replay" / "replay.html")
    check_report(browser, page)
    # The player is a script: drive it (last frame, an event, play, stop) and look again.
    browser.execute_script("""
        const slider = document.getElementById('slider');
        slider.value = slider.max;
        slider.dispatchEvent(new Event('input'));
        document.querySelector('#events li').click();
        document.getElementById('play').click();""")
    browser.execute_async_script("setTimeout(arguments[arguments.length - 1], 400)")
    browser.execute_script("document.getElementById('play').click()")
    after = inspect(browser, page, NARROW)
    assert not after.problems(), "\n".join(after.problems())
    assert browser.execute_script("return document.getElementById('frame').naturalWidth") > 0
