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
from pipeline.config import CampaignConfig, ConfigError, load_config
from pipeline.errors import UsageError
from pipeline.roles_io import RolesMissing, WheelSignals, load_roles, load_wheel, role_streams

WHEELS = ("FL", "FR", "RL", "RR")
TABLES = ("revolutions", "modes", "quality")
PARQUET = {"compression": "zstd", "compression_level": 1}
AXES = {"radial": "acc_radial", "circ": "acc_circ", "lat": "acc_lat"}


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


def _instrumented(run_folder: Path) -> list[str]:
    roles = role_streams(run_folder)
    return [w for w in WHEELS if f"{w}.acc_radial" in roles]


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


def _noise_record(out: Path, config: CampaignConfig) -> str | None:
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
    signals: WheelSignals, revs: dict, noise: WheelSignals | None, radius_m: float
) -> pa.Table:
    valid = revs["valid"]
    speed = float(np.nanmedian(revs["speed_m_s"][valid])) if np.any(valid) else 0.0
    angle = float(np.nanmedian(revs["contact_angle_deg"][valid])) if np.any(valid) else float("nan")
    fs = signals.sample_rate_hz
    row: dict[str, object] = {
        "time_ns": int(signals.time_ns[0]),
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
        if noise is not None:
            value = 10.0 * np.log10(
                snr.band_power(getattr(signals, axis), fs)
                / snr.band_power(getattr(noise, axis), noise.sample_rate_hz)
            )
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
        final = root / f"run={run_id}"
        old = root / f".old-run={run_id}-{os.getpid()}"
        if final.exists():
            final.rename(old)
        staging.rename(final)
        if old.exists():
            shutil.rmtree(old)


def features_for_run(out: Path, run_id: str, config: CampaignConfig, noise_run: str | None) -> RunFeatures:
    """Compute and write the feature tables of one ingested run."""
    params = feature_params(config)
    run_folder = out / "ingested" / f"run={run_id}"
    result = RunFeatures(run_id)
    tables: dict[str, dict[str, pa.Table]] = {name: {} for name in TABLES}
    for wheel in _instrumented(run_folder):
        try:
            signals = load_wheel(run_folder, wheel)
        except RolesMissing as exc:
            result.errors.append(str(exc))
            continue
        if wheel not in config.wheels:
            raise ConfigError(f"wheels.{wheel}.radius_m: needed for the features of run {run_id}")
        radius = config.wheels[wheel].radius_m
        revs = revolution_table(
            _wheel_arrays(signals, _clip_levels(config, wheel), config.daq_mains_hz), radius, params
        )
        found = revs.pop("edges_found")
        nulls = {k: found for k in ("t_lead_ns", "t_trail_ns")}
        clock = {b"time_reference": b"relative" if signals.relative_time else b"unix"}
        tables["revolutions"][wheel] = _arrow(revs, UNITS, nulls).replace_schema_metadata(clock)
        speed_wheel = (
            np.interp(
                signals.time_ns.astype(np.float64),
                ((revs["t_start_ns"] + revs["t_end_ns"]) / 2).astype(np.float64),
                revs["speed_m_s"],
            )
            if len(revs["rev"])
            else np.zeros(len(signals.time_ns))
        )
        tables["modes"][wheel] = _modes_table(
            signals, run_folder, speed_wheel, params, radius
        ).replace_schema_metadata(clock)
        noise = None
        if noise_run is not None and noise_run != run_id:
            try:
                noise = load_wheel(out / "ingested" / f"run={noise_run}", wheel)
            except RolesMissing:
                noise = None
        tables["quality"][wheel] = _quality_table(signals, revs, noise, radius).replace_schema_metadata(clock)
        result.wheels[wheel] = {
            "revolutions": len(revs["rev"]),
            "valid": int(np.sum(revs["valid"])),
            "modes": tables["modes"][wheel].num_rows,
        }
    _publish(out, run_id, tables)
    return result


def compute_features(out: Path) -> list[RunFeatures]:
    """Features of every ingested run of ``out`` (configuration: ``OUT/campaign.toml``)."""
    ingested = out / "ingested"
    if not ingested.is_dir():
        raise UsageError(f"{ingested} does not exist: run 'tirepipe ingest' first")
    config = load_config(out / "campaign.toml", required=False)
    noise_run = _noise_record(out, config)
    runs = sorted(p.name.split("=", 1)[1] for p in ingested.glob("run=*") if p.is_dir())
    return [features_for_run(out, run_id, config, noise_run) for run_id in runs]
