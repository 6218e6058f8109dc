"""The wheel-speed family's inputs on its grid, and when a decision may be taken.

All four wheel speeds (rad/s) and whatever vehicle signals the run has are averaged over the grid's
steps (:mod:`features.wheel_speed.grid`). ``decide`` marks the steps where the wheel speeds hold the
radius information cleanly (README "Wheel speeds: indirect TPMS"): rolling faster than
``min_speed_m_s``, no hard acceleration or braking, moderate cornering, and no wheel far from the
others (an ABS/ESP intervention, wheel spin or a wheel lifting).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from features.family import RoleSeries
from features.wheel_speed.grid import WHEELS, Grid, common_grid, step_means
from features.wheel_speed.params import Vehicle, WheelSpeedParams

VEHICLE_ROLES = (
    "vehicle.speed",
    "vehicle.ax",
    "vehicle.ay",
    "vehicle.yaw_rate",
    "vehicle.engine_torque",
    "vehicle.engine_speed",
    "vehicle.brake_pressure",
)


@dataclass(frozen=True)
class DriveSignals:
    """Signals on the grid. ``omega``: wheel -> angular speed, rad/s; ``vehicle``: role -> values
    (SI) for the roles the run has; ``speed_m_s``: the wheels' mean circumferential speed at the
    nominal radius, m/s; ``ay``, ``ax``, ``yaw_rate``: measured, or estimated where not logged
    (m/s^2, rad/s): the yaw rate from ay / v, else from the rear wheels (which then hides their own
    radius difference), ay from v times the yaw rate, ax from the speed's derivative."""

    grid: Grid
    omega: Mapping[str, np.ndarray]
    vehicle: Mapping[str, np.ndarray]
    speed_m_s: np.ndarray
    ax: np.ndarray
    ay: np.ndarray
    yaw_rate: np.ndarray
    decide: np.ndarray
    traction_ok: np.ndarray  # ``decide`` without the |ax| limit: where the RFI filter learns

    def has(self, role: str) -> bool:
        return role in self.vehicle


def _yaw_from_rear_axle(omega: Mapping[str, np.ndarray], vehicle: Vehicle) -> np.ndarray:
    """Yaw rate from the rear wheels' speed difference, rad/s (no yaw-rate sensor logged)."""
    return (omega["RR"] - omega["RL"]) * vehicle.radius_m / vehicle.track_m


def drive_signals(
    series: Mapping[str, RoleSeries], vehicle: Vehicle, params: WheelSpeedParams
) -> DriveSignals:
    """The wheel speeds (``<W>.wheel_speed``, all four required) and the vehicle roles present in
    ``series``, on one grid, with the decision mask."""
    wheel_series = [series[f"{w}.wheel_speed"] for w in WHEELS]
    grid = common_grid([s.time_ns for s in wheel_series], params.step_s)
    omega = {w: step_means(grid, s.time_ns, s.values) for w, s in zip(WHEELS, wheel_series, strict=True)}
    present = {
        role: step_means(grid, series[role].time_ns, series[role].values)
        for role in VEHICLE_ROLES
        if role in series and len(series[role].values) > 1
    }
    mean_omega = np.mean([omega[w] for w in WHEELS], axis=0)
    speed = mean_omega * vehicle.radius_m
    dt = params.step_s
    yaw = present.get("vehicle.yaw_rate")
    ay = present.get("vehicle.ay")
    if yaw is None and ay is not None:
        yaw = ay / np.maximum(speed, 1.0)
    if yaw is None:  # neither logged: the rear axle's radius difference then reads as yaw
        yaw = _yaw_from_rear_axle(omega, vehicle)
    if ay is None:
        ay = speed * yaw
    ax = present.get("vehicle.ax")
    if ax is None:
        ax = np.gradient(speed, dt) if len(speed) > 1 else np.zeros(len(speed))
    spread = np.max([np.abs(omega[w] / np.maximum(mean_omega, 1e-6) - 1.0) for w in WHEELS], axis=0)
    traction_ok = (
        (speed > params.min_speed_m_s)
        & (np.abs(ay) < params.max_ay_m_s2)
        & (spread < params.max_wheel_spread)
    )
    brake = present.get("vehicle.brake_pressure")
    if brake is not None:
        traction_ok &= brake < params.max_brake_pa
    decide = traction_ok & (np.abs(ax) < params.max_ax_m_s2)
    return DriveSignals(grid, omega, present, speed, ax, ay, yaw, decide, traction_ok)
