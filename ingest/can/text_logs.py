"""PEAK TRC, candump ``-L`` logs and CAN-frame CSV files -> ``can_raw`` tables, vectorised.

TRC (PCAN-View / PEAK-Converter, versions 1.0-2.1): ``;$FILEVERSION``, ``;$STARTTIME`` (days since
1899-12-30, read as UTC like python-can) and, from 2.0, ``;$COLUMNS`` give the layout; times are
ms offsets from the start time (relative when a 1.0 file has none). Frame types: 1.x ``Rx``/``Tx``
(``RTR`` in the data column = remote); 2.x ``DT`` (classic), ``FD``/``FB``/``FE``/``BI`` (CAN FD),
``RR`` (remote), ``ER`` (error frame); status/event lines (``Warng``, ``ST``, ``EC``, ``EV``, 1.0 id
``FFFFFFFF``) are no frames. Ids of more than 4 hex digits are extended. Bus: the ``B`` column, 1 when
the version has none.

candump (``(1436509052.249713) can0 123#11223344 [R|T]``): ``##<flags><data>`` is CAN FD, ``R[<dlc>]``
remote, ``_<dlc>`` a classic DLC 9..F, an 8-digit id with the error flag 0x20000000 an error frame;
ids of more than 3 digits are extended. Bus = the trailing number of the interface name
(``can0`` -> 0, ``vcan1`` -> 1; 0 when the name ends without one). Times are Unix epoch.

CAN-frame CSV, recognised by their header line:

- CSS Electronics (``TimestampEpoch;BusChannel;ID;IDE;DLC;DataLength;Dir;EDL;BRS;DataBytes``): Unix s;
- SavvyCAN (``Time Stamp,ID,Extended,Dir,Bus,LEN,D1,...``): µs (Unix when above 10^14, else relative);
- PEAK-Converter (``$STARTTIME=...`` then ``Number Time (ms) Bus Direction Type ID (hex) Reserved
  Length D0 ...``): parsed as TRC 2.1 rows;
- python-can ``CSVWriter`` (``timestamp,arbitration_id,extended,remote,error,dlc,data``, base64 data).

Losses: every line of the body is a record, so the records of the lines that do not parse are lost
(candump: the ``id#data`` tokens of the line, so that two lines run into one count two; CSV: the
line's separators over the header's), in frames, or for TRC in records (status and event lines are
numbered records too) counted by the message numbers where they run on (a line turned into a
comment, two records run into one line that parses).
"""

from __future__ import annotations

import functools
import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from decimal import Decimal, InvalidOperation
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa

from ingest.can.frames import (
    Notify,
    Progress,
    Tokens,
    byte_run_length,
    describe_lines,
    dlc_to_length,
    expand_ranks,
    first_time_ns,
    frames_table,
    iter_line_blocks,
    length_to_dlc,
    line_numbers,
    parse_bytes,
    parse_decimal,
    parse_fixed_point,
    parse_hex,
    parse_hex_string,
    shift_time,
    split_tokens,
    tokenize,
)
from ingest.errors import CorruptRecord, UnsupportedFile
from ingest.model import Loss

_OLE_EPOCH_DAYS = Decimal(25569)  # 1899-12-30 -> 1970-01-01
_NS_PER_DAY = Decimal(86_400_000_000_000)


@dataclass
class Frames:
    """Frame columns of one block in line order (``data`` = concatenated payloads).

    ``other_records``: lines of the block that are records of the log but no frames (TRC status and
    event lines); ``bad_records``: the records the block's unparseable lines hold where the format
    tells (a damaged line break runs two into one line, splits one into two), None for one per line;
    ``numbered``: the record numbers the lines read carry (TRC), those lines and the lines read
    whose number does not parse (block line indices), or None.
    """

    line: np.ndarray
    time_ns: np.ndarray
    bus: np.ndarray
    arbitration_id: np.ndarray
    is_extended: np.ndarray
    is_remote: np.ndarray
    is_error: np.ndarray
    is_fd: np.ndarray
    dlc: np.ndarray
    data_length: np.ndarray
    data: np.ndarray
    other_records: int = 0
    bad_records: int | None = None
    numbered: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def table(self, origin_ns: int, absolute: bool) -> pa.Table:
        """The ``can_raw`` table, ``origin_ns`` added to the times."""
        return frames_table(
            time_ns=self.time_ns + np.int64(origin_ns),
            bus=self.bus,
            arbitration_id=self.arbitration_id,
            is_extended=self.is_extended,
            is_remote=self.is_remote,
            is_error=self.is_error,
            is_fd=self.is_fd,
            dlc=self.dlc,
            data_length=self.data_length,
            data=self.data,
            absolute=absolute,
        )


BlockParser = Callable[[Tokens], tuple[Frames, np.ndarray]]


@dataclass
class _Gap:
    """Record numbers missing between two records read (at file lines ``before`` and ``after``);
    ``confirmed`` when the numbers on both sides run on by one, so that it is no damaged number."""

    before: int
    after: int
    size: int
    confirmed: bool


@dataclass
class _Numbering:
    """The record numbers of a log (TRC's message numbers, from 0 or 1 up by one), read for gaps.

    Fed block by block with the numbers of the records read; the last three are kept to judge the
    steps across block boundaries (``pending``: the first step of ``tail`` not yet judged). Numbers
    that do not increase throughout make the numbering unusable (``ok`` False).
    """

    ok: bool = True
    first: tuple[int, int] | None = None  # (number, file line) of the first numbered record read
    last_line: int = 0
    tail: tuple[np.ndarray, np.ndarray] = field(
        default_factory=lambda: (np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))
    )
    pending: int = 0
    gaps: list[_Gap] = field(default_factory=list)
    unnumbered: list[int] = field(default_factory=list)  # file lines of records read without a number

    def add(self, numbers: np.ndarray, lines: np.ndarray, unnumbered: np.ndarray) -> None:
        """The numbers of the next records read, their file line numbers and the file line numbers
        of the records read whose number is damaged (they fill a gap as a numbered record would)."""
        self.unnumbered.extend(unnumbered.tolist())
        if not self.ok or not len(numbers):
            return
        n = np.concatenate([self.tail[0], numbers])
        at = np.concatenate([self.tail[1], lines])
        step = np.diff(n)
        if (step <= 0).any():
            self.ok = False
            return
        if self.first is None:
            self.first = (int(n[0]), int(at[0]))
        self.last_line = int(at[-1])
        last_pair = len(n) - 2
        self._judge(np.arange(self.pending, max(last_pair, 0)), step, at)
        keep = min(3, len(n))
        self.pending = max(self.pending, last_pair) - (len(n) - keep)
        self.tail = (n[-keep:], at[-keep:])

    def _judge(self, pairs: np.ndarray, step: np.ndarray, at: np.ndarray) -> None:
        """Record the gaps among the steps ``pairs`` (each with a known step after it)."""
        wide = pairs[step[pairs] > 1]
        for k in wide.tolist():
            confirmed = k >= 1 and step[k - 1] == 1 and k + 1 < len(step) and step[k + 1] == 1
            self.gaps.append(_Gap(int(at[k]), int(at[k + 1]), int(step[k] - 1), bool(confirmed)))

    def lost(self, bad: list[int]) -> int | None:
        """Records lost, given the file lines that do not parse: a confirmed gap loses its size less
        the records read in it without a number; an unconfirmed gap, the stretch between two steps
        of one and what precedes the first record lose their unparseable lines (before the first
        record at most as many as its number leaves room for), what follows the last record all of
        them; between records numbered one apart an unparseable line is no record. None when the
        numbering cannot be used. Judges the last step first (call it once, after the last block)."""
        if not self.ok or self.first is None:
            return None
        n, at = self.tail
        if self.pending < len(n) - 1:
            self._judge(np.array([len(n) - 2]), np.diff(n), at)
            self.pending = len(n) - 1
        lines = np.asarray(bad, dtype=np.int64)
        read = np.asarray(self.unnumbered, dtype=np.int64)
        first_number, first_line = self.first
        total = min(int((lines < first_line).sum()), first_number) + int((lines > self.last_line).sum())
        for gap in self.gaps:
            if gap.confirmed:
                filled = int(((read > gap.before) & (read < gap.after)).sum())
                total += max(gap.size - filled, 0)
            else:
                total += int(((lines > gap.before) & (lines < gap.after)).sum())
        return total


@dataclass
class _Run:
    """Counts of one file: frames and other records read, file line numbers of lines that do not
    parse, the records those lines hold, and the record numbering."""

    frames: int = 0
    other_records: int = 0
    bad: list[int] = field(default_factory=list)
    bad_records: int = 0
    numbering: _Numbering = field(default_factory=_Numbering)


def _drive(
    path: Path,
    notify: Notify,
    reader: str,
    parse: BlockParser,
    origin_ns: int | None,
    separators: bytes = b"",
    first_data_line: int = 1,
    progress: Progress | None = None,
    unit: str = "frames",
) -> Iterator[pa.Table]:
    """Parse the file block by block; times are Unix when ``origin_ns`` is given, else relative.

    The lines from ``first_data_line`` on are the records of the log (frames, for TRC also status
    and event lines), so what does not parse is records lost: ``notify`` gets the
    :class:`~ingest.model.Loss` in ``unit`` (``"frames"``, or ``"records"`` where the log has records
    other than frames), kept = records read, expected = those plus the records lost (see
    :func:`_report`). ``progress`` is told the bytes parsed of the file size after each block (8 MiB).
    """
    run = _Run()
    held: list[pa.Table] = []
    for block, first_line, _offset in iter_line_blocks(path, progress=progress):
        tok = tokenize(block, separators)
        skip = max(0, first_data_line - first_line)
        if skip:
            tok = _drop_lines(tok, skip)
        frames, bad = parse(tok)
        run.bad.extend(line_numbers(first_line, bad))
        run.other_records += frames.other_records
        run.bad_records += len(bad) if frames.bad_records is None else frames.bad_records
        if frames.numbered is not None:
            numbers, lines, unnumbered = frames.numbered
            run.numbering.add(numbers, lines + first_line, unnumbered + first_line)
        if not len(frames.line):
            continue
        run.frames += len(frames.line)
        table = frames.table(origin_ns or 0, origin_ns is not None)
        if origin_ns is None:
            held.append(table)
        else:
            yield table
    if held:
        origin = first_time_ns(held)
        for table in held:
            yield shift_time(table, origin)
    _report(path, reader, run, notify, unit)


def _report(path: Path, reader: str, run: _Run, notify: Notify, unit: str) -> None:
    """Tell ``notify`` the records lost: those the unparseable lines hold or, where the log numbers its
    records (TRC), those the numbering misses (a line turned into a comment, two lines run into one
    that parses); :class:`~ingest.errors.CorruptRecord` when lines are damaged and none is a frame."""
    if run.bad and run.frames == 0:
        raise CorruptRecord(
            path, reader, f"no line parses as a CAN frame; bad lines {describe_lines(run.bad)}"
        )
    by_numbers = run.numbering.lost(run.bad)
    lost = run.bad_records if by_numbers is None else by_numbers
    if not run.bad and not lost:
        return
    parts = []
    if run.bad:
        parts.append(f"skipped {len(run.bad)} unparseable lines: {describe_lines(run.bad)}")
    if lost != len(run.bad):
        how = "by the record numbers" if by_numbers is not None else "by their content"
        parts.insert(0, f"{lost} {unit} lost, counted {how}")
    kept = run.frames + run.other_records
    notify("; ".join(parts), Loss(unit, kept, kept + lost) if lost else None)


def _drop_lines(tok: Tokens, count: int) -> Tokens:
    """``tok`` with its first ``count`` lines emptied (kept as lines without tokens)."""
    count = min(count, tok.n_lines)
    line_count = tok.line_count.copy()
    line_count[:count] = 0
    return Tokens(tok.buf, tok.start, tok.length, tok.line_first, line_count)


def _bytes_at(tok: Tokens, lines: np.ndarray, first_rank: np.ndarray, n_bytes: np.ndarray) -> np.ndarray:
    """``n_bytes`` two-digit hex tokens of each line from ``first_rank``, concatenated."""
    byte_line, byte_rank = expand_ranks(lines, first_rank, n_bytes)
    values, _ = parse_bytes(tok, tok.at(byte_line, byte_rank)[0])
    return values


def _empty_frames() -> Frames:
    z = np.zeros(0, dtype=np.int64)
    return Frames(
        z, z, z, z, z.astype(bool), z.astype(bool), z.astype(bool), z.astype(bool), z, z, z.astype(np.uint8)
    )


def _type_code(tok: Tokens, index: np.ndarray, names: tuple[bytes, ...]) -> np.ndarray:
    """Position of each token in ``names`` (-1 when it is none of them)."""
    code = np.full(len(index), -1, dtype=np.int64)
    for k, name in enumerate(names):
        code[tok.equals(index, name)] = k
    return code


# --- TRC ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TrcLayout:
    """Token ranks of one TRC version (-1 = column absent).

    Attributes:
        version: ``"1.1"`` ... (``"1.0"`` when the file has no version line).
        start_ns: ``$STARTTIME`` as Unix ns, None when absent.
        offset, type_, bus, ident, dlc, length, data: ranks of the columns.
        number: rank of the message number (1.x: ``61)``, 2.x: the ``N`` column).
    """

    version: str
    start_ns: int | None
    offset: int
    type_: int
    bus: int
    ident: int
    dlc: int
    length: int
    data: int
    number: int = -1


_V1_LAYOUTS = {  # version: (offset, type, bus, id, dlc, data)
    "1.0": (1, -1, -1, 2, 3, 4),
    "1.1": (1, 2, -1, 3, 4, 5),
    "1.2": (1, 3, 2, 4, 5, 6),
    "1.3": (1, 3, 2, 4, 6, 7),
}
_V2_TYPES = (b"DT", b"FD", b"FB", b"FE", b"BI", b"RR", b"ER")
_V1_TYPES = (b"Rx", b"Tx", b"Error")
_V2_SKIP = (b"ST", b"EC", b"EV")


def ole_days_ns(text: str) -> int | None:
    """An OLE automation date (days since 1899-12-30, as text) -> Unix ns, read as UTC."""
    try:
        days = Decimal(text.strip())
    except InvalidOperation:
        return None
    return int(((days - _OLE_EPOCH_DAYS) * _NS_PER_DAY).to_integral_value())


def columns_layout(columns: list[str], version: str, start_ns: int | None) -> TrcLayout:
    """The layout of TRC 2.x (or PEAK CSV) rows from their column letters."""
    rank = {c: i for i, c in enumerate(columns)}
    return TrcLayout(
        version,
        start_ns,
        rank.get("O", -1),
        rank.get("T", -1),
        rank.get("B", -1),
        rank.get("I", -1),
        rank.get("L", -1),
        rank.get("l", -1),
        rank.get("D", len(columns) - 1),
        rank.get("N", -1),
    )


def read_trc_layout(path: Path, reader: str, limit: int = 1 << 16) -> TrcLayout:
    """The version, start time and column layout from the ``;`` header lines."""
    with path.open("rb") as fh:
        text = fh.read(limit).decode("latin-1")
    version, start_ns, columns = "1.0", None, None
    for line in text.splitlines():
        stripped = line.strip()
        if not stripped.startswith(";"):
            if stripped:
                break
            continue
        key, _, value = stripped[1:].partition("=")
        if key == "$FILEVERSION":
            version = value.strip()
        elif key == "$STARTTIME":
            start_ns = ole_days_ns(value)
        elif key == "$COLUMNS":
            columns = [c.strip() for c in value.split(",")]
    if version.startswith("2."):
        if not columns:
            raise UnsupportedFile(path, reader, f"TRC {version} file without a $COLUMNS line")
        layout = columns_layout(columns, version, start_ns)
        if min(layout.offset, layout.type_, layout.ident) < 0 or max(layout.dlc, layout.length) < 0:
            raise UnsupportedFile(path, reader, f"TRC columns {','.join(columns)} lack O, T, I or L/l")
        return layout
    if version not in _V1_LAYOUTS:
        raise UnsupportedFile(path, reader, f"TRC file version {version!r}")
    offset, type_, bus, ident, dlc, data = _V1_LAYOUTS[version]
    return TrcLayout(version, start_ns, offset, type_, bus, ident, dlc, -1, data, 0)


def _trc_parser(layout: TrcLayout) -> BlockParser:
    v2 = layout.version.startswith("2.")

    def parse(tok: Tokens) -> tuple[Frames, np.ndarray]:
        lines = np.arange(tok.n_lines)
        first, _ = tok.at(lines, 0)
        comment = tok.char(first, 0) == ord(";")
        lines = lines[(tok.line_count > 0) & ~comment]
        if not len(lines):
            return _empty_frames(), lines
        stamp, stamp_ok = parse_fixed_point(tok, tok.at(lines, layout.offset)[0], 6)
        ident_index, _ = tok.at(lines, layout.ident)
        ident, id_ok = parse_hex(tok, ident_index)
        ident = ident.astype(np.int64)
        if v2:
            kind = _type_code(tok, tok.at(lines, layout.type_)[0], _V2_TYPES)
            frame = (kind >= 0) & (kind <= 5)
            error = kind == 6
            known_other = _type_code(tok, tok.at(lines, layout.type_)[0], _V2_SKIP) >= 0
            fd = (kind >= 1) & (kind <= 4)
            remote = kind == 5
        else:
            if layout.type_ >= 0:
                kind = _type_code(tok, tok.at(lines, layout.type_)[0], _V1_TYPES)
                frame = kind >= 0
                error = kind == 2
                frame &= ~error
                known_other = tok.equals(tok.at(lines, layout.type_)[0], b"Warng")
            else:
                frame = ~(tok.equals(ident_index, b"FFFFFFFF"))
                error = np.zeros(len(lines), dtype=bool)
                known_other = ~frame
            fd = np.zeros(len(lines), dtype=bool)
            remote = tok.equals(tok.at(lines, layout.data)[0], b"RTR")
        if layout.bus >= 0:
            bus, bus_ok = parse_decimal(tok, tok.at(lines, layout.bus)[0])
        else:
            bus, bus_ok = np.ones(len(lines), dtype=np.int64), np.ones(len(lines), dtype=bool)
        if layout.length >= 0:
            length, size_ok = parse_decimal(tok, tok.at(lines, layout.length)[0])
            dlc = length_to_dlc(length).astype(np.int64)
            n_bytes = np.minimum(length, 64)
        else:
            dlc, size_ok = parse_decimal(tok, tok.at(lines, layout.dlc)[0])
            n_bytes = np.where(fd, dlc_to_length(dlc), np.minimum(dlc, 8))
        size_ok &= dlc <= 15
        n_bytes = np.where(remote | error, 0, n_bytes)
        run = byte_run_length(tok, lines, np.full(len(lines), layout.data))
        frame_ok = frame & stamp_ok & id_ok & bus_ok & size_ok & (run >= n_bytes)
        error_ok = error & stamp_ok & bus_ok
        keep = frame_ok | error_ok
        other = known_other & stamp_ok & ~keep
        bad = lines[~keep & ~other]
        good = lines[keep]
        numbered = _record_numbers(tok, lines[keep | other], layout.number, not v2)
        n_good = np.where(error[keep], 0, n_bytes[keep])
        ext = tok.length[ident_index[keep]] > 4
        return (
            Frames(
                line=good,
                time_ns=stamp[keep],
                bus=bus[keep],
                arbitration_id=np.where(error[keep], 0, ident[keep]),
                is_extended=ext & ~error[keep],
                is_remote=remote[keep],
                is_error=error[keep],
                is_fd=fd[keep],
                dlc=np.where(error[keep], 0, dlc[keep]),
                data_length=n_good,
                data=_bytes_at(tok, good, np.full(len(good), layout.data), n_good),
                other_records=int(np.count_nonzero(other)),
                numbered=numbered,
            ),
            bad,
        )

    return parse


def _record_numbers(
    tok: Tokens, lines: np.ndarray, rank: int, parenthesis: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The message numbers of TRC record ``lines`` (token ``rank``, ``61)`` in 1.x) that parse, their
    lines and the lines whose number does not parse; None without a number column."""
    if rank < 0:
        return None
    index, present = tok.at(lines, rank)
    digits = tok.length[index] - (1 if parenthesis else 0)
    number, ok = parse_fixed_point(tok, index, 0, 0, digits, allow_point=False)
    ok &= present
    if parenthesis:
        ok &= tok.char(index, digits) == ord(")")
    return number[ok], lines[ok], lines[~ok]


def read_trc(
    path: Path, notify: Notify, reader: str = "trc", progress: Progress | None = None
) -> Iterator[pa.Table]:
    """The frames of a PEAK TRC file as ``can_raw`` tables, in line order (``progress``: bytes parsed)."""
    layout = read_trc_layout(path, reader)
    parser = _trc_parser(layout)
    yield from _drive(path, notify, reader, parser, layout.start_ns, progress=progress, unit="records")


# --- candump -----------------------------------------------------------------------------------

_ERROR_FLAG = 0x20000000


def _interface_numbers(tok: Tokens, index: np.ndarray) -> np.ndarray:
    """Trailing number of each interface-name token (0 when it ends without digits)."""
    width = 16
    chars = np.zeros((len(index), width), dtype=np.uint8)
    for j in range(width):
        chars[:, j] = tok.char(index, j)
    if not len(index):
        return np.zeros(0, dtype=np.int64)
    halves = chars.view(np.uint64)  # the 16 bytes of a name as two words: hashed, not sorted
    low, _ = pd.factorize(halves[:, 0])
    high, _ = pd.factorize(halves[:, 1])
    inverse, unique = pd.factorize(low * (int(high.max()) + 1) + high)
    row_of = np.zeros(len(unique), dtype=np.int64)
    row_of[inverse] = np.arange(len(inverse))  # any row of a name: they are equal
    numbers = []
    for row in chars[row_of]:
        name = bytes(row).rstrip(b"\0").decode("latin-1")
        digits = re.search(r"(\d+)$", name)
        numbers.append(int(digits.group(1)) if digits else 0)
    return np.asarray(numbers, dtype=np.int64)[inverse]


def _candump_block(tok: Tokens) -> tuple[Frames, np.ndarray]:
    lines = np.arange(tok.n_lines)
    lines = lines[tok.line_count > 0]
    if not len(lines):
        return _empty_frames(), lines
    stamp_index, _ = tok.at(lines, 0)
    n0 = tok.length[stamp_index]
    stamp, ok = parse_fixed_point(tok, stamp_index, 9, 1, n0 - 2)
    ok &= (tok.char(stamp_index, 0) == ord("(")) & (tok.char(stamp_index, n0 - 1) == ord(")"))
    iface_index, iface_ok = tok.at(lines, 1)
    frame_index, frame_ok = tok.at(lines, 2)
    ok &= iface_ok & frame_ok & (tok.line_count[lines] <= 4)
    hash_pos, has_hash = split_tokens(tok, frame_index, ord("#"))
    ok &= has_hash & (hash_pos >= 1)
    ident, id_ok = parse_hex(tok, frame_index, 0, hash_pos)
    ident = ident.astype(np.int64)
    ok &= id_ok
    extended = hash_pos > 3
    fd = tok.char(frame_index, hash_pos + 1) == ord("#")
    _, flags_ok = parse_hex(tok, frame_index, hash_pos + 2, np.ones(len(lines), dtype=np.int64))
    ok &= ~fd | flags_ok
    data_at = np.where(fd, hash_pos + 3, hash_pos + 1)
    size = tok.length[frame_index]
    lead = tok.char(frame_index, data_at)
    remote = ~fd & ((lead == ord("R")) | (lead == ord("r")))
    under_pos, has_under = split_tokens(tok, frame_index, ord("_"))
    data_end = np.where(has_under, under_pos, size)
    hex_chars = np.maximum(data_end - data_at, 0)
    ok &= remote | (hex_chars % 2 == 0)
    n_bytes = np.where(remote, 0, hex_chars // 2)
    ok &= n_bytes <= 64
    raw_dlc, raw_ok = parse_hex(tok, frame_index, under_pos + 1, size - under_pos - 1)
    remote_dlc = np.zeros(len(lines), dtype=np.int64)
    remote_dlc_ok = np.zeros(len(lines), dtype=bool)
    if remote.any():  # only remote frames carry a decimal DLC after the R
        r = np.flatnonzero(remote)
        remote_dlc[r], remote_dlc_ok[r] = parse_decimal_slice(
            tok, frame_index[r], data_at[r] + 1, size[r] - data_at[r] - 1
        )
    dlc = np.where(fd, length_to_dlc(n_bytes), n_bytes).astype(np.int64)
    dlc = np.where(has_under & raw_ok, raw_dlc.astype(np.int64), dlc)
    ok &= ~has_under | (raw_ok & (n_bytes == 8) & ~fd)
    dlc = np.where(remote, np.where(size - data_at - 1 > 0, remote_dlc, 0), dlc)
    ok &= ~remote | (size - data_at - 1 == 0) | remote_dlc_ok
    error = extended & ((ident & _ERROR_FLAG) != 0)
    good = lines[ok]
    data, data_ok = parse_hex_string(tok, frame_index[ok], data_at[ok], n_bytes[ok])
    if not data_ok.all():
        ok[np.flatnonzero(ok)[~data_ok]] = False
        good = lines[ok]
        data, _ = parse_hex_string(tok, frame_index[ok], data_at[ok], n_bytes[ok])
    bus = _interface_numbers(tok, iface_index[ok]) if ok.any() else np.zeros(0, dtype=np.int64)
    return (
        Frames(
            line=good,
            time_ns=stamp[ok],
            bus=bus,
            arbitration_id=ident[ok] & 0x1FFFFFFF,
            is_extended=extended[ok] & ~error[ok],
            is_remote=remote[ok],
            is_error=error[ok],
            is_fd=fd[ok],
            dlc=dlc[ok],
            data_length=n_bytes[ok],
            data=data,
            bad_records=_candump_records(tok, lines[~ok]),
        ),
        lines[~ok],
    )


def _line_spans(tok: Tokens, lines: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Byte offsets in ``tok.buf`` of the first and past the last token of each (non-empty) line."""
    first = tok.line_first[lines]
    last = first + tok.line_count[lines] - 1
    return tok.start[first], tok.start[last] + tok.length[last]


def _candump_records(tok: Tokens, lines: np.ndarray) -> int:
    """The frames unparseable candump lines hold: per line its ``id#data`` tokens (a ``#`` in a token
    not opening with ``(``), at least one when the line opens like a record (``(`` and a digit), so
    that two lines run into one count two and the tail of a split line none."""
    if not len(lines):
        return 0
    owner, rank = expand_ranks(np.arange(len(lines)), np.zeros(len(lines)), tok.line_count[lines])
    index, _ = tok.at(lines[owner], rank)
    _, has_hash = split_tokens(tok, index, ord("#"))
    frame_token = has_hash & (tok.char(index, 0) != ord("("))
    frames = np.bincount(owner[frame_token], minlength=len(lines))
    start, _ = tok.at(lines, 0)
    opens = (
        (tok.char(start, 0) == ord("(")) & (tok.char(start, 1) >= ord("0")) & (tok.char(start, 1) <= ord("9"))
    )
    return int(np.maximum(frames, opens).sum())


def _separated_records(tok: Tokens, lines: np.ndarray, separator: int, per_record: int) -> int:
    """The rows unparseable CSV lines hold: their ``separator`` bytes over the ``per_record`` of the
    header line, at least one a line (two rows run into one count two)."""
    if not len(lines):
        return 0
    hits = np.flatnonzero(tok.buf == separator)
    start, end = _line_spans(tok, lines)
    count = np.searchsorted(hits, end) - np.searchsorted(hits, start)
    return int(np.maximum(np.rint(count / max(per_record, 1)), 1).sum())


def parse_decimal_slice(
    tok: Tokens, index: np.ndarray, skip: np.ndarray, length: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Decimal integer of ``length`` bytes of each token from byte ``skip``, and validity."""
    return parse_fixed_point(tok, index, 0, skip, np.maximum(length, 0), allow_point=False)


def read_candump(
    path: Path, notify: Notify, reader: str = "candump", progress: Progress | None = None
) -> Iterator[pa.Table]:
    """The frames of a ``candump -L`` log as ``can_raw`` tables (Unix epoch times), in line order
    (``progress``: bytes parsed)."""
    yield from _drive(path, notify, reader, _candump_block, 0, progress=progress)


# --- CSV ---------------------------------------------------------------------------------------

CSS_HEADER = "TimestampEpoch;BusChannel;ID;IDE;DLC;DataLength;Dir;EDL;BRS;DataBytes"
SAVVYCAN_PREFIX = "Time Stamp,ID,Extended,Dir,Bus,LEN"
PYTHON_CAN_HEADER = "timestamp,arbitration_id,extended,remote,error,dlc,data"
PEAK_COLUMNS_PREFIX = "Number Time (ms) Bus Direction Type ID"
_PEAK_LAYOUT_COLUMNS = ["N", "O", "B", "d", "T", "I", "R", "L", "D"]


@dataclass(frozen=True)
class CsvDialect:
    """Which CAN-frame CSV a file is: ``kind`` in css / savvycan / peak / python-can, and the
    1-based line number of its column header."""

    kind: str
    header_line: int
    start_ns: int | None = None


def sniff_csv(head: str) -> CsvDialect | None:
    """The CAN-frame CSV dialect from the first KB of text, None for any other CSV."""
    start_ns = None
    for number, raw in enumerate(head.splitlines()[:64], start=1):
        line = raw.strip().lstrip("\ufeff")
        if line.startswith("$STARTTIME="):
            start_ns = ole_days_ns(line.partition("=")[2])
        if line == CSS_HEADER:
            return CsvDialect("css", number)
        if line.startswith(SAVVYCAN_PREFIX):
            return CsvDialect("savvycan", number)
        if line == PYTHON_CAN_HEADER:
            return CsvDialect("python-can", number)
        if line.startswith(PEAK_COLUMNS_PREFIX):
            return CsvDialect("peak", number, start_ns)
    return None


def _truthy(tok: Tokens, index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``1``/``true`` -> True, ``0``/``false`` -> False, and validity."""
    yes = tok.equals(index, b"1") | tok.equals(index, b"true", True)
    no = tok.equals(index, b"0") | tok.equals(index, b"false", True)
    return yes, yes | no


def _css_block(tok: Tokens, per_record: int = CSS_HEADER.count(";")) -> tuple[Frames, np.ndarray]:
    lines = np.arange(tok.n_lines)
    lines = lines[tok.line_count > 0]
    stamp, ok = parse_fixed_point(tok, tok.at(lines, 0)[0], 9)
    bus, bus_ok = parse_decimal(tok, tok.at(lines, 1)[0])
    ident, id_ok = parse_hex(tok, tok.at(lines, 2)[0])
    extended, ext_ok = _truthy(tok, tok.at(lines, 3)[0])
    dlc, dlc_ok = parse_decimal(tok, tok.at(lines, 4)[0])
    length, length_ok = parse_decimal(tok, tok.at(lines, 5)[0])
    fd, fd_ok = _truthy(tok, tok.at(lines, 7)[0])
    data_index, has_data = tok.at(lines, 9)
    hex_chars = np.where(has_data, tok.length[data_index], 0)
    ok &= bus_ok & id_ok & ext_ok & dlc_ok & length_ok & fd_ok & (dlc <= 15) & (length <= 64)
    ok &= (hex_chars == 2 * length) & (tok.line_count[lines] <= 10)
    data, data_ok = parse_hex_string(tok, data_index[ok], np.zeros(int(ok.sum()), dtype=np.int64), length[ok])
    ok[np.flatnonzero(ok)[~data_ok]] = False
    data, _ = parse_hex_string(tok, data_index[ok], np.zeros(int(ok.sum()), dtype=np.int64), length[ok])
    n = int(ok.sum())
    return (
        Frames(
            line=lines[ok],
            time_ns=stamp[ok],
            bus=bus[ok],
            arbitration_id=ident[ok].astype(np.int64),
            is_extended=extended[ok],
            is_remote=np.zeros(n, dtype=bool),
            is_error=np.zeros(n, dtype=bool),
            is_fd=fd[ok],
            dlc=dlc[ok],
            data_length=length[ok],
            data=data,
            bad_records=_separated_records(tok, lines[~ok], ord(";"), per_record),
        ),
        lines[~ok],
    )


def _savvycan_block(tok: Tokens, per_record: int) -> tuple[Frames, np.ndarray]:
    """SavvyCAN rows: 6 fields then LEN data bytes (a row of more fields than 6 and 8 is two run
    into one); ``per_record``: the commas of the header line."""
    lines = np.arange(tok.n_lines)
    lines = lines[tok.line_count > 0]
    stamp, ok = parse_fixed_point(tok, tok.at(lines, 0)[0], 3)
    ident, id_ok = parse_hex(tok, tok.at(lines, 1)[0])
    extended, ext_ok = _truthy(tok, tok.at(lines, 2)[0])
    bus, bus_ok = parse_decimal(tok, tok.at(lines, 4)[0])
    length, length_ok = parse_decimal(tok, tok.at(lines, 5)[0])
    run = byte_run_length(tok, lines, np.full(len(lines), 6))
    ok &= id_ok & ext_ok & bus_ok & length_ok & (length <= 64) & (run >= length)
    ok &= tok.line_count[lines] <= 6 + np.maximum(length, 8)
    good = lines[ok]
    return (
        Frames(
            line=good,
            time_ns=stamp[ok],
            bus=bus[ok],
            arbitration_id=ident[ok].astype(np.int64),
            is_extended=extended[ok],
            is_remote=np.zeros(len(good), dtype=bool),
            is_error=np.zeros(len(good), dtype=bool),
            is_fd=length[ok] > 8,
            dlc=np.where(length[ok] > 8, length_to_dlc(length[ok]), length[ok]),
            data_length=length[ok],
            data=_bytes_at(tok, good, np.full(len(good), 6), length[ok]),
            bad_records=_separated_records(tok, lines[~ok], ord(","), per_record),
        ),
        lines[~ok],
    )


_B64 = np.full(256, -1, dtype=np.int64)
_B64[np.frombuffer(b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/", dtype=np.uint8)] = (
    np.arange(64)
)
_B64[ord("=")] = 0


def _base64(tok: Tokens, index: np.ndarray, present: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Decode each token as padded base64: (concatenated bytes, bytes per token, validity)."""
    chars = np.where(present, tok.length[index], 0)
    ok = chars % 4 == 0
    chars = np.where(ok, chars, 0)
    owner = np.repeat(np.arange(len(index)), chars)
    first = np.cumsum(chars) - chars
    pos = tok.start[index][owner] + np.arange(int(chars.sum()), dtype=np.int64) - first[owner]
    raw = tok.buf[pos]
    six = _B64[raw]
    bad = six < 0
    ok[owner[bad]] = False
    quads = np.maximum(six, 0).reshape(-1, 4)
    word = (quads[:, 0] << 18) | (quads[:, 1] << 12) | (quads[:, 2] << 6) | quads[:, 3]
    triples = np.stack([(word >> 16) & 255, (word >> 8) & 255, word & 255], axis=1).astype(np.uint8)
    pad = (raw == ord("=")).reshape(-1, 4)
    keep = np.stack([np.ones(len(pad), dtype=bool), ~pad[:, 2], ~pad[:, 3]], axis=1)
    n_bytes = np.zeros(len(index), dtype=np.int64)
    quad_owner = owner[::4] if len(owner) else owner
    np.add.at(n_bytes, quad_owner, keep.sum(axis=1))
    return triples[keep], n_bytes, ok


def _python_can_block(
    tok: Tokens, per_record: int = PYTHON_CAN_HEADER.count(",")
) -> tuple[Frames, np.ndarray]:
    lines = np.arange(tok.n_lines)
    lines = lines[tok.line_count > 0]
    stamp, ok = parse_fixed_point(tok, tok.at(lines, 0)[0], 9)
    id_index, _ = tok.at(lines, 1)
    has_prefix = (tok.char(id_index, 0) == ord("0")) & ((tok.char(id_index, 1) | 32) == ord("x"))
    ident, id_ok = parse_hex(tok, id_index, np.where(has_prefix, 2, 0))
    extended, ext_ok = _truthy(tok, tok.at(lines, 2)[0])
    remote, remote_ok = _truthy(tok, tok.at(lines, 3)[0])
    error, error_ok = _truthy(tok, tok.at(lines, 4)[0])
    dlc, dlc_ok = parse_decimal(tok, tok.at(lines, 5)[0])
    data_index, has_data = tok.at(lines, 6)
    ok &= id_ok & ext_ok & remote_ok & error_ok & dlc_ok & (tok.line_count[lines] <= 7)
    _, _, data_ok = _base64(tok, data_index, has_data)
    ok &= data_ok
    data, n_bytes, _ = _base64(tok, data_index[ok], has_data[ok])
    fd = n_bytes > 8
    return (
        Frames(
            line=lines[ok],
            time_ns=stamp[ok],
            bus=np.zeros(int(ok.sum()), dtype=np.int64),
            arbitration_id=ident[ok].astype(np.int64),
            is_extended=extended[ok],
            is_remote=remote[ok],
            is_error=error[ok],
            is_fd=fd,
            dlc=np.where(fd, length_to_dlc(dlc[ok]), dlc[ok]),
            data_length=n_bytes,
            data=data,
            bad_records=_separated_records(tok, lines[~ok], ord(","), per_record),
        ),
        lines[~ok],
    )


def _head(path: Path, size: int = 8192) -> str:
    with path.open("rb") as fh:
        return fh.read(size).decode("latin-1")


def read_can_csv(
    path: Path, notify: Notify, reader: str = "can_csv", progress: Progress | None = None
) -> Iterator[pa.Table]:
    """The frames of a CAN-frame CSV (see the module docstring for the dialects), in line order
    (``progress``: bytes parsed)."""
    dialect = sniff_csv(_head(path))
    if dialect is None:
        raise UnsupportedFile(path, reader, "no known CAN-frame CSV header in the first lines")
    body = dialect.header_line + 1
    if dialect.kind == "css":
        parse, origin, separators = _css_block, 0, b";"
    elif dialect.kind == "savvycan":
        header = _head(path).splitlines()[dialect.header_line - 1]
        parse = functools.partial(_savvycan_block, per_record=header.count(","))
        origin, separators = _savvycan_origin(path, body), b","
    elif dialect.kind == "python-can":
        parse, origin, separators = _python_can_block, _python_can_origin(path, body), b","
    else:
        layout = columns_layout(_PEAK_LAYOUT_COLUMNS, "2.1", dialect.start_ns)
        parse, origin, separators = _trc_parser(layout), layout.start_ns, b",;"
    unit = "records" if dialect.kind == "peak" else "frames"
    yield from _drive(path, notify, reader, parse, origin, separators, body, progress, unit)


def _first_value(path: Path, line: int, separator: str) -> float | None:
    """The first field of the 1-based ``line`` as a number (None if it is not one)."""
    for number, text in enumerate(_head(path, 1 << 16).splitlines(), start=1):
        if number == line:
            try:
                return float(text.split(separator)[0])
            except ValueError:
                return None
    return None


def _savvycan_origin(path: Path, body: int) -> int | None:
    """SavvyCAN times are Unix µs when they are that large, otherwise relative."""
    first = _first_value(path, body, ",")
    return 0 if first is not None and first > 1e14 else None


def _python_can_origin(path: Path, body: int) -> int | None:
    """python-can CSV times are Unix s when they look like it (after 1990), otherwise relative."""
    first = _first_value(path, body, ",")
    return 0 if first is not None and first > 631_152_000 else None
