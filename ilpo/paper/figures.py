"""Mean +- std band charts as standalone SVG: REPRODUCTION.md's figures, drawn from the same
data as the dashboard's Paper page (``ilpo.paper.claims.SweepRef``'s bands), with no plotting
library and no browser, so that the report's command writes them wherever it runs.

The output is a pure function of its input (fixed number formatting, no timestamps), so a
test can check that the committed figures are the ones the committed data gives.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from html import escape
from pathlib import Path

from ilpo.sweeps.runner import Band

COLORS_FILE = Path(__file__).resolve().parents[1] / "assets" / "colors.json"
"""The colours of the figures and of the dashboard (served as /js/colors.json): the paper's per
(method, expert), ILPO blue/orange (deterministic/noisy), ILPO-MP green/red, guided
purple/brown, and a palette for anything else."""
_COLORS = json.loads(COLORS_FILE.read_text())
GROUP_COLORS: dict[str, str] = _COLORS["groups"]
PALETTE: list[str] = _COLORS["palette"]

WIDTH, HEIGHT = 760, 300
LEFT, RIGHT, TOP, BOTTOM = 60, 250, 30, 45  # margins: the legend sits right of the plot


@dataclass(frozen=True)
class Series:
    """One band of a chart: its legend label, colour and data."""

    label: str
    color: str
    band: Band


@dataclass(frozen=True)
class Reference:
    """A horizontal dashed line (an expert's or a random policy's return)."""

    label: str
    value: float


def group_color(method: str, expert: str, index: int) -> str:
    return GROUP_COLORS.get(f"{method}|{expert}", PALETTE[index % len(PALETTE)])


def nice_ticks(low: float, high: float, count: int = 5) -> list[float]:
    """Round tick values from at or below ``low`` to at or above ``high`` (steps of 1, 2 or 5
    times a power of ten): the axis spans them, so its ends are labelled."""
    if not (math.isfinite(low) and math.isfinite(high)) or high <= low:
        return [low] if math.isfinite(low) else []
    raw = (high - low) / max(1, count - 1)
    power = 10 ** math.floor(math.log10(raw))
    step = next(m * power for m in (1, 2, 5, 10) if m * power >= raw)
    first = math.floor(low / step + 1e-9)
    last = math.ceil(high / step - 1e-9)
    return [round(i * step, 10) for i in range(first, last + 1)]


def _num(value: float) -> str:
    """Coordinates with one decimal: small files, no float noise between runs."""
    text = f"{value:.1f}"
    return "0.0" if text == "-0.0" else text


def _label(value: float) -> str:
    if value == 0:
        return "0"
    if abs(value) >= 10_000:
        return f"{value / 1000:g}k"
    return f"{value:g}"


def _finite(band: Band) -> list[tuple[int, float, float]]:
    return [
        (x, m, s)
        for x, m, s in zip(band.steps, band.mean, band.std, strict=False)
        if math.isfinite(m) and math.isfinite(s)
    ]


def band_chart(
    title: str,
    x_label: str,
    y_label: str,
    series: Sequence[Series],
    references: Sequence[Reference] = (),
) -> str:
    """An SVG document: per series a mean line over its +-1 std band; dashed references."""
    points = {s.label: _finite(s.band) for s in series}
    xs = [x for pts in points.values() for x, _, _ in pts]
    ys = [v for pts in points.values() for _, m, s in pts for v in (m - s, m + s)]
    ys += [r.value for r in references if math.isfinite(r.value)]
    plot_w, plot_h = WIDTH - LEFT - RIGHT, HEIGHT - TOP - BOTTOM
    out = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{WIDTH}" height="{HEIGHT}" '
        f'viewBox="0 0 {WIDTH} {HEIGHT}" font-family="sans-serif" font-size="11">',
        f"<title>{escape(title)}</title>",
        f'<rect width="{WIDTH}" height="{HEIGHT}" fill="#ffffff"/>',
        f'<text x="{LEFT}" y="18" font-size="13">{escape(title)}</text>',
    ]
    if not xs:
        out.append(
            f'<text x="{LEFT + plot_w / 2}" y="{TOP + plot_h / 2}" text-anchor="middle" '
            'fill="#6b7280">no data yet</text>'
        )
        return "\n".join([*out, "</svg>"]) + "\n"
    x_ticks = nice_ticks(min(xs), max(xs))
    y_ticks = nice_ticks(min(ys), max(ys))
    x0, x1 = min([*xs, *x_ticks]), max([*xs, *x_ticks])
    y0, y1 = min([*ys, *y_ticks]), max([*ys, *y_ticks])
    if x1 == x0:
        x0, x1 = x0 - 1, x1 + 1
    if y1 == y0:
        y0, y1 = y0 - 1, y1 + 1

    def px(x: float) -> str:
        return _num(LEFT + (x - x0) / (x1 - x0) * plot_w)

    def py(y: float) -> str:
        return _num(TOP + (y1 - y) / (y1 - y0) * plot_h)

    bottom, right = TOP + plot_h, LEFT + plot_w
    for t in y_ticks:
        out.append(
            f'<line x1="{LEFT}" x2="{right}" y1="{py(t)}" y2="{py(t)}" stroke="#e5e7eb"/>'
            f'<text x="{LEFT - 6}" y="{py(t)}" dy="4" text-anchor="end">{_label(t)}</text>'
        )
    for t in x_ticks:
        out.append(f'<text x="{px(t)}" y="{bottom + 16}" text-anchor="middle">{_label(t)}</text>')
    out += [
        f'<rect x="{LEFT}" y="{TOP}" width="{plot_w}" height="{plot_h}" fill="none" '
        'stroke="#9ca3af"/>',
        f'<text x="{LEFT + plot_w / 2}" y="{HEIGHT - 8}" text-anchor="middle">'
        f"{escape(x_label)}</text>",
        f'<text transform="translate(14 {TOP + plot_h / 2}) rotate(-90)" text-anchor="middle">'
        f"{escape(y_label)}</text>",
    ]
    legend_y = TOP + 4
    for s in series:
        pts = points[s.label]
        if not pts:
            continue
        upper = " ".join(f"{px(x)},{py(m + sd)}" for x, m, sd in pts)
        lower = " ".join(f"{px(x)},{py(m - sd)}" for x, m, sd in reversed(pts))
        line = " ".join(f"{px(x)},{py(m)}" for x, m, _ in pts)
        out += [
            f'<polygon points="{upper} {lower}" fill="{s.color}" fill-opacity="0.15" '
            'stroke="none"/>',
            f'<polyline points="{line}" fill="none" stroke="{s.color}" stroke-width="2" '
            f'data-series="{escape(s.label)}"/>',
        ]
    for r in references:
        if math.isfinite(r.value):
            out.append(
                f'<line x1="{LEFT}" x2="{right}" y1="{py(r.value)}" y2="{py(r.value)}" '
                f'stroke="#374151" stroke-dasharray="5 4" data-reference="{escape(r.label)}"/>'
            )
    for s in series:
        if not points[s.label]:
            continue
        out.append(
            f'<line x1="{right + 12}" x2="{right + 32}" y1="{legend_y}" y2="{legend_y}" '
            f'stroke="{s.color}" stroke-width="3"/>'
            f'<text x="{right + 38}" y="{legend_y}" dy="4">{escape(s.label)}</text>'
        )
        legend_y += 16
    for r in references:
        if math.isfinite(r.value):
            out.append(
                f'<line x1="{right + 12}" x2="{right + 32}" y1="{legend_y}" y2="{legend_y}" '
                'stroke="#374151" stroke-dasharray="5 4"/>'
                f'<text x="{right + 38}" y="{legend_y}" dy="4">{escape(r.label)} '
                f"({_label(round(r.value, 1))})</text>"
            )
            legend_y += 16
    return "\n".join([*out, "</svg>"]) + "\n"


def group_series(
    groups: Sequence[tuple[str, str, str, str]], bands: Mapping[str, Band]
) -> list[Series]:
    """Series for (group key, method, expert, label) rows, in their order, where a band exists."""
    return [
        Series(label, group_color(method, expert, i), bands[key])
        for i, (key, method, expert, label) in enumerate(groups)
        if key in bands
    ]
