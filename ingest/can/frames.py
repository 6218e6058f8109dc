"""CAN frame tables from numpy arrays, rechunking, and the vectorised tokenizer of text logs.

Every CAN log parser ends in :func:`frames_table`: one numpy array per ``can_raw`` column plus the
concatenated payload bytes and their per-frame lengths. The text parsers (ASC, TRC, candump, CSV)
split a block of lines into whitespace-separated tokens with :func:`tokenize` and convert whole
columns of tokens at once (:func:`parse_hex`, :func:`parse_fixed_point`, :func:`parse_bytes`), so no
Python code runs per line.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
import pyarrow as pa

from ingest.model import (
    CAN_RAW_SCHEMA,
    SOURCE_CHANNEL_KEY,
    TIME_COLUMN,
    TIME_REFERENCE_KEY,
    TIME_RELATIVE,
    TIME_UNIX,
    UNIT_KEY,
    Loss,
)

#: Payload length in bytes of each CAN FD DLC code 0..15.
FD_DLC_LENGTH = np.array([0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64], dtype=np.int64)

_WIDTH_PAD = 64  # zero bytes appended to a text block so that fixed-width gathers stay inside it

#: ``progress(done, total)``: how far a parser is in its file (``ingest.model.ReadContext.report_progress``).
Progress = Callable[[float, float], None]


class Notify(Protocol):
    """How a parser tells the reader about its file: ``notify(message)`` informs, ``notify(message, loss)``
    says what of the file it could not read, counted (``ingest.model.Notice.loss``)."""

    def __call__(self, message: str, loss: Loss | None = None) -> None: ...


def _schema(time_reference: bytes) -> pa.Schema:
    fields = [
        f.with_metadata(
            {UNIT_KEY: (f.metadata or {}).get(UNIT_KEY, b""), SOURCE_CHANNEL_KEY: f.name.encode()}
        )
        for f in CAN_RAW_SCHEMA
    ]
    return pa.schema(fields, metadata={TIME_REFERENCE_KEY: time_reference})


RAW_SCHEMA_UNIX = _schema(TIME_UNIX)
RAW_SCHEMA_RELATIVE = _schema(TIME_RELATIVE)


def raw_schema(absolute: bool) -> pa.Schema:
    """The ``can_raw`` schema with ``time_reference`` = ``unix`` or ``relative``."""
    return RAW_SCHEMA_UNIX if absolute else RAW_SCHEMA_RELATIVE


def dlc_to_length(dlc: np.ndarray) -> np.ndarray:
    """Payload bytes of each DLC code (CAN FD table; codes above 15 count as 64), int64."""
    return FD_DLC_LENGTH[np.minimum(np.asarray(dlc, dtype=np.int64), 15)]


def length_to_dlc(length: np.ndarray) -> np.ndarray:
    """Smallest DLC code whose CAN FD payload holds ``length`` bytes (0..15), uint8."""
    return np.searchsorted(FD_DLC_LENGTH, np.minimum(np.asarray(length, dtype=np.int64), 64)).astype(np.uint8)


def frames_table(
    *,
    time_ns: np.ndarray,
    bus: np.ndarray,
    arbitration_id: np.ndarray,
    is_extended: np.ndarray,
    is_remote: np.ndarray,
    is_error: np.ndarray,
    is_fd: np.ndarray,
    dlc: np.ndarray,
    data_length: np.ndarray,
    data: np.ndarray,
    absolute: bool,
) -> pa.Table:
    """A ``can_raw`` table (``ingest.model.CAN_RAW_SCHEMA`` plus field/schema metadata).

    Args:
        time_ns: frame times, ns (Unix epoch when ``absolute``, else since the log's start).
        bus: channel number as written in the file.
        arbitration_id: identifier without flag bits.
        is_extended, is_remote, is_error, is_fd: frame flags.
        dlc: the DLC field as logged (CAN FD: the code 0..15).
        data_length: payload bytes of each frame; ``data`` holds them concatenated in frame order.
        absolute: whether ``time_ns`` is Unix epoch time.
    """
    n = len(time_ns)
    offsets = np.zeros(n + 1, dtype=np.int32)
    np.cumsum(data_length, out=offsets[1:])
    payload = pa.Array.from_buffers(
        pa.binary(),
        n,
        [None, pa.py_buffer(offsets), pa.py_buffer(np.ascontiguousarray(data, dtype=np.uint8))],
    )
    columns = [
        pa.array(np.asarray(time_ns, dtype=np.int64)),
        pa.array(np.asarray(bus, dtype=np.int32)),
        pa.array(np.asarray(arbitration_id, dtype=np.uint32)),
        pa.array(np.asarray(is_extended, dtype=bool)),
        pa.array(np.asarray(is_remote, dtype=bool)),
        pa.array(np.asarray(is_error, dtype=bool)),
        pa.array(np.asarray(is_fd, dtype=bool)),
        pa.array(np.asarray(dlc, dtype=np.uint8)),
        payload,
    ]
    return pa.Table.from_arrays(columns, schema=raw_schema(absolute))


def gather_ranges(buf: np.ndarray, starts: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """``buf[starts[i] : starts[i] + lengths[i]]`` of every i, concatenated (uint8)."""
    lengths = np.asarray(lengths, dtype=np.int64)
    total = int(lengths.sum())
    if total == 0:
        return np.zeros(0, dtype=np.uint8)
    ends = np.cumsum(lengths)
    index = np.arange(total, dtype=np.int64) + np.repeat(
        np.asarray(starts, dtype=np.int64) - (ends - lengths), lengths
    )
    return buf[index]


def shift_time(table: pa.Table, origin_ns: int) -> pa.Table:
    """``table`` with ``origin_ns`` subtracted from its ``time_ns``."""
    if origin_ns == 0:
        return table
    shifted = pa.array(table.column(TIME_COLUMN).to_numpy() - np.int64(origin_ns))
    return table.set_column(0, table.schema.field(0), shifted)


def rechunk(tables: Iterable[pa.Table], rows: int) -> Iterator[pa.Table]:
    """The rows of ``tables`` in order, as single-chunk tables of exactly ``rows`` rows (the last fewer)."""
    pending: list[pa.Table] = []
    count = 0
    for table in tables:
        if table.num_rows == 0:
            continue
        pending.append(table)
        count += table.num_rows
        while count >= rows:
            merged = pa.concat_tables(pending)
            yield merged.slice(0, rows).combine_chunks()
            rest = merged.slice(rows)
            pending = [rest] if rest.num_rows else []
            count = rest.num_rows
    if count:
        yield pa.concat_tables(pending).combine_chunks()


def first_time_ns(tables: list[pa.Table]) -> int:
    """The earliest ``time_ns`` of the tables (0 when they are empty)."""
    mins = [int(np.min(t.column(TIME_COLUMN).to_numpy())) for t in tables if t.num_rows]
    return min(mins) if mins else 0


# --- text blocks -------------------------------------------------------------------------------


def iter_line_blocks(
    path: Path, block_bytes: int = 8 << 20, progress: Progress | None = None
) -> Iterator[tuple[bytes, int, int]]:
    """The file in blocks of whole lines: ``(block, first line number (1-based), byte offset)``.

    Every block but the last ends with a newline; the last holds the rest of the file. ``progress``
    is told the bytes handled of the file size once the caller is done with each block (so at most
    once per ``block_bytes``), and ``(size, size)`` at the end.
    """
    line_no = 1
    offset = 0
    tail = b""
    with path.open("rb") as fh:
        size = os.fstat(fh.fileno()).st_size
        while True:
            piece = fh.read(block_bytes)
            if not piece:
                break
            data = tail + piece
            cut = data.rfind(b"\n") + 1
            if cut == 0:
                tail = data
                continue
            block, tail = data[:cut], data[cut:]
            yield block, line_no, offset
            line_no += block.count(b"\n")
            offset += len(block)
            if progress is not None:
                progress(offset, size)
    if tail:
        yield tail, line_no, offset
    if progress is not None:
        progress(size, size)


_SPACE = np.zeros(256, dtype=bool)
_SPACE[[9, 10, 11, 12, 13, 32]] = True

_HEX = np.full(256, -1, dtype=np.int64)
_HEX[np.frombuffer(b"0123456789", dtype=np.uint8)] = np.arange(10)
_HEX[np.frombuffer(b"abcdef", dtype=np.uint8)] = np.arange(10, 16)
_HEX[np.frombuffer(b"ABCDEF", dtype=np.uint8)] = np.arange(10, 16)

_LOWER = np.arange(256, dtype=np.uint8)
_LOWER[65:91] += 32


@dataclass(frozen=True)
class Tokens:
    """The tokens of a block of text lines.

    Attributes:
        buf: the block as uint8, zero-padded at the end.
        start: byte offset of each token in ``buf``.
        length: bytes of each token.
        line_first: index of the first token of each line (of the next line's first when empty).
        line_count: tokens of each line.
    """

    buf: np.ndarray
    start: np.ndarray
    length: np.ndarray
    line_first: np.ndarray
    line_count: np.ndarray

    @property
    def n_lines(self) -> int:
        return len(self.line_first)

    def at(self, lines: np.ndarray, rank: np.ndarray | int) -> tuple[np.ndarray, np.ndarray]:
        """Token index of token ``rank`` (0-based) of each line in ``lines``, and whether it exists."""
        rank = np.asarray(rank, dtype=np.int64)
        ok = (rank >= 0) & (rank < self.line_count[lines])
        index = np.where(ok, self.line_first[lines] + rank, 0)
        return index, ok

    def equals(self, index: np.ndarray, word: bytes, ignore_case: bool = False) -> np.ndarray:
        """Whether each token in ``index`` is exactly ``word``."""
        result = self.length[index] == len(word)
        starts = self.start[index]
        for j, char in enumerate(word):
            got = self.buf[starts + j]
            if ignore_case:
                got = _LOWER[got]
                char = int(_LOWER[char])
            result &= got == char
        return result

    def char(self, index: np.ndarray, position: np.ndarray | int) -> np.ndarray:
        """Byte ``position`` of each token (0 beyond its end)."""
        position = np.asarray(position, dtype=np.int64)
        inside = position < self.length[index]
        return np.where(inside, self.buf[self.start[index] + np.where(inside, position, 0)], 0)


def tokenize(block: bytes, separators: bytes = b"") -> Tokens:
    """Split ``block`` into tokens at whitespace (and at any byte of ``separators``)."""
    raw = np.frombuffer(block, dtype=np.uint8)
    buf = np.concatenate([raw, np.zeros(_WIDTH_PAD, dtype=np.uint8)])
    space = _SPACE
    if separators:
        space = space.copy()
        space[np.frombuffer(separators, dtype=np.uint8)] = True
    inside = ~space[raw]
    edges = np.diff(np.concatenate(([0], inside.view(np.int8), [0])))
    start = np.flatnonzero(edges == 1)
    length = np.flatnonzero(edges == -1) - start
    newlines = np.flatnonzero(raw == 10)
    n_lines = len(newlines) + (1 if len(raw) and raw[-1] != 10 else 0)
    token_line = np.searchsorted(newlines, start)
    line_first = np.searchsorted(token_line, np.arange(n_lines))
    line_count = np.diff(np.concatenate((line_first, [len(start)])))
    return Tokens(buf, start, length, line_first, line_count)


def split_tokens(tokens: Tokens, index: np.ndarray, at_byte: int) -> tuple[np.ndarray, np.ndarray]:
    """Position of the first ``at_byte`` within each token (its length when absent), and presence.

    Searches the sorted positions of ``at_byte`` in the block, so the cost does not grow with the
    longest token (a 64-byte CAN FD frame is a 130-character token).
    """
    hits = np.flatnonzero(tokens.buf == at_byte)
    starts = tokens.start[index]
    length = tokens.length[index]
    after = np.searchsorted(hits, starts)
    first = hits[np.minimum(after, len(hits) - 1)] if len(hits) else np.zeros(len(index), dtype=np.int64)
    found = (after < len(hits)) & (first < starts + length)
    return np.where(found, first - starts, length), found


def parse_hex(
    tokens: Tokens, index: np.ndarray, skip: np.ndarray | int = 0, length: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Hexadecimal value of each token (from byte ``skip``, ``length`` bytes) and validity (1-16 digits)."""
    skip = np.broadcast_to(np.asarray(skip, dtype=np.int64), index.shape)
    n = tokens.length[index] - skip if length is None else np.asarray(length, dtype=np.int64)
    value = np.zeros(len(index), dtype=np.uint64)
    ok = (n >= 1) & (n <= 16)
    starts = tokens.start[index] + skip
    width = int(n.max()) if len(index) else 0
    for j in range(min(width, 16)):
        use = j < n
        nib = _HEX[tokens.buf[starts + j]]
        ok &= ~use | (nib >= 0)
        value = np.where(use, (value << np.uint64(4)) | np.maximum(nib, 0).astype(np.uint64), value)
    return value, ok


def parse_decimal(tokens: Tokens, index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unsigned decimal integer of each token (1-18 digits) and validity."""
    return parse_fixed_point(tokens, index, 0, allow_point=False)


def parse_fixed_point(
    tokens: Tokens,
    index: np.ndarray,
    exponent: int,
    skip: np.ndarray | int = 0,
    length: np.ndarray | None = None,
    allow_point: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Each token's unsigned decimal number times ``10**exponent``, as int64, and validity.

    ``"12.3456789"`` with ``exponent=9`` (seconds -> ns) gives 12345678900; fraction digits beyond
    ``exponent`` are truncated. Only digits and at most one point are accepted.
    """
    skip = np.broadcast_to(np.asarray(skip, dtype=np.int64), index.shape)
    n = tokens.length[index] - skip if length is None else np.asarray(length, dtype=np.int64)
    starts = tokens.start[index] + skip
    whole = np.zeros(len(index), dtype=np.int64)
    frac = np.zeros(len(index), dtype=np.int64)
    frac_digits = np.zeros(len(index), dtype=np.int64)
    int_digits = np.zeros(len(index), dtype=np.int64)
    seen_point = np.zeros(len(index), dtype=bool)
    ok = n >= 1
    width = int(n.max()) if len(index) else 0
    last = len(tokens.buf) - 1  # a short token near the end of the block is read past its end (unused)
    for j in range(width):
        use = j < n
        c = tokens.buf[np.minimum(starts + j, last)].astype(np.int64)
        point = use & (c == 46)
        digit = use & (c >= 48) & (c <= 57)
        ok &= ~use | digit | (point & ~seen_point & allow_point)
        d = c - 48
        take_int = digit & ~seen_point
        whole = np.where(take_int, whole * 10 + d, whole)
        int_digits += take_int
        take_frac = digit & seen_point & (frac_digits < exponent)
        frac = np.where(take_frac, frac * 10 + d, frac)
        frac_digits += take_frac
        seen_point |= point
    ok &= (int_digits + exponent <= 18) | (
        (int_digits + exponent == 19) & (whole < 9_000_000_000 // 10 ** max(exponent - 9, 0))
    )
    scale = 10 ** np.clip(exponent - frac_digits, 0, 18)
    return whole * 10**exponent + frac * scale, ok


def parse_bytes(tokens: Tokens, index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Byte value of each two-digit hexadecimal token, and validity."""
    hi = _HEX[tokens.buf[tokens.start[index]]]
    lo = _HEX[tokens.buf[tokens.start[index] + 1]]
    ok = (tokens.length[index] == 2) & (hi >= 0) & (lo >= 0)
    return (np.maximum(hi, 0) * 16 + np.maximum(lo, 0)).astype(np.uint8), ok


def parse_hex_string(
    tokens: Tokens, index: np.ndarray, skip: np.ndarray, n_bytes: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The bytes of hex strings inside tokens (``n_bytes`` pairs from byte ``skip``), concatenated,
    and per-token validity."""
    n_bytes = np.asarray(n_bytes, dtype=np.int64)
    total = int(n_bytes.sum())
    owner = np.repeat(np.arange(len(index)), n_bytes)
    first = np.cumsum(n_bytes) - n_bytes
    k = np.arange(total, dtype=np.int64) - first[owner]
    pos = tokens.start[index][owner] + skip[owner] + 2 * k
    hi = _HEX[tokens.buf[pos]]
    lo = _HEX[tokens.buf[pos + 1]]
    bad = (hi < 0) | (lo < 0)
    ok = np.ones(len(index), dtype=bool)
    ok[owner[bad]] = False
    return (np.maximum(hi, 0) * 16 + np.maximum(lo, 0)).astype(np.uint8), ok


def expand_ranks(
    lines: np.ndarray, first_rank: np.ndarray, counts: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """For each line, ``counts`` consecutive ranks from ``first_rank``: (line of each, rank of each)."""
    counts = np.asarray(counts, dtype=np.int64)
    total = int(counts.sum())
    owner = np.repeat(np.arange(len(lines)), counts)
    first = np.cumsum(counts) - counts
    rank = np.asarray(first_rank, dtype=np.int64)[owner] + np.arange(total, dtype=np.int64) - first[owner]
    return np.asarray(lines)[owner], rank


def byte_run_length(tokens: Tokens, lines: np.ndarray, first_rank: np.ndarray, limit: int = 64) -> np.ndarray:
    """How many consecutive two-digit hex tokens each line has from ``first_rank`` (at most ``limit``)."""
    run = np.zeros(len(lines), dtype=np.int64)
    active = np.arange(len(lines))
    first_rank = np.broadcast_to(np.asarray(first_rank, dtype=np.int64), (len(lines),))
    for k in range(limit):
        index, exists = tokens.at(lines[active], first_rank[active] + k)
        _, ok = parse_bytes(tokens, index)
        active = active[exists & ok]
        if not len(active):
            break
        run[active] += 1
    return run


def line_numbers(first_line: int, lines: np.ndarray) -> list[int]:
    """File line numbers (1-based) of block line indices."""
    return (np.asarray(lines, dtype=np.int64) + first_line).tolist()


def describe_lines(numbers: list[int], limit: int = 20) -> str:
    """``"3, 17, 18"`` (with ``" ..."`` when there are more than ``limit``)."""
    shown = ", ".join(str(n) for n in numbers[:limit])
    return shown + (" ..." if len(numbers) > limit else "")
