"""Signals of the tri-axial accelerometer on the inner liner, in the rotating frame.

Geometry: the sensor angle theta is measured from the bottom of the wheel in the rolling
direction (theta = 2 pi m at the centre of the m-th contact). Arc position relative to the patch
centre is s = R * wrap(theta); the leading edge is at s = -L/2, the trailing edge at +L/2.
Axes after calibration (CONTRACT.md): radial positive toward the wheel centre, circumferential
positive in the direction the liner moves, lateral positive to the vehicle's left.

Specific force of a point of the liner outside the patch: radial omega^2 R plus the wheel-centre
specific force (g + vertical acceleration, vehicle ax) projected onto the rotating axes; inside the
patch the liner runs flat, so the centripetal term vanishes, with sharp radial peaks just outside
both edges (bulging liner) and circumferential peaks of opposite sign at the edges.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

from datasets.params import G, TireParams


@dataclass(frozen=True)
class PatchShape:
    """Shape of the contact signature, as fractions of the contact length."""

    radial_edge_width: float = 0.07  # tanh width of the radial drop at each edge
    radial_depth: float = 0.98  # share of omega^2 R lost inside the patch
    radial_peak_width: float = 0.065
    radial_peak_offset: float = 0.22  # peak centre outside the edge
    radial_peak_amplitude: float = 0.45  # x omega^2 R, free rolling
    radial_peak_fx_gain: float = 1.2  # relative peak change per unit Fx/Fz
    circ_peak_width: float = 0.07
    circ_peak_amplitude: float = 0.35  # x omega^2 R
    lateral_edge_width: float = 0.12
    mode_excitation_width: float = 0.05


def wrap_angle(theta: np.ndarray) -> np.ndarray:
    """Wrap angles to [-pi, pi)."""
    return (theta + np.pi) % (2.0 * np.pi) - np.pi


def _box(s: np.ndarray, half_length: np.ndarray, width: np.ndarray) -> tuple[np.ndarray, ...]:
    """Smooth box 1 inside |s| < half_length with tanh edges, and its first two derivatives in s."""
    u1 = (s + half_length) / width
    u2 = (s - half_length) / width
    t1, t2 = np.tanh(u1), np.tanh(u2)
    sech1, sech2 = 1.0 - t1**2, 1.0 - t2**2
    box = 0.5 * (t1 - t2)
    d1 = 0.5 / width * (sech1 - sech2)
    d2 = 0.5 / width**2 * (-2.0 * t1 * sech1 + 2.0 * t2 * sech2)
    return box, d1, d2


def _gauss(u: np.ndarray) -> np.ndarray:
    return np.exp(-0.5 * u * u)


def liner_accelerations(
    theta_rad: np.ndarray,
    omega_rad_s: np.ndarray,
    omega_dot_rad_s2: np.ndarray,
    contact_length_m: np.ndarray,
    fz_n: np.ndarray,
    fx_n: np.ndarray,
    fy_n: np.ndarray,
    vehicle_ax_m_s2: np.ndarray,
    vehicle_ay_m_s2: np.ndarray,
    wheel_vertical_acc_m_s2: np.ndarray,
    radius_m: float,
    tire: TireParams,
    shape: PatchShape = PatchShape(),
) -> dict[str, np.ndarray]:
    """Noise-free radial, circumferential and lateral liner accelerations, m/s^2.

    All arrays share one time base. ``theta_rad`` is the unwrapped sensor angle, ``radius_m`` the
    declared wheel radius (the contact angle is L / R).
    """
    s = radius_m * wrap_angle(theta_rad)
    half = 0.5 * contact_length_m
    centripetal = omega_rad_s**2 * radius_m
    cos_t, sin_t = np.cos(theta_rad), np.sin(theta_rad)
    vertical = G + wheel_vertical_acc_m_s2
    load = np.maximum(fz_n, 1.0)

    box_r, _, _ = _box(s, half, shape.radial_edge_width * contact_length_m)
    peak_w = shape.radial_peak_width * contact_length_m
    peak_off = shape.radial_peak_offset * contact_length_m
    asym = np.clip(shape.radial_peak_fx_gain * fx_n / load, -0.9, 0.9)
    lead_peak = shape.radial_peak_amplitude * (1.0 + asym) * _gauss((s + half + peak_off) / peak_w)
    trail_peak = shape.radial_peak_amplitude * (1.0 - asym) * _gauss((s - half - peak_off) / peak_w)
    radial = (
        centripetal * (1.0 - shape.radial_depth * box_r + lead_peak + trail_peak)
        + vertical * cos_t
        + vehicle_ax_m_s2 * sin_t
    )

    circ_w = shape.circ_peak_width * contact_length_m
    circ = (
        shape.circ_peak_amplitude * centripetal * (_gauss((s + half) / circ_w) - _gauss((s - half) / circ_w))
        + radius_m * omega_dot_rad_s2
        - vehicle_ax_m_s2 * cos_t
        + vertical * sin_t
    )

    # lateral deflection of the liner y = (a2 s^2 + a1 s + a0) * box(s)  (seed 001 eq. 12)
    a2 = -fy_n / (2.0 * tire.bending_stiffness_n_m)
    aligning_moment = -tire.pneumatic_trail_share * contact_length_m * fy_n
    a1 = aligning_moment / tire.yaw_stiffness_n_m_rad
    a0 = fy_n / tire.lateral_stiffness_n_m
    box_l, d1, d2 = _box(s, half, shape.lateral_edge_width * contact_length_m)
    poly = a2 * s * s + a1 * s + a0
    poly_d1 = 2.0 * a2 * s + a1
    curvature = 2.0 * a2 * box_l + 2.0 * poly_d1 * d1 + poly * d2
    liner_speed = omega_rad_s * radius_m
    lateral = liner_speed**2 * curvature + vehicle_ay_m_s2
    return {"radial": radial, "circ": circ, "lat": lateral}


def patch_entry_pulses(
    theta_rad: np.ndarray,
    omega_rad_s: np.ndarray,
    contact_length_m: np.ndarray,
    radius_m: float,
    shape: PatchShape = PatchShape(),
) -> np.ndarray:
    """Impact excitation of the liner modes: a pulse at every leading edge, scaled by omega^2 R."""
    s = radius_m * wrap_angle(theta_rad)
    width = shape.mode_excitation_width * contact_length_m
    return omega_rad_s**2 * radius_m * _gauss((s + 0.5 * contact_length_m) / width)


def resonator_response(
    excitation: np.ndarray,
    frequency_hz: np.ndarray,
    damping_ratio: float,
    sample_rate_hz: float,
    block_s: float = 0.05,
) -> np.ndarray:
    """Response of a band-pass resonator (unit gain at resonance) whose frequency varies slowly.

    The filter is discretised with the bilinear transform (pre-warped) once per block of
    ``block_s`` seconds, carrying the filter state from block to block.
    """
    out = np.empty_like(excitation)
    block = max(1, round(block_s * sample_rate_hz))
    state = np.zeros(2)
    k = 2.0 * sample_rate_hz
    for start in range(0, len(excitation), block):
        stop = min(start + block, len(excitation))
        f = float(np.mean(frequency_hz[start:stop]))
        w = k * np.tan(np.pi * min(f, 0.45 * sample_rate_hz) / sample_rate_hz)
        bw = 2.0 * damping_ratio * w
        a0 = k * k + bw * k + w * w
        b = np.array([bw * k, 0.0, -bw * k]) / a0
        a = np.array([1.0, 2.0 * (w * w - k * k) / a0, (k * k - bw * k + w * w) / a0])
        out[start:stop], state = signal.lfilter(b, a, excitation[start:stop], zi=state)
    return out


def liner_modes(
    excitation: np.ndarray,
    mode_frequencies_hz: np.ndarray,
    tire: TireParams,
    sample_rate_hz: float,
) -> np.ndarray:
    """Sum of the circumferential liner modes driven by ``excitation`` (m/s^2).

    ``mode_frequencies_hz`` has shape (n_modes, n_samples).
    """
    total = np.zeros_like(excitation)
    for freq, damping, gain in zip(mode_frequencies_hz, tire.mode_damping, tire.mode_gains, strict=True):
        total += gain * resonator_response(excitation, freq, damping, sample_rate_hz)
    return total


def sawtooth_encoder_v(theta_rad: np.ndarray, reset_angle_rad: float, full_scale_v: float) -> np.ndarray:
    """Revolution-mode encoder output: 0..full scale, linear in angle, reset once per revolution."""
    return full_scale_v * (((theta_rad - reset_angle_rad) / (2.0 * np.pi)) % 1.0)


def pulse_encoder_counts(
    theta_rad: np.ndarray, reset_angle_rad: float, pulses_per_rev: int
) -> tuple[np.ndarray, np.ndarray]:
    """Counter readings of a pulse encoder with index: (edge count, index count), uint32.

    Counts start at 0 at the first sample; the index pulse is at the sawtooth reset angle.
    """
    turns = (theta_rad - reset_angle_rad) / (2.0 * np.pi)
    pulses = np.floor(turns * pulses_per_rev)
    index = np.floor(turns)
    return (pulses - pulses[0]).astype(np.uint32), (index - index[0]).astype(np.uint32)
