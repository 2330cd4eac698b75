"""Tactical engagements as flight logs: record, Ctrl-C, LeRobot view, info, HTML replay, CLI errors."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np
import pytest
from test_cli import assert_one_line_error, run

from dataset_tools.info import info
from mghdata.log.reader import FlightLogReader
from mghdata.log.schemas import (
    TOPIC_ACTION,
    TOPIC_EPISODE,
    TOPIC_SCENE,
    TOPIC_SCENE_SENSORS,
    TOPIC_TACTICAL_ENTITIES,
    TOPIC_TACTICAL_EVENTS,
    TOPIC_TACTICAL_IMAGE,
    TOPIC_TACTICAL_OBSERVATION,
    TOPIC_TACTICAL_REWARD,
)
from mghdata.log.writer import FlightLogWriter
from mghdata.tactical.log import TERMINAL_OUTCOMES, iter_tactical_episodes, record_tactical, rules_or_random_pilot

AGENTS = ["F-16_01", "F-16_02"]
EPISODES = 3


@pytest.fixture(scope="module")
def tactical_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Three whole a2a-3v3 engagements of the rule-based F-16s, two at a time, from random starts."""
    path = tmp_path_factory.mktemp("tactical") / "cgf.mcap"
    rec = record_tactical("a2a-3v3", path, EPISODES, "rules", seed=3, random_start=True, num_envs=2, progress=False)
    assert rec.episodes == EPISODES and not rec.interrupted
    return path


def _by_episode(path: Path) -> tuple[dict, dict[int, Counter], list]:
    reader = FlightLogReader(path)
    counts: dict[int, Counter] = defaultdict(Counter)
    last_time: dict[str, int] = {}
    episode_events = []
    for msg in reader.messages():
        assert msg.log_time_ns >= last_time.get(msg.topic, 0), msg.topic
        last_time[msg.topic] = msg.log_time_ns
        if msg.topic in (TOPIC_TACTICAL_IMAGE, TOPIC_SCENE, TOPIC_SCENE_SENSORS):   # Foxglove's, no episode field
            assert msg.schema_name == ("foxglove.CompressedImage" if msg.topic == TOPIC_TACTICAL_IMAGE
                                       else "foxglove.SceneUpdate")
            counts[episode_events[-1]["episode"]][msg.topic] += 1
            continue
        body = msg.json()
        if msg.topic == TOPIC_EPISODE:
            episode_events.append(body)
        counts[body["episode"]][msg.topic] += 1
    return reader.recording(), counts, episode_events


def test_record_logs_every_topic_with_consistent_counts(tactical_log: Path) -> None:
    recording, counts, episode_events = _by_episode(tactical_log)
    assert recording["source"] == "tactical" and recording["scenario"] == "a2a-3v3" and recording["seed"] == 3
    assert recording["agents"] == AGENTS and recording["random_start"] is True and recording["pilot"] == "rules"
    assert recording["features"]["action.tactical"] == {"dtype": "int64", "shape": [3],
                                                        "names": ["self", "fire", "message"]}
    assert [e["event"] for e in episode_events] == ["start", "end"] * EPISODES
    ends = [e for e in episode_events if e["event"] == "end"]
    assert [e["episode"] for e in ends] == list(range(EPISODES))
    for end in ends:
        n, c = end["steps"], counts[end["episode"]]
        assert end["outcome"] in ("win", "draw", "loss", "timeout") and n > 0
        assert c[TOPIC_TACTICAL_ENTITIES] == n + 1 and c[TOPIC_TACTICAL_IMAGE] == n + 1
        assert c[TOPIC_SCENE] == c[TOPIC_SCENE_SENSORS] == n + 1
        assert c[TOPIC_TACTICAL_OBSERVATION] == 2 * (n + 1)
        assert c[TOPIC_ACTION] == c[TOPIC_TACTICAL_REWARD] == 2 * n
    assert sum(c[TOPIC_TACTICAL_EVENTS] for c in counts.values()) > 0


def test_entities_events_and_rewards_agree_with_each_other(tactical_log: Path) -> None:
    reader = FlightLogReader(tactical_log)
    sizes = reader.recording()["group_sizes"]
    assert sizes == [8, 1 + 3 * 3, 1 + 2]   # self; fire at 3 enemies x 3 kinds; message to 2 friends
    offsets = [0, sizes[0], sizes[0] + sizes[1]]
    kinds: Counter = Counter()
    for ep in iter_tactical_episodes(reader):
        first, final = ep.frames[0], ep.frames[-1]
        assert [e["name"] for e in first["entities"]][:3] == ["F-22", *AGENTS]
        for entity in first["entities"]:
            assert {"side", "type", "kind", "position", "heading", "speed", "damage", "alive", "radar_on",
                    "jammer_on"} <= set(entity)
        dead = {e["name"] for e in final["entities"] if not e["alive"]}
        kills = [e for e in ep.events if e["type"] == "kill"]
        assert sorted(k["target"] for k in kills) == sorted(dead)   # every loss is one kill event, by a hit
        for kill in kills:
            assert any(h["type"] == "hit" and h["target"] == kill["target"] and h["step"] == kill["step"]
                       and h["shooter"] == kill["shooter"] for h in ep.events)
        kinds.update(e["type"] for e in ep.events)
        for agent in AGENTS:
            assert len(ep.observations[agent]) == len(ep.masks[agent]) == ep.steps + 1
            assert [a["step"] for a in ep.actions[agent]] == list(range(ep.steps))
            assert [r["step"] for r in ep.rewards[agent]] == list(range(1, ep.steps + 1))
            assert ep.end["returns"][agent] == pytest.approx(sum(r["reward"] for r in ep.rewards[agent]))
            for action, mask in zip(ep.actions[agent], ep.masks[agent]):   # the expert only picks valid actions
                assert all(mask[o + g] == 1 for o, g in zip(offsets, action["tactical"]))
                assert all(-1 <= v <= 1 for v in action["manoeuvre"])
        if ep.outcome in TERMINAL_OUTCOMES:
            assert dead
    assert kinds["launch"] > 0 and kinds["hit"] + kinds["miss"] > 0


def test_same_seed_same_log_other_seed_other_log(tmp_path: Path) -> None:
    def bodies(seed: int) -> list[bytes]:
        path = tmp_path / f"s{seed}-{len(list(tmp_path.iterdir()))}.mcap"
        record_tactical("a2g-3v2", path, 3, "random", seed=seed, random_start=True, num_envs=2, max_steps=12,
                        image_every=0, progress=False)
        return [m.data for m in FlightLogReader(path).messages()]

    assert bodies(1) == bodies(1)
    assert bodies(1) != bodies(2)


def _interrupting_pilot(at_call: int, how: str):
    rules = rules_or_random_pilot("rules")
    calls = 0

    def pilot(obs, mask, env):
        nonlocal calls
        calls += 1
        if calls == at_call:
            if how == "raise":
                raise KeyboardInterrupt
            os.kill(os.getpid(), signal.SIGINT)   # Ctrl-C: the recorder stops after this step
        return rules(obs, mask, env)

    return pilot


@pytest.mark.parametrize("how", ["raise", "sigint"])
def test_interrupted_recording_stays_readable(tmp_path: Path, how: str) -> None:
    path = tmp_path / "cut.mcap"
    rec = record_tactical("a2a-3v3", path, 5, _interrupting_pilot(10, how), seed=0, num_envs=2, progress=False)
    assert rec.interrupted and rec.episodes == 2 and rec.outcomes == Counter(interrupted=2)
    steps = 9 if how == "raise" else 10
    episodes = list(iter_tactical_episodes(FlightLogReader(path)))
    assert [ep.outcome for ep in episodes] == ["interrupted", "interrupted"]
    for ep in episodes:
        assert ep.steps == steps and len(ep.frames) == steps + 1
        assert all(len(ep.actions[a]) == steps and len(ep.observations[a]) == steps + 1 for a in AGENTS)
    assert info(path)["outcomes"] == {"interrupted": 2}


def test_ctrl_c_in_the_cli_exits_130_with_a_readable_log(capsys: pytest.CaptureFixture, tmp_path: Path,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    import train.pilots

    monkeypatch.setattr(train.pilots, "tactical_pilot", lambda name, seed=None: _interrupting_pilot(5, "sigint"))
    out = tmp_path / "stopped.mcap"
    code, _, err = run(capsys, "record", "--source", "tactical", "--scenario", "a2g-3v2", "--episodes", "50",
                       "--num-envs", "2", "--image-every", "0", "-o", str(out))
    assert code == 130 and "interrupted: 2 episodes (interrupted 2)" in err and "closed cleanly" in err
    assert [ep.steps for ep in iter_tactical_episodes(FlightLogReader(out))] == [5, 5]


def test_converts_to_lerobot_with_the_hybrid_action_and_masks(capsys: pytest.CaptureFixture, tactical_log: Path,
                                                             tmp_path: Path) -> None:
    import torch
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    out = tmp_path / "cgf"
    code, stdout, _ = run(capsys, "convert", str(tactical_log), "--to", "lerobot", "-o", str(out))
    assert code == 0 and f"{EPISODES * 2} episodes" in stdout
    ds = LeRobotDataset("mghdata/cgf", root=out, video_backend="pyav")
    assert ds.meta.total_episodes == EPISODES * 2 and ds.fps == 1
    features = ds.meta.features
    assert features["action.tactical"]["dtype"] == "int64" and features["action.mask"]["dtype"] == "bool"
    assert features["action.mask"]["names"][:2] == ["self:none", "self:radar_on"]
    assert tuple(features["observation.state"]["shape"]) == (111,) and tuple(features["action.mask"]["shape"]) == (21,)

    logged = next(iter_tactical_episodes(FlightLogReader(tactical_log)))
    n = logged.steps
    frames = ds.hf_dataset.with_format("numpy")
    column = {key: np.asarray(frames[key]).reshape(-1) for key in ("log_episode", "agent_index")}
    rows = np.flatnonzero((column["log_episode"] == 0) & (column["agent_index"] == 1))
    assert len(rows) == n + 1   # every step of F-16_02 in episode 0, then its terminal observation
    first = ds[int(rows[0])]
    assert first["action.tactical"].dtype == torch.int64 and first["action.tactical"].shape == (3,)
    assert first["action.mask"].dtype == torch.bool and first["action.mask"].shape == (21,)
    assert first["action"].dtype == torch.float32 and first["task"].startswith("a2a-3v3: fly F-16_02")
    agent = "F-16_02"
    got = {key: np.stack([np.asarray(frames[int(i)][key]) for i in rows]) for key in
           ("observation.state", "action", "action.tactical", "action.mask", "next.reward", "next.done")}
    np.testing.assert_array_equal(got["observation.state"], np.asarray(logged.observations[agent], np.float32))
    np.testing.assert_array_equal(got["action"][:n], np.asarray([a["manoeuvre"] for a in logged.actions[agent]],
                                                                 np.float32))
    np.testing.assert_array_equal(got["action.tactical"][:n], [a["tactical"] for a in logged.actions[agent]])
    np.testing.assert_array_equal(got["action.mask"], np.asarray(logged.masks[agent], bool))
    np.testing.assert_array_equal(got["next.reward"].reshape(-1)[:n], [r["reward"] for r in logged.rewards[agent]])
    assert np.all(got["action.tactical"][n] == 0) and got["next.reward"].reshape(-1)[n] == 0
    done = got["next.done"].reshape(-1)
    assert not done[:n - 1].any() and done[n - 1] == (logged.outcome in TERMINAL_OUTCOMES)

    summary = info(out)
    assert summary["episodes"] == EPISODES * 2 and "success_rate" not in summary
    assert run(capsys, "dataset", "validate", str(out))[0] == 0


def test_info_summarises_a_tactical_log(tactical_log: Path) -> None:
    summary = info(tactical_log)
    episodes = list(iter_tactical_episodes(FlightLogReader(tactical_log), topics=()))
    assert summary["episodes"] == EPISODES and "success_rate" not in summary   # no success in a fight
    assert summary["samples"] == 2 * sum(ep.end["steps"] for ep in episodes)
    assert sum(summary["outcomes"].values()) == EPISODES
    assert summary["recording"]["source"] == "tactical"
    assert summary["recording"]["scenario"]


def test_validate_checks_a_tactical_log_by_its_own_rules(tactical_log: Path) -> None:
    from dataset_tools.validate import validate

    assert validate(tactical_log) == []   # no quadcopter topics asked of it


def _check_html(path: Path, frames: int) -> str:
    page = path.read_text()
    assert page.startswith("<!doctype html>") and "<script>" in page
    assert not re.search(r"https?://|<link|<script src|@import|url\(", page)   # self-contained: no network
    steps = json.loads(re.search(r"const STEPS = (\[.*?\]);", page).group(1))
    assert len(steps) == frames == page.count('"iVBORw0KGgo')    # one inline PNG per frame
    legend = page[page.index('<div id="legend">'):page.index('<div id="side">')]
    for key in ("blue side", "red side", "aircraft", "ground unit", "agent", "missile", "radar on", "hit", "kill",
                "destroyed", "jammer on", "launch"):
        assert key in legend, key
    assert legend.count("<svg") >= 10   # the symbols are drawn on the page, not on the map
    return page


_REPLAYED = (TOPIC_TACTICAL_ENTITIES, TOPIC_TACTICAL_EVENTS)
"""What a replay draws from a log."""


def _page_json(page: str, name: str) -> object:
    return json.loads(re.search(rf"const {name} = (.*);\n", page).group(1))


def _run_player(page: str, tmp_path: Path) -> list[str] | None:
    """The player itself runs: show(), play, step, the readout and the slider's marks, against a tiny DOM stand-in
    (None without node)."""
    node = shutil.which("node")
    if not node:
        return None
    script = page[page.index("<script>") + 8:page.index("</script>")]
    harness = tmp_path / "player.js"
    harness.write_text(_DOM_STUB + script + _DOM_CHECK)
    proc = subprocess.run([node, str(harness)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.split()


def test_sim_tactical_renders_a_self_contained_html_replay(capsys: pytest.CaptureFixture, tactical_log: Path,
                                                          tmp_path: Path) -> None:
    html = tmp_path / "replay.html"
    code, out, _ = run(capsys, "sim", "tactical", "--scenario", "a2g-3v2", "--seed", "0", "--max-steps", "15",
                       "--render", str(html))
    assert code == 0 and "outcome: timeout" in out and "steps: 15" in out
    page = _check_html(html, 16)
    played = _run_player(page, tmp_path)
    if played is not None:
        assert played[:11] == ["ok", "15", "t", "=", "2", "s", "\u00b7", "step", "2", "/", "15"], played
        assert played[12] == str(len(_page_json(page, "READOUT")["units"]))   # one readout row per entity

    code, _, err = run(capsys, "sim", "tactical", "--scenario", "a2g-3v2", "--max-steps", "3", "--render", str(html))
    assert_one_line_error(code, err, "replay.html", "--overwrite")

    logged = list(iter_tactical_episodes(FlightLogReader(tactical_log), _REPLAYED))[1]
    from_log = tmp_path / "from-log.html"
    code, out, _ = run(capsys, "sim", "tactical", "--from-log", str(tactical_log), "--episode", "1", "--size", "256",
                       "--render", str(from_log))
    assert code == 0 and f"outcome: {logged.outcome}" in out
    page = _check_html(from_log, logged.end["steps"] + 1)

    # The readout: every entity at every frame, its altitude (m) and speed as logged, weapons by slot.
    readout = _page_json(page, "READOUT")
    names = [e["name"] for e in logged.frames[0]["entities"]]
    assert [u["name"] for u in readout["units"]] == names and len(readout["state"]) == len(logged.frames)
    for frame, state in zip(logged.frames, readout["state"]):
        for entity, row in zip(frame["entities"], state):
            assert row[0] == round(entity["position"][2]) and row[1] == round(entity["speed"])
            assert row[3:5] == [entity["damage"], int(entity["alive"])] and row[7:9] == entity["rounds"]
    assert any(row[0] > 1000 for row in readout["state"][0])   # aircraft fly: altitude is there
    fired = {(e["shooter"], e["weapon"]) for e in logged.events if e["type"] == "launch"}
    weapons = {(u["name"], w) for u in readout["units"] for w in u["weapons"] if w}
    assert fired and fired <= weapons   # each weapon launched is named in its shooter's row

    # The events: every one listed with its kind, and marked under the slider, once per kind and step.
    events = _page_json(page, "EVENTS")
    assert [(e[0], e[1]) for e in events] == [(e["step"], e["type"]) for e in logged.events]
    marked = {(e["type"], e["step"]) for e in logged.events if e["type"] in ("launch", "hit", "miss", "kill")}
    assert marked and {kind for kind, _ in marked} >= {"launch"}
    played = _run_player(page, tmp_path)
    if played is not None:
        assert played[11] == str(len(marked)) and played[-1] in {f"{k}@{s}" for k, s in marked}, played


def test_replay_keeps_one_view_and_no_event_lines_on_the_map(tactical_log: Path,
                                                             monkeypatch: pytest.MonkeyPatch) -> None:
    from mghdata.tactical import render

    ep = list(iter_tactical_episodes(FlightLogReader(tactical_log), _REPLAYED))[1]
    views: list = []
    panels: list = []
    original = render.FrameRenderer.render

    def recording_render(self, frame, events=()):
        picture = original(self, frame, events)
        views.append(self.view)
        panels.append(self.event_panel)
        return picture

    monkeypatch.setattr(render.FrameRenderer, "render", recording_render)
    render.replay_html(ep.frames, ep.events, "t", {}, size=256)
    assert len(views) == len(ep.frames) and set(views) == {render.map_view(ep.frames, 256)}   # fixed: sites stay put
    assert panels == [False] * len(ep.frames)
    views.clear()
    render.replay_html(ep.frames, ep.events, "t", {}, size=256, follow=True)
    assert len(set(views)) > 1   # the view that follows the fight is still there

    # The event lines are an option of the picture: on for the log's pictures, off for the page's.
    frame = ep.frames[1]
    launch = [{"type": "launch", "step": frame["step"], "shooter": "F-16_01", "target": "MiG-29_1",
               "weapon": "AIM-120", "range_m": 30_000.0}]
    view = render.map_view(ep.frames, 256)

    def picture(panel: bool, events: list) -> np.ndarray:
        return original(render.FrameRenderer(256, view=view, event_panel=panel), frame, events)

    assert np.array_equal(picture(False, launch), picture(False, []))
    assert not np.array_equal(picture(True, launch), picture(True, []))


def test_labels_are_placed_where_they_overprint_nothing() -> None:
    from mghdata.tactical.render import place_labels

    anchors = [(100, 100)] * 4 + [(104, 98), (2, 2), (255, 128)]   # a tight formation and two at the edges
    sizes = [(50, 10)] * len(anchors)
    furniture = [(90, 70, 130, 90)]
    boxes = place_labels(anchors, sizes, 256, furniture)
    assert all(b is not None for b in boxes)
    for k, a in enumerate(boxes):
        assert 0 <= a[0] and a[2] <= 256 and 0 <= a[1] and a[3] <= 256 and (a[2] - a[0], a[3] - a[1]) == (50, 10)
        assert all(max(0, min(a[2], b[2]) - max(a[0], b[0])) * max(0, min(a[3], b[3]) - max(a[1], b[1])) == 0
                   for b in [*boxes[:k], *furniture])
    crowded = place_labels([(10, 10)] * 40, [(50, 10)] * 40, 64, required=[False] * 40)
    assert None in crowded and all(b is None or b[2] <= 64 for b in crowded)   # no room: left out, not overprinted


_DOM_STUB = """
const els = {};
function el(id) {
  return els[id] || (els[id] = {children: [], dataset: {}, style: {}, appendChild(c) { this.children.push(c); }});
}
global.document = {getElementById: el, createElement: () => ({dataset: {}, style: {}}), addEventListener: () => {}};
const ticks = [];
global.setInterval = (f) => { ticks.push(f); return ticks.length; };
global.clearInterval = () => {};
"""
_DOM_CHECK = """
if (!el("frame").src.startsWith("data:image/png;base64,")) throw new Error("no frame shown");
el("play").onclick(); ticks[0](); ticks[0]();
const rows = (el("readout-body").innerHTML.match(/<tr/g) || []).length;
const marked = el("marks").children;
if (marked.length) {   // a mark jumps to its step
  const last = marked[marked.length - 1];
  last.onclick();
  if (STEPS[i] !== Number(last.dataset.step)) throw new Error("mark did not jump");
  if (!last.style.left.endsWith("px")) throw new Error("mark not placed");
}
console.log("ok", el("slider").max, el("label").textContent, marked.length, rows,
            marked.length ? marked[marked.length - 1].className + "@" + marked[marked.length - 1].dataset.step : "-");
"""


def test_cli_records_a_tactical_log(capsys: pytest.CaptureFixture, tmp_path: Path) -> None:
    out = tmp_path / "cgf-a2g.mcap"
    code, stdout, _ = run(capsys, "record", "--source", "tactical", "--scenario", "a2g-3v2", "--pilot", "random",
                          "--episodes", "3", "--random-starts", "--max-steps", "10", "--image-every", "5",
                          "--seed", "2", "-o", str(out))
    assert code == 0 and "3 episodes (timeout 3)" in stdout and "30 samples" in stdout and "samples/s" in stdout
    recording, counts, _ = _by_episode(out)
    assert recording["pilot"] == "random" and recording["max_steps"] == 10
    assert all(c[TOPIC_TACTICAL_IMAGE] == 3 for c in counts.values())   # steps 0, 5 and the last (10)
    assert all(c[TOPIC_SCENE] == c[TOPIC_SCENE_SENSORS] == 3 for c in counts.values())   # the 3-D view with them


def test_cli_bad_inputs_are_one_line_errors(capsys: pytest.CaptureFixture, tmp_path: Path) -> None:
    out = tmp_path / "x.mcap"
    cases = [
        (["record", "--source", "tactical", "--scenario", "a2x-9v9", "-o", str(out)], ["unknown scenario", "a2x-9v9"]),
        (["record", "--source", "tactical", "--pilot", "autopilot", "-o", str(out)], ["autopilot", "rules"]),
        (["record", "--source", "tactical", "--episodes", "0", "-o", str(out)], ["--episodes"]),
        (["record", "--source", "tactical", "--samples", "10", "-o", str(out)], ["--episodes"]),
        (["record", "--source", "tactical", "--num-envs", "0", "-o", str(out)], ["--num-envs"]),
        (["sim", "tactical", "--scenario", "a2x-9v9"], ["unknown scenario"]),
        (["sim", "tactical", "--from-log", str(tmp_path / "missing.mcap")], ["missing.mcap", "no such file"]),
    ]
    for args, words in cases:
        code, _, err = run(capsys, *args)
        assert_one_line_error(code, err, *words)
    assert not out.exists()

    other = tmp_path / "quad.mcap"
    with FlightLogWriter(other, {"source": "sim"}):
        pass
    code, _, err = run(capsys, "sim", "tactical", "--from-log", str(other))
    assert_one_line_error(code, err, "quad.mcap", "not a tactical log")


def test_episode_missing_from_the_log_and_no_traceback_in_a_real_process(tactical_log: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "mghdata.cli", "sim", "tactical", "--from-log", str(tactical_log),
                           "--episode", "7"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    assert proc.stderr.strip() == f"error: {tactical_log}: no episode 7 (the log has episodes 0..2)"


def test_pettingzoo_env_renders_the_same_top_down_picture() -> None:
    from mghdata import tactical

    env = tactical.parallel_env(scenario="a2g-3v2", render_mode="rgb_array", max_steps=5)
    obs, _ = env.reset(seed=0)
    first = env.render()
    while env.agents:
        obs, *_ = env.step(env.rule_actions())
    last = env.render()
    assert first.shape == last.shape == (480, 480, 3) and first.dtype == np.uint8
    assert not np.array_equal(first, last)
    assert tactical.parallel_env(scenario="a2g-3v2").render() is None
