"""The vibration family on 10 minutes of four toothed wheels at 100 km/h (about 1.6 M edges): real-time
factor on one core, and the vectorised tooth calibration against the same recursion written as a loop
over the revolutions and teeth (the baseline), with their results compared."""

from __future__ import annotations

import time

import numpy as np

from datasets.campaigns import get_campaign
from datasets.toothed_wheel import TIMEBASE_HZ, teeth_of
from datasets.vibration_runs import VibrationRunSpec
from datasets.vibration_simulate import simulate_vibration
from features.family import FamilyContext, RoleSeries
from features.vibration import teeth
from features.vibration.family import compute

DURATION_S = 600.0
WHEELS = ("FL", "FR", "RL", "RR")


class _Roles:
    """The :class:`features.family.RoleData` of the simulated wheels (their tooth edges only)."""

    run_id = "bench"

    def __init__(self, series: dict[str, RoleSeries]) -> None:
        self.series = series

    def load(self, roles):
        return {name: self.series[name] for name in roles if name in self.series}


def simulated_edges() -> dict[str, RoleSeries]:
    spec = VibrationRunSpec("bench", DURATION_S, (100.0, 100.0))
    state, _ = simulate_vibration(spec, get_campaign("vibration"), np.random.default_rng(5))
    series = {}
    for wheel in WHEELS:
        ticks = state.wheels[wheel].edge_ticks
        time_ns = 1_700_000_000_000_000_000 + np.round(ticks * (1e9 / TIMEBASE_HZ)).astype(np.int64)
        series[f"{wheel}.tooth_count"] = RoleSeries(
            f"{wheel}.tooth_count",
            time_ns,
            np.arange(1, len(time_ns) + 1, dtype=np.float64),
            "1",
            {"teeth": teeth_of(wheel)},
        )
    return series


def loop_calibration(edge_time_ns: np.ndarray, count: int, memory_revs: float) -> np.ndarray:
    """The tooth calibration's recursion as a first attempt writes it: revolution by revolution, tooth
    by tooth, over plain floats (the deviations from the same revolution mean)."""
    _, omega = teeth.raw_speed(edge_time_ns, count)
    mean = np.convolve(omega, np.ones(count) / count, mode="same")
    half = count // 2
    first = half + (-half) % count
    usable = (len(omega) - first - half) // count * count
    deviation = (-(omega[first : first + usable] / mean[first : first + usable] - 1.0)).tolist()
    forget = 1.0 - 1.0 / memory_revs
    estimate, weight = [0.0] * count, 0.0
    for start in range(0, usable, count):
        weight = forget * weight + (1.0 - forget)
        for j in range(count):
            estimate[j] = forget * estimate[j] + (1.0 - forget) * deviation[start + j]
    result = np.asarray(estimate) / weight
    return result - result.mean()


def main() -> None:
    series = simulated_edges()
    edges = sum(len(s.time_ns) for s in series.values())
    data = _Roles(series)
    started = time.perf_counter()
    for wheel in WHEELS:
        compute(data, wheel, FamilyContext())
    family_s = time.perf_counter() - started
    print(
        f"vibration family, {DURATION_S / 60:.0f} min x 4 toothed wheels at 100 km/h "
        f"({edges / 1e6:.2f} M edges): {family_s:.2f} s on one core = "
        f"{DURATION_S / family_s:.0f}x real time (goal >= 100x)"
    )
    fl = series["FL.tooth_count"]
    count = int(fl.options["teeth"])
    started = time.perf_counter()
    vectorised = teeth.calibrate(fl.time_ns, count, 200.0).final
    vector_s = time.perf_counter() - started
    started = time.perf_counter()
    looped = loop_calibration(fl.time_ns, count, 200.0)
    loop_s = time.perf_counter() - started
    same = np.allclose(vectorised, looped, rtol=1e-6, atol=1e-9)
    print(
        f"tooth calibration of one wheel ({len(fl.time_ns) / 1e3:.0f} k edges): "
        f"vectorised {vector_s * 1e3:.0f} ms, loop {loop_s * 1e3:.0f} ms ({loop_s / vector_s:.0f}x); "
        f"results {'equal' if same else 'DIFFER'}"
    )


if __name__ == "__main__":
    main()
