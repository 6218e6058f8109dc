"""The driver of a road run: speed and path commands on a uniform time grid.

A drive is a speed profile v(t) (m/s) and a lateral-acceleration command ay(t) = v^2 kappa (m/s^2,
kappa the path curvature, 1/m, + = turning left), built from random knots of a driving style and
smoothed over :data:`SMOOTHING_S` (the jerk a driver's foot and the chassis allow):

- the speed holds for 10-30 s, then changes to a new target within the style's range at 0.5-1.5 m/s^2
  (the traction excitation a road friction estimator needs); ``braking`` stops at 3 to 8 m/s^2
  (8: ABS level), ``acceleration`` full-throttle sprints;
- the path alternates straights and curves (clothoid-like 2-3 s transitions of the lateral
  acceleration), with the style's curve levels: gentle curves on a highway, 3-5 m/s^2 curves of
  10-25 s when cornering;
- below :data:`TURNING_SPEED_M_S` the lateral command fades out (no lateral acceleration at a stop).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datasets.errors import DatasetError
from datasets.params import G, VehicleParams

SMOOTHING_S = 1.0
TURNING_SPEED_M_S = 5.0
KMH = 1.0 / 3.6
FULL_THROTTLE_ACC_M_S2 = 3.6  # traction- and first-gear-limited launch
WHEEL_POWER_W = 70_000.0  # engine power at the wheels at full throttle
THROTTLE_STEP_S = 0.1


@dataclass(frozen=True)
class DriveStyle:
    """Ranges a driving style draws its knots from (speeds m/s, accelerations m/s^2, durations s)."""

    speed_range: tuple[float, float]
    accel_range: tuple[float, float] = (0.5, 1.5)
    hold_range_s: tuple[float, float] = (10.0, 30.0)
    curve_ay_range: tuple[float, float] = (0.5, 2.0)
    curve_range_s: tuple[float, float] = (5.0, 20.0)
    straight_range_s: tuple[float, float] = (10.0, 40.0)
    stop_decels: tuple[float, ...] = ()  # braking: decelerations of the stops to standstill, in turn
    sprint: bool = False  # acceleration: full-throttle sprints from the low to the high speed


STYLES: dict[str, DriveStyle] = {
    "rural": DriveStyle((50 * KMH, 100 * KMH)),
    "highway": DriveStyle((90 * KMH, 120 * KMH), accel_range=(0.5, 1.0), curve_ay_range=(0.3, 1.0)),
    "gentle": DriveStyle((40 * KMH, 70 * KMH), accel_range=(0.5, 1.0), curve_ay_range=(0.3, 1.0)),
    "cornering": DriveStyle(
        (45 * KMH, 70 * KMH),
        accel_range=(0.5, 1.0),
        curve_ay_range=(3.0, 5.0),
        curve_range_s=(10.0, 25.0),
        straight_range_s=(4.0, 10.0),
    ),
    "braking": DriveStyle(
        (50 * KMH, 90 * KMH),
        hold_range_s=(12.0, 20.0),
        curve_ay_range=(0.3, 1.0),
        stop_decels=(5.0, 8.0, 3.0, 6.5, 8.0),
    ),
    "acceleration": DriveStyle(
        (20 * KMH, 120 * KMH),
        accel_range=(1.0, 2.0),
        hold_range_s=(5.0, 10.0),
        curve_ay_range=(0.3, 1.0),
        sprint=True,
    ),
}


@dataclass(frozen=True)
class Drive:
    """Driver commands on the grid ``t_s`` (s): speed (m/s), lateral acceleration v^2 kappa (m/s^2)."""

    t_s: np.ndarray
    speed_m_s: np.ndarray
    lateral_acc_m_s2: np.ndarray


def full_throttle_acc_m_s2(speed_m_s: float, vehicle: VehicleParams) -> float:
    """Acceleration at full throttle, m/s^2: the launch limit, then the wheel power over speed, less
    aerodynamic drag and rolling resistance."""
    drive = min(FULL_THROTTLE_ACC_M_S2 * vehicle.mass_kg, WHEEL_POWER_W / max(speed_m_s, 1.0))
    drag = 0.5 * vehicle.air_density_kg_m3 * vehicle.drag_area_m2 * speed_m_s**2
    return (drive - drag) / vehicle.mass_kg - vehicle.rolling_resistance_coeff * G


def _sprint(t: float, v: float, target: float, vehicle: VehicleParams) -> list[tuple[float, float]]:
    """Knots of a full-throttle acceleration from ``v`` to ``target`` (m/s) starting at ``t`` (s)."""
    knots = []
    while v < target:
        v = min(target, v + THROTTLE_STEP_S * full_throttle_acc_m_s2(v, vehicle))
        t += THROTTLE_STEP_S
        knots.append((t, v))
    return knots


def _speed_change(
    t: float, v: float, count: int, style: DriveStyle, rng: np.random.Generator, vehicle: VehicleParams
) -> list[tuple[float, float]]:
    """Knots of the ``count``-th change of speed, after a hold: a stop, a sprint or a new cruising speed."""
    low, high = style.speed_range
    if style.stop_decels:
        decel = style.stop_decels[count % len(style.stop_decels)]
        stop_end = t + v / decel + rng.uniform(3.0, 6.0)
        target = rng.uniform(low, high)
        return [(t + v / decel, 0.0), (stop_end, 0.0), (stop_end + target / rng.uniform(1.5, 2.5), target)]
    if style.sprint:
        knots = _sprint(t, v, high, vehicle)
        t_top = knots[-1][0] + rng.uniform(*style.hold_range_s)
        return [*knots, (t_top, high), (t_top + (high - low) / rng.uniform(*style.accel_range), low)]
    target = rng.uniform(low, high)
    while abs(target - v) < 1.0:
        target = rng.uniform(low, high)
    return [(t + abs(target - v) / rng.uniform(*style.accel_range), target)]


def speed_knots(
    style: DriveStyle, duration_s: float, rng: np.random.Generator, vehicle: VehicleParams
) -> np.ndarray:
    """(time s, speed m/s) knots of a speed profile covering ``duration_s``, shape (n, 2)."""
    low, high = style.speed_range
    v = low if style.sprint else rng.uniform(low, high)
    knots = [(0.0, v)]
    count = 0
    while knots[-1][0] < duration_s:
        t = knots[-1][0] + rng.uniform(*style.hold_range_s)
        knots.append((t, v))
        knots += _speed_change(t, v, count, style, rng, vehicle)
        v = knots[-1][1]
        count += 1
    return np.array(knots)


def lateral_knots(style: DriveStyle, duration_s: float, rng: np.random.Generator) -> np.ndarray:
    """(time s, lateral acceleration m/s^2) knots: straights and curves of random side, shape (n, 2)."""
    knots = [(0.0, 0.0)]
    side = rng.choice((-1.0, 1.0))
    while knots[-1][0] < duration_s:
        t = knots[-1][0] + rng.uniform(*style.straight_range_s)
        ay = side * rng.uniform(*style.curve_ay_range)
        rise, hold, fall = rng.uniform(2.0, 3.0), rng.uniform(*style.curve_range_s), rng.uniform(2.0, 3.0)
        knots += [(t, 0.0), (t + rise, ay), (t + rise + hold, ay), (t + rise + hold + fall, 0.0)]
        side = -side if rng.uniform() < 0.7 else side
    return np.array(knots)


def _smooth(values: np.ndarray, window: int) -> np.ndarray:
    """Moving average over ``window`` samples, the ends held."""
    if window < 2:
        return values
    padded = np.concatenate([np.full(window, values[0]), values, np.full(window, values[-1])])
    kernel = np.ones(window) / window
    return np.convolve(padded, kernel, mode="same")[window:-window]


def drive(
    style_name: str, duration_s: float, rate_hz: float, rng: np.random.Generator, vehicle: VehicleParams
) -> Drive:
    """Driver commands of a ``duration_s`` run in style ``style_name`` on a ``rate_hz`` grid."""
    if style_name not in STYLES:
        raise DatasetError(f"unknown driving style {style_name!r}; choose one of {', '.join(STYLES)}")
    style = STYLES[style_name]
    t = np.arange(round(duration_s * rate_hz)) / rate_hz
    window = round(SMOOTHING_S * rate_hz)
    speed_k = speed_knots(style, duration_s, rng, vehicle)
    speed = np.maximum(_smooth(np.interp(t, speed_k[:, 0], speed_k[:, 1]), window), 0.0)
    lat_k = lateral_knots(style, duration_s, rng)
    fade = np.clip(speed / TURNING_SPEED_M_S, 0.0, 1.0) ** 2
    lateral = _smooth(np.interp(t, lat_k[:, 0], lat_k[:, 1]), window) * fade
    return Drive(t, speed, lateral)
