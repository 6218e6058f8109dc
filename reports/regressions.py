"""Regressions of the tire features against their targets: seed 001 chapter 4 on a campaign.

Every fit is a straight line ``target = slope * feature + intercept`` (the form of seed 001 Table 8,
``Fy = slope * deflection + constant``), fitted by ordinary least squares and by two robust
alternatives, Theil-Sen and Huber. ``r2`` and ``rmse`` are those of the fitted line on the data
whatever the method, in the target's units (``rmse``) and dimensionless (``r2``).

Analyses (only valid revolutions, ``analysis`` column of :func:`regressions`):

- ``load_transfer`` (§4.3): change of Fz vs change of contact length after the reset at the
  onset of steering (or, for braking / acceleration runs, of the longitudinal acceleration);
- ``lateral`` (§4.4, Table 8): ``defl_a2`` and ``lat_mean_cp`` vs ``fy_n`` per steering run;
- ``longitudinal`` (§4.5): ``radial_peak_diff`` vs ``fx_n`` and vs ``ax_m_s2``, front vs rear;
- ``pressure`` (§4.6): pressure vs first-mode frequency of the straight runs at each speed, and
  :func:`pressure_classifier`;
- ``alignment`` (§4.7.1): straight-run lateral offset per wheel (a constant fit: the intercept is
  the offset, ``rmse`` its scatter), and :func:`alignment_table`;
- ``ltr`` (§3.4.4): load transfer ratio from contact lengths where both wheels of an axle or a side
  are instrumented; :func:`ltr_note` says when it cannot be computed.

Campaign-wide fits have ``run`` = ``"*"`` (``"*@13.4m/s"`` for the straight runs of one speed).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Literal

import numpy as np
import pandas as pd
from scipy import stats

from reports.inputs import ReportInputs
from reports.overview import campaign_families_note

Method = Literal["ols", "theil_sen", "huber"]
METHODS: tuple[Method, ...] = ("ols", "theil_sen", "huber")
ANALYSES = ("load_transfer", "lateral", "longitudinal", "pressure", "alignment", "ltr")
COLUMNS = [
    "analysis",
    "run",
    "wheel",
    "feature",
    "target",
    "method",
    "slope",
    "intercept",
    "rmse",
    "r2",
    "n",
    "note",
]
HUBER_K = 1.345  # the tuning constant of 95 % efficiency under Gaussian noise
MAD_TO_SIGMA = 1.4826

STEERING_MANEUVERS = ("steady_state", "sine_steer", "lane_change")
LONGITUDINAL_MANEUVERS = ("braking", "acceleration")
STEER_MIN_PEAK_RAD = 0.1  # steering-wheel angle: below this a run does not steer
STEER_NOISE_RAD = 0.005
AX_MIN_PEAK_M_S2 = 1.0
AX_NOISE_M_S2 = 0.1
BASELINE_S = 1.0  # the signal's rest value: its median over the first second of the run
RESET_WINDOW_S = 1.0  # contact length and Fz are zeroed with their medians over this long before onset
MIN_FIT_POINTS = 5
THEIL_SEN_MAX_POINTS = 2000
FRONT, REAR = ("FL", "FR"), ("RL", "RR")


@dataclass(frozen=True)
class Fit:
    """A fitted line ``y = slope * x + intercept``: ``slope`` in y units per x unit, ``intercept``
    and ``rmse`` in y units, ``r2`` dimensionless (1 - SS_res / SS_tot, NaN when y is constant),
    ``n`` the number of finite (x, y) pairs used."""

    slope: float
    intercept: float
    rmse: float
    r2: float
    n: int


def _score(x: np.ndarray, y: np.ndarray, slope: float, intercept: float) -> Fit:
    residual = y - (slope * x + intercept)
    ss_res = float(np.sum(residual**2))
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - ss_res / ss_tot if ss_tot > 0 else math.nan
    return Fit(float(slope), float(intercept), math.sqrt(ss_res / len(y)), r2, len(y))


def _mad_sigma(residual: np.ndarray) -> float:
    return MAD_TO_SIGMA * float(np.median(np.abs(residual - np.median(residual))))


def _huber_weights(residual: np.ndarray, scale: float) -> np.ndarray:
    u = np.abs(residual) / scale
    return np.where(u <= HUBER_K, 1.0, HUBER_K / np.maximum(u, 1e-300))


def _huber_line(x: np.ndarray, y: np.ndarray, max_iter: int = 100, tol: float = 1e-10) -> tuple[float, float]:
    """Huber M-estimate by iteratively reweighted least squares, scale = MAD of the residuals."""
    design = np.column_stack([x, np.ones_like(x)])
    beta = np.linalg.lstsq(design, y, rcond=None)[0]
    for _ in range(max_iter):
        residual = y - design @ beta
        scale = _mad_sigma(residual)
        if scale <= 0:  # more than half the points on the line: it is the fit
            break
        sw = np.sqrt(_huber_weights(residual, scale))
        new = np.linalg.lstsq(design * sw[:, None], y * sw, rcond=None)[0]
        done = np.all(np.abs(new - beta) <= tol * (1.0 + np.abs(beta)))
        beta = new
        if done:
            break
    return float(beta[0]), float(beta[1])


def _huber_location(y: np.ndarray, max_iter: int = 100, tol: float = 1e-10) -> float:
    mu = float(np.median(y))
    for _ in range(max_iter):
        scale = _mad_sigma(y - mu)
        if scale <= 0:
            break
        w = _huber_weights(y - mu, scale)
        new = float(np.sum(w * y) / np.sum(w))
        if abs(new - mu) <= tol * (1.0 + abs(mu)):
            return new
        mu = new
    return mu


def _finite_pairs(x: Iterable[float], y: Iterable[float]) -> tuple[np.ndarray, np.ndarray]:
    x = np.asarray(x, dtype=np.float64).ravel()
    y = np.asarray(y, dtype=np.float64).ravel()
    if x.shape != y.shape:
        raise ValueError(f"x and y differ in length: {x.size} != {y.size}")
    ok = np.isfinite(x) & np.isfinite(y)
    return x[ok], y[ok]


def _subsample(n: int, limit: int) -> np.ndarray:
    """Evenly spaced indices of at most ``limit`` of ``n`` points (deterministic)."""
    if n <= limit:
        return np.arange(n)
    return np.unique(np.linspace(0, n - 1, limit).round().astype(np.int64))


def fit_line(x: Iterable[float], y: Iterable[float], method: Method = "ols") -> Fit:
    """Fit ``y = slope * x + intercept`` by ``method``; pairs with a NaN (or inf) are dropped.

    ``ols``: least squares; ``theil_sen``: median of pairwise slopes (``scipy.stats.theilslopes``),
    intercept median(y) - slope * median(x) (on at most ``THEIL_SEN_MAX_POINTS`` evenly spaced
    pairs: the estimator holds all n² / 2 pairwise slopes in memory); ``huber``: Huber M-estimate
    (k = 1.345 on a MAD scale of the residuals) by iteratively reweighted least squares from the
    OLS start. Fewer than two
    pairs, or a constant x, give NaN coefficients (``n`` still counts the pairs).
    """
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; expected one of {', '.join(METHODS)}")
    xs, ys = _finite_pairs(x, y)
    if len(xs) < 2 or np.ptp(xs) == 0:
        return Fit(math.nan, math.nan, math.nan, math.nan, len(xs))
    if method == "ols":
        slope, intercept = np.polyfit(xs, ys, 1)
    elif method == "theil_sen":
        take = _subsample(len(xs), THEIL_SEN_MAX_POINTS)
        result = stats.theilslopes(ys[take], xs[take])
        slope, intercept = result.slope, result.intercept
    else:
        slope, intercept = _huber_line(xs, ys)
    return _score(xs, ys, float(slope), float(intercept))


def fit_location(y: Iterable[float], method: Method = "ols") -> Fit:
    """A constant fit ``y = intercept`` (slope NaN): the mean (``ols``), the median (``theil_sen``)
    or the Huber location (``huber``); ``rmse`` is the RMS deviation from it, ``r2`` NaN."""
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; expected one of {', '.join(METHODS)}")
    ys = np.asarray(y, dtype=np.float64).ravel()
    ys = ys[np.isfinite(ys)]
    if len(ys) == 0:
        return Fit(math.nan, math.nan, math.nan, math.nan, 0)
    if method == "ols":
        mu = float(ys.mean())
    elif method == "theil_sen":
        mu = float(np.median(ys))
    else:
        mu = _huber_location(ys)
    return Fit(math.nan, mu, math.sqrt(float(np.mean((ys - mu) ** 2))), math.nan, len(ys))


# --------------------------------------------------------------------------------------------- helpers


def _rows(
    analysis: str,
    run: str,
    wheel: str,
    feature: str,
    target: str,
    x: Iterable[float] | None,
    y: Iterable[float],
    note: str = "",
) -> list[dict]:
    """One row per method; ``x`` None means a constant fit of ``y``. Nothing below MIN_FIT_POINTS."""
    rows = []
    for method in METHODS:
        fit = fit_location(y, method) if x is None else fit_line(x, y, method)
        if fit.n < MIN_FIT_POINTS:
            return []
        rows.append(
            {
                "analysis": analysis,
                "run": run,
                "wheel": wheel,
                "feature": feature,
                "target": target,
                "method": method,
                "slope": fit.slope,
                "intercept": fit.intercept,
                "rmse": fit.rmse,
                "r2": fit.r2,
                "n": fit.n,
                "note": note,
            }
        )
    return rows


def _valid(inputs: ReportInputs) -> pd.DataFrame:
    revs = inputs.revolutions
    if revs.empty:
        return revs
    return revs[revs["valid"].astype(bool)]


def _has(frame: pd.DataFrame, *columns: str) -> bool:
    return all(c in frame and frame[c].notna().any() for c in columns)


def _seconds(group: pd.DataFrame) -> np.ndarray:
    centre = group["t_centre_ns"].to_numpy(dtype=np.int64)
    return (centre - centre.min()) / 1e9 if len(centre) else np.zeros(0)


def detect_onset(t_s: np.ndarray, signal: np.ndarray, min_peak: float, noise_floor: float) -> int | None:
    """Index of the sample where ``signal`` (any unit) leaves its rest value, or None.

    The rest value is the median over the first ``BASELINE_S`` seconds (at least 3 samples); the
    signal must depart from it by ``min_peak`` somewhere. The onset is the first sample beyond
    max(20 % of the peak departure, 5 noise sigma), moved back over the samples already beyond
    3 noise sigma (noise: MAD of the rest, at least ``noise_floor``).
    """
    t_s = np.asarray(t_s, dtype=np.float64)
    signal = np.asarray(signal, dtype=np.float64)
    ok = np.isfinite(signal) & np.isfinite(t_s)
    if ok.sum() < 5:
        return None
    index = np.flatnonzero(ok)
    t, s = t_s[ok], signal[ok]
    rest = t <= t[0] + BASELINE_S
    rest[: min(3, len(rest))] = True
    base = float(np.median(s[rest]))
    noise = max(_mad_sigma(s[rest] - base), noise_floor)
    dev = np.abs(s - base)
    peak = float(dev.max())
    if peak < min_peak:
        return None
    beyond = np.flatnonzero(dev > max(0.2 * peak, 5 * noise))
    if len(beyond) == 0:
        return None
    i = int(beyond[0])
    while i > 0 and dev[i - 1] > 3 * noise:
        i -= 1
    return int(index[i])


def _is_steering(group: pd.DataFrame) -> bool:
    maneuver = str(group["maneuver"].iloc[0]) if "maneuver" in group and len(group) else ""
    if maneuver in STEERING_MANEUVERS:
        return True
    if maneuver or not _has(group, "steer_rad"):
        return False
    steer = group["steer_rad"].to_numpy(dtype=np.float64)
    return detect_onset(_seconds(group), steer, STEER_MIN_PEAK_RAD, STEER_NOISE_RAD) is not None


def _speed_label(speed_m_s: float) -> str:
    return f"*@{speed_m_s:.1f}m/s"


# ------------------------------------------------------------------------------------ load transfer


def _load_transfer(revs: pd.DataFrame) -> list[dict]:
    rows: list[dict] = []
    if not _has(revs, "fz_n", "contact_length_m"):
        return rows
    pooled: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for (run, wheel), all_revs in revs.sort_values("t_centre_ns").groupby(["run", "wheel"], sort=True):
        maneuver = str(all_revs["maneuver"].iloc[0])
        if _is_steering(all_revs) and _has(all_revs, "steer_rad"):
            signal, name, min_peak, noise = "steer_rad", "steering", STEER_MIN_PEAK_RAD, STEER_NOISE_RAD
        elif maneuver in LONGITUDINAL_MANEUVERS and _has(all_revs, "ax_m_s2"):
            signal, name, min_peak, noise = (
                "ax_m_s2",
                "longitudinal acceleration",
                AX_MIN_PEAK_M_S2,
                AX_NOISE_M_S2,
            )
        else:
            continue
        t = _seconds(all_revs)
        onset = detect_onset(t, all_revs[signal].to_numpy(dtype=np.float64), min_peak, noise)
        if onset is None:
            continue
        t_onset = t[onset]
        cl = all_revs["contact_length_m"].to_numpy(dtype=np.float64)
        fz = all_revs["fz_n"].to_numpy(dtype=np.float64)
        before = (t < t_onset) & (t >= t_onset - RESET_WINDOW_S) & np.isfinite(cl) & np.isfinite(fz)
        if not before.any():
            continue
        after = np.arange(len(t)) >= onset
        d_cl = cl[after] - np.median(cl[before])
        d_fz = fz[after] - np.median(fz[before])
        note = (
            f"reset at {name} onset t = {t_onset:.2f} s (run clock from the first revolution), "
            f"zeroed with the medians of {int(before.sum())} revolutions before it"
        )
        fits = _rows("load_transfer", run, wheel, "delta_contact_length_m", "delta_fz_n", d_cl, d_fz, note)
        rows += fits
        if fits and signal == "steer_rad":
            pooled.setdefault(wheel, []).append((d_cl, d_fz))
    for wheel, parts in sorted(pooled.items()):
        d_cl = np.concatenate([p[0] for p in parts])
        d_fz = np.concatenate([p[1] for p in parts])
        note = f"all {len(parts)} steering runs, each reset at its steering onset"
        rows += _rows("load_transfer", "*", wheel, "delta_contact_length_m", "delta_fz_n", d_cl, d_fz, note)
    return rows


# ------------------------------------------------------------------------------------ lateral


def _lateral(revs: pd.DataFrame) -> list[dict]:
    rows: list[dict] = []
    if not _has(revs, "fy_n"):
        return rows
    steering = [g for _, g in revs.groupby(["run", "wheel"], sort=True) if _is_steering(g)]
    for feature in ("defl_a2", "lat_mean_cp"):
        if feature not in revs:
            continue
        for group in steering:
            run, wheel = str(group["run"].iloc[0]), str(group["wheel"].iloc[0])
            rows += _rows("lateral", run, wheel, feature, "fy_n", group[feature], group["fy_n"])
        for wheel in sorted({str(g["wheel"].iloc[0]) for g in steering}):
            parts = [g for g in steering if g["wheel"].iloc[0] == wheel]
            pooled = pd.concat(parts)
            note = f"all {len(parts)} steering runs"
            rows += _rows("lateral", "*", wheel, feature, "fy_n", pooled[feature], pooled["fy_n"], note)
    return rows


# ------------------------------------------------------------------------------------ longitudinal


def _axle(wheel: str) -> str:
    return "front" if wheel in FRONT else "rear" if wheel in REAR else "?"


def _longitudinal(revs: pd.DataFrame) -> list[dict]:
    rows: list[dict] = []
    if "radial_peak_diff" not in revs:
        return rows
    runs = revs[revs["maneuver"].isin(LONGITUDINAL_MANEUVERS)]
    for target in ("fx_n", "ax_m_s2"):
        if not _has(runs, target):
            continue
        for (run, wheel), group in runs.groupby(["run", "wheel"], sort=True):
            note = f"{_axle(wheel)} wheel, {group['maneuver'].iloc[0]}"
            rows += _rows(
                "longitudinal", run, wheel, "radial_peak_diff", target,
                group["radial_peak_diff"], group[target], note,
            )  # fmt: skip
        for wheel, group in runs.groupby("wheel", sort=True):
            names = ", ".join(sorted(group["run"].unique()))
            note = f"{_axle(wheel)} wheel, braking + acceleration runs: {names}"
            rows += _rows(
                "longitudinal", "*", wheel, "radial_peak_diff", target,
                group["radial_peak_diff"], group[target], note,
            )  # fmt: skip
    return rows


def longitudinal_comparison(
    inputs: ReportInputs, driving_m_s2: float = 0.5, free_m_s2: float = 0.2
) -> pd.DataFrame:
    """Front vs rear ``radial_peak_diff`` (m/s²) by phase, the comparison of seed 001 §4.5.

    Valid revolutions of every run are put in a phase by the vehicle ``ax_m_s2``: ``driving``
    (ax > ``driving_m_s2``), ``free rolling`` (|ax| < ``free_m_s2``, straight runs only), ``braking``
    (ax < -``driving_m_s2``). Columns: ``wheel``, ``axle``, ``phase``, ``mean``, ``median``, ``std``,
    ``n``, plus ``fx_mean_n`` (the reference force, NaN without one).
    """
    revs = _valid(inputs)
    columns = ["wheel", "axle", "phase", "mean", "median", "std", "n", "fx_mean_n"]
    if revs.empty or not _has(revs, "ax_m_s2", "radial_peak_diff"):
        return pd.DataFrame(columns=columns)
    ax = revs["ax_m_s2"]
    phases = {
        "driving": revs[ax > driving_m_s2],
        "free rolling": revs[(ax.abs() < free_m_s2) & (revs["maneuver"] == "straight")],
        "braking": revs[ax < -driving_m_s2],
    }
    out = []
    for wheel in sorted(revs["wheel"].unique()):
        for phase, subset in phases.items():
            values = subset.loc[subset["wheel"] == wheel, "radial_peak_diff"].dropna()
            fx = subset.loc[subset["wheel"] == wheel, "fx_n"] if "fx_n" in subset else pd.Series([])
            out.append(
                {
                    "wheel": wheel,
                    "axle": _axle(wheel),
                    "phase": phase,
                    "mean": float(values.mean()) if len(values) else math.nan,
                    "median": float(values.median()) if len(values) else math.nan,
                    "std": float(values.std()) if len(values) > 1 else math.nan,
                    "n": len(values),
                    "fx_mean_n": float(fx.mean()) if fx.notna().any() else math.nan,
                }
            )
    return pd.DataFrame(out, columns=columns)


# ------------------------------------------------------------------------------------ pressure


def _mode_windows(inputs: ReportInputs, modes: tuple[int, ...] = (1,)) -> pd.DataFrame:
    """One row per mode window of the straight runs: ``run``, ``wheel``, ``window``, the frequency
    of each mode in ``modes`` as ``mode<k>_hz`` (windows missing one are dropped), ``pressure_kpa``
    of the wheel and the nominal ``group_speed_m_s`` of the run (the configured speed rounded to
    0.1 m/s, else the median window speed)."""
    freq_columns = [f"mode{k}_hz" for k in modes]
    columns = ["run", "wheel", "window", *freq_columns, "pressure_kpa", "group_speed_m_s"]
    modes_table = inputs.modes
    if modes_table.empty or inputs.runs.empty or not len(modes):
        return pd.DataFrame(columns=columns)
    runs = inputs.runs.set_index("run")
    table = modes_table[modes_table["run"].map(runs["maneuver"]) == "straight"].copy()
    if "window" not in table:
        table["window"] = table.groupby(["run", "wheel", "mode"]).cumcount()
    keys = ["run", "wheel", "window"]
    wide = table.pivot_table(index=keys, columns="mode", values="freq_hz", aggfunc="first")
    speed = table.groupby(keys)["speed_m_s"].median()
    wide = wide.reindex(columns=list(modes))
    wide.columns = freq_columns
    wide["window_speed_m_s"] = speed
    wide = wide.reset_index().dropna(subset=freq_columns)
    wide["pressure_kpa"] = np.asarray(
        [
            runs.at[run, f"pressure_kpa_{wheel}"] if f"pressure_kpa_{wheel}" in runs else math.nan
            for run, wheel in zip(wide["run"], wide["wheel"], strict=True)
        ],
        dtype=np.float64,
    )
    nominal = wide["run"].map(runs["speed_m_s"]).astype(np.float64)
    measured = wide.groupby("run")["window_speed_m_s"].transform("median")
    wide["group_speed_m_s"] = nominal.fillna(measured).round(1)
    wide = wide[np.isfinite(wide["pressure_kpa"])]
    return wide[columns].reset_index(drop=True)


def _pressure(inputs: ReportInputs) -> list[dict]:
    rows: list[dict] = []
    windows = _mode_windows(inputs, (1,))
    for speed, group in windows.groupby("group_speed_m_s", sort=True):
        if group["pressure_kpa"].nunique() < 2:
            continue
        label = _speed_label(float(speed))
        names = ", ".join(sorted(group["run"].unique()))
        for wheel, sub in [*group.groupby("wheel", sort=True), ("*", group)]:
            if sub["pressure_kpa"].nunique() < 2:
                continue
            note = f"straight runs at {speed:.1f} m/s, one point per mode window: {names}"
            rows += _rows("pressure", label, str(wheel), "mode1_freq_hz", "pressure_kpa",
                          sub["mode1_hz"], sub["pressure_kpa"], note)  # fmt: skip
    return rows


def pressure_classifier(
    inputs: ReportInputs, speed_m_s: float | None = None, modes: tuple[int, ...] = (1,)
) -> tuple[dict, pd.DataFrame]:
    """Nearest-centroid classifier of the tire pressure from the frequencies of ``modes`` (default
    the first mode alone), evaluated leave-one-window-out over the mode windows of the straight runs
    at one speed, both wheels pooled.

    ``speed_m_s`` picks the speed group (nearest nominal run speed); None takes the one with the most
    pressure classes (then the most windows). Each window is given the class whose centroid over the
    *other* windows is nearest, distances in units of the pooled within-class std of each mode over
    those windows (for one mode: plain Hz); a class with a single window cannot be predicted once it
    is left out. Returns ``(summary, confusion)``. ``summary``: ``speed_m_s``, ``modes``,
    ``n_windows``, ``classes_kpa``, ``centroids_hz`` (class -> list of mode frequencies, Hz, over all
    windows), ``accuracy``, ``separation`` (smallest distance between two centroids in pooled
    within-class std), ``windows`` (list of dicts ``run``, ``wheel``, ``window``, ``true_kpa``,
    ``predicted_kpa``), ``runs``, ``method``, ``note``. ``confusion`` counts windows, index the true
    pressure (kPa), columns the predicted pressure (kPa). With no speed having two pressures: empty
    summary values and an empty frame.
    """
    modes = tuple(modes)
    names = ", ".join(str(m) for m in modes)
    method = f"nearest centroid on the frequencies of mode {names}, leave-one-window-out"
    windows = _mode_windows(inputs, modes)
    windows = windows.assign(class_kpa=windows["pressure_kpa"].round(1))
    groups = {float(s): g for s, g in windows.groupby("group_speed_m_s") if g["class_kpa"].nunique() >= 2}
    if not groups:
        summary = {"speed_m_s": math.nan, "modes": list(modes), "n_windows": 0, "classes_kpa": [],
                   "centroids_hz": {}, "accuracy": math.nan, "separation": math.nan, "windows": [],
                   "runs": [], "method": method,
                   "note": "no speed has straight runs at two or more pressures"}  # fmt: skip
        empty = pd.DataFrame(index=pd.Index([], name="true_kpa"), columns=pd.Index([], name="predicted_kpa"))
        return summary, empty
    if speed_m_s is None:
        speed = max(groups, key=lambda s: (groups[s]["class_kpa"].nunique(), len(groups[s])))
    else:
        speed = min(groups, key=lambda s: abs(s - speed_m_s))
    group = groups[speed].reset_index(drop=True)
    freq = group[[f"mode{k}_hz" for k in modes]].to_numpy(dtype=np.float64)
    truth = group["class_kpa"].to_numpy(dtype=np.float64)
    classes = np.unique(truth)

    def centroids_and_sigma(keep: np.ndarray) -> tuple[list[float], np.ndarray, np.ndarray]:
        present = [float(c) for c in classes if np.any(keep & (truth == c))]
        centres = np.array([freq[keep & (truth == c)].mean(axis=0) for c in present])
        residual = freq[keep] - centres[np.searchsorted(present, truth[keep])]
        dof = int(keep.sum()) - len(present)
        sigma = np.sqrt(np.sum(residual**2, axis=0) / dof) if dof > 0 else np.ones(len(modes))
        return present, centres, np.where(sigma > 0, sigma, 1.0)

    predicted = np.full(len(group), math.nan)
    for i in range(len(group)):
        present, centres, sigma = centroids_and_sigma(np.arange(len(group)) != i)
        distance = np.sqrt(np.sum(((centres - freq[i]) / sigma) ** 2, axis=1))
        predicted[i] = present[int(np.argmin(distance))]
    confusion = pd.crosstab(
        pd.Series(truth, name="true_kpa"), pd.Series(predicted, name="predicted_kpa")
    ).reindex(index=classes, columns=classes, fill_value=0)
    confusion.index.name, confusion.columns.name = "true_kpa", "predicted_kpa"
    present, centres, sigma = centroids_and_sigma(np.ones(len(group), dtype=bool))
    scaled = centres / sigma
    gaps = [float(np.linalg.norm(scaled[i] - scaled[j])) for i in range(len(present)) for j in range(i)]
    summary = {
        "speed_m_s": speed,
        "modes": list(modes),
        "n_windows": len(group),
        "classes_kpa": present,
        "centroids_hz": {c: [float(f) for f in centre] for c, centre in zip(present, centres, strict=True)},
        "accuracy": float(np.mean(predicted == truth)),
        "separation": min(gaps),
        "windows": [
            {"run": r, "wheel": w, "window": int(k), "true_kpa": float(t), "predicted_kpa": float(p)}
            for r, w, k, t, p in zip(
                group["run"], group["wheel"], group["window"], truth, predicted, strict=True
            )
        ],
        "runs": sorted(group["run"].unique()),
        "method": method,
        "note": f"{len(group)} windows of {group['run'].nunique()} straight runs at {speed:.1f} m/s, "
        "both wheels pooled",
    }
    return summary, confusion


# ------------------------------------------------------------------------------------ alignment

ALIGNMENT_FEATURES = ("lat_mean_cp", "defl_a0", "defl_a2")


def _straight(revs: pd.DataFrame) -> pd.DataFrame:
    return revs[revs["maneuver"] == "straight"] if "maneuver" in revs else revs.iloc[:0]


def _alignment(revs: pd.DataFrame) -> list[dict]:
    rows: list[dict] = []
    straight = _straight(revs)
    for feature in ALIGNMENT_FEATURES:
        if feature not in straight:
            continue
        for wheel, group in straight.groupby("wheel", sort=True):
            note = (
                f"{_axle(wheel)} wheel, constant fit over {group['run'].nunique()} straight runs: "
                "intercept = offset, rmse = its scatter"
            )
            rows += _rows("alignment", "*", wheel, feature, "straight_offset", None, group[feature], note)
    return rows


def alignment_table(inputs: ReportInputs) -> pd.DataFrame:
    """Straight-run lateral offset per wheel (seed 001 §4.7.1): for every straight run and for all of
    them (``run`` = ``"*"``), the mean, median and std of ``lat_mean_cp`` (m/s²), ``defl_a0`` and
    ``defl_a2`` (the constant and quadratic terms of the deflection fit, in their units), with ``n``,
    ``fy_est_n`` (the mean ``defl_a2`` turned into a lateral force, N, by the campaign-wide OLS
    lateral fit of that wheel over the steering runs; NaN without reference forces) and
    ``fy_mean_n`` (the mean reference lateral force, N). A toe or camber error shows as a lateral
    force that differs between wheels while the vehicle runs straight."""
    columns = ["run", "wheel", "axle", "n"]
    columns += [f"{f}_{s}" for f in ALIGNMENT_FEATURES for s in ("mean", "median", "std")]
    columns += ["fy_est_n", "fy_mean_n"]
    revs = _valid(inputs)
    straight = _straight(revs)
    if straight.empty:
        return pd.DataFrame(columns=columns)
    lateral = {}
    if not revs.empty and _has(revs, "fy_n", "defl_a2"):
        for wheel, group in revs.groupby("wheel"):
            steering = [g for _, g in group.groupby("run") if _is_steering(g)]
            if steering:
                pooled = pd.concat(steering)
                lateral[wheel] = fit_line(pooled["defl_a2"], pooled["fy_n"])
    out = []
    parts = [*straight.groupby(["run", "wheel"], sort=True)]
    parts += [(("*", w), g) for w, g in straight.groupby("wheel", sort=True)]
    for (run, wheel), group in parts:
        row: dict = {"run": run, "wheel": wheel, "axle": _axle(wheel), "n": len(group)}
        for feature in ALIGNMENT_FEATURES:
            values = group[feature].dropna() if feature in group else pd.Series([], dtype=float)
            row[f"{feature}_mean"] = float(values.mean()) if len(values) else math.nan
            row[f"{feature}_median"] = float(values.median()) if len(values) else math.nan
            row[f"{feature}_std"] = float(values.std()) if len(values) > 1 else math.nan
        fit = lateral.get(wheel)
        row["fy_est_n"] = fit.slope * row["defl_a2_mean"] + fit.intercept if fit else math.nan
        fy = group["fy_n"] if "fy_n" in group else pd.Series([], dtype=float)
        row["fy_mean_n"] = float(fy.mean()) if fy.notna().any() else math.nan
        out.append(row)
    return pd.DataFrame(out, columns=columns)


# ------------------------------------------------------------------------------------ LTR

# (left or front, right or rear, feature, target) for each pair; LTR = (R - L) / (R + L)
PAIRS = {
    "FL+FR": ("FL", "FR", "ltr_contact_length", "ltr_fz"),
    "RL+RR": ("RL", "RR", "ltr_contact_length", "ltr_fz"),
    "FL+RL": ("RL", "FL", "lon_tr_contact_length", "lon_tr_fz"),
    "FR+RR": ("RR", "FR", "lon_tr_contact_length", "lon_tr_fz"),
}


def _pairs(revs: pd.DataFrame) -> list[str]:
    wheels = set(revs["wheel"].unique()) if not revs.empty else set()
    return [name for name, (a, b, _, _) in PAIRS.items() if a in wheels and b in wheels]


def ltr_note(inputs: ReportInputs) -> str:
    """Why the load transfer ratio is (or is not) computed for this campaign."""
    revs = inputs.revolutions
    wheels = sorted(revs["wheel"].unique()) if not revs.empty else []
    pairs = _pairs(revs)
    if not wheels:
        families = campaign_families_note(inputs.families)
        return "LTR not computed: no run has tire features" + (f". {families}" if families else "")
    if pairs:
        return (
            f"LTR = (Fz_R - Fz_L) / (Fz_R + Fz_L) from contact lengths for {', '.join(pairs)} "
            "(axle pairs: lateral ratio right vs left; side pairs: the same ratio front vs rear), "
            "the other wheel interpolated to each revolution's centre (seed 001 §3.4.4)"
        )
    return (
        "LTR not computed: it needs both wheels of an axle (FL+FR or RL+RR) or of a side (FL+RL or "
        f"FR+RR) instrumented, and this campaign has tire features of {', '.join(wheels)} only "
        "(as seed 001 §3.4.4: one sensor per axle, front right and rear left)"
    )


def _ratio(first: np.ndarray, second: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        return (second - first) / (second + first)


def _ltr(revs: pd.DataFrame) -> list[dict]:
    rows: list[dict] = []
    for pair in _pairs(revs):
        a, b, feature, target = PAIRS[pair]
        pooled: list[pd.DataFrame] = []
        for run, group in revs.groupby("run", sort=True):
            wa = group[group["wheel"] == a].sort_values("t_centre_ns")
            wb = group[group["wheel"] == b].sort_values("t_centre_ns")
            if len(wa) < 2 or len(wb) < 2:
                continue
            t = wa["t_centre_ns"].to_numpy(dtype=np.float64)
            tb = wb["t_centre_ns"].to_numpy(dtype=np.float64)
            inside = (t >= tb[0]) & (t <= tb[-1])
            cl_b = np.interp(t, tb, wb["contact_length_m"].to_numpy(dtype=np.float64))
            fz_b = np.interp(t, tb, wb["fz_n"].to_numpy(dtype=np.float64))
            frame = pd.DataFrame(
                {
                    "x": _ratio(wa["contact_length_m"].to_numpy(dtype=np.float64), cl_b)[inside],
                    "y": _ratio(wa["fz_n"].to_numpy(dtype=np.float64), fz_b)[inside],
                }
            )
            note = f"{b} interpolated to the centres of {a}'s revolutions"
            rows += _rows("ltr", run, pair, feature, target, frame["x"], frame["y"], note)
            pooled.append(frame)
        if pooled:
            frame = pd.concat(pooled)
            rows += _rows("ltr", "*", pair, feature, target, frame["x"], frame["y"], "all runs")
    return rows


# ------------------------------------------------------------------------------------ entry points


def regressions(inputs: ReportInputs) -> pd.DataFrame:
    """Every regression of the campaign, one row per (analysis, run, wheel, feature, target,
    method): the CONTRACT columns ``run, wheel, feature, target, slope, intercept, rmse, r2, n``
    plus ``analysis``, ``method`` and ``note``. Units: ``slope`` in target units per feature unit
    (e.g. N per m of contact length), ``intercept`` and ``rmse`` in target units. Only valid
    revolutions; fits with fewer than 5 points are left out."""
    revs = _valid(inputs)
    rows: list[dict] = []
    if not revs.empty:
        revs = revs.sort_values(["run", "wheel", "t_centre_ns"])
        rows += _load_transfer(revs)
        rows += _lateral(revs)
        rows += _longitudinal(revs)
    rows += _pressure(inputs)
    if not revs.empty:
        rows += _alignment(revs)
        rows += _ltr(revs)
    frame = pd.DataFrame(rows, columns=COLUMNS)
    for column in ("slope", "intercept", "rmse", "r2"):
        frame[column] = frame[column].astype(np.float64)
    frame["n"] = frame["n"].astype(np.int64)
    for column in ("analysis", "run", "wheel", "feature", "target", "method", "note"):
        frame[column] = frame[column].astype(str)
    return frame


def _cell(value: object) -> str:
    if value is None:
        return ""
    if isinstance(value, bool | np.bool_):
        return str(bool(value))
    if isinstance(value, int | np.integer):
        return str(int(value))
    if isinstance(value, float | np.floating):
        v = float(value)
        if not math.isfinite(v):
            return "" if math.isnan(v) else str(v)
        a = abs(v)
        if a == 0:
            return "0"
        if a >= 1e4:
            return f"{v:.0f}"
        if a >= 100:
            return f"{v:.1f}"
        if a >= 1e-3:
            return f"{v:.4g}" if a < 1 else f"{v:.3f}"
        return f"{v:.3e}"
    return str(value).replace("|", "\\|").replace("\n", " ")


def to_markdown(frame: pd.DataFrame) -> str:
    """``frame`` as a GitHub Markdown table: integers as such, floats to about 4 significant digits
    (no exponent from 0.001 up), NaN as an empty cell, ``|`` escaped. Numeric columns right-aligned."""
    columns = [str(c) for c in frame.columns]
    numeric = [pd.api.types.is_numeric_dtype(frame[c]) for c in frame.columns]
    lines = [
        "| " + " | ".join(c.replace("|", "\\|") for c in columns) + " |",
        "|" + "|".join("---:" if num else "---" for num in numeric) + "|",
    ]
    for row in frame.itertuples(index=False, name=None):
        lines.append("| " + " | ".join(_cell(v) for v in row) + " |")
    return "\n".join(lines) + "\n"
