"""The wheel-speed family in the report: alarms scored against the truth, a run-page section and a
campaign section (issue 12; seeds 000 §2.1, 002 §2 and §5).

Pure functions over pandas frames (the pipeline loads them; reports read no files):

- ``steps``: one run's ``features/wheel_speed`` table, one row per estimator step (``time_ns``, ns;
  ``speed_m_s``, m/s; ``loss_<W>``, pressure-loss fraction; the seed-000 indicators, the slip slopes,
  the radius differences ``delta_*`` with their variances ``delta_*_var``; all dimensionless but the
  time and speed);
- ``alarms``: ``features/tpms_alarms`` rows with a ``run`` column (``wheel`` FL/FR/RL/RR or ``""``,
  ``event`` ``deflation`` / ``friction_change``, ``detected_ns``, ``estimate`` (loss fraction or slip
  slope), ``method``, ``surface``);
- ``events``: the truth's ``truth/events.parquet`` rows with ``run`` (``event``, ``wheel``, ``t_ns``,
  ``magnitude``, ``t_detectable_ns``: nullable), times on the features' clock;
- ``truth``: the truth signals of one run (``time_ns`` on the features' clock, ``<W>_pressure_kpa``,
  kPa; ``<W>_slip_slope``, 1; ``<W>_radius_m``, m).

Scoring (:func:`score_alarms`) follows the goals of the issue: a single or double deflation within
60 s of driving after ``t_detectable_ns`` (NIRA, SAE 2002-01-1250), diffusion within 20 min (FMVSS
138), a friction change within about 2 s with the right surface class; every other alarm is false.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from reports import plots
from reports.markup import figure, frame_to_html, note, scroll

__all__ = [
    "ALARM_COLUMNS",
    "DEFAULT_METHODS",
    "EVENT_COLUMNS",
    "PER_EVENT_COLUMNS",
    "PER_METHOD_COLUMNS",
    "alarm_verdicts",
    "campaign_section",
    "driving_hours",
    "run_section",
    "score_alarms",
    "true_loss",
]

DEFLATION = "deflation"
FRICTION = "friction_change"
IMBALANCE = "imbalance"
WHEELS = ("FL", "FR", "RL", "RR")
SIDES = {"left": ("FL", "RL"), "right": ("FR", "RR")}
ALARM_COLUMNS = ("run", "wheel", "event", "detected_ns", "estimate", "method", "surface")
EVENT_COLUMNS = ("run", "event", "wheel", "t_ns", "magnitude", "t_detectable_ns")
PER_EVENT_COLUMNS = (
    "run",
    "event",
    "wheel",
    "t_ns",
    "t_detectable_ns",
    "magnitude",
    "method",
    "detected_ns",
    "delay_s",
    "within_goal",
    "surface_right",
)
PER_METHOD_COLUMNS = (
    "method",
    "event",
    "detected",
    "missed",
    "within_goal",
    "false_alarms",
    "hours",
    "false_alarms_per_hour",
    "mean_delay_s",
    "max_delay_s",
)
# the methods scored on each kind of truth event (others found among the alarms are scored too);
# the seed-000 elimination names wheels, so it is not scored on diffusion (wheel "")
DEFAULT_METHODS = {
    DEFLATION: ("wheel_radius", "relative_speed"),
    FRICTION: ("rfi",),
    IMBALANCE: ("tooth_pattern",),
}
# the family behind each method: a method is scored only on the runs its family ran on (when told)
METHOD_FAMILY = {
    "wheel_radius": "wheel_speed",
    "relative_speed": "wheel_speed",
    "rfi": "wheel_speed",
    "fft": "vibration",
    "ar2_rls": "vibration",
    "kalman": "vibration",
    "quarter_car": "vibration",
    "tooth_pattern": "vibration",
}
IMBALANCE_GOAL_S = 10.0  # a lost balance weight flagged within this, s (the seed gives no time)
NAMED_ONLY_METHODS = frozenset({"relative_speed"})
NAMED_GOAL_S = 60.0  # one or two tires: flagged within this after t_detectable_ns, s
DIFFUSION_GOAL_S = 1200.0  # all four tires (wheel ""): within this, s
FRICTION_WINDOW_S = 10.0  # a friction alarm counts for a truth change up to this after it, s
FRICTION_GOAL_S = 2.5  # "within about 2 s" (seed 002 fig. 2 reports a mean of 2.2 s), s
DRIVING_SPEED_M_S = 2.0  # driving time counts the steps faster than this, m/s
WARN_LOSS = 0.10  # the family's default warn threshold of the estimated loss (fraction), drawn
FIG_WIDTH_IN = 16.0  # figures the width of a report page (1280 px at plots.DPI)
PANEL_HEIGHT_IN = 1.45
LEGEND_IN = 1.9  # right margin that holds the legends, outside the data
MAX_POINTS = 4000
ALARMS_NOTE = (
    "wheel empty: vehicle-wide (diffusion, a friction change on both sides); estimate: the estimated "
    "pressure-loss fraction (deflation) or the new slip slope k (friction_change); detected_s from the "
    "run's first step."
)
OUTLIER_RANGE = 3.0  # a panel whose full range is this much wider than its 0.5-99.5 % one is clipped
LONG_RUN_S = 600.0  # runs longer than this get their time axes in min
SURFACE_COLOURS = {"asphalt": "0.86", "gravel": "#ecd9b0", "snow": "#cfe4f4"}
METHOD_COLOURS = {"wheel_radius": "#c0392b", "relative_speed": "#8e44ad", "rfi": "#1e8449"}
WHEEL_COLOURS = {"FL": "C0", "FR": "C1", "RL": "C2", "RR": "C9"}
PAIR_COLOURS = {"front": "C0", "rear": "C1", "left": "C2", "right": "C9"}
DELTAS = ("delta_13", "delta_24", "delta_12", "delta_34", "delta_r")
DELTA_LABELS = {
    "delta_13": "δ13 (FL−RL)",
    "delta_24": "δ24 (FR−RR)",
    "delta_12": "δ12 (FL−FR)",
    "delta_34": "δ34 (RL−RR)",
    "delta_r": "δr (mean vs GPS)",
}

# surface_of_slope(new slip slope, run, wheel) -> surface class name
SurfaceOfSlope = Callable[[float, str, str], str]


# ---------------------------------------------------------------- scoring


def driving_hours(steps: pd.DataFrame, min_speed_m_s: float = DRIVING_SPEED_M_S) -> float:
    """Hours of driving in one run's wheel_speed table: the steps with ``speed_m_s`` above
    ``min_speed_m_s`` (m/s) times the step length (the median spacing of ``time_ns``), h."""
    if len(steps) < 2 or "speed_m_s" not in steps:
        return 0.0
    t = np.sort(steps["time_ns"].to_numpy(dtype=np.int64))
    step_s = float(np.median(np.diff(t))) / 1e9
    moving = int((steps["speed_m_s"].to_numpy(dtype=np.float64) > min_speed_m_s).sum())
    return moving * step_s / 3600.0


def _alarm_frame(alarms: pd.DataFrame | None, runs: set[str] | None = None) -> pd.DataFrame:
    """``alarms`` with the :data:`ALARM_COLUMNS` (text columns as ``str``), only ``runs``."""
    if alarms is None or alarms.empty:
        return pd.DataFrame({c: pd.Series(dtype=_ALARM_DTYPES[c]) for c in ALARM_COLUMNS})
    frame = alarms.copy()
    if "surface" not in frame:
        frame["surface"] = ""
    for column in ("run", "wheel", "event", "method", "surface"):
        frame[column] = frame[column].fillna("").astype(str)
    frame["detected_ns"] = frame["detected_ns"].astype(np.int64)
    frame["estimate"] = frame["estimate"].astype(np.float64)
    if runs is not None:
        frame = frame[frame["run"].isin(runs)]
    return frame.reset_index(drop=True)


_ALARM_DTYPES = {
    "run": object,
    "wheel": object,
    "event": object,
    "detected_ns": np.int64,
    "estimate": np.float64,
    "method": object,
    "surface": object,
}


def _event_frame(events: pd.DataFrame | None, runs: set[str] | None = None) -> pd.DataFrame:
    """``events`` with the :data:`EVENT_COLUMNS` (``t_detectable_ns`` nullable Int64), only the
    deflations and friction changes of ``runs``."""
    if events is None or events.empty:
        frame = pd.DataFrame({c: pd.Series(dtype=object) for c in EVENT_COLUMNS})
    else:
        frame = events.copy()
    if "t_detectable_ns" not in frame:
        frame["t_detectable_ns"] = pd.NA
    for column in ("run", "event", "wheel"):
        frame[column] = frame[column].fillna("").astype(str)
    frame["t_ns"] = frame["t_ns"].astype(np.int64)
    frame["t_detectable_ns"] = frame["t_detectable_ns"].astype("Int64")
    frame["magnitude"] = frame["magnitude"].astype(np.float64)
    keep = frame["event"].isin((DEFLATION, FRICTION, IMBALANCE))
    if runs is not None:
        keep &= frame["run"].isin(runs)
    return frame[keep].sort_values(["run", "t_ns", "wheel"], kind="stable").reset_index(drop=True)


def _methods(alarms: pd.DataFrame) -> dict[str, list[str]]:
    """event -> the methods scored on it: :data:`DEFAULT_METHODS` and those among the alarms."""
    methods = {event: list(names) for event, names in DEFAULT_METHODS.items()}
    for event, method in zip(alarms["event"], alarms["method"], strict=True):
        if event in methods and method not in methods[event]:
            methods[event].append(method)
    return methods


def _hits(alarms: pd.DataFrame, event: Mapping[str, object], method: str) -> pd.DataFrame:
    """The alarms of ``method`` that detect the truth ``event``, first first: same run, kind and
    wheel; a deflation at or after its start, a friction change within :data:`FRICTION_WINDOW_S`."""
    t_ns = int(event["t_ns"])
    pick = alarms[
        (alarms["run"] == event["run"])
        & (alarms["event"] == event["event"])
        & (alarms["wheel"] == event["wheel"])
        & (alarms["method"] == method)
        & (alarms["detected_ns"] >= t_ns)
    ]
    if event["event"] == FRICTION:
        pick = pick[pick["detected_ns"] <= t_ns + round(FRICTION_WINDOW_S * 1e9)]
    return pick.sort_values("detected_ns", kind="stable")


def _pairs(
    events: pd.DataFrame,
    methods: Mapping[str, Sequence[str]],
    family_runs: Mapping[str, set[str]] | None = None,
) -> list[tuple[dict, str]]:
    """Every (truth event, method) that is scored: a method whose family is in ``family_runs``
    (family -> the runs it ran on) only on those runs; the wheel-naming methods not on diffusion."""
    out = []
    for event in events.to_dict("records"):
        for method in methods.get(str(event["event"]), ()):
            if event["event"] == DEFLATION and event["wheel"] == "" and method in NAMED_ONLY_METHODS:
                continue
            family = METHOD_FAMILY.get(method)
            if family_runs is not None and family in family_runs and event["run"] not in family_runs[family]:
                continue
            out.append((event, method))
    return out


def _detections(
    alarms: pd.DataFrame, events: pd.DataFrame, family_runs: Mapping[str, set[str]] | None = None
) -> list[str]:
    """Per alarm: the first truth event it detects (``deflation FL``, ``friction_change vehicle``;
    first or later alarm of that event), "" for a false alarm."""
    found = [""] * len(alarms)
    for event, method in _pairs(events, _methods(alarms), family_runs):
        name = f"{event['event']} {event['wheel'] or 'vehicle'}"
        for index in _hits(alarms, event, method).index:
            found[index] = found[index] or name
    return found


def _event_row(
    event: Mapping[str, object], method: str, hits: pd.DataFrame, surface_of_slope: SurfaceOfSlope | None
) -> dict[str, object]:
    """One per-event row (:data:`PER_EVENT_COLUMNS`) from the event's matching alarms."""
    detected = None if hits.empty else int(hits["detected_ns"].iloc[0])
    detectable = event["t_detectable_ns"]
    detectable = None if pd.isna(detectable) else int(detectable)
    within: object = pd.NA
    surface_right: object = pd.NA
    if event["event"] == DEFLATION:
        delay = np.nan if detected is None or detectable is None else (detected - detectable) / 1e9
        goal = NAMED_GOAL_S if event["wheel"] else DIFFUSION_GOAL_S
        if detectable is not None:
            within = bool(detected is not None and delay <= goal)
    elif event["event"] == IMBALANCE:
        delay = np.nan if detected is None else (detected - int(event["t_ns"])) / 1e9
        within = bool(detected is not None and delay <= IMBALANCE_GOAL_S)
    else:
        delay = np.nan if detected is None else (detected - int(event["t_ns"])) / 1e9
        within = bool(detected is not None and delay <= FRICTION_GOAL_S)
        if detected is not None and surface_of_slope is not None:
            expected = surface_of_slope(float(event["magnitude"]), str(event["run"]), str(event["wheel"]))
            surface_right = str(hits["surface"].iloc[0]) == expected
    return {
        "run": event["run"],
        "event": event["event"],
        "wheel": event["wheel"],
        "t_ns": int(event["t_ns"]),
        "t_detectable_ns": detectable,
        "magnitude": float(event["magnitude"]),
        "method": method,
        "detected_ns": detected,
        "delay_s": delay,
        "within_goal": within,
        "surface_right": surface_right,
    }


def _per_event_frame(rows: list[dict[str, object]]) -> pd.DataFrame:
    frame = pd.DataFrame(rows, columns=list(PER_EVENT_COLUMNS))
    for column in ("run", "event", "wheel", "method"):
        frame[column] = frame[column].astype(object)
    frame["t_ns"] = frame["t_ns"].astype(np.int64)
    frame["t_detectable_ns"] = frame["t_detectable_ns"].astype("Int64")
    frame["detected_ns"] = frame["detected_ns"].astype("Int64")
    frame["magnitude"] = frame["magnitude"].astype(np.float64)
    frame["delay_s"] = frame["delay_s"].astype(np.float64)
    frame["within_goal"] = frame["within_goal"].astype("boolean")
    frame["surface_right"] = frame["surface_right"].astype("boolean")
    return frame


def _per_method_frame(
    per_event: pd.DataFrame, false: pd.DataFrame, methods: Mapping[str, Sequence[str]], hours: float
) -> pd.DataFrame:
    rows = []
    for event, names in methods.items():
        for method in names:
            mine = per_event[(per_event["event"] == event) & (per_event["method"] == method)]
            found = mine["detected_ns"].notna()
            # a deflation that never reaches the goal's threshold has no goal: not missed
            expected = mine["t_detectable_ns"].notna() if event == DEFLATION else pd.Series(True, mine.index)
            delays = mine.loc[found, "delay_s"].dropna()
            n_false = int(((false["event"] == event) & (false["method"] == method)).sum())
            rows.append(
                {
                    "method": method,
                    "event": event,
                    "detected": int(found.sum()),
                    "missed": int((~found & expected).sum()),
                    "within_goal": int(mine["within_goal"].fillna(False).sum()),
                    "false_alarms": n_false,
                    "hours": hours,
                    "false_alarms_per_hour": n_false / hours if hours > 0 else np.nan,
                    "mean_delay_s": float(delays.mean()) if len(delays) else np.nan,
                    "max_delay_s": float(delays.max()) if len(delays) else np.nan,
                }
            )
    return pd.DataFrame(rows, columns=list(PER_METHOD_COLUMNS))


def score_alarms(
    alarms: pd.DataFrame,
    events: pd.DataFrame,
    driving_hours: Mapping[str, float],
    surface_of_slope: SurfaceOfSlope | None,
    family_runs: Mapping[str, set[str]] | None = None,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Score the alarms of the runs with ground truth against its events.

    Args:
        alarms: every run's alarm rows (:data:`ALARM_COLUMNS`).
        events: every run's truth events (:data:`EVENT_COLUMNS`), times on the alarms' clock.
        driving_hours: run -> hours of driving (:func:`driving_hours`); the runs scored are these
            (alarms and events of other runs are left out), the false-alarm rates are per their sum.
        surface_of_slope: ``(new slip slope, run, wheel) -> surface class`` of a truth friction
            change (``wheel`` "" for a vehicle-wide one), against which a friction alarm's
            ``surface`` is checked; None: ``surface_right`` stays empty.
        family_runs: family -> the runs it ran on: a method (:data:`METHOD_FAMILY`) is scored only
            there (a vibration method is not missed on a run without tooth edges); None: everywhere.

    Rules: a truth ``deflation`` is detected by a method with a ``deflation`` alarm of the same run
    and wheel (``""``: diffusion) at or after ``t_ns``, the first one counting; ``delay_s`` =
    (detected - ``t_detectable_ns``) / 1e9, NaN without ``t_detectable_ns``; ``within_goal`` = delay
    <= 60 s for a named wheel, <= 1200 s for diffusion (empty without ``t_detectable_ns``). A truth
    ``friction_change`` is detected by an ``rfi`` alarm of the same run and wheel with ``t_ns`` <=
    detected <= ``t_ns`` + 10 s; delay = (detected - ``t_ns``) / 1e9; ``within_goal`` = delay <=
    :data:`FRICTION_GOAL_S`. A truth ``imbalance`` is detected by an ``imbalance`` alarm of the same run
    and wheel at or after ``t_ns``, its goal :data:`IMBALANCE_GOAL_S`. An alarm that detects no truth
    event is a false alarm (per method and kind of event).

    Returns:
        per_event: one row per (truth event, method), :data:`PER_EVENT_COLUMNS` (``detected_ns``
        empty when missed); per_method: one row per (method, event kind), :data:`PER_METHOD_COLUMNS`
        (``missed`` counts the undetected events that have a goal, ``within_goal`` those meeting it,
        ``hours`` the driving hours of the scored runs, delays over the detected events, s).
    """
    runs = {str(r) for r in driving_hours}
    frame = _alarm_frame(alarms, runs)
    truth = _event_frame(events, runs)
    methods = _methods(frame)
    rows = []
    matched = np.zeros(len(frame), dtype=bool)
    for event, method in _pairs(truth, methods, family_runs):
        hits = _hits(frame, event, method)
        matched[hits.index.to_numpy()] = True
        rows.append(_event_row(event, method, hits, surface_of_slope))
    per_event = _per_event_frame(rows)
    hours = float(sum(float(driving_hours[r]) for r in driving_hours))
    return per_event, _per_method_frame(per_event, frame[~matched], methods, hours)


def alarm_verdicts(
    alarms: pd.DataFrame, events: pd.DataFrame, family_runs: Mapping[str, set[str]] | None = None
) -> pd.Series:
    """Per alarm (in ``alarms``' order, same runs): ``detects <event> <wheel>`` (``vehicle`` for wheel
    "") for an alarm that detects a truth event (:func:`score_alarms`' rules), ``false alarm`` for the
    others."""
    found = _detections(_alarm_frame(alarms), _event_frame(events), family_runs)
    return pd.Series([f"detects {f}" if f else "false alarm" for f in found], index=alarms.index)


def family_runs(families: pd.DataFrame) -> dict[str, set[str]]:
    """family -> the runs it ran on (on any wheel), from the runs' ``families`` tables (``run``,
    ``family``, ``status``)."""
    if families.empty or not {"run", "family", "status"} <= set(families.columns):
        return {}
    ran = families[families["status"] == "ran"]
    return {str(f): set(group["run"].astype(str)) for f, group in ran.groupby("family")}


def true_loss(truth: pd.DataFrame, wheel: str) -> np.ndarray | None:
    """The true pressure-loss fraction of ``wheel``: 1 - p / p_start from ``<wheel>_pressure_kpa``
    (p_start its first finite value); None without that column."""
    column = f"{wheel}_pressure_kpa"
    if column not in truth:
        return None
    p = truth[column].to_numpy(dtype=np.float64)
    finite = p[np.isfinite(p)]
    if not len(finite) or finite[0] <= 0:
        return None
    return 1.0 - p / finite[0]


# ---------------------------------------------------------------- figures


@dataclass(frozen=True)
class _Line:
    label: str
    t: np.ndarray  # in the figure's time unit
    y: np.ndarray
    colour: str
    dashed: bool = False


@dataclass(frozen=True)
class _Mark:
    t: float  # in the figure's time unit
    method: str
    text: str = ""


@dataclass
class _Panel:
    """One panel: lines, +/- bands ``(t, low, high, colour)``, horizontal levels ``(y, label)``,
    alarm marks and background classes ``(t, class per step)``."""

    ylabel: str
    lines: list[_Line] = field(default_factory=list)
    bands: list[tuple[np.ndarray, np.ndarray, np.ndarray, str]] = field(default_factory=list)
    levels: list[tuple[float, str]] = field(default_factory=list)
    marks: list[_Mark] = field(default_factory=list)
    classes: tuple[np.ndarray, np.ndarray] | None = None
    shade: tuple[np.ndarray, np.ndarray, str] | None = None  # (t, mask, label): a shaded stretch


@dataclass(frozen=True)
class _Clock:
    """The time axis of a run's figures: from the run's first step to its last (``span``), in s or,
    for runs over ``LONG_RUN_S``, in min."""

    t0_ns: int
    scale_s: float
    unit: str
    span: float  # in ``unit``

    @classmethod
    def of(cls, steps: pd.DataFrame) -> _Clock:
        t = steps["time_ns"].to_numpy(dtype=np.int64)
        if not len(t):
            return cls(0, 1.0, "s", 0.0)
        span_s = (int(t.max()) - int(t.min())) / 1e9
        scale, unit = (60.0, "min") if span_s > LONG_RUN_S else (1.0, "s")
        return cls(int(t.min()), scale, unit, span_s / scale)

    def at(self, t_ns: np.ndarray | pd.Series | int) -> np.ndarray:
        return (np.asarray(t_ns, dtype=np.int64) - self.t0_ns) / 1e9 / self.scale_s

    @property
    def label(self) -> str:
        return f"time from the run's first step, {self.unit}"


def _thin(t: np.ndarray, y: np.ndarray, max_points: int = MAX_POINTS) -> tuple[np.ndarray, np.ndarray]:
    step = max(1, int(np.ceil(len(t) / max_points)))
    return t[::step], y[::step]


def _draw_background(ax, panel: _Panel) -> None:
    xaxis = ax.get_xaxis_transform()
    if panel.classes is not None:
        t, classes = panel.classes
        for name, colour in SURFACE_COLOURS.items():
            where = classes == name
            if where.any():
                ax.fill_between(
                    t, 0, 1, where=where, transform=xaxis, color=colour, lw=0, step="mid", label=name
                )
    if panel.shade is not None:
        t, mask, label = panel.shade
        if mask.any():
            ax.fill_between(
                t, 0, 1, where=mask, transform=xaxis, color="#d5f0d5", lw=0, step="mid", label=label
            )


def _draw(ax, panel: _Panel) -> None:
    _draw_background(ax, panel)
    drawn = False
    for t, low, high, colour in panel.bands:
        ok = np.isfinite(low) & np.isfinite(high)
        if ok.any():
            tt, lo = _thin(t[ok], low[ok])
            _, hi = _thin(t[ok], high[ok])
            ax.fill_between(tt, lo, hi, color=colour, alpha=0.2, lw=0, label="± 2σ")
    for line in panel.lines:
        ok = np.isfinite(line.y)
        if ok.any():
            t, y = _thin(line.t[ok], line.y[ok])
            ax.plot(
                t,
                y,
                lw=1.2 if line.dashed else 0.9,
                ls="--" if line.dashed else "-",
                color=line.colour,
                label=line.label,
            )
            drawn = True
    for level, label in panel.levels:
        ax.axhline(level, color="0.25", lw=0.8, ls=":", label=label)
    labelled: set[str] = set()
    for mark in panel.marks:
        first = mark.method not in labelled
        labelled.add(mark.method)
        colour = METHOD_COLOURS.get(mark.method, "0.2")
        ax.axvline(mark.t, color=colour, lw=1.0, alpha=0.85, label=f"alarm: {mark.method}" if first else None)
        if mark.text:
            ax.text(
                mark.t,
                0.97,
                f" {mark.text}",
                transform=ax.get_xaxis_transform(),
                rotation=90,
                va="top",
                ha="right",
                fontsize=7,
                color=colour,
            )
    ax.set_ylabel(panel.ylabel, fontsize=7)
    ax.tick_params(labelsize=7)
    ax.yaxis.get_offset_text().set_fontsize(6)
    ax.grid(alpha=0.3)
    if not drawn:
        ax.text(0.5, 0.5, "no data", ha="center", va="center", transform=ax.transAxes, color="0.4")
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        ax.legend(
            handles,
            labels,
            loc="upper left",
            bbox_to_anchor=(1.005, 1.0),
            fontsize=6,
            frameon=False,
            borderaxespad=0.0,
        )


def _robust_limits(panels: Sequence[_Panel]) -> tuple[float, float] | None:
    """y limits that leave out single outliers (a filter's start-up spike): the 0.5-99.5 %
    range of the lines (and the levels) with a margin, when the full range is over
    ``OUTLIER_RANGE`` times wider; None otherwise (matplotlib's own limits)."""
    values = [line.y[np.isfinite(line.y)] for panel in panels for line in panel.lines]
    values = [v for v in values if len(v)]
    if not values:
        return None
    data = np.concatenate(values)
    lo, hi = (float(v) for v in np.percentile(data, [0.5, 99.5]))
    levels = [level for panel in panels for level, _ in panel.levels]
    lo, hi = min([lo, *levels]), max([hi, *levels])
    if float(data.max() - data.min()) <= OUTLIER_RANGE * max(hi - lo, 1e-12):
        return None
    pad = 0.08 * max(hi - lo, 1e-12)
    return lo - pad, hi + pad


def _panels_plot(panels: Sequence[_Panel], title: str, clock: _Clock, share_y: bool = False) -> str:
    """Aligned panels over the whole run (the clock's span), the legends right of the data
    (``share_y``: one y range for all); a PNG data URI."""
    n = max(len(panels), 1)
    height = PANEL_HEIGHT_IN * n + 0.8
    fig, axes = plt.subplots(n, 1, sharex=True, sharey=share_y, figsize=(FIG_WIDTH_IN, height), squeeze=False)
    for ax, panel in zip(axes[:, 0], panels, strict=False):
        _draw(ax, panel)
        limits = None if share_y else _robust_limits([panel])
        if limits is not None:
            ax.set_ylim(*limits)
    shared = _robust_limits(panels) if share_y else None
    if shared is not None:
        axes[0, 0].set_ylim(*shared)
    axes[-1, 0].set_xlim(0.0, max(clock.span, 1e-9))
    axes[-1, 0].set_xlabel(clock.label, fontsize=8)
    fig.suptitle(title, fontsize=9)
    fig.subplots_adjust(
        left=0.9 / FIG_WIDTH_IN,
        right=1.0 - LEGEND_IN / FIG_WIDTH_IN,
        top=1.0 - 0.35 / height,
        bottom=0.45 / height,
        hspace=0.2,  # room for an axis' offset text (1e-5) above it
    )
    return plots.figure_to_data_uri(fig)


def _column(frame: pd.DataFrame, name: str) -> np.ndarray:
    if name not in frame:
        return np.full(len(frame), np.nan)
    return pd.to_numeric(frame[name], errors="coerce").to_numpy(dtype=np.float64)


def _marks(
    alarms: pd.DataFrame, clock: _Clock, event: str, wheels: Sequence[str], text: str = ""
) -> list[_Mark]:
    """Vertical marks of the ``event`` alarms of ``wheels`` (``text``: an alarm column written beside)."""
    pick = alarms[(alarms["event"] == event) & alarms["wheel"].isin(list(wheels))]
    times = clock.at(pick["detected_ns"].to_numpy(dtype=np.int64))
    labels = pick[text].astype(str).tolist() if text else [""] * len(pick)
    return [_Mark(float(t), str(m), s) for t, m, s in zip(times, pick["method"], labels, strict=True)]


def _loss_figure(steps: pd.DataFrame, alarms: pd.DataFrame, truth: pd.DataFrame | None, clock: _Clock) -> str:
    t = clock.at(steps["time_ns"])
    truth_t = clock.at(truth["time_ns"]) if truth is not None else None
    calibration = (
        steps["calibration"].to_numpy(dtype=bool) if "calibration" in steps else np.zeros(len(t), bool)
    )
    panels = []
    for wheel in WHEELS:
        panel = _Panel(f"loss {wheel}\nfraction", levels=[(WARN_LOSS, f"warn {WARN_LOSS:g}")])
        panel.lines.append(_Line("estimated", t, _column(steps, f"loss_{wheel}"), WHEEL_COLOURS[wheel]))
        lost = true_loss(truth, wheel) if truth is not None else None
        if lost is not None and truth_t is not None:
            panel.lines.append(_Line("true", truth_t, lost, "0.15", dashed=True))
        panel.marks = _marks(alarms, clock, DEFLATION, (wheel, ""), "wheel")
        panel.shade = (t, calibration, "calibration")
        panels.append(panel)
    return _panels_plot(panels, "pressure loss per wheel", clock, share_y=True)


def _indicator_figure(steps: pd.DataFrame, alarms: pd.DataFrame, clock: _Clock) -> str:
    t = clock.at(steps["time_ns"])
    relative = _Panel("relative speed\n1")
    relative.lines = [_Line(w, t, _column(steps, f"rel_speed_{w}"), WHEEL_COLOURS[w]) for w in WHEELS]
    methods = alarms[alarms["method"] == "relative_speed"]
    relative.marks = _marks(methods, clock, DEFLATION, WHEELS, "wheel")
    diagonal = _Panel("diagonal\n1", lines=[_Line("diagonal", t, _column(steps, "diagonal"), "0.2")])
    ratios = _Panel("neighbour ratio\n1")
    ratios.lines = [_Line(n, t, _column(steps, f"ratio_{n}"), c) for n, c in PAIR_COLOURS.items()]
    return _panels_plot([relative, diagonal, ratios], "seed-000 indicators (calibrated)", clock)


def _true_side_slope(truth: pd.DataFrame | None, side: str) -> np.ndarray | None:
    if truth is None:
        return None
    columns = [f"{w}_slip_slope" for w in SIDES[side] if f"{w}_slip_slope" in truth]
    if not columns:
        return None
    return truth[columns].to_numpy(dtype=np.float64).mean(axis=1)


def _slip_figure(steps: pd.DataFrame, alarms: pd.DataFrame, truth: pd.DataFrame | None, clock: _Clock) -> str:
    t = clock.at(steps["time_ns"])
    panels = []
    for side, wheels in SIDES.items():
        panel = _Panel(f"slip slope {side}\nk, 1")
        panel.lines.append(_Line("estimated", t, _column(steps, f"slip_slope_{side}"), "C0"))
        slope = _true_side_slope(truth, side)
        if slope is not None and truth is not None:
            panel.lines.append(
                _Line(f"true ({', '.join(wheels)})", clock.at(truth["time_ns"]), slope, "0.15", True)
            )
        if f"surface_{side}" in steps:
            panel.classes = (t, steps[f"surface_{side}"].fillna("").astype(str).to_numpy())
        panel.marks = _marks(alarms, clock, FRICTION, (*wheels, ""), "surface")
        panels.append(panel)
    return _panels_plot(panels, "slip slope and surface class per side", clock)


def _delta_figure(steps: pd.DataFrame, clock: _Clock) -> str:
    t = clock.at(steps["time_ns"])
    panels = []
    for i, name in enumerate(DELTAS):
        if name not in steps or not np.isfinite(_column(steps, name)).any():
            continue
        value = _column(steps, name)
        panel = _Panel(f"{DELTA_LABELS[name]}\n1", lines=[_Line(name, t, value, f"C{i}")])
        if f"{name}_var" in steps:
            sigma = np.sqrt(np.clip(_column(steps, f"{name}_var"), 0.0, None))
            panel.bands.append((t, value - 2.0 * sigma, value + 2.0 * sigma, f"C{i}"))
        panels.append(panel)
    if not panels:
        panels = [_Panel("radius difference\n1")]
    return _panels_plot(panels, "relative radius differences since the calibration", clock)


# ---------------------------------------------------------------- tables and sections


def _alarm_table(
    alarms: pd.DataFrame, starts_ns: Mapping[str, int], verdicts: pd.Series | None
) -> pd.DataFrame:
    """The alarms for a page: ``detected_s`` from the run's first step, s (NaN when unknown)."""
    frame = alarms.sort_values(["run", "detected_ns"], kind="stable")
    start = frame["run"].map(lambda r: starts_ns.get(r, np.nan)).astype(np.float64)
    table = pd.DataFrame(
        {
            "run": frame["run"],
            "wheel": frame["wheel"],
            "event": frame["event"],
            "detected_s": (frame["detected_ns"].astype(np.float64) - start) / 1e9,
            "estimate": frame["estimate"],
            "method": frame["method"],
            "surface": frame["surface"],
        }
    )
    if verdicts is not None:
        table["verdict"] = verdicts.reindex(frame.index).fillna("not scored (no truth)")
    return table.reset_index(drop=True)


def _score_table(per_event: pd.DataFrame, starts_ns: Mapping[str, int]) -> pd.DataFrame:
    """The per-event rows for a page, times in s from the run's first step."""
    start = per_event["run"].map(lambda r: starts_ns.get(r, np.nan)).astype(np.float64)

    def seconds(column: str) -> pd.Series:
        return (per_event[column].astype("Float64").astype(np.float64) - start) / 1e9

    return pd.DataFrame(
        {
            "run": per_event["run"],
            "event": per_event["event"],
            "wheel": per_event["wheel"],
            "magnitude": per_event["magnitude"],
            "t_s": seconds("t_ns"),
            "t_detectable_s": seconds("t_detectable_ns"),
            "method": per_event["method"],
            "detected_s": seconds("detected_ns"),
            "delay_s": per_event["delay_s"],
            "within_goal": per_event["within_goal"],
            "surface_right": per_event["surface_right"],
        }
    )


def _starts(steps: pd.DataFrame) -> dict[str, int]:
    if steps.empty:
        return {}
    return {str(r): int(t) for r, t in steps.groupby(steps["run"].astype(str))["time_ns"].min().items()}


def _goals_note() -> str:
    return note(
        f"Goals: one or two tires flagged within {NAMED_GOAL_S:g} s of t_detectable "
        f"(NIRA, SAE 2002-01-1250), diffusion (wheel empty) within {DIFFUSION_GOAL_S:g} s (FMVSS 138), "
        "a friction change within "
        f"{FRICTION_GOAL_S:g} s with the right surface class. Delays: deflations from t_detectable, friction "
        "changes from the change; times in s from the run's first step."
    )


def _has_estimates(steps: pd.DataFrame) -> bool:
    """Whether the calibration completed: any loss estimate is finite (the losses count from the
    calibration's end and are empty in a run too short for one)."""
    return any(np.isfinite(_column(steps, f"loss_{w}")).any() for w in WHEELS)


def _run_summary(steps: pd.DataFrame, alarms: pd.DataFrame, clock: _Clock, complete: bool) -> str:
    """One line: steps, driving time, decision share, the calibration's end, the alarms."""
    decide = steps["decide"].to_numpy(dtype=bool) if "decide" in steps else np.zeros(0, dtype=bool)
    calibration = steps["calibration"].to_numpy(dtype=bool) if "calibration" in steps else decide[:0]
    if complete and calibration.any():
        end = float(clock.at(steps["time_ns"].to_numpy()[np.flatnonzero(calibration)[-1]]))
        calibrated = f"calibration ends at {end:.1f} {clock.unit}"
    else:
        calibrated = "the calibration did not complete (too little driving with decisions allowed)"
    share = 100.0 * decide.mean() if len(decide) else 0.0
    minutes = driving_hours(steps) * 60.0
    return (
        f"{len(steps)} steps, {minutes:.1f} min of driving (> {DRIVING_SPEED_M_S:g} m/s), "
        f"decisions allowed in {share:.0f} % of the steps; {calibrated}; "
        f"{len(alarms)} alarm{'s' if len(alarms) != 1 else ''}."
    )


def _run_figures(steps: pd.DataFrame, alarms: pd.DataFrame, truth: pd.DataFrame | None, clock: _Clock) -> str:
    dashed = truth is not None
    figures = (
        (
            _loss_figure(steps, alarms, truth, clock),
            "Estimated pressure-loss fraction per wheel (seed 002 §5, from the radius differences), the warn "
            f"threshold {WARN_LOSS:g}, the calibration (green) and the deflation alarms (vertical lines, "
            "colour per method)" + ("; dashed: the true loss 1 − p/p_start." if dashed else "."),
        ),
        (
            _indicator_figure(steps, alarms, clock),
            "Seed 000 §2.1: relative wheel speeds, the diagonal difference and the neighbour ratios, taken "
            "relative to the calibration; lines: the relative_speed alarms.",
        ),
        (
            _slip_figure(steps, alarms, truth, clock),
            "Slip slope k of the RFI filter per side (seed 002 §2) on its surface class (background), the "
            "friction alarms with the new surface" + ("; dashed: the true slip slope." if dashed else "."),
        ),
        (
            _delta_figure(steps, clock),
            "Relative radius differences since the calibration (seed 002 §5) with their ± 2σ bands.",
        ),
    )
    return "\n".join(figure(uri, caption, "wide") for uri, caption in figures)


def run_section(
    run: str,
    steps: pd.DataFrame,
    alarms: pd.DataFrame,
    truth: pd.DataFrame | None = None,
    events: pd.DataFrame | None = None,
    hours: float | None = None,
    surface_of_slope: SurfaceOfSlope | None = None,
) -> str:
    """The wheel-speed section of a run page (HTML): a summary line, the four figures (when the
    calibration completed: before it every estimate is empty), the alarm table and, with ground
    truth, the run's scoring rows.

    Args:
        run: the run.
        steps: the run's wheel_speed table (see the module docstring).
        alarms: the run's alarms (:data:`ALARM_COLUMNS`, ``run`` optional).
        truth: the run's truth signals on the features' clock (true loss and slip slope drawn
            dashed), or None.
        events: the run's truth events (:data:`EVENT_COLUMNS`); with ``hours`` (the run's driving
            hours) the run is scored (:func:`score_alarms`) and its alarms get a verdict. None: a run
            without ground truth.
        surface_of_slope: see :func:`score_alarms`.
    """
    steps = steps.sort_values("time_ns", kind="stable").reset_index(drop=True)
    frame = _alarm_frame(alarms.assign(run=run) if not alarms.empty else None)
    clock = _Clock.of(steps)
    complete = _has_estimates(steps)
    parts = [
        "<h2>Wheel speeds: indirect TPMS and road friction</h2>",
        note(_run_summary(steps, frame, clock, complete)),
    ]
    if complete:
        parts.append(_run_figures(steps, frame, truth, clock))
    else:
        parts.append(note("No figures: the estimates count from the end of the calibration."))
    scored = events is not None and hours is not None
    truth_events = _event_frame(events.assign(run=run) if scored else None)
    parts.append("<h3>Alarms</h3>")
    if frame.empty:
        parts.append(note("No alarm in this run."))
    else:
        verdicts = alarm_verdicts(frame, truth_events) if scored else None
        table = _alarm_table(frame, {run: clock.t0_ns}, verdicts).drop(columns=["run"])
        parts.append(scroll(frame_to_html(table, "tpms-alarms")))
        parts.append(note(ALARMS_NOTE))
    if scored:
        parts.append(_run_scores(run, frame, truth_events, float(hours), surface_of_slope, clock))
    return "\n".join(parts)


def _run_scores(
    run: str,
    alarms: pd.DataFrame,
    events: pd.DataFrame,
    hours: float,
    surface_of_slope: SurfaceOfSlope | None,
    clock: _Clock,
) -> str:
    per_event, _ = score_alarms(alarms, events, {run: hours}, surface_of_slope)
    parts = ["<h3>Scoring against the ground truth</h3>"]
    if per_event.empty:
        parts.append(note("No deflation or friction change in the truth of this run: every alarm is false."))
    else:
        table = _score_table(per_event, {run: clock.t0_ns}).drop(columns=["run"])
        parts.append(scroll(frame_to_html(table, "tpms-scores")))
    parts.append(_goals_note())
    return "\n".join(parts)


def campaign_section(
    alarms: pd.DataFrame,
    steps: pd.DataFrame,
    events: pd.DataFrame,
    hours: Mapping[str, float],
    surface_of_slope: SurfaceOfSlope | None,
    run_page: Callable[[str], str],
    family_runs: Mapping[str, set[str]] | None = None,
) -> str:
    """The wheel-speed section of the campaign page (HTML): every run's alarms and, where runs have
    ground truth (``hours``: run -> driving hours of the scored runs), the detection delay of each
    truth event per method and the false alarms per hour per method.

    ``steps``: the runs' wheel_speed rows (``run``, ``time_ns``, at least), for the runs' start times;
    ``run_page``: run -> the relative link of its page.
    """
    frame = _alarm_frame(alarms)
    starts = _starts(steps)
    links = {"run": lambda r: run_page(str(r))}
    runs = sorted(starts)
    parts = ["<h2>Wheel speeds: indirect TPMS and road friction</h2>"]
    runs_text = f"{len(runs)} run{'s' if len(runs) != 1 else ''} with a wheel_speed table"
    parts.append(note(f"{runs_text}, {len(frame)} alarm{'s' if len(frame) != 1 else ''}."))
    verdicts = None
    scores: list[str] = []
    if hours:
        scored = frame["run"].isin(set(hours))
        verdicts = alarm_verdicts(frame[scored], _event_frame(events, set(hours)), family_runs)
        per_event, per_method = score_alarms(frame, events, hours, surface_of_slope, family_runs)
        scores.append(
            f"<h3>Per method, over {len(hours)} run{'s' if len(hours) != 1 else ''} with ground truth</h3>"
        )
        scores.append(scroll(frame_to_html(per_method, "tpms-methods")))
        scores.append(_goals_note())
        scores.append(
            note(
                f"hours: driving (> {DRIVING_SPEED_M_S:g} m/s) summed over the scored runs; a false alarm is "
                "an alarm that detects no truth event; missed counts the undetected events that have a goal."
            )
        )
        scores.append(f"<h3>Detection delay per truth event ({len(per_event)} rows)</h3>")
        if per_event.empty:
            scores.append(note("The truth has no deflation or friction change."))
        else:
            scores.append(scroll(frame_to_html(_score_table(per_event, starts), "tpms-scores", links)))
    parts += scores  # the summary first, then the details
    parts.append("<h3>Alarms</h3>")
    if frame.empty:
        parts.append(note("No alarm in any run."))
    else:
        parts.append(scroll(frame_to_html(_alarm_table(frame, starts, verdicts), "tpms-alarms", links)))
        parts.append(note(ALARMS_NOTE))
    if not hours:
        parts.append(note("No run has ground truth: the alarms are not scored."))
    return "\n".join(parts)
