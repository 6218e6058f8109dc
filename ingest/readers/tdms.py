"""NI TDMS reader (npTDMS), streaming the file in chunks of about ``ctx.chunk_rows`` rows.

Streams: one per group, named after the group, columns = channel names. When the channels of a
group have different time bases (``wf_start_time`` / ``wf_increment`` / ``wf_start_offset`` /
number of samples differ), the group gives one stream per time base: the time base with the most
channels (the first one on a tie) keeps the group name, the others are named
``<group>@<rate>Hz`` (``<group>@<n>samples`` when they have no rate), with ``_2``, ``_3`` ... added
where two of them would share a name.

Time (``time_ns``, int64 ns), per time base:

* waveform channels (``wf_increment``): ``wf_start_time`` + ``wf_start_offset`` + k * ``wf_increment``.
  ``wf_start_time`` is read exactly to the ns from the raw TDMS timestamp (seconds since 1904 and
  2^-64 s fractions, truncated to ns). An absolute start gives Unix time (``time_reference`` =
  ``unix``); a missing start, or the zero timestamp LabVIEW writes for relative waveforms, gives
  ``relative`` time (``wf_start_offset`` + k * ``wf_increment``).
* channels without waveform properties in a group that has a TDMS timestamp channel of the same
  length: that channel's values (Unix time); it becomes ``time_ns`` and is not repeated as a column.
* other channels: relative time k / ``sample_rate_hz`` when ``[tdms] sample_rate_hz`` is configured
  (``ctx.options["tdms"]["sample_rate_hz"]``), else ``time_ns`` is the sample index k (schema
  metadata ``time_basis`` = ``sample_index``) and a notice says so.

Schema metadata ``time_basis`` says which rule applied (``waveform``, ``time_channel``,
``sample_rate``, ``sample_index``). Values are the scaled values npTDMS computes (NI scaling
properties and DAQmx raw data scalers applied); units come from ``unit_string`` (else
``NI_UnitDescription``). String channels become string columns, timestamp channels that are not the
time become ``timestamp[ns, UTC]`` columns, complex channels become ``<name>.re`` / ``<name>.im``.

Damage: a file cut short (LabVIEW stopped while writing) keeps every complete segment and what
npTDMS can read of the last one, with a :class:`~ingest.model.Notice` saying what was lost; a bad
segment tag (lead-in) at byte 0 raises :class:`~ingest.errors.CorruptRecord` with the offset, a bad
tag further on keeps the segments before it (with a notice); metadata npTDMS cannot parse raises
:class:`~ingest.errors.CorruptRecord`.
"""

from __future__ import annotations

import io
import logging
import struct
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
from nptdms import TdmsFile
from nptdms import types as tdms_types
from nptdms.log import log_manager
from nptdms.timestamp import TdmsTimestamp
from nptdms.version import __version__ as NPTDMS_VERSION

from ingest.errors import CorruptRecord, TruncatedFile
from ingest.model import (
    SOURCE_CHANNEL_KEY,
    TIME_COLUMN,
    TIME_REFERENCE_KEY,
    TIME_RELATIVE,
    TIME_UNIX,
    UNIT_KEY,
    Chunk,
    Notice,
    ReadContext,
    Reader,
)

NAME = "tdms"
TDMS_TAG = b"TDSm"
LEAD_IN_BYTES = 28
TIME_BASIS_KEY = b"time_basis"
TDMS_EPOCH_TO_UNIX_S = 2_082_844_800  # seconds from 1904-01-01 UTC to 1970-01-01 UTC
_NS_PER_S = 1_000_000_000
_INCOMPLETE_SEGMENT = 0xFFFF_FFFF_FFFF_FFFF
_TOC_BIG_ENDIAN = 1 << 6


def tdms_timestamp_ns(seconds: int, fractions: int) -> int:
    """TDMS timestamp (s since 1904, 2^-64 s fractions) -> Unix epoch ns, fraction truncated to ns."""
    return (int(seconds) - TDMS_EPOCH_TO_UNIX_S) * _NS_PER_S + ((int(fractions) * _NS_PER_S) >> 64)


def tdms_timestamps_ns(seconds: np.ndarray, fractions: np.ndarray) -> np.ndarray:
    """Vectorised :func:`tdms_timestamp_ns`: int64 Unix epoch ns, exact (split 64-bit fraction)."""
    frac = np.asarray(fractions, dtype=np.uint64)
    hi = (frac >> np.uint64(32)) * np.uint64(_NS_PER_S)
    lo = ((frac & np.uint64(0xFFFF_FFFF)) * np.uint64(_NS_PER_S)) >> np.uint64(32)
    sub_ns = ((hi + lo) >> np.uint64(32)).astype(np.int64)
    whole = (np.asarray(seconds, dtype=np.int64) - TDMS_EPOCH_TO_UNIX_S) * _NS_PER_S
    return whole + sub_ns


@dataclass(frozen=True)
class SegmentScan:
    """Where the segments of a TDMS file are, from their 28-byte lead-ins.

    Attributes:
        size: file size, bytes.
        segments: number of segments whose lead-in is intact.
        good_end: byte offset up to which npTDMS may read (the file size, or a bad tag's offset).
        bad_tag_at: offset of a lead-in whose tag is not ``TDSm``, else None.
        cut_at: offset of the last segment when the file ends inside it, else None.
    """

    size: int
    segments: int
    good_end: int
    bad_tag_at: int | None = None
    cut_at: int | None = None


def scan_segments(path: Path) -> SegmentScan:
    """Walk the segment lead-ins of ``path`` (one 28-byte read per segment)."""
    size = path.stat().st_size
    pos = 0
    count = 0
    with path.open("rb") as handle:
        while pos < size:
            handle.seek(pos)
            lead = handle.read(LEAD_IN_BYTES)
            if len(lead) >= 4 and lead[:4] != TDMS_TAG:
                return SegmentScan(size, count, pos, bad_tag_at=pos)
            if len(lead) < LEAD_IN_BYTES:
                return SegmentScan(size, count, size, cut_at=pos)
            toc = struct.unpack("<i", lead[4:8])[0]
            endian = ">" if toc & _TOC_BIG_ENDIAN else "<"
            next_offset, _raw_offset = struct.unpack(endian + "QQ", lead[12:28])
            count += 1
            if next_offset == _INCOMPLETE_SEGMENT or pos + LEAD_IN_BYTES + next_offset > size:
                return SegmentScan(size, count, size, cut_at=pos)
            pos += LEAD_IN_BYTES + next_offset
    return SegmentScan(size, count, size)


class _BoundedFile(io.RawIOBase):
    """A read-only view of the first ``limit`` bytes of a file (to read the segments before damage)."""

    def __init__(self, path: Path, limit: int) -> None:
        self._handle = path.open("rb")
        self._limit = limit
        self._pos = 0

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def tell(self) -> int:
        return self._pos

    def seek(self, offset: int, whence: int = io.SEEK_SET) -> int:
        base = {io.SEEK_SET: 0, io.SEEK_CUR: self._pos, io.SEEK_END: self._limit}[whence]
        self._pos = max(0, base + offset)
        return self._pos

    def readinto(self, buffer: Any) -> int:
        view = memoryview(buffer).cast("B")
        n = max(0, min(len(view), self._limit - self._pos))
        self._handle.seek(self._pos)
        got = self._handle.readinto(view[:n]) or 0
        self._pos += got
        return got

    def close(self) -> None:
        self._handle.close()
        super().close()


@contextmanager
def _captured_warnings() -> Iterator[list[str]]:
    """Collect (and silence) npTDMS log warnings emitted by this thread."""
    messages: list[str] = []
    ident = threading.get_ident()

    def keep(record: logging.LogRecord) -> bool:
        if record.thread == ident:
            messages.append(record.getMessage())
            return False
        return True

    loggers = list(log_manager.loggers.values())
    for logger in loggers:
        logger.addFilter(keep)
    try:
        yield messages
    finally:
        for logger in loggers:
            logger.removeFilter(keep)


@dataclass(frozen=True)
class TimeBase:
    """The time base of a set of channels (see the module docstring for the rules).

    Attributes:
        basis: ``waveform``, ``time_channel``, ``sample_rate`` or ``sample_index``.
        length: number of samples the channels should have (before any truncation).
        start_ns: absolute start, Unix ns (waveform with a real ``wf_start_time``), else None.
        increment_s: sample interval, s (waveform or configured rate), else None.
        offset_s: ``wf_start_offset``, s.
        time_channel: name of the timestamp channel used as time (``time_channel`` basis).
    """

    basis: str
    length: int
    start_ns: int | None = None
    increment_s: float | None = None
    offset_s: float = 0.0
    time_channel: str | None = None

    @property
    def reference(self) -> bytes:
        """``unix`` when the time is absolute, else ``relative``."""
        absolute = self.basis == "time_channel" or self.start_ns is not None
        return TIME_UNIX if absolute else TIME_RELATIVE

    def label(self) -> str:
        """Suffix naming a secondary stream: ``<rate>Hz`` or ``<n>samples``."""
        if self.increment_s:
            return f"{1.0 / self.increment_s:g}Hz"
        return f"{self.length}samples"

    def times(self, start: int, count: int) -> np.ndarray:
        """``time_ns`` of samples ``start .. start+count-1`` (not for the ``time_channel`` basis)."""
        k = np.arange(start, start + count, dtype=np.float64)
        if self.increment_s is None:
            return k.astype(np.int64)
        rel = np.rint(self.offset_s * 1e9 + k * (self.increment_s * 1e9)).astype(np.int64)
        return rel + (self.start_ns or 0)


@dataclass(frozen=True)
class StreamPlan:
    """One output stream of a group: its name, channels (file order) and time base."""

    name: str
    group: str
    channels: tuple[Any, ...]
    time_base: TimeBase


def _is_timestamp(channel: Any) -> bool:
    return channel.data_type is tdms_types.TimeStamp


def _start_ns(value: Any) -> int | None:
    """``wf_start_time`` -> Unix ns; None when absent or the zero (relative) timestamp."""
    if isinstance(value, TdmsTimestamp):
        if value.seconds == 0 and value.second_fractions == 0:
            return None
        return tdms_timestamp_ns(value.seconds, value.second_fractions)
    if isinstance(value, np.datetime64):
        return int(value.astype("datetime64[ns]").astype(np.int64))
    return None


def channel_time_base(channel: Any, length: int, time_channel: Any | None, rate_hz: float | None) -> TimeBase:
    """The time base of one channel (``length`` = its intended number of samples)."""
    props = channel.properties
    increment = props.get("wf_increment")
    if increment is not None and float(increment) > 0:
        return TimeBase(
            "waveform",
            length,
            start_ns=_start_ns(props.get("wf_start_time")),
            increment_s=float(increment),
            offset_s=float(props.get("wf_start_offset", 0.0)),
        )
    if time_channel is not None and len(time_channel) == length:
        return TimeBase("time_channel", length, time_channel=time_channel.name)
    if rate_hz:
        return TimeBase("sample_rate", length, increment_s=1.0 / float(rate_hz))
    return TimeBase("sample_index", length)


def plan_group(group: Any, lengths: dict[str, int], rate_hz: float | None) -> list[StreamPlan]:
    """Split a group's channels by time base and name the streams (rules in the module docstring).

    ``lengths`` maps channel path -> intended number of samples (data lost at a cut-off end counted).
    """
    channels = [ch for ch in group.channels() if lengths.get(ch.path, len(ch)) > 0]
    time_channel = next(
        (ch for ch in channels if _is_timestamp(ch) and "wf_increment" not in ch.properties), None
    )
    by_base: dict[TimeBase, list[Any]] = {}
    for ch in channels:
        if ch is time_channel:
            continue
        base = channel_time_base(ch, lengths.get(ch.path, len(ch)), time_channel, rate_hz)
        by_base.setdefault(base, []).append(ch)
    if time_channel is not None and not any(b.basis == "time_channel" for b in by_base):
        by_base[channel_time_base(time_channel, len(time_channel), None, rate_hz)] = [time_channel]
    if not by_base:
        return []
    main = max(by_base, key=lambda b: len(by_base[b]))
    plans = [StreamPlan(group.name, group.name, tuple(by_base[main]), main)]
    used = {group.name}
    for base, members in by_base.items():
        if base == main:
            continue
        name = stem = f"{group.name}@{base.label()}"
        n = 2
        while name in used:
            name, n = f"{stem}_{n}", n + 1
        used.add(name)
        plans.append(StreamPlan(name, group.name, tuple(members), base))
    return plans


def _unit(channel: Any) -> str:
    props = channel.properties
    return str(props.get("unit_string") or props.get("NI_UnitDescription") or "")


def _field(name: str, type_: pa.DataType, unit: str, source: str) -> pa.Field:
    return pa.field(name, type_, metadata={UNIT_KEY: unit.encode(), SOURCE_CHANNEL_KEY: source.encode()})


def _columns(channel: Any, values: Any) -> list[tuple[pa.Field, pa.Array]]:
    """Arrow column(s) of one channel's values."""
    unit, name = _unit(channel), channel.name
    if _is_timestamp(channel):
        ns = tdms_timestamps_ns(values.seconds, values.second_fractions)
        type_ = pa.timestamp("ns", tz="UTC")
        return [(_field(name, type_, unit, name), pa.array(ns, pa.int64()).cast(type_))]
    if channel.data_type is tdms_types.String:
        return [(_field(name, pa.string(), unit, name), pa.array(values, pa.string()))]
    values = np.asarray(values)
    if values.dtype.kind == "c":
        return [
            (_field(f"{name}.re", pa.float64(), unit, name), pa.array(values.real.astype(np.float64))),
            (_field(f"{name}.im", pa.float64(), unit, name), pa.array(values.imag.astype(np.float64))),
        ]
    arr = pa.array(values.astype(values.dtype.newbyteorder("="), copy=False))
    return [(_field(name, arr.type, unit, name), arr)]


def _table(plan: StreamPlan, start: int, count: int, path: Path) -> pa.Table:
    """Rows ``start .. start+count-1`` of one stream as an Arrow table."""
    base = plan.time_base
    fields: list[pa.Field] = []
    arrays: list[pa.Array] = []
    try:
        if base.basis == "time_channel":
            tch = next(ch for ch in plan.channels if ch.name == base.time_channel)
            raw = tch.read_data(start, count)
            times = tdms_timestamps_ns(raw.seconds, raw.second_fractions)
        else:
            times = base.times(start, count)
        source = base.time_channel or ""
        fields.append(
            pa.field(TIME_COLUMN, pa.int64(), metadata={UNIT_KEY: b"ns", SOURCE_CHANNEL_KEY: source})
        )
        arrays.append(pa.array(times, pa.int64()))
        for ch in plan.channels:
            if ch.name == base.time_channel:
                continue
            for field_, array in _columns(ch, ch.read_data(start, count)):
                fields.append(field_)
                arrays.append(array)
    except Exception as exc:  # npTDMS raises bare Exception for some damaged segments
        raise CorruptRecord(path, NAME, f"cannot read data of stream {plan.name!r}: {exc}") from exc
    metadata = {TIME_REFERENCE_KEY: base.reference, TIME_BASIS_KEY: base.basis.encode()}
    return pa.Table.from_arrays(arrays, schema=pa.schema(fields, metadata=metadata))


def can_read(path: Path) -> bool:
    """True when the file starts with the TDMS segment tag ``TDSm``."""
    try:
        with Path(path).open("rb") as handle:
            return handle.read(4) == TDMS_TAG
    except OSError:
        return False


def _open(path: Path, scan: SegmentScan) -> tuple[TdmsFile, io.BufferedReader | None]:
    """Open the metadata with npTDMS (only the intact part when a tag is bad).

    Returns the file and the bounded view it reads from (to close after the file), if any.
    """
    view = None if scan.bad_tag_at is None else io.BufferedReader(_BoundedFile(path, scan.good_end))
    with _captured_warnings():
        try:
            return TdmsFile.open(view or path, raw_timestamps=True), view
        except Exception as exc:  # npTDMS raises ValueError, KeyError, struct.error, bare Exception
            if view is not None:
                view.close()
            raise CorruptRecord(path, NAME, f"npTDMS cannot parse the segment metadata: {exc}") from exc


def _intended_lengths(tdms: TdmsFile) -> tuple[dict[str, int], dict[str, int]]:
    """Channel path -> intended samples, and -> samples lost in an incomplete final segment."""
    lengths = {ch.path: len(ch) for g in tdms.groups() for ch in g.channels()}
    lost: dict[str, int] = {}
    status = tdms.file_status
    for path, seg in (status.channel_statuses or {}).items():
        missing = int(seg.expected_length) - int(seg.read_length)
        if missing > 0:
            lost[path] = missing
            lengths[path] = lengths.get(path, 0) + missing
    return lengths, lost


def _damage_notices(path: Path, scan: SegmentScan, tdms: TdmsFile, lost: dict[str, int]) -> list[Notice]:
    notices = []
    if scan.bad_tag_at is not None:
        notices.append(
            Notice(
                path,
                NAME,
                f"segment lead-in at byte {scan.bad_tag_at} has a bad tag: kept the {scan.segments} segments "
                f"before it, lost the last {scan.size - scan.bad_tag_at} bytes of the file",
            )
        )
    if scan.cut_at is not None:
        read_segments = len(tdms._reader._segments or ())
        if read_segments < scan.segments or lost or read_segments == 0:
            detail = (
                f"lost {sum(lost.values())} samples ({len(lost)} channels) of it"
                if read_segments == scan.segments
                else "its metadata is incomplete, so all of its data were lost"
            )
        else:
            detail = "all of its samples were recovered"
        notices.append(
            Notice(
                path,
                NAME,
                f"file ends inside the segment starting at byte {scan.cut_at} (incomplete final segment, "
                f"{scan.size} bytes): kept the complete segments; {detail}",
            )
        )
    return notices


def read(path: Path, ctx: ReadContext) -> Iterator[Chunk]:
    """Yield the chunks of every stream of a TDMS file (see the module docstring)."""
    path = Path(path)
    scan = scan_segments(path)
    if scan.bad_tag_at == 0:
        raise CorruptRecord(path, NAME, "file does not start with the TDMS segment tag 'TDSm'", offset=0)
    if scan.segments == 0:
        raise TruncatedFile(path, NAME, "file ends inside the first segment's lead-in", offset=scan.size)
    tdms, view = _open(path, scan)
    warnings: list[str] = []
    try:
        lengths, lost = _intended_lengths(tdms)
        if not any(len(ch) for g in tdms.groups() for ch in g.channels()) and scan.cut_at is not None:
            raise TruncatedFile(path, NAME, "file ends before any complete channel data", offset=scan.cut_at)
        ctx.notices.extend(_damage_notices(path, scan, tdms, lost))
        rate_hz = ctx.options.get("tdms", {}).get("sample_rate_hz")
        chunk_rows = max(1, int(ctx.chunk_rows))
        for group in tdms.groups():
            for plan in plan_group(group, lengths, rate_hz):
                yield from _read_stream(path, plan, group, chunk_rows, ctx, warnings)
    finally:
        tdms.close()
        if view is not None:
            view.close()
        if warnings:
            ctx.notices.append(Notice(path, NAME, f"npTDMS: {warnings[0][:200]} ({len(warnings)} warnings)"))


def _read_stream(
    path: Path, plan: StreamPlan, group: Any, chunk_rows: int, ctx: ReadContext, warnings: list[str]
) -> Iterator[Chunk]:
    """Chunks of one stream; npTDMS warnings raised while reading go to ``warnings``."""
    members = list(plan.channels)
    if plan.time_base.basis == "time_channel":
        members.append(group[plan.time_base.time_channel])
        plan = StreamPlan(plan.name, plan.group, tuple(members), plan.time_base)
    unsupported = [ch for ch in members if _unsupported(ch)]
    if unsupported:
        ctx.notices.append(
            Notice(
                path,
                NAME,
                f"stream {plan.name!r}: skipped channels of unsupported data type "
                f"{[ch.name for ch in unsupported]}",
            )
        )
        members = [ch for ch in members if not _unsupported(ch)]
        plan = StreamPlan(plan.name, plan.group, tuple(members), plan.time_base)
    if not [ch for ch in members if ch.name != plan.time_base.time_channel]:
        return
    rows = min(len(ch) for ch in members)
    if rows < plan.time_base.length or any(len(ch) != rows for ch in members):
        ctx.notices.append(
            Notice(
                path,
                NAME,
                f"stream {plan.name!r}: channels cut short at the end of the file; kept {rows} "
                f"rows of {plan.time_base.length}",
            )
        )
    if plan.time_base.basis == "sample_index":
        ctx.notices.append(
            Notice(
                path,
                NAME,
                f"stream {plan.name!r} has no waveform timing and no time channel: time_ns is "
                "the sample index (set [tdms] sample_rate_hz in the config for relative time)",
            )
        )
    for start in range(0, rows, chunk_rows):
        with _captured_warnings() as found:
            table = _table(plan, start, min(chunk_rows, rows - start), path)
        warnings.extend(found)
        yield Chunk(plan.name, table)


def _unsupported(channel: Any) -> bool:
    """Data types with no Arrow counterpart (extended floats, void)."""
    if channel.data_type in (tdms_types.String, tdms_types.TimeStamp):
        return False
    dtype = channel.dtype
    return dtype.kind == "V" or (dtype.kind == "f" and dtype.itemsize > 8)


READER = Reader(
    name=NAME, suffixes=(".tdms",), can_read=can_read, read=read, version=f"npTDMS {NPTDMS_VERSION}"
)
