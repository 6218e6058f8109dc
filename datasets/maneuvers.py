"""Speed and steering profiles of the test maneuvers.

Each profile is a pure function of time (s) returning the driver's target speed (m/s) and the
road-wheel steering angle as a fraction of the maneuver's steering amplitude. The driver does not
hold speed perfectly: a slow random speed error is added by the simulation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MANEUVERS = (
    "standstill",
    "straight",
    "steady_state",
    "sine_steer",
    "lane_change",
    "braking",
    "acceleration",
)

LEAD_IN_S = 2.0  # straight running before any steering or braking starts


@dataclass(frozen=True)
class ManeuverProfile:
    """Targets on the time grid ``t_s``.

    Attributes:
        speed_m_s: target ground speed, m/s.
        steer_shape: steering angle as a fraction of the amplitude, -1..1 (+ = left).
        lateral_g: lateral acceleration the steering amplitude is sized for, g.
        events: (time s, label) of maneuver events.
    """

    speed_m_s: np.ndarray
    steer_shape: np.ndarray
    lateral_g: float
    events: tuple[tuple[float, str], ...]


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _ramp(t: np.ndarray, t0: float, duration: float) -> np.ndarray:
    return _smoothstep((t - t0) / duration)


def _cumulative_integral(y: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Trapezoidal running integral of ``y`` over ``t``, starting at 0."""
    out = np.zeros_like(y)
    out[1:] = np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(t))
    return out


def profile(
    maneuver: str,
    t_s: np.ndarray,
    speed_m_s: float,
    *,
    steer_freq_hz: float = 0.2,
    lateral_g: float = 0.3,
    decel_g: float = 0.5,
    accel_g: float = 0.25,
    final_speed_m_s: float | None = None,
) -> ManeuverProfile:
    """Targets of one maneuver.

    Args:
        maneuver: one of ``MANEUVERS``.
        t_s: time grid, s from the start of the run.
        speed_m_s: entry speed, m/s.
        steer_freq_hz: sine-steer frequency, Hz.
        lateral_g: peak (steady-state: held) lateral acceleration the steering is sized for, g.
        decel_g / accel_g: longitudinal acceleration magnitude of braking / acceleration runs, g.
        final_speed_m_s: end speed of an acceleration run (braking runs stop).
    """
    t = np.asarray(t_s, dtype=float)
    zeros = np.zeros_like(t)
    speed = np.full_like(t, speed_m_s)
    events: list[tuple[float, str]] = []
    if maneuver == "standstill":
        return ManeuverProfile(zeros, zeros, 0.0, ((0.0, "parked, engine and DAQ on"),))
    if maneuver == "straight":
        return ManeuverProfile(speed, zeros, 0.0, ((0.0, "straight running"),))
    if maneuver == "steady_state":
        steer = _ramp(t, LEAD_IN_S, 2.0)
        events = [(LEAD_IN_S, "steer ramp"), (LEAD_IN_S + 2.0, "steady state")]
        return ManeuverProfile(speed, steer, lateral_g, tuple(events))
    if maneuver == "sine_steer":
        active = t >= LEAD_IN_S
        n_cycles = max(1, int(np.floor((t[-1] - 2 * LEAD_IN_S) * steer_freq_hz)))
        end = LEAD_IN_S + n_cycles / steer_freq_hz
        steer = np.where(active & (t <= end), np.sin(2 * np.pi * steer_freq_hz * (t - LEAD_IN_S)), 0.0)
        events = [(LEAD_IN_S, f"sine steer {steer_freq_hz:g} Hz start"), (end, "sine steer end")]
        return ManeuverProfile(speed, steer, lateral_g, tuple(events))
    if maneuver == "lane_change":
        period = 2.4  # one lane change: a full sine period of the steering
        hold = 1.2
        first = (t >= LEAD_IN_S) & (t < LEAD_IN_S + period)
        second_start = LEAD_IN_S + period + hold
        second = (t >= second_start) & (t < second_start + period)
        steer = np.where(first, np.sin(2 * np.pi * (t - LEAD_IN_S) / period), 0.0)
        steer = steer - np.where(second, np.sin(2 * np.pi * (t - second_start) / period), 0.0)
        events = [(LEAD_IN_S, "lane change out"), (second_start, "lane change back")]
        return ManeuverProfile(speed, steer, lateral_g, tuple(events))
    if maneuver == "braking":
        decel = decel_g * 9.80665
        stop_time = LEAD_IN_S + speed_m_s / decel
        decel_profile = decel * _ramp(t, LEAD_IN_S, 0.3)
        speed = np.maximum(speed_m_s - _cumulative_integral(decel_profile, t), 0.0)
        events = [(LEAD_IN_S, "brake on"), (stop_time, "stopped")]
        return ManeuverProfile(speed, zeros, 0.0, tuple(events))
    if maneuver == "acceleration":
        acc = accel_g * 9.80665
        end_speed = final_speed_m_s if final_speed_m_s is not None else speed_m_s * 3.0
        speed = np.minimum(speed_m_s + _cumulative_integral(acc * _ramp(t, LEAD_IN_S, 0.5), t), end_speed)
        events = [(LEAD_IN_S, "throttle on"), (LEAD_IN_S + (end_speed - speed_m_s) / acc, "target speed")]
        return ManeuverProfile(speed, zeros, 0.0, tuple(events))
    raise ValueError(f"unknown maneuver {maneuver!r}; expected one of {', '.join(MANEUVERS)}")
