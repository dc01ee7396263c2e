"""REPRODUCTION.md's SVG figures (ilpo.paper.figures): valid SVG, the data drawn where it
belongs."""

from __future__ import annotations

import itertools
import math
import xml.etree.ElementTree as ET

import pytest

from ilpo.paper.figures import Reference, Series, band_chart, group_series, nice_ticks
from ilpo.sweeps.runner import Band

SVG = "{http://www.w3.org/2000/svg}"


def _points(element: ET.Element, attribute: str = "points") -> list[tuple[float, float]]:
    return [tuple(map(float, p.split(","))) for p in element.get(attribute, "").split()]  # type: ignore[misc]


@pytest.mark.parametrize(
    ("low", "high", "expected"),
    [
        (-200.0, -106.7, [-200, -150, -100]),
        (0.0, 1000.0, [0, 500, 1000]),
        (1.0, 5.0, [1, 2, 3, 4, 5]),
        (0.013, 0.9, [0.0, 0.5, 1.0]),
        (3.0, 3.0, [3.0]),
    ],
)
def test_ticks_are_round_and_cover_the_range(
    low: float, high: float, expected: list[float]
) -> None:
    ticks = nice_ticks(low, high)
    assert ticks == expected
    assert ticks[0] <= low and ticks[-1] >= high
    steps = {round(b - a, 9) for a, b in itertools.pairwise(ticks)}
    assert len(steps) <= 1  # evenly spaced
    assert len(steps) == (0 if low == high else 1)  # a range gets at least two ticks
    for step in steps:
        mantissa = step / 10 ** math.floor(math.log10(step))
        assert round(mantissa, 6) in (1, 2, 5, 10)


def test_a_band_chart_draws_each_series_inside_the_plot() -> None:
    up = Band(steps=[0, 500, 1000], mean=[-200.0, -150.0, -120.0], std=[0.0, 10.0, 5.0], n=[3] * 3)
    flat = Band(steps=[0, 500, 1000], mean=[-200.0, -200.0, float("nan")], std=[0.0] * 3, n=[3] * 3)
    svg = band_chart(
        "Return <MountainCar>",
        "steps",
        "return",
        [
            Series("ILPO-MP deterministic", "#2ca02c", up),
            Series("ILPO deterministic", "#1f77b4", flat),
        ],
        [Reference("deterministic expert", -106.7), Reference("random", -200.0)],
    )
    root = ET.fromstring(svg)  # well-formed, the title escaped
    assert root.find(f"{SVG}title").text == "Return <MountainCar>"  # type: ignore[union-attr]
    width, height = float(root.get("width", 0)), float(root.get("height", 0))
    lines = {e.get("data-series"): e for e in root.iter(f"{SVG}polyline")}
    assert set(lines) == {"ILPO-MP deterministic", "ILPO deterministic"}
    rising = _points(lines["ILPO-MP deterministic"])
    assert len(rising) == 3 and len(_points(lines["ILPO deterministic"])) == 2  # NaN left out
    assert all(0 < x < width and 0 < y < height for x, y in rising)
    assert rising[0][0] < rising[1][0] < rising[2][0]  # steps left to right
    assert rising[0][1] > rising[1][1] > rising[2][1]  # higher returns drawn higher
    refs = {e.get("data-reference"): e for e in root.iter(f"{SVG}line") if e.get("data-reference")}
    assert set(refs) == {"deterministic expert", "random"}
    # the expert's line lies above the best mean, the random one on the flat series
    assert float(refs["deterministic expert"].get("y1", 0)) < rising[2][1]
    assert float(refs["random"].get("y1", 0)) == pytest.approx(
        _points(lines["ILPO deterministic"])[0][1]
    )
    assert band_chart("t", "x", "y", [Series("a", "#000", up)]) == band_chart(
        "t", "x", "y", [Series("a", "#000", up)]
    )  # a pure function: committed figures can be checked against their data


def test_a_chart_without_data_says_so() -> None:
    svg = band_chart("empty", "x", "y", [Series("a", "#000", Band())])
    root = ET.fromstring(svg)
    assert not list(root.iter(f"{SVG}polyline"))
    assert "no data yet" in svg


def test_group_series_keeps_the_dashboard_colours_and_skips_missing_bands() -> None:
    band = Band(steps=[0], mean=[1.0], std=[0.0], n=[1])
    rows = [
        ("ilpo-deterministic", "ilpo", "deterministic", "ILPO deterministic"),
        ("ilpo-mp-noisy", "ilpo-mp", "noisy", "ILPO-MP noisy"),
        ("other", "ilpo", "custom", "ILPO custom"),
    ]
    series = group_series(rows, {"ilpo-deterministic": band, "other": band})
    assert [(s.label, s.color) for s in series] == [
        ("ILPO deterministic", "#1f77b4"),
        ("ILPO custom", "#16a34a"),  # no dashboard colour: the palette by its row
    ]
