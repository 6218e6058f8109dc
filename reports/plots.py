"""Small matplotlib plots for the HTML report, each returned as a base64 PNG data URI.

Every function builds one Figure, renders it with the Agg backend (no display, no network) and
closes it, so a report of hundreds of plots holds at most one figure in memory. Inputs are plain
arrays and mappings; times are in seconds, every other quantity in the unit its label names.
"""

from __future__ import annotations

import base64
import io
from collections.abc import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")  # before pyplot: rendering must never need a display

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

__all__ = [
    "DPI",
    "Band",
    "Series",
    "bar_plot",
    "figure_to_data_uri",
    "grouped_scatter_plot",
    "scatter_fit_plot",
    "shorten",
    "spectra_plot",
    "stacked_time_plot",
]

DPI = 80  # small and fast: a report page holds a dozen plots
_MARKERS = ("o", "s", "^")
PNG_PREFIX = "data:image/png;base64,"

# (label, x, y): one line or point cloud of a panel
Series = tuple[str, np.ndarray, np.ndarray]
# (name, unit, time_s, low, high): one channel of a strip chart (low == high: the samples)
Band = tuple[str, str, np.ndarray, np.ndarray, np.ndarray]


def figure_to_data_uri(fig: Figure, dpi: int = DPI) -> str:
    """Render ``fig`` as PNG and close it; returns ``data:image/png;base64,...``."""
    buffer = io.BytesIO()
    try:
        fig.savefig(buffer, format="png", dpi=dpi)
    finally:
        plt.close(fig)
    return PNG_PREFIX + base64.b64encode(buffer.getvalue()).decode("ascii")


def _margins(
    fig: Figure,
    left_in: float = 0.75,
    right_in: float = 0.15,
    top_in: float = 0.35,
    bottom_in: float = 0.5,
    hspace: float = 0.2,
    wspace_in: float = 0.0,
    n_cols: int = 1,
) -> None:
    """Fixed margins in inches (much faster than ``tight_layout``, which draws the figure twice);
    ``wspace_in`` is the gap between ``n_cols`` columns of panels, inches."""
    width, height = fig.get_size_inches()
    available = max(width - left_in - right_in, 1.0)
    panel = max((available - (n_cols - 1) * wspace_in) / n_cols, 0.5)
    fig.subplots_adjust(
        left=min(left_in / width, 0.4),
        right=1 - min(right_in / width, 0.2),
        top=1 - min(top_in / height, 0.3),
        bottom=min(bottom_in / height, 0.45),
        hspace=hspace,
        wspace=wspace_in / panel,
    )


def _empty_note(ax, text: str) -> None:
    ax.text(0.5, 0.5, text, ha="center", va="center", transform=ax.transAxes, color="0.4")
    ax.set_xticks([])
    ax.set_yticks([])


def _decimate(x: np.ndarray, y: np.ndarray, max_points: int) -> tuple[np.ndarray, np.ndarray]:
    """Every k-th point so that at most about ``max_points`` remain (plots need no more)."""
    if len(x) <= max_points:
        return x, y
    step = int(np.ceil(len(x) / max_points))
    return x[::step], y[::step]


def stacked_time_plot(
    panels: Sequence[tuple[str, Sequence[Series]]],
    title: str = "",
    xlabel: str = "time, s",
    width_in: float = 8.0,
    panel_height_in: float = 1.15,
    max_points: int = 3000,
    markers: bool = False,
) -> str:
    """Aligned panels over a shared time axis.

    Args:
        panels: one ``(ylabel, series)`` per panel, top to bottom; each series is
            ``(label, time_s, values)``; a panel without finite data says so.
        title: figure title.
        xlabel: label of the shared x axis (seconds unless told).
        width_in, panel_height_in: figure width and the height of one panel, inches.
        max_points: series longer than this are thinned (every k-th sample) for drawing.
        markers: draw small dots at the samples as well (per-revolution features).
    """
    n = max(len(panels), 1)
    fig, axes = plt.subplots(n, 1, sharex=True, figsize=(width_in, panel_height_in * n + 0.4), squeeze=False)
    for ax, (ylabel, series) in zip(axes[:, 0], panels, strict=False):
        drawn = False
        for label, x, y in series:
            x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
            if not np.isfinite(y).any():
                continue
            x, y = _decimate(x, y, max_points)
            ax.plot(x, y, lw=0.9, label=label, marker="." if markers else None, ms=2)
            drawn = True
        ax.set_ylabel(ylabel, fontsize=7)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
        if not drawn:
            ax.text(0.5, 0.5, "no data", ha="center", va="center", transform=ax.transAxes, color="0.4")
        elif len(series) > 1:
            ax.legend(fontsize=6, loc="upper right", ncol=min(len(series), 4))
    axes[-1, 0].set_xlabel(xlabel, fontsize=8)
    if title:
        fig.suptitle(title, fontsize=9)
    _margins(fig, left_in=0.8, top_in=0.35 if title else 0.15, bottom_in=0.45, hspace=0.12)
    return figure_to_data_uri(fig)


def scatter_fit_plot(
    x: np.ndarray,
    y: np.ndarray,
    lines: Sequence[tuple[str, float, float]],
    xlabel: str,
    ylabel: str,
    title: str = "",
    size_in: tuple[float, float] = (3.6, 2.8),
) -> str:
    """Points ``(x, y)`` and fitted lines ``y = slope * x + intercept``.

    Args:
        x, y: the data, in the units of ``xlabel`` / ``ylabel`` (NaNs are skipped).
        lines: ``(label, slope, intercept)`` per fitted line (slope in y-unit per x-unit); each is
            drawn over the range of the finite x.
        xlabel, ylabel, title: axis labels and title.
        size_in: figure size, inches.
    """
    fig, ax = plt.subplots(figsize=size_in)
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    ok = np.isfinite(x) & np.isfinite(y)
    if ok.any():
        ax.scatter(x[ok], y[ok], s=5, alpha=0.6, color="0.35", label=f"data (n = {int(ok.sum())})")
        grid = np.linspace(float(x[ok].min()), float(x[ok].max()), 2)
        for label, slope, intercept in lines:
            if np.isfinite(slope) and np.isfinite(intercept):
                ax.plot(grid, slope * grid + intercept, lw=1.2, label=label)
        ax.legend(fontsize=6)
    else:
        _empty_note(ax, "no data points")
    ax.set_xlabel(xlabel, fontsize=7)
    ax.set_ylabel(ylabel, fontsize=7)
    ax.tick_params(labelsize=7)
    ax.grid(alpha=0.3)
    if title:
        ax.set_title(title, fontsize=8)
    _margins(fig, left_in=0.75, top_in=0.3 if title else 0.12, bottom_in=0.45)
    return figure_to_data_uri(fig)


def grouped_scatter_plot(
    panels: Sequence[tuple[str, Mapping[str, tuple[np.ndarray, np.ndarray]]]],
    xlabel: str,
    ylabel: str,
    title: str = "",
    panel_size_in: tuple[float, float] = (3.8, 3.0),
    max_points_per_group: int = 2000,
    lines: bool = False,
) -> str:
    """Side-by-side panels, each a scatter of several labelled groups (e.g. one per run).

    Args:
        panels: ``(panel title, {group label: (x, y)})`` per panel.
        xlabel, ylabel: axis labels with units.
        title: figure title.
        panel_size_in: size of one panel, inches.
        max_points_per_group: larger groups are thinned for drawing.
        lines: join each group's points (sorted by x) with a line as well.
    """
    n = max(len(panels), 1)
    legend_in = 1.9  # the shared legend sits right of the panels
    fig, axes = plt.subplots(
        1, n, figsize=(panel_size_in[0] * n + legend_in, panel_size_in[1]), squeeze=False, sharey=True
    )
    colors: dict[str, str] = {}  # one colour (and marker) per group label across the panels
    handles: dict[str, object] = {}
    for ax, (panel_title, groups) in zip(axes[0], panels, strict=False):
        drawn = False
        for label, (gx, gy) in groups.items():
            gx, gy = np.asarray(gx, dtype=np.float64), np.asarray(gy, dtype=np.float64)
            ok = np.isfinite(gx) & np.isfinite(gy)
            if not ok.any():
                continue
            gx, gy = _decimate(gx[ok], gy[ok], max_points_per_group)
            color = colors.setdefault(label, f"C{len(colors) % 10}")
            if lines:
                order = np.argsort(gx)
                (artist,) = ax.plot(gx[order], gy[order], marker="o", ms=3, lw=0.8, color=color)
            else:
                artist = ax.scatter(
                    gx, gy, s=5, alpha=0.6, color=color, marker=_MARKERS[len(colors) // 10 % 3]
                )
            handles.setdefault(label, artist)
            drawn = True
        if not drawn:
            _empty_note(ax, "no data")
        ax.set_title(panel_title, fontsize=8)
        ax.set_xlabel(xlabel, fontsize=7)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel(ylabel, fontsize=7)
    if handles:
        fig.legend(
            list(handles.values()),
            list(handles),
            loc="upper right",
            fontsize=6,
            markerscale=1.5,
            frameon=False,
            ncol=1 + len(handles) // 22,
        )
    if title:
        fig.suptitle(title, fontsize=9)
    _margins(
        fig,
        left_in=0.75,
        right_in=legend_in,
        top_in=0.55 if title else 0.3,
        bottom_in=0.45,
        wspace_in=0.2,
        n_cols=n,
    )
    return figure_to_data_uri(fig)


def bar_plot(
    categories: Sequence[str],
    values: Mapping[str, Sequence[float]],
    ylabel: str,
    title: str = "",
    errors: Mapping[str, Sequence[float]] | None = None,
    height_in: float = 3.0,
) -> str:
    """Grouped bars: one group per category, one bar per key of ``values``.

    Args:
        categories: the x categories (e.g. run ids), drawn rotated.
        values: ``{series label: one value per category}`` (NaN draws no bar).
        ylabel: y axis label with unit.
        title: figure title.
        errors: optional ``{series label: one error bar half-length per category}``.
        height_in: figure height, inches (width grows with the number of categories).
    """
    k = max(len(values), 1)
    width = 0.8 / k
    fig, ax = plt.subplots(figsize=(max(4.0, 0.45 * len(categories) + 1.5), height_in))
    pos = np.arange(len(categories))
    for i, (label, vals) in enumerate(values.items()):
        err = None if errors is None else np.asarray(errors.get(label, []), dtype=np.float64)
        ax.bar(
            pos + (i - (k - 1) / 2) * width,
            np.asarray(vals, dtype=np.float64),
            width,
            yerr=err if err is not None and len(err) == len(pos) else None,
            label=label,
            capsize=2,
        )
    ax.set_xticks(pos)
    ax.set_xticklabels(categories, rotation=60, ha="right", fontsize=6)
    ax.set_ylabel(ylabel, fontsize=7)
    ax.tick_params(axis="y", labelsize=7)
    ax.grid(alpha=0.3, axis="y")
    if len(values) > 1:
        ax.legend(fontsize=6)
    if title:
        ax.set_title(title, fontsize=8)
    longest = max((len(str(c)) for c in categories), default=1)
    _margins(fig, left_in=0.6, top_in=0.3 if title else 0.12, bottom_in=0.3 + 0.045 * longest)
    return figure_to_data_uri(fig)


def spectra_plot(
    panels: Sequence[tuple[str, Sequence[tuple[str, np.ndarray, np.ndarray, Sequence[float]]]]],
    f_max_hz: float = 400.0,
    title: str = "",
    panel_size_in: tuple[float, float] = (4.0, 2.8),
) -> str:
    """Spectrum envelopes with their modes marked, one panel per wheel.

    Args:
        panels: ``(panel title, [(label, freq_hz, power_db, mode freqs, Hz), ...])``; power in dB
            re 1 (m/s^2)^2/Hz.
        f_max_hz: upper end of the frequency axis, Hz.
        title: figure title.
        panel_size_in: size of one panel, inches.
    """
    n = max(len(panels), 1)
    fig, axes = plt.subplots(1, n, figsize=(panel_size_in[0] * n, panel_size_in[1]), squeeze=False)
    for ax, (panel_title, curves) in zip(axes[0], panels, strict=False):
        for label, freq, power, mode_freqs in curves:
            freq, power = np.asarray(freq, dtype=np.float64), np.asarray(power, dtype=np.float64)
            keep = freq <= f_max_hz
            (line,) = ax.plot(freq[keep], power[keep], lw=0.9, label=label)
            marks = np.asarray(mode_freqs, dtype=np.float64)
            if len(marks):
                ax.plot(marks, np.interp(marks, freq, power), "v", ms=4, color=line.get_color())
        if curves:
            ax.legend(fontsize=5, ncol=1 + len(curves) // 8)
        else:
            _empty_note(ax, "no steady window")
        ax.set_title(panel_title, fontsize=8)
        ax.set_xlabel("frequency, Hz", fontsize=7)
        ax.set_ylabel("envelope, dB re 1 (m/s²)²/Hz", fontsize=7)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
    if title:
        fig.suptitle(title, fontsize=9)
    _margins(fig, left_in=0.7, top_in=0.55 if title else 0.3, bottom_in=0.45, wspace_in=0.8, n_cols=n)
    return figure_to_data_uri(fig)


def shorten(text: str, max_chars: int) -> str:
    """``text`` cut in the middle (``…``) to at most ``max_chars`` characters: both ends stay readable."""
    if len(text) <= max_chars:
        return text
    head = (max_chars - 1) // 2
    return text[:head] + "…" + text[len(text) - (max_chars - 1 - head) :]
