"""Physical parameters of the simulated test car, its tires and its instrumentation.

Defaults describe the instrumented VW Jetta 2002 of seed 001 (195/65 R15 tires, two passengers
and the DAQ rack on board). A campaign may override any of them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

G = 9.80665  # standard gravity, m/s^2


@dataclass(frozen=True)
class VehicleParams:
    """Rigid-body and chassis parameters (ISO 8855 axes)."""

    name: str = "VW Jetta 2002"
    mass_kg: float = 1540.0  # curb 1340 kg + two passengers + instrumentation
    wheelbase_m: float = 2.51
    track_m: float = 1.51
    cg_to_front_m: float = 0.98  # 61 % of the weight on the front axle
    cg_height_m: float = 0.55
    yaw_inertia_kg_m2: float = 2310.0
    steering_ratio: float = 16.4  # steering-wheel angle / road-wheel angle
    roll_stiffness_front_share: float = 0.60
    roll_gradient_rad_per_m_s2: float = 0.0068  # about 3.8 deg of roll per g
    roll_time_constant_s: float = 0.09
    unsprung_mass_kg: float = 40.0  # per corner
    suspension_stiffness_n_m: float = 26000.0  # per corner, at the wheel
    suspension_damping_n_s_m: float = 2600.0
    drag_area_m2: float = 0.67  # Cd * A
    air_density_kg_m3: float = 1.2
    rolling_resistance_coeff: float = 0.012
    brake_front_share: float = 0.70
    brake_force_per_bar_n: float = 155.0  # total braking force per bar of line pressure
    gear_ratios: tuple[float, ...] = (3.78, 2.12, 1.36, 1.03, 0.84)
    final_drive_ratio: float = 3.94
    drivetrain_efficiency: float = 0.92
    idle_rpm: float = 800.0
    abs_nominal_radius_m: float = 0.3075  # radius the ABS ECU uses to report wheel speed
    driven_axle: str = "front"  # front | rear: the axle the engine drives
    engine_drag_torque_nm: float = 20.0  # engine braking torque with the throttle closed, N m
    toe_in_rad: dict[str, float] = field(
        default_factory=lambda: {"FL": 0.0017, "FR": 0.0017, "RL": 0.0026, "RR": 0.0026}
    )

    @property
    def cg_to_rear_m(self) -> float:
        return self.wheelbase_m - self.cg_to_front_m


@dataclass(frozen=True)
class TireParams:
    """A 195/65 R15 passenger tire: vertical stiffness, footprint, forces and liner dynamics."""

    size: str = "195/65 R15"
    section_width_mm: float = 195.0
    outer_diameter_mm: float = 634.5
    footprint_width_mm: float = 146.0
    nominal_radius_m: float = 0.316  # the radius_m declared in campaign.toml
    reference_pressure_kpa: float = 206.8  # 30 psi
    reference_load_n: float = 3800.0
    carcass_pressure_kpa: float = 30.0  # load carried by the carcass, as an equivalent pressure
    footprint_width_load_exponent: float = 0.3
    # magic formula, lateral
    friction_coeff: float = 0.85
    cornering_stiffness_per_load: float = 16.0  # C_alpha / Fz at the reference load, 1/rad
    cornering_pressure_sensitivity: float = 0.3
    lateral_shape_c: float = 1.3
    lateral_curvature_e: float = -0.5
    # magic formula, longitudinal
    slip_stiffness_per_load: float = 20.0  # C_s / Fz, per unit slip ratio
    longitudinal_shape_c: float = 1.65
    # inner-liner lateral deflection model y = a2 x^2 + a1 x + a0 (seed 001 eq. 12)
    bending_stiffness_n_m: float = 2700.0  # C_bend: a2 = -Fy / (2 C_bend)
    yaw_stiffness_n_m_rad: float = 12000.0  # c_yaw: a1 = Mz / c_yaw
    lateral_stiffness_n_m: float = 3.0e6  # c_lat: a0 = Fy / c_lat
    pneumatic_trail_share: float = 1.0 / 6.0  # pneumatic trail / contact length
    # circumferential (in-plane) modes: frequency ~ sqrt(P + P_c) * (1 + k_v V)
    mode_ratios: tuple[float, ...] = (1.0, 1.92, 2.86)
    mode_damping: tuple[float, ...] = (0.045, 0.05, 0.06)
    mode_gains: tuple[float, ...] = (1.0, 0.55, 0.3)
    first_mode_hz_at_reference: float = 42.0
    mode_pressure_offset_kpa: float = 60.0
    mode_speed_coeff_s_m: float = 0.004
    # wheel-speed torsional mode (seed 002), rotational vibration of the rim
    torsional_mode_hz_at_reference: float = 42.0


@dataclass(frozen=True)
class SensorParams:
    """In-tire accelerometer, encoder and DAQ properties."""

    daq_full_scale_v: float = 5.0
    daq_bits: int = 16
    accel_sensitivity_v_per_g: dict[str, dict[str, float]] = field(
        default_factory=lambda: {
            "FR": {"radial": 0.01021, "circ": 0.00994, "lat": 0.01008},
            "RL": {"radial": 0.00987, "circ": 0.01013, "lat": 0.00996},
        }
    )
    # +1 when the sensor axis points along the calibrated axis, -1 when it points the other way
    accel_axis_sign: dict[str, dict[str, int]] = field(
        default_factory=lambda: {
            "FR": {"radial": -1, "circ": 1, "lat": -1},
            "RL": {"radial": -1, "circ": 1, "lat": 1},
        }
    )
    misalignment_rad: float = 0.014  # radial -> lateral cross-axis leak of the mounted sensor
    # measuring range of the in-tire accelerometers, +/- g per wheel and axis: the sensor's own
    # output saturates there (a flat top at the range, its own noise included), before the cable's
    # mains pickup and the DAQ; None, or an axis left out: a range above every signal of the run
    accel_range_g: dict[str, dict[str, float]] | None = None
    encoder_full_scale_v: float = 5.0
    encoder_ppr: int = 512
    # sensor angle (from the bottom, in the rolling direction) at which the encoder resets, rad
    encoder_reset_sensor_angle_rad: dict[str, float] = field(default_factory=lambda: {"FR": 3.05, "RL": 3.30})
    encoder_noise_v: float = 0.002
    mains_hz: float = 60.0
    mains_share_of_noise: float = 0.3
    # SNR in the 2-200 Hz band at 10 mph straight running (seed 001 section 3.3.1), dB
    snr_db_10mph: dict[str, dict[str, float]] = field(
        default_factory=lambda: {
            "FR": {"radial": 25.40, "circ": 19.68, "lat": 8.58},
            "RL": {"radial": 24.88, "circ": 18.85, "lat": 12.77},
        }
    )
    msw_deg_per_v: float = 100.0
    msw_noise_v: float = 0.001
