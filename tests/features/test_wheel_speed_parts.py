"""The wheel-speed family's parts on inputs whose answer is known by construction: the two-parameter
Kalman filter and its change detection, the seed-000 elimination for every single wheel and pair,
the surface classes, and the least-squares solve of the radius differences."""

from __future__ import annotations

import numpy as np
import pytest

from features.kalman import FilterTuning, track
from features.wheel_speed import decision, friction, radius, relative
from features.wheel_speed.grid import WHEELS, common_grid, step_means
from features.wheel_speed.params import WheelSpeedParams

RNG = np.random.default_rng(12)


def _regression(n: int, inv_slope: np.ndarray, offset: np.ndarray, noise: float):
    mu = 0.05 + 0.08 * np.sin(np.arange(n) * 2 * np.pi / 150)  # throttle modulation, 15 s at 10 Hz
    slip = mu * inv_slope + offset + RNG.normal(0.0, noise, n)
    return slip, mu


def test_filter_recovers_slope_and_offset_and_detects_a_friction_change():
    n = 3000
    inv_slope = np.where(np.arange(n) < 1500, 1 / 30, 1 / 10)
    slip, mu = _regression(n, inv_slope, np.full(n, -0.002), 2e-4)
    tuning = friction.rfi_tuning(WheelSpeedParams())
    out = track(slip, mu, np.ones(n), np.ones(n, dtype=bool), tuning)
    assert 1 / out.x1[1490] == pytest.approx(30, rel=0.05)
    assert out.x2[1490] == pytest.approx(-0.002, abs=1e-4)
    alarms = np.flatnonzero(out.alarm)
    assert any(1500 <= a <= 1520 for a in alarms)  # within 2 s of the change
    assert not any(300 < a < 1500 for a in alarms)  # none before it once converged
    assert 1 / out.x1[1540] == pytest.approx(10, rel=0.1)  # re-converged 4 s after
    assert out.x2[1540] == pytest.approx(-0.002, abs=3e-4)


def test_filter_holds_its_state_where_it_is_not_used():
    n = 400
    slip, mu = _regression(n, np.full(n, 1 / 30), np.zeros(n), 1e-4)
    use = np.arange(n) < 200
    out = track(slip, mu, np.ones(n), use, FilterTuning(1e-6, 1e-10, 1e-8, (0.05, 0.0), (1e-2, 1e-4)))
    assert out.x1[250] == out.x1[199] and out.var1[399] == out.var1[199]
    assert np.isnan(out.innovation[250])


def test_filter_separates_an_offset_jump_from_a_slope_change():
    n = 3000
    offset = np.where(np.arange(n) < 1500, 0.0, -0.003)  # a deflated driven wheel
    slip, mu = _regression(n, np.full(n, 1 / 30), offset, 2e-4)
    out = track(slip, mu, np.ones(n), np.ones(n, dtype=bool), friction.rfi_tuning(WheelSpeedParams()))
    assert out.x2[1800] == pytest.approx(-0.003, abs=3e-4)
    assert 1 / out.x1[1800] == pytest.approx(30, rel=0.1)


def _speeds(deflated: dict[str, float], n: int = 600) -> dict[str, np.ndarray]:
    """Compensated wheel speeds (rad/s) of wheels whose radius shrank by the given share."""
    return {w: np.full(n, 80.0) / (1.0 - deflated.get(w, 0.0)) + RNG.normal(0, 2e-4, n) for w in WHEELS}


CASES = [{w: 0.003} for w in WHEELS] + [
    {"FL": 0.003, "FR": 0.003},
    {"RL": 0.003, "RR": 0.003},
    {"FL": 0.003, "RL": 0.003},
    {"FR": 0.003, "RR": 0.003},
    {"FL": 0.003, "RR": 0.003},
    {"FR": 0.003, "RL": 0.003},
]


@pytest.mark.parametrize("deflated", CASES, ids=lambda d: "+".join(d))
def test_elimination_names_exactly_the_deflated_wheels(deflated):
    n = 600
    before = _speeds({}, n)
    after = _speeds(deflated, n)
    speeds = {w: np.concatenate([before[w], after[w]]) for w in WHEELS}
    use = np.ones(2 * n, dtype=bool)
    calibration = np.arange(2 * n) < n
    res = relative.calibrated(relative.raw_residuals(speeds), use, calibration, 0.1, 2.0)
    named = relative.eliminate(res, WheelSpeedParams().residual_warn)
    late = slice(2 * n - 100, 2 * n)
    assert {w for w in WHEELS if named[w][late].all()} == set(deflated)
    assert not any(named[w][:n].any() for w in WHEELS)


def test_surface_class_is_relative_to_the_calibrated_slope():
    params = WheelSpeedParams()
    classes = friction.surface_class(np.array([30.0, 25.0, 16.0, 8.0, np.nan]), 30.0, params)
    assert classes.tolist() == ["asphalt", "asphalt", "gravel", "snow", ""]


def test_a_surface_change_is_taken_once_it_has_held():
    surface = np.array(["asphalt"] * 10 + ["gravel"] * 3 + ["asphalt"] * 5 + ["gravel"] * 20, dtype=object)
    changes = friction.surface_changes("left", surface, np.arange(38.0), np.ones(38, dtype=bool), 5)
    assert [(c.index, c.surface) for c in changes] == [(23, "gravel")]


@pytest.mark.parametrize("deflated", [{"FL": 0.004}, {"RR": 0.003}, {"FL": 0.003, "FR": 0.003}])
def test_least_squares_recovers_each_wheels_radius_change(deflated):
    change = np.array([-deflated.get(w, 0.0) for w in WHEELS])[:, None]
    differences = {
        name: (np.full(5, float(np.dot(row, change[:, 0]))), np.full(5, 1e-8))
        for name, row in radius.DIFFERENCES.items()
    }
    mean_rear = (np.full(5, float(change[2:, 0].mean())), np.full(5, 1e-8))
    solved, var = radius.wheel_deviations(differences, mean_rear, ("RL", "RR"))
    np.testing.assert_allclose(solved, np.repeat(change, 5, axis=1), atol=1e-6)
    assert np.all(var > 0)


def test_hysteresis_raises_once_per_excursion():
    value = np.concatenate([np.zeros(10), np.full(20, 0.2), np.full(5, 0.07), np.full(20, 0.2), np.zeros(10)])
    onsets = decision.onsets(value, 0.1, 0.05, np.ones(len(value), dtype=bool), 5, 0)
    assert [o.index for o in onsets] == [14]  # 0.07 is above the clear level: no second alarm
    value[30:35] = 0.0
    assert [o.index for o in decision.onsets(value, 0.1, 0.05, np.ones(len(value), dtype=bool), 5, 0)] == [
        14,
        39,
    ]


def test_step_means_average_each_step_and_fill_empty_ones():
    t = np.arange(0, 1_000_000_000, 10_000_000, dtype=np.int64)  # 100 Hz for 1 s
    grid = common_grid([t], 0.1)
    means = step_means(grid, t, np.arange(len(t), dtype=float))
    assert len(grid) == 9 and means[0] == pytest.approx(4.5)
    sparse = t[::20]  # 5 Hz: every other step is empty and interpolated
    assert np.all(np.isfinite(step_means(grid, sparse, sparse / 1e7)))


def _drive(driven: str, deflated: str, seconds: float = 300.0) -> dict:
    """Four CAN wheel speeds (100 Hz, 0.01 km/h) of a car driven on ``driven`` axle whose
    ``deflated`` wheel loses 0.3 % of its radius at 150 s, with engine and GPS roles."""
    from features.family import RoleSeries

    rng = np.random.default_rng(4)
    t = np.arange(int(seconds * 100)) / 100.0
    time_ns = (1_700_000_000_000_000_000 + t * 1e9).astype(np.int64)
    speed = 22.0 + 3.0 * np.sin(2 * np.pi * t / 60.0) + 1.0 * np.sin(2 * np.pi * t / 13.0)
    ax = np.gradient(speed, 0.01)
    mu = (1500.0 * ax + 380.0) / 2.0 / 3700.0
    series = {}
    for w in WHEELS:
        radius_m = 0.311 * (1.0 - (0.003 if w == deflated else 0.0) * np.clip((t - 150.0) / 5.0, 0.0, 1.0))
        slip = mu / 30.0 if w[0] == driven[0].upper() else 0.0
        kmh = np.round(speed * (1.0 + slip) / radius_m * 0.316 * 3.6 / 0.01) * 0.01
        series[f"{w}.wheel_speed"] = RoleSeries(f"{w}.wheel_speed", time_ns, kmh / 3.6 / 0.316, "rad/s")
    gear = 4.0
    extra = {
        "vehicle.speed": speed + rng.normal(0.0, 0.02, len(t)),
        "vehicle.ax": ax,
        "vehicle.ay": np.zeros(len(t)),
        "vehicle.engine_torque": (1500.0 * ax + 380.0) * 0.316 / (gear * 0.92),
        "vehicle.engine_speed": series[f"{driven[0].upper()}L.wheel_speed"].values * gear,
    }
    for role, values in extra.items():
        series[role] = RoleSeries(role, time_ns, values, "")
    return series


@pytest.mark.parametrize(("driven", "deflated"), [("front", "FL"), ("rear", "RR"), ("rear", "FR")])
def test_a_deflated_wheel_is_named_whichever_axle_drives(driven, deflated):
    from features.wheel_speed import estimate
    from features.wheel_speed.params import Vehicle

    vehicle = Vehicle(driven_axle=driven, cg_to_front_m=1.3)
    result = estimate.estimate(_drive(driven, deflated), vehicle, WheelSpeedParams())
    alarms = result.alarms.to_pandas()
    deflations = alarms[alarms.event == "deflation"]
    assert set(deflations.wheel) == {deflated}
    assert set(deflations.method) == {"wheel_radius", "relative_speed"}
    assert (deflations.detected_ns.min() - 1_700_000_000_000_000_000) / 1e9 > 150.0
