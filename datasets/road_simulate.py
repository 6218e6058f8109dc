"""Simulation of one road run (:class:`~datasets.road_runs.RoadRunSpec`): driver, four-wheel model,
the production car's sensors and the ground truth.

Everything runs on a :data:`MODEL_RATE_HZ` grid, the true clock, which the CAN logger keeps (CAN
clock offset 0; the nav log has its own offset). What the sensors report:

- ABS wheel speeds (CAN WheelSpeeds, 100 Hz, or 50 Hz in some runs): omega * ``abs_nominal_radius_m``
  * 3.6 km/h, the mean over the message period ending at the frame (the ABS times tooth edges over the
  period: from the integrated wheel angle), plus tooth-timing noise of 0.03 km/h rms at 100 Hz
  (0.03 / sqrt(2) at 50 Hz); the DBC quantises to 0.01 km/h;
- engine torque as the engine ECU estimates it (CAN Engine): the true torque times 1 + a gain error
  of 2-5 % (sign drawn per run) plus 2 N m rms noise; engine speed from the front wheels through the
  engaged gear, at least idle;
- ESC inertial sensor (CAN VehicleMotion; the nav log's IMU reports the same): ax, ay with 0.03 m/s^2
  rms noise, yaw rate with 0.002 rad/s rms noise and a constant bias of 0.2-0.5 deg/s (sign per run);
- GPS ground speed (nav ``/vbox/velocity``) with 0.02 m/s rms noise;
- brake line pressure from the brake force (``brake_force_per_bar_n``), the switch above 1 bar; the
  steering-wheel angle, the road-wheel angle times ``steering_ratio``;
- CAN frames' log timestamps jitter uniformly within +/- :data:`CAN_JITTER_S` (bus arbitration).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from datasets.campaigns import Campaign
from datasets.model import WHEELS, CanSchedule, SimulatedRun, VehicleBus
from datasets.params import G, VehicleParams
from datasets.road_drive import drive
from datasets.road_friction import surface
from datasets.road_runs import BOOT_FROM_FRONT_AXLE_M, RoadRunSpec
from datasets.road_truth import (
    deflation_events,
    events_table,
    friction_events,
    road_revolutions_table,
    road_signals_table,
)
from datasets.simulate import start_time_ns
from datasets.truth import crossing_times_s
from datasets.wheel_speed_drive import WheelConditions, drive_four_wheels

MODEL_RATE_HZ = 100.0
ROAD_MESSAGES = ("WheelSpeeds", "SteeringWheel", "VehicleMotion", "Brake", "Engine")  # no TPMS on this car
CAN_JITTER_S = 0.0003
WHEEL_SPEED_NOISE_KMH_100HZ = 0.03
ENGINE_TORQUE_NOISE_NM = 2.0
TORQUE_GAIN_ERROR_RANGE = (0.02, 0.05)
YAW_RATE_BIAS_RANGE_RAD_S = (np.radians(0.2), np.radians(0.5))
GPS_SPEED_NOISE_M_S = 0.02
ACCEL_NOISE_M_S2 = 0.03
YAW_RATE_NOISE_RAD_S = 0.002
BRAKE_SWITCH_BAR = 1.0


def loaded_vehicle(vehicle: VehicleParams, load_kg: float) -> VehicleParams:
    """The vehicle with ``load_kg`` in the boot: more mass, the centre of gravity moved rearwards."""
    if load_kg == 0.0:
        return vehicle
    mass = vehicle.mass_kg + load_kg
    cg_to_front = (vehicle.mass_kg * vehicle.cg_to_front_m + load_kg * BOOT_FROM_FRONT_AXLE_M) / mass
    return dataclasses.replace(vehicle, mass_kg=mass, cg_to_front_m=cg_to_front)


def axle_times(t_s: np.ndarray, speed_m_s: np.ndarray, wheelbase_m: float) -> dict[str, np.ndarray]:
    """Per wheel, the time (s) at which the front axle was where the wheel is now: ``t_s`` for the
    front wheels, a wheelbase of travel earlier for the rear ones (0 before the run)."""
    distance = np.concatenate([[0.0], np.cumsum(0.5 * (speed_m_s[1:] + speed_m_s[:-1]) * np.diff(t_s))])
    rear = crossing_times_s(t_s, distance, distance - wheelbase_m)
    return {w: t_s if w[0] == "F" else rear for w in WHEELS}


def pressure_and_loss(
    spec: RoadRunSpec, t_s: np.ndarray
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Per wheel the pressure (kPa) and the lost fraction of the starting pressure (1) on ``t_s``."""
    loss = {w: np.zeros(len(t_s)) for w in WHEELS}
    for deflation in spec.deflations:
        for wheel in deflation.wheels:
            loss[wheel] = loss[wheel] + deflation.loss(t_s)
    return {w: spec.pressure_kpa[w] * (1.0 - loss[w]) for w in WHEELS}, loss


def surface_tracks(
    spec: RoadRunSpec, wheel_times: dict[str, np.ndarray]
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Per wheel the slip slope k and the friction limit mu_max (1) under it: asphalt outside the patches."""
    asphalt = surface("asphalt")
    slope, mu_max = {}, {}
    for wheel in WHEELS:
        times = wheel_times[wheel]
        slope[wheel] = np.full(len(times), asphalt.slip_slope)
        mu_max[wheel] = np.full(len(times), asphalt.mu_max)
        for patch in spec.surfaces:
            if wheel in patch.wheels:
                on = (times >= patch.start_s) & (times < patch.end_s)
                slope[wheel][on] = surface(patch.surface).slip_slope
                mu_max[wheel][on] = surface(patch.surface).mu_max
    return slope, mu_max


def wheel_angles(
    t_s: np.ndarray, model: dict[str, np.ndarray], rng: np.random.Generator
) -> dict[str, np.ndarray]:
    """Unwrapped angle of each wheel, rad: a random start plus the integral of omega."""
    dt = np.diff(t_s)
    return {
        w: rng.uniform(0.0, 2.0 * np.pi)
        + np.concatenate([[0.0], np.cumsum(0.5 * (model[f"omega_{w}"][1:] + model[f"omega_{w}"][:-1]) * dt)])
        for w in WHEELS
    }


def period_mean(angle_rad: np.ndarray, omega: np.ndarray, samples: int, dt_s: float) -> np.ndarray:
    """Mean angular speed (rad/s) over the last ``samples`` grid steps, from the angle (the first
    samples, before a whole period has passed: the speed itself)."""
    mean = omega.copy()
    mean[samples:] = (angle_rad[samples:] - angle_rad[:-samples]) / (samples * dt_s)
    return mean


def road_vehicle_bus(
    spec: RoadRunSpec,
    model: dict[str, np.ndarray],
    angles: dict[str, np.ndarray],
    vehicle: VehicleParams,
    campaign: Campaign,
    rng: np.random.Generator,
    start_ns: int,
) -> tuple[VehicleBus, dict[str, float]]:
    """What the sensors report, on the model grid, and the run's sensor errors (gain, bias)."""
    n = len(model["vx"])
    dt = 1.0 / MODEL_RATE_HZ

    def noise(std: float) -> np.ndarray:
        return rng.standard_normal(n) * std

    gain_error = rng.uniform(*TORQUE_GAIN_ERROR_RANGE) * rng.choice((-1.0, 1.0))
    yaw_bias = rng.uniform(*YAW_RATE_BIAS_RANGE_RAD_S) * rng.choice((-1.0, 1.0))
    radius = campaign.tire.nominal_radius_m
    ratio = model["gear_ratio"]
    torque = model["engine_force"] * radius / (ratio * vehicle.drivetrain_efficiency)
    front_omega = 0.5 * (model["omega_FL"] + model["omega_FR"])
    brake_bar = -model["brake_force"] / vehicle.brake_force_per_bar_n
    steer_deg = np.degrees(model["delta"]) * vehicle.steering_ratio
    yaw = np.cumsum(model["yaw_rate"]) * dt
    ground_speed = np.hypot(model["vx"], model["vy"])
    heading = yaw + np.arctan2(model["vy"], np.maximum(model["vx"], 0.1))
    roll = vehicle.roll_gradient_rad_per_m_s2 * model["ay"]
    signals: dict[str, np.ndarray] = {
        "speed_m_s": np.maximum(ground_speed + noise(GPS_SPEED_NOISE_M_S), 0.0),
        "ax_m_s2": model["ax"] + noise(ACCEL_NOISE_M_S2),
        "ay_m_s2": model["ay"] + noise(ACCEL_NOISE_M_S2),
        "az_m_s2": G + noise(ACCEL_NOISE_M_S2),
        "roll_rate_rad_s": np.gradient(roll, dt) + noise(YAW_RATE_NOISE_RAD_S),
        "pitch_rate_rad_s": np.gradient(-0.0035 * model["ax"], dt) + noise(YAW_RATE_NOISE_RAD_S),
        "yaw_rate_rad_s": model["yaw_rate"] + yaw_bias + noise(YAW_RATE_NOISE_RAD_S),
        "yaw_rad": yaw,
        "pos_x_m": np.cumsum(ground_speed * np.cos(heading)) * dt,
        "pos_y_m": np.cumsum(ground_speed * np.sin(heading)) * dt,
        "steer_wheel_angle_deg": steer_deg,
        "steer_wheel_rate_deg_s": np.gradient(steer_deg, dt),
        "brake_pressure_bar": brake_bar,
        "brake_switch": (brake_bar > BRAKE_SWITCH_BAR).astype(float),
        "engine_torque_nm": torque * (1.0 + gain_error) + noise(ENGINE_TORQUE_NOISE_NM),
        "engine_speed_rpm": np.maximum(front_omega * ratio * 60.0 / (2.0 * np.pi), vehicle.idle_rpm),
    }
    period = round(MODEL_RATE_HZ / spec.wheel_speed_rate_hz)
    tooth_noise = WHEEL_SPEED_NOISE_KMH_100HZ * np.sqrt(100.0 / spec.wheel_speed_rate_hz)
    for wheel in WHEELS:
        mean_omega = period_mean(angles[wheel], model[f"omega_{wheel}"], period, dt)
        kmh = mean_omega * vehicle.abs_nominal_radius_m * 3.6
        signals[f"wheel_speed_{wheel}_kmh"] = np.maximum(kmh + noise(tooth_noise) * (kmh > 0.0), 0.0)
    errors = {
        "engine_torque_gain_error": round(float(gain_error), 5),
        "yaw_rate_bias_rad_s": round(float(yaw_bias), 6),
    }
    return VehicleBus(start_time_ns=start_ns, rate_hz=MODEL_RATE_HZ, signals=signals), errors


def _conditions(
    spec: RoadRunSpec, model: dict[str, np.ndarray], errors: dict[str, float]
) -> dict[str, object]:
    return {
        "maneuver": spec.maneuver,
        "style": spec.style,
        "speed_m_s": round(float(np.mean(model["vx"])), 3),
        "pressure_kpa": {w: round(p, 1) for w, p in spec.pressure_kpa.items()},
        "duration_s": spec.duration_s,
        "model_rate_hz": MODEL_RATE_HZ,
        "wheel_speed_rate_hz": spec.wheel_speed_rate_hz,
        "description": spec.description,
        "deflations": [dataclasses.asdict(d) for d in spec.deflations],
        "surfaces": [dataclasses.asdict(p) for p in spec.surfaces],
        "radius_scale": spec.radius_scale,
        "boot_load_kg": spec.boot_load_kg,
        "sensor_errors": errors,
    }


def simulate_road_run(spec: RoadRunSpec, campaign: Campaign, run_index: int, seed: int) -> SimulatedRun:
    """Simulate ``spec`` (the ``run_index``-th run of ``campaign``) with the campaign ``seed``."""
    rng = np.random.default_rng([seed, run_index])
    vehicle = loaded_vehicle(campaign.vehicle, spec.boot_load_kg)
    commands = drive(spec.style, spec.duration_s, MODEL_RATE_HZ, rng, vehicle)
    t = commands.t_s
    pressure, loss = pressure_and_loss(spec, t)
    times = axle_times(t, commands.speed_m_s, vehicle.wheelbase_m)
    slope, mu_max = surface_tracks(spec, times)
    wheels = WheelConditions(pressure, slope, mu_max, {w: spec.radius_scale.get(w, 1.0) for w in WHEELS})
    model = drive_four_wheels(
        t, commands.speed_m_s, commands.lateral_acc_m_s2, wheels, vehicle, campaign.tire
    )
    angles = wheel_angles(t, model, rng)
    start_ns = start_time_ns(campaign, run_index)
    bus, errors = road_vehicle_bus(spec, model, angles, vehicle, campaign, rng, start_ns)
    steer_deg = np.degrees(model["delta"]) * vehicle.steering_ratio
    events = deflation_events(spec, t, loss, start_ns) + friction_events(spec, t, slope, times, start_ns)
    rates = {} if spec.wheel_speed_rate_hz == 100.0 else {"WheelSpeeds": spec.wheel_speed_rate_hz}
    return SimulatedRun(
        run_id=spec.run_id,
        formats=spec.formats,
        daq=None,
        vehicle=bus,
        clock_offsets_s={"can": 0.0, "nav": round(float(rng.uniform(-0.04, 0.04)), 6)},
        truth_revolutions=road_revolutions_table(start_ns, t, model, angles, pressure, campaign.tire),
        truth_signals=road_signals_table(start_ns, t, model, wheels, steer_deg),
        conditions=_conditions(spec, model, errors),
        can=CanSchedule(ROAD_MESSAGES, rates, CAN_JITTER_S, int(rng.integers(2**32))),
        truth_events=events_table(events),
    )
