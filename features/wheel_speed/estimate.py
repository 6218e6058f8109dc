"""The wheel-speed family's computation, from the role series to its two tables.

Order: signals on the grid; path and load transfer divided out; the RFI filter per side (slip slope
and front-rear offset); the driven wheels' slip divided out; the HPY filter per axle (left-right
offset and the load term); the GPS mean radius; calibration; each wheel's radius change since then
and its pressure-loss estimate; the seed-000 indicators and their elimination; the alarms.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import pyarrow as pa

from features.family import RoleSeries, to_arrow
from features.wheel_speed import decision, friction, kinematics, radius, relative
from features.wheel_speed.grid import WHEELS
from features.wheel_speed.params import Vehicle, WheelSpeedParams
from features.wheel_speed.signals import DriveSignals, drive_signals

EVENT_DEFLATION = "deflation"
EVENT_FRICTION = "friction_change"
METHOD_RADIUS = "wheel_radius"  # seed 002 §5: the radius differences of the model-based filters
METHOD_RELATIVE = "relative_speed"  # seed 000 §2.1: the static indicators and their elimination
METHOD_FRICTION = "rfi"  # seed 002 §2
AVI_VARIANCE = (3e-4) ** 2  # variance of the smoothed GPS mean-radius deviation (1)
SIDE_MERGE_S = 3.0  # both sides changing surface within this: one vehicle-wide change, s
# a surface class is taken where the slope is known well (var(1/k) below ``settled_inv_slope_var``)
# or just after the change detector fired (the filter jumped: within its settling time and this)
ALARM_WINDOW_S = 2.0
ALARM_COLUMNS = ("wheel", "event", "detected_ns", "estimate", "method", "surface")
ALARM_UNITS = {"detected_ns": "ns", "estimate": "1"}


@dataclass(frozen=True)
class Estimate:
    """The two tables, and when the calibration ended (ns, None: the run is too short for one)."""

    steps: pa.Table
    alarms: pa.Table
    calibrated_ns: int | None = None


@dataclass(frozen=True)
class Alarm:
    wheel: str
    event: str
    index: int
    estimate: float
    method: str
    surface: str = ""


def _relative_to(values: np.ndarray, index: int) -> np.ndarray:
    """``values`` minus their value at step ``index`` (NaN everywhere when there is none)."""
    if index < 0 or not np.isfinite(values[index]):
        return np.full(len(values), np.nan)
    return values - values[index]


def _rfi(sig: DriveSignals, speeds: Mapping[str, np.ndarray], vehicle: Vehicle, params: WheelSpeedParams):
    """Both sides' RFI filters (friction without engine signals: the offset alone, mu = 0)."""
    driven = kinematics.driven_wheels(vehicle)
    use = sig.traction_ok
    has_engine = sig.has("vehicle.engine_torque") and sig.has("vehicle.engine_speed") and len(driven) == 2
    if has_engine:
        force = friction.traction_force_n(
            sig.vehicle["vehicle.engine_torque"],
            sig.vehicle["vehicle.engine_speed"],
            np.mean([sig.omega[w] for w in driven], axis=0),
            vehicle,
            params.drivetrain_efficiency,
        )
        mu = friction.normalised_traction(force, sig.ax, vehicle, len(driven))
    else:
        mu = np.zeros(len(sig.grid))
        use = use & sig.decide
    axle = "rear" if vehicle.driven_axle == "rear" else "front"
    sides = {}
    for side in friction.SIDES:
        driven_wheel, free_wheel = friction.side_wheels(side, axle)
        sides[side] = friction.side_friction(side, speeds[driven_wheel], speeds[free_wheel], mu, use, params)
    return sides, mu, has_engine


def estimate(series: Mapping[str, RoleSeries], vehicle: Vehicle, params: WheelSpeedParams) -> Estimate:
    """Every estimate of the family over one run."""
    sig = drive_signals(series, vehicle, params)
    n = len(sig.grid)
    step = params.step_s
    speeds = kinematics.compensated_speeds(
        sig.omega, sig.speed_m_s, sig.yaw_rate, sig.ax, sig.ay, vehicle, params.radius_per_load_1_n
    )
    sides, mu, has_engine = _rfi(sig, speeds, vehicle, params)
    axle = "rear" if vehicle.driven_axle == "rear" else "front"
    start = round(params.calibration_start_s / step)
    cal_steps = round(params.calibration_s / step)
    calibration = decision.calibration_steps(sig.decide, start, cal_steps)
    end = decision.calibration_end(calibration, cal_steps)
    at = end - 1 if end > 0 else -1
    surfaces, nominal, (quick, slow) = (
        _surfaces(sides, calibration, end, params) if has_engine else ({}, {}, ([], []))
    )
    wide = _vehicle_wide_alarms(quick, params)
    # the driven wheels' slip divided out: for the radius filters with the slope held between
    # vehicle-wide friction changes; for the seed-000 indicators with each side's own where the two
    # sides disagree (split friction would otherwise read as a deflated driven wheel)
    slip_free = dict(speeds)
    slip_free_sides = dict(speeds)
    if has_engine:
        held = _inv_slope_to_divide(sides, nominal, wide, end)
        own = friction.inv_slopes_to_divide(sides["left"].filter.x1, sides["right"].filter.x1)
        for side in friction.SIDES:
            driven_wheel, _ = friction.side_wheels(side, axle)
            slip_free[driven_wheel] = speeds[driven_wheel] / (1.0 + mu * held)
            slip_free_sides[driven_wheel] = speeds[driven_wheel] / (1.0 + mu * own[side])
    axles = {name: radius.axle_filter(slip_free, name, sig.ay, sig.decide, params) for name in radius.AXLES}
    corrected = dict(slip_free)
    for name, (left, right) in radius.AXLES.items():
        beta = np.nan_to_num(axles[name].x2)
        corrected[left] = slip_free[left] * np.exp(-0.5 * beta * sig.ay)
        corrected[right] = slip_free[right] * np.exp(0.5 * beta * sig.ay)
    free = [w for w in WHEELS if w not in kinematics.driven_wheels(vehicle)] or list(WHEELS)
    gps = sig.vehicle.get("vehicle.speed")
    mean_r = (
        radius.mean_radius_deviation(
            gps, [corrected[w] for w in free], vehicle.radius_m, sig.decide, step, params.avi_time_constant_s
        )
        if gps is not None
        else None
    )

    left, right = sides["left"].filter, sides["right"].filter
    differences = {
        "delta_13": (-_relative_to(left.x2, at), left.var2),
        "delta_24": (-_relative_to(right.x2, at), right.var2),
        "delta_12": (-_relative_to(axles["front"].x1, at), axles["front"].var1),
        "delta_34": (-_relative_to(axles["rear"].x1, at), axles["rear"].var1),
    }
    if axle == "rear":  # the RFI filters then measure rear over front
        differences["delta_13"] = (-differences["delta_13"][0], differences["delta_13"][1])
        differences["delta_24"] = (-differences["delta_24"][0], differences["delta_24"][1])
    mean_change = None
    if mean_r is not None:
        mean_change = (_relative_to(mean_r, at), np.full(n, AVI_VARIANCE))
        if len(free) == 4:
            mean_change = None  # all-wheel drive: the GPS would need a mean of all four (not done)
    change, change_var = radius.wheel_deviations(differences, mean_change, tuple(free))
    shares = radius.static_load_share(vehicle.static_axle_load_n(True), vehicle.static_axle_load_n(False))
    loss = {w: -change[i] / (params.radius_per_loss * shares[w]) for i, w in enumerate(WHEELS)}

    for name, (left, right) in radius.AXLES.items():
        beta = np.nan_to_num(axles[name].x2)
        slip_free_sides[left] = slip_free_sides[left] * np.exp(-0.5 * beta * sig.ay)
        slip_free_sides[right] = slip_free_sides[right] * np.exp(0.5 * beta * sig.ay)
    raw = relative.raw_residuals(slip_free_sides)
    residuals = relative.calibrated(raw, sig.decide, calibration, step, params.residual_time_constant_s)
    named = relative.eliminate(residuals, params.residual_warn)

    alarms = _pressure_alarms(loss, mean_change is not None, sig, end, params)
    # the seed-000 indicators compare the wheels with each other: while all four have lost (the
    # GPS says so) a front-rear difference is the loads', not a deflated pair's, and none is taken
    floor = np.fmin.reduce(np.vstack([loss[w] for w in WHEELS]), axis=0) if mean_change is not None else None
    relative_ok = sig.decide if floor is None else sig.decide & ~(np.nan_to_num(floor) >= params.clear_loss)
    alarms += _relative_alarms(named, residuals, shares, relative_ok, end, params)
    alarms += wide + _one_sided_alarms(slow, wide, axle, params, loss)
    alarms.sort(key=lambda a: (a.index, a.event, a.wheel, a.method))

    columns: dict[str, np.ndarray] = {
        "time_ns": sig.grid.centre_ns,
        "speed_m_s": sig.speed_m_s,
        "decide": sig.decide,
        "calibration": calibration,
    }
    units = {"time_ns": "ns", "speed_m_s": "m/s", "decide": "", "calibration": ""}
    for w in WHEELS:
        columns[f"rel_speed_{w}"] = residuals.relative[w]
    columns["diagonal"] = residuals.diagonal
    for name, values in residuals.ratios.items():
        columns[f"ratio_{name}"] = values
    for w in WHEELS:
        columns[f"named_{w}"] = named[w]
        units[f"named_{w}"] = ""
    for side, fr in sides.items():
        columns[f"slip_{side}"] = fr.slip
        columns[f"mu_{side}"] = mu if has_engine else np.full(n, np.nan)
        columns[f"slip_slope_{side}"] = fr.slip_slope if has_engine else np.full(n, np.nan)
        columns[f"inv_slip_slope_var_{side}"] = fr.filter.var1 if has_engine else np.full(n, np.nan)
        columns[f"cusum_{side}"] = fr.filter.cusum if has_engine else np.full(n, np.nan)
        columns[f"surface_{side}"] = surfaces.get(side, np.full(n, "", dtype=object))
        units[f"surface_{side}"] = ""
    for name, (value, var) in differences.items():
        columns[name] = value
        columns[f"{name}_var"] = var
    columns["delta_r"] = mean_change[0] if mean_change is not None else np.full(n, np.nan)
    for name, track in axles.items():
        columns[f"load_coeff_{name}"] = track.x2
        units[f"load_coeff_{name}"] = "s^2/m"
    for i, w in enumerate(WHEELS):
        columns[f"radius_change_{w}"] = change[i]
        columns[f"radius_change_var_{w}"] = change_var[i]
        columns[f"loss_{w}"] = loss[w]
    for name in columns:
        units.setdefault(name, "1")
    steps = to_arrow(columns, units)
    calibrated = int(sig.grid.centre_ns[end - 1]) if end > 0 else None
    return Estimate(steps, _alarm_table(alarms, sig.grid.centre_ns), calibrated)


def _pressure_alarms(
    loss: Mapping[str, np.ndarray], absolute: bool, sig: DriveSignals, first: int, params: WheelSpeedParams
) -> list[Alarm]:
    """Deflation alarms of the radius method: a wheel whose loss stands above the others' floor
    (the least-deflated wheel's loss, when positive) by ``warn_loss``; all four when even the floor
    is above ``diffusion_loss`` (only with a GPS speed: without one the radii are relative)."""
    if first < 0:
        return []
    stacked = np.vstack([loss[w] for w in WHEELS])
    floor = np.maximum(np.nanmin(np.nan_to_num(stacked, nan=np.inf), axis=0), 0.0) if absolute else 0.0
    hold = max(1, round(params.hold_s / params.step_s))
    alarms = []
    for w in WHEELS:
        for onset in decision.onsets(
            loss[w] - floor, params.warn_loss, params.clear_loss, sig.decide, hold, first
        ):
            alarms.append(Alarm(w, EVENT_DEFLATION, onset.index, float(loss[w][onset.index]), METHOD_RADIUS))
    if absolute:
        floor_all = np.fmin.reduce(stacked, axis=0)
        for onset in decision.onsets(
            floor_all, params.diffusion_loss, params.diffusion_loss / 2.0, sig.decide, hold, first
        ):
            mean = float(np.nanmean(stacked[:, onset.index]))
            alarms.append(Alarm("", EVENT_DEFLATION, onset.index, mean, METHOD_RADIUS))
    return alarms


def _relative_alarms(
    named: Mapping[str, np.ndarray],
    residuals: relative.Residuals,
    shares: Mapping[str, float],
    use: np.ndarray,
    first: int,
    params: WheelSpeedParams,
) -> list[Alarm]:
    """Deflation alarms of the seed-000 elimination: a wheel named for ``hold_s`` of the ``use``
    steps; the estimate is the loss its relative speed means for one deflated wheel (3/4 of its
    radius change)."""
    if first < 0:
        return []
    hold = max(1, round(params.hold_s / params.step_s))
    alarms = []
    for w in WHEELS:
        for onset in decision.onsets(named[w].astype(float), 0.5, 0.5, use, hold, first):
            rel = float(residuals.relative[w][onset.index])
            estimate = rel / 0.75 / (params.radius_per_loss * shares[w])
            alarms.append(Alarm(w, EVENT_DEFLATION, onset.index, estimate, METHOD_RELATIVE))
    return alarms


def _surfaces(
    sides: Mapping[str, friction.SideFriction], calibration: np.ndarray, end: int, params: WheelSpeedParams
) -> tuple[
    dict[str, np.ndarray], dict[str, float], tuple[list[friction.SurfaceChange], list[friction.SurfaceChange]]
]:
    """Each side's surface class over time (after the calibration), its calibrated slope and the
    changes of surface that held ``settle_s`` and ``side_settle_s``."""
    surfaces: dict[str, np.ndarray] = {}
    nominal: dict[str, float] = {}
    quick: list[friction.SurfaceChange] = []
    slow: list[friction.SurfaceChange] = []
    hold = max(1, round(params.settle_s / params.step_s))
    side_hold = max(1, round(params.side_settle_s / params.step_s))
    after_alarm = hold + round(ALARM_WINDOW_S / params.step_s)
    for side, fr in sides.items():
        slope = fr.slip_slope
        n = len(slope)
        if end < 0:
            surfaces[side] = np.full(n, "", dtype=object)
            nominal[side] = float("nan")
            continue
        window = np.flatnonzero(calibration & fr.use)
        window = window[-max(1, len(window) // 3) :]
        nominal[side] = float(np.median(slope[window])) if len(window) else float("nan")
        classes = friction.surface_class(slope, nominal[side], params)
        classes[:end] = ""
        surfaces[side] = classes
        known = fr.use & (fr.filter.var1 < params.settled_inv_slope_var)
        # both sides jumping at once is evidence enough right after the change detector fired; one
        # side alone (a deflated driven wheel looks alike at constant traction) needs a known slope
        quick += friction.surface_changes(
            side, classes, slope, known | (fr.use & _recent(fr.filter.alarm, after_alarm)), hold
        )
        slow += friction.surface_changes(side, classes, slope, known, side_hold)
    return surfaces, nominal, (quick, slow)


def _recent(alarm: np.ndarray, steps: int) -> np.ndarray:
    """Steps at most ``steps`` after an alarm (the alarm's step included)."""
    count = np.cumsum(alarm.astype(np.int64))
    before = np.concatenate([np.zeros(steps + 1, dtype=np.int64), count[: -steps - 1]])[: len(count)]
    return count - before > 0


def _vehicle_wide_alarms(quick: list[friction.SurfaceChange], params: WheelSpeedParams) -> list[Alarm]:
    """One alarm (wheel "") where both sides change to the same surface within ``SIDE_MERGE_S``
    (``quick``: the changes that held ``settle_s``); the estimate is the two sides' mean slope."""
    alarms: list[Alarm] = []
    merge = round(SIDE_MERGE_S / params.step_s)
    right = [c for c in quick if c.side == "right"]
    taken: set[int] = set()
    for change in (c for c in quick if c.side == "left"):
        match = next(
            (
                j
                for j, other in enumerate(right)
                if j not in taken
                and other.surface == change.surface
                and abs(other.index - change.index) <= merge
            ),
            None,
        )
        if match is None:
            continue
        taken.add(match)
        other = right[match]
        slope = 0.5 * (change.slope + other.slope)
        index = max(change.index, other.index)
        alarms.append(Alarm("", EVENT_FRICTION, index, slope, METHOD_FRICTION, change.surface))
    return alarms


def _one_sided_alarms(
    slow: list[friction.SurfaceChange],
    wide: list[Alarm],
    axle: str,
    params: WheelSpeedParams,
    loss: Mapping[str, np.ndarray],
) -> list[Alarm]:
    """One row for each wheel of a side whose change held ``side_settle_s`` (``slow``) without the
    other side following (split friction), unless a wheel of that side is losing pressure (its
    radius change, not the road, moved the slip)."""
    alarms: list[Alarm] = []
    window = round((params.side_settle_s + SIDE_MERGE_S) / params.step_s)
    for change in slow:
        if any(a.surface == change.surface and 0 <= change.index - a.index <= window for a in wide):
            continue
        wheels = friction.side_wheels(change.side, axle)
        if any(np.nan_to_num(loss[w][change.index]) >= params.clear_loss for w in wheels):
            continue
        for wheel in wheels:
            alarms.append(
                Alarm(wheel, EVENT_FRICTION, change.index, change.slope, METHOD_FRICTION, change.surface)
            )
    return alarms


def _inv_slope_to_divide(
    sides: Mapping[str, friction.SideFriction], nominal: Mapping[str, float], wide: list[Alarm], end: int
) -> np.ndarray:
    """The 1/k the driven wheels' slip is divided out with (both sides alike): the filters' mean until
    the calibration ends, then the calibrated slope, then the slope of each vehicle-wide friction
    change from its alarm on. Held between the changes, so a radius change that a side's filter
    first takes for a slope change (a deflated driven wheel at steady traction) is not divided out
    with it and stays visible in the radius differences."""
    default = 1.0 / friction.DRY_SLIP_SLOPE
    running = 0.5 * (sides["left"].filter.x1 + sides["right"].filter.x1)
    out = np.clip(np.nan_to_num(running, nan=default), *friction.INV_SLOPE_RANGE)
    if end < 0:
        return out
    calibrated = float(np.mean([nominal[side] for side in friction.SIDES]))
    if np.isfinite(calibrated) and calibrated > 0:
        out[end:] = np.clip(1.0 / calibrated, *friction.INV_SLOPE_RANGE)
    for alarm in sorted(wide, key=lambda a: a.index):
        if alarm.estimate > 0:
            out[alarm.index :] = np.clip(1.0 / alarm.estimate, *friction.INV_SLOPE_RANGE)
    return out


def _alarm_table(alarms: list[Alarm], time_ns: np.ndarray) -> pa.Table:
    columns = {
        "wheel": np.array([a.wheel for a in alarms], dtype=object),
        "event": np.array([a.event for a in alarms], dtype=object),
        "detected_ns": np.array([int(time_ns[a.index]) for a in alarms], dtype=np.int64),
        "estimate": np.array([a.estimate for a in alarms], dtype=np.float64),
        "method": np.array([a.method for a in alarms], dtype=object),
        "surface": np.array([a.surface for a in alarms], dtype=object),
    }
    table = to_arrow(columns, ALARM_UNITS)
    schema = pa.schema(
        [
            pa.field(
                name,
                pa.string()
                if name in ("wheel", "event", "method", "surface")
                else table.schema.field(name).type,
                metadata={"unit": ALARM_UNITS.get(name, "")},
            )
            for name in ALARM_COLUMNS
        ]
    )
    return table.cast(schema) if len(alarms) else pa.Table.from_pylist([], schema=schema)
