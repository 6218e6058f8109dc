"""Seed 000 §2.1: relative wheel speeds, the diagonal difference, the neighbour ratios, and the
elimination that names the deflated wheel.

On speeds with the path, the load transfer and the slip divided out, a smaller (deflated) tire turns
faster. Each indicator is taken relative to its value at the calibration and low-passed:

- relative speed r_rel,i = (omega_i - omega_mean) / omega_mean (eq. 1-2);
- diagonal difference ((omega_FL + omega_RR) - (omega_FR + omega_RL)) / sum omega (eq. 3);
- neighbour ratios omega_i / omega_j - 1 for the front, rear, left and right pairs (eq. 4).

The elimination (seed 000, the discussion of figs. 9-11): a pair that deviates suspects its faster
wheel and, when it deviates clearly (twice the threshold), clears its slower one; a wheel in no
deviating pair is cleared; the diagonal difference must have the sign of the suspects' diagonal (FL/RR
positive, FR/RL negative; small for two wheels on one axle or one side); the relative speed of each
suspect must be above the threshold. Two wheels are
named when two suspects survive.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from scipy import signal

from features.wheel_speed.grid import WHEELS

PAIRS = {"front": ("FL", "FR"), "rear": ("RL", "RR"), "left": ("FL", "RL"), "right": ("FR", "RR")}
DIAGONAL_SIGN = {"FL": 1.0, "RR": 1.0, "FR": -1.0, "RL": -1.0}
DIAGONAL_PARTNER = {"FL": "RR", "RR": "FL", "FR": "RL", "RL": "FR"}
CLEAR_FACTOR = 2.0  # a pair clears its slower wheel beyond this many warn thresholds


@dataclass(frozen=True)
class Residuals:
    """The seed-000 indicators over the grid, calibrated and low-passed (1)."""

    relative: Mapping[str, np.ndarray]
    diagonal: np.ndarray
    ratios: Mapping[str, np.ndarray]


def raw_residuals(speeds: Mapping[str, np.ndarray]) -> Residuals:
    """The indicators of compensated wheel speeds (rad/s), step by step."""
    total = np.sum([speeds[w] for w in WHEELS], axis=0)
    mean = total / 4.0
    safe = np.where(mean > 0, mean, np.nan)
    relative = {w: (speeds[w] - safe) / safe for w in WHEELS}
    diagonal = ((speeds["FL"] + speeds["RR"]) - (speeds["FR"] + speeds["RL"])) / np.where(
        total > 0, total, np.nan
    )
    ratios = {
        name: speeds[a] / np.where(speeds[b] > 0, speeds[b], np.nan) - 1.0 for name, (a, b) in PAIRS.items()
    }
    return Residuals(relative, diagonal, ratios)


def smooth_on(values: np.ndarray, use: np.ndarray, step_s: float, time_constant_s: float) -> np.ndarray:
    """First-order low-pass of ``values`` over the steps where ``use`` holds (a linear recursion,
    ``lfilter``), held at its last value elsewhere; NaN before the first used step."""
    out = np.full(len(values), np.nan)
    ok = use & np.isfinite(values)
    if not np.any(ok):
        return out
    alpha = 1.0 - np.exp(-step_s / time_constant_s)
    kept = values[ok]
    out[ok], _ = signal.lfilter([alpha], [1.0, alpha - 1.0], kept, zi=[(1.0 - alpha) * kept[0]])
    index = np.maximum.accumulate(np.where(ok, np.arange(len(values)), -1))
    held = index >= 0
    out[held] = out[index[held]]
    return out


def calibrated(
    raw: Residuals, use: np.ndarray, calibration: np.ndarray, step_s: float, time_constant_s: float
) -> Residuals:
    """Each indicator minus its mean over the calibration steps, low-passed over the ``use`` steps."""

    def one(values: np.ndarray) -> np.ndarray:
        window = calibration & use & np.isfinite(values)
        nominal = float(np.mean(values[window])) if np.any(window) else np.nan
        return smooth_on(values - nominal, use, step_s, time_constant_s)

    return Residuals(
        {w: one(v) for w, v in raw.relative.items()},
        one(raw.diagonal),
        {name: one(v) for name, v in raw.ratios.items()},
    )


def eliminate(res: Residuals, warn: float) -> dict[str, np.ndarray]:
    """Per wheel, the steps where the elimination names it as deflated (bool arrays).

    ``warn``: the deviation of a neighbour ratio that counts (1); the diagonal and the relative speeds
    are held against the share of it a deflated wheel gives them (1/2 and 3/8 of a ratio's deviation
    for one wheel; the relative speed of two deflated wheels is half their ratio's).
    """
    n = len(res.diagonal)
    suspect = {w: np.zeros(n, dtype=bool) for w in WHEELS}
    cleared = {w: np.zeros(n, dtype=bool) for w in WHEELS}
    in_pair = {w: np.zeros(n, dtype=bool) for w in WHEELS}
    for name, (a, b) in PAIRS.items():
        ratio = np.nan_to_num(res.ratios[name])
        faster_a, faster_b = ratio > warn, ratio < -warn
        suspect[a] |= faster_a
        suspect[b] |= faster_b
        # a pair clears its slower wheel only when it deviates by more than one deflated wheel of
        # the pair's own could explain with the other deflated too: a front tire loses about 1.6
        # times the radius of a rear one for the same loss (its load), so two deflated wheels on one
        # side still differ by a third of a deviation
        cleared[b] |= ratio > CLEAR_FACTOR * warn
        cleared[a] |= ratio < -CLEAR_FACTOR * warn
        in_pair[a] |= faster_a | faster_b
        in_pair[b] |= faster_a | faster_b
    named = {w: suspect[w] & ~cleared[w] & in_pair[w] for w in WHEELS}
    count = np.sum([named[w] for w in WHEELS], axis=0)
    diagonal = np.nan_to_num(res.diagonal)
    single, pair = count == 1, count == 2
    decided = {}
    for w in WHEELS:
        sign = DIAGONAL_SIGN[w] * diagonal
        # one wheel: the diagonal shows a quarter of its ratio's deviation, with its sign; two on a
        # diagonal: half; two on one axle or one side: none
        on_diagonal = named[DIAGONAL_PARTNER[w]]
        pair_ok = np.where(on_diagonal, sign > 0.25 * warn, np.abs(diagonal) < 0.5 * warn)
        relative_ok = np.nan_to_num(res.relative[w]) > np.where(pair, 0.4, 0.5) * warn
        decided[w] = named[w] & relative_ok & ((single & (sign > 0.12 * warn)) | (pair & pair_ok))
    return decided
