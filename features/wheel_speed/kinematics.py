"""What the wheel speeds owe to the car's motion rather than to the tire radii.

Each wheel's angular speed is its centre's speed along its heading, times (1 + slip), over its
rolling radius. In a turn the outer wheels travel further and the front wheels on a wider arc
(kinematic cornering, no side slip at the rear axle); load moves to the outer and (braking) front
wheels and a loaded tire rolls on a smaller radius (the load-transfer compensation of seed 000
§2.1). Dividing these out leaves speeds that differ only by the radii and the slip.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from features.wheel_speed.grid import WHEELS
from features.wheel_speed.params import Vehicle

ROLL_SHARE_FRONT = 0.5  # share of the lateral load transfer taken by the front axle (unknown: half)


def lateral_position_m(wheel: str, vehicle: Vehicle) -> float:
    """y of the wheel centre, m (ISO 8855: + to the left)."""
    return vehicle.track_m / 2.0 if wheel[1] == "L" else -vehicle.track_m / 2.0


def path_factor(wheel: str, yaw_rate: np.ndarray, speed_m_s: np.ndarray, vehicle: Vehicle) -> np.ndarray:
    """The wheel centre's speed along its heading over the car's speed (1).

    Rear wheels: 1 - r y / v. Front wheels also move sideways at r L relative to the rear axle, so
    their speed is sqrt((1 - r y / v)^2 + (r L / v)^2).
    """
    v = np.maximum(speed_m_s, 1.0)
    along = 1.0 - yaw_rate * lateral_position_m(wheel, vehicle) / v
    if wheel[0] == "R":
        return along
    return np.sqrt(along**2 + (yaw_rate * vehicle.wheelbase_m / v) ** 2)


def load_transfer_n(wheel: str, ax: np.ndarray, ay: np.ndarray, vehicle: Vehicle) -> np.ndarray:
    """Change of the wheel's normal load from its static value, N: longitudinal transfer
    m ax h / (2 L) from the front to the rear under acceleration, lateral m ay h / T to the right
    wheels in a left turn (ay > 0), shared between the axles."""
    m, h = vehicle.mass_kg, vehicle.cg_height_m
    longitudinal = m * ax * h / (2.0 * vehicle.wheelbase_m)
    share = ROLL_SHARE_FRONT if wheel[0] == "F" else 1.0 - ROLL_SHARE_FRONT
    lateral = share * m * ay * h / vehicle.track_m
    return (-longitudinal if wheel[0] == "F" else longitudinal) + (-lateral if wheel[1] == "L" else lateral)


def compensated_speeds(
    omega: Mapping[str, np.ndarray],
    speed_m_s: np.ndarray,
    yaw_rate: np.ndarray,
    ax: np.ndarray,
    ay: np.ndarray,
    vehicle: Vehicle,
    radius_per_load_1_n: float,
) -> dict[str, np.ndarray]:
    """Wheel speeds (rad/s) with the path and the load transfer divided out: omega_i (1 - c dFz_i) /
    path_i, ``c`` the relative radius change per N of load. What remains differs between the wheels
    by their radii and (driven wheels) their slip."""
    return {
        w: omega[w]
        * (1.0 - radius_per_load_1_n * load_transfer_n(w, ax, ay, vehicle))
        / path_factor(w, yaw_rate, speed_m_s, vehicle)
        for w in WHEELS
    }


def driven_wheels(vehicle: Vehicle) -> tuple[str, ...]:
    """The wheels the engine drives."""
    if vehicle.driven_axle == "rear":
        return ("RL", "RR")
    if vehicle.driven_axle == "all":
        return WHEELS
    return ("FL", "FR")
