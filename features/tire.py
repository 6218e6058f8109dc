"""The tire family (seed 001): per-revolution features, circumferential modes and data quality of
one instrumented wheel.

Needs the wheel's three in-tire accelerations; the encoder (sawtooth or pulse counter) is used
where mapped, else revolutions come from the contact signature. Tables: ``revolutions`` (one row
per revolution), ``modes`` (steady-state window and mode) and ``quality`` (one row). Each wheel is
processed in slices of ``CHUNK_S`` with ``MARGIN_S`` of overlap, so memory stays bounded however
long the run; the result equals a whole-run pass.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pyarrow as pa

from features import modes, sampling, snr
from features.family import Family, FamilyContext, RoleData, RolesMissing, WheelSignals, to_arrow
from features.quality import SATURATION_AXES
from features.tables import UNITS, FeatureParams, WheelArrays, revolution_table

CHUNK_S = 60.0  # signals are processed in slices of this length, s
MARGIN_S = 2.0  # overlap on each side of a slice, for filters and revolutions crossing its ends, s
AXES = ("radial", "circ", "lat")
REJECT_REASONS = ("clipped", "missing_edges", "speed_too_low", "encoder_glitch", "implausible_contact")
MODE_UNITS = {
    "t_start_ns": "ns",
    "t_end_ns": "ns",
    "window": "1",
    "speed_m_s": "m/s",
    "mode": "1",
    "freq_hz": "Hz",
    "power_db": "dB",
}
QUALITY_UNITS = {
    "time_ns": "ns",
    "sample_rate_hz": "Hz",
    "median_speed_m_s": "m/s",
    "median_contact_angle_deg": "deg",
    "angular_resolution_deg": "deg",
    "snr_radial_db": "dB",
    "snr_circ_db": "dB",
    "snr_lat_db": "dB",
}


def _wheel_arrays(
    signals: WheelSignals, clip: dict[str, float | None], mains_hz: float | None
) -> WheelArrays:
    return WheelArrays(
        time0_ns=int(signals.time_ns[0]),
        sample_rate_hz=signals.sample_rate_hz,
        radial=signals.radial,
        circ=signals.circ,
        lat=signals.lat,
        encoder=signals.encoder,
        encoder_options=signals.encoder_options,
        encoder_index=signals.encoder_index,
        clip_m_s2=clip,
        mains_hz=mains_hz,
    )


def _vehicle_on_daq(
    data: RoleData, time_ns: np.ndarray, omega_speed: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Vehicle speed (m/s) and steering-wheel angle (rad) on the DAQ samples; the wheel's own
    speed and zero steering where the roles are missing."""
    roles = data.load(["vehicle.speed", "vehicle.steer_angle"])
    t = time_ns.astype(np.float64)

    def on_daq(name: str, fallback: np.ndarray) -> np.ndarray:
        series = roles.get(name)
        if series is None or len(series.values) < 2:
            return fallback
        return np.interp(t, series.time_ns.astype(np.float64), series.values)

    return on_daq("vehicle.speed", omega_speed), on_daq("vehicle.steer_angle", np.zeros(len(t)))


def _modes_table(
    signals: WheelSignals, data: RoleData, speed_wheel: np.ndarray, params: FeatureParams, radius_m: float
) -> pa.Table:
    speed, steer = _vehicle_on_daq(data, signals.time_ns, speed_wheel)
    t_s = (signals.time_ns - signals.time_ns[0]) / 1e9
    windows = modes.steady_windows(
        t_s,
        speed,
        steer,
        window_s=params.steady_window_s,
        max_speed_change_m_s=params.steady_max_speed_change_m_s,
        max_steer_rad=params.steady_max_steer_rad,
        min_speed_m_s=params.steady_min_speed_m_s,
    )
    table = modes.mode_table(signals.circ, signals.sample_rate_hz, windows, speed, radius_m=radius_m)
    step = 1e9 / signals.sample_rate_hz
    start = np.asarray(table["start"], dtype=np.float64)
    end = np.asarray(table["end"], dtype=np.float64)
    columns = {
        "t_start_ns": (signals.time_ns[0] + np.round(start * step)).astype(np.int64),
        "t_end_ns": (signals.time_ns[0] + np.round(end * step)).astype(np.int64),
        "window": np.asarray(table["window"], dtype=np.int64),
        "speed_m_s": np.asarray(table["speed_m_s"], dtype=np.float64),
        "mode": np.asarray(table["mode"], dtype=np.int64),
        "freq_hz": np.asarray(table["freq_hz"], dtype=np.float64),
        "power_db": np.asarray(table["power_db"], dtype=np.float64),
    }
    return to_arrow(columns, MODE_UNITS)


def _quality_table(
    time0_ns: int,
    sample_rate_hz: float,
    revs: dict,
    powers: dict[str, float] | None,
    noise_powers: dict[str, float] | None,
    radius_m: float,
) -> pa.Table:
    """One row per run and wheel: data quality, SNR per axis, the sampling-rate advice and, per axis,
    the revolutions whose sensor saturated (``saturated_<axis>``: count; ``saturated_<axis>_ratio``:
    share of all revolutions)."""
    valid = revs["valid"]
    speed = float(np.nanmedian(revs["speed_m_s"][valid])) if np.any(valid) else 0.0
    angle = float(np.nanmedian(revs["contact_angle_deg"][valid])) if np.any(valid) else float("nan")
    fs = sample_rate_hz
    row: dict[str, object] = {
        "time_ns": int(time0_ns),
        "n_revolutions": len(valid),
        "valid_ratio": float(np.mean(valid)) if len(valid) else 0.0,
        "sample_rate_hz": fs,
        "median_speed_m_s": speed,
        "median_contact_angle_deg": angle,
        "angular_resolution_deg": sampling.angular_resolution_deg(speed, radius_m, fs)
        if speed
        else float("nan"),
        "samples_in_patch": sampling.samples_in_patch(
            speed, radius_m, fs, angle if np.isfinite(angle) else 22.0
        )
        if speed
        else float("nan"),
        "sampling_advice": sampling.sampling_advice(speed, radius_m, fs)
        if speed
        else "no rolling revolutions",
    }
    for reason in REJECT_REASONS:
        row[f"rejected_{reason}"] = int(sum(reason in r.split(";") for r in revs["reject_reason"]))
    for axis in SATURATION_AXES:
        flags = revs[f"saturated_{axis}"]
        row[f"saturated_{axis}"] = int(np.sum(flags))
        row[f"saturated_{axis}_ratio"] = float(np.mean(flags)) if len(flags) else 0.0
    for axis in AXES:
        value = float("nan")
        if powers is not None and noise_powers is not None and noise_powers[axis] > 0:
            value = 10.0 * np.log10(powers[axis] / noise_powers[axis])
        row[f"snr_{axis}_db"] = value
    return to_arrow({k: np.array([v]) for k, v in row.items()}, QUALITY_UNITS)


def band_powers(signals: WheelSignals, lo: int, hi: int) -> dict[str, float] | None:
    """2-200 Hz band power of each axis over samples [lo, hi), (m/s^2)^2, or None when shorter
    than a second."""
    if hi - lo < signals.sample_rate_hz:  # less than a second: no spectrum at 1 Hz resolution
        return None
    return {axis: snr.band_power(getattr(signals, axis)[lo:hi], signals.sample_rate_hz) for axis in AXES}


def _concat(parts: list[dict]) -> dict:
    if not parts:
        return {}
    return {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}


def _noise_powers(data: RoleData, wheel: str, context: FamilyContext) -> dict[str, float] | None:
    """The band powers of the standstill record of this wheel (None: no such record)."""
    noise = context.noise
    if noise is None or noise.run_id == data.run_id:
        return None
    try:
        signals = noise.wheel(wheel)
    except RolesMissing:
        return None
    return band_powers(signals, 0, len(signals.time_ns))


def compute(data: RoleData, wheel: str, context: FamilyContext) -> dict[str, pa.Table]:
    """Revolutions, modes and quality tables of one wheel, computed slice by slice."""
    params, radius = context.params, context.radius_m[wheel]
    clip = dict(context.clip_m_s2.get(wheel, {}))
    noise_powers = _noise_powers(data, wheel, context)
    template = data.wheel_schema(wheel)
    fs = template.sample_rate_hz
    chunk, margin = int(CHUNK_S * fs), int(MARGIN_S * fs)
    rev_parts, mode_parts = [], []
    power_sum: dict[str, float] = {}
    power_n = done = 0
    time0 = None
    for signals, core_lo, core_hi in data.wheel_chunks(wheel, chunk, margin):
        time0 = int(signals.time_ns[core_lo]) if time0 is None else time0
        t_lo = signals.time_ns[core_lo]
        t_hi = signals.time_ns[core_hi] if core_hi < len(signals.time_ns) else np.iinfo(np.int64).max
        revs = revolution_table(_wheel_arrays(signals, clip, context.mains_hz), radius, params)
        keep = (revs["t_start_ns"] >= t_lo) & (revs["t_start_ns"] < t_hi)
        rev_parts.append({k: v[keep] for k, v in revs.items()})
        centres = ((revs["t_start_ns"] + revs["t_end_ns"]) / 2).astype(np.float64)
        speed_wheel = (
            np.interp(signals.time_ns.astype(np.float64), centres, revs["speed_m_s"])
            if len(centres)
            else np.zeros(len(signals.time_ns))
        )
        modes_table = _modes_table(signals, data, speed_wheel, params, radius)
        starts = modes_table.column("t_start_ns").to_numpy()
        mode_parts.append(modes_table.filter(pa.array((starts >= t_lo) & (starts < t_hi))))
        powers = band_powers(signals, core_lo, core_hi)
        n = core_hi - core_lo
        if powers is not None:
            for axis, value in powers.items():
                power_sum[axis] = power_sum.get(axis, 0.0) + value * n
            power_n += n
        done += n
        if context.progress is not None and template.n_samples:
            context.progress(f"tire {wheel}", done / template.n_samples)
    if not rev_parts:
        raise RolesMissing(f"{data.run_id}: the roles of wheel {wheel} hold no samples")
    revs = _concat(rev_parts)
    revs["rev"] = np.arange(len(revs["rev"]), dtype=np.int64)
    found = revs.pop("edges_found")
    clock = {b"time_reference": b"relative" if template.relative_time else b"unix"}
    rev_table = to_arrow(revs, UNITS, {k: found for k in ("t_lead_ns", "t_trail_ns")})
    powers = {axis: total / power_n for axis, total in power_sum.items()} if power_n else None
    quality = _quality_table(time0 or 0, fs, revs, powers, noise_powers, radius)
    return {
        "revolutions": rev_table.replace_schema_metadata(clock),
        "modes": pa.concat_tables(mode_parts).replace_schema_metadata(clock),
        "quality": quality.replace_schema_metadata(clock),
    }


def summary(tables: Mapping[str, pa.Table]) -> str:
    """``22/22 valid revolutions, 3 mode rows``, and where a sensor saturated
    ``; saturated sensor (features of the clipped part left empty): radial 17/22``."""
    revs = tables["revolutions"]
    valid = int(np.sum(revs.column("valid").to_numpy(zero_copy_only=False)))
    text = f"{valid}/{revs.num_rows} valid revolutions, {tables['modes'].num_rows} mode rows"
    counts = {
        axis: int(np.sum(revs.column(f"saturated_{axis}").to_numpy(zero_copy_only=False)))
        for axis in SATURATION_AXES
        if f"saturated_{axis}" in revs.column_names
    }
    saturated = [f"{axis} {n}/{revs.num_rows}" for axis, n in counts.items() if n]
    if saturated:
        text += f"; saturated sensor (features of the clipped part left empty): {', '.join(saturated)}"
    return text


FAMILY = Family(
    name="tire",
    scope="wheel",
    needs=(("{wheel}.acc_radial",), ("{wheel}.acc_circ",), ("{wheel}.acc_lat",)),
    uses=(
        "{wheel}.encoder",
        "{wheel}.encoder_count",
        "{wheel}.encoder_index",
        "vehicle.speed",
        "vehicle.steer_angle",
    ),
    tables=("revolutions", "modes", "quality"),
    compute=compute,
    needs_radius=True,
    summary=summary,
    description="in-tire accelerometers: contact patch, Fx, Fy, modes, quality (seed 001)",
)
