"""ROS 1 bags (``.bag``, format 2.0): one stream per topic, decoded with each connection's definition.

The bag is read record by record from its start (``#ROSBAG V2.0`` then records of header fields and
data; chunks are uncompressed, bz2 or lz4), so unindexed, truncated or unsorted bags are read up to
their damage. Each connection carries its full message definition, turned into a rosbags type store
(rosbags' Noetic types are the fallback for known type names). ``time_ns`` is the record time of each
message (ns since the Unix epoch); several connections of one topic with one type share its stream.
"""

from __future__ import annotations

import bz2
import os
import struct
from collections.abc import Iterator
from importlib.metadata import version
from pathlib import Path
from typing import IO, Any

import lz4.frame

from ingest.errors import CorruptRecord, IngestError, TruncatedFile, UnsupportedFile
from ingest.model import Chunk, ReadContext, Reader
from ingest.readers.flatten import Decoding, Streams, ros_decodings
from ingest.readers.sniff import starts_with

NAME = "ros1"
MAGIC = b"#ROSBAG V2.0\n"

_MESSAGE, _BAG_HEADER, _CHUNK, _CONNECTION = 0x02, 0x03, 0x05, 0x07
_U32 = struct.Struct("<I")


def _header_fields(raw: bytes | memoryview) -> dict[str, bytes]:
    """The ``name=value`` fields of a record header; raises ``ValueError`` on a damaged header."""
    fields: dict[str, bytes] = {}
    pos = 0
    while pos < len(raw):
        if len(raw) - pos < 4:
            raise ValueError("header field length cut")
        (size,) = _U32.unpack_from(raw, pos)
        pos += 4
        if size > len(raw) - pos:
            raise ValueError("header field runs past the header end")
        entry = bytes(raw[pos : pos + size])
        pos += size
        name, sep, value = entry.partition(b"=")
        if not sep:
            raise ValueError("header field without '='")
        fields[name.decode("ascii", errors="replace")] = value
    return fields


def _u32(fields: dict[str, bytes], name: str) -> int:
    value = fields.get(name)
    if value is None or len(value) != 4:
        raise ValueError(f"header field {name!r} missing or not 4 bytes")
    return int.from_bytes(value, "little")


def _decompress(compression: str, data: bytes) -> bytes:
    if compression == "none":
        return data
    if compression == "bz2":
        return bz2.decompress(data)
    if compression == "lz4":
        return lz4.frame.decompress(data)
    raise LookupError(compression)


def _partial_decompress(compression: str, data: bytes) -> bytes:
    """As much of a cut or damaged chunk as decompresses, fed in 16 KiB pieces."""
    if compression == "none":
        return data
    if compression not in ("bz2", "lz4"):
        return b""
    decoder: Any = bz2.BZ2Decompressor() if compression == "bz2" else lz4.frame.LZ4FrameDecompressor()
    out: list[bytes] = []
    for start in range(0, len(data), 16384):
        try:
            out.append(decoder.decompress(data[start : start + 16384]))
        except (OSError, ValueError, RuntimeError, EOFError):
            break
    return b"".join(out)


class _BagScan:
    """Reads the records of one bag into :class:`Streams`; damage is collected, not raised."""

    def __init__(self, source: IO[bytes], size: int, path: Path, streams: Streams) -> None:
        self.source = source
        self.size = size
        self.path = path
        self.streams = streams
        self.damage: list[IngestError] = []
        self.decodings: dict[tuple[str, str], tuple[tuple[Decoding, ...], str]] = {}
        self.records = 0
        self.index_pos: int | None = None

    def _error(self, kind: type[IngestError], reason: str, offset: int | None) -> None:
        self.damage.append(kind(self.path, NAME, reason, offset))

    def chunks(self) -> Iterator[Chunk]:
        magic = self.source.read(len(MAGIC))
        if magic != MAGIC:
            kind = TruncatedFile if MAGIC.startswith(magic) else CorruptRecord
            self._error(kind, "does not start with '#ROSBAG V2.0'", 0)
            return
        pos = len(MAGIC)
        while pos < self.size:
            record = self._read_record(pos)
            if record is None:
                return
            fields, data, end = record
            if end > self.size:
                yield from self._cut_chunk(fields, data, pos)
                return
            self.records += 1
            try:
                yield from self._record(fields, data, pos, top=True)
            except ValueError as exc:
                self._error(CorruptRecord, f"record is damaged ({exc}); skipped", pos)
            pos = end
        if self.index_pos is not None and self.index_pos > self.size:
            self._error(
                TruncatedFile,
                f"the index the bag header points to (byte {self.index_pos}) is missing",
                self.size,
            )
        elif self.index_pos == 0:
            self._error(TruncatedFile, "the bag was not closed (no index): read up to its end", self.size)

    def _read_record(self, pos: int) -> tuple[dict[str, bytes], bytes, int] | None:
        """Header fields, data and end offset of the record at ``pos``, or None (damage noted)."""
        head = self.source.read(4)
        if len(head) < 4:
            self._error(TruncatedFile, f"file ends inside a record after {self.records} records", pos)
            return None
        (header_len,) = _U32.unpack(head)
        if header_len > self.size - pos - 8:
            self._error(TruncatedFile, f"record header runs past the end after {self.records} records", pos)
            return None
        try:
            fields = _header_fields(self.source.read(header_len))
        except ValueError as exc:
            self._error(CorruptRecord, f"record header is damaged ({exc})", pos)
            return None
        (data_len,) = _U32.unpack(self.source.read(4))
        end = pos + 8 + header_len + data_len
        return fields, self.source.read(min(data_len, self.size - pos - 8 - header_len)), end

    def _cut_chunk(self, fields: dict[str, bytes], data: bytes, pos: int) -> Iterator[Chunk]:
        """The complete records at the start of a record the end of the file cuts (a chunk)."""
        before = self.streams.message_count
        if fields.get("op") == bytes([_CHUNK]):
            compression = fields.get("compression", b"").decode("ascii", errors="replace")
            try:
                yield from self._records_in(_partial_decompress(compression, data), pos, strict=False)
            except ValueError:
                pass  # the damage ends the recoverable part
        recovered = self.streams.message_count - before
        self._error(
            TruncatedFile,
            f"record data runs past the end after {self.records} records"
            + (f" ({recovered} messages recovered from its first part)" if recovered else ""),
            pos,
        )

    def _record(self, fields: dict[str, bytes], data: bytes, pos: int, top: bool) -> Iterator[Chunk]:
        op = fields.get("op", b"")
        if len(op) != 1:
            raise ValueError("record without an op code")
        opcode = op[0]
        if opcode == _MESSAGE:
            chunk = self._message(fields, data)
            if chunk is not None:
                yield chunk
        elif opcode == _CONNECTION:
            self._connection(fields, data)
        elif opcode == _CHUNK and top:
            yield from self._chunk(fields, data, pos)
        elif opcode == _BAG_HEADER and top:
            index = fields.get("index_pos", b"")
            if len(index) == 8:
                self.index_pos = int.from_bytes(index, "little")

    def _connection(self, fields: dict[str, bytes], data: bytes) -> None:
        conn = _u32(fields, "conn")
        if self.streams.has_channel(conn):
            return
        info = _header_fields(data)
        topic = fields.get("topic", info.get("topic", b"")).decode("utf-8")
        msgtype = info.get("type", b"").decode("utf-8")
        definition = info.get("message_definition", b"").decode("utf-8")
        key = (msgtype, definition)
        if key not in self.decodings:
            self.decodings[key] = ros_decodings(msgtype, "ros1msg", definition, ros1=True)
        candidates, why = self.decodings[key]
        self.streams.add_channel(conn, topic, msgtype, "ros1", candidates, why)

    def _message(self, fields: dict[str, bytes], data: bytes) -> Chunk | None:
        conn = _u32(fields, "conn")
        stamp = fields.get("time", b"")
        if len(stamp) != 8:
            raise ValueError("message without an 8-byte time")
        if not self.streams.has_channel(conn):
            raise ValueError(f"message of connection {conn} before its connection record")
        sec, nsec = struct.unpack("<II", stamp)
        return self.streams.add(conn, sec * 1_000_000_000 + nsec, data)

    def _chunk(self, fields: dict[str, bytes], data: bytes, pos: int) -> Iterator[Chunk]:
        compression = fields.get("compression", b"").decode("ascii", errors="replace")
        size = _u32(fields, "size")
        try:
            inner = _decompress(compression, data)
        except LookupError:
            self._error(UnsupportedFile, f"chunk compression {compression!r} is not supported; skipped", pos)
            return
        except (OSError, ValueError, RuntimeError, EOFError) as exc:
            before = self.streams.message_count
            yield from self._records_in(_partial_decompress(compression, data), pos, strict=False)
            recovered = self.streams.message_count - before
            reason = f"{compression} chunk does not decompress ({exc}); {recovered} earlier messages kept"
            self._error(CorruptRecord, reason, pos)
            return
        if len(inner) != size:
            self._error(CorruptRecord, f"chunk holds {len(inner)} bytes instead of {size}; skipped", pos)
            return
        yield from self._records_in(inner, pos, strict=True)

    def _records_in(self, inner: bytes, pos: int, strict: bool) -> Iterator[Chunk]:
        """The records of decompressed chunk data; ``strict``: an incomplete record is an error."""
        view = memoryview(inner)
        at = 0
        while at < len(view):
            header_len = _U32.unpack_from(view, at)[0] if len(view) - at >= 8 else len(view)
            data_len = (
                _U32.unpack_from(view, at + 4 + header_len)[0]
                if header_len <= len(view) - at - 8
                else len(view)
            )
            start = at + 8 + header_len
            if data_len > len(view) - start:
                if strict:
                    raise ValueError(f"record at chunk byte {at} runs past the chunk end")
                return
            record_fields = _header_fields(view[at + 4 : at + 4 + header_len])
            yield from self._record(record_fields, bytes(view[start : start + data_len]), pos, top=False)
            at = start + data_len


def can_read(path: Path) -> bool:
    """True when the file starts with the ROS bag 2.0 magic."""
    return starts_with(path, MAGIC)


def read(path: Path, ctx: ReadContext) -> Iterator[Chunk]:
    """Chunks of every topic of the bag (see the module docstring)."""
    path = Path(path)
    streams = Streams(path, NAME, ctx)
    try:
        with open(path, "rb") as source:
            scan = _BagScan(source, os.fstat(source.fileno()).st_size, path, streams)
            yield from scan.chunks()
    except OSError as exc:
        raise CorruptRecord(path, NAME, f"cannot be read: {exc}") from exc
    streams.settle(scan.damage)
    yield from streams.finish()


READER = Reader(
    name=NAME, suffixes=(".bag",), can_read=can_read, read=read, version=f"rosbags {version('rosbags')}"
)
