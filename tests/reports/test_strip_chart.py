"""The SVG strip chart: one band per channel, its line where the data is, its name and range beside it."""

from __future__ import annotations

import base64
from xml.etree import ElementTree

import numpy as np
import pytest

from reports.strip_chart import SVG_PREFIX, nice_ticks, range_text, strip_chart

SVG = "{http://www.w3.org/2000/svg}"


def _svg(uri: str) -> ElementTree.Element:
    assert uri.startswith(SVG_PREFIX)
    return ElementTree.fromstring(base64.b64decode(uri[len(SVG_PREFIX) :]))


def _points(line: ElementTree.Element) -> np.ndarray:
    return np.array([[float(v) for v in p.split(",")] for p in line.get("points").split()])


def test_each_band_is_drawn_inside_its_own_row_across_the_time_axis():
    t = np.linspace(0.0, 10.0, 500)
    bands = [("speed", "m/s", t, np.sin(t), np.sin(t)), ("torque", "N m", t, 100 * t, 100 * t)]
    svg = _svg(strip_chart([("CAN", bands)], xlabel="time, s", band_px=30))
    lines = list(svg.iter(f"{SVG}polyline"))
    assert len(lines) == 2
    first, second = (_points(line) for line in lines)
    assert first[:, 1].max() < second[:, 1].min()  # the first band above the second
    assert second[:, 1].max() - second[:, 1].min() == pytest.approx(0.8 * 30, abs=0.2)  # 80 % of a band
    assert first[0, 0] == pytest.approx(second[0, 0]) and first[-1, 0] == pytest.approx(second[-1, 0])
    assert np.all(np.diff(second[:, 0]) > 0)
    assert second[-1, 1] == second[:, 1].min() < second[0, 1]  # the largest torque drawn highest (smallest y)
    texts = [e.text for e in svg.iter(f"{SVG}text")]
    assert {"CAN", "speed", "torque", "time, s", "0 … 1000 N m"} <= set(texts)
    assert {"0", "2", "4", "6", "8", "10"} <= set(texts)


def test_an_envelope_zigzags_between_bin_minima_and_maxima_and_few_samples_get_dots():
    t = np.arange(4.0)
    svg = _svg(strip_chart([("", [("x", "V", t, np.zeros(4), np.ones(4)), ("y", "", t, t, t)])]))
    zigzag = _points(next(svg.iter(f"{SVG}polyline")))
    assert len(zigzag) == 8 and np.all(zigzag[0::2, 1] > zigzag[1::2, 1])  # min below max at each bin
    assert len(list(svg.iter(f"{SVG}circle"))) == 4


def test_gaps_are_skipped_and_a_band_without_values_says_so():
    t = np.arange(10.0)
    values = np.where(t % 3 == 0, np.nan, t)
    svg = _svg(
        strip_chart([("", [("gappy", "", t, values, values), ("empty", "", t, t * np.nan, t * np.nan)])])
    )
    (line,) = svg.iter(f"{SVG}polyline")
    assert len(_points(line)) == 6
    assert "no finite values" in [e.text for e in svg.iter(f"{SVG}text")]


def test_ticks_are_round_and_inside_the_range():
    assert list(nice_ticks(0.0, 10.0)) == [0, 2, 4, 6, 8, 10]
    ticks = nice_ticks(0.013, 0.97)
    assert ticks[0] >= 0.013 and ticks[-1] <= 0.97 and 4 <= len(ticks) <= 10
    assert np.allclose(np.diff(ticks), ticks[1] - ticks[0])
    assert range_text(np.array([2.0]), np.array([2.0]), "bar") == "= 2 bar"
