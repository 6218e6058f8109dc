"""ASAM MDF reader (asammdf): measurement channel groups, and CAN bus logging as ``can_raw``.

Streams: one per channel group with samples, named after the group's acquisition name, else its
acquisition source name, else the text of its comment, else ``group_<index>``; a name already used in
the file gets ``_2``, ``_3`` ... Columns are the channel names (a name repeated in a group gets
``_2`` ...); the master channel becomes ``time_ns``.

Time: ``time_ns`` = header start time (``abs_time``, Unix ns, exact) + round(master seconds x 1e9),
``time_reference`` = ``unix``. When the header says its start is local time without a UTC offset,
the start is taken as UTC and a notice says so. A group whose master is not time (angle, distance,
index) gets ``relative`` time from its master values (master unit x 1e9).

Values are physical (asammdf applies the conversions). A channel with a value-to-text conversion
(value / range to text, bit-field text) gives two columns: ``<name>`` with the raw numeric value
and ``<name>.text`` with the converted text (numbers the conversion returns written as text).
Strings are decoded by their MDF data type (Latin-1, UTF-8, UTF-16 LE / BE), up to the first NUL;
byte arrays become binary columns; fixed-size array channels are flattened to ``<name>.0``,
``<name>.1`` ... (C order), their axes to ``<name>.<axis>.0`` ...; a structure channel whose members
are channels of the group is not repeated (the members are the columns).

Bus logging (ASAM MDF bus logging, e.g. CANedge): the groups holding ``CAN_DataFrame``,
``CAN_RemoteFrame`` or ``CAN_ErrorFrame`` frames become one ``can_raw`` stream
(:data:`~ingest.model.CAN_RAW_SCHEMA`, frames of all groups sorted by time); when
``ctx.dbc_paths`` is set, the frames are also decoded with :class:`ingest.can.dbc.DbcDecoder` (rows of
every bus in one stream per message, told apart by ``bus``), and the accounting of the decoding goes to
``ctx.can_decoding``. Progress (``ctx.report_progress``) counts records: those of each group read,
then each chunk of CAN frames decoded.

Memory: asammdf reads one channel group at a time; chunks of ``ctx.chunk_rows`` rows are then
yielded from it. Sizes from the file are checked before asammdf is given the file
(:mod:`ingest.readers.mdf_layout`): a compressed block claiming more than its compression can give
raises :class:`~ingest.errors.CorruptRecord` at its offset; asammdf is asked for no more records than
the data bytes present hold; a channel whose bytes lie outside its group's records (asammdf would read
past each record) is left out, or its group when it is the time or a CAN group.

Damage: a file asammdf cannot open raises :class:`~ingest.errors.TruncatedFile` (when the file is
shorter than a block it links to says) or :class:`~ingest.errors.CorruptRecord`. What is read is
counted against what the file announces (:mod:`ingest.readers.mdf_accounting`): one
:class:`~ingest.model.Loss` per stream that lost rows (``can_raw``: CAN frames of all bus-logging
groups), per channel left out, or (channels not found) in record bytes. A group cut short keeps what
asammdf reads; a group whose compressed blocks are damaged is read without them; a group that cannot
be read at all is skipped with its loss while other groups give rows (else its error is raised).
"""

from __future__ import annotations

import contextlib
import gc
import io
import logging
import re
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
from asammdf import MDF
from asammdf.blocks import v4_constants as v4c
from asammdf.version import __version__ as ASAMMDF_VERSION

from ingest.errors import CorruptRecord, IngestError, TruncatedFile
from ingest.model import (
    CAN_RAW_SCHEMA,
    CAN_RAW_STREAM,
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
from ingest.readers.mdf_accounting import Announced, Announcer, Tally, damaged_blocks
from ingest.readers.mdf_layout import covered_bytes, read_layout
from ingest.readers.sniff import starts_with

NAME = "mdf"
MDF_MAGICS = (b"MDF     ", b"UnFinMF ")  # finalised / unfinalised (e.g. CANedge while logging)
CAN_FRAME_TYPES = ("CAN_DataFrame", "CAN_RemoteFrame", "CAN_ErrorFrame")
CAN_ID_MASK = 0x1FFF_FFFF
CAN_EXTENDED_BIT = 0x8000_0000
CAN_FD_LENGTHS = np.array([0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64], dtype=np.int64)
_TIME_FLAG_LOCAL = 1
_SYNC_TIME = 1
_STRING_CODECS = {
    v4c.DATA_TYPE_STRING_LATIN_1: "latin-1",
    v4c.DATA_TYPE_STRING_UTF_8: "utf-8",
    v4c.DATA_TYPE_STRING_UTF_16_LE: "utf-16-le",
    v4c.DATA_TYPE_STRING_UTF_16_BE: "utf-16-be",
}
_NUMERIC_TYPES = (
    v4c.DATA_TYPE_UNSIGNED_INTEL,
    v4c.DATA_TYPE_UNSIGNED_MOTOROLA,
    v4c.DATA_TYPE_SIGNED_INTEL,
    v4c.DATA_TYPE_SIGNED_MOTOROLA,
    v4c.DATA_TYPE_REAL_INTEL,
    v4c.DATA_TYPE_REAL_MOTOROLA,
)
_MASTER_TYPES = (v4c.CHANNEL_TYPE_MASTER, v4c.CHANNEL_TYPE_VIRTUAL_MASTER)
_MISMATCH_RE = re.compile(r"length mismatch \((\d+) vs (\d+)\)")
_TX_RE = re.compile(r"<TX>(.*?)</TX>", re.DOTALL)


@contextmanager
def _captured_warnings() -> Iterator[list[str]]:
    """Collect (and silence) asammdf log records emitted by this thread."""
    messages: list[str] = []
    ident = threading.get_ident()
    logger = logging.getLogger("asammdf")

    def keep(record: logging.LogRecord) -> bool:
        if record.thread == ident:
            messages.append(record.getMessage())
            return False
        return True

    logger.addFilter(keep)
    try:
        yield messages
    finally:
        logger.removeFilter(keep)


def can_read(path: Path) -> bool:
    """True when the file starts with an MDF identification block (``MDF     `` or ``UnFinMF ``)."""
    return starts_with(path, *MDF_MAGICS)


def _field(name: str, type_: pa.DataType, unit: str, source: str) -> pa.Field:
    return pa.field(name, type_, metadata={UNIT_KEY: unit.encode(), SOURCE_CHANNEL_KEY: source.encode()})


def comment_text(comment: str) -> str:
    """The plain text of an MDF comment (the ``<TX>`` element of an XML comment)."""
    comment = (comment or "").strip()
    if comment.startswith("<"):
        found = _TX_RE.search(comment)
        return found.group(1).strip() if found else ""
    return comment


def group_name(group: Any, index: int) -> str:
    """Stream name of a channel group (before making it unique)."""
    cg = group.channel_group
    source = cg.acq_source.name if cg.acq_source is not None else ""
    return (
        (cg.acq_name or "").strip() or (source or "").strip() or comment_text(cg.comment) or f"group_{index}"
    )


def unique(name: str, used: set[str]) -> str:
    """``name``, or ``name_2``, ``name_3`` ... when already in ``used`` (which is updated)."""
    candidate, n = name, 2
    while candidate in used:
        candidate, n = f"{name}_{n}", n + 1
    used.add(candidate)
    return candidate


def start_time_ns(mdf: MDF) -> tuple[int, bool]:
    """Header start time as Unix ns, and whether the header marks it as local time."""
    header = mdf.header
    abs_time = getattr(header, "abs_time", None)
    local = bool(getattr(header, "time_flags", 0) & _TIME_FLAG_LOCAL)
    if abs_time is not None:
        return int(abs_time), local
    start = header.start_time
    return int(np.datetime64(start.replace(tzinfo=None), "ns").astype(np.int64)), start.tzinfo is None


def _cut_at_nul(units: np.ndarray) -> np.ndarray:
    """Zero every code unit from the first NUL of each row on (``units``: 2-D, one row per string)."""
    nul = units == 0
    first = np.where(nul.any(axis=1), nul.argmax(axis=1), units.shape[1])
    return np.where(np.arange(units.shape[1])[None, :] < first[:, None], units, 0)


def decode_strings(samples: np.ndarray, data_type: int) -> pa.Array:
    """Fixed-size or variable-length encoded strings -> Arrow strings (cut at the first NUL)."""
    codec = _STRING_CODECS.get(data_type, "utf-8")
    n = len(samples)
    if samples.dtype.kind == "S" and samples.dtype.itemsize > 0:
        width = samples.dtype.itemsize
        if codec.startswith("utf-16"):
            width += width % 2
            raw = np.frombuffer(np.ascontiguousarray(samples.astype(f"S{width}")).tobytes(), dtype=np.uint8)
            units = raw.reshape(n, width).view(">u2" if codec.endswith("be") else "<u2")
            if not ((units >= 0xD800) & (units <= 0xDFFF)).any():
                code_points = _cut_at_nul(units.astype(np.uint32))
                return pa.array(
                    np.ascontiguousarray(code_points).view(f"U{width // 2}").reshape(n), pa.string()
                )
        else:
            raw = np.frombuffer(np.ascontiguousarray(samples).tobytes(), dtype=np.uint8).reshape(n, width)
            cut = np.ascontiguousarray(_cut_at_nul(raw).astype(np.uint8)).view(f"S{width}").reshape(n)
            if codec == "latin-1":
                return pa.array(np.char.decode(cut, "latin-1"), pa.string())
            try:
                return pa.array(cut, pa.binary()).cast(pa.string())
            except pa.ArrowInvalid:
                return pa.array(np.char.decode(cut, codec, errors="replace"), pa.string())
    values = [
        bytes(v).split(b"\x00", 1)[0].decode(codec, errors="replace")
        if isinstance(v, bytes | bytearray)
        else str(v)
        for v in samples
    ]
    return pa.array(values, pa.string())


def binary_rows(data: np.ndarray, lengths: np.ndarray | None = None) -> pa.Array:
    """Byte rows -> Arrow binary, each row cut to ``lengths`` bytes (vectorised).

    ``data`` is a 2-D uint8 array (fixed width), a 1-D ``S``/``V`` array, or an object array of bytes.
    """
    n = len(data)
    if data.dtype == object:
        parts = [bytes(v) for v in data]
        blob = np.frombuffer(b"".join(parts), dtype=np.uint8)
        have = np.fromiter(map(len, parts), dtype=np.int64, count=n)
        starts = np.concatenate([[0], np.cumsum(have)[:-1]]) if n else np.zeros(0, np.int64)
        keep_len = have if lengths is None else np.minimum(have, lengths)
        pos = np.arange(blob.size) - np.repeat(starts, have)
        flat = blob[pos < np.repeat(keep_len, have)]
    else:
        if data.ndim == 1:
            data = np.frombuffer(np.ascontiguousarray(data).tobytes(), dtype=np.uint8).reshape(n, -1)
        data = np.ascontiguousarray(data, dtype=np.uint8)
        width = data.shape[1] if data.ndim == 2 else 0
        keep_len = np.full(n, width, np.int64) if lengths is None else np.clip(lengths, 0, width)
        flat = data[np.arange(width)[None, :] < keep_len[:, None]]
    offsets = np.concatenate([[0], np.cumsum(keep_len)]).astype(np.int32)
    return pa.BinaryArray.from_buffers(pa.binary(), n, [None, pa.py_buffer(offsets), pa.py_buffer(flat)])


def _flatten(name: str, values: np.ndarray) -> list[tuple[str, np.ndarray]]:
    """``name`` -> values, or ``name.k`` -> values for array samples (C order); native byte order."""
    values = values.astype(values.dtype.newbyteorder("="), copy=False)
    if values.ndim <= 1:
        return [(name, values)]
    flat = values.reshape(len(values), -1)
    return [(f"{name}.{k}", np.ascontiguousarray(flat[:, k])) for k in range(flat.shape[1])]


@dataclass(frozen=True)
class Column:
    """One output column of a channel: name, unit, source channel and values."""

    name: str
    unit: str
    source: str
    values: pa.Array


def channel_columns(channel: Any, signal: Any, raw: Any | None, siblings: set[str]) -> list[Column]:
    """The output columns of one channel (rules in the module docstring)."""
    name, unit = signal.name, signal.unit or channel.unit or ""
    samples = signal.samples
    if samples.dtype.names:
        out = []
        for field_name in samples.dtype.names:
            if field_name in siblings and field_name != name:
                continue
            base = name if field_name == name else f"{name}.{field_name}"
            for col, values in _flatten(base, samples[field_name]):
                out.append(Column(col, unit, name, pa.array(values)))
        return out
    if channel.data_type in _STRING_CODECS and samples.dtype.kind in "SO":
        return [Column(name, unit, name, decode_strings(samples, channel.data_type))]
    if channel.data_type in (v4c.DATA_TYPE_BYTEARRAY, v4c.DATA_TYPE_MIME_SAMPLE, v4c.DATA_TYPE_MIME_STREAM):
        return [Column(name, unit, name, binary_rows(samples))]
    if samples.dtype.kind in "SUO" and raw is not None and channel.data_type in _NUMERIC_TYPES:
        text_arr = decode_strings(samples, v4c.DATA_TYPE_STRING_UTF_8)
        cols = [Column(col, unit, name, pa.array(v)) for col, v in _flatten(name, raw.samples)]
        return [*cols, Column(f"{name}.text", "", name, text_arr)]
    if samples.dtype.kind in "SO":
        return [Column(name, unit, name, decode_strings(samples, v4c.DATA_TYPE_STRING_UTF_8))]
    return [Column(col, unit, name, pa.array(values)) for col, values in _flatten(name, samples)]


def _master_index(group: Any) -> int | None:
    return next((i for i, ch in enumerate(group.channels) if ch.channel_type in _MASTER_TYPES), None)


def _select(
    mdf: MDF, index: int, channel_indexes: list[int], records: int | None, raw: bool = False
) -> list[Any]:
    channels = [(None, index, j) for j in channel_indexes]
    return mdf.select(channels, raw=raw, copy_master=False, record_count=records)


def group_table(
    mdf: MDF, index: int, start_ns: int, records: int | None = None, skip: frozenset[int] = frozenset()
) -> pa.Table:
    """One measurement channel group as a table (``time_ns`` first), physical values.

    ``records`` limits the number of records read (None: all); ``skip``: channel indexes left out.
    """
    group = mdf.groups[index]
    master = _master_index(group)
    indexes = [j for j in range(len(group.channels)) if j != master and j not in skip]
    signals = _select(mdf, index, indexes, records)
    text_idx = [
        j
        for j, s in zip(indexes, signals, strict=True)
        if s.samples.dtype.kind in "SUO" and not s.samples.dtype.names
    ]
    raws = (
        dict(zip(text_idx, _select(mdf, index, text_idx, records, raw=True), strict=True)) if text_idx else {}
    )
    siblings = {group.channels[j].name for j in indexes}
    if signals:
        seconds = np.asarray(signals[0].timestamps, dtype=np.float64)
    else:
        seconds = np.asarray(mdf.get_master(index, record_count=records), dtype=np.float64)
    is_time = master is None or group.channels[master].sync_type in (0, _SYNC_TIME)
    times = np.rint(seconds * 1e9).astype(np.int64) + (start_ns if is_time else 0)
    fields = [pa.field(TIME_COLUMN, pa.int64(), metadata={UNIT_KEY: b"ns", SOURCE_CHANNEL_KEY: b""})]
    arrays: list[pa.Array] = [pa.array(times, pa.int64())]
    used = {TIME_COLUMN}
    for j, signal in zip(indexes, signals, strict=True):
        for col in channel_columns(group.channels[j], signal, raws.get(j), siblings):
            fields.append(_field(unique(col.name, used), col.values.type, col.unit, col.source))
            arrays.append(col.values)
    metadata = {TIME_REFERENCE_KEY: TIME_UNIX if is_time else TIME_RELATIVE}
    return pa.Table.from_arrays(arrays, schema=pa.schema(fields, metadata=metadata))


def can_frame_type(group: Any) -> str | None:
    """``CAN_DataFrame`` / ``CAN_RemoteFrame`` / ``CAN_ErrorFrame`` when the group logs CAN frames."""
    names = {ch.name for ch in group.channels}
    return next(
        (kind for kind in CAN_FRAME_TYPES if f"{kind}.ID" in names or f"{kind}.BusChannel" in names), None
    )


def can_frames(mdf: MDF, index: int, kind: str, start_ns: int, records: int | None = None) -> pa.Table:
    """The CAN frames of one bus-logging group as a :data:`CAN_RAW_SCHEMA` table (``records``: limit)."""
    group = mdf.groups[index]
    wanted = ("BusChannel", "ID", "IDE", "DLC", "DataLength", "DataBytes", "EDL")
    where = {
        ch.name.removeprefix(f"{kind}."): j for j, ch in enumerate(group.channels) if ch.name.startswith(kind)
    }
    present = [w for w in wanted if w in where]
    signals = _select(mdf, index, [where[w] for w in present], records) if present else []
    got = {w: np.asarray(s.samples) for w, s in zip(present, signals, strict=True)}
    seconds = signals[0].timestamps if signals else mdf.get_master(index, record_count=records)
    n = len(seconds)

    def ints(key: str, default: int = 0) -> np.ndarray:
        return got[key].astype(np.int64) if key in got else np.full(n, default, np.int64)

    raw_id = ints("ID")
    extended = (ints("IDE") != 0) if "IDE" in got else (raw_id & CAN_EXTENDED_BIT) != 0
    is_fd = ints("EDL") != 0
    dlc = ints("DLC")
    if "DataLength" in got:
        lengths = ints("DataLength")
    else:
        lengths = np.where(is_fd, CAN_FD_LENGTHS[np.clip(dlc, 0, 15)], np.minimum(dlc, 8))
    if kind == "CAN_DataFrame" and "DataBytes" in got:
        data = binary_rows(got["DataBytes"], lengths)
    else:
        data = pa.array([b""] * n, pa.binary())
    columns = [
        pa.array(start_ns + np.rint(np.asarray(seconds, np.float64) * 1e9).astype(np.int64), pa.int64()),
        pa.array(ints("BusChannel").astype(np.int32), pa.int32()),
        pa.array((raw_id & CAN_ID_MASK).astype(np.uint32), pa.uint32()),
        pa.array(extended, pa.bool_()),
        pa.array(np.full(n, kind == "CAN_RemoteFrame"), pa.bool_()),
        pa.array(np.full(n, kind == "CAN_ErrorFrame"), pa.bool_()),
        pa.array(is_fd, pa.bool_()),
        pa.array(np.clip(dlc, 0, 255).astype(np.uint8), pa.uint8()),
        data,
    ]
    return pa.Table.from_arrays(columns, schema=CAN_RAW_SCHEMA)


@contextmanager
def _quiet_asammdf_del() -> Iterator[None]:
    """Swallow the AttributeError asammdf's ``MDF4.__del__`` raises for a file it failed to open."""
    previous = sys.unraisablehook

    def hook(unraisable: Any) -> None:
        if not getattr(unraisable.object, "__module__", "").startswith("asammdf"):
            previous(unraisable)

    sys.unraisablehook = hook
    try:
        yield
    finally:
        sys.unraisablehook = previous


def _open(path: Path) -> tuple[MDF, list[str]]:
    """Open with asammdf; its warnings (e.g. incomplete blocks) are returned, not logged."""
    failure: IngestError | None = None
    with _captured_warnings() as warnings:
        try:
            return MDF(path), warnings
        except Exception as exc:  # asammdf raises MdfException, struct.error, ValueError, IndexError ...
            failure = _open_error(path, exc)
    with _quiet_asammdf_del():
        gc.collect()
    raise failure


def _open_error(path: Path, exc: Exception) -> IngestError:
    size = path.stat().st_size
    text = f"asammdf cannot open the file: {type(exc).__name__}: {exc}"
    short = ("seek out of range", "exceeds the file size", "unpack requires a buffer")
    if size < 64 or isinstance(exc, EOFError) or any(s in str(exc) for s in short):
        return TruncatedFile(path, NAME, f"{text} (the file of {size} bytes is shorter than its blocks say)")
    return CorruptRecord(path, NAME, text)


def _chunks(stream: str, table: pa.Table, rows: int) -> Iterator[Chunk]:
    for start in range(0, table.num_rows, rows):
        yield Chunk(stream, table.slice(start, rows))


def read(path: Path, ctx: ReadContext) -> Iterator[Chunk]:
    """Yield the chunks of every channel group of an MDF file (see the module docstring)."""
    path = Path(path)
    layout = read_layout(path)
    mdf, notes = _open(path)
    try:
        start_ns, local = start_time_ns(mdf)
        if local:
            ctx.notices.append(
                Notice(path, NAME, "header start time is local time without UTC offset: taken as UTC")
            )
        reading = _FileReading(path, ctx, mdf, start_ns, Announcer(path, layout), notes)
        for index in range(len(mdf.groups)):
            yield from reading.group(index)
        reading.finish_groups()
        if reading.frames:
            can_raw = pa.concat_tables(reading.frames)
            can_raw = can_raw.take(np.argsort(can_raw.column(TIME_COLUMN).to_numpy(), kind="stable"))
            yield from _can_chunks(path, can_raw, reading.rows, ctx, reading.work)
        reading.work.finish()
    finally:
        mdf.close()
        ctx.notices.extend(Notice(path, NAME, f"asammdf: {note}") for note in dict.fromkeys(notes))


class _FileReading:
    """Reads the channel groups of one open file one by one, counting what each loses (rows of its
    stream, or CAN frames of ``can_raw``) against what the file announces.

    A group that cannot be read (a damaged block, a channel outside its records) is skipped with a
    counted loss while other groups give rows; when none does, the first such error is raised.
    """

    def __init__(
        self, path: Path, ctx: ReadContext, mdf: MDF, start_ns: int, announcer: Announcer, notes: list[str]
    ) -> None:
        self.path = path
        self.notes = notes
        self.ctx = ctx
        self.mdf = mdf
        self.start_ns = start_ns
        self.announcer = announcer
        self.rows = max(1, int(ctx.chunk_rows))
        self.used: set[str] = {CAN_RAW_STREAM}
        self.frames: list[pa.Table] = []
        self.can = Tally("frames")
        self.can_groups: list[int] = []
        self.work = _Work(ctx, mdf)
        self.failures: list[CorruptRecord] = []
        self.read_rows = 0

    def group(self, index: int) -> Iterator[Chunk]:
        """The chunks of group ``index`` (none for CAN groups: their frames are kept for ``can_raw``)."""
        group = self.mdf.groups[index]
        cycles = int(group.channel_group.cycles_nr)
        announced = self.announcer.group(group.channel_group.address, cycles)
        if announced.vlsd or (cycles == 0 and not announced.expected and not announced.damage):
            return
        kind = can_frame_type(group) if group.channels else None
        stream = CAN_RAW_STREAM if kind else unique(group_name(group, index), self.used)
        tally = self.can if kind else Tally("rows")
        table, reasons = self._table(index, kind, stream, announced)
        tally.add(table.num_rows if table is not None else 0, announced, reasons)
        if table is not None:
            self._unread_channels(group, table.num_rows, announced, tally)
        self.read_rows += table.num_rows if table is not None else 0
        if kind:
            self.can_groups.append(index)
            if table is not None:
                self.frames.append(table)
            return
        self._notice(f"channel group {index}", stream, tally)
        if table is not None:
            yield from _chunks(stream, table, self.rows)

    def _table(
        self, index: int, kind: str | None, stream: str, announced: Announced
    ) -> tuple[pa.Table | None, list[str]]:
        """The group's table and the damage met reading it (None: the group could not be read)."""
        group = self.mdf.groups[index]
        if not group.channels:
            return None, ["its channels cannot be read (the group links to no channel block)"]
        self.work.read_group(int(group.channel_group.cycles_nr))
        try:
            outside = _channels_outside_records(self.path, group, index) if self.mdf.version >= "4" else []
            master = _master_index(group)
            for j, error in outside:
                if kind or j == master:  # no frames, no time without it
                    raise error
            skip = frozenset(j for j, _ in outside)
            table, reasons = _read_group(
                self.path,
                index,
                group,
                lambda n: _group_or_frames(self.mdf, index, kind, self.start_ns, n, skip),
                announced.limit,
                self.notes,
            )
        except CorruptRecord as exc:
            self.failures.append(exc)
            return None, [f"the group cannot be read: {exc.reason}"]
        for j, error in outside:
            self._channel_loss(stream, group.channels[j].name, table.num_rows, announced, error)
        return table, reasons

    def _unread_channels(self, group: Any, rows: int, announced: Announced, tally: Tally) -> None:
        """Count the record bytes of channels the file lists (or, its channel list damaged, of the
        whole record) that asammdf did not find, so not read."""
        if announced.channel_bytes is None or group.channel_group.flags & v4c.FLAG_CG_VLSD:
            return
        read = _read_bytes(group)
        broken = announced.broken_channel_link
        listed = int(group.channel_group.samples_byte_nr) if broken is not None else announced.channel_bytes
        if read >= listed:
            return
        why = (
            f"the channel list is damaged after the channel at byte {broken:,} (its link to the next "
            "channel leads nowhere)"
            if broken is not None
            else "channels the file lists were not found by asammdf"
        )
        tally.channels_lost(rows, read, listed, f"{why}: {read} of {listed} bytes of each record read")

    def _channel_loss(
        self, stream: str, channel: str, rows: int, announced: Announced, error: CorruptRecord
    ) -> None:
        expected = announced.expected if announced.expected is not None else rows
        loss = Loss("rows", 0, expected, f"{stream}/{channel}")
        self.ctx.notices.append(Notice(self.path, NAME, f"{error.reason}: left out, {loss.describe()}", loss))

    def _notice(self, what: str, stream: str, tally: Tally) -> None:
        """The stream's loss notice (if it lost rows), or its informative notes."""
        loss = tally.loss(stream)
        details = "; ".join([*tally.reasons, *tally.notes])
        if loss is not None:
            message = f"{what}: {loss.describe()}" + (f": {details}" if details else "")
            self.ctx.notices.append(Notice(self.path, NAME, message, loss))
        elif details:
            self.ctx.notices.append(Notice(self.path, NAME, f"{what} ({stream}): {details}"))

    def finish_groups(self) -> None:
        """After the last group: the CAN frames' notice; the first error when no group gave rows."""
        if self.failures and self.read_rows == 0:
            raise self.failures[0]
        if self.can_groups:
            groups = ", ".join(str(i) for i in self.can_groups)
            what = f"CAN bus logging group{'s' if len(self.can_groups) > 1 else ''} {groups}"
            self._notice(what, CAN_RAW_STREAM, self.can)


def _read_bytes(group: Any) -> int:
    """Bytes of each record of ``group`` that lie in a channel asammdf found (within the record)."""
    record_bytes = int(group.channel_group.samples_byte_nr)
    ranges = [
        (int(ch.byte_offset), int(ch.byte_offset) + (int(ch.bit_offset) + int(ch.bit_count) + 7) // 8)
        for ch in group.channels
        if ch.channel_type not in (v4c.CHANNEL_TYPE_VIRTUAL_MASTER, v4c.CHANNEL_TYPE_VIRTUAL)
    ]
    return covered_bytes(ranges, record_bytes)


def _channels_outside_records(path: Path, group: Any, index: int) -> list[tuple[int, CorruptRecord]]:
    """Channels of ``group`` whose bytes (byte offset, bit offset and bit count of their CN block) lie
    outside the group's records: reading them would read past each record (asammdf does that in C)."""
    channel_group = group.channel_group
    if channel_group.flags & v4c.FLAG_CG_VLSD:
        return []
    record_bytes = int(channel_group.samples_byte_nr)
    outside = []
    for j, channel in enumerate(group.channels):
        if channel.channel_type in (v4c.CHANNEL_TYPE_VIRTUAL_MASTER, v4c.CHANNEL_TYPE_VIRTUAL):
            continue
        end = int(channel.byte_offset) + (int(channel.bit_offset) + int(channel.bit_count) + 7) // 8
        if end > record_bytes:
            reason = (
                f"channel {channel.name!r} of group {index}: its bytes {channel.byte_offset}..{end} lie "
                f"outside the group's {record_bytes}-byte records"
            )
            outside.append((j, CorruptRecord(path, NAME, reason, offset=getattr(channel, "address", None))))
    return outside


def _group_or_frames(
    mdf: MDF, index: int, kind: str | None, start_ns: int, records: int | None, skip: frozenset[int]
) -> pa.Table:
    return (
        can_frames(mdf, index, kind, start_ns, records)
        if kind
        else group_table(mdf, index, start_ns, records, skip)
    )


def _read_group(
    path: Path,
    index: int,
    group: Any,
    build: Callable[[int | None], pa.Table],
    records: int | None,
    notes: list[str],
) -> tuple[pa.Table, list[str]]:
    """Read one group (at most ``records`` records; None: all): the table and the damage met.

    When asammdf finds fewer samples than records (cut file), the shorter part is kept; when the group
    cannot be read because compressed blocks of it are damaged, those blocks are skipped (records not
    split across blocks). Raises :class:`CorruptRecord` when neither helps. asammdf's other warnings go
    to ``notes``.
    """
    reasons: list[str] = []
    tried: set[str] = set()
    while True:
        with _captured_warnings() as warnings, contextlib.redirect_stdout(io.StringIO()):
            try:
                table = build(records)
                notes.extend(warnings)
                return table, reasons
            except IngestError:
                raise
            except (
                Exception
            ) as exc:  # damaged data blocks surface as zlib.error, ValueError, MdfException ...
                failure = exc
        found = _MISMATCH_RE.search(str(failure))
        if found is not None and "cut" not in tried:
            tried.add("cut")
            records = min(int(found.group(1)), int(found.group(2)), records or sys.maxsize)
            reasons.append(f"asammdf: {failure}; kept the first {records} records")
            continue
        skipped = _skip_damaged_blocks(path, group) if "skip" not in tried else None
        if skipped is None:
            raise CorruptRecord(
                path, NAME, f"cannot read channel group {index}: {type(failure).__name__}: {failure}"
            ) from failure
        tried.add("skip")
        records, reason = skipped
        reasons.append(reason)


def _skip_damaged_blocks(path: Path, group: Any) -> tuple[int, str] | None:
    """Leave the damaged compressed blocks out of ``group`` (see :func:`damaged_blocks`): (records left,
    what was skipped); None when no block is found damaged, records span blocks, or none is left."""
    damaged = damaged_blocks(path, group) if group.data_location == v4c.LOCATION_ORIGINAL_FILE else None
    record_bytes = int(group.channel_group.samples_byte_nr) + int(group.channel_group.invalidation_bytes_nr)
    blocks = list(group.get_data_blocks())
    if not damaged or not record_bytes or any(int(b.original_size) % record_bytes for b in blocks):
        return None
    bad = {address for address, _ in damaged}
    kept = [b for b in blocks if int(b.address) not in bad]
    if not kept:
        return None
    group.set_blocks_info(kept)
    records = sum(int(b.original_size) for b in kept) // record_bytes
    where = "; ".join(f"at byte {address:,}: {error}" for address, error in damaged)
    return (
        records,
        f"skipped {len(damaged)} damaged compressed block{'s' if len(damaged) > 1 else ''} ({where})",
    )


class _Work:
    """Progress through an MDF file, in records: every record of every group is read once, and the
    records of the CAN groups are decoded once more (``total`` counts both)."""

    def __init__(self, ctx: ReadContext, mdf: MDF) -> None:
        self.ctx = ctx
        self.done = 0
        self.total = 0
        for group in mdf.groups:
            cycles = int(group.channel_group.cycles_nr)
            if cycles and group.channels:
                self.total += cycles * (2 if can_frame_type(group) else 1)

    def read_group(self, cycles: int) -> None:
        """A group of ``cycles`` records is about to be read: report what came before it."""
        self.ctx.report_progress(self.done, self.total)
        self.done += cycles

    def decoded(self, frames: int) -> None:
        self.done += frames
        self.ctx.report_progress(self.done, self.total)

    def finish(self) -> None:
        self.ctx.report_progress(self.total, self.total)


def _can_chunks(path: Path, can_raw: pa.Table, rows: int, ctx: ReadContext, work: _Work) -> Iterator[Chunk]:
    """``can_raw`` chunks of ``rows`` frames, each followed by its decoded messages; the accounting of
    the file's decoding to ``ctx.can_decoding`` at the end."""
    from ingest.can.dbc import LogDecoding

    decoding = LogDecoding(ctx)
    for chunk in _chunks(CAN_RAW_STREAM, can_raw, rows):
        yield chunk
        yield from decoding.decode(chunk.table)
        work.decoded(chunk.table.num_rows)
    decoding.finish(path)


READER = Reader(
    name=NAME, suffixes=(".mf4", ".mdf"), can_read=can_read, read=read, version=f"asammdf {ASAMMDF_VERSION}"
)
