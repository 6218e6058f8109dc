"""NI TDMS reader (npTDMS), streaming the file in chunks of about ``ctx.chunk_rows`` rows.

Streams: one per group, named after the group, columns = channel names. When the channels of a
group have different time bases (``wf_start_time`` / ``wf_increment`` / ``wf_start_offset`` /
number of samples differ), the group gives one stream per time base: the time base with the most
channels (the first one on a tie) keeps the group name, the others are named
``<group>@<rate>Hz`` (``<group>@<n>samples`` when they have no rate or the rate of the group's
stream), with ``_2``, ``_3`` ... added where two of them would share a name.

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

Damage: a file cut short (LabVIEW stopped while writing) keeps every complete segment and, of the
incomplete last one, every value that lies whole in the bytes present: in contiguous data the
channels before the cut whole and the complete leading values of the channel it cuts, in
interleaved and DAQmx data the complete rows. What lies whole is worked out from the segment's own
lead-in and metadata (:mod:`ingest.readers.tdms_layout`) and checked against what npTDMS reads (the
smaller of the two is kept). Channels of a time base that end up with different lengths are split by
length as above (the channels of a stream always share their rows), a channel with no complete value
is left out; a cut file with no complete value raises :class:`~ingest.errors.TruncatedFile`. A bad
segment tag (lead-in) at byte 0 raises :class:`~ingest.errors.CorruptRecord` with the offset, a bad
tag further on keeps the segments before it; so does a lead-in whose raw data size is no whole number
of its chunks (a damaged size: the segments after it would be read as its data), at segment 1 a
:class:`~ingest.errors.CorruptRecord`. Metadata npTDMS cannot parse or channel properties it cannot
build a scaling from raise :class:`~ingest.errors.CorruptRecord`.

Losses (:class:`~ingest.model.Loss`, unit ``rows``): one per stream with fewer rows than announced and
one per channel left out (``stream`` = ``group/channel``), the first carried by the notice that says
what happened. Announced is, for a cut file, what the segments' headers promise, or the channels'
``wf_samples`` when that is more (LabVIEW writes it per write; more than the segments hold only when
segments are missing: the 50 % cut of a two-segment file is counted against the whole file); after a
bad tag, what all segments announce when the rest of the file is a clean chain of segments (else
``wf_samples``, else the bytes kept); for an intact file, the segments' headers (values npTDMS files
under no channel, e.g. a damaged object path, are lost). A channel of an unsupported data type is a
loss of its values. Progress: :meth:`~ingest.model.ReadContext.report_progress` with the bytes of raw
data read of those to read, every percent or so.
"""

from __future__ import annotations

import io
import logging
import struct
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
from nptdms import TdmsFile
from nptdms import types as tdms_types
from nptdms.log import log_manager
from nptdms.scaling import get_scaling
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
    Loss,
    Notice,
    ReadContext,
    Reader,
)
from ingest.readers.tdms_layout import LayoutError, Segment, read_segments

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
        bad_tag_at: offset of a lead-in whose tag is not ``TDSm`` (or whose size is damaged, see
            :func:`check_segment_sizes`), else None.
        cut_at: offset of the last segment when the file ends inside it, else None.
        damage: what is wrong with the lead-in at ``bad_tag_at``.
    """

    size: int
    segments: int
    good_end: int
    bad_tag_at: int | None = None
    cut_at: int | None = None
    damage: str = "has a bad tag"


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


def layout_of(path: Path, scan: SegmentScan) -> list[Segment] | None:
    """The segments up to ``scan.good_end`` with their layouts; None when the metadata uses something
    :mod:`ingest.readers.tdms_layout` does not interpret (the checks that need it are then skipped)."""
    try:
        return read_segments(path, scan.good_end)
    except LayoutError:
        return None


def check_segment_sizes(path: Path, scan: SegmentScan, segments: list[Segment] | None) -> SegmentScan:
    """``scan``, or, when a segment's lead-in gives a raw data size that is not a whole number of its
    chunks (a writer records whole chunks; a cut file keeps its size), the scan with that segment's
    lead-in as the damage: the segments before it are kept. A damaged first segment raises
    :class:`CorruptRecord` at its size."""
    for segment in segments or ():
        damage = _size_damage(segment)
        if not damage:
            continue
        if segment.number == 1:
            raise CorruptRecord(
                path, NAME, f"the lead-in of segment 1 {damage}", offset=segment.position + 12
            )
        return SegmentScan(
            scan.size, segment.number - 1, segment.position, bad_tag_at=segment.position, damage=damage
        )
    return scan


def _size_damage(segment: Segment) -> str:
    """Why the raw data size a segment's lead-in gives cannot be right ("" when it can)."""
    declared, chunk = segment.declared_bytes, segment.chunk_bytes
    if declared is None or not segment.metadata_complete:
        return ""
    if declared < 0:
        return f"puts its raw data {-declared:,} bytes after the next segment: its offsets are damaged"
    if chunk > 0 and declared % chunk:
        return (
            f"declares {declared:,} bytes of raw data, not a whole number of its {chunk:,}-byte chunks: "
            "its size is damaged"
        )
    return ""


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

    def label(self, main: TimeBase) -> str:
        """Suffix naming a secondary stream beside the group's stream ``main``: ``<rate>Hz``, or
        ``<n>samples`` when it has no rate or the same rate as ``main``."""
        if self.increment_s and self.increment_s != main.increment_s:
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


def channel_time_base(
    channel: Any, length: int, rate_hz: float | None, time_channel: Any | None = None, time_rows: int = 0
) -> TimeBase:
    """The time base of one channel with ``length`` readable samples.

    ``time_channel`` is the group's timestamp channel when it times this channel (same number of
    samples promised), ``time_rows`` its readable samples: the stream then has the shorter length.
    """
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
    if time_channel is not None:
        return TimeBase("time_channel", min(length, time_rows), time_channel=time_channel.name)
    if rate_hz:
        return TimeBase("sample_rate", length, increment_s=1.0 / float(rate_hz))
    return TimeBase("sample_index", length)


def plan_group(
    group: Any, rows: dict[str, int], promised: dict[str, int], rate_hz: float | None
) -> list[StreamPlan]:
    """Split a group's channels by time base and name the streams (rules in the module docstring).

    ``rows`` maps channel path -> samples that can be read (a channel with none, or of an
    unsupported type, is left out); ``promised`` -> samples the headers promise (a timestamp channel
    times the channels promised as many samples as itself).
    """

    def count(ch: Any, table: dict[str, int]) -> int:
        return table.get(ch.path, len(ch))

    channels = [ch for ch in group.channels() if count(ch, rows) > 0 and not _unsupported(ch)]
    time_channel = next(
        (ch for ch in channels if _is_timestamp(ch) and "wf_increment" not in ch.properties), None
    )
    by_base: dict[TimeBase, list[Any]] = {}
    for ch in channels:
        if ch is time_channel:
            continue
        timer = (
            time_channel if time_channel and count(ch, promised) == count(time_channel, promised) else None
        )
        base = channel_time_base(
            ch, count(ch, rows), rate_hz, timer, count(time_channel, rows) if timer else 0
        )
        by_base.setdefault(base, []).append(ch)
    if time_channel is not None and not any(b.basis == "time_channel" for b in by_base):
        by_base[channel_time_base(time_channel, count(time_channel, rows), rate_hz)] = [time_channel]
    if not by_base:
        return []
    main = max(by_base, key=lambda b: len(by_base[b]))
    plans = [StreamPlan(group.name, group.name, tuple(by_base[main]), main)]
    used = {group.name}
    for base, members in by_base.items():
        if base == main:
            continue
        name = stem = f"{group.name}@{base.label(main)}"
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


def _values(channel: Any, start: int, count: int, tails: dict[str, np.ndarray]) -> Any:
    """``count`` values of a channel from ``start``: npTDMS's, then its tail (see :class:`Recovery`)."""
    tail = tails.get(channel.path)
    if tail is None:
        return channel.read_data(start, count)
    n = len(channel)
    head = channel.read_data(start, min(count, n - start)) if start < n else tail[:0]
    return np.concatenate([head, tail[max(0, start - n) : start + count - n]])


def _table(plan: StreamPlan, start: int, count: int, path: Path, tails: dict[str, np.ndarray]) -> pa.Table:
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
            for field_, array in _columns(ch, _values(ch, start, count, tails)):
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


@dataclass(frozen=True)
class Recovery:
    """What a file that ends inside its last segment still holds.

    Attributes:
        headline: which segment is incomplete and how much of its raw data is present.
        readable: channel path -> samples that lie whole in the file and npTDMS reads.
        promised: channel path -> samples the file's headers promise.
        itemized: False when the lost segment's objects are unknown (the file ends inside its lead-in
            or metadata): the notice is the headline alone.
        tails: channel path -> the values after npTDMS's last one, read from the raw bytes (npTDMS
            reads nothing of a cut chunk that holds a string channel).
    """

    headline: str
    readable: dict[str, int]
    promised: dict[str, int]
    itemized: bool = True
    tails: dict[str, np.ndarray] = field(default_factory=dict)


def _nptdms_counts(tdms: TdmsFile) -> tuple[dict[str, int], dict[str, int]]:
    """Channel path -> samples npTDMS reads, and -> samples promised by npTDMS's account of the last
    segment."""
    lengths = {ch.path: len(ch) for g in tdms.groups() for ch in g.channels()}
    promised = dict(lengths)
    for path, seg in (tdms.file_status.channel_statuses or {}).items():
        promised[path] = promised.get(path, 0) + max(0, int(seg.expected_length) - int(seg.read_length))
    return lengths, promised


def _add(total: dict[str, int], more: dict[str, int]) -> dict[str, int]:
    for key, value in more.items():
        total[key] = total.get(key, 0) + value
    return total


def _tails(
    path: Path, tdms: TdmsFile, last: Segment, present: int, lengths: dict[str, int], readable: dict[str, int]
) -> dict[str, np.ndarray]:
    """The values of the cut chunk of contiguous data that npTDMS leaves unread although they lie
    whole in the file: plain numeric channels without scaling, read as npTDMS reads raw values."""
    channels = {ch.path: (g, ch) for g in tdms.groups() for ch in g.channels()}
    tails: dict[str, np.ndarray] = {}
    with path.open("rb") as handle:
        for key, (offset, whole) in last.cut_chunk(present).items():
            if key not in channels or lengths[key] + whole != readable.get(key):
                continue
            group, channel = channels[key]
            nptype = channel.data_type.nptype
            if nptype is None or get_scaling(channel.properties, group.properties, tdms.properties):
                continue
            dtype = nptype.newbyteorder(last.endian)
            handle.seek(offset)
            tails[key] = np.frombuffer(handle.read(whole * dtype.itemsize), dtype)
    return tails


def _layout_counts(last: Segment, earlier: list[Segment], size: int) -> tuple[str, dict, dict]:
    """Headline, readable and promised samples per channel path, from the segments' own layout."""
    prior: dict[str, int] = {}
    for seg in earlier:
        _add(prior, seg.values_in(seg.declared_bytes or 0))
    present = max(0, size - last.data_start)
    promised_bytes = last.promised_bytes(present)
    readable = _add(dict(prior), last.values_in(min(present, promised_bytes)))
    promised = _add(dict(prior), last.values_in(promised_bytes))
    unrecorded = "" if last.declared_bytes is not None else "; the lead-in records no segment size"
    headline = (
        f"segment {last.number} of {last.number} incomplete "
        f"({present:,} of {promised_bytes:,} bytes of raw data{unrecorded})"
    )
    return headline, readable, promised


def _complete_before(count: int) -> str:
    """``; the 2 segments before it are complete`` (nothing when there are none)."""
    if count <= 0:
        return ""
    return (
        "; the segment before it is complete"
        if count == 1
        else f"; the {count} segments before it are complete"
    )


def recover_cut_segment(path: Path, scan: SegmentScan, tdms: TdmsFile) -> Recovery:
    """What ``path`` holds when it ends inside its last segment (``scan.cut_at`` is set): the
    segments' layout decides what lies whole, npTDMS's counts bound it (the smaller is kept), and
    the whole values of a cut chunk npTDMS does not read are read as tails."""
    lengths, by_nptdms = _nptdms_counts(tdms)
    if scan.cut_at is not None and scan.cut_at + LEAD_IN_BYTES > scan.size:
        headline = (
            f"the file ends inside the lead-in of segment {scan.segments + 1} ({scan.size - scan.cut_at} "
            f"of {LEAD_IN_BYTES} bytes at byte {scan.cut_at:,}){_complete_before(scan.segments)}"
        )
        return Recovery(headline, lengths, lengths, itemized=False)
    try:
        segments = read_segments(path, scan.size)
    except LayoutError as exc:
        headline = (
            f"segment {scan.segments} of {scan.segments} incomplete (the file ends at byte {scan.size:,}; "
            f"counts by npTDMS, the layout could not be checked: {exc})"
        )
        return Recovery(headline, lengths, by_nptdms)
    last = segments[-1]
    if not last.metadata_complete:
        lost = "raw data" if last.declared_bytes is None else f"{last.declared_bytes:,} bytes of raw data"
        headline = (
            f"segment {last.number} of {last.number} incomplete (the file ends inside its metadata at byte "
            f"{scan.size:,}): its {lost} cannot be read{_complete_before(last.number - 1)}"
        )
        return Recovery(headline, lengths, lengths, itemized=False)
    headline, readable, promised = _layout_counts(last, segments[:-1], scan.size)
    tails = _tails(path, tdms, last, max(0, scan.size - last.data_start), lengths, readable)
    return Recovery(
        headline,
        {p: min(n, readable.get(p, n)) + len(tails.get(p, ())) for p, n in lengths.items()},
        {p: max(promised.get(p, n), n) for p, n in lengths.items()},
        tails=tails,
    )


def _channel_list(names: list[str]) -> str:
    """Channel names for a notice: all of up to 6, else the first two, the last and the count."""
    if len(names) <= 6:
        return ", ".join(names)
    return f"{names[0]}, {names[1]} … {names[-1]} ({len(names)} channels)"


def _kept_rows(tdms: TdmsFile, plans: list[StreamPlan]) -> dict[str, int]:
    """Channel path -> rows it has in the output streams (a time channel: as the time of its streams)."""
    kept: dict[str, int] = {}
    for plan in plans:
        for ch in plan.channels:
            kept[ch.path] = plan.time_base.length
        if plan.time_base.time_channel is not None:
            timer = tdms[plan.group][plan.time_base.time_channel].path
            kept[timer] = max(kept.get(timer, 0), plan.time_base.length)
    return kept


def _wf_samples(channel: Any) -> int:
    """The channel's ``wf_samples`` property (samples of the waveform written), 0 when absent or bogus."""
    value = channel.properties.get("wf_samples", 0)
    return int(value) if isinstance(value, int | np.integer) and value > 0 else 0


def announced_rows(tdms: TdmsFile, promised: dict[str, int], wf_samples: bool = True) -> dict[str, int]:
    """Channel path -> rows the file announces: what its segments' headers promise (``promised``, else
    npTDMS's count) or, with ``wf_samples`` (for a damaged file), the channel's ``wf_samples`` when that
    is more (LabVIEW writes it per write, so it exceeds the segments' count only when segments are
    missing; an intact file is not judged by it, a damaged property would make a loss up)."""
    return {
        ch.path: max(promised.get(ch.path, len(ch)), _wf_samples(ch) if wf_samples else 0)
        for group in tdms.groups()
        for ch in group.channels()
        if not _unsupported(ch)
    }


def stream_losses(tdms: TdmsFile, plans: list[StreamPlan], announced: dict[str, int]) -> list[Loss]:
    """One :class:`Loss` per output stream with fewer rows than its channels announce, then one per
    channel left out for want of a complete value (``stream`` = ``group/channel``)."""
    losses = []
    kept = _kept_rows(tdms, plans)
    for plan in plans:
        paths = [ch.path for ch in plan.channels]
        if plan.time_base.time_channel is not None:
            paths.append(tdms[plan.group][plan.time_base.time_channel].path)
        expected = max(announced.get(p, 0) for p in paths)
        if plan.time_base.length < expected:
            losses.append(Loss("rows", plan.time_base.length, expected, plan.name))
    for group in tdms.groups():
        for ch in group.channels():
            if ch.path not in kept and announced.get(ch.path, 0) > 0:
                losses.append(Loss("rows", 0, announced[ch.path], f"{group.name}/{ch.name}"))
    return losses


def _wf_note(tdms: TdmsFile, promised: dict[str, int]) -> str:
    """``; wf_samples announces 10000 rows`` when a channel's ``wf_samples`` is more than its segments."""
    more = [
        _wf_samples(ch)
        for g in tdms.groups()
        for ch in g.channels()
        if _wf_samples(ch) > promised.get(ch.path, len(ch))
    ]
    return f"; wf_samples announces up to {max(more)} rows per channel" if more else ""


def _cut_message(
    tdms: TdmsFile, recovery: Recovery, plans: list[StreamPlan], announced: dict[str, int]
) -> str:
    """The headline, then rows kept of rows announced, by channel (channels with equal counts together,
    in file order)."""
    kept = _kept_rows(tdms, plans)
    headline = recovery.headline + _wf_note(tdms, recovery.promised)
    classes: dict[tuple[int, int], list[str]] = {}
    for group in tdms.groups():
        for ch in group.channels():
            expected = announced.get(ch.path, 0)
            if expected:
                classes.setdefault((kept.get(ch.path, 0), expected), []).append(f"{group.name}/{ch.name}")
    if not classes or (not recovery.itemized and all(k == n for k, n in classes)):
        return headline
    total_kept = sum(k * len(names) for (k, _), names in classes.items())
    total = sum(n * len(names) for (_, n), names in classes.items())
    channels = sum(len(names) for names in classes.values())
    detail = "; ".join(f"{k} of {n} rows of {_channel_list(names)}" for (k, n), names in classes.items())
    lost = f", {total - total_kept} lost" if total > total_kept else ""
    return f"{headline}: kept {total_kept} of {total} values of {channels} channels{lost}: {detail}"


def _loss_notices(path: Path, message: str, losses: list[Loss], follow_up: str) -> list[Notice]:
    """The summary notice (carrying the first loss), then one notice per further loss."""
    first = Notice(path, NAME, message, losses[0] if losses else None)
    return [first, *(Notice(path, NAME, f"{follow_up}: {loss.describe()}", loss) for loss in losses[1:])]


def cut_notices(
    path: Path, scan: SegmentScan, tdms: TdmsFile, recovery: Recovery, plans: list[StreamPlan]
) -> list[Notice]:
    """The notices of a file cut inside its last segment: rows kept of rows announced per stream; when
    the lost segment's objects are unknown and nothing announces rows, the bytes kept."""
    announced = announced_rows(tdms, recovery.promised)
    losses = stream_losses(tdms, plans, announced)
    if not losses and not recovery.itemized:
        losses = [Loss("bytes", scan.cut_at or 0, None)]
    message = _cut_message(tdms, recovery, plans, announced)
    return _loss_notices(path, message, losses, "the file is cut short")


def bad_tag_notices(path: Path, scan: SegmentScan, tdms: TdmsFile, plans: list[StreamPlan]) -> list[Notice]:
    """The notices of a file with a bad segment tag: rows kept per stream of those the whole file's
    segments announce (read past the bad tag when the rest of the file is a clean chain of segments),
    else of those ``wf_samples`` announces, else the bytes kept."""
    past = _counts_past_bad_tag(path, scan.size)
    announced = announced_rows(tdms, past or {})
    losses = stream_losses(tdms, plans, announced)
    if not losses:
        losses = [Loss("bytes", scan.bad_tag_at or 0, scan.size)]
    counted = " (counted from the segments after it)" if past else ""
    message = (
        f"segment lead-in at byte {scan.bad_tag_at} {scan.damage}: kept the {scan.segments} segments "
        f"before it, lost the last {scan.size - (scan.bad_tag_at or 0)} bytes of the file{counted}"
    )
    return _loss_notices(path, message, losses, "after the damaged segment lead-in")


def _lengths(tdms: TdmsFile) -> dict[str, int]:
    """Channel path -> values npTDMS reads."""
    return {ch.path: len(ch) for g in tdms.groups() for ch in g.channels()}


def _segment_values(segments: list[Segment]) -> dict[str, int]:
    """Object path -> values the segments' headers announce (whole segments)."""
    counts: dict[str, int] = {}
    for seg in segments:
        _add(counts, seg.values_in(seg.declared_bytes or 0))
    return counts


def count_notices(
    path: Path, tdms: TdmsFile, plans: list[StreamPlan], segments: list[Segment]
) -> list[Notice]:
    """For a file whose segments are all whole: a loss per stream that has fewer rows than its segments'
    headers announce, and per object with values that npTDMS reads as no channel (a damaged path)."""
    counts = _segment_values(segments)
    channels = {ch.path for g in tdms.groups() for ch in g.channels()}
    announced = announced_rows(tdms, {p: max(n, counts.get(p, 0)) for p, n in _lengths(tdms).items()}, False)
    losses = stream_losses(tdms, plans, announced)
    losses += [Loss("rows", 0, n, p) for p, n in counts.items() if n and p not in channels]
    if not losses:
        return []
    message = f"the segments' headers announce more values than could be read: {losses[0].describe()}"
    return _loss_notices(path, message, losses, "the segments' headers announce more")


def _counts_past_bad_tag(path: Path, size: int) -> dict[str, int] | None:
    """Channel path -> values the file's segments hold when read past a bad tag: only when every
    segment after it is whole and the last ends exactly at the end of the file (else None)."""
    try:
        segments = read_segments(path, size, lenient_tags=True)
    except LayoutError:
        return None
    last = segments[-1] if segments else None
    if last is None or last.declared_bytes is None or last.data_start + last.declared_bytes != size:
        return None
    return _segment_values(segments)


def _planned(path: Path, tdms: TdmsFile, recovery: Recovery | None, ctx: ReadContext) -> list[StreamPlan]:
    """:func:`_plan_streams`; damaged channel properties (npTDMS builds the scaling from them) raise
    :class:`CorruptRecord`."""
    try:
        return _plan_streams(path, tdms, recovery, ctx)
    except (KeyError, ValueError, TypeError) as exc:
        raise CorruptRecord(
            path, NAME, f"the channel properties are damaged: {type(exc).__name__}: {exc}"
        ) from exc


def _plan_streams(
    path: Path, tdms: TdmsFile, recovery: Recovery | None, ctx: ReadContext
) -> list[StreamPlan]:
    """The streams of every group, in file order (unsupported channels left out with a notice)."""
    rows = recovery.readable if recovery else {}
    promised = recovery.promised if recovery else {}
    rate_hz = ctx.options.get("tdms", {}).get("sample_rate_hz")
    plans: list[StreamPlan] = []
    for group in tdms.groups():
        ctx.notices.extend(
            _unsupported_notice(path, group, ch, rows) for ch in group.channels() if _unsupported(ch)
        )
        plans.extend(plan_group(group, rows, promised, rate_hz))
    return plans


def _unsupported_notice(path: Path, group: Any, channel: Any, rows: dict[str, int]) -> Notice:
    """A channel of a data type with no Arrow counterpart is left out: its values are a loss."""
    values = rows.get(channel.path, len(channel))
    loss = Loss("rows", 0, values, f"{group.name}/{channel.name}") if values else None
    message = (
        f"group {group.name!r}: skipped channel {channel.name!r} of unsupported data type {channel.dtype}"
    )
    return Notice(path, NAME, message + (f": {loss.describe()}" if loss else ""), loss)


@dataclass
class _Progress:
    """Bytes of raw data read of those to read (by the channels' value sizes), reported to the
    context every percent or so and at the end."""

    ctx: ReadContext
    total: int
    done: int = 0
    reported: int = 0

    @staticmethod
    def row_bytes(plan: StreamPlan) -> int:
        """Bytes of one row of a stream's channels as stored (8 for strings and DAQmx raw data)."""
        return sum(getattr(ch.data_type, "size", None) or 8 for ch in plan.channels)

    @classmethod
    def of(cls, ctx: ReadContext, plans: list[StreamPlan]) -> _Progress:
        return cls(ctx, sum(cls.row_bytes(p) * p.time_base.length for p in plans))

    def advance(self, plan: StreamPlan, rows: int) -> None:
        self.done += self.row_bytes(plan) * rows
        if self.done >= self.total or self.done - self.reported >= self.total / 100:
            self.ctx.report_progress(self.done, self.total)
            self.reported = self.done


@dataclass
class _Reading:
    """What the streams of one file are read with: the context, chunk size (rows), progress, the
    values read beyond npTDMS (see :class:`Recovery`) and the npTDMS warnings collected."""

    path: Path
    ctx: ReadContext
    chunk_rows: int
    progress: _Progress
    tails: dict[str, np.ndarray]
    warnings: list[str]


def read(path: Path, ctx: ReadContext) -> Iterator[Chunk]:
    """Yield the chunks of every stream of a TDMS file (see the module docstring)."""
    path = Path(path)
    scan = scan_segments(path)
    if scan.bad_tag_at == 0:
        raise CorruptRecord(path, NAME, "file does not start with the TDMS segment tag 'TDSm'", offset=0)
    if scan.segments == 0:
        raise TruncatedFile(path, NAME, "file ends inside the first segment's lead-in", offset=scan.size)
    segments = layout_of(path, scan)
    scan = check_segment_sizes(path, scan, segments)
    tdms, view = _open(path, scan)
    warnings: list[str] = []
    try:
        recovery = recover_cut_segment(path, scan, tdms) if scan.cut_at is not None else None
        plans = _planned(path, tdms, recovery, ctx)
        if recovery is not None:
            notices = cut_notices(path, scan, tdms, recovery, plans)
            if not plans:
                raise TruncatedFile(path, NAME, f"no rows could be read: {notices[0].message}")
            ctx.notices.extend(notices)
        if scan.bad_tag_at is not None:
            ctx.notices.extend(bad_tag_notices(path, scan, tdms, plans))
        if recovery is None and scan.bad_tag_at is None and segments is not None:
            ctx.notices.extend(count_notices(path, tdms, plans, segments))
        chunk_rows = max(1, int(ctx.chunk_rows))
        tails = recovery.tails if recovery else {}
        reading = _Reading(path, ctx, chunk_rows, _Progress.of(ctx, plans), tails, warnings)
        for plan in plans:
            yield from _read_stream(plan, tdms[plan.group], reading)
    finally:
        tdms.close()
        if view is not None:
            view.close()
        if warnings:
            ctx.notices.append(Notice(path, NAME, f"npTDMS: {warnings[0][:200]} ({len(warnings)} warnings)"))


def _read_stream(plan: StreamPlan, group: Any, reading: _Reading) -> Iterator[Chunk]:
    """Chunks of one stream (``plan.time_base.length`` rows)."""
    if plan.time_base.basis == "sample_index":
        reading.ctx.notices.append(
            Notice(
                reading.path,
                NAME,
                f"stream {plan.name!r} has no waveform timing and no time channel: time_ns is "
                "the sample index (set [tdms] sample_rate_hz in the config for relative time)",
            )
        )
    members = plan
    if plan.time_base.basis == "time_channel":
        timer = group[plan.time_base.time_channel]
        members = StreamPlan(plan.name, plan.group, (*plan.channels, timer), plan.time_base)
    rows = plan.time_base.length
    for start in range(0, rows, reading.chunk_rows):
        count = min(reading.chunk_rows, rows - start)
        with _captured_warnings() as found:
            table = _table(members, start, count, reading.path, reading.tails)
        reading.warnings.extend(found)
        reading.progress.advance(plan, count)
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
