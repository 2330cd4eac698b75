"""The one page every report is: a conclusion first, then tables, charts and pictures, each with a sentence.

Tables come from a column spec (:class:`Column`: label, unit, format, tooltip) rather than raw keys,
so every report writes numbers the same way: percentages as %, thousands separators, ``mean ± std``
only where there is more than one seed, and "—" for a missing value with its reason in a footnote.
Line charts are inline SVG drawn here (:class:`LineChart`): integer ticks on count axes, labelled
reference lines, spread bands clipped to the valid range, the legend under the plot (click an entry
to hide or show its run), hover values on every point. One self-contained offline file: no scripts
or styles from the network; ``metrics.json`` is linked, never pasted.
"""

from __future__ import annotations

import html
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

MISSING = "—"
PALETTE = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22",
           "#17becf")
"""Matplotlib's tab10, so SVG charts and PNG figures colour alike."""
PAIRED = (("#1f4e9c", "#7fb2e5"), ("#b35806", "#fdb863"), ("#1b7837", "#a6dba0"), ("#762a83", "#c2a5cf"),
          ("#8c2d04", "#fc9272"), ("#01665e", "#80cdc1"))
"""(dark, light) pairs: the two models of one training size share a hue."""


def pyplot():
    """Matplotlib without a display (reports are written on servers and in tests)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


# --- numbers -----------------------------------------------------------------------------------------------------

def number(value: float | None, kind: str = "number", digits: int = 2) -> str:
    """One value as a person reads it: ``percent`` (a fraction shown as %), ``count`` (thousands separators),
    ``minutes`` (seconds shown as minutes), ``number`` (``digits`` decimals), ``text``."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return MISSING
    if kind == "text" or isinstance(value, str):
        return str(value)
    if kind == "percent":
        return f"{100 * value:,.{digits}f} %"
    if kind == "count":
        return f"{value:,.0f}"
    if kind == "minutes":
        return f"{value / 60:,.{digits}f}"
    return f"{value:,.{digits}f}"


def spread_text(mean: float | None, std: float | None, n: int, kind: str = "number", digits: int = 2) -> str:
    """``mean ± std`` over ``n`` seeds (std left out where n is 1: one seed has no spread)."""
    if mean is None or std is None or n <= 1:
        return number(mean, kind, digits)
    return f"{number(mean, kind, digits)} ± {number(std, kind, digits)}"


def join_words(items: Sequence[str]) -> str:
    """``a``, ``a and b``, ``a, b and c``."""
    items = list(items)
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1] if items else ""


# --- tables ------------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Column:
    """One table column: where its value is in a row and how a person reads it."""

    key: str
    label: str
    unit: str = ""
    kind: str = "number"
    """``number``, ``percent`` (a fraction shown as %), ``count``, ``minutes`` (from seconds) or ``text``."""
    digits: int = 2
    spread: str | None = None
    """Key of the row's std: shown as ``mean ± std`` where the row has more than one seed."""
    tip: str = ""
    """What the column means: the header's tooltip."""
    missing: str = "not measured"
    """Footnote for a missing value (a row may say better in its ``why`` dict, by key)."""

    def header(self) -> str:
        unit = f" ({self.unit})" if self.unit else ""
        tip = f' title="{html.escape(self.tip)}"' if self.tip else ""
        return f"<th{tip}>{html.escape(self.label + unit)}</th>"


class Table:
    """Rows under a column spec, with a sentence that says what they show, and footnotes for what is missing."""

    def __init__(self, rows: Sequence[dict], columns: Sequence[Column], sentence: str = "",
                 seeds_key: str = "seeds") -> None:
        self.rows, self.columns, self.sentence, self.seeds_key = list(rows), list(columns), sentence, seeds_key
        self._notes: dict[str, int] = {}

    def _note(self, text: str) -> str:
        mark = self._notes.setdefault(text, len(self._notes) + 1)
        return f'<sup class="note">{mark}</sup>'

    def cell(self, row: dict, col: Column) -> str:
        value = row.get(col.key)
        if value is None:
            reason = (row.get("why") or {}).get(col.key, col.missing)
            return MISSING + self._note(reason)
        if col.spread is None:
            return html.escape(number(value, col.kind, col.digits))
        n = int(row.get(self.seeds_key) or 1)
        text = html.escape(spread_text(value, row.get(col.spread), n, col.kind, col.digits))
        return text + self._note("one seed: no spread to show") if n == 1 else text

    def html(self) -> str:
        self._notes = {}
        if len(self.rows) == 1 and len(self.columns) > 4:  # one row reads better down than across
            row = self.rows[0]
            body = "".join(f"<tr>{c.header()}<td>{self.cell(row, c)}</td></tr>" for c in self.columns)
            table = f'<table class="transposed">{body}</table>'
        else:
            head = "".join(c.header() for c in self.columns)
            body = "".join("<tr>" + "".join(f"<td class=\"{c.kind}\">{self.cell(r, c)}</td>" for c in self.columns)
                           + "</tr>" for r in self.rows)
            table = f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"
        notes = "".join(f"<li>{html.escape(text)}</li>" for text in self._notes)
        sentence = f'<p class="says">{self.sentence}</p>' if self.sentence else ""
        return (f'<div class="table">{sentence}<div class="scroll">{table}</div>'
                + (f'<ol class="notes">{notes}</ol>' if notes else "") + "</div>")


# --- charts ------------------------------------------------------------------------------------------------------

def nice_ticks(lo: float, hi: float, count: int = 5, integer: bool = False) -> list[float]:
    """Round tick values covering [lo, hi] (whole numbers only where ``integer``: counts have no 0.5)."""
    if not math.isfinite(lo) or not math.isfinite(hi):
        return [0.0]
    if hi <= lo:
        hi = lo + 1
    raw = (hi - lo) / count
    base = 10 ** math.floor(math.log10(raw))
    step = next(m * base for m in (1, 2, 2.5, 5, 10) if m * base >= raw)
    if integer:
        step = max(1.0, round(step))
    start = math.ceil(lo / step - 1e-9) * step
    return [start + k * step for k in range(int((hi - start) / step + 1e-9) + 1)]


def tick_label(value: float, ticks: Sequence[float], percent: bool = False) -> str:
    """A tick's text with as many decimals as the tick step needs (0.25 steps: two; 5 steps: none)."""
    scale, suffix = (100, " %") if percent else (1, "")
    step = abs(ticks[1] - ticks[0]) * scale if len(ticks) > 1 else 1.0
    decimals = 0
    while decimals < 6 and abs(step * 10**decimals - round(step * 10**decimals)) > 1e-6:
        decimals += 1
    return f"{value * scale:,.{decimals}f}{suffix}"


@dataclass
class Series:
    """One line of a chart: ``spread`` is ± around it (drawn as a band), ``colour`` as CSS."""

    label: str
    x: Sequence[float]
    y: Sequence[float]
    spread: Sequence[float] | None = None
    colour: str | None = None
    dashed: bool = False


@dataclass
class LineChart:
    """An inline SVG line chart with a legend that toggles its runs and points that tell their values."""

    title: str
    xlabel: str
    ylabel: str
    series: list[Series] = field(default_factory=list)
    references: list[tuple[float, str]] = field(default_factory=list)
    """Horizontal reference lines (value, label), each named in the legend."""
    y_range: tuple[float | None, float | None] = (None, None)
    """The valid range: axes and spread bands stop there (a success rate cannot pass 100 %)."""
    integer_x: bool = False
    y_percent: bool = False
    """y values are fractions shown as %."""
    sentence: str = ""
    width: int = 560
    height: int = 300

    def _coinciding(self) -> str:
        """Which curves lie exactly on another (only the last drawn would show, so say so)."""
        seen: dict[tuple, str] = {}
        hidden = []
        for s in self.series:
            key = (tuple(s.x), tuple(s.y))
            if key in seen:
                hidden.append(f"{html.escape(seen[key])} lies under {html.escape(s.label)}")
            else:
                seen[key] = s.label
        return f"Identical curves: {'; '.join(hidden)}." if hidden else ""

    def svg(self, chart_id: str) -> str:
        left, right, top, bottom = 64, 28, 28, 44
        w, h = self.width - left - right, self.height - top - bottom
        lo_valid, hi_valid = self.y_range
        xs = [v for s in self.series for v in s.x]
        ys = [v for s in self.series for v, d in zip(s.y, s.spread or [0] * len(s.y)) for v in (v - d, v + d)]
        ys += [r for r, _ in self.references]
        finite = [v for v in ys if v is not None and math.isfinite(v)]
        y0, y1 = (min(finite), max(finite)) if finite else (0.0, 1.0)
        y0 = y0 if lo_valid is None else max(y0, lo_valid)
        y1 = y1 if hi_valid is None else min(y1, hi_valid)
        x0, x1 = (min(xs), max(xs)) if xs else (0.0, 1.0)
        if x1 <= x0:  # one point: a little room either side
            x0, x1 = x0 - 1, x1 + 1
        least = 0.02 * max(abs(y0), abs(y1)) or 1.0  # flat values: a span whose ticks read apart
        if y1 - y0 < least:
            y0, y1 = (y0 + y1 - least) / 2, (y0 + y1 + least) / 2
        pad = 0.04 * (y1 - y0)
        y0, y1 = y0 - pad, y1 + pad

        def px(x: float) -> float:
            return left + (x - x0) / (x1 - x0) * w

        def py(y: float) -> float:
            return top + (1 - (min(max(y, y0), y1) - y0) / (y1 - y0)) * h

        def fmt_y(v: float) -> str:
            if self.y_percent:
                return f"{100 * v:.0f} %"
            return f"{v:,.0f}" if abs(v) >= 1000 else f"{v:.3g}"

        def fmt_spread(d: float) -> str:
            return f"{100 * d:.1f} %" if self.y_percent else f"{d:,.3g}"

        def fmt_x(v: float) -> str:
            return f"{v:,.0f}" if self.integer_x else f"{v:,.4g}"

        parts = [f'<rect x="{left}" y="{top}" width="{w}" height="{h}" fill="#fff" stroke="#bbb"/>']
        y_ticks, x_ticks = nice_ticks(y0, y1), nice_ticks(x0, x1, integer=self.integer_x)
        for t in y_ticks:
            parts.append(f'<line x1="{left}" x2="{left + w}" y1="{py(t):.1f}" y2="{py(t):.1f}" stroke="#eee"/>'
                         f'<text x="{left - 6}" y="{py(t) + 4:.1f}" text-anchor="end">'
                         f'{tick_label(t, y_ticks, self.y_percent)}</text>')
        for t in x_ticks:
            parts.append(f'<line y1="{top}" y2="{top + h}" x1="{px(t):.1f}" x2="{px(t):.1f}" stroke="#eee"/>'
                         f'<text x="{px(t):.1f}" y="{top + h + 16}" text-anchor="middle">'
                         f'{tick_label(t, x_ticks)}</text>')
        parts.append(f'<text x="{left + w / 2}" y="{self.height - 6}" text-anchor="middle">'
                     f'{html.escape(self.xlabel)}</text>'
                     f'<text transform="translate(14 {top + h / 2}) rotate(-90)" text-anchor="middle">'
                     f'{html.escape(self.ylabel)}</text>'
                     f'<text x="{left}" y="16" class="title">{html.escape(self.title)}</text>')
        legend = []
        for k, (value, label) in enumerate(self.references):
            dash = ("4 3", "1 3", "8 3 2 3")[k % 3]
            parts.append(f'<g data-series="{chart_id}-r{k}"><line x1="{left}" x2="{left + w}" y1="{py(value):.1f}" '
                         f'y2="{py(value):.1f}" stroke="#555" stroke-dasharray="{dash}">'
                         f'<title>{html.escape(label)}: {fmt_y(value)}</title></line></g>')
            legend.append((f"{chart_id}-r{k}", "#555", f"{label} ({fmt_y(value)})", dash))
        for k, s in enumerate(self.series):
            colour = s.colour or PALETTE[k % len(PALETTE)]
            points = [(x, y, d) for x, y, d in zip(s.x, s.y, s.spread or [None] * len(s.y))
                      if y is not None and math.isfinite(y)]
            group = [f'<g data-series="{chart_id}-{k}">']
            if s.spread is not None and points:
                def clip(v: float) -> float:
                    v = v if lo_valid is None else max(v, lo_valid)
                    return v if hi_valid is None else min(v, hi_valid)
                upper = " ".join(f"{px(x):.1f},{py(clip(y + d)):.1f}" for x, y, d in points)
                lower = " ".join(f"{px(x):.1f},{py(clip(y - d)):.1f}" for x, y, d in reversed(points))
                group.append(f'<polygon points="{upper} {lower}" fill="{colour}" opacity="0.15"/>')
            line = " ".join(f"{px(x):.1f},{py(y):.1f}" for x, y, _ in points)
            dash = ' stroke-dasharray="6 3"' if s.dashed else ""
            group.append(f'<polyline points="{line}" fill="none" stroke="{colour}" stroke-width="1.8"{dash}/>')
            every = max(1, len(points) // 40)  # hover marks on at most ~40 points of a long curve
            for x, y, d in points[::every]:
                value = fmt_y(y) if d is None else f"{fmt_y(y)} ± {fmt_spread(d)}"
                group.append(f'<circle cx="{px(x):.1f}" cy="{py(y):.1f}" r="3" fill="{colour}">'
                             f'<title>{html.escape(s.label)}: {html.escape(self.xlabel)} {fmt_x(x)} → '
                             f'{html.escape(value)}</title></circle>')
            group.append("</g>")
            parts.append("".join(group))
            legend.append((f"{chart_id}-{k}", colour, s.label, "6 3" if s.dashed else ""))
        items = "".join(
            f'<li data-toggle="{sid}" title="click to hide or show"><svg width="26" height="10"><line x1="1" x2="25" '
            f'y1="5" y2="5" stroke="{colour}" stroke-width="2.5" stroke-dasharray="{dash}"/></svg>'
            f"{html.escape(label)}</li>" for sid, colour, label, dash in legend)
        sentence = " ".join(filter(None, [self.sentence, self._coinciding()]))
        sentence = f'<p class="says">{sentence}</p>' if sentence else ""
        return (f'<figure class="chart" id="{chart_id}"><svg viewBox="0 0 {self.width} {self.height}" '
                f'width="{self.width}" height="{self.height}" role="img" aria-label="{html.escape(self.title)}">'
                + "".join(parts) + f'</svg><ul class="legend">{items}</ul>{sentence}</figure>')


# --- pages -------------------------------------------------------------------------------------------------------

_STYLE = """
body{font-family:system-ui,sans-serif;margin:1.5em auto;max-width:1200px;padding:0 1.5em;color:#222;line-height:1.4}
h1{font-size:1.6em;margin-bottom:.2em}h2{font-size:1.2em;margin-top:1.8em;border-bottom:1px solid #ddd}
.conclusion{font-size:1.15em;background:#f3f6fa;border-left:4px solid #1f4e9c;padding:.6em 1em}
.says{margin:.3em 0 .6em}.scroll{overflow-x:auto;max-width:100%}
table{border-collapse:collapse;font-size:14px}th{background:#f5f5f5;font-weight:600;max-width:10em;
white-space:normal;vertical-align:bottom}th[title]{text-decoration:underline dotted;cursor:help}
td,th{border:1px solid #ddd;padding:4px 8px;text-align:right}td.text{text-align:left}
table.transposed th{text-align:left;max-width:none}
.notes{font-size:12px;color:#555;margin:.3em 0 0 1.2em;padding:0}sup.note{color:#777}
figure{margin:1em 0}figure img{max-width:100%}figure svg{max-width:100%;height:auto;font-size:11px}
svg .title{font-size:13px;font-weight:600}
.legend{list-style:none;padding:0;margin:.2em 0;display:flex;flex-wrap:wrap;gap:.2em 1.2em;font-size:13px}
.legend li{cursor:pointer;user-select:none}.legend li.off{opacity:.35}
.legend svg{vertical-align:middle;margin-right:4px}
.charts{display:flex;flex-wrap:wrap;gap:1em}.chart{max-width:560px}footer{margin-top:2em;font-size:13px;color:#555}
"""

_TOGGLE = """
document.querySelectorAll('.legend li').forEach(function (li) {
  li.addEventListener('click', function () {
    var on = li.classList.toggle('off');
    document.querySelectorAll('[data-series="' + li.dataset.toggle + '"]').forEach(function (g) {
      g.style.display = on ? 'none' : '';
    });
  });
});
"""


class Report:
    """A report page built part by part; :meth:`write` saves ``report.html`` beside ``metrics.json``."""

    def __init__(self, title: str, conclusion: str) -> None:
        self.title, self.conclusion, self.parts, self._charts = title, conclusion, [], 0

    def heading(self, text: str) -> Report:
        self.parts.append(f"<h2>{html.escape(text)}</h2>")
        return self

    def text(self, markup: str) -> Report:
        """A paragraph (trusted markup written by the report itself)."""
        self.parts.append(f"<p>{markup}</p>")
        return self

    def table(self, table: Table) -> Report:
        self.parts.append(table.html())
        return self

    def charts(self, *charts: LineChart) -> Report:
        """Charts side by side where the page is wide enough."""
        svgs = []
        for chart in charts:
            self._charts += 1
            svgs.append(chart.svg(f"chart{self._charts}"))
        self.parts.append(f'<div class="charts">{"".join(svgs)}</div>')
        return self

    def image(self, name: str, sentence: str, alt: str) -> Report:
        self.parts.append(f'<figure><p class="says">{sentence}</p><img src="{html.escape(name)}" '
                          f'alt="{html.escape(alt)}"></figure>')
        return self

    def html(self, metrics_name: str = "metrics.json") -> str:
        return (f'<!doctype html><html lang="en"><head><meta charset="utf-8">'
                f'<meta name="viewport" content="width=device-width, initial-scale=1">'
                f"<title>{html.escape(self.title)}</title><style>{_STYLE}</style></head><body>"
                f"<h1>{html.escape(self.title)}</h1><p class=\"conclusion\">{self.conclusion}</p>"
                + "".join(self.parts)
                + f'<footer>Every figure on this page, unrounded: <a href="{html.escape(metrics_name)}">'
                f"{html.escape(metrics_name)}</a>.</footer><script>{_TOGGLE}</script></body></html>")

    def write(self, out: Path, metrics_name: str = "metrics.json") -> Path:
        path = Path(out) / "report.html"
        path.write_text(self.html(metrics_name), encoding="utf-8")
        return path


def save_figure(fig: object, out: Path, name: str) -> str:
    """A matplotlib figure as a PNG in ``out`` (tight, 110 dpi); returns its file name."""
    plt = pyplot()
    fig.tight_layout()
    fig.savefig(Path(out) / name, dpi=110)
    plt.close(fig)
    return name

