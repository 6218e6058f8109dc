"""Road friction from the wheel slip: the RFI filter of seed 002 §2.

On each side of the car the driven wheel's speed over the free-rolling wheel's speed (path and load
transfer divided out) is the slip s. For small traction the slip is linear in the normalised traction
force mu = Fx / Fz: s = mu / k + delta, where the slip slope k depends on the tire and the surface and
the offset delta comes from unequal radii front and rear (delta = -delta_13 on the left, -delta_24 on
the right). A Kalman filter tracks (1/k, delta) per side with unequal adaptation gains; a CUSUM on its
innovations detects friction changes and resets the 1/k variance; the slope, relative to the one
learned at the calibration (dry asphalt), is classified to a surface.

The traction force comes from the engine torque and the gear ratio engine speed / driven-wheel speed:
Fx = T omega_engine / omega_wheel * efficiency / R, shared equally by the driven wheels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from features.kalman import FilterTrack, FilterTuning, track
from features.wheel_speed.params import Vehicle, WheelSpeedParams

SIDES = ("left", "right")
SURFACES = ("asphalt", "gravel", "snow")
DRY_SLIP_SLOPE = 30.0  # the filter's starting slope before it has learned one (1)
INV_SLOPE_RANGE = (1.0 / 80.0, 1.0 / 3.0)  # plausible 1/k when the slip is divided out (ice to new tire)
SPLIT_INV_SLOPE = 0.015  # sides whose 1/k differ by more are on different surfaces (split friction)


@dataclass(frozen=True)
class SideFriction:
    """One side's RFI filter over the grid: measured slip and traction force, the filter track and
    its slip slope k = 1/x1 (1)."""

    side: str
    slip: np.ndarray
    mu: np.ndarray
    use: np.ndarray
    filter: FilterTrack

    @property
    def slip_slope(self) -> np.ndarray:
        with np.errstate(divide="ignore"):
            return 1.0 / self.filter.x1


def side_wheels(side: str, driven_axle: str) -> tuple[str, str]:
    """(driven, free-rolling) wheel of a side."""
    letter = "L" if side == "left" else "R"
    return ("R" + letter, "F" + letter) if driven_axle == "rear" else ("F" + letter, "R" + letter)


def traction_force_n(
    engine_torque_nm: np.ndarray,
    engine_speed_rad_s: np.ndarray,
    driven_omega_rad_s: np.ndarray,
    vehicle: Vehicle,
    efficiency: float,
) -> np.ndarray:
    """Total force of the driven wheels on the road, N: T * (engine speed / wheel speed) * eta / R."""
    ratio = np.divide(
        engine_speed_rad_s,
        driven_omega_rad_s,
        out=np.zeros_like(engine_speed_rad_s),
        where=driven_omega_rad_s > 1.0,
    )
    return engine_torque_nm * ratio * efficiency / vehicle.radius_m


def normalised_traction(force_n: np.ndarray, ax: np.ndarray, vehicle: Vehicle, n_driven: int) -> np.ndarray:
    """mu = Fx / Fz of one driven wheel: the force shared by the driven wheels over the wheel's load,
    static plus the longitudinal load transfer m ax h / (2 L) (off the front under acceleration)."""
    front = vehicle.driven_axle != "rear"
    transfer = vehicle.mass_kg * ax * vehicle.cg_height_m / (2.0 * vehicle.wheelbase_m)
    load = vehicle.static_axle_load_n(front) + (-transfer if front else transfer)
    return force_n / n_driven / np.maximum(load, 100.0)


def rfi_tuning(params: WheelSpeedParams) -> FilterTuning:
    return FilterTuning(
        q1=params.q_inv_slope,
        q2=params.q_offset,
        r=params.r_slip,
        x0=(1.0 / DRY_SLIP_SLOPE, 0.0),
        p0=(0.02**2, 0.005**2),
        cusum_drift=params.cusum_drift,
        cusum_threshold=params.cusum_threshold,
        reset_var1=params.reset_inv_slope_var,
        reset_var2=params.reset_offset_var,
    )


def side_friction(
    side: str,
    driven_speed: np.ndarray,
    free_speed: np.ndarray,
    mu: np.ndarray,
    use: np.ndarray,
    params: WheelSpeedParams,
) -> SideFriction:
    """The RFI filter of one side: slip = driven / free - 1 (speeds with path and load divided out)."""
    slip = np.divide(driven_speed, free_speed, out=np.zeros_like(driven_speed), where=free_speed > 0) - 1.0
    ok = use & np.isfinite(slip) & np.isfinite(mu)
    filt = track(np.nan_to_num(slip), np.nan_to_num(mu), np.ones(len(slip)), ok, rfi_tuning(params))
    return SideFriction(side, slip, mu, ok, filt)


def inv_slopes_to_divide(left: np.ndarray, right: np.ndarray) -> dict[str, np.ndarray]:
    """Per side, the 1/k of its own filter where the two sides disagree by more than
    :data:`SPLIT_INV_SLOPE` (split friction), else both sides' mean (one surface: the mean halves the
    noise and keeps it out of the left-right difference); clipped to :data:`INV_SLOPE_RANGE`, the
    starting slope where unknown."""
    default = 1.0 / DRY_SLIP_SLOPE
    a = np.clip(np.nan_to_num(left, nan=default), *INV_SLOPE_RANGE)
    b = np.clip(np.nan_to_num(right, nan=default), *INV_SLOPE_RANGE)
    same = np.abs(a - b) < SPLIT_INV_SLOPE
    mean = 0.5 * (a + b)
    return {"left": np.where(same, mean, a), "right": np.where(same, mean, b)}


def surface_class(slope: np.ndarray, nominal_slope: float, params: WheelSpeedParams) -> np.ndarray:
    """The surface of each step from the slip slope relative to the calibrated (dry asphalt) one:
    ``asphalt``, ``gravel``, ``snow``; ``""`` where unknown (no calibration, no estimate, or a slope
    outside :data:`INV_SLOPE_RANGE`, which the filter passes through while it re-converges)."""
    n = len(slope)
    if not (np.isfinite(nominal_slope) and nominal_slope > 0):
        return np.full(n, "", dtype=object)
    plausible = (slope >= 1.0 / INV_SLOPE_RANGE[1]) & (slope <= 1.0 / INV_SLOPE_RANGE[0])
    ratio = np.where(plausible, slope / nominal_slope, np.nan)
    out = np.full(n, "", dtype=object)
    out[ratio >= params.gravel_below] = SURFACES[0]
    out[(ratio < params.gravel_below) & (ratio >= params.snow_below)] = SURFACES[1]
    out[ratio < params.snow_below] = SURFACES[2]
    return out


@dataclass(frozen=True)
class SurfaceChange:
    """A change of surface on one side, decided at step ``index`` (the new class has held
    ``settle_s``) with the slope then (1)."""

    side: str
    index: int
    surface: str
    slope: float


def surface_changes(
    side: str, surface: np.ndarray, slope: np.ndarray, settled: np.ndarray, hold_steps: int
) -> list[SurfaceChange]:
    """The steps where ``surface`` takes a new known class and keeps it for ``hold_steps`` steps
    (only steps where ``settled`` count; the first known class is the start, not a change)."""
    changes: list[SurfaceChange] = []
    current = ""
    candidate, since = "", -1
    for i, value in enumerate(surface.tolist()):
        if not value or not settled[i]:
            continue
        if not current:
            current = value
            continue
        if value == current:
            candidate, since = "", -1
            continue
        if value != candidate:
            candidate, since = value, i
        if i - since >= hold_steps:
            changes.append(SurfaceChange(side, i, value, float(slope[i])))
            current, candidate, since = value, "", -1
    return changes
