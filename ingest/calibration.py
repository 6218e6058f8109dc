"""Roles: find each configured channel among the ingested ones, scale it to SI, put it on the
reference clock.

The result is one ``roles.<source stream>`` stream per source stream that holds a role: ``time_ns``
(on the reference clock: the DAQ that logs the encoders) plus one float64 column per role, named
after the role (``FR.acc_radial``), in SI units. The estimated clock offset of every device is
written to the ``clock_offsets`` stream. Features read roles, never file formats.
"""

from __future__ import annotations

import difflib
import json
from collections import defaultdict
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ingest import clock, roles
from ingest.errors import ConfigurationError
from ingest.model import CAN_DECODING_PREFIX, TIME_COLUMN, TIME_REFERENCE_KEY, TIME_RELATIVE, TIME_UNIX
from ingest.writer import stream_name, write_batches, write_table

ROLES_PREFIX = "roles."
CLOCK_STREAM = "clock_offsets"
DERIVED_PREFIXES = (ROLES_PREFIX, CLOCK_STREAM, CAN_DECODING_PREFIX)  # streams ingest derives
BATCH_ROWS = 1_000_000
SLOW_SIGNAL_MIN_OFFSET_S = 0.1


@dataclass(frozen=True)
class RoleSpec:
    """A role (``FR.acc_radial``) found in a channel, with its linear calibration.

    ``scale``/``offset`` take the raw value to ``unit`` (default: the role's SI unit of
    :mod:`ingest.roles`); the unit table takes it on to SI. ``radius_m`` (m) is the wheel's radius,
    which divides a linear unit given to an angular role (a wheel speed in km/h). The values
    written are ``raw * si_scale + si_offset``.
    """

    role: str
    channel: str
    scale: float = 1.0
    offset: float = 0.0
    unit: str = ""
    options: MappingProxyType = field(default_factory=lambda: MappingProxyType({}))
    radius_m: float | None = None

    @property
    def owner(self) -> str:
        """``FR`` ... or ``vehicle``."""
        return self.role.split(".", 1)[0]

    @property
    def kind(self) -> str:
        """``acc_radial``, ``encoder``, ``speed`` ..."""
        return self.role.split(".", 1)[1]

    @property
    def conversion(self) -> roles.Conversion:
        """The raw -> SI map; ConfigurationError when the role or unit does not allow one."""
        mode = self.options.get("mode")
        return roles.conversion(self.role, self.scale, self.offset, self.unit, mode, self.radius_m)

    @property
    def si_unit(self) -> str:
        """The SI unit of the written values (``m/s^2``, ``rad/s`` ...)."""
        return self.conversion.si_unit

    @property
    def si_scale(self) -> float:
        """SI units per raw unit (V -> m/s^2 for an accelerometer)."""
        return self.conversion.scale

    @property
    def si_offset(self) -> float:
        """SI value of a raw zero, in the SI unit."""
        return self.conversion.offset


@dataclass(frozen=True)
class ChannelRef:
    stream: str
    column: str
    files: tuple[Path, ...]


@dataclass
class ChannelIndex:
    """The ingested channels of a run, by qualified and by bare name."""

    qualified: dict[str, ChannelRef] = field(default_factory=dict)
    bare: dict[str, list[ChannelRef]] = field(default_factory=lambda: defaultdict(list))

    @classmethod
    def of_run(cls, run_folder: Path) -> ChannelIndex:
        index = cls()
        for folder in sorted(run_folder.glob("stream=*")):
            stream = folder.name.split("=", 1)[1]
            if stream.startswith(DERIVED_PREFIXES):
                continue
            files = tuple(sorted(folder.glob("*.parquet")))
            columns: list[str] = []
            for path in files:
                columns += [c for c in pq.read_schema(path).names if c not in columns]
            for column in columns:
                if column == TIME_COLUMN:
                    continue
                ref = ChannelRef(stream, column, files)
                index.qualified.setdefault(f"{stream}/{column}", ref)
                index.qualified.setdefault(f"{stream}.{column}", ref)
                index.bare[column].append(ref)
        return index

    def resolve(self, spec: RoleSpec) -> ChannelRef:
        """The channel of ``spec``; ConfigurationError naming the role and the candidates otherwise."""
        name = spec.channel
        keys = []
        if name.startswith("/") and "/" in name[1:]:
            topic, column = name.rsplit("/", 1)
            keys.append(f"{stream_name(topic)}/{column}")
        elif "/" in name:
            group, column = name.split("/", 1)
            keys.append(f"{stream_name(group)}/{column}")
        keys.append(name)
        for key in keys:
            if key in self.qualified:
                return self.qualified[key]
        matches = self.bare.get(name, [])
        if len(matches) == 1:
            return matches[0]
        if len(matches) > 1:
            options = ", ".join(f"{m.stream}/{m.column}" for m in matches)
            raise ConfigurationError(
                "", "roles", f"role {spec.role}: channel {name!r} is ambiguous: {options}"
            )
        close = difflib.get_close_matches(name, list(self.qualified) + list(self.bare), n=5, cutoff=0.6)
        hint = f"; closest: {', '.join(close)}" if close else ""
        raise ConfigurationError("", "roles", f"role {spec.role}: no ingested channel {name!r}{hint}")


@dataclass(frozen=True)
class RoleSource:
    """One role in one ingested file (device); data is read only when needed."""

    spec: RoleSpec
    ref: ChannelRef
    path: Path
    source_file: str
    relative: bool
    first_ns: int


def _role_sources(spec: RoleSpec, ref: ChannelRef) -> list[RoleSource]:
    sources = []
    for path in ref.files:
        parquet = pq.ParquetFile(path)
        schema = parquet.schema_arrow
        if ref.column not in schema.names or parquet.metadata.num_rows == 0:
            continue
        meta = schema.metadata or {}
        relative = meta.get(TIME_REFERENCE_KEY, TIME_UNIX) == TIME_RELATIVE
        source = meta.get(b"source_file", path.name.encode()).decode()
        first = parquet.read_row_group(0, columns=[TIME_COLUMN]).column(0)[0].as_py()
        sources.append(RoleSource(spec, ref, path, source, relative, int(first)))
    return sources


def _batches(path: Path, columns: list[str]) -> Iterator[pa.RecordBatch]:
    yield from pq.ParquetFile(path).iter_batches(batch_size=BATCH_ROWS, columns=columns)


def _si(spec: RoleSpec, column: pa.Array) -> np.ndarray:
    """The raw values of ``column`` in the role's SI unit."""
    conversion = spec.conversion
    return column.to_numpy(zero_copy_only=False).astype(np.float64) * conversion.scale + conversion.offset


def _load(source: RoleSource) -> tuple[np.ndarray, np.ndarray]:
    """All samples of a (small) role: device times ns, SI values."""
    table = pq.read_table(source.path, columns=[TIME_COLUMN, source.ref.column])
    return table.column(0).to_numpy(), _si(source.spec, table.column(1).combine_chunks())


def _encoder_speed(source: RoleSource) -> tuple[np.ndarray, np.ndarray]:
    """Angular speed (rad/s) of an encoder role on a grid of about 1 kHz: (time s, omega).

    The angle is unwrapped batch by batch and averaged over blocks of samples, so memory stays
    proportional to the 1 kHz grid however long and fast the record is.
    """
    options = source.spec.options
    pulses = options.get("mode", "sawtooth") == "pulses"
    full_scale = float(options.get("full_scale", 5.0))
    times_out, angle_out = [], []
    previous: tuple[float, float] | None = None  # (last raw value, last unwrapped angle)
    carry_t, carry_a = np.zeros(0), np.zeros(0)
    block = 0
    for batch in _batches(source.path, [TIME_COLUMN, source.ref.column]):
        t = batch.column(0).to_numpy()
        values = _si(source.spec, batch.column(1))
        head = [] if previous is None else [previous[0]]
        extended = np.concatenate([head, values])
        if pulses:
            angle = clock.pulse_angle_rad(extended, int(options["ppr"]))
        else:
            angle = clock.sawtooth_angle_rad(extended, full_scale)
        if previous is not None:
            angle = angle[1:] - angle[0] + previous[1]
        previous = (float(values[-1]), float(angle[-1]))
        if block == 0:
            step_ns = float(np.median(np.diff(t))) if len(t) > 1 else 1e6
            block = max(1, int(1e9 / max(step_ns, 1.0) // clock.GRID_RATE_HZ))
        t_all = np.concatenate([carry_t, t])
        a_all = np.concatenate([carry_a, angle])
        usable = len(t_all) // block * block
        times_out.append(t_all[:usable].reshape(-1, block).mean(axis=1))
        angle_out.append(a_all[:usable].reshape(-1, block).mean(axis=1))
        carry_t, carry_a = t_all[usable:], a_all[usable:]
    t_s = np.concatenate(times_out) / 1e9
    angle = np.concatenate(angle_out)
    return t_s, clock.angular_speed_rad_s(t_s - t_s[0], angle)


@dataclass(frozen=True)
class DeviceOffset:
    """Clock of one device: ``offset_ns`` (device minus reference) is what was applied;
    ``estimate_ns`` what the correlation gave, applied only when ``applied``."""

    source_file: str
    offset_ns: int
    correlation: float
    applied: bool
    method: str
    estimate_ns: int = 0


def _estimate_device(
    device: list[RoleSource],
    ref_speeds: dict[str, tuple[np.ndarray, np.ndarray]],
    ref_start_ns: int,
    ref_relative: bool,
) -> DeviceOffset:
    """Clock offset of one device against the reference, from the roles both see."""
    source = device[0].source_file
    coarse_s = 0.0
    if device[0].relative != ref_relative:
        # one clock counts from the run start, the other is absolute: assume both started logging
        # together, then refine by correlation
        coarse_s = (min(i.first_ns for i in device) - ref_start_ns) / 1e9
    estimates, method = [], ""
    for item in device:
        if item.spec.kind == "wheel_speed" and item.spec.owner in ref_speeds:
            t_ref, omega = ref_speeds[item.spec.owner]
            t_ns, values = _load(item)
            estimate = clock.estimate_offset(t_ref, omega, t_ns / 1e9 - coarse_s, values)
            if estimate is not None:
                estimates.append(estimate)
                method = "wheel speed vs encoder speed"
    if not estimates and ref_speeds:
        for item in device:
            if item.spec.role == "vehicle.speed":
                t_ref = next(iter(ref_speeds.values()))[0]
                mean_omega = np.mean([np.interp(t_ref, t, w) for t, w in ref_speeds.values()], axis=0)
                t_ns, values = _load(item)
                estimate = clock.estimate_offset(
                    t_ref, mean_omega, t_ns / 1e9 - coarse_s, values, band_hz=clock.VEHICLE_SPEED_BAND_HZ
                )
                if estimate is not None:
                    estimates.append(estimate)
                    method = "vehicle speed vs encoder speed (slow signals: approximate)"
    best = clock.combine(estimates)
    if best is None:
        return DeviceOffset(source, round(coarse_s * 1e9), 0.0, coarse_s != 0.0, "no shared signal")
    applied = best.reliable
    if method.startswith("vehicle speed"):
        # wheel slip and the load-dependent rolling radius bias this estimate by tens of ms:
        # it corrects only a clock that is clearly further off than that
        applied = applied and abs(best.offset_s) > SLOW_SIGNAL_MIN_OFFSET_S
    offset_s = coarse_s + (best.offset_s if applied else 0.0)
    return DeviceOffset(
        source,
        round(offset_s * 1e9),
        best.correlation,
        applied,
        method,
        round((coarse_s + best.offset_s) * 1e9),
    )


@dataclass
class RolesResult:
    resolved: dict[str, str] = field(default_factory=dict)  # role -> "stream/column"
    units: dict[str, str] = field(default_factory=dict)  # role -> SI unit of its column
    errors: list[ConfigurationError] = field(default_factory=list)
    offsets: list[DeviceOffset] = field(default_factory=list)
    reference: str = ""


def _field(spec: RoleSpec, ref: ChannelRef, offset: DeviceOffset | None) -> pa.Field:
    """The role's column: SI ``unit``, the calibration as configured (``source_unit``, ``scale``,
    ``offset``) and as applied (``si_scale``, ``si_offset``, ``radius_m`` where it divided)."""
    conversion = spec.conversion
    meta = {
        "unit": conversion.si_unit,
        "role": spec.role,
        "channel": spec.channel,
        "source_stream": ref.stream,
        "source_column": ref.column,
        "source_unit": conversion.source_unit,
        "scale": repr(spec.scale),
        "offset": repr(spec.offset),
        "si_scale": repr(conversion.scale),
        "si_offset": repr(conversion.offset),
        "clock_offset_ns": str(offset.offset_ns if offset else 0),
        "options": json.dumps(dict(spec.options), sort_keys=True),
    }
    if conversion.radius_m is not None:
        meta["radius_m"] = repr(conversion.radius_m)
    return pa.field(spec.role, pa.float64(), metadata=meta)


def _stream_schema(
    items: list[RoleSource], offsets: dict[str, DeviceOffset], relative: bool, reference: str
) -> pa.Schema:
    first = {}
    for item in items:
        first.setdefault(item.spec.role, item)
    fields = [pa.field(TIME_COLUMN, pa.int64(), metadata={"unit": "ns"})]
    fields += [_field(i.spec, i.ref, offsets[i.source_file]) for _, i in sorted(first.items())]
    meta = {
        TIME_REFERENCE_KEY: TIME_RELATIVE if relative else TIME_UNIX,
        b"reference_clock": reference.encode(),
    }
    return pa.schema(fields, metadata=meta)


def _write_roles_stream(
    staging: Path, stream: str, items: list[RoleSource], offsets: dict[str, DeviceOffset], schema: pa.Schema
) -> None:
    """One ``roles.<stream>`` table; a single source is streamed batch by batch."""
    roles = schema.names[1:]
    files = sorted({i.path for i in items})
    if len(files) == 1:
        by_role = {i.spec.role: i for i in items}
        columns = [TIME_COLUMN, *sorted({by_role[r].ref.column for r in roles})]
        shift = offsets[items[0].source_file].offset_ns
        batches = (
            pa.RecordBatch.from_arrays(
                [pa.array(b.column(0).to_numpy() - shift, pa.int64())]
                + [
                    pa.array(_si(by_role[r].spec, b.column(b.schema.get_field_index(by_role[r].ref.column))))
                    for r in roles
                ],
                schema=schema,
            )
            for b in _batches(files[0], columns)
        )
        write_batches(staging, ROLES_PREFIX + stream, "roles", schema, batches)
        return
    loaded = [(i, *_load(i)) for i in items]
    times = np.unique(np.concatenate([t - offsets[i.source_file].offset_ns for i, t, _ in loaded]))
    arrays = [pa.array(times, pa.int64())]
    for role in roles:
        column = np.full(len(times), np.nan)
        for item, t, values in loaded:
            if item.spec.role == role:
                column[np.searchsorted(times, t - offsets[item.source_file].offset_ns)] = values
        arrays.append(pa.array(column))
    write_table(staging, ROLES_PREFIX + stream, "roles", pa.Table.from_arrays(arrays, schema=schema))


def _clock_table(offsets: list[DeviceOffset], reference: str, ref_start_ns: int) -> pa.Table:
    units = {TIME_COLUMN: "ns", "offset_ns": "ns", "estimate_ns": "ns"}
    table = pa.table(
        {
            TIME_COLUMN: pa.array([ref_start_ns] * len(offsets), pa.int64()),
            "source_file": [o.source_file for o in offsets],
            "reference": [reference] * len(offsets),
            "offset_ns": pa.array([o.offset_ns for o in offsets], pa.int64()),
            "estimate_ns": pa.array([o.estimate_ns for o in offsets], pa.int64()),
            "correlation": [o.correlation for o in offsets],
            "applied": [o.applied for o in offsets],
            "method": [o.method for o in offsets],
        }
    )
    return table.cast(
        pa.schema([pa.field(f.name, f.type, metadata={"unit": units.get(f.name, "")}) for f in table.schema])
    )


def build_roles(run_folder: Path, specs: tuple[RoleSpec, ...], staging: Path | None = None) -> RolesResult:
    """Resolve ``specs`` against the ingested run in ``run_folder``; write the roles and clock
    streams into ``staging`` (default: the run folder itself)."""
    staging = staging or run_folder
    result = RolesResult()
    index = ChannelIndex.of_run(run_folder)
    sources: list[RoleSource] = []
    for spec in specs:
        try:
            unit = spec.si_unit  # ConfigurationError for a role or unit with no conversion to SI
            ref = index.resolve(spec)
        except ConfigurationError as exc:
            result.errors.append(exc)
            continue
        result.units[spec.role] = unit
        result.resolved[spec.role] = f"{ref.stream}/{ref.column}"
        sources += _role_sources(spec, ref)
    if not sources:
        return result
    encoders = [s for s in sources if s.spec.kind in roles.ENCODER_KINDS]
    reference = min(s.source_file for s in encoders) if encoders else sources[0].source_file
    result.reference = reference
    ref_sources = [s for s in sources if s.source_file == reference]
    ref_speeds = {}
    for item in sorted(encoders, key=lambda e: e.spec.kind):
        if item.source_file == reference and item.spec.owner not in ref_speeds:
            ref_speeds[item.spec.owner] = _encoder_speed(item)
    ref_start_ns = min(s.first_ns for s in ref_sources)
    ref_relative = ref_sources[0].relative
    by_device: dict[str, list[RoleSource]] = defaultdict(list)
    for item in sources:
        by_device[item.source_file].append(item)
    offsets = {reference: DeviceOffset(reference, 0, 1.0, True, "reference clock", 0)}
    for source, device in sorted(by_device.items()):
        if source != reference:
            offsets[source] = _estimate_device(device, ref_speeds, ref_start_ns, ref_relative)
    result.offsets = [offsets[k] for k in sorted(offsets)]
    by_stream: dict[str, list[RoleSource]] = defaultdict(list)
    for item in sources:
        by_stream[item.ref.stream].append(item)
    for stream, items in sorted(by_stream.items()):
        schema = _stream_schema(items, offsets, ref_relative, reference)
        _write_roles_stream(staging, stream, items, offsets, schema)
    write_table(staging, CLOCK_STREAM, "clock_offsets", _clock_table(result.offsets, reference, ref_start_ns))
    return result
