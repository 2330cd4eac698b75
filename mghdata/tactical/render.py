"""Top-down pictures of an engagement, drawn with OpenCV, and a self-contained HTML replay player.

Everything here works from the ``/tactical/entities`` message bodies of a log (one *frame* per
step: every entity's side, type, position, heading, damage, emitters, and the missiles in flight)
and the ``/tactical/events`` bodies, so a live simulation and a recorded log render the same way.

Picture: north up, east right, zooming with the fight (:class:`FollowView`, or one fixed
:func:`map_view`), with a grid and a scale bar; blue and red sides; aircraft are triangles along
their heading, ground units squares with their turret line, the agents ringed; a radar that is on
shows its field of view as a faint wedge (to its range); ``J`` marks a jammer that is on; missiles
are dots with their trail; a hit flashes a yellow ring, a kill a cross; destroyed entities turn
grey. Labels are placed where they overprint no other label. The latest events are listed at the
bottom (the log's pictures; the HTML replay lists them beside the picture instead).

The replay (:func:`replay_html`) keeps one fixed view of the whole episode, so fixed sites stay put
and the scale bar holds; beside the picture it has a legend, a per-entity readout (altitude, speed,
heading, damage, weapons left) and the events, marked on the timeline too.
"""

from __future__ import annotations

import base64
import functools
import html
import json
import math
from collections import defaultdict, deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from string import Template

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
LABEL_SCALE = 0.33
Box = tuple[int, int, int, int]
"""A pixel rectangle (x0, y0, x1, y1)."""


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
    bar = _scale_bar_px(view)
    y = view.size - 12
    x1 = view.size - 12
    cv2.line(img, (x1 - bar, y), (x1, y), TEXT_RGB, 2)
    label = f"{step / 1000:g} km"
    (w, _), _ = cv2.getTextSize(label, FONT, 0.35, 1)
    cv2.putText(img, label, (x1 - bar // 2 - w // 2, y - 5), FONT, 0.35, TEXT_RGB, 1, line)
    cv2.putText(img, "N", (view.size - 18, 16), FONT, 0.45, TEXT_RGB, 1, line)
    cv2.arrowedLine(img, (view.size - 14, 40), (view.size - 14, 22), TEXT_RGB, 1, line, tipLength=0.35)
    return img


def _scale_bar_px(view: MapView) -> int:
    return int(round(_nice_step(view.metres_per_px * view.size) / view.metres_per_px))


def _furniture(view: MapView, caption: str) -> list[Box]:
    """Where the caption, the north arrow and the scale bar are: no label goes over them."""
    n = view.size
    (w, h), _ = cv2.getTextSize(caption, FONT, 0.42, 1)
    return [(6, 4, 10 + w, 20), (n - 22, 2, n - 4, 42), (n - 16 - _scale_bar_px(view), n - 28, n, n)]


def _overlap(a: Box, b: Box) -> int:
    return max(0, min(a[2], b[2]) - max(a[0], b[0])) * max(0, min(a[3], b[3]) - max(a[1], b[1]))


def place_labels(anchors: Sequence[tuple[int, int]], sizes: Sequence[tuple[int, int]], size: int,
                 obstacles: Iterable[Box] = (), required: Sequence[bool] | None = None) -> list[Box | None]:
    """Boxes for labels of ``sizes`` (w, h) beside ``anchors``, in order, so that none overlaps one placed
    before it or an obstacle, and none leaves the ``size`` square picture: each tries a few spots around
    its anchor (right, left, above, below, then further out). A label with no free spot goes where it
    overlaps least if ``required`` (default: all), else is left out (None)."""
    taken = list(obstacles)
    out: list[Box | None] = []
    for k, ((u, v), (w, h)) in enumerate(zip(anchors, sizes)):
        spots = []
        for reach in (1, 2):
            d = 9 * reach
            spots += [(u + d, v - d - h), (u + d, v + d), (u - d - w, v - d - h), (u - d - w, v + d),
                      (u - w // 2, v - d - 4 - h), (u - w // 2, v + d + 4), (u + d + 3, v - h // 2),
                      (u - d - 3 - w, v - h // 2)]
        boxes = [(x, y, x + w, y + h) for x, y in spots if 0 <= x and x + w <= size and 0 <= y and y + h <= size]
        best = min(boxes, key=lambda b: sum(_overlap(b, t) for t in taken), default=None)
        if best is not None and any(_overlap(best, t) for t in taken) and not (required is None or required[k]):
            best = None
        if best is not None:
            taken.append(best)
        out.append(best)
    return out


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
                 view: MapView | None = None, event_panel: bool = True) -> None:
        """``view``: a fixed view (e.g. :func:`map_view` of the episode); by default the view follows the live
        entities. ``antialias=False`` draws hard edges: a PNG a quarter the size (the log's image topic).
        ``event_panel=False`` leaves the latest events off the picture (a page that lists them beside it)."""
        self.size, self.title, self.fixed, self.event_panel = size, title, view, event_panel
        self.follow = FollowView(size)
        self.view: MapView | None = view
        """The view of the last frame drawn."""
        self.line = cv2.LINE_AA if antialias else cv2.LINE_8
        self.radar = {e["name"]: (float(e.get("radar_range_m") or 0.0), float(e.get("radar_half_fov_rad") or 0.0))
                      for e in scene}
        self._fixed_background = None if view is None else _background(view, self.line)
        self._trails: dict[str, deque] = {}
        self._missile_trails: dict[int, deque] = {}
        self._recent: deque = deque(maxlen=4)

    def render(self, frame: dict, events: Iterable[dict] = ()) -> np.ndarray:
        """An RGB picture (size, size, 3) of one frame; ``events`` are those that arrived at this frame."""
        view = self.view = self.fixed or self.follow.update(frame)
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
        t = frame.get("time_s", frame["step"])
        caption = f"{self.title}  t = {t:.0f} s" if self.title else f"t = {t:.0f} s"
        self._draw_labels(img, frame["entities"], where, _furniture(view, caption))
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
        cv2.putText(img, caption, (8, 16), FONT, 0.42, TEXT_RGB, 1, self.line)
        if self.event_panel:
            self._draw_event_panel(img)
        return img

    def _draw_event_panel(self, img: np.ndarray) -> None:
        chars = self.size // 6
        if self._recent:   # a pale panel under the event lines, so they read over the map
            top = self.size - 38 - 14 * (len(self._recent) - 1)
            panel = img[top:self.size - 22, :min(self.size, 8 + 6 * max(len(x[:chars]) for x in self._recent))]
            panel[:] = (panel * 0.35 + 255 * 0.65).astype(np.uint8)
        for i, line in enumerate(self._recent):
            y = self.size - 26 - 14 * (len(self._recent) - 1 - i)
            cv2.putText(img, line[:chars], (8, y), FONT, 0.33, TEXT_RGB, 1, self.line)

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

    def _draw_labels(self, img: np.ndarray, entities: Sequence[dict], where: dict[str, tuple[int, int]],
                     furniture: list[Box]) -> None:
        """Name (with damage and ``J``) beside every entity, live ones placed first; a destroyed one's label is
        left out where there is no free spot for it."""
        order = sorted(entities, key=lambda e: not e["alive"])
        texts, sizes, bases = [], [], []
        for e in order:
            texts.append(e["name"] + (f" d{e['damage']}" if e["damage"] and e["alive"] else "")
                         + (" J" if e.get("jammer_on") and e["alive"] else ""))
            (w, h), base = cv2.getTextSize(texts[-1], FONT, LABEL_SCALE, 1)
            sizes.append((w, h + base))
            bases.append(base)
        markers = [(u - 8, v - 8, u + 8, v + 8) for u, v in where.values()]
        boxes = place_labels([where[e["name"]] for e in order], sizes, self.size, furniture + markers,
                             [bool(e["alive"]) for e in order])
        for e, text, box, base in zip(order, texts, boxes, bases):
            if box is not None:   # putText's origin is the baseline's left end
                cv2.putText(img, text, (box[0], box[3] - base), FONT, LABEL_SCALE,
                            SIDE_RGB[e["side"]] if e["alive"] else DEAD_RGB, 1, self.line)


def render_episode(frames: Sequence[dict], events: Iterable[dict] = (), size: int = 480,
                   scene: Sequence[dict] = (), title: str = "", view: MapView | None = None,
                   event_panel: bool = True) -> list[np.ndarray]:
    """RGB pictures of every frame of an episode (events placed on the frame of their ``step``); ``view`` and
    ``event_panel`` as for :class:`FrameRenderer`."""
    by_step: dict[int, list[dict]] = {}
    for ev in events:
        by_step.setdefault(int(ev["step"]), []).append(ev)
    renderer = FrameRenderer(size, scene, title, view=view, event_panel=event_panel)
    return [renderer.render(f, by_step.get(int(f["step"]), ())) for f in frames]


def encode_png(rgb: np.ndarray, compression: int = 6) -> bytes:
    """PNG bytes of an RGB picture. The one "up" filter instead of libpng's adaptive choice encodes these
    flat drawings about twice as fast for the same size."""
    params = [cv2.IMWRITE_PNG_COMPRESSION, compression, cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_UP]
    ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), params)
    if not ok:
        raise ValueError("png encoding failed")
    return buf.tobytes()


def _css(rgb: tuple[int, int, int]) -> str:
    return "#{:02x}{:02x}{:02x}".format(*rgb)


MARK_KINDS = {"launch": "#e07b00", "hit": _css(HIT_RGB), "miss": "#a8a8a8", "kill": "#141414"}
"""Events marked under the replay's slider (one row each, in this order) and their colours."""
THUMB_PX = 14
"""Width of the replay slider's thumb (styled, so the event marks line up with it in any browser)."""


def _legend_html() -> str:
    """The picture's symbols as small inline SVGs, drawn in the picture's own pixel units."""
    blue, red, grey, hit = _css(SIDE_RGB["blue"]), _css(SIDE_RGB["red"]), _css(DEAD_RGB), _css(HIT_RGB)
    plane = "9,0 -6,5 -3,0 -6,-5"

    def key(svg: str, text: str) -> str:
        return (f'<span><svg width="22" height="22" viewBox="-14 -14 28 28" aria-hidden="true">{svg}</svg>'
                f"{text}</span>")

    items = [
        key(f'<rect x="-7" y="-7" width="14" height="14" fill="{blue}"/>', "blue side"),
        key(f'<rect x="-7" y="-7" width="14" height="14" fill="{red}"/>', "red side"),
        key(f'<polygon points="{plane}" fill="{blue}"/>', "aircraft (nose = heading)"),
        key(f'<rect x="-5" y="-5" width="10" height="10" fill="{red}"/>'
            f'<line x1="0" y1="0" x2="11" y2="0" stroke="{red}" stroke-width="2"/>', "ground unit, turret"),
        key(f'<polygon points="{plane}" fill="{blue}"/><circle r="12" fill="none" stroke="{blue}"/>', "agent"),
        key(f'<polyline points="-12,8 -4,3 4,-2" fill="none" stroke="{_css(_lighter(SIDE_RGB["blue"], 0.3))}"/>'
            f'<circle cx="5" cy="-3" r="2.5" fill="{blue}"/>', "missile, trail"),
        key(f'<path d="M0,0 L13,-7.5 A15,15 0 0 1 13,7.5 Z" fill="{_css(_lighter(SIDE_RGB["blue"], 0.6))}"/>'
            f'<polygon points="{plane}" transform="scale(.6)" fill="{blue}"/>', "radar on (field of view)"),
        key(f'<circle r="11" fill="none" stroke="{hit}" stroke-width="2"/>', "hit"),
        key('<path d="M-9,-9 L9,9 M-9,9 L9,-9" stroke="#141414" stroke-width="2"/>', "kill"),
        key(f'<polygon points="{plane}" fill="none" stroke="{grey}"/>', "destroyed"),
        '<span><b>J</b>&nbsp;jammer on</span>', '<span><b>d2</b>&nbsp;damage</span>',
        '<span>timeline: ' + " ".join(f'<i class="mark" style="background:{c}"></i>{k}'
                                      for k, c in MARK_KINDS.items()) + "</span>",
    ]
    return "\n".join(items)


def _weapon_names(frames: Sequence[dict], events: Iterable[dict], scene: Sequence[dict]) -> dict[str, list[str]]:
    """Each entity's two weapon slots (radar, IR) by name. The frames hold only the rounds left per slot, so
    a slot is named by the launches (or gun bursts) whose step its count fell on; an unnamed one is
    called by its guidance. A scene entry's ``radar_weapon``/``ir_weapon``, where given, is used as is."""
    names = {e["name"]: [e.get("radar_weapon") or "", e.get("ir_weapon") or ""] for e in scene}
    fired: dict[tuple[int, str], set[str]] = defaultdict(set)
    for ev in events:
        if ev["type"] in ("launch", "burst") and ev.get("weapon") and ev.get("shooter"):
            fired[(int(ev["step"]), ev["shooter"])].add(ev["weapon"])
    index = {int(f["step"]): k for k, f in enumerate(frames)}
    for (step, shooter), weapons in fired.items():
        k = index.get(step)
        if not k or len(weapons) != 1:
            continue
        before = next((e for e in frames[k - 1]["entities"] if e["name"] == shooter), None)
        after = next((e for e in frames[k]["entities"] if e["name"] == shooter), None)
        if before is None or after is None or "rounds" not in before or "rounds" not in after:
            continue
        fell = [n for n, (a, b) in enumerate(zip(before["rounds"], after["rounds"])) if b < a]
        slots = names.setdefault(shooter, ["", ""])
        if len(fell) == 1 and not slots[fell[0]]:
            slots[fell[0]] = next(iter(weapons))
    return {name: [slots[0] or "radar", slots[1] or "IR"] for name, slots in names.items()}


def readout_data(frames: Sequence[dict], events: Iterable[dict] = (), scene: Sequence[dict] = ()) -> dict:
    """What the replay's readout table shows, compactly: ``units`` (name, side, type, kind, agent and which
    weapon slots it has, by name) and, per frame and unit, ``[altitude m, speed m/s, compass heading deg,
    damage, alive, radar on, jammer on, rounds in slot 0, rounds in slot 1, chaff left]``."""
    first = frames[0]["entities"]
    names = _weapon_names(frames, events, scene)
    carried = [[any(f["entities"][j].get("rounds", (0, 0))[n] for f in frames) for n in range(2)]
               for j in range(len(first))]
    units = [{"name": e["name"], "side": e["side"], "type": e.get("type", ""), "kind": e.get("kind", ""),
              "agent": int(bool(e.get("intelligent"))),
              "weapons": [names.get(e["name"], ["radar", "IR"])[n] if carried[j][n] else None for n in range(2)]}
             for j, e in enumerate(first)]

    def row(e: dict) -> list[int]:
        rounds = list(e.get("rounds") or (0, 0))
        return [round(e["position"][2]), round(e.get("speed", 0.0)), round(90 - math.degrees(e["heading"])) % 360,
                int(e.get("damage", 0)), int(bool(e["alive"])), int(bool(e.get("radar_on"))),
                int(bool(e.get("jammer_on"))), int(rounds[0]), int(rounds[1]), int(e.get("chaff_left", 0))]

    return {"units": units, "state": [[row(e) for e in f["entities"]] for f in frames]}


_PLAYER = Template("""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>$title</title>
<style>
body { font-family: system-ui, sans-serif; margin: 1em 1.5em; color: #222; background: #fafaf7; }
h2 { margin: 0 0 .3em; font-size: 1.3em; }
#summary { display: flex; flex-wrap: wrap; gap: .1em 1.2em; margin: 0 0 .8em; font-size: 13px; }
#summary span b { font-weight: 600; color: #666; }
#stage { display: flex; gap: 1.2em; align-items: flex-start; flex-wrap: wrap; }
#view { width: ${view_px}px; }
#frame { display: block; border: 1px solid #ccc; }
#slider { display: block; width: ${size}px; height: 16px; margin: .5em 0 0 1px; padding: 0;
  -webkit-appearance: none; appearance: none; background: transparent; }
#slider::-webkit-slider-runnable-track { height: 4px; background: #cfcdc4; border-radius: 2px; }
#slider::-webkit-slider-thumb { -webkit-appearance: none; width: ${thumb}px; height: ${thumb}px; margin-top: -5px;
  border-radius: 50%; background: #285fd7; border: 0; }
#slider::-moz-range-track { height: 4px; background: #cfcdc4; border-radius: 2px; }
#slider::-moz-range-thumb { width: ${thumb}px; height: ${thumb}px; border-radius: 50%; background: #285fd7; border: 0; }
#marks { position: relative; width: ${size}px; height: 20px; margin-left: 1px; }
#marks span { position: absolute; width: 3px; height: 4px; margin-left: -1px; cursor: pointer; }
#marks span:hover { height: 6px; width: 5px; margin-left: -2px; }
$mark_css
i.mark { display: inline-block; width: 4px; height: 10px; margin: 0 2px 0 6px; vertical-align: middle; }
#controls { margin: .2em 0 .6em; display: flex; gap: .6em; align-items: center; flex-wrap: wrap; font-size: 14px; }
#legend { display: flex; flex-wrap: wrap; gap: .15em .9em; font-size: 12px; color: #444; }
#legend span { display: inline-flex; align-items: center; gap: .25em; }
#side { flex: 1 1 24em; min-width: 0; max-width: 40em; }
#side h3 { font-size: 14px; margin: 0 0 .3em; }
#readout { border-collapse: collapse; font-size: 12px; font-variant-numeric: tabular-nums; margin-bottom: 1em; }
#readout th { font-weight: 600; color: #555; border-bottom: 1px solid #ccc; }
#readout th, #readout td { padding: 1px 6px 1px 0; text-align: right; white-space: nowrap; }
#readout td.w { white-space: normal; text-align: left; }
#readout th.l, #readout td.l { text-align: left; }
#readout tr.dead td { color: #999; }
#events { position: relative; max-height: ${events_px}px; overflow-y: auto; font-size: 13px; margin: 0;
  padding-left: 2.4em; }
#events li { cursor: pointer; } #events li.past { color: #999; } #events li.now { font-weight: bold; }
</style></head><body>
<h2>$title</h2>
<div id="summary">$summary</div>
<div id="stage"><div id="view">
<img id="frame" width="$size" height="$size" alt="top-down replay">
<input id="slider" type="range" min="0" max="0" value="0" aria-label="step">
<div id="marks"></div>
<div id="controls"><button id="play">&#9654; play</button>
<select id="speed" aria-label="speed"><option value="2">2 fps</option><option value="5">5 fps</option>
<option value="10" selected>10 fps</option><option value="25">25 fps</option></select>
<span id="label"></span></div>
<div id="legend">$legend</div>
</div><div id="side">
<table id="readout"><thead><tr><th class="l">entity</th><th class="l">state</th><th>alt m</th><th>m/s</th>
<th>hdg&deg;</th><th>dmg</th><th class="l">weapons left</th><th>chaff</th>
<th class="l" title="emitting: R radar, J jammer">on</th></tr></thead>
<tbody id="readout-body"></tbody></table>
<h3>Events</h3><ol id="events"></ol></div></div>
<script>
const FRAMES = $frames;
const STEPS = $steps;
const TIMES = $times;
const EVENTS = $events;
const READOUT = $readout;
const COLOURS = $colours;
const MARKED = $marked;
const SIZE = $size, THUMB = $thumb;
const img = document.getElementById("frame"), slider = document.getElementById("slider");
const label = document.getElementById("label"), play = document.getElementById("play");
const list = document.getElementById("events"), speed = document.getElementById("speed");
const marks = document.getElementById("marks"), readout = document.getElementById("readout-body");
let i = 0, timer = null;
slider.max = FRAMES.length - 1;
function jump(step) {
  const k = STEPS.indexOf(step);
  stop(); show(k >= 0 ? k : 0);
}
EVENTS.forEach(function (e) {
  const li = document.createElement("li"); li.textContent = e[2]; li.dataset.step = e[0];
  li.onclick = function () { jump(e[0]); };
  list.appendChild(li);
});
const byMark = {};
EVENTS.forEach(function (e) {   // one mark per kind and step, under the slider where its frame is
  const row = MARKED.indexOf(e[1]), k = STEPS.indexOf(e[0]);
  if (row < 0 || k < 0) return;
  const key = e[1] + "@" + e[0];
  if (byMark[key]) { byMark[key].title += "\\n" + e[2]; return; }
  const m = document.createElement("span");
  m.className = e[1]; m.title = e[2]; m.dataset.step = e[0];
  m.style.left = (THUMB / 2 + (SIZE - THUMB) * k / Math.max(FRAMES.length - 1, 1)).toFixed(1) + "px";
  m.style.top = (5 * row) + "px";
  m.onclick = function () { jump(e[0]); };
  marks.appendChild(m); byMark[key] = m;
});
function cell(text, cls) { return "<td" + (cls ? ' class="' + cls + '"' : "") + ">" + text + "</td>"; }
function showReadout(k) {
  readout.innerHTML = READOUT.units.map(function (u, j) {
    const s = READOUT.state[k][j];
    const weapons = u.weapons.map(function (w, n) { return w === null ? "" : w + " " + s[7 + n]; })
      .filter(function (w) { return w; }).join(", ");
    const on = (s[5] ? "R " : "") + (s[6] ? "J" : "");
    const name = '<span style="color:' + (s[4] ? COLOURS[u.side] : COLOURS.dead) + '" title="' + u.type + " ("
      + u.kind + ")" + '">' + u.name + (u.agent ? " &#9675;" : "") + "</span>";
    return '<tr class="' + (s[4] ? "" : "dead") + '">' + cell(name, "l") + cell(s[4] ? "alive" : "destroyed", "l")
      + cell(s[0]) + cell(s[1]) + cell(String(s[2]).padStart(3, "0")) + cell(s[3]) + cell(weapons || "&ndash;", "w")
      + cell(s[9]) + cell(s[4] ? on : "", "l") + "</tr>";
  }).join("");
}
function show(k) {
  i = Math.max(0, Math.min(FRAMES.length - 1, k));
  img.src = "data:image/png;base64," + FRAMES[i];
  slider.value = i;
  label.textContent = "t = " + TIMES[i] + " s \\u00b7 step " + STEPS[i] + " / " + STEPS[STEPS.length - 1];
  showReadout(i);
  let next = null;
  for (const li of list.children) {
    const s = Number(li.dataset.step);
    li.className = s < STEPS[i] ? "past" : (s === STEPS[i] ? "now" : "");
    if (next === null && s >= STEPS[i]) next = li;
  }
  if (next !== null && next.offsetTop !== undefined) {   // keep the coming events in sight
    list.scrollTop = Math.max(0, next.offsetTop - list.clientHeight / 3);
  }
}
function stop() { if (timer) { clearInterval(timer); timer = null; } play.innerHTML = "&#9654; play"; }
function start() {
  if (i >= FRAMES.length - 1) show(0);
  timer = setInterval(function () { if (i >= FRAMES.length - 1) stop(); else show(i + 1); },
                      1000 / Number(speed.value));
  play.innerHTML = "&#10074;&#10074; pause";
}
play.onclick = function () { timer ? stop() : start(); };
speed.onchange = function () { if (timer) { stop(); start(); } };
slider.oninput = function () { stop(); show(Number(slider.value)); };
document.addEventListener("keydown", function (ev) {
  if (ev.key === "ArrowRight") { stop(); show(i + 1); }
  else if (ev.key === "ArrowLeft") { stop(); show(i - 1); }
  else if (ev.key === " ") { ev.preventDefault(); timer ? stop() : start(); }
});
show(0);
</script></body></html>
""")


def replay_html(frames: Sequence[dict], events: Sequence[dict], title: str, summary: dict[str, object],
                scene: Sequence[dict] = (), size: int = 480, follow: bool = False) -> str:
    """A self-contained HTML page (no network) that plays the episode: PNG frames inline as base64, a
    play/pause button, a slider with the launches, hits, misses and kills marked under it, a speed
    choice, a legend, a readout of every entity at the frame shown, and the event list (click an event
    or a mark to jump to it). The picture keeps one view of the whole episode (``follow``: it follows the
    fight instead) and carries no event lines: the page lists them beside it."""
    view = None if follow else map_view(frames, size)
    pictures = render_episode(frames, events, size, scene, view=view, event_panel=False)
    encoded = [base64.b64encode(encode_png(p)).decode("ascii") for p in pictures]
    rows = "".join(f"<span><b>{html.escape(str(k))}</b> {html.escape(str(v))}</span>" for k, v in summary.items())
    data = readout_data(frames, events, scene)
    for unit in data["units"]:   # the page writes these into its table as HTML
        for key in ("name", "side", "type", "kind"):
            unit[key] = html.escape(str(unit[key]))
        unit["weapons"] = [None if w is None else html.escape(w) for w in unit["weapons"]]

    # json.dumps of plain values; "</" is escaped so no value can close the script element.
    def js(value: object) -> str:
        return json.dumps(value, separators=(",", ":")).replace("</", "<\\/")

    colours = {side: _css(rgb) for side, rgb in SIDE_RGB.items()} | {"dead": _css(DEAD_RGB)}
    mark_css = "\n".join(f"#marks span.{kind} {{ background: {c}; }}" for kind, c in MARK_KINDS.items())
    return _PLAYER.substitute(
        title=html.escape(title), size=size, view_px=size + 2, thumb=THUMB_PX, events_px=max(size, 240),
        summary=rows, legend=_legend_html(), mark_css=mark_css, frames=js(encoded),
        steps=js([int(f["step"]) for f in frames]),
        times=js([round(float(f.get("time_s", f["step"])), 1) for f in frames]),
        events=js([[int(e["step"]), e["type"], event_text(e)] for e in events]),
        readout=js(data), colours=js(colours), marked=js(list(MARK_KINDS)))
