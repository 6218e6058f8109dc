"""What the blocks of an MDF4 file announce, read from the file itself (independently of asammdf).

The MDF reader reads values through asammdf, which overwrites some of the file's own counts (it
recomputes the cycle counters of an unfinalised file from the records it could sort) and sizes some
allocations by fields of the file. This module walks the block tree once, with every link and length
checked against the file size, and gives per data group (ASAM MDF 4.1/4.2, section 6):

* the cycle count each channel group (CG block) stores, its record size and record id;
* the data bytes its data blocks declare (DT/DV lengths, DZ uncompressed sizes, through DL and HL
  lists) and how many of them lie in the file.

A data block whose declared size cannot be true raises :class:`~ingest.errors.CorruptRecord` naming the
byte offset before anything is allocated from it: a DZ block whose compressed size runs past its own
block, or whose uncompressed size is more than its compression method can produce from the compressed
bytes (:data:`MAX_RATIO`); a DL block that lists more data blocks than it has links. Blocks this module
does not interpret (4.2 column storage LD, the invalidation and remote-data blocks) leave the data
bytes of their data group unknown (None).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

from ingest.errors import CorruptRecord

NAME = "mdf"
ID_BYTES = 64
HEADER_BYTES = 24
_COMMON = struct.Struct("<4s4xQQ")
_DG_DATA = struct.Struct("<B")
_CG_DATA = struct.Struct("<QQHH4xII")
_DZ_DATA = struct.Struct("<2sBBIQQ")
_CN_DATA = struct.Struct("<BBBBII")
_CA_DATA = struct.Struct("<BBHI")
_CA_DATA_BYTES = 16  # type, storage, dimensions, flags, byte offset base, invalidation bit base
_CA_IN_RECORD = 0  # storage "CN template": the elements lie in the channel's record
_VIRTUAL_CHANNELS = (3, 6)  # virtual master, virtual data: no bytes in the record
_DL_DATA = struct.Struct("<B3xI")
FLAG_UNFIN_CG_COUNTER = 0x1
FLAG_UNFIN_LAST_DT_LENGTH = 0x4
FLAG_UNFIN_LAST_DL = 0x10
FLAG_CG_VLSD = 0x1
FLAG_CG_REMOTE_MASTER = 0x8
FLAG_DL_EQUAL_LENGTH = 0x1
_PLAIN_DATA = (b"##DT", b"##DV", b"##RD")
# most uncompressed bytes one compressed byte can give (deflate: 1032:1; LZ4 frames: 255:1; zstd: RLE
# blocks of 128 KiB in 4 bytes), by DZ zip type: deflate, zstd, LZ4 and their transposed forms
MAX_RATIO = {0: 1032, 1: 1032, 2: 1 << 15, 3: 1 << 15, 4: 255, 5: 255}
_RATIO_SLACK_BYTES = 1024
WINDOW_BYTES = 16 << 20


@dataclass(frozen=True)
class GroupCount:
    """One channel group as its CG block stores it.

    Attributes:
        address: byte offset of the CG block.
        record_id: its record id (0 in a sorted data group).
        cycles: the cycle count the block stores (records announced).
        record_bytes: bytes of one record without the record id (data + invalidation bytes); 0 for a
            VLSD group (its records are a 4-byte length and that many bytes).
        vlsd: True for a variable-length signal data group.
        broken_channel_link: byte offset of a CN block whose link to the next channel points outside
            the file or to no CN block (the channels after it cannot be found), else None.
        channel_bytes: bytes of each record that lie in the channels its channel list gives (their
            byte offset, bit offset and bit count; the union, within the record's data bytes).
    """

    address: int
    record_id: int
    cycles: int
    record_bytes: int
    vlsd: bool
    broken_channel_link: int | None = None
    channel_bytes: int = 0


@dataclass(frozen=True)
class DataGroupLayout:
    """One data group: its channel groups and the size of its data.

    Attributes:
        address: byte offset of the DG block.
        record_id_bytes: bytes of the record id before each record (0: sorted, one channel group).
        groups: its channel groups in file order.
        declared_bytes: data bytes its data blocks declare; None when not known (a length the
            unfinalised file has not recorded yet, or blocks this module does not interpret).
        present_bytes: data bytes of its plain data blocks that lie in the file plus the uncompressed
            sizes of its compressed blocks that lie whole in the file.
        plain_block: (byte offset, bytes present) of its data when they are one plain data block.
    """

    address: int
    record_id_bytes: int
    groups: tuple[GroupCount, ...]
    declared_bytes: int | None
    present_bytes: int
    plain_block: tuple[int, int] | None = None

    @property
    def sorted(self) -> bool:
        """One channel group whose records follow one another without record ids."""
        return self.record_id_bytes == 0 and len(self.groups) == 1

    def capacity(self, group: GroupCount, data_bytes: int | None) -> int | None:
        """Most records of ``group`` that ``data_bytes`` bytes of this data group can hold (None when
        unknown: unknown bytes, or a VLSD group)."""
        if data_bytes is None or group.vlsd:
            return None
        per_record = group.record_bytes + self.record_id_bytes
        return data_bytes // per_record if per_record else None


@dataclass(frozen=True)
class MdfLayout:
    """The data groups of an MDF4 file and its unfinalised flags (0 for a finalised file)."""

    size: int
    unfinalised_flags: int
    data_groups: tuple[DataGroupLayout, ...]

    def group_at(self, cg_address: int) -> tuple[DataGroupLayout, GroupCount] | None:
        """The data group and channel group whose CG block is at ``cg_address``."""
        for dg in self.data_groups:
            for group in dg.groups:
                if group.address == cg_address:
                    return dg, group
        return None


@dataclass
class _Walker:
    """Reads block headers of one file, every link and length checked against its size."""

    path: Path
    handle: BinaryIO
    size: int
    visited: set[int]

    def header(self, address: int) -> tuple[bytes, int, list[int]] | None:
        """(block id, block length, links) of the block at ``address``; None when the address or the
        block's links lie outside the file (asammdf reports such damage itself)."""
        if address < ID_BYTES or address + HEADER_BYTES > self.size:
            return None
        self.handle.seek(address)
        block_id, length, link_count = _COMMON.unpack(self.handle.read(HEADER_BYTES))
        links_end = address + HEADER_BYTES + 8 * link_count
        if link_count > (self.size - address) // 8 or links_end > self.size:
            return None
        links = list(struct.unpack(f"<{link_count}Q", self.handle.read(8 * link_count)))
        return block_id, length, links

    def data(self, address: int, head: tuple[bytes, int, list[int]], fmt: struct.Struct) -> tuple | None:
        """The fixed data fields of the block at ``address`` (``head``: its header) after its links;
        None when they do not lie within the block's own length and the file."""
        _block_id, length, links = head
        start = address + HEADER_BYTES + 8 * len(links)
        if start + fmt.size > min(self.size, address + length):
            return None
        self.handle.seek(start)
        return fmt.unpack(self.handle.read(fmt.size))

    def first_visit(self, address: int) -> bool:
        """False for a block already walked (a loop in the links)."""
        if address in self.visited:
            return False
        self.visited.add(address)
        return True


@dataclass
class _Bytes:
    """Data bytes of one data group: declared (None once unknown), present, and where its plain data
    blocks' data are (offset, bytes present); ``blocks`` counts every data block."""

    declared: int | None = 0
    present: int = 0
    plain: list[tuple[int, int]] = field(default_factory=list)
    blocks: int = 0

    def add(self, declared: int | None, present: int, plain_at: int | None = None) -> None:
        self.declared = None if self.declared is None or declared is None else self.declared + declared
        self.present += present
        self.blocks += 1
        if plain_at is not None:
            self.plain.append((plain_at, present))

    @property
    def plain_block(self) -> tuple[int, int] | None:
        """The one plain data block holding all the data, if that is what the data are."""
        return self.plain[0] if self.blocks == 1 and len(self.plain) == 1 else None


def read_layout(path: Path) -> MdfLayout | None:
    """The layout of an MDF 4.x file; None for other versions or when the identification or header
    block is unreadable (asammdf then reports the damage)."""
    size = path.stat().st_size
    with path.open("rb") as handle:
        ident = handle.read(ID_BYTES)
        if len(ident) < ID_BYTES or not ident[8:9] == b"4":
            return None
        (flags,) = struct.unpack_from("<H", ident, 60)
        if ident[:8] == b"MDF     ":
            flags = 0
        walker = _Walker(path, handle, size, set())
        head = walker.header(ID_BYTES)
        if head is None or head[0] != b"##HD" or not head[2]:
            return None
        groups = []
        address = head[2][0]
        while address and walker.first_visit(address):
            found = _data_group(walker, address, flags)
            if found is None:
                break
            groups.append(found[0])
            address = found[1]
    return MdfLayout(size, flags, tuple(groups))


def _data_group(walker: _Walker, address: int, flags: int) -> tuple[DataGroupLayout, int] | None:
    """The data group at ``address`` and the address of the next one."""
    head = walker.header(address)
    if head is None or head[0] != b"##DG" or len(head[2]) < 3:
        return None
    fields = walker.data(address, head, _DG_DATA)
    if fields is None:
        return None
    next_dg, first_cg, data_address = head[2][:3]
    groups = []
    cg_address = first_cg
    while cg_address and walker.first_visit(cg_address):
        found = _channel_group(walker, cg_address)
        if found is None:
            break
        groups.append(found[0])
        cg_address = found[1]
    counted = _Bytes()
    if data_address:
        _data_blocks(walker, data_address, counted, flags)
    layout = DataGroupLayout(
        address, fields[0], tuple(groups), counted.declared, counted.present, counted.plain_block
    )
    return layout, next_dg


def _channel_group(walker: _Walker, address: int) -> tuple[GroupCount, int] | None:
    """The channel group at ``address`` and the address of the next one."""
    head = walker.header(address)
    if head is None or head[0] != b"##CG" or not head[2]:
        return None
    fields = walker.data(address, head, _CG_DATA)
    if fields is None:
        return None
    record_id, cycles, cg_flags, _separator, data_bytes, inval_bytes = fields
    vlsd = bool(cg_flags & FLAG_CG_VLSD)
    record_bytes = 0 if vlsd else data_bytes + inval_bytes
    listed = len(head[2]) > 1 and not vlsd
    broken, ranges = _channel_list(walker, head[2][1], data_bytes) if listed else (None, [])
    covered = covered_bytes(ranges, data_bytes)
    group = GroupCount(address, record_id, cycles, record_bytes, vlsd, broken, covered)
    return group, head[2][0]


def _channel_list(walker: _Walker, first: int, data_bytes: int) -> tuple[int | None, list[tuple[int, int]]]:
    """Walk the channel list from ``first``: the CN block whose next link is damaged (else None), and
    the byte range in the record of each channel that has bytes there (not virtual). The array blocks
    of the channels are checked (:func:`_check_array`)."""
    previous, address, ranges = None, first, []
    while address:
        head = walker.header(address) if address not in walker.visited else None
        if head is None or head[0] != b"##CN" or not head[2]:
            return previous, ranges
        walker.visited.add(address)
        fields = walker.data(address, head, _CN_DATA)
        if fields is not None and fields[0] not in _VIRTUAL_CHANNELS:
            _type, _sync, _data_type, bit_offset, byte_offset, bit_count = fields
            ranges.append((byte_offset, byte_offset + (bit_offset + bit_count + 7) // 8))
        if len(head[2]) > 1 and head[2][1]:
            _check_array(walker, head[2][1], data_bytes)
        previous, address = address, head[2][0]
    return None, ranges


def _check_array(walker: _Walker, address: int, data_bytes: int) -> None:
    """A channel's composition, when it is an array (CA block, nested CAs through their own composition
    link): its elements, the product of its dimension sizes, must fit the file (asammdf builds one
    channel object per element when it opens the file): in the record (``data_bytes``, one byte each at
    least) for an array stored in the record, one block each otherwise. Raises CorruptRecord."""
    while address and address not in walker.visited:
        head = walker.header(address)
        if head is None or head[0] != b"##CA":
            return
        walker.visited.add(address)
        fields = walker.data(address, head, _CA_DATA)
        if fields is None:
            return
        _type, storage, ndim, _flags = fields
        start = address + HEADER_BYTES + 8 * len(head[2]) + _CA_DATA_BYTES
        if start + 8 * ndim > min(walker.size, address + head[1]):
            raise CorruptRecord(walker.path, NAME, f"CA block: {ndim} dimensions run past the block", address)
        walker.handle.seek(start)
        dims = struct.unpack(f"<{ndim}Q", walker.handle.read(8 * ndim))
        elements = math.prod(dims)
        room = data_bytes if storage == _CA_IN_RECORD else walker.size // HEADER_BYTES
        if elements > room:
            raise CorruptRecord(
                walker.path,
                NAME,
                f"CA block: array dimensions {list(dims)} give {elements:,} elements, more than the "
                f"{'record' if storage == _CA_IN_RECORD else 'file'} has room for ({room:,})",
                offset=address,
            )
        address = head[2][0] if head[2] else 0


def covered_bytes(ranges: list[tuple[int, int]], record_bytes: int) -> int:
    """Bytes of ``[0, record_bytes)`` that lie in at least one of the ``[start, end)`` ranges."""
    covered, reach = 0, 0
    for start, end in sorted((max(0, a), min(b, record_bytes)) for a, b in ranges):
        if end > max(start, reach):
            covered += end - max(start, reach)
            reach = end
    return covered


def _data_blocks(walker: _Walker, address: int, counted: _Bytes, flags: int) -> None:
    """Add the data bytes of the data block (or list of them) at ``address`` to ``counted``."""
    if not walker.first_visit(address):
        counted.add(None, 0)
        return
    head = walker.header(address)
    if head is None:
        counted.add(None, 0)
        return
    block_id, length, links = head
    if block_id in _PLAIN_DATA:
        _plain_block(walker, address, length, counted, flags)
    elif block_id == b"##DZ":
        _zipped_block(walker, address, length, counted)
    elif block_id == b"##DL":
        _data_list(walker, address, head, counted, flags)
    elif block_id == b"##HL" and links:
        _data_blocks(walker, links[0], counted, flags)
    else:
        counted.add(None, 0)


def _plain_block(walker: _Walker, address: int, length: int, counted: _Bytes, flags: int) -> None:
    """A DT / DV / RD block: ``length - 24`` data bytes, those in the file present. An unfinalised file
    whose last block length is not recorded yet holds data up to the end of the file."""
    start = address + HEADER_BYTES
    if flags & FLAG_UNFIN_LAST_DT_LENGTH and length == HEADER_BYTES:
        counted.add(None, max(0, walker.size - start), start)
        return
    declared = max(0, length - HEADER_BYTES)
    counted.add(declared, max(0, min(declared, walker.size - start)), start)


def _zipped_block(walker: _Walker, address: int, length: int, counted: _Bytes) -> None:
    """A DZ block: its uncompressed size, checked against its compressed size before any use."""
    fields = walker.data(address, (b"##DZ", length, []), _DZ_DATA)
    if fields is None:
        counted.add(None, 0)
        return
    _original_type, zip_type, _reserved, _parameter, original, zipped = fields
    data_start = address + HEADER_BYTES + _DZ_DATA.size
    if zipped > length - HEADER_BYTES - _DZ_DATA.size:
        raise CorruptRecord(
            walker.path,
            NAME,
            f"DZ block: compressed size {zipped:,} runs past the block's own length {length:,}",
            offset=address,
        )
    ratio = MAX_RATIO.get(zip_type)
    if ratio is None:
        raise CorruptRecord(walker.path, NAME, f"DZ block: unknown compression {zip_type}", offset=address)
    if original > ratio * zipped + _RATIO_SLACK_BYTES:
        raise CorruptRecord(
            walker.path,
            NAME,
            f"DZ block: uncompressed size {original:,} is more than its {zipped:,} compressed bytes can "
            f"give (at most {ratio}:1)",
            offset=address,
        )
    counted.add(original, original if data_start + zipped <= walker.size else 0)


def _data_list(
    walker: _Walker, address: int, head: tuple[bytes, int, list[int]], counted: _Bytes, flags: int
) -> None:
    """A DL block (``head``: its header) and the lists after it: the data blocks each one lists."""
    while True:
        links = head[2]
        fields = walker.data(address, head, _DL_DATA)
        if fields is None or not links:
            counted.add(None, 0)
            return
        _dl_flags, count = fields
        if count > len(links) - 1:
            raise CorruptRecord(
                walker.path,
                NAME,
                f"DL block lists {count:,} data blocks but has links for {len(links) - 1}",
                offset=address,
            )
        for data_address in links[1 : 1 + count]:
            if data_address:
                _data_blocks(walker, data_address, counted, flags)
            elif not flags & FLAG_UNFIN_LAST_DL:
                counted.add(None, 0)
        address = links[0]
        if not address or not walker.first_visit(address):
            return
        found = walker.header(address)
        if found is None or found[0] != b"##DL":
            counted.add(None, 0)
            return
        head = found


@dataclass(frozen=True)
class RecordScan:
    """The records of an unsorted data group, walked by their record ids (see :func:`scan_records`).

    Attributes:
        counts: record id -> complete records found.
        stop: byte offset where the walk stopped (``end`` when every byte was a complete record).
        end: byte offset of the end of the group's data.
        bad_id: the record id found at ``stop`` that no channel group of the data group has; None when
            the walk reached the end or the data ends inside a record.
    """

    counts: dict[int, int]
    stop: int
    end: int
    bad_id: int | None

    @property
    def complete(self) -> bool:
        """Every byte of the data is part of a complete record."""
        return self.stop == self.end


def scan_records(path: Path, dg: DataGroupLayout) -> RecordScan | None:
    """Walk the records of ``dg`` through its data (a record id, then the record: fixed size, or a 4-byte
    length and that many bytes for a VLSD group), up to a record id the data group does not define or a
    record cut short. None when the data is not one plain data block (compressed or listed data)."""
    if dg.plain_block is None or dg.record_id_bytes not in (1, 2, 4, 8):
        return None
    data_start, data_bytes = dg.plain_block
    sizes = {g.record_id: None if g.vlsd else g.record_bytes for g in dg.groups}
    counts = dict.fromkeys(sizes, 0)
    end = data_start + data_bytes
    if data_bytes <= 0:
        return RecordScan(counts, end, end, None)
    with path.open("rb") as handle:
        stop, bad_id = _walk(handle, data_start, end, dg.record_id_bytes, sizes, counts)
    return RecordScan(counts, stop, end, bad_id)


def _walk(
    handle: BinaryIO,
    start: int,
    end: int,
    id_bytes: int,
    sizes: dict[int, int | None],
    counts: dict[int, int],
) -> tuple[int, int | None]:
    """Walk the records in ``[start, end)`` of the file through a window of :data:`WINDOW_BYTES` (one
    window in memory, not the block): (offset where they stop, the undefined record id found there or
    None); ``counts`` updated."""
    pos, base, buffer = start, start, b""
    head_bytes = id_bytes + 4
    while pos < end:
        rel = pos - base
        if rel + head_bytes > len(buffer) and base + len(buffer) < end:
            handle.seek(pos)
            base, rel = pos, 0
            buffer = handle.read(min(WINDOW_BYTES, end - pos))
        if rel + id_bytes > len(buffer):
            return pos, None
        record_id = buffer[rel] if id_bytes == 1 else int.from_bytes(buffer[rel : rel + id_bytes], "little")
        size = sizes.get(record_id, -1)
        if size == -1:
            return pos, record_id
        if size is None:
            if rel + head_bytes > len(buffer):
                return pos, None
            size = 4 + int.from_bytes(buffer[rel + id_bytes : rel + head_bytes], "little")
        if pos + id_bytes + size > end:
            return pos, None
        pos += id_bytes + size
        counts[record_id] += 1
    return pos, None
