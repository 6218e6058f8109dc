"""The ABS toothed wheel: wheel speed from edge times, and the calibration of the teeth (seed 002 §4).

A wheel with N teeth gives an edge every 2 pi / N of rotation, but manufacturing and wear make each
tooth's angle 2 pi / N (1 + e_j), with sum(e_j) = 0. Speeds computed with the nominal pitch then carry
the periodic pattern -e_j, one period per revolution, whose harmonics swamp the spectrum (seed 002 fig.
4). Dividing the raw speed by its mean over exactly one revolution (which the pattern does not change)
leaves -e_j plus noise at each edge; the offsets are that, averaged tooth by tooth over the revolutions
with exponential forgetting: the recursive least-squares estimate of a constant per tooth, which is a
linear recursion along the revolutions (``scipy.signal.lfilter``), vectorised over the teeth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage, signal


@dataclass(frozen=True)
class ToothCalibration:
    """Per revolution (row) the estimate of each tooth's relative angle error e_j (1), shape
    (revolutions, teeth), the time of each revolution's last edge (ns), and the edge each row starts at."""

    offsets: np.ndarray
    time_ns: np.ndarray
    first_edge: int

    @property
    def final(self) -> np.ndarray:
        return self.offsets[-1] if len(self.offsets) else np.zeros(0)


def raw_speed(edge_time_ns: np.ndarray, teeth: int) -> tuple[np.ndarray, np.ndarray]:
    """Angular speed (rad/s) over each tooth with the nominal pitch 2 pi / teeth, at the middle of the
    tooth's interval (ns)."""
    t = np.asarray(edge_time_ns, dtype=np.int64)
    dt_s = np.diff(t).astype(np.float64) / 1e9
    middle = t[:-1] + np.diff(t) // 2
    return middle, (2.0 * np.pi / teeth) / np.maximum(dt_s, 1e-9)


def calibrate(edge_time_ns: np.ndarray, teeth: int, forgetting_revs: float = 30.0) -> ToothCalibration:
    """The tooth offsets after each complete revolution; ``forgetting_revs``: the memory of the
    estimate, revolutions (the forgetting factor is 1 - 1/forgetting_revs). Tooth j is the interval
    starting at edge j of the record, modulo ``teeth``."""
    _, omega = raw_speed(edge_time_ns, teeth)
    revolution_mean = ndimage.uniform_filter1d(omega, size=teeth, mode="nearest")
    # the centred mean needs half a revolution on each side: the first and last half revolution are dropped
    half = teeth // 2
    first = half + (-half) % teeth  # the first whole revolution with a centred mean, starting on tooth 0
    usable = (len(omega) - first - half) // teeth * teeth
    if usable <= 0:
        return ToothCalibration(np.zeros((0, teeth)), np.zeros(0, dtype=np.int64), first)
    deviation = omega[first : first + usable] / revolution_mean[first : first + usable] - 1.0
    per_tooth = -deviation.reshape(-1, teeth)  # rows: revolutions; columns: teeth (e_j)
    forget = 1.0 - 1.0 / max(forgetting_revs, 1.0)
    weighted = signal.lfilter([1.0 - forget], [1.0, -forget], per_tooth, axis=0)
    # an exponentially weighted mean: the first rows have fewer revolutions behind them
    rows = np.arange(1, len(per_tooth) + 1)[:, None]
    estimate = weighted / (1.0 - forget**rows)
    estimate = estimate - estimate.mean(axis=1, keepdims=True)  # sum of the errors is zero
    ends = np.asarray(edge_time_ns, dtype=np.int64)[first + teeth : first + usable + 1 : teeth]
    return ToothCalibration(estimate, ends, first)


def compensated_speed(
    edge_time_ns: np.ndarray, teeth: int, calibration: ToothCalibration
) -> tuple[np.ndarray, np.ndarray]:
    """Angular speed (rad/s) over each tooth with its own calibrated angle 2 pi / N (1 + e_j), at the
    middle of the tooth's interval (ns). Each revolution uses the estimate of the revolution before it
    (causal); the record's first revolutions, before any estimate, keep the nominal pitch."""
    middle, omega = raw_speed(edge_time_ns, teeth)
    if len(calibration.offsets) == 0:
        return middle, omega
    tooth = (np.arange(len(omega)) - calibration.first_edge) % teeth
    revolution = (np.arange(len(omega)) - calibration.first_edge) // teeth - 1
    row = np.clip(revolution, 0, len(calibration.offsets) - 1)
    known = revolution >= 0
    offsets = np.where(known, calibration.offsets[row, tooth], 0.0)
    return middle, omega * (1.0 + offsets)


def uniform_speed(time_ns: np.ndarray, omega: np.ndarray, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """The per-tooth speeds on a uniform grid of ``rate_hz``: the mean of the tooth speeds in each
    step (an edge rate of several hundred per second averaged down), interpolated where a step has none."""
    step_ns = round(1e9 / rate_hz)
    grid = np.arange(int(time_ns[0]), int(time_ns[-1]) - step_ns + 1, step_ns, dtype=np.int64)
    if len(grid) == 0:
        return grid, np.zeros(0)
    index = np.searchsorted(time_ns, np.append(grid, grid[-1] + step_ns))
    sums = np.concatenate([[0.0], np.cumsum(omega)])
    counts = np.diff(index)
    means = np.divide(sums[index[1:]] - sums[index[:-1]], counts, out=np.zeros(len(grid)), where=counts > 0)
    centre = grid + step_ns // 2
    empty = counts == 0
    if np.any(empty):
        means[empty] = np.interp(centre[empty].astype(np.float64), time_ns.astype(np.float64), omega)
    return centre, means


def harmonic_amplitudes(offsets: np.ndarray) -> np.ndarray:
    """Amplitude of each harmonic h = 0 .. N/2 of a tooth-offset pattern (1):
    |2/N sum_j e_j exp(-2 pi i h j / N)|.

    A fixed once-per-revolution disturbance (an unbalanced wheel's centrifugal force, a radial run-out)
    adds to the first harmonic; the manufacturing errors spread over all of them."""
    spectrum = np.fft.rfft(np.asarray(offsets, dtype=float), axis=-1)
    return 2.0 * np.abs(spectrum) / offsets.shape[-1]


def first_harmonic_ratio(offsets: np.ndarray) -> np.ndarray:
    """The first harmonic of the offsets over the median of the others (h = 2 .. N/2 - 1), per row:
    about 1 for random tooth errors (the ratio of two Rayleigh draws), large where a once-per-revolution
    disturbance stands out of them (seed 002 §4: imbalance from the pattern of the tooth offsets)."""
    amplitudes = harmonic_amplitudes(np.atleast_2d(offsets))
    rest = np.median(amplitudes[:, 2:-1], axis=1)
    return np.divide(amplitudes[:, 1], rest, out=np.full(len(rest), np.nan), where=rest > 0)


def first_harmonic(offsets: np.ndarray) -> np.ndarray:
    """The complex first harmonic 2/N sum_j e_j exp(-2 pi i j / N) of each row of tooth offsets (1)."""
    rows = np.atleast_2d(offsets)
    return 2.0 * np.fft.rfft(rows, axis=-1)[:, 1] / rows.shape[-1]


def edge_offsets_rad(offsets: np.ndarray) -> np.ndarray:
    """The angle error of each tooth's edge (rad, zero mean), from the teeth's relative interval errors
    (1): an edge sits where the intervals before it end, so its error is their running sum times the
    pitch. Row-wise for a 2-D array."""
    rows = np.atleast_2d(offsets)
    pitch = 2.0 * np.pi / rows.shape[-1]
    edges = np.cumsum(rows, axis=-1) * pitch
    edges = edges - edges.mean(axis=-1, keepdims=True)
    return edges if np.ndim(offsets) == 2 else edges[0]
