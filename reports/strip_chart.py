"""Strip charts as SVG: many channels over one time axis, each in its own band scaled to its range.

Drawn as vector polylines straight from the arrays (no figure library): a page with hundreds of
channels renders in milliseconds, stays sharp at any zoom, and is embedded as a data URI like the
other plots. Times are in seconds; every other quantity in the unit its band names.
"""

from __future__ import annotations

import base64
import math
from collections.abc import Sequence
from html import escape

import numpy as np

from reports.plots import Band, shorten

SVG_PREFIX = "data:image/svg+xml;base64,"
HEADER_BANDS = 0.7  # height of a group's title row, in bands
TALL_BANDS = 14  # a chart taller than this has its time axis labelled on top as well
LEFT_PX, RIGHT_PX = 200, 150  # label columns: channel names on the left, ranges on the right
TOP_PX, BOTTOM_PX, TITLE_PX = 10, 34, 18
FEW_POINTS = 60  # a band with at most this many samples shows them as dots too
COLOURS = (
    "#1f77b4",
    "#ff7f0e",
    "#2ca02c",
    "#d62728",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#7f7f7f",
    "#bcbd22",
    "#17becf",
)
FONT = "font-family:Helvetica,Arial,sans-serif"


def range_text(low: np.ndarray, high: np.ndarray, unit: str) -> str:
    """``lo … hi unit`` of a band (``= v unit`` for a constant), 4 significant digits."""
    lo, hi = float(np.nanmin(low)), float(np.nanmax(high))
    text = f"= {lo:.4g}" if lo == hi else f"{lo:.4g} … {hi:.4g}"
    return f"{text} {unit}".rstrip()


def nice_ticks(lo: float, hi: float, count: int = 8) -> np.ndarray:
    """About ``count`` round tick values (1, 2, 2.5 or 5 times a power of ten apart) in [lo, hi]."""
    if not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo:
        return np.array([lo]) if math.isfinite(lo) else np.zeros(0)
    raw = (hi - lo) / max(count, 1)
    power = 10.0 ** math.floor(math.log10(raw))
    step = next(m * power for m in (1.0, 2.0, 2.5, 5.0, 10.0) if m * power >= raw)
    first = math.ceil(lo / step - 1e-9) * step
    return first + step * np.arange(math.floor((hi - first) / step + 1e-9) + 1)


def _tick_label(value: float, step: float) -> str:
    decimals = max(0, -math.floor(math.log10(step))) if step > 0 else 0
    return f"{value:.{decimals}f}"


def _text(x: float, y: float, content: str, size: float, anchor: str = "start", bold: bool = False) -> str:
    weight = ' font-weight="bold"' if bold else ""
    return (
        f'<text x="{x:.1f}" y="{y:.1f}" text-anchor="{anchor}" font-size="{size}"{weight}>'
        f"{escape(content)}</text>"
    )


def _line(x1: float, y1: float, x2: float, y2: float, stroke: str) -> str:
    return f'<line x1="{x1:.1f}" y1="{y1:.1f}" x2="{x2:.1f}" y2="{y2:.1f}" stroke="{stroke}"/>'


def _points(x: np.ndarray, y: np.ndarray) -> str:
    return " ".join(f"{a:.1f},{b:.1f}" for a, b in zip(x, y, strict=True))


def _band_svg(band: Band, top: float, height: float, x_of, colour: str, range_x: float) -> list[str]:
    """The SVG elements of one channel in the band ``top .. top + height`` (pixels); its range is
    written at ``range_x``."""
    name, unit, t_s, low, high = band
    t_s, low, high = (np.asarray(a, dtype=np.float64) for a in (t_s, low, high))
    parts = []
    finite = np.isfinite(low) & np.isfinite(high) & np.isfinite(t_s)
    if finite.any():
        lo, hi = float(np.min(low[finite])), float(np.max(high[finite]))
        span = hi - lo

        def y_of(v: np.ndarray) -> np.ndarray:
            if span <= 0:
                return np.full(len(v), top + height / 2)
            return top + height * (0.9 - 0.8 * (v - lo) / span)

        t, a, b = t_s[finite], low[finite], high[finite]
        if np.array_equal(a, b):  # the samples: joined across gaps
            x, y = x_of(t), y_of(a)
            if len(x) <= FEW_POINTS:
                parts += [
                    f'<circle cx="{p:.1f}" cy="{q:.1f}" r="1.6" fill="{colour}"/>'
                    for p, q in zip(x, y, strict=True)
                ]
        else:  # a min/max envelope: zigzag between each bin's min and max
            x, y = np.repeat(x_of(t), 2), y_of(np.column_stack([a, b]).ravel())
        parts.append(f'<polyline fill="none" stroke="{colour}" stroke-width="0.9" points="{_points(x, y)}"/>')
        label = range_text(low[finite], high[finite], unit)
    else:
        label = "no finite values"
    middle = top + height / 2 + 3.5
    parts.append(_text(LEFT_PX - 6, middle, shorten(name, 34), 10, "end"))
    parts.append(_text(range_x, middle, label, 9.5))
    return parts


def strip_chart(
    groups: Sequence[tuple[str, Sequence[Band]]],
    title: str = "",
    xlabel: str = "time, s",
    width_px: int = 1150,
    band_px: int = 28,
) -> str:
    """Many channels over one time axis as an SVG data URI, each channel in its own band.

    The channel name is on the left of its band, its range (``min … max unit``) on the right; a
    group with a title (a stream) starts with a title row. Where a band's ``low`` and ``high``
    differ (the min and max of time bins) a line zigzags between them, which at one bin per pixel
    fills the envelope; otherwise the samples are joined (with dots where there are few).

    Args:
        groups: ``(group title or "", bands)`` top to bottom; a band is ``(name, unit, time_s, low,
            high)`` with ``low``/``high`` in ``unit`` (equal arrays: the samples themselves).
        title: chart title.
        xlabel: label of the time axis (seconds unless told).
        width_px, band_px: chart width and the height of one band, pixels.
    """
    rows = sum(len(b) + (HEADER_BANDS if name else 0.0) for name, b in groups) or 1.0
    tall = rows > TALL_BANDS
    plot_top = TOP_PX + (TITLE_PX if title else 0) + (16 if tall else 0)
    plot_height = rows * band_px
    height = plot_top + plot_height + BOTTOM_PX
    plot_width = width_px - LEFT_PX - RIGHT_PX
    times = [np.asarray(band[2], dtype=np.float64) for _, bands in groups for band in bands]
    finite = [t[np.isfinite(t)] for t in times]
    t0 = min((float(t.min()) for t in finite if len(t)), default=0.0)
    t1 = max((float(t.max()) for t in finite if len(t)), default=1.0)
    if t1 <= t0:
        t0, t1 = t0 - 0.5, t0 + 0.5

    def x_of(t: np.ndarray) -> np.ndarray:
        return LEFT_PX + (t - t0) / (t1 - t0) * plot_width

    body: list[str] = []
    ticks = nice_ticks(t0, t1)
    step = float(ticks[1] - ticks[0]) if len(ticks) > 1 else 1.0
    bottom = plot_top + plot_height
    right = LEFT_PX + plot_width
    for tick in ticks:
        x = float(x_of(np.array([tick]))[0])
        label = _tick_label(float(tick), step)
        body.append(_line(x, plot_top, x, bottom, "#e4e4e4"))
        body.append(_text(x, bottom + 13, label, 9.5, "middle"))
        if tall:
            body.append(_text(x, plot_top - 4, label, 9.5, "middle"))
    top, colour = float(plot_top), 0
    for name, bands in groups:
        if name:
            head = HEADER_BANDS * band_px
            if top > plot_top:
                body.append(_line(8, top, right, top, "#666"))
            body.append(_text(LEFT_PX - 6, top + head - 5, shorten(name, 30), 10, "end", bold=True))
            top += head
        for band in bands:
            if top > plot_top:
                body.append(_line(LEFT_PX, top, right, top, "#ddd"))
            body += _band_svg(band, top, band_px, x_of, COLOURS[colour % len(COLOURS)], right + 6)
            colour += 1
            top += band_px
    frame = (
        f'<rect x="{LEFT_PX}" y="{plot_top}" width="{plot_width}" height="{plot_height}" '
        'fill="none" stroke="#333"/>'
    )
    head = _text(width_px / 2, TOP_PX + 11, title, 11, "middle") if title else ""
    xlabel_svg = _text(LEFT_PX + plot_width / 2, bottom + 28, xlabel, 10, "middle")
    svg = (
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{width_px}" height="{height:.0f}" '
        f'viewBox="0 0 {width_px} {height:.0f}" style="{FONT}">'
        f'<rect width="100%" height="100%" fill="white"/>{head}{"".join(body)}{frame}{xlabel_svg}</svg>'
    )
    return SVG_PREFIX + base64.b64encode(svg.encode("utf-8")).decode("ascii")
