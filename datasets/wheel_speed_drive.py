"""A quasi-steady four-wheel model of road driving: what the wheel-speed sensors of a car see.

Vectorised over a uniform time grid (100 Hz in the road runs); no state is integrated, every instant
is the steady state of the driver's commands (speed v, lateral acceleration ay = v^2 kappa):

- yaw rate r = ay / v, longitudinal acceleration ax = dv/dt;
- normal loads Fz per wheel: static weight (:func:`~datasets.vehicle_dynamics.static_loads_n`),
  longitudinal transfer m ax h / L and lateral transfer m ay h / t shared between the axles by
  ``roll_stiffness_front_share``;
- axle lateral forces from the steady bicycle model with the yaw inertia (front m ay b / L + Iz r'/L,
  rear m ay a / L - Iz r'/L), shared within an axle in proportion to Fz; the rear slip angle is the
  rear force over the rear cornering stiffness (linear), which gives the side-slip velocity vy at
  the CG; the road-wheel angle follows from the front slip angle the same way;
- the longitudinal demand m ax + drag + rolling resistance (+ the front lateral force's component
  against the motion) goes to the driven axle through the engine (down to the engine-braking force
  with the throttle closed), the rest of a braking demand to the brakes, shared by
  ``brake_front_share`` or, when more, the dynamic front load share (electronic brake-force
  distribution); each wheel rolls against ``rolling_resistance_coeff`` Fz;
- per wheel the normalised force mu = Fx / Fz gives the slip ratio on the wheel's surface
  (:func:`~datasets.road_friction.slip_for_mu`, s = mu / k in the linear range), the effective
  rolling radius r = :func:`~datasets.tire.effective_rolling_radius_m` (Fz, p) times a fixed scale
  (a spare wheel of another size), and the angular speed omega = v_along (1 + s) / r, v_along the
  wheel-centre velocity along the wheel's heading (front wheels steered).

Radius sensitivity of this tire model (195/65 R15 at 206.8 kPa): a 15 % pressure loss lowers the
effective rolling radius by 1.07 mm = 0.34 % at the static front load (4600 N) and by 0.68 mm =
0.22 % at the static rear load (2950 N); 20 %: 0.48 % / 0.31 %, 30 %: 0.80 % / 0.51 %. The deflated
wheel turns faster by as much. A 5 m/s^2 turn moves about 1700 N on each front wheel, a radius
change of about 0.9 %: the load-transfer effect an indirect TPMS must compensate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datasets import tire as tire_model
from datasets.errors import DatasetError
from datasets.model import WHEELS
from datasets.params import TireParams, VehicleParams
from datasets.road_friction import slip_for_mu
from datasets.vehicle_dynamics import gear_ratio, static_loads_n, wheel_positions

MOVING_SPEED_M_S = 0.05
MIN_SLIP_SPEED_M_S = 1.0  # below this the slip-angle denominators are held, to keep the model regular


@dataclass(frozen=True)
class WheelConditions:
    """Per-wheel conditions on the time grid: pressure (kPa), the surface's slip slope k and friction
    limit mu_max (1), and a fixed factor on the rolling radius (1: the car's own tire)."""

    pressure_kpa: dict[str, np.ndarray]
    slip_slope: dict[str, np.ndarray]
    mu_max: dict[str, np.ndarray]
    radius_scale: dict[str, float]


def normal_loads_n(ax: np.ndarray, ay: np.ndarray, vehicle: VehicleParams) -> dict[str, np.ndarray]:
    """Fz per wheel, N, with longitudinal (``ax``) and lateral (``ay``, m/s^2) load transfer."""
    m, h = vehicle.mass_kg, vehicle.cg_height_m
    static = static_loads_n(vehicle)
    long_transfer = m * ax * h / vehicle.wheelbase_m / 2.0
    loads = {}
    for wheel in WHEELS:
        front = wheel[0] == "F"
        share = vehicle.roll_stiffness_front_share if front else 1.0 - vehicle.roll_stiffness_front_share
        side = 1.0 if wheel[1] == "R" else -1.0  # a left turn (ay > 0) loads the right wheels
        lateral = side * share * m * ay * h / vehicle.track_m
        loads[wheel] = np.maximum(static[wheel] + (-long_transfer if front else long_transfer) + lateral, 0.0)
    return loads


def axle_lateral_forces_n(
    ay: np.ndarray, yaw_acc: np.ndarray, vehicle: VehicleParams
) -> tuple[np.ndarray, np.ndarray]:
    """(front, rear) axle lateral force, N (+ = left), for ``ay`` (m/s^2) and yaw acceleration (rad/s^2)."""
    a, b, length = vehicle.cg_to_front_m, vehicle.cg_to_rear_m, vehicle.wheelbase_m
    m, iz = vehicle.mass_kg, vehicle.yaw_inertia_kg_m2
    return (m * ay * b + iz * yaw_acc) / length, (m * ay * a - iz * yaw_acc) / length


def _axle_stiffness(wheels: tuple[str, str], fz: dict, pressure: dict, tire: TireParams) -> np.ndarray:
    return sum(tire_model.cornering_stiffness_n_rad(fz[w], pressure[w], tire) for w in wheels)


def _longitudinal_split(
    demand: np.ndarray, fz: dict[str, np.ndarray], ratio: np.ndarray, vehicle: VehicleParams, tire: TireParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(engine force, brake force, brake front share): the demand (N) through the engine down to its
    drag, the rest to the brakes shared by the larger of the brake balance and the front load share."""
    engine_drag = (
        vehicle.engine_drag_torque_nm * ratio * vehicle.drivetrain_efficiency / tire.nominal_radius_m
    )
    engine = np.maximum(demand, -engine_drag)
    brake = demand - engine
    front_load = (fz["FL"] + fz["FR"]) / np.maximum(sum(fz.values()), 1.0)
    return engine, brake, np.maximum(vehicle.brake_front_share, front_load)


def drive_four_wheels(
    t_s: np.ndarray,
    speed_m_s: np.ndarray,
    lateral_acc_m_s2: np.ndarray,
    wheels: WheelConditions,
    vehicle: VehicleParams,
    tire: TireParams,
) -> dict[str, np.ndarray]:
    """The quasi-steady model over the grid ``t_s`` (uniform, s).

    Returns arrays on ``t_s``: ``vx``, ``vy`` (m/s), ``yaw_rate`` (rad/s), ``ax``, ``ay`` (specific
    forces, m/s^2), ``delta`` (road-wheel angle, rad, + = left), ``engine_force``, ``brake_force``
    (N at the contact patches; engine braking < 0, brakes <= 0), ``gear_ratio`` (gearbox times final
    drive), and per wheel ``fz_<W>``, ``fx_<W>``, ``fy_<W>`` (N), ``mu_<W>``, ``slip_ratio_<W>`` (1),
    ``slip_angle_<W>`` (rad), ``radius_<W>`` (m), ``omega_<W>`` (rad/s).
    """
    if vehicle.driven_axle not in ("front", "rear"):
        raise DatasetError(
            f"driven_axle {vehicle.driven_axle!r}: the road model drives the front or the rear axle"
        )
    dt = float(t_s[1] - t_s[0])
    vx = np.asarray(speed_m_s, dtype=float)
    moving = vx > MOVING_SPEED_M_S
    v_eff = np.maximum(vx, MIN_SLIP_SPEED_M_S)
    ax = np.gradient(vx, dt)
    ay = np.asarray(lateral_acc_m_s2, dtype=float)
    yaw_rate = np.where(moving, ay / v_eff, 0.0)
    yaw_acc = np.gradient(yaw_rate, dt)
    fz = normal_loads_n(ax, ay, vehicle)
    front_fy, rear_fy = axle_lateral_forces_n(ay, yaw_acc, vehicle)
    pressure = wheels.pressure_kpa
    alpha_front = -front_fy / _axle_stiffness(("FL", "FR"), fz, pressure, tire)
    alpha_rear = -rear_fy / _axle_stiffness(("RL", "RR"), fz, pressure, tire)
    vy = np.where(moving, vx * np.tan(alpha_rear) + yaw_rate * vehicle.cg_to_rear_m, 0.0)
    delta = np.where(moving, np.arctan((vy + yaw_rate * vehicle.cg_to_front_m) / v_eff) - alpha_front, 0.0)

    drag = 0.5 * vehicle.air_density_kg_m3 * vehicle.drag_area_m2 * vx**2
    rolling = vehicle.rolling_resistance_coeff * sum(fz.values())
    demand = vehicle.mass_kg * ax + drag + rolling + front_fy * np.sin(delta)
    ratio = gear_ratio(vx, vehicle.gear_ratios) * vehicle.final_drive_ratio
    engine, brake, brake_front = _longitudinal_split(demand, fz, ratio, vehicle, tire)
    engine, brake = np.where(moving, engine, 0.0), np.where(moving, brake, 0.0)

    out: dict[str, np.ndarray] = {
        "vx": vx,
        "vy": vy,
        "yaw_rate": yaw_rate,
        "ax": ax - vy * yaw_rate,
        "ay": ay,
        "delta": delta,
        "engine_force": engine,
        "brake_force": brake,
        "gear_ratio": ratio,
    }
    positions = wheel_positions(vehicle)
    driven = vehicle.driven_axle[0].upper()
    for wheel in WHEELS:
        front = wheel[0] == "F"
        axle_fz = fz["FL"] + fz["FR"] if front else fz["RL"] + fz["RR"]
        share = fz[wheel] / np.maximum(axle_fz, 1.0)
        brake_share = brake_front if front else 1.0 - brake_front
        traction = engine if wheel[0] == driven else 0.0
        fx = np.where(
            moving, 0.5 * (traction + brake_share * brake) - vehicle.rolling_resistance_coeff * fz[wheel], 0.0
        )
        mu = fx / np.maximum(fz[wheel], 1.0)
        slip = np.where(
            moving,
            slip_for_mu(mu, wheels.slip_slope[wheel], wheels.mu_max[wheel], tire.longitudinal_shape_c),
            0.0,
        )
        radius = (
            tire_model.effective_rolling_radius_m(fz[wheel], pressure[wheel], tire)
            * wheels.radius_scale[wheel]
        )
        x_w, y_w = positions[wheel]
        heading = delta if front else 0.0
        v_wx, v_wy = vx - yaw_rate * y_w, vy + yaw_rate * x_w
        along = v_wx * np.cos(heading) + v_wy * np.sin(heading)
        across = -v_wx * np.sin(heading) + v_wy * np.cos(heading)
        out[f"fz_{wheel}"] = fz[wheel]
        out[f"fx_{wheel}"] = fx
        out[f"fy_{wheel}"] = share * (front_fy if front else rear_fy)
        out[f"mu_{wheel}"] = mu
        out[f"slip_ratio_{wheel}"] = slip
        out[f"slip_angle_{wheel}"] = np.where(
            moving, np.arctan2(across, np.maximum(along, MIN_SLIP_SPEED_M_S)), 0.0
        )
        out[f"radius_{wheel}"] = radius
        out[f"omega_{wheel}"] = np.where(moving, np.maximum(along, 0.0) * (1.0 + slip) / radius, 0.0)
    return out
