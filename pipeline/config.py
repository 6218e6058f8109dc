"""``campaign.toml`` parsed once into frozen dataclasses (CONTRACT.md), with errors that name the key.

The other packages receive plain values from here, never the parsed file.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

from ingest.calibration import RoleSpec
from pipeline.errors import UsageError

WHEELS = ("FL", "FR", "RL", "RR")
ROLE_PATTERN = re.compile(r"^(FL|FR|RL|RR|vehicle)\.[A-Za-z0-9_]+$")
ENCODER_MODES = ("sawtooth", "pulses")


class ConfigError(UsageError):
    """campaign.toml is malformed (exit code 2)."""


@dataclass(frozen=True)
class WheelConfig:
    name: str
    radius_m: float
    instrumented: bool = True


@dataclass(frozen=True)
class RunConfig:
    """Test conditions of one run (``[[runs]]``)."""

    run_id: str
    maneuver: str = ""
    speed_m_s: float | None = None
    pressure_kpa: MappingProxyType = field(default_factory=lambda: MappingProxyType({}))
    extra: MappingProxyType = field(default_factory=lambda: MappingProxyType({}))


@dataclass(frozen=True)
class CampaignConfig:
    """The whole configuration of a campaign."""

    source: Path | None
    vehicle: MappingProxyType
    wheels: MappingProxyType  # name -> WheelConfig
    channels: tuple[RoleSpec, ...]
    runs: MappingProxyType  # run id -> RunConfig
    dbc_files: tuple[Path, ...] = ()
    ingest_options: MappingProxyType = field(default_factory=lambda: MappingProxyType({}))
    daq_full_scale_v: float | None = None  # [daq] full_scale_v: the ADC range, for clipping
    daq_mains_hz: float | None = None  # [daq] mains_hz: the hum of the DAQ's power supply
    features: MappingProxyType = field(default_factory=lambda: MappingProxyType({}))  # [features]
    recordings: MappingProxyType = field(default_factory=lambda: MappingProxyType({}))  # [recordings]

    def run(self, run_id: str) -> RunConfig:
        return self.runs.get(run_id, RunConfig(run_id))


EMPTY_CONFIG = CampaignConfig(None, MappingProxyType({}), MappingProxyType({}), (), MappingProxyType({}))


def _number(value: Any, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(f"{key}: expected a finite number, got {value!r}")
    return float(value)


def _table(value: Any, key: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise ConfigError(f"{key}: expected a table, got {type(value).__name__}")
    return value


def _channel_role(role: str, spec: Any) -> RoleSpec:
    key = f"channels.{role!r}"
    if not ROLE_PATTERN.match(role):
        raise ConfigError(f"{key}: a role is '<FL|FR|RL|RR|vehicle>.<name>', got {role!r}")
    if isinstance(spec, str):
        spec = {"channel": spec}
    spec = dict(_table(spec, key))
    channel = spec.pop("channel", None)
    if not isinstance(channel, str) or not channel:
        raise ConfigError(f"{key}.channel: expected the channel name as a string")
    scale = _number(spec.pop("scale", 1.0), f"{key}.scale")
    offset = _number(spec.pop("offset", 0.0), f"{key}.offset")
    unit = spec.pop("unit", "")
    if not isinstance(unit, str):
        raise ConfigError(f"{key}.unit: expected a string")
    if role.endswith(".encoder") or "mode" in spec:
        mode = spec.get("mode", "sawtooth")
        if mode not in ENCODER_MODES:
            raise ConfigError(f"{key}.mode: expected one of {', '.join(ENCODER_MODES)}, got {mode!r}")
        if mode == "pulses" and not isinstance(spec.get("ppr"), int):
            raise ConfigError(f"{key}.ppr: a pulse encoder needs its pulses per revolution as an integer")
        if mode == "sawtooth" and "full_scale" in spec:
            _number(spec["full_scale"], f"{key}.full_scale")
    return RoleSpec(role, channel, scale, offset, unit, MappingProxyType(spec))


def _run(entry: Any, index: int) -> RunConfig:
    key = f"runs[{index}]"
    entry = dict(_table(entry, key))
    run_id = entry.pop("id", None)
    if not isinstance(run_id, str) or not run_id:
        raise ConfigError(f"{key}.id: every run needs an id (its folder name)")
    pressure = entry.pop("pressure_kpa", {})
    if isinstance(pressure, dict):
        pressures = {w: _number(v, f"{key}.pressure_kpa.{w}") for w, v in pressure.items()}
        unknown = set(pressures) - set(WHEELS)
        if unknown:
            raise ConfigError(f"{key}.pressure_kpa: unknown wheels {sorted(unknown)}")
    else:
        pressures = dict.fromkeys(WHEELS, _number(pressure, f"{key}.pressure_kpa"))
    speed = entry.pop("speed_m_s", None)
    return RunConfig(
        run_id=run_id,
        maneuver=str(entry.pop("maneuver", "")),
        speed_m_s=None if speed is None else _number(speed, f"{key}.speed_m_s"),
        pressure_kpa=MappingProxyType(pressures),
        extra=MappingProxyType(entry),
    )


def parse_config(document: dict[str, Any], source: Path | None = None) -> CampaignConfig:
    """Validate a parsed campaign.toml."""
    wheels = {}
    for name, spec in _table(document.get("wheels", {}), "wheels").items():
        if name not in WHEELS:
            raise ConfigError(f"wheels.{name}: wheels are named {', '.join(WHEELS)}")
        spec = _table(spec, f"wheels.{name}")
        if "radius_m" not in spec:
            raise ConfigError(f"wheels.{name}.radius_m: missing")
        radius = _number(spec["radius_m"], f"wheels.{name}.radius_m")
        if not 0.1 < radius < 2.0:
            raise ConfigError(f"wheels.{name}.radius_m: {radius} m is not a wheel radius")
        wheels[name] = WheelConfig(name, radius, bool(spec.get("instrumented", True)))
    channels = tuple(
        _channel_role(role, spec) for role, spec in _table(document.get("channels", {}), "channels").items()
    )
    runs_list = document.get("runs", [])
    if not isinstance(runs_list, list):
        raise ConfigError("runs: expected an array of tables ([[runs]])")
    runs = {}
    for index, entry in enumerate(runs_list):
        run = _run(entry, index)
        if run.run_id in runs:
            raise ConfigError(f"runs[{index}].id: run {run.run_id!r} is listed twice")
        runs[run.run_id] = run
    can = _table(document.get("can", {}), "can")
    dbc = can.get("dbc", [])
    if isinstance(dbc, str):
        dbc = [dbc]
    base = source.parent if source is not None else Path.cwd()
    dbc_files = tuple((base / str(p)).resolve() for p in dbc)
    for path in dbc_files:
        if not path.is_file():
            raise ConfigError(f"can.dbc: {path} does not exist")
    options = _table(document.get("ingest", {}), "ingest")
    daq = _table(document.get("daq", {}), "daq")
    full_scale = daq.get("full_scale_v")
    features = _table(document.get("features", {}), "features")
    for key, value in features.items():
        _number(value, f"features.{key}")
    return CampaignConfig(
        source=source,
        vehicle=MappingProxyType(_table(document.get("vehicle", {}), "vehicle")),
        wheels=MappingProxyType(wheels),
        channels=channels,
        runs=MappingProxyType(runs),
        dbc_files=dbc_files,
        ingest_options=MappingProxyType({k: dict(_table(v, f"ingest.{k}")) for k, v in options.items()}),
        daq_full_scale_v=None if full_scale is None else _number(full_scale, "daq.full_scale_v"),
        daq_mains_hz=None if daq.get("mains_hz") is None else _number(daq["mains_hz"], "daq.mains_hz"),
        features=MappingProxyType(features),
        recordings=MappingProxyType(_table(document.get("recordings", {}), "recordings")),
    )


def load_config(path: Path, required: bool = True) -> CampaignConfig:
    """Read ``campaign.toml``; without the file (and ``required`` False) an empty configuration."""
    if not path.is_file():
        if required:
            raise ConfigError(f"configuration file {path} does not exist")
        return EMPTY_CONFIG
    try:
        document = tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from exc
    try:
        return parse_config(document, path)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from exc
