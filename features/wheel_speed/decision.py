"""The warning logic: calibration, thresholds with hysteresis, and the alarms it raises.

The calibration (the "reset" of seed 002 §3) learns the nominal values over the first
``calibration_s`` of driving where decisions are allowed, from ``calibration_start_s`` on: the tires
are taken to be right then. No alarm is raised before it is complete. An indicator raises an alarm
when it has stayed beyond its threshold for ``hold_s`` of decision steps, and may raise it again only
after it has come back below the lower (clear) threshold.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def calibration_steps(decide: np.ndarray, start_index: int, steps: int) -> np.ndarray:
    """The first ``steps`` decision steps from ``start_index`` on (bool, the grid's length)."""
    mask = np.zeros(len(decide), dtype=bool)
    candidates = np.flatnonzero(decide[start_index:]) + start_index
    mask[candidates[:steps]] = True
    return mask


def calibration_end(calibration: np.ndarray, steps: int) -> int:
    """The step after the calibration's last, or -1 when the run has fewer decision steps than a
    whole calibration (no decision is then taken)."""
    index = np.flatnonzero(calibration)
    if len(index) < steps:
        return -1
    return int(index[-1]) + 1


@dataclass(frozen=True)
class Onset:
    """A threshold crossing that held: the step it was decided at."""

    index: int


def onsets(
    value: np.ndarray, warn: float, clear: float, use: np.ndarray, hold_steps: int, first: int
) -> list[Onset]:
    """Steps where ``value`` has been at or above ``warn`` for ``hold_steps`` decision steps (counted
    where ``use`` holds), from ``first`` on; after each, the next needs ``value`` below ``clear``
    first (hysteresis). NaN values count as below both."""
    found: list[Onset] = []
    armed, run = True, 0
    values, uses = np.nan_to_num(value, nan=-np.inf).tolist(), use.tolist()
    for i in range(max(first, 0), len(values)):
        if not uses[i]:
            continue
        v = values[i]
        if not armed:
            if v < clear:
                armed, run = True, 0
            continue
        run = run + 1 if v >= warn else 0
        if run >= hold_steps:
            found.append(Onset(i))
            armed, run = False, 0
    return found
