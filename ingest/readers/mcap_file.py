"""MCAP files (``.mcap``): one stream per topic, messages decoded with the schemas the file embeds.

The file is read as a stream of records (magic, then opcode u8 + length u64 + body; chunks hold
compressed records), the way the MCAP specification defines it, so files without a summary or footer
and truncated files are read up to their damage. Decoding by message / schema encoding:

- ``cdr`` with ``ros2msg`` / ``ros2idl`` schemas and ``ros1`` with ``ros1msg``: rosbags type stores
  built from the embedded definition (falling back to rosbags' built-in types for known names);
- ``protobuf``: the embedded ``FileDescriptorSet`` through mcap-protobuf-support;
- ``json``: parsed and flattened by key path (with or without a ``jsonschema``);
- anything else (and schemaless messages): kept raw (``data``, ``schema_name``, ``message_encoding``).

Rows: ``time_ns`` = log time, ``publish_time_ns`` = publish time (ns since the Unix epoch).

Losses: the summary the footer points to is read first. Messages read per topic are checked against
its Statistics record (or, without one, against the message indexes after every chunk): each topic
that falls short is a notice with a counted :class:`~ingest.model.Loss`; a cut file, whose summary is
gone, gets one per topic read with the count unknown. After a damaged record the scan goes on at the
next chunk the summary indexes. Chunk sizes are bounded before decompressing (see
:mod:`ingest.readers.decompress`).
"""

from __future__ import annotations

import bisect
import json
import os
import struct
import zlib
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import mcap
from mcap.records import Schema as McapSchema
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory

from ingest.errors import CorruptRecord, IngestError, TruncatedFile, UnsupportedFile
from ingest.model import Chunk, ReadContext, Reader
from ingest.readers.decompress import decompress, decompress_prefix
from ingest.readers.flatten import (
    PUBLISH_TIME_COLUMN,
    Announced,
    Decoding,
    Streams,
    protobuf_root,
    ros_decodings,
)
from ingest.readers.sniff import starts_with

NAME = "mcap"
MAGIC = b"\x89MCAP0\r\n"

_FOOTER, _SCHEMA, _CHANNEL, _MESSAGE, _CHUNK, _DATA_END = 0x02, 0x03, 0x04, 0x05, 0x06, 0x0F
_RECORD_NAMES = {
    0x01: "Header",
    0x02: "Footer",
    0x03: "Schema",
    0x04: "Channel",
    0x05: "Message",
    0x06: "Chunk",
    0x07: "MessageIndex",
    0x08: "ChunkIndex",
    0x09: "Attachment",
    0x0A: "AttachmentIndex",
    0x0B: "Statistics",
    0x0C: "Metadata",
    0x0D: "MetadataIndex",
    0x0E: "SummaryOffset",
    0x0F: "DataEnd",
}
_MESSAGE_INDEX, _CHUNK_INDEX, _STATISTICS = 0x07, 0x08, 0x0B
_RECORD_HEADER = struct.Struct("<BQ")
_MESSAGE_HEADER = struct.Struct("<HIQQ")
_CHUNK_HEADER = struct.Struct("<QQQI")
_FOOTER_RECORD = struct.Struct("<BQQQI")  # opcode, length 20, summary start, summary offset start, CRC
_STATISTICS_COUNTS = struct.Struct("<HIIIIQQ")  # schema .. chunk counts, message start and end time
_STATISTICS_SOURCE = "its Statistics record"


class _Fields:
    """Reads the fields of one record body; raises ``ValueError`` when the body is too short."""

    def __init__(self, body: memoryview) -> None:
        self.body = body
        self.pos = 0

    def take(self, size: int) -> memoryview:
        if size > len(self.body) - self.pos:
            raise ValueError(f"field of {size} bytes runs past the record end")
        out = self.body[self.pos : self.pos + size]
        self.pos += size
        return out

    def u16(self) -> int:
        return int.from_bytes(self.take(2), "little")

    def u32(self) -> int:
        return int.from_bytes(self.take(4), "little")

    def u64(self) -> int:
        return int.from_bytes(self.take(8), "little")

    def string(self) -> str:
        return bytes(self.take(self.u32())).decode("utf-8")

    def map(self) -> dict[str, str]:
        inner = _Fields(self.take(self.u32()))
        out: dict[str, str] = {}
        while inner.pos < len(inner.body):
            key = inner.string()
            out[key] = inner.string()
        return out


@dataclass(frozen=True)
class _Schema:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass(frozen=True)
class _Channel:
    id: int
    schema_id: int
    topic: str
    message_encoding: str


@dataclass
class McapDecoders:
    """Decodings built once per distinct schema (a file may repeat one schema under many ids)."""

    built: dict[tuple[str, str, str, bytes], tuple[tuple[Decoding, ...], str]] = field(default_factory=dict)

    def for_channel(self, message_encoding: str, schema: _Schema | None) -> tuple[tuple[Decoding, ...], str]:
        """Candidate decodings of a channel and, when there is none, why its messages stay raw."""
        if schema is None:
            key = (message_encoding, "", "", b"")
        else:
            key = (message_encoding, schema.encoding, schema.name, schema.data)
        if key not in self.built:
            self.built[key] = _decodings(message_encoding, schema)
        return self.built[key]


def _json_decode(data: bytes) -> Any:
    return json.loads(bytes(data))


def _decodings(message_encoding: str, schema: _Schema | None) -> tuple[tuple[Decoding, ...], str]:
    if message_encoding == "json":
        return (Decoding("JSON message encoding", _json_decode, None),), ""
    if schema is None:
        return (), f"message encoding {message_encoding!r} without a schema cannot be decoded"
    pair = (message_encoding, schema.encoding)
    if pair in {("cdr", "ros2msg"), ("cdr", "ros2idl"), ("ros1", "ros1msg")}:
        try:
            text = schema.data.decode("utf-8")
        except UnicodeDecodeError as exc:
            return (), f"schema {schema.name!r} is not UTF-8 text: {exc}"
        return ros_decodings(schema.name, schema.encoding, text, ros1=message_encoding == "ros1")
    if pair == ("protobuf", "protobuf"):
        return _protobuf_decodings(schema)
    return (), (
        f"message encoding {message_encoding!r} with schema encoding {schema.encoding!r} "
        f"({schema.name!r}) is not supported"
    )


def _protobuf_decodings(schema: _Schema) -> tuple[tuple[Decoding, ...], str]:
    try:
        decoder = ProtobufDecoderFactory().decoder_for(
            "protobuf", McapSchema(id=schema.id, name=schema.name, encoding=schema.encoding, data=schema.data)
        )
        assert decoder is not None
        root = protobuf_root(decoder(b"").DESCRIPTOR)
    except Exception as exc:  # descriptor set that does not parse or lacks the type
        return (), f"protobuf schema {schema.name!r} cannot be used: {exc}"
    return (Decoding("protobuf FileDescriptorSet in the file", lambda data: decoder(bytes(data)), root),), ""


@dataclass
class McapSummary:
    """What the summary section of an MCAP file announces (read through its footer).

    Attributes:
        schemas, channels: the definitions the summary repeats, by id.
        message_count: messages of the file (Statistics record); None without one.
        channel_counts: messages per channel id (Statistics record).
        chunk_starts: byte offsets of the chunks (ChunkIndex records), ascending.
    """

    schemas: dict[int, _Schema] = field(default_factory=dict)
    channels: dict[int, _Channel] = field(default_factory=dict)
    message_count: int | None = None
    channel_counts: dict[int, int] = field(default_factory=dict)
    chunk_starts: list[int] = field(default_factory=list)


def _schema(body: memoryview) -> _Schema:
    fields = _Fields(body)
    schema_id, name, encoding = fields.u16(), fields.string(), fields.string()
    return _Schema(schema_id, name, encoding, bytes(fields.take(fields.u32())))


def _channel(body: memoryview) -> _Channel:
    fields = _Fields(body)
    channel_id, schema_id, topic, encoding = fields.u16(), fields.u16(), fields.string(), fields.string()
    fields.map()
    return _Channel(channel_id, schema_id, topic, encoding)


def _statistics(body: memoryview, summary: McapSummary) -> None:
    fields = _Fields(body)
    summary.message_count = fields.u64()
    fields.take(_STATISTICS_COUNTS.size)
    counts = _Fields(fields.take(fields.u32()))
    while counts.pos < len(counts.body):
        channel_id = counts.u16()
        summary.channel_counts[channel_id] = counts.u64()


def _summary_records(view: memoryview) -> McapSummary:
    """The records of a summary section; raises ``ValueError`` when one is damaged."""
    summary = McapSummary()
    at = 0
    while at < len(view):
        if len(view) - at < _RECORD_HEADER.size:
            raise ValueError(f"summary ends inside a record header at summary byte {at}")
        opcode, length = _RECORD_HEADER.unpack_from(view, at)
        body_start = at + _RECORD_HEADER.size
        if length > len(view) - body_start:
            raise ValueError(f"summary record at summary byte {at} runs past the summary end")
        body = view[body_start : body_start + length]
        if opcode == _SCHEMA:
            schema = _schema(body)
            summary.schemas.setdefault(schema.id, schema)
        elif opcode == _CHANNEL:
            channel = _channel(body)
            summary.channels.setdefault(channel.id, channel)
        elif opcode == _STATISTICS:
            _statistics(body, summary)
        elif opcode == _CHUNK_INDEX:
            summary.chunk_starts.append(int.from_bytes(_Fields(body).take(24)[16:24], "little"))
        at = body_start + length
    summary.chunk_starts.sort()
    return summary


class McapScan:
    """Reads the records of one MCAP stream into :class:`Streams`.

    Args:
        source: binary file object positioned anywhere; ``size`` bytes long.
        size: file size in bytes.
        path: the file (for errors and notices).
        streams: where messages go; shared by the files of a ROS 2 bag.
        decoders: decodings shared by the files of a bag.
        key: distinguishes the channel ids of this file from those of other files of a bag.

    The summary (through the footer) is read first: its Statistics record gives the messages each
    channel should have, its chunk indexes let the scan go on at the next chunk after a damaged
    record. After :meth:`chunks` is exhausted, ``damage`` lists what was wrong (empty for a sound
    file), ``lossy`` says whether some of it may have cost messages and :meth:`announced` gives the
    counts to check what was read against.
    """

    def __init__(
        self,
        source: IO[bytes],
        size: int,
        path: Path,
        streams: Streams,
        decoders: McapDecoders,
        key: object = None,
    ) -> None:
        self.source = source
        self.size = size
        self.path = path
        self.streams = streams
        self.decoders = decoders
        self.key = key
        self.schemas: dict[int, _Schema] = {}
        self.channels: dict[int, _Channel] = {}
        self.summary: McapSummary | None = None
        self.damage: list[IngestError] = []
        self.lossy = False
        self.records = 0
        self.unknown_channel_messages = 0
        self.footer = False
        self.data_end = False
        self.chunks_read: set[int] = set()
        self.chunks_seen = 0
        self.indexed_chunks: set[int] = set()
        self.indexed_counts: Counter[int] = Counter()
        self.loose_counts: Counter[int] = Counter()
        self.resynced = False

    def _error(self, kind: type[IngestError], reason: str, offset: int | None, lossy: bool = True) -> None:
        self.damage.append(kind(self.path, self.streams.reader, reason, offset))
        self.lossy = self.lossy or lossy

    def read_summary(self) -> McapSummary | None:
        """The summary the footer points to; None when the file has no intact footer or summary
        (a damaged summary is noted: it costs no message, but the counts cannot be checked)."""
        if self.size < 2 * len(MAGIC) + _FOOTER_RECORD.size:
            return None
        footer_pos = self.size - len(MAGIC) - _FOOTER_RECORD.size
        self.source.seek(footer_pos)
        tail = self.source.read(_FOOTER_RECORD.size + len(MAGIC))
        opcode, length, summary_start, _, summary_crc = _FOOTER_RECORD.unpack_from(tail)
        if tail[-len(MAGIC) :] != MAGIC or opcode != _FOOTER or length != _FOOTER_RECORD.size - 9:
            return None
        if summary_start == 0:
            return McapSummary()
        if not len(MAGIC) <= summary_start <= footer_pos:
            reason = f"the footer points to a summary at byte {summary_start}, outside the file"
            self._error(CorruptRecord, reason, footer_pos, lossy=False)
            return None
        self.source.seek(summary_start)
        section = self.source.read(footer_pos - summary_start)
        if (
            summary_crc != 0
            and zlib.crc32(tail[: _FOOTER_RECORD.size - 4], zlib.crc32(section)) != summary_crc
        ):
            reason = "summary CRC mismatch: its message counts are not used"
            self._error(CorruptRecord, reason, summary_start, lossy=False)
            return None
        try:
            return _summary_records(memoryview(section))
        except ValueError as exc:
            self._error(
                CorruptRecord, f"summary is damaged ({exc}): its counts are not used", summary_start, False
            )
            return None

    def chunks(self) -> Iterator[Chunk]:
        """Walk the file; yields chunks of streams that fill up, records damage instead of raising."""
        self.source.seek(0)
        magic = self.source.read(len(MAGIC))
        if magic != MAGIC:
            kind = TruncatedFile if MAGIC.startswith(magic) else CorruptRecord
            self._error(kind, "does not start with the MCAP magic", 0)
            return
        self.summary = self.read_summary()
        self.source.seek(len(MAGIC))
        crc: int | None = zlib.crc32(magic)
        pos = previous = len(MAGIC)
        while pos < self.size:
            header = self.source.read(_RECORD_HEADER.size)
            if len(header) < _RECORD_HEADER.size:
                reason = f"file ends inside a record header after {self.records} records"
                self._error(TruncatedFile, reason, pos, lossy=not self.data_end)
                return
            opcode, length = _RECORD_HEADER.unpack(header)
            name = _RECORD_NAMES.get(opcode, f"opcode 0x{opcode:02x}")
            end = pos + _RECORD_HEADER.size + length
            if end > self.size or opcode == 0:
                target = self._resync_target(previous, besides=pos if opcode == _CHUNK else None)
                yield from self._overrun(opcode, name, length, pos, target)
                if target is None:
                    return
                pos = previous = target
                crc = None
                self.source.seek(pos)
                continue
            body = self.source.read(length)
            self.records += 1
            if opcode == _DATA_END:
                self.data_end = True
                if crc is not None:
                    self._check_data_crc(body, crc, pos)
            elif crc is not None:
                crc = zlib.crc32(body, zlib.crc32(header, crc))
            if opcode == _FOOTER:
                self.footer = True
                if self.source.read(len(MAGIC)) != MAGIC:
                    self._error(
                        TruncatedFile, "file ends without the closing magic after the footer", end, False
                    )
                return
            try:
                yield from self._record(opcode, memoryview(body), pos, top=True)
            except ValueError as exc:
                lossy = opcode in (_MESSAGE, _CHUNK)
                self._error(CorruptRecord, f"{name} record is damaged ({exc}); skipped", pos, lossy)
            previous, pos = pos, end
        reason = f"file ends after {self.records} records without a footer"
        self._error(TruncatedFile, reason, pos, lossy=not self.data_end)

    def _overrun(self, opcode: int, name: str, length: int, pos: int, target: int | None) -> Iterator[Chunk]:
        """A record that runs past the end of the file (or has no opcode): the complete records at the
        start of a chunk are kept; ``target`` is where the scan goes on (None: it ends)."""
        before = self.streams.message_count
        if opcode == _CHUNK:
            self.chunks_read.add(pos)
            yield from self._cut_chunk(memoryview(self.source.read()))
        recovered = self.streams.message_count - before
        kept = f" ({recovered} messages recovered from its first part)" if recovered else ""
        if opcode == 0:
            reason = f"record without an opcode after {self.records} records (a damaged length before it)"
        else:
            reason = (
                f"{name} record of {length} bytes runs past the end of the file ({self.size} bytes) "
                f"after {self.records} records{kept}"
            )
        if target is not None:
            reason += f"; reading on at the next chunk (byte {target})"
        kind = CorruptRecord if self.summary is not None else TruncatedFile
        self._error(kind, reason, pos, lossy=not self.data_end)

    def _resync_target(self, after: int, besides: int | None = None) -> int | None:
        """The first chunk after byte ``after`` that the summary indexes and the scan has not read
        (nor is reading now, at ``besides``)."""
        if self.summary is None:
            return None
        at = bisect.bisect_right(self.summary.chunk_starts, after)
        for start in self.summary.chunk_starts[at:]:
            if start not in self.chunks_read and start != besides and start < self.size:
                self.resynced = True
                return start
        return None

    def _check_data_crc(self, body: bytes, crc: int, pos: int) -> None:
        if len(body) >= 4:
            expected = int.from_bytes(body[:4], "little")
            if expected not in (0, crc):
                reason = "data section CRC mismatch: some records may be damaged"
                self._error(CorruptRecord, reason, pos, lossy=False)

    def _record(self, opcode: int, body: memoryview, pos: int, top: bool) -> Iterator[Chunk]:
        if opcode == _MESSAGE:
            if len(body) < _MESSAGE_HEADER.size:
                raise ValueError("message record shorter than its header")
            channel_id, _, log_time, publish_time = _MESSAGE_HEADER.unpack_from(body)
            if top:
                self.loose_counts[channel_id] += 1
            chunk = self._message(channel_id, log_time, publish_time, body[_MESSAGE_HEADER.size :])
            if chunk is not None:
                yield chunk
        elif opcode == _SCHEMA:
            schema = _schema(body)
            if schema.id != 0:
                self.schemas.setdefault(schema.id, schema)
        elif opcode == _CHANNEL:
            channel = _channel(body)
            self.channels.setdefault(channel.id, channel)
        elif opcode == _CHUNK and top:
            self.chunks_read.add(pos)
            self.chunks_seen += 1
            yield from self._chunk(body, pos)
        elif opcode == _MESSAGE_INDEX and top:
            self._message_index(body)

    def _message_index(self, body: memoryview) -> None:
        """Count the entries of a chunk's message index (16 bytes each) for its channel."""
        fields = _Fields(body)
        channel_id = fields.u16()
        entries = fields.u32()
        if entries % 16:
            raise ValueError(f"message index of {entries} bytes is not a whole number of entries")
        fields.take(entries)
        self.indexed_chunks.add(self.chunks_seen)
        self.indexed_counts[channel_id] += entries // 16

    def _message(self, channel_id: int, log_time: int, publish_time: int, data: memoryview) -> Chunk | None:
        key = (self.key, channel_id)
        if not self.streams.has_channel(key):
            channel = self._channel_of(channel_id)
            if channel is None:
                self.unknown_channel_messages += 1
                return None
            schema = self.schemas.get(channel.schema_id)
            if schema is None and self.summary is not None:
                schema = self.summary.schemas.get(channel.schema_id)
            candidates, why = self.decoders.for_channel(channel.message_encoding, schema)
            schema_name = schema.name if schema else ""
            self.streams.add_channel(
                key, channel.topic, schema_name, channel.message_encoding, candidates, why
            )
        return self.streams.add(key, log_time, data, (publish_time,))

    def _channel_of(self, channel_id: int) -> _Channel | None:
        """The channel as the data section declares it, or as the summary repeats it."""
        channel = self.channels.get(channel_id)
        if channel is None and self.summary is not None:
            channel = self.summary.channels.get(channel_id)
        return channel

    def _chunk(self, body: memoryview, pos: int) -> Iterator[Chunk]:
        fields = _Fields(body)
        _, _, uncompressed_size, uncompressed_crc = _CHUNK_HEADER.unpack(fields.take(_CHUNK_HEADER.size))
        compression = fields.string()
        compressed = fields.take(fields.u64())
        try:
            data = decompress(compression, compressed, uncompressed_size)
        except LookupError:
            reason = f"chunk compression {compression!r} is not supported; chunk skipped"
            self._error(UnsupportedFile, reason, pos)
            return
        except ValueError as exc:
            before = self.streams.message_count
            prefix = decompress_prefix(compression, compressed, uncompressed_size)
            yield from self._records_in(memoryview(prefix), pos, strict=False)
            recovered = self.streams.message_count - before
            reason = (
                f"{compression or 'uncompressed'} chunk is damaged ({exc}); "
                f"{recovered} messages before the damage kept"
            )
            self._error(CorruptRecord, reason, pos)
            return
        if uncompressed_crc != 0 and zlib.crc32(data) != uncompressed_crc:
            self._error(CorruptRecord, "chunk CRC mismatch; chunk skipped", pos)
            return
        yield from self._records_in(memoryview(data), pos, strict=True)

    def _cut_chunk(self, body: memoryview) -> Iterator[Chunk]:
        """The complete records at the start of a chunk the end of the file cuts."""
        fields = _Fields(body)
        try:
            _, _, uncompressed_size, _ = _CHUNK_HEADER.unpack(fields.take(_CHUNK_HEADER.size))
            compression = fields.string()
            fields.u64()
        except ValueError:
            return
        data = decompress_prefix(compression, body[fields.pos :], uncompressed_size)
        try:
            yield from self._records_in(memoryview(data), 0, strict=False)
        except ValueError:
            return  # the damage ends the recoverable part

    def _records_in(self, view: memoryview, pos: int, strict: bool) -> Iterator[Chunk]:
        """The records of decompressed chunk data; ``strict``: an incomplete record is an error.

        A record whose bounds are sound but whose fields are damaged is skipped (and noted).
        """
        inner = 0
        while inner < len(view):
            opcode, length = _RECORD_HEADER.unpack_from(view, inner) if len(view) - inner >= 9 else (0, -1)
            start = inner + _RECORD_HEADER.size
            if length < 0 or length > len(view) - start:
                if strict:
                    raise ValueError(f"record at chunk byte {inner} runs past the chunk end")
                return
            try:
                yield from self._record(opcode, view[start : start + length], pos, top=False)
            except ValueError as exc:
                name = _RECORD_NAMES.get(opcode, f"opcode 0x{opcode:02x}")
                reason = f"{name} record at chunk byte {inner} is damaged ({exc}); skipped"
                self._error(CorruptRecord, reason, pos, lossy=opcode == _MESSAGE)
            inner = start + length

    def announced(self) -> Announced:
        """The messages per topic the file announces: its Statistics record, or else (whole data
        section read, every chunk indexed, no resync) its chunks' message indexes."""
        if self.summary is not None and self.summary.message_count is not None:
            if not self.summary.channel_counts:
                return Announced(_STATISTICS_SOURCE, total=self.summary.message_count)
            return self._by_topic(_STATISTICS_SOURCE, self.summary.channel_counts)
        indexed = self.chunks_seen > 0 and self.indexed_chunks == set(range(1, self.chunks_seen + 1))
        if indexed and (self.data_end or self.footer) and not self.resynced:
            counts = self.indexed_counts + self.loose_counts
            return self._by_topic("its message index records", dict(counts))
        return Announced()

    def _by_topic(self, source: str, counts: dict[int, int]) -> Announced:
        by_topic: Counter[str] = Counter()
        unattributed = 0
        for channel_id, count in counts.items():
            channel = self._channel_of(channel_id)
            if channel is None:
                unattributed += count
            else:
                by_topic[channel.topic] += count
        return Announced(source, dict(by_topic), unattributed=unattributed)

    def note_unknown_channels(self) -> None:
        """Damage for the messages of channels the file never declares (they cannot be kept)."""
        if self.unknown_channel_messages:
            reason = f"{self.unknown_channel_messages} messages of channels the file never declares skipped"
            self._error(CorruptRecord, reason, None)

    def report(self) -> None:
        """Raise the first damage when nothing could be read, otherwise add notices for it and for
        every stream whose messages fall short of the announced counts."""
        self.note_unknown_channels()
        self.streams.settle(self.damage, self.announced(), self.lossy)


def can_read(path: Path) -> bool:
    """True when the file starts with the MCAP magic."""
    return starts_with(path, MAGIC)


def read(path: Path, ctx: ReadContext) -> Iterator[Chunk]:
    """Chunks of every topic of the MCAP file (see the module docstring)."""
    path = Path(path)
    streams = Streams(path, NAME, ctx, extras=(PUBLISH_TIME_COLUMN,))
    try:
        with open(path, "rb") as source:
            scan = McapScan(source, os.fstat(source.fileno()).st_size, path, streams, McapDecoders())
            yield from scan.chunks()
    except OSError as exc:
        raise CorruptRecord(path, NAME, f"cannot be read: {exc}") from exc
    scan.report()
    yield from streams.finish()


READER = Reader(
    name=NAME, suffixes=(".mcap",), can_read=can_read, read=read, version=f"mcap {mcap.__version__}"
)
