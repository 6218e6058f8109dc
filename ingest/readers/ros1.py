"""ROS 1 bags (``.bag``, format 2.0): one stream per topic, decoded with each connection's definition.

The bag is read record by record from its start (``#ROSBAG V2.0`` then records of header fields and
data; chunks are uncompressed, bz2 or lz4), so unindexed, truncated or unsorted bags are read up to
their damage. Each connection carries its full message definition, turned into a rosbags type store
(rosbags' Noetic types are the fallback for known type names). ``time_ns`` is the record time of each
message (ns since the Unix epoch); several connections of one topic with one type share its stream.

Losses: the index the bag header points to is read first. Messages read per topic are checked against
its chunk info records (or, in a bag that was not closed, against the index data records after every
chunk): each topic that falls short is a notice with a counted :class:`~ingest.model.Loss`; a cut bag,
whose index is gone, gets one per topic read with the count unknown (none when every chunk the bag
header announces was read). After a damaged record the scan goes on at the next chunk the index lists.
Chunk sizes are bounded before decompressing (see :mod:`ingest.readers.decompress`).
"""

from __future__ import annotations

import bisect
import os
import struct
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from importlib.metadata import version
from pathlib import Path
from typing import IO

from ingest.errors import CorruptRecord, IngestError, TruncatedFile, UnsupportedFile
from ingest.model import Chunk, ReadContext, Reader
from ingest.readers.decompress import decompress, decompress_prefix
from ingest.readers.flatten import Announced, Decoding, Streams, ros_decodings
from ingest.readers.sniff import starts_with

NAME = "ros1"
MAGIC = b"#ROSBAG V2.0\n"

_MESSAGE, _BAG_HEADER, _INDEX_DATA, _CHUNK, _CHUNK_INFO, _CONNECTION = 0x02, 0x03, 0x04, 0x05, 0x06, 0x07
_LOSSY_OPS = (bytes([_MESSAGE]), bytes([_CHUNK]))
_BAG_HEADER_MAX = 1 << 16
"""Bytes read for the bag header record (4096 as written, padding included)."""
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


def _records(view: memoryview) -> Iterator[tuple[dict[str, bytes], memoryview, int]]:
    """Header fields, data and offset of each record of ``view``; raises ``ValueError`` on damage."""
    at = 0
    while at < len(view):
        if len(view) - at < 8:
            raise ValueError(f"record at byte {at} is cut")
        (header_len,) = _U32.unpack_from(view, at)
        if header_len > len(view) - at - 8:
            raise ValueError(f"record header at byte {at} runs past the end")
        (data_len,) = _U32.unpack_from(view, at + 4 + header_len)
        start = at + 8 + header_len
        if data_len > len(view) - start:
            raise ValueError(f"record data at byte {at} runs past the end")
        yield _header_fields(view[at + 4 : at + 4 + header_len]), view[start : start + data_len], at
        at = start + data_len


@dataclass(frozen=True)
class _Connection:
    """A connection record: its id, topic, message type and full definition."""

    conn: int
    topic: str
    msgtype: str
    definition: str


def _parse_connection(fields: dict[str, bytes], data: bytes | memoryview) -> _Connection:
    info = _header_fields(data)
    return _Connection(
        _u32(fields, "conn"),
        fields.get("topic", info.get("topic", b"")).decode("utf-8"),
        info.get("type", b"").decode("utf-8"),
        info.get("message_definition", b"").decode("utf-8"),
    )


@dataclass
class BagIndex:
    """What a closed bag's index (at ``index_pos``, after the last chunk) announces.

    Attributes:
        connections: the connection records the index repeats, by id.
        counts: messages per connection id, summed over the chunk info records.
        chunk_positions: byte offsets of the chunks, ascending.
    """

    connections: dict[int, _Connection] = field(default_factory=dict)
    counts: Counter[int] = field(default_factory=Counter)
    chunk_positions: list[int] = field(default_factory=list)


def _chunk_info(fields: dict[str, bytes], data: memoryview, index: BagIndex) -> None:
    position = fields.get("chunk_pos", b"")
    if len(position) != 8:
        raise ValueError("chunk info without an 8-byte chunk_pos")
    entries = _u32(fields, "count")
    if len(data) != 8 * entries:
        raise ValueError(f"chunk info announces {entries} connections in {len(data)} bytes")
    index.chunk_positions.append(int.from_bytes(position, "little"))
    for at in range(0, len(data), 8):
        conn, count = struct.unpack_from("<II", data, at)
        index.counts[conn] += count


def _bag_index(section: memoryview) -> BagIndex:
    """The connection and chunk info records of the index section; raises ``ValueError`` on damage."""
    index = BagIndex()
    for fields, data, _ in _records(section):
        op = fields.get("op", b"")
        if op == bytes([_CONNECTION]):
            connection = _parse_connection(fields, data)
            index.connections.setdefault(connection.conn, connection)
        elif op == bytes([_CHUNK_INFO]):
            _chunk_info(fields, data, index)
    index.chunk_positions.sort()
    return index


class _BagScan:
    """Reads the records of one bag into :class:`Streams`; damage is collected, not raised.

    The bag header and the index it points to are read first: the chunk info records give the
    messages each connection should have, the chunk positions let the scan go on at the next chunk
    after a damaged record. ``lossy`` says whether some damage may have cost messages.
    """

    def __init__(self, source: IO[bytes], size: int, path: Path, streams: Streams) -> None:
        self.source = source
        self.size = size
        self.path = path
        self.streams = streams
        self.damage: list[IngestError] = []
        self.lossy = False
        self.decodings: dict[tuple[str, str], tuple[tuple[Decoding, ...], str]] = {}
        self.records = 0
        self.index_pos: int | None = None
        self.chunk_count: int | None = None
        self.index: BagIndex | None = None
        self.chunks_read: set[int] = set()
        self.chunks_seen = 0
        self.indexed_chunks: set[int] = set()
        self.indexed_counts: Counter[int] = Counter()
        self.resynced = False
        self.complete = False

    def _error(self, kind: type[IngestError], reason: str, offset: int | None, lossy: bool = True) -> None:
        self.damage.append(kind(self.path, NAME, reason, offset))
        self.lossy = self.lossy or lossy

    def read_index(self) -> None:
        """The bag header's ``index_pos`` and ``chunk_count``, and the index they point to (a damaged
        index is noted: it costs no message, but the counts cannot be checked)."""
        try:
            fields, _, _ = next(_records(memoryview(self._read_at(len(MAGIC), _BAG_HEADER_MAX))))
        except (ValueError, StopIteration):
            return  # the scan reports the damaged first record
        if fields.get("op") != bytes([_BAG_HEADER]):
            return
        index = fields.get("index_pos", b"")
        self.index_pos = int.from_bytes(index, "little") if len(index) == 8 else None
        count = fields.get("chunk_count", b"")
        self.chunk_count = int.from_bytes(count, "little") if len(count) == 4 else None
        if self.index_pos is None or not len(MAGIC) < self.index_pos < self.size:
            return
        try:
            self.index = _bag_index(memoryview(self._read_at(self.index_pos, self.size - self.index_pos)))
        except (ValueError, UnicodeDecodeError) as exc:
            reason = f"the index is damaged ({exc}): its message counts are not used"
            self._error(CorruptRecord, reason, self.index_pos, lossy=False)

    def _read_at(self, pos: int, length: int) -> bytes:
        self.source.seek(pos)
        return self.source.read(max(0, min(length, self.size - pos)))

    def chunks(self) -> Iterator[Chunk]:
        magic = self.source.read(len(MAGIC))
        if magic != MAGIC:
            kind = TruncatedFile if MAGIC.startswith(magic) else CorruptRecord
            self._error(kind, "does not start with '#ROSBAG V2.0'", 0)
            return
        self.read_index()
        self.source.seek(len(MAGIC))
        pos = previous = len(MAGIC)
        while pos < self.size:
            try:
                fields, data, end = self._read_record(pos)
            except _Broken as broken:
                target = self._resync_target(previous)
                self._error(broken.kind, broken.reason + _going_on(target), pos, not self._after_chunks(pos))
            else:
                if end <= self.size:
                    self.records += 1
                    try:
                        yield from self._record(fields, data, pos, top=True)
                    except ValueError as exc:
                        lossy = fields.get("op") in _LOSSY_OPS
                        self._error(CorruptRecord, f"record is damaged ({exc}); skipped", pos, lossy)
                    previous, pos = pos, end
                    continue
                besides = pos if fields.get("op") == bytes([_CHUNK]) else None
                target = self._resync_target(previous, besides)
                yield from self._cut_chunk(fields, data, pos, target)
            if target is None:
                return
            pos = previous = target
            self.source.seek(pos)
        self.complete = True
        self._check_closed()

    def _after_chunks(self, pos: int) -> bool:
        """True when damage at ``pos`` cannot cost a message: it is in the index section, or every
        chunk the bag header announces was read before it."""
        in_index = self.index_pos is not None and 0 < self.index_pos <= pos
        return in_index or (bool(self.chunk_count) and self.chunks_seen >= (self.chunk_count or 0))

    def _check_closed(self) -> None:
        if self.index_pos is not None and self.index_pos > self.size:
            self._error(
                TruncatedFile,
                f"the index the bag header points to (byte {self.index_pos}) is missing",
                self.size,
                lossy=not self._after_chunks(self.size),
            )
        elif self.index_pos == 0:
            self._error(TruncatedFile, "the bag was not closed (no index): read up to its end", self.size)

    def _resync_target(self, after: int, besides: int | None = None) -> int | None:
        """The first chunk after byte ``after`` the index lists and the scan has not read (nor is
        reading now, at ``besides``); None: the scan ends."""
        if self.index is None:
            return None
        at = bisect.bisect_right(self.index.chunk_positions, after)
        for start in self.index.chunk_positions[at:]:
            if start not in self.chunks_read and start != besides and start < self.size:
                self.resynced = True
                return start
        return None

    def _kind(self) -> type[IngestError]:
        """A record running past the end is a cut file, unless the bag's index is intact."""
        return CorruptRecord if self.index is not None else TruncatedFile

    def _read_record(self, pos: int) -> tuple[dict[str, bytes], bytes, int]:
        """Header fields, data and end offset of the record at ``pos`` (the data is cut where the file
        ends); raises :class:`_Broken` when its header cannot be read."""
        head = self.source.read(4)
        if len(head) < 4:
            raise _Broken(TruncatedFile, f"file ends inside a record after {self.records} records")
        (header_len,) = _U32.unpack(head)
        if header_len > self.size - pos - 8:
            raise _Broken(self._kind(), f"record header runs past the end after {self.records} records")
        try:
            fields = _header_fields(self.source.read(header_len))
        except ValueError as exc:
            raise _Broken(CorruptRecord, f"record header is damaged ({exc})") from exc
        (data_len,) = _U32.unpack(self.source.read(4))
        end = pos + 8 + header_len + data_len
        return fields, self.source.read(min(data_len, self.size - pos - 8 - header_len)), end

    def _cut_chunk(
        self, fields: dict[str, bytes], data: bytes, pos: int, target: int | None
    ) -> Iterator[Chunk]:
        """The complete records at the start of a record the end of the file cuts (a chunk)."""
        before = self.streams.message_count
        if fields.get("op") == bytes([_CHUNK]):
            self.chunks_read.add(pos)
            compression = fields.get("compression", b"").decode("ascii", errors="replace")
            size = _u32_or(fields, "size", 1 << 32)
            try:
                yield from self._records_in(decompress_prefix(compression, data, size), pos, strict=False)
            except ValueError:
                pass  # the damage ends the recoverable part
        recovered = self.streams.message_count - before
        reason = f"record data runs past the end after {self.records} records" + (
            f" ({recovered} messages recovered from its first part)" if recovered else ""
        )
        if fields.get("op") == bytes([_CHUNK]) and self.chunk_count:
            reason += f"; chunk {len(self.chunks_read)} of the {self.chunk_count} the bag header announces"
        reason += _going_on(target)
        self._error(self._kind(), reason, pos, lossy=not self._after_chunks(pos))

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
            self._declare(_parse_connection(fields, data))
        elif opcode == _CHUNK and top:
            self.chunks_read.add(pos)
            self.chunks_seen += 1
            yield from self._chunk(fields, data, pos)
        elif opcode == _INDEX_DATA and top:
            self._index_data(fields)

    def _index_data(self, fields: dict[str, bytes]) -> None:
        """Count the messages an index data record (after each chunk) lists for its connection."""
        conn, count = _u32(fields, "conn"), _u32(fields, "count")
        self.indexed_chunks.add(self.chunks_seen)
        self.indexed_counts[conn] += count

    def _declare(self, connection: _Connection) -> None:
        if self.streams.has_channel(connection.conn):
            return
        key = (connection.msgtype, connection.definition)
        if key not in self.decodings:
            self.decodings[key] = ros_decodings(
                connection.msgtype, "ros1msg", connection.definition, ros1=True
            )
        candidates, why = self.decodings[key]
        self.streams.add_channel(
            connection.conn, connection.topic, connection.msgtype, "ros1", candidates, why
        )

    def _message(self, fields: dict[str, bytes], data: bytes) -> Chunk | None:
        conn = _u32(fields, "conn")
        stamp = fields.get("time", b"")
        if len(stamp) != 8:
            raise ValueError("message without an 8-byte time")
        if not self.streams.has_channel(conn) and self.index is not None and conn in self.index.connections:
            self._declare(self.index.connections[conn])  # its own record is damaged; the index repeats it
        if not self.streams.has_channel(conn):
            raise ValueError(f"message of connection {conn} before its connection record")
        sec, nsec = struct.unpack("<II", stamp)
        return self.streams.add(conn, sec * 1_000_000_000 + nsec, data)

    def _chunk(self, fields: dict[str, bytes], data: bytes, pos: int) -> Iterator[Chunk]:
        compression = fields.get("compression", b"").decode("ascii", errors="replace")
        size = _u32(fields, "size")
        try:
            inner = decompress(compression, data, size)
        except LookupError:
            self._error(UnsupportedFile, f"chunk compression {compression!r} is not supported; skipped", pos)
            return
        except ValueError as exc:
            before = self.streams.message_count
            yield from self._records_in(decompress_prefix(compression, data, size), pos, strict=False)
            recovered = self.streams.message_count - before
            reason = f"{compression} chunk is damaged ({exc}); {recovered} earlier messages kept"
            self._error(CorruptRecord, reason, pos)
            return
        yield from self._records_in(inner, pos, strict=True)

    def _records_in(self, inner: bytes, pos: int, strict: bool) -> Iterator[Chunk]:
        """The records of decompressed chunk data; ``strict``: an incomplete record is an error.

        A record whose bounds are sound but whose header or data is damaged is skipped (and noted).
        """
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
            try:
                record_fields = _header_fields(view[at + 4 : at + 4 + header_len])
                yield from self._record(record_fields, bytes(view[start : start + data_len]), pos, top=False)
            except (ValueError, UnicodeDecodeError) as exc:
                reason = f"record at chunk byte {at} is damaged ({exc}); skipped"
                self._error(CorruptRecord, reason, pos, lossy=True)
            at = start + data_len

    def announced(self) -> Announced:
        """The messages per topic the bag announces: its index's chunk info records, or else (an
        unclosed bag read to its end, every chunk followed by its index data) those index data."""
        if self.index is not None:
            if not self.index.counts:
                return Announced("its index", total=0)
            return self._by_topic("its chunk info records", self.index.counts)
        indexed = self.indexed_chunks == set(range(1, self.chunks_seen + 1)) and self.chunks_seen > 0
        if indexed and self.complete and not self.resynced:
            return self._by_topic("its index data records", self.indexed_counts)
        return Announced()

    def _by_topic(self, source: str, counts: Counter[int]) -> Announced:
        by_topic: Counter[str] = Counter()
        unattributed = 0
        channels = self.streams.channels
        for conn, count in counts.items():
            if conn in channels:
                by_topic[channels[conn].topic] += count
            elif self.index is not None and conn in self.index.connections:
                by_topic[self.index.connections[conn].topic] += count
            else:
                unattributed += count
        return Announced(source, dict(by_topic), unattributed=unattributed)


class _Broken(Exception):
    """A top-level record whose header cannot be read: the scan ends there, or goes on at the next
    chunk the index lists."""

    def __init__(self, kind: type[IngestError], reason: str) -> None:
        super().__init__(reason)
        self.kind = kind
        self.reason = reason


def _going_on(target: int | None) -> str:
    return "" if target is None else f"; reading on at the next chunk (byte {target})"


def _u32_or(fields: dict[str, bytes], name: str, default: int) -> int:
    try:
        return _u32(fields, name)
    except ValueError:
        return default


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
    streams.settle(scan.damage, scan.announced(), scan.lossy)
    yield from streams.finish()


READER = Reader(
    name=NAME, suffixes=(".bag",), can_read=can_read, read=read, version=f"rosbags {version('rosbags')}"
)
