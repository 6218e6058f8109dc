"""The features stage: ``OUT/ingested/`` -> ``OUT/features/{revolutions,modes,quality}/run=/wheel=/``.

Reads roles only (never file formats). Each table of a run is written into a hidden folder and
swapped into place, so a crash leaves the previous complete tables or none.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from features import modes, sampling, snr
from features.tables import UNITS, FeatureParams, WheelArrays, revolution_table
from ingest.writer import swap_in
from pipeline.config import CampaignConfig, ConfigError, load_config
from pipeline.errors import UsageError
from pipeline.roles_io import (
    RolesMissing,
    WheelSignals,
    instrumented_wheels,
    iter_wheel_chunks,
    load_roles,
    load_wheel,
    load_wheel_schema,
)

TABLES = ("revolutions", "modes", "quality")
PARQUET = {"compression": "zstd", "compression_level": 1}
AXES = {"radial": "acc_radial", "circ": "acc_circ", "lat": "acc_lat"}
CHUNK_S = 60.0  # signals are processed in slices of this length (memory stays bounded)
MARGIN_S = 2.0  # overlap on each side of a slice, for filters and revolutions crossing its ends


@dataclass
class RunFeatures:
    run_id: str
    wheels: dict[str, dict] = field(default_factory=dict)  # wheel -> summary
    errors: list[str] = field(default_factory=list)


def feature_params(config: CampaignConfig) -> FeatureParams:
    """``[features]`` of campaign.toml as :class:`FeatureParams` (unknown keys are an error)."""
    document = dict(config.features)
    known = {f.name for f in dataclasses.fields(FeatureParams)}
    unknown = set(document) - known
    if unknown:
        raise ConfigError(f"features: unknown keys {sorted(unknown)}; known: {sorted(known)}")
    return FeatureParams(**{k: float(v) for k, v in document.items()})


def _clip_levels(config: CampaignConfig, wheel: str) -> dict[str, float | None]:
    full_scale = config.daq_full_scale_v
    levels: dict[str, float | None] = {}
    for axis, kind in AXES.items():
        spec = next((c for c in config.channels if c.role == f"{wheel}.{kind}"), None)
        levels[axis] = abs(full_scale * spec.scale) if (spec and full_scale) else None
    return levels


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


def _arrow(
    columns: dict[str, np.ndarray], units: dict[str, str], null_where: dict[str, np.ndarray]
) -> pa.Table:
    fields, arrays = [], []
    for name, values in columns.items():
        mask = null_where.get(name)
        array = pa.array(values, mask=None if mask is None else ~mask)
        fields.append(pa.field(name, array.type, metadata={"unit": units.get(name, "")}))
        arrays.append(array)
    return pa.Table.from_arrays(arrays, schema=pa.schema(fields))


def _vehicle_on_daq(
    run_folder: Path, time_ns: np.ndarray, omega_speed: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Vehicle speed (m/s) and steering-wheel angle (rad) on the DAQ samples; the wheel's own
    speed and zero steering where the roles are missing."""
    roles = load_roles(run_folder, ["vehicle.speed", "vehicle.steer_angle"])
    t = time_ns.astype(np.float64)

    def on_daq(name: str, fallback: np.ndarray) -> np.ndarray:
        series = roles.get(name)
        if series is None or len(series.values) < 2:
            return fallback
        return np.interp(t, series.time_ns.astype(np.float64), series.values)

    return on_daq("vehicle.speed", omega_speed), on_daq("vehicle.steer_angle", np.zeros(len(t)))


def noise_record(out: Path, config: CampaignConfig) -> str | None:
    """The run to compute SNRs against: a ``standstill`` run of the campaign."""
    for run in config.runs.values():
        if run.maneuver == "standstill" and (out / "ingested" / f"run={run.run_id}").is_dir():
            return run.run_id
    return None


def _modes_table(
    signals: WheelSignals, run_folder: Path, speed_wheel: np.ndarray, params: FeatureParams, radius_m: float
) -> pa.Table:
    speed, steer = _vehicle_on_daq(run_folder, signals.time_ns, speed_wheel)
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
    units = {
        "t_start_ns": "ns",
        "t_end_ns": "ns",
        "window": "1",
        "speed_m_s": "m/s",
        "mode": "1",
        "freq_hz": "Hz",
        "power_db": "dB",
    }
    return _arrow(columns, units, {})


def _quality_table(
    time0_ns: int,
    sample_rate_hz: float,
    revs: dict,
    powers: dict[str, float] | None,
    noise_powers: dict[str, float] | None,
    radius_m: float,
) -> pa.Table:
    """One row per run and wheel: data quality, SNR per axis and the sampling-rate advice."""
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
    for reason in ("clipped", "missing_edges", "speed_too_low", "encoder_glitch", "implausible_contact"):
        row[f"rejected_{reason}"] = int(sum(reason in r.split(";") for r in revs["reject_reason"]))
    for axis in ("radial", "circ", "lat"):
        value = float("nan")
        if powers is not None and noise_powers is not None and noise_powers[axis] > 0:
            value = 10.0 * np.log10(powers[axis] / noise_powers[axis])
        row[f"snr_{axis}_db"] = value
    units = {
        "time_ns": "ns",
        "sample_rate_hz": "Hz",
        "median_speed_m_s": "m/s",
        "median_contact_angle_deg": "deg",
        "angular_resolution_deg": "deg",
        "snr_radial_db": "dB",
        "snr_circ_db": "dB",
        "snr_lat_db": "dB",
    }
    return _arrow({k: np.array([v]) for k, v in row.items()}, units, {})


def _band_powers(signals: WheelSignals, lo: int, hi: int) -> dict[str, float] | None:
    """2-200 Hz band power of each axis over samples [lo, hi), or None when too short."""
    if hi - lo < signals.sample_rate_hz:  # less than a second: no spectrum at 1 Hz resolution
        return None
    return {
        axis: snr.band_power(getattr(signals, axis)[lo:hi], signals.sample_rate_hz)
        for axis in ("radial", "circ", "lat")
    }


def _concat(parts: list[dict]) -> dict:
    if not parts:
        return {}
    return {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}


def _wheel_features(
    run_folder: Path,
    wheel: str,
    config: CampaignConfig,
    params: FeatureParams,
    radius: float,
    noise_powers: dict[str, float] | None,
) -> tuple[pa.Table, pa.Table, pa.Table]:
    """Revolutions, modes and quality tables of one wheel, computed chunk by chunk."""
    template = load_wheel_schema(run_folder, wheel)
    fs = template.sample_rate_hz
    chunk, margin = int(CHUNK_S * fs), int(MARGIN_S * fs)
    rev_parts, mode_parts = [], []
    power_sum: dict[str, float] = {}
    power_n = 0
    time0 = None
    for signals, core_lo, core_hi in iter_wheel_chunks(run_folder, wheel, chunk, margin):
        time0 = int(signals.time_ns[core_lo]) if time0 is None else time0
        t_lo = signals.time_ns[core_lo]
        t_hi = signals.time_ns[core_hi] if core_hi < len(signals.time_ns) else np.iinfo(np.int64).max
        revs = revolution_table(
            _wheel_arrays(signals, _clip_levels(config, wheel), config.daq_mains_hz), radius, params
        )
        keep = (revs["t_start_ns"] >= t_lo) & (revs["t_start_ns"] < t_hi)
        rev_parts.append({k: v[keep] for k, v in revs.items()})
        centres = ((revs["t_start_ns"] + revs["t_end_ns"]) / 2).astype(np.float64)
        speed_wheel = (
            np.interp(signals.time_ns.astype(np.float64), centres, revs["speed_m_s"])
            if len(centres)
            else np.zeros(len(signals.time_ns))
        )
        modes_table = _modes_table(signals, run_folder, speed_wheel, params, radius)
        starts = modes_table.column("t_start_ns").to_numpy()
        mode_parts.append(modes_table.filter(pa.array((starts >= t_lo) & (starts < t_hi))))
        powers = _band_powers(signals, core_lo, core_hi)
        if powers is not None:
            n = core_hi - core_lo
            for axis, value in powers.items():
                power_sum[axis] = power_sum.get(axis, 0.0) + value * n
            power_n += n
    revs = _concat(rev_parts)
    revs["rev"] = np.arange(len(revs["rev"]), dtype=np.int64)
    found = revs.pop("edges_found")
    clock = {b"time_reference": b"relative" if template.relative_time else b"unix"}
    rev_table = _arrow(revs, UNITS, {k: found for k in ("t_lead_ns", "t_trail_ns")}).replace_schema_metadata(
        clock
    )
    modes_table = pa.concat_tables(mode_parts).replace_schema_metadata(clock)
    powers = {axis: total / power_n for axis, total in power_sum.items()} if power_n else None
    quality = _quality_table(time0 or 0, fs, revs, powers, noise_powers, radius).replace_schema_metadata(
        clock
    )
    return rev_table, modes_table, quality


def _publish(out: Path, run_id: str, tables: dict[str, dict[str, pa.Table]]) -> None:
    """Write each table of the run into a hidden folder, then swap it into place."""
    for name, by_wheel in tables.items():
        root = out / "features" / name
        root.mkdir(parents=True, exist_ok=True)
        staging = root / f".staging-run={run_id}-{os.getpid()}"
        if staging.exists():
            shutil.rmtree(staging)
        for wheel, table in sorted(by_wheel.items()):
            folder = staging / f"wheel={wheel}"
            folder.mkdir(parents=True)
            pq.write_table(table, folder / "part-0.parquet", **PARQUET)
        swap_in(staging, root / f"run={run_id}")


def features_for_run(out: Path, run_id: str, config: CampaignConfig, noise_run: str | None) -> RunFeatures:
    """Compute and write the feature tables of one ingested run."""
    params = feature_params(config)
    run_folder = out / "ingested" / f"run={run_id}"
    result = RunFeatures(run_id)
    tables: dict[str, dict[str, pa.Table]] = {name: {} for name in TABLES}
    for wheel in instrumented_wheels(run_folder):
        if wheel not in config.wheels:
            raise ConfigError(f"wheels.{wheel}.radius_m: needed for the features of run {run_id}")
        noise_powers = None
        if noise_run is not None and noise_run != run_id:
            try:
                noise = load_wheel(out / "ingested" / f"run={noise_run}", wheel)
                noise_powers = _band_powers(noise, 0, len(noise.time_ns))
            except RolesMissing:
                noise_powers = None
        try:
            revs, mode_rows, quality = _wheel_features(
                run_folder, wheel, config, params, config.wheels[wheel].radius_m, noise_powers
            )
        except RolesMissing as exc:
            result.errors.append(str(exc))
            continue
        tables["revolutions"][wheel], tables["modes"][wheel], tables["quality"][wheel] = (
            revs,
            mode_rows,
            quality,
        )
        result.wheels[wheel] = {
            "revolutions": revs.num_rows,
            "valid": int(np.sum(revs.column("valid").to_numpy(zero_copy_only=False))),
            "modes": mode_rows.num_rows,
        }
    _publish(out, run_id, tables)
    return result


def compute_features(out: Path) -> list[RunFeatures]:
    """Features of every ingested run of ``out`` (configuration: ``OUT/campaign.toml``)."""
    ingested = out / "ingested"
    if not ingested.is_dir():
        raise UsageError(f"{ingested} does not exist: run 'tirepipe ingest' first")
    config = load_config(out / "campaign.toml", required=False)
    noise_run = noise_record(out, config)
    runs = sorted(p.name.split("=", 1)[1] for p in ingested.glob("run=*") if p.is_dir())
    return [features_for_run(out, run_id, config, noise_run) for run_id in runs]
