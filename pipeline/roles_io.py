"""Reading the roles of an ingested run back as plain arrays (the only way features see data)."""

from __future__ import annotations

import json
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from features.family import RoleSeries, RolesMissing, WheelSignals
from ingest.calibration import ROLES_PREFIX

__all__ = [
    "IngestedRoles",
    "RoleSeries",
    "RolesMissing",
    "WheelSignals",
    "instrumented_wheels",
    "iter_wheel_chunks",
    "load_roles",
    "load_wheel",
    "load_wheel_schema",
    "role_streams",
]

TIRE_AXES = ("acc_radial", "acc_circ", "acc_lat")


def role_streams(run_folder: Path) -> dict[str, Path]:
    """Role name -> the roles stream folder that holds it."""
    found: dict[str, Path] = {}
    for folder in sorted(run_folder.glob(f"stream={ROLES_PREFIX}*")):
        for path in sorted(folder.glob("*.parquet")):
            for name in pq.read_schema(path).names[1:]:
                found.setdefault(name, folder)
    return found


def instrumented_wheels(run_folder: Path) -> list[str]:
    """The wheels of an ingested run that have in-tire accelerometer roles."""
    roles = role_streams(run_folder)
    return [w for w in ("FL", "FR", "RL", "RR") if f"{w}.acc_radial" in roles]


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


def load_wheel_schema(run_folder: Path, wheel: str) -> WheelSignals:
    """The wheel's sample rate and encoder options, with empty arrays (no data is read)."""
    where = role_streams(run_folder)
    if f"{wheel}.acc_radial" not in where:
        raise RolesMissing(f"{run_folder.name}: role {wheel}.acc_radial is not ingested")
    encoder = next((n for n in (f"{wheel}.encoder", f"{wheel}.encoder_count") if n in where), None)
    parquet = pq.ParquetFile(sorted(where[f"{wheel}.acc_radial"].glob("*.parquet"))[0])
    schema = parquet.schema_arrow
    options = {}
    if encoder is not None and encoder in schema.names:
        options = json.loads((schema.field(encoder).metadata or {}).get(b"options", b"{}").decode() or "{}")
    head = next(parquet.iter_batches(batch_size=1000, columns=["time_ns"])).column(0).to_numpy()
    rate = 1e9 / float(np.median(np.diff(head))) if len(head) > 1 else 0.0
    has_index = options.get("mode") == "pulses" and f"{wheel}.encoder_index" in where
    empty = np.zeros(0)
    return WheelSignals(
        wheel,
        empty.astype(np.int64),
        rate,
        empty,
        empty,
        empty,
        None if encoder is None else empty,
        options,
        empty if has_index else None,
        (schema.metadata or {}).get(b"time_reference") == b"relative",
        sum(
            pq.ParquetFile(p).metadata.num_rows
            for p in sorted(where[f"{wheel}.acc_radial"].glob("*.parquet"))
        ),
    )


def iter_wheel_chunks(
    run_folder: Path, wheel: str, chunk_samples: int, margin_samples: int
) -> Iterator[tuple[WheelSignals, int, int]]:
    """The wheel's signals in overlapping slices: (slice, core start, core end) sample indices.

    Consecutive cores tile the record; each slice adds ``margin_samples`` on both sides so that
    filters and revolutions crossing a core boundary see whole data. Memory stays proportional to
    ``chunk_samples`` however long the run. A wheel whose roles are not in one file is one slice.
    """
    names = [f"{wheel}.{axis}" for axis in TIRE_AXES] + [
        f"{wheel}.encoder",
        f"{wheel}.encoder_count",
        f"{wheel}.encoder_index",
    ]
    where = role_streams(run_folder)
    folders = {where[n] for n in names if n in where}
    files = sorted(next(iter(folders)).glob("*.parquet")) if len(folders) == 1 else []
    if len(files) != 1:
        whole = load_wheel(run_folder, wheel)
        yield whole, 0, len(whole.time_ns)
        return
    template = load_wheel_schema(run_folder, wheel)
    columns = ["time_ns", *[n for n in names if n in where]]
    parquet = pq.ParquetFile(files[0])
    relative = (parquet.schema_arrow.metadata or {}).get(b"time_reference") == b"relative"
    buffer: dict[str, np.ndarray] = {c: np.zeros(0) for c in columns}
    core_start = 0  # index in the buffer where the next core begins
    for batch in parquet.iter_batches(batch_size=max(chunk_samples, 1), columns=columns):
        for c in columns:
            values = batch.column(c).to_numpy(zero_copy_only=False)
            buffer[c] = np.concatenate([buffer[c], values]) if len(buffer[c]) else values
        while len(buffer["time_ns"]) - core_start >= chunk_samples + margin_samples:
            core_end = core_start + chunk_samples
            yield _slice(template, buffer, columns, relative, core_start, core_end, margin_samples)
            drop = max(0, core_end - margin_samples)
            buffer = {c: v[drop:] for c, v in buffer.items()}
            core_start = core_end - drop
    if len(buffer["time_ns"]) > core_start:
        yield _slice(template, buffer, columns, relative, core_start, len(buffer["time_ns"]), margin_samples)


def _slice(
    template: WheelSignals,
    buffer: dict[str, np.ndarray],
    columns: list[str],
    relative: bool,
    core_start: int,
    core_end: int,
    margin: int,
) -> tuple[WheelSignals, int, int]:
    lo = max(0, core_start - margin)
    hi = min(len(buffer["time_ns"]), core_end + margin)
    wheel = template.wheel

    def part(role: str) -> np.ndarray | None:
        return buffer[role][lo:hi].astype(np.float64) if role in columns else None

    encoder = part(f"{wheel}.encoder") if f"{wheel}.encoder" in columns else part(f"{wheel}.encoder_count")
    signals = WheelSignals(
        wheel=wheel,
        time_ns=buffer["time_ns"][lo:hi],
        sample_rate_hz=template.sample_rate_hz,
        radial=part(f"{wheel}.acc_radial"),
        circ=part(f"{wheel}.acc_circ"),
        lat=part(f"{wheel}.acc_lat"),
        encoder=encoder,
        encoder_options=template.encoder_options,
        encoder_index=part(f"{wheel}.encoder_index") if template.encoder_index is not None else None,
        relative_time=relative,
    )
    return signals, core_start - lo, core_end - lo


@dataclass(frozen=True)
class IngestedRoles:
    """The :class:`features.family.RoleData` of one ingested run (``OUT/ingested/run=<id>``)."""

    run_id: str
    folder: Path

    @classmethod
    def of(cls, out: Path, run_id: str) -> IngestedRoles:
        return cls(run_id, out / "ingested" / f"run={run_id}")

    @cached_property
    def _where(self) -> dict[str, Path]:
        return role_streams(self.folder)

    def roles(self) -> frozenset[str]:
        return frozenset(self._where)

    def load(self, roles: Sequence[str]) -> Mapping[str, RoleSeries]:
        return load_roles(self.folder, list(roles))

    def wheel(self, wheel: str) -> WheelSignals:
        return load_wheel(self.folder, wheel)

    def wheel_schema(self, wheel: str) -> WheelSignals:
        return load_wheel_schema(self.folder, wheel)

    def wheel_chunks(
        self, wheel: str, chunk_samples: int, margin_samples: int
    ) -> Iterator[tuple[WheelSignals, int, int]]:
        return iter_wheel_chunks(self.folder, wheel, chunk_samples, margin_samples)
