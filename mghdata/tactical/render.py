"""Top-down pictures of an engagement, drawn with OpenCV, and a self-contained HTML replay player.

Everything here works from the ``/tactical/entities`` message bodies of a log (one *frame* per
step: every entity's side, type, position, heading, damage, emitters, and the missiles in flight)
and the ``/tactical/events`` bodies, so a live simulation and a recorded log render the same way.

Picture: north up, east right, zooming with the fight (:class:`FollowView`, or one fixed
:func:`map_view`), with a grid and a scale bar; blue and red sides; aircraft are triangles along
their heading, ground units squares with their turret line, the agents ringed; a radar that is on
shows its field of view as a faint wedge (to its range); ``J`` marks a jammer that is on; missiles
are dots with their trail; a hit flashes a yellow ring, a kill a cross; destroyed entities turn
grey. The latest events are listed at the bottom.
"""

from __future__ import annotations

import base64
import functools
import html
import json
import math
from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np

SIDE_RGB = {"blue": (40, 95, 215), "red": (205, 45, 40)}
DEAD_RGB = (150, 150, 150)
BACKGROUND_RGB = (244, 243, 238)
GRID_RGB = (226, 224, 216)
TEXT_RGB = (40, 40, 40)
HIT_RGB = (235, 175, 0)
FONT = cv2.FONT_HERSHEY_SIMPLEX
TRAIL_STEPS = 40
"""Steps of past positions drawn behind every entity (40 s at the default 1 s step)."""


@dataclass(frozen=True)
class MapView:
    """World (ENU metres) to pixels: a square picture of ``size`` pixels centred on (cx, cy)."""

    cx: float
    cy: float
    metres_per_px: float
    size: int

    def px(self, x: float, y: float) -> tuple[int, int]:
        return (int(round(self.size / 2 + (x - self.cx) / self.metres_per_px)),
                int(round(self.size / 2 - (y - self.cy) / self.metres_per_px)))

    def pixels(self, xy: np.ndarray) -> np.ndarray:
        """(n, 2) world points -> (n, 2) int32 pixels."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        return np.rint(np.stack([self.size / 2 + (xy[:, 0] - self.cx) / self.metres_per_px,
                                 self.size / 2 - (xy[:, 1] - self.cy) / self.metres_per_px], -1)).astype(np.int32)


def _bounds(frames: Iterable[dict], alive_only: bool = False) -> tuple[float, float, float, float] | None:
    xs, ys = [], []
    for frame in frames:
        for item in (*frame["entities"], *frame.get("missiles", ())):
            if alive_only and not item.get("alive", True):
                continue
            xs.append(item["position"][0])
            ys.append(item["position"][1])
    return (min(xs), max(xs), min(ys), max(ys)) if xs else None


def map_view(frames: Sequence[dict], size: int, margin: float = 0.08, min_span_m: float = 10_000.0) -> MapView:
    """One fixed view that holds every entity and missile of every frame, with a margin."""
    box = _bounds(frames)
    if box is None:
        return MapView(0.0, 0.0, min_span_m / size, size)
    x0, x1, y0, y1 = box
    span = max(x1 - x0, y1 - y0, min_span_m) * (1 + 2 * margin)
    return MapView((x0 + x1) / 2, (y0 + y1) / 2, span / size, size)


class FollowView:
    """A view that keeps the live entities and missiles in the picture, zooming in as they close
    (at most ``rate`` of the span per frame, so the picture glides rather than jumps)."""

    def __init__(self, size: int, margin: float = 0.12, min_span_m: float = 12_000.0, rate: float = 0.04) -> None:
        self.size, self.margin, self.min_span, self.rate = size, margin, min_span_m, rate
        self.view: MapView | None = None

    def update(self, frame: dict) -> MapView:
        box = _bounds([frame], alive_only=True) or _bounds([frame])
        if box is None:
            self.view = self.view or MapView(0.0, 0.0, self.min_span / self.size, self.size)
            return self.view
        x0, x1, y0, y1 = box
        span = max(x1 - x0, y1 - y0, self.min_span) * (1 + 2 * self.margin)
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        if self.view is not None:
            old = self.view.metres_per_px * self.size
            span = max(span, old * (1 - self.rate)) if span < old else min(span, old * (1 + 4 * self.rate))
            step = self.rate * old
            cx = self.view.cx + max(-step, min(step, cx - self.view.cx))
            cy = self.view.cy + max(-step, min(step, cy - self.view.cy))
            # Never let a live entity leave the picture: widen at once if one would.
            need = 2 * max(abs(x0 - cx), abs(x1 - cx), abs(y0 - cy), abs(y1 - cy)) * (1 + self.margin)
            span = max(span, need)
        self.view = MapView(cx, cy, span / self.size, self.size)
        return self.view


def _nice_step(span_m: float) -> float:
    """A round grid spacing giving about 5 lines across ``span_m``."""
    raw = span_m / 5
    base = 10 ** math.floor(math.log10(raw))
    return next(m * base for m in (1, 2, 5, 10) if m * base >= raw)


@functools.lru_cache(maxsize=4)
def _blank(size: int) -> np.ndarray:
    img = np.empty((size, size, 3), np.uint8)
    img[:] = BACKGROUND_RGB      # broadcasting a colour is slow; copying this is not
    return img


def _background(view: MapView, line: int = cv2.LINE_AA) -> np.ndarray:
    img = _blank(view.size).copy()
    span = view.metres_per_px * view.size
    step = _nice_step(span)
    x0 = math.floor((view.cx - span / 2) / step) * step
    y0 = math.floor((view.cy - span / 2) / step) * step
    for k in range(int(span / step) + 2):
        u = view.px(x0 + k * step, 0.0)[0]
        v = view.px(0.0, y0 + k * step)[1]
        cv2.line(img, (u, 0), (u, view.size), GRID_RGB, 1)
        cv2.line(img, (0, v), (view.size, v), GRID_RGB, 1)
    bar = int(round(step / view.metres_per_px))
    y = view.size - 12
    x1 = view.size - 12
    cv2.line(img, (x1 - bar, y), (x1, y), TEXT_RGB, 2)
    label = f"{step / 1000:g} km"
    (w, _), _ = cv2.getTextSize(label, FONT, 0.35, 1)
    cv2.putText(img, label, (x1 - bar // 2 - w // 2, y - 5), FONT, 0.35, TEXT_RGB, 1, line)
    cv2.putText(img, "N", (view.size - 18, 16), FONT, 0.45, TEXT_RGB, 1, line)
    cv2.arrowedLine(img, (view.size - 14, 40), (view.size - 14, 22), TEXT_RGB, 1, line, tipLength=0.35)
    return img


def _lighter(rgb: tuple[int, int, int], amount: float = 0.55) -> tuple[int, int, int]:
    return tuple(int(c + (255 - c) * amount) for c in rgb)


def event_text(event: dict) -> str:
    """One line for an event body: ``t=35 s F-16_01 launched AIM-9 at MiG-29_2``."""
    kind, who, target, weapon = event["type"], event.get("shooter", "?"), event.get("target", "?"), event.get("weapon")
    t = f"t={event.get('time_s', event['step']):.0f}s"
    if kind == "launch":
        return f"{t} {who} launched {weapon} at {target} ({event.get('range_m', 0) / 1000:.1f} km)"
    if kind == "burst":
        return f"{t} {who} fired {weapon} at {target}"
    if kind == "hit":
        return f"{t} {who}'s {weapon} hit {target} (damage {event.get('damage', '?')})"
    if kind == "miss":
        return f"{t} {who}'s {weapon} missed {target} ({event.get('reason', 'miss')})"
    if kind == "kill":
        return f"{t} {target} destroyed by {who}"
    return f"{t} {kind}"


class FrameRenderer:
    """Draws the frames of one episode in order (it keeps the trails and, by default, follows the fight)."""

    def __init__(self, size: int, scene: Sequence[dict] = (), title: str = "", antialias: bool = True,
                 view: MapView | None = None) -> None:
        """``view``: a fixed view (e.g. :func:`map_view` of the episode); by default the view follows the live
        entities. ``antialias=False`` draws hard edges: a PNG a quarter the size (the log's image topic)."""
        self.size, self.title, self.fixed = size, title, view
        self.follow = FollowView(size)
        self.line = cv2.LINE_AA if antialias else cv2.LINE_8
        self.radar = {e["name"]: (float(e.get("radar_range_m") or 0.0), float(e.get("radar_half_fov_rad") or 0.0))
                      for e in scene}
        self._fixed_background = None if view is None else _background(view, self.line)
        self._trails: dict[str, deque] = {}
        self._missile_trails: dict[int, deque] = {}
        self._recent: deque = deque(maxlen=4)

    def render(self, frame: dict, events: Iterable[dict] = ()) -> np.ndarray:
        """An RGB picture (size, size, 3) of one frame; ``events`` are those that arrived at this frame."""
        view = self.fixed or self.follow.update(frame)
        img = self._fixed_background.copy() if self._fixed_background is not None else _background(view, self.line)
        events = list(events)
        where = {e["name"]: view.px(*e["position"][:2]) for e in frame["entities"]}
        for e in frame["entities"]:
            self._trails.setdefault(e["name"], deque(maxlen=TRAIL_STEPS)).append(tuple(e["position"][:2]))
        active = {m["id"] for m in frame.get("missiles", ())}
        for m in frame.get("missiles", ()):
            self._missile_trails.setdefault(m["id"], deque(maxlen=12)).append(tuple(m["position"][:2]))
        for gone in set(self._missile_trails) - active:
            del self._missile_trails[gone]

        def pixels(trail: deque) -> np.ndarray:
            return view.pixels(np.array(trail))

        overlay = img.copy()
        for e in frame["entities"]:
            rng, half = self.radar.get(e["name"], (0.0, 0.0))
            if e["alive"] and e["radar_on"] and rng > 0 and half > 0:
                axes = min(max(int(rng / view.metres_per_px), 1), 4 * self.size)
                centre = -math.degrees(e["heading"])
                colour = _lighter(SIDE_RGB[e["side"]], 0.6)
                if half >= math.pi - 1e-6:
                    cv2.circle(overlay, where[e["name"]], axes, colour, -1)
                else:
                    cv2.ellipse(overlay, where[e["name"]], (axes, axes), 0, centre - math.degrees(half),
                                centre + math.degrees(half), colour, -1)
        img = cv2.addWeighted(overlay, 0.18, img, 0.82, 0)

        for e in frame["entities"]:
            trail = self._trails[e["name"]]
            if len(trail) > 1:
                colour = _lighter(SIDE_RGB[e["side"]] if e["alive"] else DEAD_RGB, 0.5)
                cv2.polylines(img, [pixels(trail)], False, colour, 1, self.line)
        shooter_side = {e["name"]: e["side"] for e in frame["entities"]}
        for m in frame.get("missiles", ()):
            colour = SIDE_RGB.get(shooter_side.get(m["shooter"], ""), TEXT_RGB)
            trail = pixels(self._missile_trails[m["id"]])
            if len(trail) > 1:
                cv2.polylines(img, [trail], False, _lighter(colour, 0.3), 1, self.line)
            cv2.circle(img, tuple(int(v) for v in trail[-1]), 2, colour, -1, self.line)
        for e in frame["entities"]:
            self._draw_entity(img, e, where[e["name"]])
        for ev in events:
            p = where.get(ev.get("target"))
            if p is not None and ev["type"] == "hit":
                cv2.circle(img, p, 11, HIT_RGB, 2, self.line)
            elif p is not None and ev["type"] == "kill":
                for dx, dy in ((1, 1), (1, -1)):
                    cv2.line(img, (p[0] - 9 * dx, p[1] - 9 * dy), (p[0] + 9 * dx, p[1] + 9 * dy), (20, 20, 20), 2,
                             self.line)
            if ev["type"] != "burst":
                self._recent.append(event_text(ev))
        t = frame.get("time_s", frame["step"])
        cv2.putText(img, f"{self.title}  t = {t:.0f} s" if self.title else f"t = {t:.0f} s", (8, 16), FONT, 0.42,
                    TEXT_RGB, 1, self.line)
        chars = self.size // 6
        if self._recent:   # a pale panel under the event lines, so they read over the map
            top = self.size - 38 - 14 * (len(self._recent) - 1)
            panel = img[top:self.size - 22, :min(self.size, 8 + 6 * max(len(x[:chars]) for x in self._recent))]
            panel[:] = (panel * 0.35 + 255 * 0.65).astype(np.uint8)
        for i, line in enumerate(self._recent):
            y = self.size - 26 - 14 * (len(self._recent) - 1 - i)
            cv2.putText(img, line[:chars], (8, y), FONT, 0.33, TEXT_RGB, 1, self.line)
        return img

    def _draw_entity(self, img: np.ndarray, e: dict, p: tuple[int, int]) -> None:
        colour = SIDE_RGB[e["side"]] if e["alive"] else DEAD_RGB
        h = e["heading"]
        if e.get("kind") == "ground":
            cv2.rectangle(img, (p[0] - 5, p[1] - 5), (p[0] + 5, p[1] + 5), colour, -1 if e["alive"] else 1)
            t = e.get("turret", h)
            cv2.line(img, p, (int(p[0] + 11 * math.cos(t)), int(p[1] - 11 * math.sin(t))), colour, 2, self.line)
        else:
            c, s = math.cos(h), math.sin(h)
            pts = [(9, 0), (-6, 5), (-3, 0), (-6, -5)]
            poly = np.array([(p[0] + x * c - y * s, p[1] - (x * s + y * c)) for x, y in pts], np.int32)
            if e["alive"]:
                cv2.fillPoly(img, [poly], colour, self.line)
            else:
                cv2.polylines(img, [poly], True, colour, 1, self.line)
        if e.get("intelligent") and e["alive"]:
            cv2.circle(img, p, 12, colour, 1, self.line)
        label = e["name"] + (f" d{e['damage']}" if e["damage"] and e["alive"] else "") + \
            (" J" if e.get("jammer_on") and e["alive"] else "")
        cv2.putText(img, label, (p[0] + 10, p[1] - 8), FONT, 0.33, colour, 1, self.line)


def render_episode(frames: Sequence[dict], events: Iterable[dict] = (), size: int = 480,
                   scene: Sequence[dict] = (), title: str = "") -> list[np.ndarray]:
    """RGB pictures of every frame of an episode (events placed on the frame of their ``step``)."""
    by_step: dict[int, list[dict]] = {}
    for ev in events:
        by_step.setdefault(int(ev["step"]), []).append(ev)
    renderer = FrameRenderer(size, scene, title)
    return [renderer.render(f, by_step.get(int(f["step"]), ())) for f in frames]


def encode_png(rgb: np.ndarray, compression: int = 6) -> bytes:
    """PNG bytes of an RGB picture. The one "up" filter instead of libpng's adaptive choice encodes these
    flat drawings about twice as fast for the same size."""
    params = [cv2.IMWRITE_PNG_COMPRESSION, compression, cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_UP]
    ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), params)
    if not ok:
        raise ValueError("png encoding failed")
    return buf.tobytes()


_PLAYER = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>{title}</title>
<style>
body {{ font-family: system-ui, sans-serif; margin: 1.5em; color: #222; background: #fafaf7; }}
#stage {{ display: flex; gap: 1.5em; align-items: flex-start; flex-wrap: wrap; }}
#frame {{ border: 1px solid #ccc; image-rendering: auto; }}
#controls {{ margin: .6em 0; display: flex; gap: .6em; align-items: center; }}
#slider {{ width: {size}px; }}
#events {{ max-height: {size}px; overflow-y: auto; font-size: 13px; min-width: 22em; margin: 0; }}
#events li {{ cursor: pointer; }} #events li.past {{ color: #999; }} #events li.now {{ font-weight: bold; }}
table {{ border-collapse: collapse; font-size: 14px; }} td {{ padding: 1px 10px 1px 0; }}
</style></head><body>
<h2>{title}</h2>
<table>{summary}</table>
<div id="stage"><div>
<img id="frame" width="{size}" height="{size}" alt="top-down replay">
<div id="controls"><button id="play">&#9654; play</button>
<input id="slider" type="range" min="0" max="0" value="0">
<span id="label"></span>
<select id="speed"><option value="2">2 fps</option><option value="5">5 fps</option>
<option value="10" selected>10 fps</option><option value="25">25 fps</option></select></div>
</div><ol id="events"></ol></div>
<script>
const FRAMES = {frames};
const STEPS = {steps};
const EVENTS = {events};
const img = document.getElementById("frame"), slider = document.getElementById("slider");
const label = document.getElementById("label"), play = document.getElementById("play");
const list = document.getElementById("events"), speed = document.getElementById("speed");
let i = 0, timer = null;
slider.max = FRAMES.length - 1;
EVENTS.forEach(function (e) {{
  const li = document.createElement("li"); li.textContent = e[1]; li.dataset.step = e[0];
  li.onclick = function () {{ stop(); show(STEPS.indexOf(e[0]) >= 0 ? STEPS.indexOf(e[0]) : 0); }};
  list.appendChild(li);
}});
function show(k) {{
  i = Math.max(0, Math.min(FRAMES.length - 1, k));
  img.src = "data:image/png;base64," + FRAMES[i];
  slider.value = i;
  label.textContent = "step " + STEPS[i] + " / " + STEPS[STEPS.length - 1];
  for (const li of list.children) {{
    const s = Number(li.dataset.step);
    li.className = s < STEPS[i] ? "past" : (s === STEPS[i] ? "now" : "");
  }}
}}
function stop() {{ if (timer) {{ clearInterval(timer); timer = null; }} play.innerHTML = "&#9654; play"; }}
function start() {{
  if (i >= FRAMES.length - 1) show(0);
  timer = setInterval(function () {{ if (i >= FRAMES.length - 1) stop(); else show(i + 1); }},
                      1000 / Number(speed.value));
  play.innerHTML = "&#10074;&#10074; pause";
}}
play.onclick = function () {{ timer ? stop() : start(); }};
speed.onchange = function () {{ if (timer) {{ stop(); start(); }} }};
slider.oninput = function () {{ stop(); show(Number(slider.value)); }};
document.addEventListener("keydown", function (ev) {{
  if (ev.key === "ArrowRight") {{ stop(); show(i + 1); }}
  else if (ev.key === "ArrowLeft") {{ stop(); show(i - 1); }}
  else if (ev.key === " ") {{ ev.preventDefault(); timer ? stop() : start(); }}
}});
show(0);
</script></body></html>
"""


def replay_html(frames: Sequence[dict], events: Sequence[dict], title: str, summary: dict[str, object],
                scene: Sequence[dict] = (), size: int = 480) -> str:
    """A self-contained HTML page (no network) that plays the episode: PNG frames inline as base64,
    a play/pause button, a slider, a speed choice, and the event list (click one to jump to it)."""
    pictures = render_episode(frames, events, size, scene, title)
    encoded = [base64.b64encode(encode_png(p)).decode("ascii") for p in pictures]
    rows = "".join(f"<tr><td>{html.escape(str(k))}</td><td>{html.escape(str(v))}</td></tr>"
                   for k, v in summary.items())
    # json.dumps of plain strings and ints; "</" is escaped so no value can close the script element.
    def js(value: object) -> str:
        return json.dumps(value).replace("</", "<\\/")

    return _PLAYER.format(title=html.escape(title), size=size, summary=rows, frames=js(encoded),
                          steps=js([int(f["step"]) for f in frames]),
                          events=js([[int(e["step"]), event_text(e)] for e in events]))
