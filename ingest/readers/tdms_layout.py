"""The raw data layout of TDMS segments, read from the file's own lead-ins and metadata.

The TDMS reader reads values through npTDMS; this module checks, independently of it, how many
values of each channel a segment's headers promise and how many of them lie whole in the bytes a
cut-off file still holds (NI, "TDMS File Format Internal Structure"):

* lead-in (28 bytes): ``TDSm``, ToC mask (always little-endian), version, next segment offset and
  raw data offset (both from the end of the lead-in; a next segment offset of 2^64 - 1 means the
  writer stopped before it could record the segment's size);
* metadata: the objects of the segment, each with a raw data index (data type, dimension, number
  of values per chunk, total bytes for strings; or the DAQmx format-changing / digital-line index
  with its scalers and raw data widths), ``0xFFFFFFFF`` for no data, ``0x00000000`` for "as in the
  previous segment". Without ``kTocNewObjList`` the previous segment's object list is kept and
  extended; without ``kTocMetaData`` the segment repeats the previous segment's layout.
* raw data: repeated chunks; in a chunk the objects' values follow one another (contiguous), or
  row by row (``kTocInterleavedData``), or DAQmx buffer by buffer, each buffer row by row.

A chunk cut short keeps, in contiguous data, the objects before the cut whole and the complete
leading values of the object it cuts; in interleaved and DAQmx data, the complete rows.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path

LEAD_IN_BYTES = 28
TOC_META_DATA = 1 << 1
TOC_NEW_OBJ_LIST = 1 << 2
TOC_RAW_DATA = 1 << 3
TOC_INTERLEAVED = 1 << 5
TOC_BIG_ENDIAN = 1 << 6
TOC_DAQMX = 1 << 7
UNKNOWN_SIZE = 0xFFFF_FFFF_FFFF_FFFF
VERSION_BYTES = {struct.pack(order + "i", v) for order in "<>" for v in (4712, 4713)}
_NO_DATA = 0xFFFF_FFFF
_SAME_AS_PREVIOUS = 0x0000_0000
_DAQMX_FORMAT_CHANGING = 0x0000_1269
_DAQMX_DIGITAL_LINE = 0x0000_126A
_STRING = 0x20
_TIMESTAMP = 0x44
_VOID = 0x00
# bytes per value of the fixed-size TDMS data types (extended floats are not supported)
_VALUE_BYTES = {
    0x01: 1, 0x02: 2, 0x03: 4, 0x04: 8, 0x05: 1, 0x06: 2, 0x07: 4, 0x08: 8,
    0x09: 4, 0x0A: 8, 0x19: 4, 0x1A: 8, 0x21: 1, _TIMESTAMP: 16, 0x08_000C: 8, 0x10_000D: 16,
}  # fmt: skip


class LayoutError(ValueError):
    """The metadata uses something this layout check does not interpret (the reader then relies on
    npTDMS's own counts)."""


@dataclass(frozen=True)
class ObjectData:
    """The raw data of one object in one chunk of a segment.

    Attributes:
        path: TDMS object path as stored (``/'group'/'channel'``).
        values: values per chunk.
        size: bytes per chunk (contiguous and interleaved data; 0 for DAQmx objects).
        value_bytes: bytes per value, None for strings (variable size).
        buffers: DAQmx raw buffer index of each scaler (empty for non-DAQmx objects).
        widths: DAQmx raw data width of each buffer, bytes per row.
    """

    path: str
    values: int
    size: int
    value_bytes: int | None
    buffers: tuple[int, ...] = ()
    widths: tuple[int, ...] = ()


@dataclass(frozen=True)
class Segment:
    """One segment: where its raw data is and how its chunks are laid out.

    Attributes:
        number: 1-based position of the segment in the file.
        position: byte offset of its lead-in.
        data_start: byte offset of its raw data.
        declared_bytes: raw data bytes its lead-in declares; None when the size was not recorded.
        toc: the ToC mask of the lead-in.
        objects: objects with data in this segment, in file order.
        metadata_complete: False when the file ends inside the metadata (``objects`` is then empty).
    """

    number: int
    position: int
    data_start: int
    declared_bytes: int | None
    toc: int
    objects: tuple[ObjectData, ...] = ()
    metadata_complete: bool = True

    @property
    def chunk_bytes(self) -> int:
        """Bytes of one chunk of raw data."""
        if self.objects and self.objects[0].buffers:
            return sum(rows * width for rows, width in _daqmx_buffers(self.objects))
        return sum(o.size for o in self.objects)

    @property
    def endian(self) -> str:
        """``<`` or ``>``: the byte order of the raw data."""
        return ">" if self.toc & TOC_BIG_ENDIAN else "<"

    @property
    def interleaved(self) -> bool:
        """Row-by-row data (a single string channel is stored contiguously whatever the flag says)."""
        if not self.toc & TOC_INTERLEAVED or not self.objects:
            return False
        return all(o.value_bytes is not None for o in self.objects)

    def values_in(self, data_bytes: int) -> dict[str, int]:
        """Values of each object lying whole in the first ``data_bytes`` bytes of the raw data."""
        chunk = self.chunk_bytes
        if chunk <= 0 or data_bytes <= 0:
            return {o.path: 0 for o in self.objects}
        full, rest = divmod(data_bytes, chunk)
        partial = self._partial_chunk(rest) if rest else {}
        return {o.path: full * o.values + partial.get(o.path, 0) for o in self.objects}

    def cut_chunk(self, present: int) -> dict[str, tuple[int, int]]:
        """Contiguous data cut inside a chunk (``present`` bytes of raw data): object path -> (byte
        offset in the file, values whole) of the objects with values in that chunk; {} otherwise."""
        chunk = self.chunk_bytes
        if chunk <= 0 or self.interleaved or self.objects[0].buffers:
            return {}
        full, rest = divmod(present, chunk)
        start = self.data_start + full * chunk
        return {path: (start + at, whole) for path, at, whole in self._contiguous(rest) if whole}

    def promised_bytes(self, present: int) -> int:
        """Raw data bytes the headers promise: the declared size, or (size not recorded) whole chunks
        up to the end of the file."""
        if self.declared_bytes is not None:
            return self.declared_bytes
        chunk = self.chunk_bytes
        return -(-present // chunk) * chunk if chunk else 0

    def _partial_chunk(self, rest: int) -> dict[str, int]:
        if self.objects[0].buffers:
            return _partial_daqmx(self.objects, rest)
        if self.interleaved:
            rows = rest // sum(o.value_bytes or 0 for o in self.objects)
            return {o.path: min(o.values, rows) for o in self.objects}
        return {path: whole for path, _, whole in self._contiguous(rest)}

    def _contiguous(self, rest: int) -> list[tuple[str, int, int]]:
        """(path, byte offset in the chunk, values whole) of the objects a contiguous chunk cut after
        ``rest`` bytes reaches: those before the cut whole, then the complete values of the one cut."""
        found = []
        at = 0
        for obj in self.objects if rest else ():
            if rest - at < obj.size:
                found.append((obj.path, at, (rest - at) // obj.value_bytes if obj.value_bytes else 0))
                break
            found.append((obj.path, at, obj.values))
            at += obj.size
        return found


def _daqmx_buffers(objects: tuple[ObjectData, ...]) -> list[tuple[int, int]]:
    """(rows, width in bytes) of each DAQmx raw buffer of a chunk."""
    widths = objects[0].widths
    rows = [0] * len(widths)
    for obj in objects:
        for buffer in obj.buffers:
            if buffer >= len(rows):
                raise LayoutError(f"DAQmx scaler of {obj.path} names raw buffer {buffer} of {len(rows)}")
            rows[buffer] = max(rows[buffer], obj.values)
    return list(zip(rows, widths, strict=True))


def _partial_daqmx(objects: tuple[ObjectData, ...], rest: int) -> dict[str, int]:
    """Complete rows of each buffer (buffers follow one another) -> values of each object."""
    complete = []
    for rows, width in _daqmx_buffers(objects):
        kept = min(rows, rest // width) if width else 0
        complete.append(kept)
        rest -= kept * width
        if kept < rows:
            rest = 0
    return {o.path: min([o.values] + [complete[b] for b in o.buffers]) for o in objects}


@dataclass
class _Cursor:
    """Reads metadata values from a buffer."""

    data: bytes
    endian: str
    pos: int = 0

    def take(self, fmt: str) -> tuple[int, ...]:
        size = struct.calcsize(self.endian + fmt)
        if self.pos + size > len(self.data):
            raise LayoutError("metadata ends inside a value")
        values = struct.unpack_from(self.endian + fmt, self.data, self.pos)
        self.pos += size
        return values

    def string(self) -> str:
        (length,) = self.take("L")
        if self.pos + length > len(self.data):
            raise LayoutError("metadata ends inside a string")
        text = self.data[self.pos : self.pos + length].decode("utf-8", errors="replace")
        self.pos += length
        return text

    def skip_properties(self) -> None:
        (count,) = self.take("L")
        for _ in range(count):
            self.string()
            (kind,) = self.take("L")
            if kind == _STRING:
                self.string()
            elif kind in _VALUE_BYTES:
                self.pos += _VALUE_BYTES[kind]
            elif kind != _VOID:
                raise LayoutError(f"property of unknown data type 0x{kind:x}")


def _standard_index(cursor: _Cursor, path: str) -> ObjectData:
    kind, dimension, values = cursor.take("LLQ")
    if dimension != 1:
        raise LayoutError(f"{path}: data dimension {dimension} (TDMS 2.0 allows 1)")
    if kind == _STRING:
        (size,) = cursor.take("Q")
        return ObjectData(path, values, size, None)
    if kind == _VOID and values == 0:
        return ObjectData(path, 0, 0, 0)
    if kind not in _VALUE_BYTES:
        raise LayoutError(f"{path}: raw data of unsupported data type 0x{kind:x}")
    return ObjectData(path, values, values * _VALUE_BYTES[kind], _VALUE_BYTES[kind])


def _daqmx_index(cursor: _Cursor, path: str, header: int) -> ObjectData:
    _kind, dimension, values, scalers = cursor.take("LLQL")
    if dimension != 1:
        raise LayoutError(f"{path}: data dimension {dimension} (TDMS 2.0 allows 1)")
    scaler_format = "LLLLL" if header == _DAQMX_FORMAT_CHANGING else "LLLBL"
    buffers = tuple(cursor.take(scaler_format)[1] for _ in range(scalers))
    (count,) = cursor.take("L")
    widths = tuple(cursor.take("L")[0] for _ in range(count))
    return ObjectData(path, values, 0, None, buffers=buffers, widths=widths)


@dataclass
class _ObjectState:
    """What the segments read so far say: each object's last raw data index, the last object list."""

    known: dict[str, ObjectData] = field(default_factory=dict)
    order: list[tuple[str, bool]] = field(default_factory=list)

    def read_metadata(self, cursor: _Cursor, new_list: bool) -> None:
        order = [] if new_list else list(self.order)
        at = {p: i for i, (p, _) in enumerate(order)}
        (count,) = cursor.take("L")
        for _ in range(count):
            path = cursor.string()
            (header,) = cursor.take("L")
            has_data = header != _NO_DATA
            if header == _SAME_AS_PREVIOUS and path not in self.known:
                raise LayoutError(f"{path}: raw data index says 'as before' for a new object")
            if header in (_DAQMX_FORMAT_CHANGING, _DAQMX_DIGITAL_LINE):
                self.known[path] = _daqmx_index(cursor, path, header)
            elif has_data and header != _SAME_AS_PREVIOUS:
                self.known[path] = _standard_index(cursor, path)
            if path in at:
                order[at[path]] = (path, has_data)
            else:
                at[path] = len(order)
                order.append((path, has_data))
            cursor.skip_properties()
        self.order = order

    def data_objects(self) -> tuple[ObjectData, ...]:
        """The objects with data in the segment just read (DAQmx buffers checked)."""
        objects = tuple(self.known[p] for p, has in self.order if has and self.known[p].values)
        daqmx = {bool(o.buffers) for o in objects}
        if len(daqmx) > 1:
            raise LayoutError("segment mixes DAQmx and standard raw data")
        if objects and objects[0].buffers:
            if len({o.widths for o in objects}) > 1:
                raise LayoutError("DAQmx objects of one segment give different raw data widths")
            _daqmx_buffers(objects)
        return objects


def _versioned(head: bytes) -> bool:
    """The lead-in carries a TDMS version number (4712 or 4713) in either byte order."""
    return head[8:12] in VERSION_BYTES


def _lead_in(head: bytes) -> tuple[int, int, int]:
    """(ToC mask, next segment offset, raw data offset) of a 28-byte lead-in."""
    (toc,) = struct.unpack_from("<i", head, 4)
    endian = ">" if toc & TOC_BIG_ENDIAN else "<"
    next_offset, raw_offset = struct.unpack_from(endian + "QQ", head, 12)
    return toc, next_offset, raw_offset


def read_segments(path: Path, end: int, lenient_tags: bool = False) -> list[Segment]:
    """The segments of the first ``end`` bytes of ``path`` with their layouts (one read of the
    lead-in and one of the metadata per segment). The last segment may run past ``end``; a
    lead-in cut short is not listed. A lead-in whose tag is not ``TDSm`` ends the list, unless
    ``lenient_tags`` (then a lead-in with a TDMS version number is read whatever its tag says).
    Raises :class:`LayoutError` for metadata it cannot interpret."""
    segments: list[Segment] = []
    state = _ObjectState()
    pos = 0
    with path.open("rb") as handle:
        while pos + LEAD_IN_BYTES <= end:
            handle.seek(pos)
            head = handle.read(LEAD_IN_BYTES)
            if head[:4] != b"TDSm" and not (lenient_tags and _versioned(head)):
                break
            toc, next_offset, raw_offset = _lead_in(head)
            data_start = pos + LEAD_IN_BYTES + raw_offset
            declared = None if next_offset == UNKNOWN_SIZE else next_offset - raw_offset
            number = len(segments) + 1
            if toc & TOC_META_DATA:
                if data_start > end:
                    segments.append(Segment(number, pos, data_start, declared, toc, metadata_complete=False))
                    break
                cursor = _Cursor(handle.read(raw_offset), ">" if toc & TOC_BIG_ENDIAN else "<")
                state.read_metadata(cursor, bool(toc & TOC_NEW_OBJ_LIST) or not segments)
            elif not segments:
                raise LayoutError("first segment has no metadata")
            objects = state.data_objects() if toc & TOC_RAW_DATA else ()
            segments.append(Segment(number, pos, data_start, declared, toc, objects))
            if declared is None:
                break
            pos = data_start + declared
    return segments
