"""Tire physics: vertical stiffness, rolling radius, footprint, forces and liner modes.

All functions are vectorised over numpy arrays. Units: N, m, kPa, rad, Hz.
"""

from __future__ import annotations

import numpy as np

from datasets.params import G, TireParams


def vertical_stiffness_n_m(pressure_kpa: np.ndarray | float, tire: TireParams) -> np.ndarray:
    """Radial stiffness of the tire, N/m.

    Rhyne's relation as used in seed 000: Kz = 0.00028 * P * sqrt(W * OD) + 3.45, with P in kPa,
    W the footprint width and OD the outer diameter in mm, Kz in kg/mm.
    """
    kz_kg_mm = (
        0.00028
        * np.asarray(pressure_kpa, dtype=float)
        * np.sqrt(tire.footprint_width_mm * tire.outer_diameter_mm)
        + 3.45
    )
    return kz_kg_mm * G * 1000.0


def deflection_m(fz_n: np.ndarray, pressure_kpa: np.ndarray | float, tire: TireParams) -> np.ndarray:
    """Static radial deflection of the tire under load ``fz_n``, m."""
    return np.maximum(fz_n, 0.0) / vertical_stiffness_n_m(pressure_kpa, tire)


def effective_rolling_radius_m(
    fz_n: np.ndarray, pressure_kpa: np.ndarray | float, tire: TireParams
) -> np.ndarray:
    """Effective rolling radius, m: unloaded radius minus a third of the deflection.

    A radial tire rolls as if its radius were between the loaded and the unloaded one; the
    one-third rule is the usual first-order approximation. A 25 % pressure loss lowers it by about
    1.5 mm, the 0.5 % wheel-speed rise that indirect TPMS detect (seed 000).
    """
    unloaded = tire.outer_diameter_mm / 2000.0
    return unloaded - deflection_m(fz_n, pressure_kpa, tire) / 3.0


def contact_length_m(fz_n: np.ndarray, pressure_kpa: np.ndarray | float, tire: TireParams) -> np.ndarray:
    """Contact-patch length, m, from a membrane balance.

    The load is carried by the inflation pressure plus a carcass share acting over the footprint,
    Fz = (P + P_c) * b * L, with the footprint width b growing slowly with load
    (b = b0 * (Fz/Fz0)^k). This gives L ~ Fz^(1-k) / (P + P_c): longer under load, shorter at higher
    pressure, and a contact angle L/R of 20-25 deg at the reference load (seed 001 section 4.2).
    """
    fz = np.maximum(np.asarray(fz_n, dtype=float), 1.0)
    width_m = (tire.footprint_width_mm / 1000.0) * (fz / tire.reference_load_n) ** (
        tire.footprint_width_load_exponent
    )
    return fz / ((np.asarray(pressure_kpa) + tire.carcass_pressure_kpa) * 1000.0 * width_m)


def cornering_stiffness_n_rad(
    fz_n: np.ndarray, pressure_kpa: np.ndarray | float, tire: TireParams
) -> np.ndarray:
    """Cornering stiffness C_alpha, N/rad, load-degressive and rising with pressure."""
    fz0 = tire.reference_load_n
    # equals cornering_stiffness_per_load * Fz0 at Fz = Fz0, peaks at twice the reference load
    load_shape = (
        fz0 * np.sin(2.0 * np.arctan(np.maximum(fz_n, 0.0) / (2.0 * fz0))) / np.sin(2.0 * np.arctan(0.5))
    )
    pressure_factor = 1.0 + tire.cornering_pressure_sensitivity * (
        np.asarray(pressure_kpa) / tire.reference_pressure_kpa - 1.0
    )
    return tire.cornering_stiffness_per_load * load_shape * pressure_factor


def lateral_force_n(
    slip_angle_rad: np.ndarray, fz_n: np.ndarray, pressure_kpa: np.ndarray | float, tire: TireParams
) -> np.ndarray:
    """Lateral force, N (ISO 8855: positive to the left), magic formula with Fy = -C_alpha * alpha
    for small slip angles (slip angle from the wheel's x axis to its velocity)."""
    c = tire.lateral_shape_c
    d = tire.friction_coeff * np.maximum(fz_n, 0.0)
    b = cornering_stiffness_n_rad(fz_n, pressure_kpa, tire) / np.maximum(c * d, 1e-9)
    e = tire.lateral_curvature_e
    ba = b * slip_angle_rad
    return -d * np.sin(c * np.arctan(ba - e * (ba - np.arctan(ba))))


def slip_ratio_for_force(fx_n: np.ndarray, fz_n: np.ndarray, tire: TireParams) -> np.ndarray:
    """Longitudinal slip ratio s = R*omega/V - 1 that produces ``fx_n`` (inverse magic formula,
    Fx = D sin(C atan(B s))), clipped at the friction limit."""
    c = tire.longitudinal_shape_c
    d = tire.friction_coeff * np.maximum(fz_n, 1.0)
    b = tire.slip_stiffness_per_load * np.maximum(fz_n, 1.0) / (c * d)
    ratio = np.clip(fx_n / d, -0.98, 0.98)
    return np.tan(np.arcsin(ratio) / c) / b


def mode_frequencies_hz(
    pressure_kpa: np.ndarray | float, speed_m_s: np.ndarray | float, tire: TireParams
) -> np.ndarray:
    """Circumferential (in-plane) liner mode frequencies, Hz, shape (n_modes, ...).

    Ring-on-elastic-foundation scaling: the tension stiffness grows with inflation pressure, so the
    frequency goes with sqrt(P + P_c); rotation stiffens the ring and shifts every mode up with speed
    (seed 001 section 3.7).
    """
    p = np.asarray(pressure_kpa, dtype=float)
    v = np.asarray(speed_m_s, dtype=float)
    pressure_factor = np.sqrt(
        (p + tire.mode_pressure_offset_kpa) / (tire.reference_pressure_kpa + tire.mode_pressure_offset_kpa)
    )
    base = tire.first_mode_hz_at_reference * pressure_factor * (1.0 + tire.mode_speed_coeff_s_m * v)
    return np.stack([ratio * base for ratio in tire.mode_ratios])


def torsional_mode_hz(pressure_kpa: np.ndarray | float, tire: TireParams) -> np.ndarray:
    """Rim torsional resonance seen in the wheel speed, Hz: falls with pressure (seed 002)."""
    stiffness = vertical_stiffness_n_m(pressure_kpa, tire) / vertical_stiffness_n_m(
        tire.reference_pressure_kpa, tire
    )
    return tire.torsional_mode_hz_at_reference * np.sqrt(stiffness)
