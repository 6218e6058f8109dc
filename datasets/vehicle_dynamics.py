"""Vehicle dynamics: a planar two-track model with load transfer and magic-formula tires.

The driver's speed is prescribed (the longitudinal forces follow from it); steering drives the
yaw and lateral states. Normal loads come from static weight, longitudinal and (roll-lagged)
lateral load transfer and the quarter-car road response of each corner, so Fz, Fx and Fy of every
wheel are mutually consistent. ISO 8855 axes: x forward, y left, z up.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datasets import tire as tire_model
from datasets.model import WHEELS
from datasets.params import G, TireParams, VehicleParams
from datasets.road import quarter_car_response

MIN_SLIP_SPEED_M_S = 3.0  # below this the slip-angle denominator is held, to keep the model regular
MOVING_SPEED_M_S = 0.05
INTEGRATION_STEP_S = 0.004


@dataclass(frozen=True)
class CornerInputs:
    """Per-wheel inputs: tire pressure (kPa) and road elevation under the wheel (m) on the time grid."""

    pressure_kpa: dict[str, float]
    road_elevation_m: dict[str, np.ndarray]


def wheel_positions(vehicle: VehicleParams) -> dict[str, tuple[float, float]]:
    """(x, y) of each wheel centre relative to the CG, m."""
    a, b, half = vehicle.cg_to_front_m, vehicle.cg_to_rear_m, vehicle.track_m / 2.0
    return {"FL": (a, half), "FR": (a, -half), "RL": (-b, half), "RR": (-b, -half)}


def static_loads_n(vehicle: VehicleParams) -> dict[str, float]:
    """Static normal load per wheel, N."""
    weight = vehicle.mass_kg * G
    front = weight * vehicle.cg_to_rear_m / vehicle.wheelbase_m / 2.0
    rear = weight * vehicle.cg_to_front_m / vehicle.wheelbase_m / 2.0
    return {"FL": front, "FR": front, "RL": rear, "RR": rear}


def gear_ratio(speed_m_s: np.ndarray, ratios: tuple[float, ...]) -> np.ndarray:
    """Gearbox ratio engaged at each speed (m/s): upshifts at 6.7, 11.2, 16.5 and 22 m/s."""
    shift_speeds = np.array([6.7, 11.2, 16.5, 22.0])  # upshift points, m/s
    return np.asarray(ratios)[np.searchsorted(shift_speeds, speed_m_s)]


def steady_state_steer_rad(
    lateral_acc_m_s2: float, speed_m_s: float, vehicle: VehicleParams, tire: TireParams, pressure_kpa: float
) -> float:
    """Road-wheel angle for a steady turn at ``lateral_acc_m_s2``: delta = ay (L / V^2 + K_us)."""
    loads = static_loads_n(vehicle)
    c_front = 2.0 * float(tire_model.cornering_stiffness_n_rad(loads["FL"], pressure_kpa, tire))
    c_rear = 2.0 * float(tire_model.cornering_stiffness_n_rad(loads["RL"], pressure_kpa, tire))
    length = vehicle.wheelbase_m
    understeer = vehicle.mass_kg / length * (vehicle.cg_to_rear_m / c_front - vehicle.cg_to_front_m / c_rear)
    return lateral_acc_m_s2 * (length / max(speed_m_s, 1.0) ** 2 + understeer)


def _longitudinal_demand(
    vx: np.ndarray, ax: np.ndarray, vehicle: VehicleParams
) -> tuple[np.ndarray, np.ndarray]:
    """Total wheel torque force (N, at the contact patches) and aero drag (N) for the speed profile."""
    moving = vx > MOVING_SPEED_M_S
    drag = 0.5 * vehicle.air_density_kg_m3 * vehicle.drag_area_m2 * vx**2
    rolling = vehicle.rolling_resistance_coeff * vehicle.mass_kg * G * moving
    return vehicle.mass_kg * ax + drag + rolling, drag


class _WheelForceModel:
    """Normal, longitudinal and lateral force of every wheel for given vehicle states."""

    def __init__(self, vehicle: VehicleParams, tire: TireParams, pressure_kpa: dict[str, float]) -> None:
        self.vehicle = vehicle
        self.tire = tire
        self.pressure = pressure_kpa
        self.positions = wheel_positions(vehicle)
        self.static = static_loads_n(vehicle)
        toe = vehicle.toe_in_rad
        # toe-in: left wheels point right (-), right wheels point left (+)
        self.toe_angle = {w: (-toe[w] if w.endswith("L") else toe[w]) for w in WHEELS}

    def evaluate(
        self,
        vx: np.ndarray,
        vy: np.ndarray,
        yaw_rate: np.ndarray,
        delta: np.ndarray,
        ax: np.ndarray,
        ay_lagged: np.ndarray,
        wheel_torque_force: np.ndarray,
        road_force: dict[str, np.ndarray],
    ) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        """Forces for arrays of states (all the same shape).

        Returns the lateral specific force ay (m/s^2), the yaw moment (N m) and per wheel
        ``fz_<W>``, ``fx_<W>``, ``fy_<W>`` (N, contact-patch forces in the wheel frame) and
        ``slip_angle_<W>`` (rad).
        """
        veh = self.vehicle
        m, h = veh.mass_kg, veh.cg_height_m
        frr = veh.rolling_resistance_coeff
        moving = vx > MOVING_SPEED_M_S
        long_transfer = m * ax * h / veh.wheelbase_m / 2.0
        traction = wheel_torque_force >= 0.0
        total_fy = np.zeros_like(vx)
        yaw_moment = np.zeros_like(vx)
        per_wheel: dict[str, np.ndarray] = {}
        for wheel in WHEELS:
            x_w, y_w = self.positions[wheel]
            front = wheel[0] == "F"
            share = veh.roll_stiffness_front_share if front else 1.0 - veh.roll_stiffness_front_share
            side = 1.0 if wheel[1] == "R" else -1.0
            fz = (
                self.static[wheel]
                + (-long_transfer if front else long_transfer)
                + side * share * m * ay_lagged * h / veh.track_m
                + road_force[wheel]
            )
            fz = np.maximum(fz, 0.0)
            steer = (delta if front else 0.0) + self.toe_angle[wheel]
            v_wx = vx - yaw_rate * y_w
            v_wy = vy + yaw_rate * x_w
            along = v_wx * np.cos(steer) + v_wy * np.sin(steer)
            across = -v_wx * np.sin(steer) + v_wy * np.cos(steer)
            alpha = np.where(moving, np.arctan2(across, np.maximum(along, MIN_SLIP_SPEED_M_S)), 0.0)
            fy = np.where(moving, tire_model.lateral_force_n(alpha, fz, self.pressure[wheel], self.tire), 0.0)
            # front-wheel drive; braking split by the brake balance; each wheel rolls against frr * Fz
            brake_share = veh.brake_front_share if front else 1.0 - veh.brake_front_share
            axle_share = np.where(traction, 1.0 if front else 0.0, brake_share)
            fx = np.where(moving, 0.5 * axle_share * wheel_torque_force - frr * fz, 0.0)
            fy_body = fx * np.sin(steer) + fy * np.cos(steer)
            fx_body = fx * np.cos(steer) - fy * np.sin(steer)
            total_fy = total_fy + fy_body
            yaw_moment = yaw_moment + x_w * fy_body - y_w * fx_body
            per_wheel[f"fz_{wheel}"] = fz
            per_wheel[f"fx_{wheel}"] = fx
            per_wheel[f"fy_{wheel}"] = fy
            per_wheel[f"slip_angle_{wheel}"] = alpha
        return total_fy / m, yaw_moment, per_wheel


def simulate_vehicle(
    t_s: np.ndarray,
    speed_m_s: np.ndarray,
    road_angle_rad: np.ndarray,
    corners: CornerInputs,
    vehicle: VehicleParams,
    tire: TireParams,
) -> dict[str, np.ndarray]:
    """Integrate the vehicle over the time grid ``t_s`` (uniform, s).

    Args:
        speed_m_s: longitudinal speed of the CG, m/s (prescribed).
        road_angle_rad: road-wheel steering angle of the front wheels, rad (+ = left).

    Returns:
        arrays on ``t_s``: ``vx``, ``vy``, ``yaw_rate``, ``ax``, ``ay`` (specific forces, m/s^2),
        ``roll``, ``pitch`` (rad), and per wheel ``fz_<W>``, ``fx_<W>``, ``fy_<W>`` (N),
        ``slip_angle_<W>`` (rad), ``slip_ratio_<W>``, ``omega_<W>`` (rad/s),
        ``radius_eff_<W>`` (m), ``road_acc_<W>`` (unsprung vertical acceleration, m/s^2),
        ``sprung_acc`` (m/s^2), ``drive_force``, ``brake_force`` (N).
    """
    dt = float(t_s[1] - t_s[0])
    n = len(t_s)
    vx = np.asarray(speed_m_s, dtype=float)
    ax_long = np.gradient(vx, dt)
    wheel_torque_force, _ = _longitudinal_demand(vx, ax_long, vehicle)
    drive_force = np.maximum(wheel_torque_force, 0.0)
    brake_force = np.minimum(wheel_torque_force, 0.0)

    positions = wheel_positions(vehicle)
    static = static_loads_n(vehicle)

    road: dict[str, dict[str, np.ndarray]] = {}
    for wheel in WHEELS:
        kt = float(tire_model.vertical_stiffness_n_m(corners.pressure_kpa[wheel], tire))
        road[wheel] = quarter_car_response(
            corners.road_elevation_m[wheel],
            dt,
            sprung_mass_kg=static[wheel] / G - vehicle.unsprung_mass_kg,
            unsprung_mass_kg=vehicle.unsprung_mass_kg,
            suspension_stiffness_n_m=vehicle.suspension_stiffness_n_m,
            suspension_damping_n_s_m=vehicle.suspension_damping_n_s_m,
            tire_stiffness_n_m=kt,
        )
    sprung_acc = np.mean([road[w]["sprung_acc_m_s2"] for w in WHEELS], axis=0)

    forces = _WheelForceModel(vehicle, tire, corners.pressure_kpa)
    zero_road = {w: np.zeros(1) for w in WHEELS}

    # The yaw / lateral states are slow (below 5 Hz): integrate them on a coarser grid, then
    # evaluate every wheel force on the full grid with the interpolated states and the road loads.
    step = max(1, round(INTEGRATION_STEP_S / dt))
    coarse = np.arange(0, n, step)
    h_step = dt * step
    tau = vehicle.roll_time_constant_s
    states = np.zeros((len(coarse), 3))  # vy, yaw rate, roll-lagged ay
    vy = yaw_rate = ay_lagged = 0.0
    for k, i in enumerate(coarse):
        states[k] = vy, yaw_rate, ay_lagged
        v = float(vx[i])
        if v <= MOVING_SPEED_M_S:
            vy = yaw_rate = 0.0
            ay_lagged -= h_step / tau * ay_lagged
            continue
        ay, yaw_moment, _ = forces.evaluate(
            vx[i : i + 1],
            np.array([vy]),
            np.array([yaw_rate]),
            road_angle_rad[i : i + 1],
            ax_long[i : i + 1],
            np.array([ay_lagged]),
            wheel_torque_force[i : i + 1],
            zero_road,
        )
        vy += h_step * (float(ay[0]) - v * yaw_rate)
        yaw_rate += h_step * float(yaw_moment[0]) / vehicle.yaw_inertia_kg_m2
        ay_lagged += h_step / tau * (float(ay[0]) - ay_lagged)

    t_coarse = t_s[coarse]
    vy_full = np.interp(t_s, t_coarse, states[:, 0])
    yaw_full = np.interp(t_s, t_coarse, states[:, 1])
    lag_full = np.interp(t_s, t_coarse, states[:, 2])
    road_force = {w: road[w]["tire_force_n"] for w in WHEELS}
    ay_full, _, per_wheel = forces.evaluate(
        vx, vy_full, yaw_full, road_angle_rad, ax_long, lag_full, wheel_torque_force, road_force
    )
    out: dict[str, np.ndarray] = {"vy": vy_full, "yaw_rate": yaw_full, "ay": ay_full}
    out.update(per_wheel)
    lat_lagged = lag_full

    for wheel in WHEELS:
        y_w = positions[wheel][1]
        fz = out[f"fz_{wheel}"]
        fx = out[f"fx_{wheel}"]
        slip = tire_model.slip_ratio_for_force(fx, fz, tire)
        radius = tire_model.effective_rolling_radius_m(fz, corners.pressure_kpa[wheel], tire)
        along = vx - out["yaw_rate"] * y_w
        omega = np.where(vx > MOVING_SPEED_M_S, np.maximum(along, 0.0) * (1.0 + slip) / radius, 0.0)
        out[f"slip_ratio_{wheel}"] = np.where(vx > MOVING_SPEED_M_S, slip, 0.0)
        out[f"omega_{wheel}"] = omega
        out[f"radius_eff_{wheel}"] = radius
        out[f"road_acc_{wheel}"] = road[wheel]["unsprung_acc_m_s2"]

    out["vx"] = vx
    out["ax"] = ax_long - out["vy"] * out["yaw_rate"]
    out["roll"] = vehicle.roll_gradient_rad_per_m_s2 * lat_lagged
    out["pitch"] = -0.0035 * ax_long  # about 2 deg of pitch per g, nose down under braking
    out["sprung_acc"] = sprung_acc
    out["drive_force"] = drive_force
    out["brake_force"] = brake_force
    return out
