"""Watch an engagement: ``mghdata sim tactical --render replay.html`` (fly one) or ``--from-log`` (a logged one).

Both paths make the same :class:`~mghdata.tactical.log.TacticalEpisode` (the log's message bodies)
and :func:`~mghdata.tactical.render.replay_html` draws it, so what a replay shows is exactly what
a recording holds.
"""

from __future__ import annotations

from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass
from pathlib import Path

from mghdata.errors import BadArgumentError, damaged_input
from mghdata.outputs import check_output, staged_output
from mghdata.tactical.log import (
    TacticalEpisode,
    TacticalPilot,
    TacticalRunner,
    make_env,
    read_tactical_episode,
    recording_metadata,
    rules_or_random_pilot,
)
from mghdata.tactical.render import replay_html
from mghdata.tactical.scenario import Scenario

_NOT_A_TACTICAL_LOG = "is not a tactical log of the form mghdata writes"


@dataclass
class Engagement:
    """One episode and the recording it belongs to (real or, for a fresh simulation, as it would be logged)."""

    episode: TacticalEpisode
    recording: dict
    source: Path | None = None
    """The log it was read from, if any."""

    def decoding(self) -> AbstractContextManager:
        """A logged episode's bodies are the log's: what they break is one ``BadInputError`` naming it."""
        return nullcontext() if self.source is None else damaged_input(self.source, _NOT_A_TACTICAL_LOG)

    def summary(self) -> dict[str, object]:
        with self.decoding():
            return self._summary()

    def _summary(self) -> dict[str, object]:
        end = self.episode.end or {}
        rec = self.recording
        out: dict[str, object] = {"scenario": rec.get("scenario"), "episode": self.episode.index,
                                  "pilot": rec.get("pilot"), "seed": rec.get("seed"),
                                  "random start": rec.get("random_start"), "outcome": self.episode.outcome,
                                  "steps": self.episode.steps}
        for key in ("enemies_destroyed", "agents_destroyed"):
            if key in end:
                out[key.replace("_", " ")] = end[key]
        for agent, value in (end.get("returns") or {}).items():
            out[f"return {agent}"] = round(float(value), 1)
        return out


def simulate(scenario: str | Path | Scenario = "a2a-3v3", pilot: str | TacticalPilot = "rules",
             seed: int | None = None, random_start: bool = False, max_steps: int | None = None,
             pilot_name: str | None = None) -> Engagement:
    """Fly one episode; ``pilot`` as for recording (rules, random or a :data:`TacticalPilot`)."""
    env = make_env(scenario, 1, random_start, max_steps)
    flyer = rules_or_random_pilot(pilot, seed) if isinstance(pilot, str) else pilot
    runner = TacticalRunner(env, flyer, seed)
    episode = next(runner.run(1))
    name = pilot_name or (pilot if isinstance(pilot, str) else "policy")
    return Engagement(episode, recording_metadata(env, name, seed, random_start))


def from_log(path: str | Path, episode: int = 0) -> Engagement:
    with damaged_input(path, _NOT_A_TACTICAL_LOG):
        episode_, recording = read_tactical_episode(path, episode)
    return Engagement(episode_, recording, Path(path))


def write_replay(engagement: Engagement, output: str | Path, size: int = 480, overwrite: bool = False,
                 follow: bool = False) -> Path:
    """A self-contained HTML replay (frames inline, no network) of one engagement: one fixed view of the whole
    episode, or with ``follow`` a view that zooms with the fight."""
    if not 128 <= size <= 2048:
        raise BadArgumentError(f"--size must be between 128 and 2048, got {size}")
    output = check_output(output, overwrite)
    ep, rec = engagement.episode, engagement.recording
    if not ep.frames:
        raise BadArgumentError(f"episode {ep.index} has no frames to replay")
    title = f"{rec.get('scenario', 'tactical')} - episode {ep.index} - {ep.outcome}"
    with engagement.decoding():
        page = replay_html(ep.frames, ep.events, title, engagement.summary(), rec.get("entities", ()), size,
                           follow=follow)
    with staged_output(output, overwrite) as staging:
        staging.write_text(page, encoding="utf-8")
    return output
