"""A two-parameter Kalman filter with change detection, the estimator shape of seed 002.

The model is a linear regression whose two parameters drift as random walks:

    x_{t+1} = x_t + v_t,        cov(v_t) = diag(q1, q2)
    y_t     = phi1_t x1_t + phi2_t x2_t + e_t,   var(e_t) = r

(seed 002 §2: x = (1/k, delta), phi = (mu, 1), y = slip). Unequal ``q1``, ``q2`` give the two
parameters unequal adaptation gains. A two-sided CUSUM of the normalised innovations detects abrupt
changes (Gustafsson, *Adaptive filtering and change detection*, ch. 3); at an alarm the variances are
raised to ``reset_var1`` and ``reset_var2``, so the filter re-converges at once and the data decide which
parameter moved. The recursion is a loop
over plain Python floats: two states need no matrices, and at 10 Hz one hour of data is 36 000 steps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class FilterTuning:
    """Process variances per step (``q1``, ``q2``), measurement variance ``r`` and the start."""

    q1: float
    q2: float
    r: float
    x0: tuple[float, float]
    p0: tuple[float, float]
    cusum_drift: float = math.inf  # inf: no change detection
    cusum_threshold: float = math.inf
    reset_var1: float = 0.0
    reset_var2: float = 0.0


@dataclass(frozen=True)
class FilterTrack:
    """The filter over time, one value per step: states, their variances, the normalised
    innovation, the CUSUM statistic (the larger side) and where it alarmed."""

    x1: np.ndarray
    x2: np.ndarray
    var1: np.ndarray
    var2: np.ndarray
    innovation: np.ndarray
    cusum: np.ndarray
    alarm: np.ndarray


def track(
    y: np.ndarray, phi1: np.ndarray, phi2: np.ndarray, use: np.ndarray, tuning: FilterTuning
) -> FilterTrack:
    """Run the filter over ``y`` with regressors ``phi1``, ``phi2``; where ``use`` is False the step
    is skipped (states and variances held, no drift: the parameters change only while driving
    under the conditions the model holds in)."""
    n = len(y)
    out = np.full((7, n), np.nan)
    x1, x2 = tuning.x0
    p11, p22 = tuning.p0
    p12 = 0.0
    q1, q2, r = tuning.q1, tuning.q2, tuning.r
    drift, threshold = tuning.cusum_drift, tuning.cusum_threshold
    reset, reset2 = tuning.reset_var1, tuning.reset_var2
    g_up = g_down = 0.0
    ys, f1s, f2s, uses = y.tolist(), phi1.tolist(), phi2.tolist(), use.tolist()
    rows = out  # filled column by column below
    x1s, x2s, v1s, v2s, zs, gs, alarms = ([0.0] * n for _ in range(7))
    for t in range(n):
        z = math.nan
        alarm = 0.0
        if uses[t]:
            p11 += q1
            p22 += q2
            f1, f2 = f1s[t], f2s[t]
            h1 = p11 * f1 + p12 * f2
            h2 = p12 * f1 + p22 * f2
            s = f1 * h1 + f2 * h2 + r
            e = ys[t] - (f1 * x1 + f2 * x2)
            k1, k2 = h1 / s, h2 / s
            x1 += k1 * e
            x2 += k2 * e
            p11 -= k1 * h1
            p12 -= k1 * h2
            p22 -= k2 * h2
            z = e / math.sqrt(s)
            g_up = max(0.0, g_up + z - drift)
            g_down = max(0.0, g_down - z - drift)
            if g_up > threshold or g_down > threshold:
                alarm = 1.0
                g_up = g_down = 0.0
                p11 = max(p11, reset)
                p22 = max(p22, reset2)
                p12 = 0.0
        x1s[t], x2s[t], v1s[t], v2s[t] = x1, x2, p11, p22
        zs[t], gs[t], alarms[t] = z, max(g_up, g_down), alarm
    rows[0], rows[1], rows[2], rows[3] = x1s, x2s, v1s, v2s
    rows[4], rows[5], rows[6] = zs, gs, alarms
    return FilterTrack(out[0], out[1], out[2], out[3], out[4], out[5], out[6] > 0.5)
