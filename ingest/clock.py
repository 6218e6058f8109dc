"""Clock alignment between logging devices by cross-correlation of shared physical signals.

The DAQ that logs the in-tire accelerometers is the reference clock. Another device (CAN logger,
IMU / GPS recorder) sees the same motion: its wheel speeds follow the encoder-derived wheel speed
of the DAQ, including the fast fluctuation of the rolling radius with the dynamic load, and its
vehicle speed follows the mean wheel speed. The offset is the lag of the peak of the normalised
cross-correlation of the two signals on a common 1 kHz grid, refined to a fraction of a grid step
by a parabola through the peak. Pure functions over numpy arrays; times in seconds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

GRID_RATE_HZ = 1000.0
MAX_LAG_S = 0.5
MIN_CORRELATION = 0.3
# wheel speeds share the fast fluctuation of the rolling radius with the dynamic load (2-30 Hz);
# a vehicle speed shares only the slow speed changes of the driver
WHEEL_SPEED_BAND_HZ = (2.0, 30.0)
VEHICLE_SPEED_BAND_HZ = (0.05, 2.0)


@dataclass(frozen=True)
class OffsetEstimate:
    """``offset_s``: device time minus reference time; ``correlation``: peak of the normalised
    cross-correlation (1 = identical shapes); ``reliable`` when the peak is clear and inside the lags."""

    offset_s: float
    correlation: float
    reliable: bool
    overlap_s: float


def sawtooth_angle_rad(volts: np.ndarray, full_scale_v: float) -> np.ndarray:
    """Unwrapped wheel angle, rad, from a revolution-mode encoder (0..full scale per turn)."""
    angle = 2.0 * np.pi * np.clip(volts / full_scale_v, 0.0, 1.0)
    return np.unwrap(angle, period=2.0 * np.pi)


def pulse_angle_rad(counts: np.ndarray, pulses_per_rev: int) -> np.ndarray:
    """Wheel angle, rad, from a pulse-encoder edge counter (wrapping 32-bit counter handled)."""
    counts = np.asarray(counts, dtype=np.int64)
    steps = np.diff(counts, prepend=counts[:1])
    steps = np.where(steps < -(1 << 31), steps + (1 << 32), steps)
    return 2.0 * np.pi * np.cumsum(steps) / pulses_per_rev


def angular_speed_rad_s(t_s: np.ndarray, angle_rad: np.ndarray, cutoff_hz: float = 40.0) -> np.ndarray:
    """Smoothed angular speed, rad/s: derivative of the angle, zero-phase low-passed at ``cutoff_hz``."""
    omega = np.gradient(angle_rad, t_s)
    fs = 1.0 / float(np.median(np.diff(t_s)))
    if len(omega) < 32 or cutoff_hz >= fs / 2:
        return omega
    sos = signal.butter(2, cutoff_hz, fs=fs, output="sos")
    return signal.sosfiltfilt(sos, omega)


def _on_grid(t: np.ndarray, x: np.ndarray, grid: np.ndarray) -> np.ndarray:
    order = np.argsort(t, kind="stable")
    return np.interp(grid, t[order], x[order])


def _band(x: np.ndarray, band_hz: tuple[float, float]) -> np.ndarray:
    sos = signal.butter(2, band_hz, btype="bandpass", fs=GRID_RATE_HZ, output="sos")
    return signal.sosfiltfilt(sos, signal.detrend(x))


def estimate_offset(
    t_ref_s: np.ndarray,
    x_ref: np.ndarray,
    t_dev_s: np.ndarray,
    x_dev: np.ndarray,
    band_hz: tuple[float, float] = WHEEL_SPEED_BAND_HZ,
    max_lag_s: float = MAX_LAG_S,
) -> OffsetEstimate | None:
    """Offset of a device clock against the reference from one shared signal.

    ``x_ref`` (on the reference clock) and ``x_dev`` (time-stamped by the device) must measure the
    same quantity up to scale; both are band-passed to ``band_hz`` first. Returns None when the
    records overlap for less than 4 maximum lags.
    """
    start = max(t_ref_s[0], t_dev_s[0]) + max_lag_s
    stop = min(t_ref_s[-1], t_dev_s[-1]) - max_lag_s
    if stop - start < 4 * max_lag_s:
        return None
    grid = np.arange(start, stop, 1.0 / GRID_RATE_HZ)
    ref = _band(_on_grid(t_ref_s, x_ref, grid), band_hz)
    max_lag = round(max_lag_s * GRID_RATE_HZ)
    lags = np.arange(-max_lag, max_lag + 1)
    # device sample taken at true time t carries device stamp t + offset: x_dev(t + offset) = x_ref(t)
    dev_grid = np.arange(start - max_lag_s, stop + max_lag_s, 1.0 / GRID_RATE_HZ)
    dev = _band(_on_grid(t_dev_s, x_dev, dev_grid), band_hz)
    corr = signal.correlate(dev, ref, mode="valid", method="fft")
    n = len(ref)
    cumulative = np.concatenate([[0.0], np.cumsum(dev**2)])
    energy_dev = cumulative[n:] - cumulative[:-n]
    norm = np.sqrt(np.sum(ref**2) * energy_dev)
    corr = corr[: len(lags)] / np.where(norm > 0, norm, np.inf)[: len(lags)]
    peak = int(np.argmax(corr))
    shift = float(lags[peak])
    if 0 < peak < len(corr) - 1:
        y0, y1, y2 = corr[peak - 1 : peak + 2]
        denominator = y0 - 2.0 * y1 + y2
        if denominator < 0:
            shift += 0.5 * (y0 - y2) / denominator
    reliable = bool(corr[peak] >= MIN_CORRELATION and 0 < peak < len(corr) - 1)
    return OffsetEstimate(shift / GRID_RATE_HZ, float(corr[peak]), reliable, float(stop - start))


def combine(estimates: list[OffsetEstimate]) -> OffsetEstimate | None:
    """One offset from several signal pairs: the correlation-weighted mean of the reliable ones."""
    good = [e for e in estimates if e.reliable]
    if not good:
        return max(estimates, key=lambda e: e.correlation) if estimates else None
    weights = np.array([e.correlation for e in good])
    offset = float(np.sum(weights * [e.offset_s for e in good]) / np.sum(weights))
    return OffsetEstimate(offset, float(np.max(weights)), True, max(e.overlap_s for e in good))
