"""The wheel-speed family on a 1-hour, 4-wheel, 100 Hz CAN run: real-time factor on one core, and
its Kalman recursion three ways: the family's loop over plain Python floats, the same loop compiled
by numba, and the loop a first attempt writes over numpy scalars (the baseline)."""

from __future__ import annotations

import math
import time

import numpy as np

from features.family import RoleSeries
from features.kalman import FilterTuning, track
from features.wheel_speed import estimate
from features.wheel_speed.friction import rfi_tuning
from features.wheel_speed.params import Vehicle, WheelSpeedParams

DURATION_S = 3600.0
RATE_HZ = 100.0
VEHICLE = Vehicle(wheelbase_m=2.51, track_m=1.51, mass_kg=1540.0, cg_height_m=0.55, cg_to_front_m=0.98)
WHEELS = ("FL", "FR", "RL", "RR")


def one_hour_run(seed: int = 3) -> dict[str, RoleSeries]:
    """A deterministic hour of driving as CAN roles: speed 15-30 m/s with throttle changes, curves,
    wheel speeds quantised to 0.01 km/h, the FL tire losing 20 % after 30 min."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(DURATION_S * RATE_HZ)) / RATE_HZ
    time_ns = (1_700_000_000_000_000_000 + t * 1e9).astype(np.int64)
    speed = 22.0 + 6.0 * np.sin(2 * np.pi * t / 300.0) + 1.5 * np.sin(2 * np.pi * t / 23.0)
    ax = np.gradient(speed, 1.0 / RATE_HZ)
    curvature = 0.004 * np.sin(2 * np.pi * t / 90.0)
    yaw = speed * curvature
    radius = {w: np.full(len(t), 0.311) for w in WHEELS}
    radius["FL"] = radius["FL"] - 0.0009 * np.clip((t - 1800.0) / 60.0, 0.0, 1.0)
    mu = (VEHICLE.mass_kg * ax + 380.0) / 2.0 / VEHICLE.static_axle_load_n(True)
    series: dict[str, RoleSeries] = {}
    for w in WHEELS:
        y = VEHICLE.track_m / 2 if w[1] == "L" else -VEHICLE.track_m / 2
        slip = mu / 30.0 if w[0] == "F" else 0.0
        omega = speed * (1.0 - yaw * y / speed) * (1.0 + slip) / radius[w]
        kmh = np.round(omega * 0.316 * 3.6 / 0.01) * 0.01
        series[f"{w}.wheel_speed"] = RoleSeries(f"{w}.wheel_speed", time_ns, kmh / 3.6 / 0.316, "rad/s")
    gear = 3.94 * 1.03
    torque = (VEHICLE.mass_kg * ax + 380.0) * 0.316 / (gear * 0.92)
    extra = {
        "vehicle.speed": speed + rng.normal(0.0, 0.02, len(t)),
        "vehicle.ax": ax + rng.normal(0.0, 0.03, len(t)),
        "vehicle.ay": speed * yaw + rng.normal(0.0, 0.03, len(t)),
        "vehicle.yaw_rate": yaw + rng.normal(0.0, 0.002, len(t)),
        "vehicle.engine_torque": torque + rng.normal(0.0, 2.0, len(t)),
        "vehicle.engine_speed": series["FL.wheel_speed"].values * gear,
        "vehicle.brake_pressure": np.zeros(len(t)),
    }
    for role, values in extra.items():
        series[role] = RoleSeries(role, time_ns, values, "")
    return series


def numpy_scalar_track(y, phi1, phi2, use, tuning: FilterTuning) -> np.ndarray:
    """The filter as a first attempt writes it: numpy arrays and scalars in the loop."""
    x = np.array(tuning.x0, dtype=float)
    p = np.diag(tuning.p0).astype(float)
    q = np.diag([tuning.q1, tuning.q2])
    out = np.zeros((len(y), 2))
    for t in range(len(y)):
        if use[t]:
            p = p + q
            h = np.array([phi1[t], phi2[t]])
            s = h @ p @ h + tuning.r
            k = p @ h / s
            x = x + k * (y[t] - h @ x)
            p = p - np.outer(k, h @ p)
        out[t] = x
    return out


def compiled_track():
    """The family's recursion compiled by numba (no change detection: the bench compares the
    recursion); None where numba is not installed."""
    try:
        import numba
    except ImportError:
        return None

    @numba.njit(cache=False)
    def run(y, phi1, phi2, use, q1, q2, r, x1, x2, p11, p22):  # pragma: no cover - compiled
        n = len(y)
        out = np.empty((n, 2))
        p12 = 0.0
        for t in range(n):
            if use[t]:
                p11 += q1
                p22 += q2
                f1, f2 = phi1[t], phi2[t]
                h1 = p11 * f1 + p12 * f2
                h2 = p12 * f1 + p22 * f2
                s = f1 * h1 + f2 * h2 + r
                e = y[t] - (f1 * x1 + f2 * x2)
                k1, k2 = h1 / s, h2 / s
                x1 += k1 * e
                x2 += k2 * e
                p11 -= k1 * h1
                p12 -= k1 * h2
                p22 -= k2 * h2
            out[t, 0] = x1
            out[t, 1] = x2
        return out

    return run


def _best(fn, repeats: int = 3) -> float:
    best = math.inf
    for _ in range(repeats):
        started = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - started)
    return best


def main() -> None:
    series = one_hour_run()
    params = WheelSpeedParams()
    family_s = _best(lambda: estimate.estimate(series, VEHICLE, params), repeats=2)
    print(
        f"wheel-speed family, 1 h x 4 wheels at {RATE_HZ:.0f} Hz: {family_s:.2f} s on one core "
        f"= {DURATION_S / family_s:.0f}x real time (goal >= 1000x)"
    )
    n = int(DURATION_S / params.step_s)
    rng = np.random.default_rng(5)
    mu = 0.05 + 0.05 * np.sin(np.arange(n) / 30.0)
    y = mu / 30.0 + rng.normal(0, 2e-4, n)
    ones, use = np.ones(n), np.ones(n, dtype=bool)
    tuning = rfi_tuning(params)
    plain_s = _best(lambda: track(y, mu, ones, use, tuning))
    scalar_s = _best(lambda: numpy_scalar_track(y, mu, ones, use, tuning), repeats=1)
    line = (
        f"Kalman recursion, {n} steps (1 h at 10 Hz): plain floats {plain_s * 1e3:.1f} ms, "
        f"numpy scalars {scalar_s * 1e3:.0f} ms ({scalar_s / plain_s:.1f}x slower)"
    )
    kernel = compiled_track()
    if kernel is not None:
        args = (tuning.q1, tuning.q2, tuning.r, *tuning.x0, *tuning.p0)
        started = time.perf_counter()
        compiled = kernel(y, mu, ones, use, *args)
        first_s = time.perf_counter() - started
        compiled_s = _best(lambda: kernel(y, mu, ones, use, *args))
        reference = track(y, mu, ones, use, tuning)
        agree = np.allclose(compiled[:, 0], reference.x1, rtol=1e-9) and np.allclose(
            compiled[:, 1], reference.x2, rtol=1e-9, atol=1e-15
        )
        line += (
            f", numba {compiled_s * 1e3:.2f} ms ({plain_s / compiled_s:.0f}x faster than plain floats, "
            f"but {first_s:.1f} s to compile in each process; results {'equal' if agree else 'DIFFER'})"
        )
    print(line)


if __name__ == "__main__":
    main()
