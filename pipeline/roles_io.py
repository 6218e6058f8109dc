"""Reading the roles of an ingested run back as plain arrays (the only way features see data)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

ROLES_PREFIX = "roles."
TIRE_AXES = ("acc_radial", "acc_circ", "acc_lat")


class RolesMissing(LookupError):
    """A run has no roles stream holding the requested role."""


@dataclass(frozen=True)
class RoleSeries:
    """One role: times (ns, reference clock), SI values, and the role's metadata."""

    role: str
    time_ns: np.ndarray
    values: np.ndarray
    unit: str
    options: dict = field(default_factory=dict)
    relative_time: bool = False

    @property
    def sample_rate_hz(self) -> float:
        if len(self.time_ns) < 2:
            return 0.0
        return 1e9 / float(np.median(np.diff(self.time_ns)))


def role_streams(run_folder: Path) -> dict[str, Path]:
    """Role name -> the roles stream folder that holds it."""
    found: dict[str, Path] = {}
    for folder in sorted(run_folder.glob(f"stream={ROLES_PREFIX}*")):
        for path in sorted(folder.glob("*.parquet")):
            for name in pq.read_schema(path).names[1:]:
                found.setdefault(name, folder)
    return found


def load_roles(run_folder: Path, roles: list[str]) -> dict[str, RoleSeries]:
    """Load ``roles`` of one ingested run (``OUT/ingested/run=<id>``); missing roles are left out."""
    where = role_streams(run_folder)
    result: dict[str, RoleSeries] = {}
    by_folder: dict[Path, list[str]] = {}
    for role in roles:
        if role in where:
            by_folder.setdefault(where[role], []).append(role)
    for folder, names in by_folder.items():
        for path in sorted(folder.glob("*.parquet")):
            table = pq.read_table(path, columns=["time_ns", *names])
            relative = (table.schema.metadata or {}).get(b"time_reference") == b"relative"
            times = table.column("time_ns").to_numpy()
            for name in names:
                meta = table.schema.field(name).metadata or {}
                values = table.column(name).to_numpy(zero_copy_only=False).astype(np.float64)
                keep = np.isfinite(values)
                result[name] = RoleSeries(
                    role=name,
                    time_ns=times[keep],
                    values=values[keep],
                    unit=meta.get(b"unit", b"").decode(),
                    options=json.loads(meta.get(b"options", b"{}").decode() or "{}"),
                    relative_time=relative,
                )
    return result


@dataclass(frozen=True)
class WheelSignals:
    """The in-tire signals of one wheel on one time base (the DAQ).

    ``radial``, ``circ``, ``lat`` in m/s^2 (CONTRACT.md axes), ``encoder`` as logged (V for a
    sawtooth, counts for a pulse counter), ``encoder_index`` the index counter where there is one.
    """

    wheel: str
    time_ns: np.ndarray
    sample_rate_hz: float
    radial: np.ndarray
    circ: np.ndarray
    lat: np.ndarray
    encoder: np.ndarray | None
    encoder_options: dict
    encoder_index: np.ndarray | None = None
    relative_time: bool = False


def load_wheel(run_folder: Path, wheel: str) -> WheelSignals:
    """The tire signals of ``wheel``; the sawtooth ``encoder`` role is preferred over ``encoder_count``."""
    names = [f"{wheel}.{axis}" for axis in TIRE_AXES] + [f"{wheel}.encoder", f"{wheel}.encoder_count"]
    roles = load_roles(run_folder, names)
    missing = [n for n in names[:3] if n not in roles]
    if missing:
        raise RolesMissing(f"{run_folder.name}: roles {', '.join(missing)} are not ingested")
    radial = roles[f"{wheel}.acc_radial"]
    encoder = roles.get(f"{wheel}.encoder") or roles.get(f"{wheel}.encoder_count")
    index = None
    if (
        encoder is not None
        and encoder.options.get("mode") == "pulses"
        and encoder.options.get("index_channel")
    ):
        index_role = f"{wheel}.encoder_index"
        loaded = load_roles(run_folder, [index_role])
        index = loaded[index_role].values if index_role in loaded else None
    n = len(radial.values)
    for series in [roles[f"{wheel}.acc_circ"], roles[f"{wheel}.acc_lat"], encoder]:
        if series is not None and len(series.values) != n:
            raise RolesMissing(f"{run_folder.name}: {series.role} is not on the time base of {radial.role}")
    return WheelSignals(
        wheel=wheel,
        time_ns=radial.time_ns,
        sample_rate_hz=radial.sample_rate_hz,
        radial=radial.values,
        circ=roles[f"{wheel}.acc_circ"].values,
        lat=roles[f"{wheel}.acc_lat"].values,
        encoder=None if encoder is None else encoder.values,
        encoder_options=dict(encoder.options) if encoder is not None else {},
        encoder_index=index,
        relative_time=radial.relative_time,
    )
