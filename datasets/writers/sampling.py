"""Resampling of the vehicle signals to a device's send times, and device timestamps."""

from __future__ import annotations

import math

import numpy as np

from datasets.model import VEHICLE_SIGNALS, VehicleBus


def frame_times_s(duration_s: float, rate_hz: float, phase_s: float) -> np.ndarray:
    """True send times ``phase_s + k / rate_hz`` (s) that lie within ``[0, duration_s]``."""
    if duration_s < phase_s:
        return np.zeros(0)
    count = math.floor((duration_s - phase_s) * rate_hz + 1e-9) + 1
    return phase_s + np.arange(count) / rate_hz


def vehicle_duration_s(vehicle: VehicleBus) -> float:
    """True time of the last vehicle sample, s after ``vehicle.start_time_ns``."""
    t = vehicle.time_s()
    return float(t[-1]) if len(t) else -1.0


def nearest_samples(vehicle: VehicleBus, times_s: np.ndarray) -> np.ndarray:
    """Index of the vehicle sample nearest to each true time (s after the first sample)."""
    n = len(vehicle.time_s())
    return np.clip(np.rint(times_s * vehicle.rate_hz).astype(np.int64), 0, max(n - 1, 0))


def sample_signals(vehicle: VehicleBus, times_s: np.ndarray) -> dict[str, np.ndarray]:
    """Every vehicle signal at each true time (s): continuous signals interpolated linearly (a
    device samples the physical quantity at its own instant), on/off signals at the nearest sample."""
    idx = nearest_samples(vehicle, times_s)
    grid = vehicle.time_s()
    sampled = {}
    for key, arr in vehicle.signals.items():
        values = np.asarray(arr)
        if VEHICLE_SIGNALS.get(key) == "1":
            sampled[key] = values[idx]
        else:
            sampled[key] = np.interp(times_s, grid, values)
    return sampled


def epoch_ns(start_time_ns: int, times_s: np.ndarray, offset_s: float) -> np.ndarray:
    """Unix epoch ns, on a device clock ``offset_s`` ahead of true time, of true times ``times_s``.

    ``times_s`` are seconds after ``start_time_ns`` (true clock).
    """
    return int(start_time_ns) + np.rint((np.asarray(times_s) + offset_s) * 1e9).astype(np.int64)


def interleave(stamps: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Merge the time-ordered stamps of several sources into one log order: (stamp, source index,
    index within the source) of every item, by stamp, then source."""
    merged = np.concatenate(stamps)
    source = np.concatenate([np.full(len(s), i) for i, s in enumerate(stamps)])
    within = np.concatenate([np.arange(len(s)) for s in stamps])
    order = np.lexsort((source, merged))
    return merged[order], source[order], within[order]
