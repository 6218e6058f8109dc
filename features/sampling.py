"""Sampling-rate selection for resolving the contact patch (seed 001 section 4.2, eq. 13, Table 7).

A point of the tread turns at omega = V / R, so between two samples it moves through
``Res = (180 / pi) * V / (R * Fs)`` degrees; inverted, the rate needed for a resolution Res is
``Fs = 57.3 * V / (R * Res)`` (eq. 13, with the thesis' 57.3 for 180 / pi). The contact patch spans
20-25 degrees of the tire at 30-60 mph, so the samples that fall inside it are
``contact_angle / Res``.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "DEG_PER_RAD_THESIS",
    "angular_resolution_deg",
    "required_sample_rate_hz",
    "samples_in_patch",
    "sampling_advice",
]

DEG_PER_RAD_THESIS = 57.3  # the rounded 180 / pi of eq. 13 (Table 7 is computed with it)


def _scalar_or_array(x: np.ndarray) -> float | np.ndarray:
    return float(x) if np.ndim(x) == 0 else x


def required_sample_rate_hz(
    speed_m_s: float | np.ndarray,
    radius_m: float | np.ndarray,
    resolution_deg: float | np.ndarray,
    deg_per_rad: float = DEG_PER_RAD_THESIS,
) -> float | np.ndarray:
    """Sample rate for an angular resolution of the tire, Hz: ``Fs = 57.3 V / (R Res)`` (eq. 13).

    Args:
        speed_m_s: vehicle (rolling) speed V, m/s; scalar or array (broadcast).
        radius_m: rolling radius R, m.
        resolution_deg: wanted resolution Res, degrees of wheel rotation per sample.
        deg_per_rad: degrees per radian; the thesis' 57.3 by default, ``np.degrees(1.0)`` for exact.

    Returns:
        Fs, Hz (array when any input is one).
    """
    fs = (
        deg_per_rad
        * np.asarray(speed_m_s, dtype=np.float64)
        / (np.asarray(radius_m, dtype=np.float64) * np.asarray(resolution_deg, dtype=np.float64))
    )
    return _scalar_or_array(fs)


def angular_resolution_deg(
    speed_m_s: float | np.ndarray,
    radius_m: float | np.ndarray,
    sample_rate_hz: float | np.ndarray,
    deg_per_rad: float = DEG_PER_RAD_THESIS,
) -> float | np.ndarray:
    """Degrees of wheel rotation between two samples: ``Res = 57.3 V / (R Fs)`` (eq. 13 inverted).

    Args:
        speed_m_s: speed V, m/s. radius_m: rolling radius R, m. sample_rate_hz: Fs, Hz.
        deg_per_rad: degrees per radian (57.3 as in the thesis).

    Returns:
        Res, degrees per sample.
    """
    # the same relation with Res and Fs exchanged
    return required_sample_rate_hz(speed_m_s, radius_m, sample_rate_hz, deg_per_rad)


def samples_in_patch(
    speed_m_s: float | np.ndarray,
    radius_m: float | np.ndarray,
    sample_rate_hz: float | np.ndarray,
    contact_angle_deg: float | np.ndarray = 22.0,
    deg_per_rad: float = DEG_PER_RAD_THESIS,
) -> float | np.ndarray:
    """Samples that fall inside the contact patch per passage: ``contact_angle / Res``.

    Args:
        speed_m_s: speed V, m/s. radius_m: rolling radius R, m. sample_rate_hz: Fs, Hz.
        contact_angle_deg: angle of the tire in contact with the road, degrees (20-25 at 30-60 mph).
        deg_per_rad: degrees per radian (57.3 as in the thesis).

    Returns:
        Samples per contact patch (fractional: the mean over passages).
    """
    res = angular_resolution_deg(speed_m_s, radius_m, sample_rate_hz, deg_per_rad)
    return _scalar_or_array(np.asarray(contact_angle_deg, dtype=np.float64) / res)


def sampling_advice(
    speed_m_s: float,
    radius_m: float,
    sample_rate_hz: float,
    contact_angle_deg: float = 22.0,
    min_samples: float = 10.0,
    deg_per_rad: float = DEG_PER_RAD_THESIS,
) -> str:
    """One report line: does a log at ``sample_rate_hz`` resolve the contact patch at this speed?

    Args:
        speed_m_s: speed V, m/s (for a run, its highest steady speed).
        radius_m: rolling radius R, m.
        sample_rate_hz: the log's sample rate, Hz.
        contact_angle_deg: contact patch angle, degrees.
        min_samples: samples wanted inside the patch for the edge and peak features (10: about the
            2 degree resolution the thesis recommends for a 20-25 degree patch).
        deg_per_rad: degrees per radian (57.3 as in the thesis).

    Returns:
        e.g. ``"26.8 m/s (60 mph), R 0.316 m at 1000 Hz: 4.86 deg/sample, 4.5 samples in a 22 deg
        patch: too few (< 10); log at >= 2212 Hz"``.
    """
    res = float(angular_resolution_deg(speed_m_s, radius_m, sample_rate_hz, deg_per_rad))
    n = float(contact_angle_deg / res)
    mph = speed_m_s / 0.44704
    head = (
        f"{speed_m_s:.1f} m/s ({mph:.0f} mph), R {radius_m:.3f} m at {sample_rate_hz:.0f} Hz: "
        f"{res:.2f} deg/sample, {n:.1f} samples in a {contact_angle_deg:g} deg patch"
    )
    need = float(required_sample_rate_hz(speed_m_s, radius_m, contact_angle_deg / min_samples, deg_per_rad))
    if n >= min_samples:
        return f"{head}: resolved (>= {min_samples:g})"
    return f"{head}: too few (< {min_samples:g}); log at >= {np.ceil(need):.0f} Hz"
