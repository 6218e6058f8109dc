"""Parameters of the wheel-speed family: the car's geometry and the estimators' tuning.

``Vehicle`` comes from ``[vehicle]`` of campaign.toml (lengths in m, mass in kg); ``WheelSpeedParams``
from ``[wheel_speed]``. Every default is stated with its unit; the defaults suit a passenger car on
passenger tires (195/65 R15 class) and CAN wheel speeds at 50-100 Hz.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields, replace

G = 9.80665  # standard gravity, m/s^2


@dataclass(frozen=True)
class Vehicle:
    """The geometry the wheel-speed estimators need (ISO 8855: y to the left)."""

    wheelbase_m: float = 2.6
    track_m: float = 1.5
    mass_kg: float = 1500.0
    cg_height_m: float = 0.55
    cg_to_front_m: float = 1.05
    driven_axle: str = "front"  # front | rear | all
    radius_m: float = 0.316  # nominal rolling radius of the four wheels (mean of [wheels.*] radius_m)

    @property
    def cg_to_rear_m(self) -> float:
        return self.wheelbase_m - self.cg_to_front_m

    def static_axle_load_n(self, front: bool) -> float:
        """Static load on one wheel of the front (or rear) axle, N."""
        share = self.cg_to_rear_m if front else self.cg_to_front_m
        return self.mass_kg * G * share / self.wheelbase_m / 2.0

    @classmethod
    def from_config(cls, vehicle: Mapping[str, object], radius_m: Mapping[str, float]) -> Vehicle:
        """From ``[vehicle]`` (unknown keys ignored, missing ones default) and the wheels' radii (m)."""
        known = {f.name for f in fields(cls)}
        values = {k: v for k, v in vehicle.items() if k in known}
        radii = [float(r) for r in radius_m.values()]
        if radii:
            values["radius_m"] = sum(radii) / len(radii)
        return replace(cls(), **values)


@dataclass(frozen=True)
class WheelSpeedParams:
    """Tuning of the wheel-speed family (``[wheel_speed]`` in campaign.toml)."""

    step_s: float = 0.1  # the estimators' time step: wheel speeds are averaged over it, s
    calibration_s: float = 60.0  # driving (decisions allowed) that learns the nominal values, s
    calibration_start_s: float = 0.0  # where the calibration ("reset") starts, s after the run start
    # no decision when: slower than this (m/s); |ax| (m/s^2), |ay| (m/s^2) above; braking (Pa);
    # wheel speeds spread more than this share from their mean (ABS/ESP intervention or wheel spin)
    min_speed_m_s: float = 8.0
    max_ax_m_s2: float = 1.5
    max_ay_m_s2: float = 1.5
    max_brake_pa: float = 3.0e5
    max_wheel_spread: float = 0.03
    # load sensitivity of the rolling radius (relative radius change per N of load, 1/N) and the
    # relative radius change per unit fraction of pressure lost, at the static load (1)
    radius_per_load_1_n: float = 5.0e-6
    radius_per_loss: float = 0.018
    drivetrain_efficiency: float = 0.92
    # RFI Kalman filter (state 1/k, delta): random-walk variances per step and the slip noise
    q_inv_slope: float = 1e-8
    q_offset: float = 1e-11
    r_slip: float = 4e-7
    # change detection: two-sided CUSUM of normalised innovations, drift and threshold (1)
    cusum_drift: float = 0.8
    cusum_threshold: float = 8.0
    reset_inv_slope_var: float = 2.5e-3  # the 1/k variance the filter is reset to after an alarm
    reset_offset_var: float = 1e-7  # ... and the offset's variance
    settled_inv_slope_var: float = 2.25e-4  # a surface is classed only where var(1/k) is below this
    settle_s: float = 1.0  # a new surface class on both sides is taken once it has held this long, s
    # ... on one side only (split friction; a sudden deflation of a driven wheel looks alike at first)
    side_settle_s: float = 5.0
    # surface classes: slip slope relative to the calibrated (dry asphalt) slope, class boundaries
    gravel_below: float = 0.7
    snow_below: float = 0.38
    # radius differences (HPY per axle, AVI) and the per-wheel decision
    q_delta: float = 2e-12
    q_load: float = 1e-16
    r_axle: float = 1e-7
    avi_time_constant_s: float = 60.0
    warn_loss: float = 0.10  # an alarm when the estimated loss stays above this fraction ...
    clear_loss: float = 0.05  # ... and it clears below this one (hysteresis)
    hold_s: float = 5.0  # ... for this long, s
    diffusion_loss: float = 0.15  # all four wheels: the least loss among them that raises a diffusion alarm
    residual_time_constant_s: float = 15.0  # low-pass of the seed-000 residuals, s
    residual_warn: float = 0.0012  # relative-speed residual that marks a wheel as deflated (1)
    residual_clear: float = 0.0006

    @classmethod
    def from_config(cls, section: Mapping[str, float]) -> WheelSpeedParams:
        return replace(cls(), **dict(section))


PARAM_KEYS = tuple(f.name for f in fields(WheelSpeedParams))
