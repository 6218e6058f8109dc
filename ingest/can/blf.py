"""Vector BLF (binary logging format) -> ``can_raw`` tables, vectorised.

A BLF file is a 144-byte ``LOGG`` header (start time as a UTC SYSTEMTIME) followed by top-level
``LOBJ`` objects, nearly all of them LOG_CONTAINERs (type 10) holding zlib-compressed (method 2) or
stored (method 0) bytes. The uncompressed bytes of consecutive containers form one stream of
``LOBJ`` objects (an object may straddle two containers), each padded by ``object size % 4`` bytes,
except where the next object starts right at its end (Vector writes CAN FD objects unpadded).

The parser loops in Python over the containers only (128 KiB each). Within the uncompressed stream
it finds every ``LOBJ`` signature with numpy, checks that the signatures form one chain of
``offset + size + padding`` links (the usual case; a walk over the object headers is the fallback
when payload bytes happen to spell ``LOBJ``) and then reads the fields of all objects of a type
at once by fancy indexing. Object types read: CAN_MESSAGE (1), CAN_MESSAGE2 (86), CAN_FD_MESSAGE
(100), CAN_FD_MESSAGE_64 (101), CAN_ERROR_EXT (73) and CAN_ERROR (2); others are counted and skipped.
A payload is read whole wherever the object's header size and layout put it; a frame whose object
holds fewer bytes than its DLC or valid-length field says keeps the bytes present and is counted
in a notice, by type and length.

Times: object timestamps are 10 µs (object flag 1) or 1 ns (flag 2) ticks since the header's start
time. With a valid start time, ``time_ns`` is Unix epoch ns; without one (all-zero SYSTEMTIME) it is
ns since the earliest frame of the file.

Losses are counted in objects against the header's object count (:func:`object_loss`): a file cut
short, a corrupt container or a broken object stream keeps the frames before the damage and reports
``Loss("objects", read, announced)``, or ``announced`` None when the writer never completed the header.
Sizes from the file are bounded before they are used: no object is read beyond the end of the file,
whatever its size field says, and no container inflates beyond its declared uncompressed size, itself
capped at deflate's 1032:1 of its compressed bytes.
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

from ingest.can.frames import (
    Notify,
    Progress,
    dlc_to_length,
    first_time_ns,
    frames_table,
    gather_ranges,
    shift_time,
)
from ingest.errors import CorruptRecord, TruncatedFile, UnsupportedFile
from ingest.model import Loss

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

#: The same, indexed by object type (0 for the types not read).
_MIN_BODY_BY_TYPE = np.zeros(max(FRAME_TYPES) + 1, dtype=np.int64)
_MIN_BODY_BY_TYPE[list(_MIN_BODY)] = list(_MIN_BODY.values())

#: Vector's restore-point container (vector_blf's UNKNOWN_115): an index binlog writes at the end of
#: the object stream; not a logged object, so the header's object count leaves it out.
RESTORE_POINTS = 115
#: Highest object type number read as a type (vector_blf defines 1..131): an object of a higher type
#: number, or of type 0, is a damaged object, not one of another bus.
MAX_OBJECT_TYPE = 255

_EXTENDED_FLAG = 0x80000000
_ID_MASK = 0x1FFFFFFF
_TIME_TEN_MICS = 1
_BATCH_BYTES = 16 << 20
#: Most bytes deflate can inflate one compressed byte to (258-byte matches coded in 2 bits, RFC 1951).
_DEFLATE_MAX_RATIO = 1032


@dataclass(frozen=True)
class BlfHeader:
    """What the file header says.

    Attributes:
        header_size: bytes before the first object.
        file_size: file size recorded by the writer, bytes.
        object_count: objects the writer counted.
        start_ns: measurement start, Unix epoch ns (None when the header has no valid time).
        uncompressed_size: the file's size with every log container inflated, as the writer counted
            it: the header, then per container its 32 header bytes and its uncompressed bytes.
    """

    header_size: int
    file_size: int
    object_count: int
    start_ns: int | None
    uncompressed_size: int = 0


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
    return BlfHeader(values[1], values[10], values[12], systemtime_ns(values[14:22]), values[11])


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

    def u8(self, pos: np.ndarray) -> np.ndarray:
        """The byte at each offset ``pos``, uint32."""
        return self.a[pos].astype(np.uint32)

    def u16(self, pos: np.ndarray) -> np.ndarray:
        """The little-endian uint16 at each offset ``pos``, uint32."""
        return self.read(pos, "<u2").astype(np.uint32)

    def u32(self, pos: np.ndarray) -> np.ndarray:
        """The little-endian uint32 at each offset ``pos``."""
        return self.read(pos, "<u4")

    def payloads(self, start: np.ndarray, length: np.ndarray) -> np.ndarray:
        """``length[i]`` bytes from each ``start[i]``, concatenated."""
        if len(length) and int(length.max()) <= 8 and int(start.max()) + 8 <= len(self.buf):
            block = self.read(start, "<u8").view(np.uint8).reshape(-1, 8)
            return block[np.arange(8) < length[:, None]]
        return gather_ranges(self.a, start, length)


@dataclass
class _Stats:
    """Running counts of one file's objects, by object type where a Counter.

    Attributes:
        skipped: objects of other types than CAN frames, passed over (read, not ingested).
        malformed: CAN frame objects too short for their type or of an unknown header version (lost).
        outside: CAN frame objects outside any log container (not read: lost).
        undefined: objects of type 0 or above :data:`MAX_OBJECT_TYPE` (damaged: lost).
        cut: data frames whose payload is shorter than their DLC / valid-length field says, by
            (object type, bytes kept, bytes expected, whether the object ends before its valid length).
        frames: CAN frames read.
        restore_points: restore-point containers (type 115), which no object count includes.
        nested: log containers found inside the object stream (passed over whole; not objects).
        read_bytes: file offset up to which the objects are read, bytes.
        stream_bytes: the header's bytes plus, per log container read, its 32 header bytes and its
            uncompressed bytes (what the header's ``uncompressed_size`` counts).
    """

    skipped: Counter[int] = field(default_factory=Counter)
    malformed: Counter[int] = field(default_factory=Counter)
    outside: Counter[int] = field(default_factory=Counter)
    undefined: Counter[int] = field(default_factory=Counter)
    cut: Counter[tuple[int, int, int, bool]] = field(default_factory=Counter)
    frames: int = 0
    restore_points: int = 0
    nested: int = 0
    read_bytes: int = 0
    stream_bytes: int = 0

    @property
    def objects_read(self) -> int:
        """Logged objects read whole: the CAN frames and the objects of other types passed over."""
        return self.frames + sum(self.skipped.values())

    @property
    def dropped(self) -> int:
        """Objects found but lost one by one: malformed, outside a container or of no defined type."""
        return sum(self.malformed.values()) + sum(self.outside.values()) + sum(self.undefined.values())


def _successors(cand: np.ndarray, size: np.ndarray) -> np.ndarray:
    """Offset of the object after each object at ``cand`` (sizes ``size``), bytes.

    An object is padded with ``size % 4`` bytes, except where the next signature starts right at
    its end: Vector's binlog writes CAN_FD_MESSAGE (100) and CAN_FD_MESSAGE_64 (101) objects without
    padding (vector_blf reads them so), python-can pads every object. Padding of 1-3 bytes cannot
    spell a signature at the object's end, so the two cases never mix up.
    """
    end = cand + size
    pad = size & 3
    nxt = end + pad
    odd = np.flatnonzero(pad)
    if len(odd):
        flush = odd[np.isin(end[odd], cand)]
        nxt[flush] = end[flush]
    return nxt


def _chain(fields: _Fields, final: bool) -> tuple[np.ndarray, int, int | None]:
    """Offsets of the complete objects of the buffer, bytes consumed, and the offset of a broken header.

    The buffer starts at an object. Objects whose end (with its padding, when ``size % 4`` leaves
    it open whether there is any) is not yet in it stay unconsumed unless ``final``.
    """
    a = fields.a
    n = len(a)
    if n < 16:
        return np.zeros(0, dtype=np.int64), 0, None
    cand = np.flatnonzero(a[: n - 15] == 0x4C)
    cand = cand[(a[cand + 1] == 0x4F) & (a[cand + 2] == 0x42) & (a[cand + 3] == 0x4A)].astype(np.int64)
    if len(cand) and cand[0] == 0:
        size = fields.read(cand + 8, "<u4").astype(np.int64)
        nxt = _successors(cand, size)
        if bool(np.all(nxt[:-1] == cand[1:])) and bool(np.all(size >= 16)):
            if final:
                complete = cand + size <= n
            else:
                complete = nxt <= n
                complete[-1] &= size[-1] % 4 == 0  # its padding is decided by the next container
            count = len(cand) if complete.all() else int(np.argmin(complete))
            consumed = int(nxt[count - 1]) if count else 0
            if count == len(cand) and n - consumed >= 16:
                return cand[:count], consumed, consumed
            return cand[:count], min(consumed, n), None
    return _walk(fields.buf, final)


def _walk(buf: bytes, final: bool) -> tuple[np.ndarray, int, int | None]:
    """:func:`_chain` by reading one object header after the other (payload bytes spell ``LOBJ``)."""
    n = len(buf)
    offsets: list[int] = []
    pos = 0
    while pos + 16 <= n:
        if buf[pos : pos + 4] != OBJECT_MAGIC:
            return np.array(offsets, dtype=np.int64), pos, pos
        size = OBJECT_BASE.unpack_from(buf, pos)[3]
        if size < 16:
            return np.array(offsets, dtype=np.int64), pos, pos
        end = pos + size
        if end > n or (not final and size % 4 and end + 4 > n):
            break
        step = size if buf[end : end + 4] == OBJECT_MAGIC else size + size % 4
        if not final and end + (step - size) > n:
            break
        offsets.append(pos)
        pos += step
    return np.array(offsets, dtype=np.int64), min(pos, n), None


@dataclass
class _Columns:
    """The ``can_raw`` fields of one batch of frame objects, filled type by type.

    Attributes:
        data_start: offset of each payload in the uncompressed stream, bytes.
        data_len: payload bytes read (what the object holds of it).
        expected: payload bytes the frame's DLC or valid-length field says, the larger (data frames;
            0 for remote and error frames, which are never counted as cut short).
        object_short: the object ends before the bytes of its valid-length field.
    """

    channel: np.ndarray
    raw_id: np.ndarray
    dlc: np.ndarray
    remote: np.ndarray
    is_fd: np.ndarray
    is_error: np.ndarray
    data_start: np.ndarray
    data_len: np.ndarray
    expected: np.ndarray
    object_short: np.ndarray


@dataclass(frozen=True)
class _Bodies:
    """Object bodies of one frame type: offsets in the stream, lengths and header sizes, bytes;
    ``sel`` picks their rows of the batch (a slice when the whole batch is of this type)."""

    sel: np.ndarray | slice
    start: np.ndarray
    length: np.ndarray
    header_size: np.ndarray


def _dlc_length(dlc: np.ndarray, fd: np.ndarray) -> np.ndarray:
    """Payload bytes a DLC code stands for: the CAN FD table for FD frames, at most 8 for classic CAN."""
    return np.where(fd, dlc_to_length(dlc), np.minimum(dlc, 8))


def _classic(fields: _Fields, cols: _Columns, b: _Bodies) -> None:
    """CAN_MESSAGE / CAN_MESSAGE2: channel u16, flags u8, dlc u8, id u32, data[8] (then, for type 86,
    frame length and bit count)."""
    cols.remote[b.sel] = (fields.u8(b.start + 2) & 0x80) != 0
    cols.data_len[b.sel] = cols.expected[b.sel] = np.minimum(cols.dlc[b.sel], 8)


def _fd(fields: _Fields, cols: _Columns, b: _Bodies) -> None:
    """CAN_FD_MESSAGE: channel u16, flags u8, dlc u8, id u32, frame length u32, arbitration bit count
    u8, FD flags u8 (bit 0 EDL), validDataBytes u8, 5 reserved, data[validDataBytes] (Vector's binlog
    writes all 64, vector_blf the valid ones), 4 reserved. An FD frame (EDL) is never remote."""
    edl = (fields.u8(b.start + 13) & 0x1) != 0
    want = np.minimum(fields.u8(b.start + 14), 64)
    cols.is_fd[b.sel] = edl
    cols.remote[b.sel] = ((fields.u8(b.start + 2) & 0x80) != 0) & ~edl
    cols.data_start[b.sel] = b.start + 20
    cols.data_len[b.sel] = np.minimum(want, b.length - 20)
    cols.expected[b.sel] = np.maximum(want, _dlc_length(cols.dlc[b.sel], edl))
    cols.object_short[b.sel] = want > b.length - 20


def _fd64(fields: _Fields, cols: _Columns, b: _Bodies) -> None:
    """CAN_FD_MESSAGE_64 (Vector's VBLCANFDMessage64, vector_blf's CanFdMessage64): channel u8, dlc u8,
    validDataBytes u8, txCount u8, id u32, frame length u32, flags u32 (0x10 remote, 0x1000 EDL),
    4 x u32 bit timings, bit count u16, dir u8, extDataOffset u8, crc u32 -- 40 bytes -- then the
    data, validDataBytes long, then optional extended frame data (8 bytes) at extDataOffset, counted
    from the object's start.

    The payload is the validDataBytes bytes after the fixed part whenever the object holds them (as
    vector_blf and binlog read it, whatever extDataOffset says); only an object too short for them
    ends its payload at a plausible extDataOffset, so that extended data never pass for payload.
    """
    dlc = fields.u8(b.start + 1)
    flags = fields.u32(b.start + 12)
    edl = (flags & 0x1000) != 0
    want = np.minimum(fields.u8(b.start + 2), 64)
    short = want > b.length - 40
    kept = want
    if short.any():
        s = np.flatnonzero(short)
        ext = fields.u8(b.start[s] + 35) - b.header_size[s]
        has_ext = (ext >= 40) & (ext + 8 <= b.length[s])
        kept = want.copy()
        kept[s] = np.minimum(want[s], np.where(has_ext, ext, b.length[s]) - 40)
    cols.channel[b.sel] = fields.u8(b.start)
    cols.dlc[b.sel] = dlc
    cols.is_fd[b.sel] = edl
    cols.remote[b.sel] = ((flags & 0x0010) != 0) & ~edl
    cols.data_start[b.sel] = b.start + 40
    cols.data_len[b.sel] = kept
    cols.expected[b.sel] = np.maximum(want, _dlc_length(dlc, edl))
    cols.object_short[b.sel] = short


def _error_ext(fields: _Fields, cols: _Columns, b: _Bodies) -> None:
    """CAN_ERROR_EXT: channel u16, length u16, flags u32, ecc u8, position u8, dlc u8, 1 reserved,
    frame length u32, id u32, extended flags u16, 2 reserved, data[8]."""
    cols.is_error[b.sel] = True
    cols.dlc[b.sel] = fields.u8(b.start + 10)
    cols.raw_id[b.sel] = fields.u32(b.start + 16)
    cols.data_start[b.sel] = b.start + 24
    cols.data_len[b.sel] = np.minimum(cols.dlc[b.sel], 8)


def _error(_fields: _Fields, cols: _Columns, b: _Bodies) -> None:
    """CAN_ERROR: channel u16, length u16; no identifier and no data."""
    cols.is_error[b.sel] = True
    cols.raw_id[b.sel] = 0
    cols.dlc[b.sel] = 0


_DECODERS: tuple[tuple[tuple[int, ...], Callable[[_Fields, _Columns, _Bodies], None]], ...] = (
    ((CAN_MESSAGE, CAN_MESSAGE2), _classic),
    ((CAN_FD_MESSAGE,), _fd),
    ((CAN_FD_MESSAGE_64,), _fd64),
    ((CAN_ERROR_EXT,), _error_ext),
    ((CAN_ERROR,), _error),
)


def _frame_objects(
    fields: _Fields, obj: np.ndarray, stats: _Stats
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Offsets, header sizes, body lengths and types of the well-formed frame objects among ``obj``.

    Other object types are counted in ``stats.skipped``, frame objects with an unknown header version
    or too short for their fixed fields in ``stats.malformed``.
    """
    header_size = fields.u16(obj + 4).astype(np.int64)
    version = fields.u16(obj + 6)
    body_len = fields.u32(obj + 8).astype(np.int64) - header_size
    kind = fields.u32(obj + 12).astype(np.int64)
    known = np.isin(kind, FRAME_TYPES)
    if not known.all():
        _count_other(kind[~known], stats)
        obj, header_size, version, body_len, kind = (
            a[known] for a in (obj, header_size, version, body_len, kind)
        )
    good = ((version == 1) | (version == 2)) & (header_size >= 32) & (body_len >= _MIN_BODY_BY_TYPE[kind])
    if good.all():
        return obj, header_size, body_len, kind
    stats.malformed.update(_counts(kind[~good]))
    return obj[good], header_size[good], body_len[good], kind[good]


def _count_other(kind: np.ndarray, stats: _Stats) -> None:
    """Count objects that are no CAN frames by type: restore points, log containers inside the object
    stream (where a container's damaged size swallowed the next), defined BLF types (passed over)
    and type numbers no BLF object has (damaged)."""
    restore = kind == RESTORE_POINTS
    nested = kind == LOG_CONTAINER
    defined = (kind >= 1) & (kind <= MAX_OBJECT_TYPE) & ~restore & ~nested
    stats.restore_points += int(np.count_nonzero(restore))
    stats.nested += int(np.count_nonzero(nested))
    stats.skipped.update(_counts(kind[defined]))
    stats.undefined.update(_counts(kind[~defined & ~restore & ~nested]))


def _counts(values: np.ndarray) -> Counter[int]:
    return Counter(dict(zip(*(a.tolist() for a in np.unique(values, return_counts=True)), strict=True)))


def _decode(
    fields: _Fields, body: np.ndarray, body_len: np.ndarray, header_size: np.ndarray, kind: np.ndarray
) -> _Columns:
    """The fields of every frame object (bodies at ``body``), remote frames without payload."""
    n = len(body)
    cols = _Columns(
        channel=fields.u16(body),
        raw_id=fields.u32(body + 4),
        dlc=fields.u8(body + 3),
        remote=np.zeros(n, dtype=bool),
        is_fd=np.zeros(n, dtype=bool),
        is_error=np.zeros(n, dtype=bool),
        data_start=body + 8,
        data_len=np.zeros(n, dtype=np.int64),
        expected=np.zeros(n, dtype=np.int64),
        object_short=np.zeros(n, dtype=bool),
    )
    for types, decode in _DECODERS:
        sel = np.logical_or.reduce([kind == t for t in types])
        hits = int(np.count_nonzero(sel))
        if hits == n:  # the usual batch: frames of one type
            decode(fields, cols, _Bodies(slice(None), body, body_len, header_size))
            break
        if hits:
            decode(fields, cols, _Bodies(sel, body[sel], body_len[sel], header_size[sel]))
    if cols.remote.any():
        cols.data_len[cols.remote] = 0
        cols.expected[cols.remote] = 0
    return cols


def _count_cut(cols: _Columns, kind: np.ndarray, stats: _Stats) -> None:
    """Add the frames whose payload is shorter than their DLC / valid-length field to ``stats.cut``."""
    cut = cols.data_len < cols.expected
    if not cut.any():
        return
    keys = np.stack([kind[cut], cols.data_len[cut], cols.expected[cut], cols.object_short[cut]], axis=1)
    groups, counts = np.unique(keys, axis=0, return_counts=True)
    for (t, kept, expected, short), count in zip(groups.tolist(), counts.tolist(), strict=True):
        stats.cut[(t, kept, expected, bool(short))] += count


def _frames(
    fields: _Fields, obj: np.ndarray, start_ns: int, absolute: bool, stats: _Stats
) -> pa.Table | None:
    """The frames among the objects at offsets ``obj`` of the uncompressed stream."""
    if not len(obj):
        return None
    obj, header_size, body_len, kind = _frame_objects(fields, obj, stats)
    if not len(obj):
        return None
    flags = fields.u32(obj + 16)
    ticks = fields.read(obj + 24, "<u8").astype(np.int64)
    time_ns = np.where((flags & 3) == _TIME_TEN_MICS, ticks * 10_000, ticks) + np.int64(start_ns)
    cols = _decode(fields, obj + header_size, body_len, header_size, kind)
    _count_cut(cols, kind, stats)
    stats.frames += len(obj)
    return frames_table(
        time_ns=time_ns,
        bus=cols.channel,
        arbitration_id=cols.raw_id & _ID_MASK,
        is_extended=(cols.raw_id & _EXTENDED_FLAG) != 0,
        is_remote=cols.remote,
        is_error=cols.is_error,
        is_fd=cols.is_fd,
        dlc=cols.dlc,
        data_length=cols.data_len,
        data=fields.payloads(cols.data_start, cols.data_len),
        absolute=absolute,
    )


@dataclass
class _Damage:
    """Where and how the file is broken."""

    offset: int
    reason: str
    truncated: bool
    unsupported: bool = False


def _containers(path: Path, header: BlfHeader, stats: _Stats, file_bytes: int) -> Iterator[bytes | _Damage]:
    """The uncompressed bytes of each LOG_CONTAINER in file order; a :class:`_Damage` ends it.

    No read is larger than what is left of the file (``file_bytes``, the size on disk), whatever an
    object's size field says, and no container inflates beyond the size its header declares.
    """
    stats.stream_bytes = header.header_size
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
            left = file_bytes - pos - OBJECT_BASE.size
            body = fh.read(min(size - OBJECT_BASE.size, max(left, 0)))
            truncated = len(body) < size - OBJECT_BASE.size
            stats.read_bytes = fh.tell()
            if kind == LOG_CONTAINER:
                data, damage = _container_bytes(body, pos, truncated)
                stats.stream_bytes += OBJECT_BASE.size + CONTAINER_HEADER.size + len(data)
                if data:
                    yield data
                if damage is not None:
                    yield damage
                    return
            else:
                _count_top_level(kind, stats)
            if truncated:
                yield _Damage(pos, f"file ends inside a {size}-byte object ({left} bytes left)", True)
                return
            fh.seek(size % 4, 1)
            pos += size + size % 4


def _count_top_level(kind: int, stats: _Stats) -> None:
    """Count an object found outside any log container: a frame object (not read there) or any other
    (as :func:`_count_other`)."""
    if kind in FRAME_TYPES:
        stats.outside[kind] += 1
    else:
        _count_other(np.array([kind], dtype=np.int64), stats)


def _container_bytes(body: bytes, pos: int, truncated: bool) -> tuple[bytes, _Damage | None]:
    """The uncompressed bytes of the LOG_CONTAINER at file offset ``pos`` (``body``: its bytes after
    the object header, ``truncated``: the file ends inside it) and what is wrong with it, if anything
    (the bytes then are those before the damage)."""
    if len(body) < CONTAINER_HEADER.size:
        return b"", _Damage(pos, "file ends inside a log container header", True)
    method, declared = CONTAINER_HEADER.unpack_from(body)
    payload = body[CONTAINER_HEADER.size :]
    if method == 0:
        return payload, None
    if method != 2:
        return b"", _Damage(pos, f"log container compression method {method} is not supported", False, True)
    return _inflate(payload, declared, pos, truncated)


def _inflate(payload: bytes, declared: int, pos: int, truncated: bool) -> tuple[bytes, _Damage | None]:
    """Inflate a container's zlib stream to at most the ``declared`` uncompressed bytes of its header
    (itself at most deflate's 1032:1 of the compressed bytes: a larger declared size only caps the
    output there). More output than that, or a corrupt stream, is damage and keeps nothing; a stream
    that stops early is damage after the bytes it gave."""
    bound = _DEFLATE_MAX_RATIO * len(payload)
    limit = min(declared, bound) if declared else bound
    inflate = zlib.decompressobj()
    try:
        data = inflate.decompress(payload, limit) if limit else b""
        beyond = b"" if inflate.eof else inflate.decompress(inflate.unconsumed_tail, 1)
    except zlib.error as exc:
        return b"", _Damage(pos, f"log container's zlib stream is corrupt ({exc})", False)
    if beyond:
        return b"", _Damage(
            pos,
            f"log container's zlib stream inflates to more than the {limit} bytes its header allows",
            False,
        )
    if not truncated and not inflate.eof:
        return data, _Damage(pos, "log container's zlib stream ends early", False)
    return data, None


def _describe_types(counts: Counter[int]) -> str:
    return ", ".join(f"type {t} x{c}" for t, c in sorted(counts.items()))


_TYPE_NAMES = {
    CAN_MESSAGE: "CAN_MESSAGE",
    CAN_MESSAGE2: "CAN_MESSAGE2",
    CAN_FD_MESSAGE: "CAN_FD_MESSAGE",
    CAN_FD_MESSAGE_64: "CAN_FD_MESSAGE_64",
}
_CUT_GROUPS_SHOWN = 4


def _describe_cut(cut: Counter[tuple[int, int, int, bool]], frames: int) -> str:
    """The notice for frames whose payload is shorter than their DLC / valid-length field says."""
    total = sum(cut.values())
    parts = []
    for (kind, kept, expected, object_short), count in cut.most_common(_CUT_GROUPS_SHOWN):
        name = f"{_TYPE_NAMES.get(kind, 'type')} (type {kind})"
        if object_short:
            parts.append(f"{count:,} x {name} objects end after {kept} of their {expected} payload bytes")
        else:
            parts.append(
                f"{count:,} x {name} with a valid-length field of {kept} below their {expected}-byte DLC"
            )
    hidden = total - sum(count for _, count in cut.most_common(_CUT_GROUPS_SHOWN))
    more = f"; {hidden:,} more in {len(cut) - _CUT_GROUPS_SHOWN} other groups" if hidden else ""
    return f"{total:,} CAN frames of {frames:,} have payloads cut short (kept the bytes present): " + (
        "; ".join(parts) + more
    )


def read_blf(
    path: Path, notify: Notify, reader: str = "blf", progress: Progress | None = None
) -> Iterator[pa.Table]:
    """The frames of a BLF file as ``can_raw`` tables (about 16 MiB of objects each), in file order.

    ``progress(bytes read, file size)`` is called after each batch of containers and at the end.

    Frames before a truncation or a corrupt container are yielded and ``notify`` is told what was
    lost, with the :class:`~ingest.model.Loss` in objects against the header's object count (see
    :func:`object_loss`); :class:`~ingest.errors.TruncatedFile` / :class:`~ingest.errors.CorruptRecord`
    when no frame precedes the damage. Skipped (non-frame) objects and frames with payloads cut short
    are reported through ``notify``, counted.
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
    for item in _containers(path, header, stats, size_on_disk):
        if isinstance(item, _Damage):
            damage = item
            break
        parts.append(item)
        size += len(item)
        if size >= _BATCH_BYTES:
            pending += b"".join(parts)
            parts, size = [], 0
            yield from emit(parse(final=False))
            if progress is not None:
                progress(stats.read_bytes, size_on_disk)
            if broken is not None:
                break
    if broken is None:
        pending += b"".join(parts)
        yield from emit(parse(final=True))
    if progress is not None:
        progress(size_on_disk, size_on_disk)
    if not absolute and held:
        origin = first_time_ns(held)
        for table in held:
            yield shift_time(table, origin)
    problem = _problem(damage, broken, len(pending))
    if problem is not None and stats.frames == 0:
        _raise(path, reader, problem)
    _report(header, stats, problem, size_on_disk, notify)


@dataclass(frozen=True)
class _Problem:
    """Why the object stream ends early: the reason, its file offset (None when only the offset in the
    uncompressed stream is known) and whether the file is cut short (else corrupt or unsupported)."""

    reason: str
    offset: int | None
    truncated: bool
    unsupported: bool = False


def _problem(damage: _Damage | None, broken: int | None, leftover: int) -> _Problem | None:
    """The damage that ended the reading, if any (``leftover``: bytes of an incomplete last object)."""
    if damage is not None:
        return _Problem(damage.reason, damage.offset, damage.truncated, damage.unsupported)
    if broken is not None:
        return _Problem(f"object stream broken at uncompressed offset {broken}", None, False)
    if leftover:
        return _Problem(f"the last object is incomplete ({leftover} bytes)", None, True)
    return None


def _raise(path: Path, reader: str, problem: _Problem) -> None:
    """The error of a damaged file without a single frame before the damage."""
    if problem.unsupported:
        raise UnsupportedFile(path, reader, problem.reason, problem.offset)
    error = TruncatedFile if problem.truncated else CorruptRecord
    raise error(path, reader, f"{problem.reason}; no CAN frame before it", problem.offset)


def object_loss(header: BlfHeader, stats: _Stats, damaged: bool, file_bytes: int) -> tuple[Loss | None, str]:
    """The objects of the file lost, counted against its header, and the count in words.

    The header's object count is what the writer counted at close: every logged object, CAN frames
    and other types alike, not the log containers and not the restore-point containers (type 115)
    binlog adds at the end (so it is compared with :attr:`_Stats.objects_read`). A writer that never
    closed the file (killed) leaves the count it started with, 0 in python-can, with a file size below
    the file's: then how many objects the file should hold is unknown (``expected`` None) and the file
    counts as cut off. A count above what the header's uncompressed size can hold (16 bytes an object)
    is no count; so is 0 in a closed file. Fewer objects than counted in an undamaged file whose
    containers add up to the header's uncompressed size is a count that is off, not a loss: every byte
    of the object stream is there.
    """
    kept = stats.objects_read
    count = header.object_count
    room = max(header.uncompressed_size, stats.stream_bytes) // OBJECT_BASE.size
    if count == 0 and header.file_size < file_bytes:
        return Loss("objects", kept, None), (
            f"the header was never completed (it counts 0 objects in {header.file_size} bytes, the file "
            f"has {file_bytes}): its writer did not close the file, which may be cut off"
        )
    if count == 0 or count > room:
        what = "no objects" if count == 0 else f"{count} objects, more than its sizes leave room for ({room})"
        if damaged:
            return Loss("objects", kept, None), f"the header counts {what}"
        lost = stats.dropped
        return (Loss("objects", kept, kept + lost) if lost else None), f"the header counts {what}"
    if kept < count:
        whole = not damaged and stats.stream_bytes == header.uncompressed_size
        if whole and not stats.dropped:
            return None, (
                f"the header counts {count} objects, the file's {kept} fill the {header.uncompressed_size} "
                "bytes it announces: the count is off, no object is missing"
            )
        return Loss("objects", kept, count), f"the header counts {count} objects, {kept} read"
    if kept == count:
        return None, f"all {count} objects the header counts were read"
    if damaged:
        return Loss("objects", kept, None), f"the header counts {count} objects, fewer than the {kept} read"
    return None, f"the file holds {kept} objects, more than the {count} its header counts"


def _report(
    header: BlfHeader, stats: _Stats, problem: _Problem | None, file_bytes: int, notify: Notify
) -> None:
    """Tell ``notify`` what was lost (one :class:`~ingest.model.Loss` for the file) or skipped."""
    loss, counted = object_loss(header, stats, problem is not None, file_bytes)
    # objects dropped one by one carry the loss in their own notice when they are all of it
    on_dropped = problem is None and loss is not None and loss.lost == stats.dropped
    if problem is not None:
        where = f" at byte {problem.offset}" if problem.offset is not None else ""
        notify(
            f"{problem.reason}{where}: kept the {stats.frames} frames before it, the rest of the file "
            f"is lost; {counted}",
            loss,
        )
    elif loss is not None and not on_dropped:
        missing = "" if loss.lost is None else f": {loss.lost} objects are missing"
        notify(f"{counted}{missing} (kept {stats.frames} CAN frames)", loss)
    elif loss is None and header.object_count and stats.objects_read != header.object_count:
        notify(counted)
    if stats.nested:
        notify(
            f"passed over {stats.nested} log containers found inside the object stream (a container's "
            "size field is damaged: the objects in them are not read)"
        )
    if stats.skipped:
        notify(
            f"skipped {sum(stats.skipped.values())} objects that are not CAN frames "
            f"({_describe_types(stats.skipped)})"
        )
    dropped = loss if on_dropped else None
    if stats.malformed:
        notify(
            f"skipped {sum(stats.malformed.values())} CAN objects too short for their type or with an "
            f"unknown header version ({_describe_types(stats.malformed)})",
            dropped,
        )
        dropped = None
    if stats.outside:
        notify(
            f"skipped {sum(stats.outside.values())} CAN frame objects outside any log container, "
            f"not read ({_describe_types(stats.outside)})",
            dropped,
        )
        dropped = None
    if stats.undefined:
        notify(
            f"skipped {sum(stats.undefined.values())} damaged objects of no BLF object type "
            f"({_describe_types(stats.undefined)})",
            dropped,
        )
    if stats.cut:
        notify(_describe_cut(stats.cut, stats.frames))
