"""The vibration family in the report: a run-page section (issue 13; seeds 002 §4 and 000 §2.2).

Pure functions over pandas frames (the pipeline loads them; reports read no files), each one run's rows
with its ``wheel`` column (FL/FR/RL/RR):

- ``modes``: ``features/vibration_modes`` (``time_ns``, ns; ``method`` ``fft`` / ``ar2_rls`` /
  ``kalman``; ``freq_hz``, the torsional mode, Hz; ``power_db``, dB);
- ``offsets``: ``features/tooth_offsets`` (``tooth``; ``offset``, 1; ``edge_offset_rad``, rad;
  ``first_harmonic_ratio``, 1);
- ``psd``: ``features/corner_psd`` (``time_ns``, ns; ``peak_hz``, Hz; ``peak``, (m/s^2)^2/Hz;
  ``peak_loss``, the fraction of the calibration's PSD peak lost);
- ``alarms``: ``features/vibration_alarms`` (``event`` ``deflation`` / ``imbalance``, ``detected_ns``,
  ``estimate``, ``method``, ``surface``);
- ``truth``: the truth signals (``time_ns`` on the features' clock, ``<W>_torsional_mode_hz`` and
  ``<W>_unsprung_resonance_hz``, Hz) and ``teeth`` the true tooth errors (``wheel``, ``tooth``,
  ``error_rad``, rad), where the run has ground truth.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from reports import plots
from reports.markup import figure, frame_to_html, note, scroll

WHEELS = ("FL", "FR", "RL", "RR")
METHODS = ("fft", "ar2_rls", "kalman")
METHOD_COLOURS = {"fft": "#1f77b4", "ar2_rls": "#d62728", "kalman": "#2ca02c"}
ALARM_COLOURS = {
    "fft": "#1f77b4",
    "ar2_rls": "#d62728",
    "kalman": "#2ca02c",
    "quarter_car": "#8e44ad",
    "tooth_pattern": "#e67e22",
}
WHEEL_COLOURS = {"FL": "C0", "FR": "C1", "RL": "C2", "RR": "C9"}
PSD_LOSS_WARN = 0.5  # the family's default alarm level of the PSD peak loss (fraction), drawn
FIG_WIDTH_IN = 16.0  # the width of a report page (1280 px at plots.DPI), as reports.tpms
PANEL_HEIGHT_IN = 1.45
LEGEND_IN = 1.9  # right margin that holds the legends, outside the data
LONG_RUN_S = 600.0  # runs longer than this get their time axes in min
MAX_POINTS = 4000
MRAD_PER_RAD = 1e3
LOSS_AXIS_MIN = -1.0  # the PSD peak loss axis stops here (a peak doubled): larger gains are cut off


@dataclass(frozen=True)
class _Clock:
    """The time axis of the section's figures: from the first vibration row (``t0_ns``) in s or, for
    runs over ``LONG_RUN_S``, in min."""

    t0_ns: int
    scale_s: float
    unit: str
    span: float  # in ``unit``

    @classmethod
    def of(cls, times_ns: Sequence[np.ndarray]) -> _Clock:
        t = np.concatenate([np.asarray(x, dtype=np.int64) for x in times_ns] or [np.zeros(0, np.int64)])
        if not len(t):
            return cls(0, 1.0, "s", 0.0)
        span_s = (int(t.max()) - int(t.min())) / 1e9
        scale, unit = (60.0, "min") if span_s > LONG_RUN_S else (1.0, "s")
        return cls(int(t.min()), scale, unit, span_s / scale)

    def at(self, t_ns: np.ndarray | pd.Series) -> np.ndarray:
        return (np.asarray(t_ns, dtype=np.int64) - self.t0_ns) / 1e9 / self.scale_s

    @property
    def label(self) -> str:
        return f"time from the run's first vibration estimate, {self.unit}"


def _wheels(*frames: pd.DataFrame) -> list[str]:
    found = {str(w) for f in frames if not f.empty and "wheel" in f for w in f["wheel"]}
    return [w for w in WHEELS if w in found] + sorted(found - set(WHEELS))


def _thin(t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    step = max(1, int(np.ceil(len(t) / MAX_POINTS)))
    return t[::step], y[::step]


def _legend_outside(ax) -> None:
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        unique = dict(zip(labels, handles, strict=True))
        ax.legend(
            list(unique.values()),
            list(unique),
            loc="upper left",
            bbox_to_anchor=(1.005, 1.0),
            fontsize=6,
            frameon=False,
            borderaxespad=0.0,
        )


def _style(ax, ylabel: str) -> None:
    ax.set_ylabel(ylabel, fontsize=7)
    ax.tick_params(labelsize=7)
    ax.grid(alpha=0.3)
    _legend_outside(ax)


def _panels(n: int, sharex: bool = True) -> tuple[plt.Figure, np.ndarray, float]:
    height = PANEL_HEIGHT_IN * max(n, 1) + 0.8
    fig, axes = plt.subplots(max(n, 1), 1, sharex=sharex, figsize=(FIG_WIDTH_IN, height), squeeze=False)
    return fig, axes[:, 0], height


def _finish(fig: plt.Figure, height: float, title: str) -> str:
    fig.suptitle(title, fontsize=9)
    fig.subplots_adjust(
        left=0.9 / FIG_WIDTH_IN,
        right=1.0 - LEGEND_IN / FIG_WIDTH_IN,
        top=1.0 - 0.35 / height,
        bottom=0.45 / height,
        hspace=0.25,
    )
    return plots.figure_to_data_uri(fig)


def _alarm_marks(ax, alarms: pd.DataFrame, clock: _Clock, wheel: str | None, methods: Sequence[str]) -> None:
    """Vertical lines at the alarms of ``wheel`` (None: every wheel) by ``methods``."""
    if alarms.empty:
        return
    pick = alarms[alarms["method"].isin(list(methods))]
    if wheel is not None:
        pick = pick[pick["wheel"].astype(str) == wheel]
    for t, method, event in zip(clock.at(pick["detected_ns"]), pick["method"], pick["event"], strict=True):
        colour = ALARM_COLOURS.get(str(method), "0.2")
        ax.axvline(float(t), color=colour, lw=1.0, alpha=0.85, ls="-.", label=f"alarm: {event} ({method})")


def _mode_figure(modes: pd.DataFrame, alarms: pd.DataFrame, truth: pd.DataFrame | None, clock: _Clock) -> str:
    """The torsional mode per wheel: the three methods, the true mode dashed, the alarms."""
    wheels = _wheels(modes)
    fig, axes, height = _panels(len(wheels))
    for ax, wheel in zip(axes, wheels, strict=True):
        mine = modes[modes["wheel"].astype(str) == wheel].sort_values("time_ns", kind="stable")
        for method in METHODS:
            rows = mine[mine["method"] == method]
            if rows.empty:
                continue
            t, f = _thin(clock.at(rows["time_ns"]), rows["freq_hz"].to_numpy(np.float64))
            style = {"marker": "o", "ms": 3.5, "lw": 0.8} if method == "fft" else {"lw": 0.9}
            ax.plot(t, f, color=METHOD_COLOURS[method], label=method, **style)
        column = f"{wheel}_torsional_mode_hz"
        if truth is not None and column in truth:
            ax.plot(clock.at(truth["time_ns"]), truth[column], "k--", lw=1.2, label="true mode")
        _alarm_marks(ax, alarms, clock, wheel, METHODS)
        _style(ax, f"mode {wheel}\nHz")
    axes[-1].set_xlim(0.0, max(clock.span, 1e-9))
    axes[-1].set_xlabel(clock.label, fontsize=8)
    return _finish(fig, height, "torsional mode per wheel")


def _psd_figure(psd: pd.DataFrame, alarms: pd.DataFrame, truth: pd.DataFrame | None, clock: _Clock) -> str:
    """Per corner: the hub PSD peak loss with the alarm level, and the peak's frequency (with the true
    unsprung resonance dashed)."""
    fig, (loss_ax, freq_ax), height = _panels(2)
    for wheel in _wheels(psd):
        rows = psd[psd["wheel"].astype(str) == wheel].sort_values("time_ns", kind="stable")
        t = clock.at(rows["time_ns"])
        colour = WHEEL_COLOURS.get(wheel, "0.3")
        loss_ax.plot(t, rows["peak_loss"].to_numpy(np.float64), color=colour, lw=1.0, marker=".", label=wheel)
        freq_ax.plot(t, rows["peak_hz"].to_numpy(np.float64), color=colour, lw=1.0, marker=".", label=wheel)
        column = f"{wheel}_unsprung_resonance_hz"
        if truth is not None and column in truth:
            freq_ax.plot(
                clock.at(truth["time_ns"]),
                truth[column],
                ls="--",
                color=colour,
                lw=1.0,
                label=f"true {wheel}",
            )
    losses = psd["peak_loss"].to_numpy(np.float64)
    losses = losses[np.isfinite(losses)]
    if len(losses) and float(losses.min()) < LOSS_AXIS_MIN:
        loss_ax.set_ylim(LOSS_AXIS_MIN, 1.05)  # a gain of the peak (road roughness) would squash the rest
    loss_ax.axhline(PSD_LOSS_WARN, color="0.25", lw=0.8, ls=":", label=f"alarm {PSD_LOSS_WARN:g}")
    _alarm_marks(loss_ax, alarms, clock, None, ("quarter_car",))
    _style(loss_ax, "PSD peak loss\nfraction")
    _style(freq_ax, "PSD peak\nHz")
    freq_ax.set_xlim(0.0, max(clock.span, 1e-9))
    freq_ax.set_xlabel(clock.label, fontsize=8)
    return _finish(fig, height, "hub acceleration PSD peak per corner")


def aligned_truth(estimate: np.ndarray, true: np.ndarray) -> tuple[np.ndarray, int]:
    """The true tooth errors (rad, their mean removed) rolled by the circular shift that fits
    ``estimate`` (rad) best (least standard deviation of the difference: the record does not know
    which tooth it starts on), and that shift (teeth)."""
    true = np.asarray(true, dtype=np.float64) - float(np.mean(true))
    misfits = [float(np.std(estimate - np.roll(true, shift))) for shift in range(len(true))]
    shift = int(np.argmin(misfits))
    return np.roll(true, shift), shift


def _tooth_figure(offsets: pd.DataFrame, teeth: pd.DataFrame | None) -> str:
    """The tooth edge offsets per wheel (bars, mrad) with the aligned true errors."""
    wheels = _wheels(offsets)
    fig, axes, height = _panels(len(wheels), sharex=False)
    for ax, wheel in zip(axes, wheels, strict=True):
        rows = offsets[offsets["wheel"].astype(str) == wheel].sort_values("tooth", kind="stable")
        tooth = rows["tooth"].to_numpy(np.int64)
        estimate = rows["edge_offset_rad"].to_numpy(np.float64)
        ax.bar(
            tooth,
            estimate * MRAD_PER_RAD,
            color=WHEEL_COLOURS.get(wheel, "0.4"),
            width=0.8,
            label="estimated",
        )
        true = None
        if teeth is not None and not teeth.empty:
            true = teeth[teeth["wheel"].astype(str) == wheel].sort_values("tooth")["error_rad"].to_numpy()
        if true is not None and len(true) == len(estimate) and len(true):
            aligned, shift = aligned_truth(estimate, true)
            ax.plot(tooth, aligned * MRAD_PER_RAD, "k_", ms=9, mew=1.6, label=f"true (shifted {shift})")
        ax.set_xlim(-0.6, max(len(tooth), 1) - 0.4)
        _style(ax, f"edge offset {wheel}\nmrad")
    axes[-1].set_xlabel("tooth", fontsize=8)
    return _finish(fig, height, "tooth edge offsets per wheel")


def _alarm_table(alarms: pd.DataFrame, clock: _Clock) -> pd.DataFrame:
    frame = alarms.sort_values("detected_ns", kind="stable")
    return pd.DataFrame(
        {
            "wheel": frame["wheel"].astype(str),
            "event": frame["event"],
            "detected_s": clock.at(frame["detected_ns"]) * clock.scale_s,
            "estimate": frame["estimate"],
            "method": frame["method"],
        }
    ).reset_index(drop=True)


def _summary(modes: pd.DataFrame, offsets: pd.DataFrame, psd: pd.DataFrame, alarms: pd.DataFrame) -> str:
    methods = [m for m in METHODS if not modes.empty and (modes["method"] == m).any()]
    parts = [
        f"{len(_wheels(modes))} wheels with a torsional mode"
        + (f" ({', '.join(methods)})" if methods else ""),
        f"{len(_wheels(offsets))} with calibrated teeth",
        f"{len(_wheels(psd))} corners with a hub PSD ({len(psd)} windows)",
        f"{len(alarms)} alarm{'s' if len(alarms) != 1 else ''}",
    ]
    return "; ".join(parts) + "."


def run_section(
    run: str,
    modes: pd.DataFrame,
    offsets: pd.DataFrame,
    psd: pd.DataFrame,
    alarms: pd.DataFrame,
    truth: pd.DataFrame | None = None,
    teeth: pd.DataFrame | None = None,
) -> str:
    """The "Wheel vibration" section of a run page (HTML): a summary line, the torsional mode per
    wheel, the hub PSD peak per corner, the tooth edge offsets (the figures of the tables that have
    rows) and the run's vibration alarms (see the module docstring for the frames; ``run`` names the
    run in the notes)."""
    clock = _Clock.of([f["time_ns"].to_numpy() for f in (modes, psd) if not f.empty])
    parts = ["<h2>Wheel vibration</h2>", note(_summary(modes, offsets, psd, alarms))]
    if not modes.empty:
        caption = (
            "Torsional mode of each tire in the wheel speed (seed 002 §4): 30 s Welch batches (fft, dots), "
            "AR(2) by RLS and by the Kalman filter; vertical lines: the alarms"
        )
        parts.append(figure(_mode_figure(modes, alarms, truth, clock), caption + _truth_text(truth), "wide"))
    if not psd.empty:
        caption = (
            "Seed 000 §2.2: the loss of each corner's hub-acceleration PSD peak against its calibration with "
            f"the alarm level {PSD_LOSS_WARN:g} (axis from {LOSS_AXIS_MIN:g}: larger gains cut off), and the "
            "peak's frequency"
        )
        parts.append(figure(_psd_figure(psd, alarms, truth, clock), caption + _truth_text(truth), "wide"))
    if not offsets.empty:
        caption = "Tooth edge offsets of each toothed wheel after the run's calibration (seed 002 §4), mrad"
        shown = teeth is not None and not teeth.empty
        caption += "; black: the true errors, aligned by the best circular shift." if shown else "."
        parts.append(figure(_tooth_figure(offsets, teeth), caption, "wide"))
    parts.append("<h3>Vibration alarms</h3>")
    if alarms.empty:
        parts.append(note(f"No vibration alarm in run {run}."))
    else:
        parts.append(scroll(frame_to_html(_alarm_table(alarms, clock), "vibration-alarms")))
        parts.append(note("detected_s: s from the run's first vibration estimate."))
    return "\n".join(parts)


def _truth_text(truth: pd.DataFrame | None) -> str:
    return "; dashed: the truth." if truth is not None and not truth.empty else "."
