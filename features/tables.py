"""The per-revolution feature table of one wheel, assembled from the feature functions.

Arrays in, columns out (numpy, one entry per revolution); the pipeline turns them into Parquet.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from features import contact, lateral, revolutions
from features.model import ContactEdges, Revolutions
from features.quality import blank_saturated, rejection_reasons, saturation_flags, window_abs_max

UNITS = {
    "rev": "1",
    "t_start_ns": "ns",
    "t_end_ns": "ns",
    "omega_rad_s": "rad/s",
    "t_lead_ns": "ns",
    "t_trail_ns": "ns",
    "contact_time_s": "s",
    "contact_length_m": "m",
    "contact_angle_deg": "deg",
    "radial_peak_diff": "m/s^2",
    "radial_peak_lead": "m/s^2",
    "radial_peak_trail": "m/s^2",
    "lat_mean_rev": "m/s^2",
    "lat_rms_rev": "m/s^2",
    "lat_mean_cp": "m/s^2",
    "lat_rms_cp": "m/s^2",
    "defl_a2": "1/m",
    "defl_a1": "1",
    "defl_a0": "m",
    "speed_m_s": "m/s",
    "edge_spread_samples": "1",
    "valid": "",
    "reject_reason": "",
    "saturated_radial": "",
    "saturated_circ": "",
    "saturated_lat": "",
}


@dataclass(frozen=True)
class FeatureParams:
    """Thresholds of the feature extraction (``[features]`` in campaign.toml)."""

    min_speed_m_s: float = 2.0  # below: "speed_too_low"
    min_contact_angle_deg: float = 4.0  # outside: "implausible_contact"
    max_contact_angle_deg: float = 60.0
    clip_fraction: float = 0.995  # |signal| above this share of the ADC full scale: "clipped"
    sawtooth_hysteresis: float = 0.25  # share of the encoder full scale
    lateral_cutoff_hz: float = 200.0  # seed 001 section 3.5.4
    steady_window_s: float = 3.0
    steady_max_speed_change_m_s: float = 0.5
    steady_max_steer_rad: float = 0.05  # steering-wheel angle
    steady_min_speed_m_s: float = 3.0


@dataclass(frozen=True)
class WheelArrays:
    """The signals of one wheel on the DAQ time base.

    ``radial``, ``circ``, ``lat`` in m/s^2; ``encoder`` as logged (V or counts) with its role
    options (``mode``, ``full_scale`` / ``ppr``); ``clip_m_s2`` the ADC full scale of each axis in
    m/s^2 (None when unknown); ``mains_hz`` the DAQ's power hum, removed before the deflection fit.
    """

    time0_ns: int
    sample_rate_hz: float
    radial: np.ndarray
    circ: np.ndarray
    lat: np.ndarray
    encoder: np.ndarray | None
    encoder_options: dict
    encoder_index: np.ndarray | None
    clip_m_s2: dict[str, float | None]
    mains_hz: float | None = None


def cut_revolutions(wheel: WheelArrays, params: FeatureParams) -> Revolutions:
    """Revolutions from the encoder the wheel has, or from the contact signature without one."""
    options = wheel.encoder_options
    if wheel.encoder is None:
        return revolutions.revolutions_from_contact(wheel.radial, wheel.sample_rate_hz)
    if options.get("mode") == "pulses":
        return revolutions.revolutions_from_pulses(wheel.encoder, wheel.encoder_index, int(options["ppr"]))
    return revolutions.revolutions_from_sawtooth(
        wheel.encoder, float(options.get("full_scale", 5.0)), hysteresis=params.sawtooth_hysteresis
    )


def _to_ns(time0_ns: int, index: np.ndarray, sample_rate_hz: float) -> np.ndarray:
    """Fractional sample indices -> int64 ns (NaN -> the int64 minimum, replaced by nulls at the edge)."""
    values = time0_ns + np.round(np.nan_to_num(index, nan=0.0) * (1e9 / sample_rate_hz))
    return values.astype(np.int64)


def _edge_spread(edges: ContactEdges) -> np.ndarray:
    """Largest disagreement between the methods, samples (lead and trail together)."""
    if not edges.by_method:
        return np.full(len(edges.lead), np.nan)
    leads = np.stack([v[0] for v in edges.by_method.values()])
    trails = np.stack([v[1] for v in edges.by_method.values()])
    with np.errstate(invalid="ignore"):
        spread = np.fmax(
            np.nanmax(leads, 0) - np.nanmin(leads, 0), np.nanmax(trails, 0) - np.nanmin(trails, 0)
        )
    return spread


def revolution_table(wheel: WheelArrays, radius_m: float, params: FeatureParams = FeatureParams()) -> dict:
    """Every column of ``features/revolutions`` for one wheel (CONTRACT.md, plus diagnostics).

    Returns a dict of numpy arrays; ``t_lead_ns`` / ``t_trail_ns`` are only meaningful where
    ``edges_found`` is True (the writer stores nulls elsewhere).
    """
    fs = wheel.sample_rate_hz
    revs = cut_revolutions(wheel, params)
    omega = revolutions.angular_speed(revs, fs)
    axes = {"radial": wheel.radial, "circ": wheel.circ, "lat": wheel.lat}
    saturated = saturation_flags(axes, revs.start, revs.end)
    edges = contact.contact_edges(
        wheel.radial, wheel.circ, revs, fs, omega, radius_m, circ_excluded=saturated["circ"]
    )
    found = np.isfinite(edges.lead) & np.isfinite(edges.trail)
    contact_time = contact.contact_time_s(edges, fs)
    length = contact.contact_length_m(edges, fs, omega, radius_m)
    angle = contact.contact_angle_deg(edges, fs, omega)
    peak_lead, peak_trail = contact.radial_edge_peaks(wheel.radial, edges)
    stats = lateral.lateral_statistics(wheel.lat, revs, edges.lead, edges.trail, fs, params.lateral_cutoff_hz)
    deflection = lateral.deflection_fit(
        wheel.lat, edges.lead, edges.trail, omega, radius_m, fs, mains_hz=wheel.mains_hz
    )

    clipped = np.zeros(len(revs), dtype=bool)
    for axis, signal in (("radial", wheel.radial), ("circ", wheel.circ), ("lat", wheel.lat)):
        level = wheel.clip_m_s2.get(axis)
        if level:
            clipped |= window_abs_max(signal, revs.start, revs.end) >= params.clip_fraction * level
    speed = omega * radius_m
    with np.errstate(invalid="ignore"):
        implausible = found & (
            (angle < params.min_contact_angle_deg) | (angle > params.max_contact_angle_deg)
        )
    valid, reason = rejection_reasons(
        clipped=clipped,
        missing_edges=~found,
        speed_too_low=speed < params.min_speed_m_s,
        encoder_glitch=revs.glitch,
        implausible_contact=implausible,
    )
    table = {
        "rev": np.arange(len(revs), dtype=np.int64),
        "t_start_ns": _to_ns(wheel.time0_ns, revs.start, fs),
        "t_end_ns": _to_ns(wheel.time0_ns, revs.end, fs),
        "omega_rad_s": omega,
        "speed_m_s": speed,
        "t_lead_ns": _to_ns(wheel.time0_ns, edges.lead, fs),
        "t_trail_ns": _to_ns(wheel.time0_ns, edges.trail, fs),
        "contact_time_s": contact_time,
        "contact_length_m": length,
        "contact_angle_deg": angle,
        "radial_peak_diff": contact.peak_diff(peak_lead, peak_trail),
        "radial_peak_lead": peak_lead,
        "radial_peak_trail": peak_trail,
        "edge_spread_samples": _edge_spread(edges),
        **{k: stats[k] for k in ("lat_mean_rev", "lat_rms_rev", "lat_mean_cp", "lat_rms_cp")},
        **{k: deflection[k] for k in ("defl_a2", "defl_a1", "defl_a0")},
        "valid": valid,
        "reject_reason": reason,
        "edges_found": found,
    }
    return blank_saturated(table, saturated)
