"""The wheel-speed family's time grid: every signal averaged over the same steps.

CAN signals come at 50-100 Hz, each message at its own instants; the estimators run on a regular grid
of ``step_s`` (10 Hz by default), each value the mean of the samples in its step, which also averages
the wheel-speed quantisation down.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

WHEELS = ("FL", "FR", "RL", "RR")


@dataclass(frozen=True)
class Grid:
    """Step starts (ns) of the common grid and the step length (s)."""

    start_ns: np.ndarray
    step_s: float

    def __len__(self) -> int:
        return len(self.start_ns)

    @property
    def centre_ns(self) -> np.ndarray:
        return self.start_ns + round(self.step_s * 5e8)


def common_grid(series_times_ns: list[np.ndarray], step_s: float) -> Grid:
    """Steps of ``step_s`` over the span every one of the time arrays (ns) covers."""
    starts = [int(t[0]) for t in series_times_ns if len(t)]
    ends = [int(t[-1]) for t in series_times_ns if len(t)]
    step_ns = round(step_s * 1e9)
    if len(starts) < len(series_times_ns) or max(starts) >= min(ends):
        return Grid(np.zeros(0, dtype=np.int64), step_s)
    return Grid(np.arange(max(starts), min(ends) - step_ns + 1, step_ns, dtype=np.int64), step_s)


def step_means(grid: Grid, time_ns: np.ndarray, values: np.ndarray) -> np.ndarray:
    """The mean of ``values`` over each step of ``grid``; a step without a sample gets the value
    interpolated at its centre."""
    n = len(grid)
    if n == 0:
        return np.zeros(0)
    step_ns = round(grid.step_s * 1e9)
    edges = np.append(grid.start_ns, grid.start_ns[-1] + step_ns)
    index = np.searchsorted(time_ns, edges)
    sums = np.concatenate([[0.0], np.cumsum(values, dtype=np.float64)])
    counts = np.diff(index)
    totals = sums[index[1:]] - sums[index[:-1]]
    means = np.divide(totals, counts, out=np.zeros(n), where=counts > 0)
    empty = counts == 0
    if np.any(empty):
        means[empty] = np.interp(grid.centre_ns[empty].astype(np.float64), time_ns.astype(np.float64), values)
    return means
