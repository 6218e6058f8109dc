"""Relative tire radii from the wheel speeds: seed 002 §5 (Table 1).

- delta_13, delta_24: front-rear radius difference on the left and right side, the offsets of the RFI
  filters (:mod:`features.wheel_speed.friction`);
- delta_12, delta_34: left-right difference on the front and rear axle, from a filter on
  ln(omega_left / omega_right) with the path divided out by the measured yaw rate (the "HPY" filter):
  the regression y = -delta + beta ay, where beta takes up the load transfer the fixed compensation
  misses;
- delta_r: the mean radius of the free-rolling wheels against the GPS speed (the "AVI"), for
  diffusion, an exponential smoothing (a linear recursion, ``scipy.signal.lfilter``).

Each delta_ij = (r_i - r_j) / r_nom. :func:`wheel_deviations` solves the five for the change of each
wheel's radius since the calibration by weighted least squares.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from scipy import signal

from features.kalman import FilterTrack, FilterTuning, track
from features.wheel_speed.grid import WHEELS
from features.wheel_speed.params import WheelSpeedParams

AXLES = {"front": ("FL", "FR"), "rear": ("RL", "RR")}
# rows of the least-squares system: which radius difference each delta measures (FL, FR, RL, RR)
DIFFERENCES = {
    "delta_13": (1.0, 0.0, -1.0, 0.0),
    "delta_24": (0.0, 1.0, 0.0, -1.0),
    "delta_12": (1.0, -1.0, 0.0, 0.0),
    "delta_34": (0.0, 0.0, 1.0, -1.0),
}


def axle_tuning(params: WheelSpeedParams) -> FilterTuning:
    return FilterTuning(
        q1=params.q_delta, q2=params.q_load, r=params.r_axle, x0=(0.0, 0.0), p0=(0.005**2, (2e-4) ** 2)
    )


def axle_filter(
    speeds: Mapping[str, np.ndarray], axle: str, ay: np.ndarray, use: np.ndarray, params: WheelSpeedParams
) -> FilterTrack:
    """The HPY filter of one axle on y = ln(omega_left / omega_right) (path and load divided out):
    state (-delta_left_right, beta), regressors (1, ay)."""
    left, right = AXLES[axle]
    y = np.log(np.maximum(speeds[left], 1e-6) / np.maximum(speeds[right], 1e-6))
    ok = use & np.isfinite(y) & np.isfinite(ay)
    return track(np.nan_to_num(y), np.ones(len(y)), np.nan_to_num(ay), ok, axle_tuning(params))


def mean_radius_deviation(
    gps_speed_m_s: np.ndarray,
    free_speeds: list[np.ndarray],
    radius_m: float,
    use: np.ndarray,
    step_s: float,
    time_constant_s: float,
) -> np.ndarray:
    """delta_r of the free-rolling wheels: (GPS speed / (mean omega * R) - 1), smoothed over the
    steps where ``use`` holds with time constant ``time_constant_s`` and held elsewhere (NaN before
    the first). The smoothing is the steady-state Kalman filter of a random walk in white noise."""
    omega = np.mean(free_speeds, axis=0)
    raw = np.divide(gps_speed_m_s, omega * radius_m, out=np.full(len(omega), np.nan), where=omega > 0) - 1.0
    ok = use & np.isfinite(raw)
    out = np.full(len(raw), np.nan)
    if not np.any(ok):
        return out
    alpha = 1.0 - np.exp(-step_s / time_constant_s)
    values = raw[ok]
    smoothed, _ = signal.lfilter([alpha], [1.0, alpha - 1.0], values, zi=[(1.0 - alpha) * values[0]])
    out[ok] = smoothed
    index = np.maximum.accumulate(np.where(ok, np.arange(len(raw)), -1))
    held = index >= 0
    out[held] = out[index[held]]
    return out


def wheel_deviations(
    differences: Mapping[str, tuple[np.ndarray, np.ndarray]],
    mean_free: tuple[np.ndarray, np.ndarray] | None,
    free: tuple[str, ...] = ("RL", "RR"),
) -> tuple[np.ndarray, np.ndarray]:
    """Change of each wheel's relative radius (FL, FR, RL, RR), shape (4, n), and its variance.

    ``differences``: name of :data:`DIFFERENCES` -> (change since calibration, variance), each shape
    (n,), NaN where unknown; ``mean_free``: the change of the mean radius of the ``free`` (undriven)
    wheels against the GPS (and its variance), or None without a GPS speed: the four are then
    relative to their mean. Weighted least squares per step.
    """
    rows, values, weights = [], [], []
    for name, (value, var) in differences.items():
        rows.append(DIFFERENCES[name])
        values.append(value)
        weights.append(1.0 / np.maximum(var, 1e-14))
    if mean_free is not None:
        rows.append(tuple(1.0 / len(free) if w in free else 0.0 for w in WHEELS))
        values.append(mean_free[0])
        weights.append(1.0 / np.maximum(mean_free[1], 1e-14))
    else:
        rows.append((0.25, 0.25, 0.25, 0.25))  # relative to the mean
        values.append(np.zeros(len(values[0])))
        weights.append(np.full(len(values[0]), 1e6))
    a = np.asarray(rows)  # (m, 4)
    y = np.nan_to_num(np.vstack(values))  # (m, n)
    w = np.vstack(weights) * np.isfinite(np.vstack(values))  # (m, n)
    normal = np.einsum("mi,mn,mj->nij", a, w, a)  # (n, 4, 4)
    rhs = np.einsum("mi,mn,mn->ni", a, w, y)  # (n, 4)
    normal += np.eye(4) * 1e-3  # regularises steps where a difference is unknown
    solution = np.linalg.solve(normal, rhs[..., None])[..., 0]
    variance = np.diagonal(np.linalg.inv(normal), axis1=1, axis2=2)
    known = np.all(np.isfinite(np.vstack(values)), axis=0)
    solution[~known] = np.nan
    return solution.T, variance.T


def static_load_share(load_front_n: float, load_rear_n: float) -> dict[str, float]:
    """Each wheel's static load over the mean wheel load (1)."""
    mean = (load_front_n + load_rear_n) / 2.0
    return {w: (load_front_n if w[0] == "F" else load_rear_n) / mean for w in WHEELS}
