"""Validity of revolutions: every rejected revolution keeps its row and says why."""

from __future__ import annotations

import numpy as np

REASONS = ("clipped", "missing_edges", "speed_too_low", "encoder_glitch", "implausible_contact")


def window_abs_max(x: np.ndarray, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """max |x| over each revolution window, in x's units.

    Windows are taken as the contiguous partition [start_k, start_k+1) (the revolutions of a wheel
    follow each other), the last one as [start, end]; bounds are fractional sample indices.
    """
    n_rev = len(start)
    if n_rev == 0:
        return np.zeros(0)
    n = len(x)
    lo = np.clip(np.floor(start).astype(np.int64), 0, n - 1)
    lo = np.maximum.accumulate(lo)
    magnitude = np.abs(x)
    out = np.maximum.reduceat(magnitude, lo).astype(float)
    last_hi = int(np.clip(np.ceil(end[-1]) + 1, lo[-1] + 1, n))
    out[-1] = magnitude[lo[-1] : last_hi].max()
    return out


def rejection_reasons(
    *,
    clipped: np.ndarray,
    missing_edges: np.ndarray,
    speed_too_low: np.ndarray,
    encoder_glitch: np.ndarray,
    implausible_contact: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """(valid, reason) per revolution; ``reason`` lists every failed check, ``;``-separated."""
    flags = {
        "clipped": clipped,
        "missing_edges": missing_edges,
        "speed_too_low": speed_too_low,
        "encoder_glitch": encoder_glitch,
        "implausible_contact": implausible_contact,
    }
    n = len(clipped)
    reason = np.full(n, "", dtype=object)
    for name in REASONS:
        mask = np.asarray(flags[name], dtype=bool)
        reason[mask] = np.where(reason[mask] == "", name, reason[mask] + ";" + name)
    valid = reason == ""
    return valid, reason.astype(str)
