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
"""

from __future__ import annotations

import json
import os
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import lz4.frame
import mcap
import zstandard
from mcap.records import Schema as McapSchema
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory

from ingest.errors import CorruptRecord, IngestError, TruncatedFile, UnsupportedFile
from ingest.model import Chunk, ReadContext, Reader
from ingest.readers.flatten import PUBLISH_TIME_COLUMN, Decoding, Streams, protobuf_root, ros_decodings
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
_RECORD_HEADER = struct.Struct("<BQ")
_MESSAGE_HEADER = struct.Struct("<HIQQ")
_CHUNK_HEADER = struct.Struct("<QQQI")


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


def _decompress(compression: str, data: memoryview, size: int) -> bytes:
    if compression == "":
        return bytes(data)
    if compression == "zstd":
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "lz4":
        return lz4.frame.decompress(bytes(data))
    raise LookupError(compression)


def _partial_decompress(compression: str, data: memoryview) -> bytes:
    """As much of a cut or damaged compressed stream as decompresses, fed in 16 KiB pieces."""
    if compression == "":
        return bytes(data)
    decoder: Any = (
        zstandard.ZstdDecompressor().decompressobj()
        if compression == "zstd"
        else lz4.frame.LZ4FrameDecompressor()
    )
    out: list[bytes] = []
    for start in range(0, len(data), 16384):
        try:
            out.append(decoder.decompress(bytes(data[start : start + 16384])))
        except (zstandard.ZstdError, RuntimeError, ValueError, EOFError):
            break
    return b"".join(out)


class McapScan:
    """Reads the records of one MCAP stream into :class:`Streams`.

    Args:
        source: binary file object positioned anywhere; ``size`` bytes long.
        size: file size in bytes.
        path: the file (for errors and notices).
        streams: where messages go; shared by the files of a ROS 2 bag.
        decoders: decodings shared by the files of a bag.
        key: distinguishes the channel ids of this file from those of other files of a bag.

    After :meth:`chunks` is exhausted, ``damage`` lists what was wrong (empty for a sound file).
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
        self.damage: list[IngestError] = []
        self.records = 0
        self.unknown_channel_messages = 0
        self.footer = False

    def _error(self, kind: type[IngestError], reason: str, offset: int) -> None:
        self.damage.append(kind(self.path, self.streams.reader, reason, offset))

    def chunks(self) -> Iterator[Chunk]:
        """Walk the file; yields chunks of streams that fill up, records damage instead of raising."""
        self.source.seek(0)
        magic = self.source.read(len(MAGIC))
        if magic != MAGIC:
            kind = TruncatedFile if MAGIC.startswith(magic) else CorruptRecord
            self._error(kind, "does not start with the MCAP magic", 0)
            return
        crc = zlib.crc32(magic)
        pos = len(MAGIC)
        while pos < self.size:
            header = self.source.read(_RECORD_HEADER.size)
            if len(header) < _RECORD_HEADER.size:
                self._error(
                    TruncatedFile, f"file ends inside a record header after {self.records} records", pos
                )
                return
            opcode, length = _RECORD_HEADER.unpack(header)
            name = _RECORD_NAMES.get(opcode, f"opcode 0x{opcode:02x}")
            end = pos + _RECORD_HEADER.size + length
            if end > self.size:
                before = self.streams.message_count
                if opcode == _CHUNK:
                    yield from self._cut_chunk(memoryview(self.source.read()))
                recovered = self.streams.message_count - before
                self._error(
                    TruncatedFile,
                    f"{name} record of {length} bytes runs past the end of the file ({self.size} bytes) "
                    f"after {self.records} records"
                    + (f" ({recovered} messages recovered from its first part)" if recovered else ""),
                    pos,
                )
                return
            body = self.source.read(length)
            self.records += 1
            if opcode == _DATA_END:
                self._check_data_crc(body, crc, pos)
            else:
                crc = zlib.crc32(body, zlib.crc32(header, crc))
            if opcode == _FOOTER:
                self.footer = True
                if self.source.read(len(MAGIC)) != MAGIC:
                    self._error(TruncatedFile, "file ends without the closing magic after the footer", end)
                return
            try:
                yield from self._record(opcode, memoryview(body), pos, top=True)
            except ValueError as exc:
                self._error(CorruptRecord, f"{name} record is damaged ({exc}); skipped", pos)
            pos = end
        self._error(TruncatedFile, f"file ends after {self.records} records without a footer", pos)

    def _check_data_crc(self, body: bytes, crc: int, pos: int) -> None:
        if len(body) >= 4:
            expected = int.from_bytes(body[:4], "little")
            if expected not in (0, crc):
                self._error(CorruptRecord, "data section CRC mismatch: some records may be damaged", pos)

    def _record(self, opcode: int, body: memoryview, pos: int, top: bool) -> Iterator[Chunk]:
        if opcode == _MESSAGE:
            if len(body) < _MESSAGE_HEADER.size:
                raise ValueError("message record shorter than its header")
            channel_id, _, log_time, publish_time = _MESSAGE_HEADER.unpack_from(body)
            chunk = self._message(channel_id, log_time, publish_time, body[_MESSAGE_HEADER.size :])
            if chunk is not None:
                yield chunk
        elif opcode == _SCHEMA:
            fields = _Fields(body)
            schema_id, name, encoding = fields.u16(), fields.string(), fields.string()
            data = bytes(fields.take(fields.u32()))
            if schema_id != 0:
                self.schemas.setdefault(schema_id, _Schema(schema_id, name, encoding, data))
        elif opcode == _CHANNEL:
            fields = _Fields(body)
            channel_id, schema_id, topic, encoding = (
                fields.u16(),
                fields.u16(),
                fields.string(),
                fields.string(),
            )
            fields.map()
            self.channels.setdefault(channel_id, _Channel(channel_id, schema_id, topic, encoding))
        elif opcode == _CHUNK and top:
            yield from self._chunk(body, pos)

    def _message(self, channel_id: int, log_time: int, publish_time: int, data: memoryview) -> Chunk | None:
        key = (self.key, channel_id)
        if not self.streams.has_channel(key):
            channel = self.channels.get(channel_id)
            if channel is None:
                self.unknown_channel_messages += 1
                return None
            schema = self.schemas.get(channel.schema_id)
            candidates, why = self.decoders.for_channel(channel.message_encoding, schema)
            schema_name = schema.name if schema else ""
            self.streams.add_channel(
                key, channel.topic, schema_name, channel.message_encoding, candidates, why
            )
        return self.streams.add(key, log_time, data, (publish_time,))

    def _chunk(self, body: memoryview, pos: int) -> Iterator[Chunk]:
        fields = _Fields(body)
        _, _, uncompressed_size, uncompressed_crc = _CHUNK_HEADER.unpack(fields.take(_CHUNK_HEADER.size))
        compression = fields.string()
        compressed = fields.take(fields.u64())
        try:
            data = _decompress(compression, compressed, uncompressed_size)
        except LookupError:
            self._error(
                UnsupportedFile, f"chunk compression {compression!r} is not supported; chunk skipped", pos
            )
            return
        except (zstandard.ZstdError, RuntimeError, ValueError) as exc:
            before = self.streams.message_count
            yield from self._records_in(
                memoryview(_partial_decompress(compression, compressed)), pos, strict=False
            )
            recovered = self.streams.message_count - before
            self._error(
                CorruptRecord,
                f"{compression} chunk does not decompress ({exc}); {recovered} messages before the damage"
                " kept",
                pos,
            )
            return
        if len(data) != uncompressed_size:
            self._error(
                CorruptRecord,
                f"chunk holds {len(data)} bytes instead of {uncompressed_size}; chunk skipped",
                pos,
            )
            return
        if uncompressed_crc != 0 and zlib.crc32(data) != uncompressed_crc:
            self._error(CorruptRecord, "chunk CRC mismatch; chunk skipped", pos)
            return
        yield from self._records_in(memoryview(data), pos, strict=True)

    def _cut_chunk(self, body: memoryview) -> Iterator[Chunk]:
        """The complete records at the start of a chunk the end of the file cuts."""
        fields = _Fields(body)
        try:
            fields.take(_CHUNK_HEADER.size)
            compression = fields.string()
            fields.u64()
        except ValueError:
            return
        if compression in ("", "zstd", "lz4"):
            data = _partial_decompress(compression, body[fields.pos :])
            try:
                yield from self._records_in(memoryview(data), 0, strict=False)
            except ValueError:
                return  # the damage ends the recoverable part

    def _records_in(self, view: memoryview, pos: int, strict: bool) -> Iterator[Chunk]:
        """The records of decompressed chunk data; ``strict``: an incomplete record is an error."""
        inner = 0
        while inner < len(view):
            opcode, length = _RECORD_HEADER.unpack_from(view, inner) if len(view) - inner >= 9 else (0, -1)
            start = inner + _RECORD_HEADER.size
            if length < 0 or length > len(view) - start:
                if strict:
                    raise ValueError(f"record at chunk byte {inner} runs past the chunk end")
                return
            yield from self._record(opcode, view[start : start + length], pos, top=False)
            inner = start + length

    def report(self) -> None:
        """Raise the first damage when nothing could be read, otherwise add notices for it."""
        if self.unknown_channel_messages:
            self._error(
                CorruptRecord,
                f"{self.unknown_channel_messages} messages of channels the file never declares skipped",
                0,
            )
        self.streams.settle(self.damage)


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
