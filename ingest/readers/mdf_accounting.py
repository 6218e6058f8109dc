"""What the channel groups of an MDF file announce, and what of it the MDF reader lost, counted.

:mod:`ingest.readers.mdf` reads the groups through asammdf; this module holds the bookkeeping beside it:

* :class:`Announcer`: per channel group, the records the file announces (:class:`Announced`), from the
  file's own blocks (:mod:`ingest.readers.mdf_layout`), not from asammdf (which replaces the counters of
  an unfinalised file by what it could sort): the cycle count of the CG block; where the file says its
  counters are not kept up to date (an unfinalised file with the "update cycle counters" flag, as
  CANedge loggers write them), what the data bytes hold: records of a sorted group, or the records
  found by walking the record ids of an unsorted one. A count the data blocks cannot hold is not used.
  It also gives the most records the bytes present can hold, to bound what asammdf is asked for.
* :func:`damaged_blocks`: the compressed (DZ) blocks of a group that do not decompress to their
  declared size, so that the reader can skip them and count what they held.
* :class:`Tally`: rows (or CAN frames) kept against those announced, per output stream, and the
  :class:`~ingest.model.Loss` it adds up to.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from asammdf.blocks import v4_constants as v4c

from ingest.model import Loss
from ingest.readers.mdf_layout import (
    FLAG_UNFIN_CG_COUNTER,
    DataGroupLayout,
    GroupCount,
    MdfLayout,
    RecordScan,
    scan_records,
)

_DEFLATE_BLOCKS = (v4c.DZ_BLOCK_DEFLATE, v4c.DZ_BLOCK_TRANSPOSED)


@dataclass(frozen=True)
class Announced:
    """What the file says one channel group holds.

    Attributes:
        expected: records announced; None when the file announces no usable count.
        limit: records to ask asammdf for: the most the data bytes present can hold, when asammdf's
            own count is more (None: asammdf's count is within what the bytes hold).
        damage: what the file's own structure shows was lost ("" when it shows nothing).
        note: what is odd about the announcement without showing a loss (a count not used).
        broken_channel_link: byte offset of the CN block after which the group's channel list is
            damaged (the channels after it are lost), else None.
        channel_bytes: bytes of each record in the channels the file's channel list gives (None:
            unknown).
        vlsd: the group holds variable-length signal data of another group's channel (not a stream).
    """

    expected: int | None
    limit: int | None = None
    damage: str = ""
    note: str = ""
    broken_channel_link: int | None = None
    channel_bytes: int | None = None
    vlsd: bool = False


class Announcer:
    """The announced records of each channel group of one file (see the module docstring)."""

    def __init__(self, path: Path, layout: MdfLayout | None) -> None:
        self.path = path
        self.layout = layout
        self._scans: dict[int, RecordScan | None] = {}

    def group(self, cg_address: int, cycles: int) -> Announced:
        """The channel group whose CG block is at ``cg_address`` (``cycles``: asammdf's count)."""
        if self.layout is None:
            return Announced(cycles)
        found = self.layout.group_at(cg_address)
        if found is None:
            note = f"its channel group block at byte {cg_address:,} cannot be walked: counted by asammdf"
            return Announced(cycles, note=note)
        dg, cg = found
        if cg.vlsd:
            return Announced(None, vlsd=True)
        present = dg.capacity(cg, dg.present_bytes)
        limit = present if present is not None and cycles > present else None
        if self.layout is not None and self.layout.unfinalised_flags & FLAG_UNFIN_CG_COUNTER:
            announced = self._from_bytes(dg, cg, limit)
        else:
            announced = self._from_counter(dg, cg, limit)
        return replace(announced, broken_channel_link=cg.broken_channel_link, channel_bytes=cg.channel_bytes)

    def _from_counter(self, dg: DataGroupLayout, cg: GroupCount, limit: int | None) -> Announced:
        """The CG block's cycle count, unless the data blocks cannot hold that many records (then what
        they hold); in a sorted group whose data blocks hold more whole records than the count, those
        records (asammdf reads only the count: the others are a loss)."""
        declared = dg.capacity(cg, dg.declared_bytes)
        if declared is not None and cg.cycles > declared:
            held = self._held(dg, cg)
            odd = f"its cycle count {cg.cycles:,} is more than its {dg.declared_bytes:,} bytes of data hold"
            if held is None:
                return Announced(None, limit, f"{odd} in records of {cg.record_bytes:,} bytes: neither fits")
            return Announced(held, limit, note=f"{odd}: counted by the data instead")
        if dg.sorted and declared is not None and declared > cg.cycles:
            more = f"its data blocks hold {declared:,} records, its cycle count says {cg.cycles:,}"
            return Announced(declared, limit, f"{more} (asammdf reads no more than the count)")
        short = dg.declared_bytes is not None and dg.present_bytes < dg.declared_bytes
        damage = (
            f"the file holds {dg.present_bytes:,} of its {dg.declared_bytes:,} bytes of data" if short else ""
        )
        return Announced(cg.cycles, limit, damage)

    def _from_bytes(self, dg: DataGroupLayout, cg: GroupCount, limit: int | None) -> Announced:
        """Counters not kept up to date: the records the data bytes hold."""
        if dg.sorted:
            per_record = cg.record_bytes
            whole, rest = divmod(dg.present_bytes, per_record) if per_record else (None, 0)
            if rest:
                return Announced(
                    None, limit, f"the file ends inside record {whole + 1:,} ({rest} bytes of it)"
                )
            return Announced(whole, limit)
        scan = self._scan(dg)
        if scan is None:
            return Announced(None, limit)
        if scan.complete:
            return Announced(scan.counts.get(cg.record_id, 0), limit)
        # the damage is the loss of the groups with records before it (of every group when none has)
        if scan.counts.get(cg.record_id, 0) or not any(scan.counts.values()):
            return Announced(None, limit, _stopped(scan))
        return Announced(None, limit)

    def _held(self, dg: DataGroupLayout, cg: GroupCount) -> int | None:
        """The records the data blocks hold: whole records of a sorted group (None when the data size
        is no whole number of them: the record size is damaged too), the walk's count of an unsorted
        one (None when the walk stops short)."""
        if not dg.sorted:
            return self._scanned(dg, cg)
        per_record = cg.record_bytes
        declared = dg.declared_bytes or 0
        return declared // per_record if per_record and declared % per_record == 0 else None

    def _scanned(self, dg: DataGroupLayout, cg: GroupCount) -> int | None:
        scan = self._scan(dg)
        return scan.counts.get(cg.record_id, 0) if scan is not None and scan.complete else None

    def _scan(self, dg: DataGroupLayout) -> RecordScan | None:
        if dg.address not in self._scans:
            self._scans[dg.address] = scan_records(self.path, dg)
        return self._scans[dg.address]


def _stopped(scan: RecordScan) -> str:
    """Why and where the records of an unsorted data group stop."""
    why = (
        f"a record id ({scan.bad_id}) no channel group has"
        if scan.bad_id is not None
        else "the file ends inside a record"
    )
    return f"its records stop at byte {scan.stop:,} ({why}): {scan.end - scan.stop:,} bytes of data unread"


def damaged_blocks(path: Path, group: Any) -> list[tuple[int, str]] | None:
    """(byte offset, error) of each deflate-compressed data block of ``group`` that does not decompress
    to its declared size; None when the group's blocks cannot be checked (other compressions)."""
    size = path.stat().st_size
    bad = []
    with path.open("rb") as handle:
        for info in group.get_data_blocks():
            if not info.block_type:
                continue
            if info.block_type not in _DEFLATE_BLOCKS:
                return None
            handle.seek(info.address)
            raw = handle.read(max(0, min(int(info.compressed_size), size - int(info.address))))
            error = _inflate_error(raw, int(info.original_size))
            if error:
                bad.append((int(info.address), error))
    return bad


def _inflate_error(raw: bytes, original_size: int) -> str:
    """Why ``raw`` does not inflate to exactly ``original_size`` bytes ("" when it does); the output is
    bounded by ``original_size`` + 1 bytes."""
    inflater = zlib.decompressobj()
    try:
        out = inflater.decompress(raw, original_size + 1)
    except zlib.error as exc:
        return f"zlib: {exc}"
    if len(out) != original_size or not inflater.eof:
        return f"inflates to {len(out):,}{'+' if not inflater.eof else ''} bytes, not {original_size:,}"
    return ""


@dataclass
class Tally:
    """Rows (or frames) of one output stream: kept, announced (None once a group announces none), why
    some are missing (``reasons``: damage seen) and what is odd without a loss (``notes``)."""

    unit: str
    kept: int = 0
    expected: int | None = 0
    reasons: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    bytes_unread: tuple[int, int] | None = None

    def add(self, kept: int, announced: Announced, reasons: list[str]) -> None:
        """One channel group read: ``kept`` records of those ``announced``; ``reasons``: damage met."""
        self.kept += kept
        self.expected = (
            None
            if self.expected is None or announced.expected is None
            else self.expected + announced.expected
        )
        _extend(self.reasons, [announced.damage, *reasons])
        _extend(self.notes, [announced.note])

    def loss(self, stream: str) -> Loss | None:
        """The stream's loss: fewer kept than announced, or (no count announced) damage shown; with all
        of them kept, the record bytes in no channel read when the channel list is damaged."""
        if self.expected is not None and self.kept < self.expected:
            return Loss(self.unit, self.kept, self.expected, stream)
        if self.expected is None and self.reasons:
            return Loss(self.unit, self.kept, None, stream)
        kept, total = self.bytes_unread or (0, 0)
        return Loss("bytes", kept, total, stream) if kept < total else None

    def channels_lost(self, records: int, read: int, listed: int, reason: str) -> None:
        """Channels of a group were not read: of each of its ``records`` records, ``read`` bytes lie in
        channels that were read, ``listed`` in those the file lists (or in the record, when the list
        is damaged)."""
        kept, total = self.bytes_unread or (0, 0)
        self.bytes_unread = (kept + records * read, total + records * listed)
        _extend(self.reasons, [reason])


def _extend(texts: list[str], more: list[str]) -> None:
    """Append the non-empty ``more`` not yet in ``texts``."""
    texts.extend(t for t in dict.fromkeys(more) if t and t not in texts)
