"""Vector BLF (binary logging format) -> ``can_raw`` tables, vectorised.

A BLF file is a 144-byte ``LOGG`` header (start time as a UTC SYSTEMTIME) followed by top-level
``LOBJ`` objects, nearly all of them LOG_CONTAINERs (type 10) holding zlib-compressed (method 2) or
stored (method 0) bytes. The uncompressed bytes of consecutive containers form one stream of
``LOBJ`` objects (an object may straddle two containers), each padded by ``object size % 4`` bytes.

The parser loops in Python over the containers only (128 KiB each). Within the uncompressed stream
it finds every ``LOBJ`` signature with numpy, checks that the signatures form one chain of
``offset + size + padding`` links (the usual case; a walk over the object headers is the fallback
when payload bytes happen to spell ``LOBJ``) and then reads the fields of all objects of a type
at once by fancy indexing. Object types read: CAN_MESSAGE (1), CAN_MESSAGE2 (86), CAN_FD_MESSAGE
(100), CAN_FD_MESSAGE_64 (101), CAN_ERROR_EXT (73) and CAN_ERROR (2); others are counted and skipped.

Times: object timestamps are 10 µs (object flag 1) or 1 ns (flag 2) ticks since the header's start
time. With a valid start time, ``time_ns`` is Unix epoch ns; without one (all-zero SYSTEMTIME) it is
ns since the earliest frame of the file.
"""

from __future__ import annotations

import calendar
import struct
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
from isal import isal_zlib as zlib  # ISA-L inflate: same API as zlib, about 10x faster

from ingest.can.frames import first_time_ns, frames_table, gather_ranges, shift_time
from ingest.errors import CorruptRecord, TruncatedFile, UnsupportedFile

MAGIC = b"LOGG"
OBJECT_MAGIC = b"LOBJ"
FILE_HEADER = struct.Struct("<4sLBBBBBBBBQQLL8H8H")
OBJECT_BASE = struct.Struct("<4sHHLL")
CONTAINER_HEADER = struct.Struct("<H6xL4x")

LOG_CONTAINER = 10
CAN_MESSAGE = 1
CAN_ERROR = 2
CAN_ERROR_EXT = 73
CAN_MESSAGE2 = 86
CAN_FD_MESSAGE = 100
CAN_FD_MESSAGE_64 = 101
FRAME_TYPES = (CAN_MESSAGE, CAN_ERROR, CAN_ERROR_EXT, CAN_MESSAGE2, CAN_FD_MESSAGE, CAN_FD_MESSAGE_64)

#: Smallest object body (after the object header) each frame type needs, bytes.
_MIN_BODY = {
    CAN_MESSAGE: 16,
    CAN_MESSAGE2: 16,
    CAN_FD_MESSAGE: 20,
    CAN_FD_MESSAGE_64: 40,
    CAN_ERROR_EXT: 32,
    CAN_ERROR: 4,
}

_EXTENDED_FLAG = 0x80000000
_ID_MASK = 0x1FFFFFFF
_TIME_TEN_MICS = 1
_BATCH_BYTES = 16 << 20

Notify = Callable[[str], None]


@dataclass(frozen=True)
class BlfHeader:
    """What the file header says.

    Attributes:
        header_size: bytes before the first object.
        file_size: file size recorded by the writer, bytes.
        object_count: objects the writer counted.
        start_ns: measurement start, Unix epoch ns (None when the header has no valid time).
    """

    header_size: int
    file_size: int
    object_count: int
    start_ns: int | None


def systemtime_ns(fields: tuple[int, ...]) -> int | None:
    """A Windows SYSTEMTIME (year, month, weekday, day, h, min, s, ms) read as UTC -> Unix ns."""
    year, month, _weekday, day, hour, minute, second, millis = fields
    if year < 1980 or not (1 <= month <= 12 and 1 <= day <= 31 and hour < 24 and minute < 60 and second < 61):
        return None
    try:
        seconds = calendar.timegm((year, month, day, hour, minute, second, 0, 0, 0))
    except (ValueError, OverflowError):
        return None
    return seconds * 1_000_000_000 + millis * 1_000_000


def read_header(path: Path, reader: str, head: bytes) -> BlfHeader:
    """Parse the ``LOGG`` file header (``head`` = the first bytes of the file)."""
    if len(head) < FILE_HEADER.size:
        raise TruncatedFile(
            path, reader, f"file header needs {FILE_HEADER.size} bytes, file has {len(head)}", 0
        )
    values = FILE_HEADER.unpack_from(head)
    if values[0] != MAGIC:
        raise CorruptRecord(path, reader, f"file signature is {values[0]!r}, not {MAGIC!r}", 0)
    if values[1] < FILE_HEADER.size:
        raise CorruptRecord(path, reader, f"file header size {values[1]} is below {FILE_HEADER.size}", 4)
    return BlfHeader(values[1], values[10], values[12], systemtime_ns(values[14:22]))


class _Fields:
    """Little-endian integers at arbitrary byte offsets of a buffer, through zero-copy typed views."""

    def __init__(self, buf: bytes) -> None:
        self.buf = buf
        self.a = np.frombuffer(buf, dtype=np.uint8)
        self._views: dict[tuple[str, int], np.ndarray] = {}

    def _view(self, dtype: str, shift: int) -> np.ndarray:
        key = (dtype, shift)
        if key not in self._views:
            size = np.dtype(dtype).itemsize
            count = max(0, (len(self.buf) - shift) // size)
            self._views[key] = np.frombuffer(self.buf, dtype=dtype, count=count, offset=shift if count else 0)
        return self._views[key]

    def read(self, pos: np.ndarray, dtype: str) -> np.ndarray:
        """The ``dtype`` value (``"<u2"``, ``"<u4"``, ``"<u8"``) at each byte offset ``pos``."""
        size = np.dtype(dtype).itemsize
        if size == 1:
            return self.a[pos]
        if not len(pos):
            return np.zeros(0, dtype=dtype)
        shift = pos & (size - 1)
        index = pos >> (size.bit_length() - 1)
        first = int(shift[0])
        if not (shift != first).any():
            return self._view(dtype, first)[index]
        out = np.empty(len(pos), dtype=dtype)
        for k in range(size):
            hit = shift == k
            if hit.any():
                out[hit] = self._view(dtype, k)[index[hit]]
        return out

    def payloads(self, start: np.ndarray, length: np.ndarray) -> np.ndarray:
        """``length[i]`` bytes from each ``start[i]``, concatenated."""
        if len(length) and int(length.max()) <= 8 and int(start.max()) + 8 <= len(self.buf):
            block = self.read(start, "<u8").view(np.uint8).reshape(-1, 8)
            return block[np.arange(8) < length[:, None]]
        return gather_ranges(self.a, start, length)


@dataclass
class _Stats:
    """Running counts of one file's objects."""

    skipped: Counter[int] = field(default_factory=Counter)
    malformed: Counter[int] = field(default_factory=Counter)
    short_fd64: int = 0
    frames: int = 0


def _chain(fields: _Fields, final: bool) -> tuple[np.ndarray, int, int | None]:
    """Offsets of the complete objects of the buffer, bytes consumed, and the offset of a broken header.

    The buffer starts at an object. Objects whose padding is not yet in it stay unconsumed unless
    ``final``.
    """
    buf, a = fields.buf, fields.a
    n = len(a)
    if n < 16:
        return np.zeros(0, dtype=np.int64), 0, None
    cand = np.flatnonzero(a[: n - 15] == 0x4C)
    cand = cand[(a[cand + 1] == 0x4F) & (a[cand + 2] == 0x42) & (a[cand + 3] == 0x4A)].astype(np.int64)
    if len(cand) and cand[0] == 0:
        size = fields.read(cand + 8, "<u4").astype(np.int64)
        nxt = cand + size + size % 4
        if bool(np.all(nxt[:-1] == cand[1:])) and bool(np.all(size >= 16)):
            complete = (cand + size <= n) if final else (nxt <= n)
            count = len(cand) if complete.all() else int(np.argmin(complete))
            consumed = int(nxt[count - 1]) if count else 0
            if count == len(cand) and n - consumed >= 16:
                return cand[:count], consumed, consumed
            return cand[:count], min(consumed, n), None
    offsets: list[int] = []
    pos = 0
    while pos + 16 <= n:
        if buf[pos : pos + 4] != OBJECT_MAGIC:
            return np.array(offsets, dtype=np.int64), pos, pos
        size = OBJECT_BASE.unpack_from(buf, pos)[3]
        if size < 16:
            return np.array(offsets, dtype=np.int64), pos, pos
        step = size + size % 4
        if pos + (size if final else step) > n:
            break
        offsets.append(pos)
        pos += step
    return np.array(offsets, dtype=np.int64), min(pos, n), None


def _frames(
    fields: _Fields, obj: np.ndarray, start_ns: int, absolute: bool, stats: _Stats
) -> pa.Table | None:
    """The frames among the objects at offsets ``obj`` of the uncompressed stream."""
    if not len(obj):
        return None

    def u8(pos: np.ndarray) -> np.ndarray:
        return fields.read(pos, "<u1").astype(np.uint32)

    def u16(pos: np.ndarray) -> np.ndarray:
        return fields.read(pos, "<u2").astype(np.uint32)

    def u32(pos: np.ndarray) -> np.ndarray:
        return fields.read(pos, "<u4")

    def u64(pos: np.ndarray) -> np.ndarray:
        return fields.read(pos, "<u8")

    header_size = u16(obj + 4).astype(np.int64)
    version = u16(obj + 6)
    size = u32(obj + 8).astype(np.int64)
    kind = u32(obj + 12).astype(np.int64)
    known = np.isin(kind, FRAME_TYPES)
    for t, count in zip(*np.unique(kind[~known], return_counts=True), strict=True):
        stats.skipped[int(t)] += int(count)
    obj, header_size, version, size, kind = (
        obj[known],
        header_size[known],
        version[known],
        size[known],
        kind[known],
    )
    body_len = size - header_size
    min_body = np.zeros(len(kind), dtype=np.int64)
    for t, need in _MIN_BODY.items():
        min_body[kind == t] = need
    good = np.isin(version, (1, 2)) & (header_size >= 32) & (body_len >= min_body)
    for t, count in zip(*np.unique(kind[~good], return_counts=True), strict=True):
        stats.malformed[int(t)] += int(count)
    obj, header_size, size, kind, body_len = (
        obj[good],
        header_size[good],
        size[good],
        kind[good],
        body_len[good],
    )
    n = len(obj)
    if not n:
        return None
    flags = u32(obj + 16)
    ticks = u64(obj + 24).astype(np.int64)
    time_ns = np.where((flags & 3) == _TIME_TEN_MICS, ticks * 10_000, ticks) + np.int64(start_ns)
    body = obj + header_size

    channel = u16(body)
    raw_id = u32(body + 4)
    dlc = u8(body + 3)
    remote = np.zeros(n, dtype=bool)
    is_fd = np.zeros(n, dtype=bool)
    is_error = np.zeros(n, dtype=bool)
    data_start = body + 8
    data_len = np.zeros(n, dtype=np.int64)

    classic = (kind == CAN_MESSAGE) | (kind == CAN_MESSAGE2)
    remote[classic] = (u8(body[classic] + 2) & 0x80) != 0
    data_len[classic] = np.minimum(dlc[classic], 8)

    fd = kind == CAN_FD_MESSAGE
    if fd.any():
        b = body[fd]
        remote[fd] = (u8(b + 2) & 0x80) != 0
        is_fd[fd] = (u8(b + 13) & 0x1) != 0
        data_start[fd] = b + 20
        data_len[fd] = np.minimum(np.minimum(u8(b + 14), 64), body_len[fd] - 20)

    fd64 = kind == CAN_FD_MESSAGE_64
    if fd64.any():
        b = body[fd64]
        channel[fd64] = u8(b)
        dlc[fd64] = u8(b + 1)
        fd_flags = u32(b + 12)
        remote[fd64] = (fd_flags & 0x0010) != 0
        is_fd[fd64] = (fd_flags & 0x1000) != 0
        valid = u8(b + 2).astype(np.int64)
        present = body_len[fd64] - 40
        stats.short_fd64 += int(np.count_nonzero((valid > present) & ~remote[fd64]))
        data_start[fd64] = b + 40
        data_len[fd64] = np.minimum(valid, present)

    err_ext = kind == CAN_ERROR_EXT
    if err_ext.any():
        b = body[err_ext]
        is_error[err_ext] = True
        dlc[err_ext] = u8(b + 10)
        raw_id[err_ext] = u32(b + 16)
        data_start[err_ext] = b + 24
        data_len[err_ext] = np.minimum(dlc[err_ext], 8)

    err = kind == CAN_ERROR
    is_error[err] = True
    raw_id[err] = 0
    dlc[err] = 0
    data_len[err] = 0
    data_len[remote] = 0

    stats.frames += n
    return frames_table(
        time_ns=time_ns,
        bus=channel,
        arbitration_id=raw_id & _ID_MASK,
        is_extended=(raw_id & _EXTENDED_FLAG) != 0,
        is_remote=remote,
        is_error=is_error,
        is_fd=is_fd,
        dlc=dlc,
        data_length=data_len,
        data=fields.payloads(data_start, data_len),
        absolute=absolute,
    )


@dataclass
class _Damage:
    """Where and how the file is broken."""

    offset: int
    reason: str
    truncated: bool
    unsupported: bool = False


def _containers(path: Path, reader: str, header: BlfHeader, stats: _Stats) -> Iterator[bytes | _Damage]:
    """The uncompressed bytes of each LOG_CONTAINER in file order; a :class:`_Damage` ends it."""
    with path.open("rb") as fh:
        fh.seek(header.header_size)
        pos = header.header_size
        while True:
            head = fh.read(OBJECT_BASE.size)
            if not head:
                return
            if len(head) < OBJECT_BASE.size:
                yield _Damage(pos, "file ends inside an object header", True)
                return
            magic, _hsize, _version, size, kind = OBJECT_BASE.unpack(head)
            if magic != OBJECT_MAGIC:
                yield _Damage(pos, f"object signature is {magic!r}, not {OBJECT_MAGIC!r}", False)
                return
            if size < OBJECT_BASE.size:
                yield _Damage(pos, f"object size {size} is below {OBJECT_BASE.size}", False)
                return
            body = fh.read(size - OBJECT_BASE.size)
            truncated = len(body) < size - OBJECT_BASE.size
            if kind == LOG_CONTAINER:
                if len(body) < CONTAINER_HEADER.size:
                    yield _Damage(pos, "file ends inside a log container header", True)
                    return
                method, _unc = CONTAINER_HEADER.unpack_from(body)
                payload = body[CONTAINER_HEADER.size :]
                if method == 0:
                    yield payload
                elif method == 2:
                    inflate = zlib.decompressobj()
                    try:
                        data = inflate.decompress(payload)
                    except zlib.error as exc:
                        yield _Damage(pos, f"log container's zlib stream is corrupt ({exc})", False)
                        return
                    yield data
                    if not truncated and not inflate.eof:
                        yield _Damage(pos, "log container's zlib stream ends early", False)
                        return
                else:
                    yield _Damage(
                        pos, f"log container compression method {method} is not supported", False, True
                    )
                    return
            else:
                stats.skipped[kind] += 1
            if truncated:
                yield _Damage(pos, f"file ends inside a {size}-byte object", True)
                return
            fh.seek(size % 4, 1)
            pos += size + size % 4


def _describe_types(counts: Counter[int]) -> str:
    return ", ".join(f"type {t} x{c}" for t, c in sorted(counts.items()))


def read_blf(path: Path, notify: Notify, reader: str = "blf") -> Iterator[pa.Table]:
    """The frames of a BLF file as ``can_raw`` tables (about 16 MiB of objects each), in file order.

    Frames before a truncation or a corrupt container are yielded and ``notify`` is told what was
    lost; :class:`~ingest.errors.TruncatedFile` / :class:`~ingest.errors.CorruptRecord` when no
    frame precedes the damage. Skipped (non-frame) objects are reported through ``notify``.
    """
    with path.open("rb") as fh:
        head = fh.read(FILE_HEADER.size)
    header = read_header(path, reader, head)
    size_on_disk = path.stat().st_size
    if size_on_disk < header.header_size:
        raise TruncatedFile(
            path, reader, f"file header is {header.header_size} bytes, file has {size_on_disk}", 0
        )
    stats = _Stats()
    absolute = header.start_ns is not None
    start_ns = header.start_ns or 0
    held: list[pa.Table] = []
    pending = b""
    damage: _Damage | None = None
    broken: int | None = None
    base = 0

    def advance(consumed: int) -> None:
        nonlocal pending, base
        pending = pending[consumed:]
        base += consumed

    def parse(final: bool) -> Iterator[pa.Table]:
        nonlocal broken
        fields = _Fields(pending)
        obj, consumed, bad = _chain(fields, final)
        table = _frames(fields, obj, start_ns, absolute, stats)
        if bad is not None:
            broken = base + bad
            consumed = len(pending)
        advance(consumed)
        if table is not None:
            yield table

    def emit(tables: Iterator[pa.Table]) -> Iterator[pa.Table]:
        for table in tables:
            if absolute:
                yield table
            else:
                held.append(table)

    parts: list[bytes] = []
    size = 0
    for item in _containers(path, reader, header, stats):
        if isinstance(item, _Damage):
            damage = item
            break
        parts.append(item)
        size += len(item)
        if size >= _BATCH_BYTES:
            pending += b"".join(parts)
            parts, size = [], 0
            yield from emit(parse(final=False))
            if broken is not None:
                break
    if broken is None:
        pending += b"".join(parts)
        yield from emit(parse(final=True))
    if not absolute and held:
        origin = first_time_ns(held)
        for table in held:
            yield shift_time(table, origin)
    _report(path, reader, header, stats, damage, broken, len(pending), notify)


def _report(
    path: Path,
    reader: str,
    header: BlfHeader,
    stats: _Stats,
    damage: _Damage | None,
    broken: int | None,
    leftover: int,
    notify: Notify,
) -> None:
    """Raise for a damaged file without frames; otherwise tell ``notify`` what was lost or skipped."""
    problem = None
    if damage is not None and damage.unsupported and stats.frames == 0:
        raise UnsupportedFile(path, reader, damage.reason, damage.offset)
    if damage is not None:
        problem = (damage.reason, damage.offset, damage.truncated)
    elif broken is not None:
        problem = (f"object stream broken at uncompressed offset {broken}", None, False)
    elif leftover:
        problem = (f"the last object is incomplete ({leftover} bytes)", None, True)
    if problem is not None:
        reason, offset, truncated = problem
        if stats.frames == 0:
            error = TruncatedFile if truncated else CorruptRecord
            raise error(path, reader, f"{reason}; no CAN frame before it", offset)
        where = f" at byte {offset}" if offset is not None else ""
        notify(
            f"{reason}{where}: kept the {stats.frames} frames before it, the rest of the file is lost "
            f"(header counts {header.object_count} objects, file size {header.file_size} bytes)"
        )
    if stats.skipped:
        notify(
            f"skipped {sum(stats.skipped.values())} objects that are not CAN frames "
            f"({_describe_types(stats.skipped)})"
        )
    if stats.malformed:
        notify(
            f"skipped {sum(stats.malformed.values())} CAN objects too short for their type or with an "
            f"unknown header version ({_describe_types(stats.malformed)})"
        )
    if stats.short_fd64:
        notify(
            f"{stats.short_fd64} CAN_FD_MESSAGE_64 objects hold fewer data bytes than their valid-length "
            "field; kept the bytes present"
        )
