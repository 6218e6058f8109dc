"""Vector ASC (ASCII log) -> ``can_raw`` tables, vectorised over blocks of lines.

Lines handled (``<t>`` = seconds, ``<ch>`` = channel number as written):

- classic: ``<t> <ch> <id>[x] Rx|Tx d <dlc> <bytes...> [Length = ...]`` and remote ``... r [<dlc>]``;
- CAN FD: ``<t> CANFD <ch> Rx|Tx <id>[x] [<name>] <brs> <esi> <dlc> <len> <bytes...> <duration>
  <bits> <flags> ...``; ``is_fd`` = flags bit 12 (EDL) or more than 8 bytes, remote = flags bit 4 or
  no bytes with a non-zero DLC;
- error frames: ``<t> <ch> ErrorFrame ...`` and ``<t> CANFD <ch> Rx|Tx ErrorFrame ...``;
- header lines (``date``, ``base hex|dec timestamps absolute|relative``, ``internal events logged``),
  ``//`` comments, ``Begin/End Triggerblock`` and other timestamped events (statistics, chip status,
  J1939 transport lines, ``Start of measurement``), which are not frames and are passed over.

A classic line's DLC is read in the file's base; two-digit DLCs 10..15 written in decimal in a hex
file (some converters do) are recognised because 0x10.. is no DLC. A classic line may carry more
than 8 bytes (CAN FD frames written as classic lines): the frame keeps every byte the DLC allows
and is flagged ``is_fd``. Times: the first ``Begin Triggerblock`` date, which marks the measurement
start the line times count from (python-can writes the time of writing into ``date``), else the
``date`` line, read as local time like CANoe and python-can do, plus the line time (cumulated when
the header says ``timestamps relative``) gives Unix ns; without a date, ns since the earliest frame.

Losses, in frames: a frame line that does not parse (or that hides a second frame line after a
damaged line break) is one frame lost, counted against the frames read; a file that ends inside its
trigger block (``Begin Triggerblock`` without ``End TriggerBlock``) was cut off, and how many frames
followed is unknown (``expected`` None). Damaged lines that are no frame lines only inform.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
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
    gather_ranges,
    iter_line_blocks,
    line_numbers,
    parse_bytes,
    parse_decimal,
    parse_fixed_point,
    parse_hex,
    shift_time,
    tokenize,
)
from ingest.errors import CorruptRecord
from ingest.model import Loss

_MONTHS = {
    "jan": 1, "feb": 2, "mar": 3, "mär": 3, "mrz": 3, "apr": 4, "may": 5, "mai": 5, "jun": 6,
    "jul": 7, "aug": 8, "sep": 9, "oct": 10, "okt": 10, "nov": 11, "dec": 12, "dez": 12,
}  # fmt: skip
_HEADER_WORDS = (b"date", b"base", b"internal", b"no", b"begin", b"end", b"//")
_EDL = 0x1000
_HEX_LUT = np.full(256, -1, dtype=np.int8)
_HEX_LUT[np.frombuffer(b"0123456789abcdefABCDEF", dtype=np.uint8)] = [*range(16), *range(10, 16)]
_REMOTE = 0x10


def parse_asc_date(text: str) -> int | None:
    """``"Sam Sep 30 15:06:13.191 2017"`` / ``"Tue May 27 04:09:35.000 pm 2014"`` -> Unix ns (local time).

    The weekday and month may be English or German abbreviations; None when the text is no date.
    """
    words = text.split()
    if len(words) < 4:
        return None
    if words[0][:3].lower() not in _MONTHS:
        words = words[1:]
    try:
        month = _MONTHS[words[0][:3].lower()]
        day = int(words[1])
        clock = words[2].split(":")
        hour, minute = int(clock[0]), int(clock[1])
        second_text, _, frac_text = clock[2].partition(".")
        second = int(second_text)
        rest = [w.lower() for w in words[3:]]
        if rest and rest[0] in ("am", "pm"):
            hour = hour % 12 + (12 if rest[0] == "pm" else 0)
            rest = rest[1:]
        year = int(rest[0])
        frac_ns = int((frac_text + "000000000")[:9]) if frac_text else 0
        whole = dt.datetime(year, month, day, hour, minute, second)
    except (KeyError, IndexError, ValueError):
        return None
    return int(whole.timestamp()) * 1_000_000_000 + frac_ns


@dataclass
class AscHeader:
    """The header lines of an ASC file.

    Attributes:
        start_ns: the first ``Begin Triggerblock`` date (else the ``date`` line), Unix ns; None if absent.
        hex_base: ids and bytes in hexadecimal (``base hex``) rather than decimal.
        relative: line times are deltas to the previous event (``timestamps relative``).
    """

    start_ns: int | None = None
    hex_base: bool = True
    relative: bool = False


def read_asc_header(path: Path, limit: int = 1 << 16) -> AscHeader:
    """The header fields from the first ``limit`` bytes of the file."""
    with path.open("rb") as fh:
        text = fh.read(limit).decode("latin-1")
    header = AscHeader()
    trigger = None
    for line in text.splitlines():
        words = line.split()
        if not words:
            continue
        key = words[0].lower()
        if key == "date" and header.start_ns is None:
            header.start_ns = parse_asc_date(" ".join(words[1:]))
        elif key == "base" and len(words) >= 2:
            header.hex_base = words[1].lower() != "dec"
            header.relative = len(words) >= 4 and words[3].lower() == "relative"
        elif key == "begin" and len(words) >= 3 and words[1].lower() == "triggerblock" and trigger is None:
            trigger = parse_asc_date(" ".join(words[2:]))
    if trigger is not None:
        header.start_ns = trigger
    return header


def _parse_number(tokens: Tokens, index: np.ndarray, hex_base: bool) -> tuple[np.ndarray, np.ndarray]:
    if hex_base:
        value, ok = parse_hex(tokens, index)
        return value.astype(np.int64), ok
    return parse_decimal(tokens, index)


def _parse_byte(tokens: Tokens, index: np.ndarray, hex_base: bool) -> tuple[np.ndarray, np.ndarray]:
    if hex_base:
        return parse_bytes(tokens, index)
    value, ok = parse_decimal(tokens, index)
    return np.minimum(value, 255).astype(np.uint8), ok & (value <= 255) & (tokens.length[index] <= 3)


def _byte_run(tokens: Tokens, lines: np.ndarray, first: np.ndarray, hex_base: bool) -> np.ndarray:
    if hex_base:
        return byte_run_length(tokens, lines, first)
    run = np.zeros(len(lines), dtype=np.int64)
    active = np.arange(len(lines))
    for k in range(64):
        index, exists = tokens.at(lines[active], first[active] + k)
        _, ok = _parse_byte(tokens, index, hex_base)
        active = active[exists & ok]
        if not len(active):
            break
        run[active] += 1
    return run


def _parse_id(tokens: Tokens, index: np.ndarray, hex_base: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Identifier value, extended flag (trailing ``x``) and validity of each id token."""
    n = tokens.length[index]
    last = tokens.char(index, n - 1)
    extended = (last == ord("x")) | (last == ord("X"))
    digits = n - extended
    if hex_base:
        value, ok = parse_hex(tokens, index, 0, digits)
    else:
        value, ok = parse_fixed_point(tokens, index, 0, 0, digits, allow_point=False)
    value = value.astype(np.int64)
    return value, extended, ok & (value <= 0x1FFFFFFF)


@dataclass
class _Lines:
    """Frames parsed from one block, by kind, before they are merged in line order."""

    line: list[np.ndarray] = field(default_factory=list)
    columns: dict[str, list[np.ndarray]] = field(default_factory=dict)
    payload: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=list)

    def add(
        self, line: np.ndarray, data: tuple[np.ndarray, np.ndarray, np.ndarray], **cols: np.ndarray
    ) -> None:
        """``data`` = (line of each byte, byte rank, byte value)."""
        self.line.append(line)
        for key, value in cols.items():
            self.columns.setdefault(key, []).append(np.asarray(value))
        self.payload.append(data)


def _classic(tok: Tokens, lines: np.ndarray, hex_base: bool, out: _Lines) -> np.ndarray:
    """Classic data and remote lines among ``lines``; returns the lines that failed to parse."""
    bus, bus_ok = parse_decimal(tok, tok.at(lines, 1)[0])
    ident, extended, id_ok = _parse_id(tok, tok.at(lines, 2)[0], hex_base)
    kind_index, _ = tok.at(lines, 4)
    remote = tok.equals(kind_index, b"r", ignore_case=True)
    dlc_index, dlc_exists = tok.at(lines, 5)
    dlc, dlc_ok = _parse_number(tok, dlc_index, hex_base)
    if hex_base:
        as_decimal, dec_ok = parse_decimal(tok, dlc_index)
        redo = dlc_ok & (dlc > 15) & dec_ok & (as_decimal <= 15)
        dlc = np.where(redo, as_decimal, dlc)
    dlc_ok &= dlc_exists & (dlc <= 15)
    dlc = np.where(remote & ~dlc_ok, 0, dlc)
    dlc_ok |= remote
    run = _byte_run(tok, lines, np.full(len(lines), 6), hex_base)
    capacity = dlc_to_length(dlc)
    n_bytes = np.where(remote, 0, np.minimum(run, capacity))
    ok = bus_ok & id_ok & dlc_ok & (remote | (run >= np.minimum(capacity, 8)))
    good = lines[ok]
    n_bytes = n_bytes[ok]
    byte_line, byte_rank = expand_ranks(good, np.full(len(good), 6), n_bytes)
    values, _ = _parse_byte(tok, tok.at(byte_line, byte_rank)[0], hex_base)
    out.add(
        good,
        (byte_line, byte_rank, values),
        bus=bus[ok],
        arbitration_id=ident[ok],
        is_extended=extended[ok],
        is_remote=remote[ok],
        is_error=np.zeros(len(good), dtype=bool),
        is_fd=n_bytes > 8,
        dlc=dlc[ok],
        data_length=n_bytes,
    )
    return lines[~ok]


def _errors(tok: Tokens, lines: np.ndarray, bus_rank: int, out: _Lines) -> np.ndarray:
    """Error-frame lines (bus number at token ``bus_rank``); returns the lines that failed."""
    bus, ok = parse_decimal(tok, tok.at(lines, bus_rank)[0])
    good = lines[ok]
    zeros = np.zeros(len(good), dtype=np.int64)
    empty = np.zeros(0, dtype=np.int64)
    out.add(
        good,
        (empty, empty, np.zeros(0, dtype=np.uint8)),
        bus=bus[ok],
        arbitration_id=zeros,
        is_extended=zeros.astype(bool),
        is_remote=zeros.astype(bool),
        is_error=np.ones(len(good), dtype=bool),
        is_fd=zeros.astype(bool),
        dlc=zeros,
        data_length=zeros,
    )
    return lines[~ok]


def _canfd(tok: Tokens, lines: np.ndarray, hex_base: bool, out: _Lines) -> np.ndarray:
    """CANFD data / remote lines; returns the lines that failed to parse."""
    bus, bus_ok = parse_decimal(tok, tok.at(lines, 2)[0])
    ident, extended, id_ok = _parse_id(tok, tok.at(lines, 4)[0], hex_base)
    _, numeric5 = parse_decimal(tok, tok.at(lines, 5)[0])
    shift = np.where(numeric5, 0, 1)
    dlc, dlc_ok = _parse_number(tok, tok.at(lines, 7 + shift)[0], hex_base)
    length_index, length_exists = tok.at(lines, 8 + shift)
    length, length_ok = parse_decimal(tok, length_index)
    ok = bus_ok & id_ok & dlc_ok & (dlc <= 15) & length_exists & length_ok & (length <= 64)
    run = _byte_run(tok, lines, 9 + shift, hex_base)
    ok &= run >= length
    flags_index, flags_exists = tok.at(lines, 11 + shift + length)
    flags, flags_ok = parse_hex(tok, flags_index)
    flags = flags.astype(np.int64)
    have_flags = flags_exists & flags_ok
    remote = np.where(have_flags, (flags & _REMOTE) != 0, False) | ((length == 0) & (dlc > 0))
    is_fd = np.where(have_flags, (flags & _EDL) != 0, ~remote) | (length > 8)
    good = lines[ok]
    n_bytes = np.where(remote, 0, length)[ok]
    byte_line, byte_rank = expand_ranks(good, (9 + shift)[ok], n_bytes)
    values, _ = _parse_byte(tok, tok.at(byte_line, byte_rank)[0], hex_base)
    out.add(
        good,
        (byte_line, byte_rank, values),
        bus=bus[ok],
        arbitration_id=ident[ok],
        is_extended=extended[ok],
        is_remote=remote[ok],
        is_error=np.zeros(len(good), dtype=bool),
        is_fd=is_fd[ok],
        dlc=dlc[ok],
        data_length=n_bytes,
    )
    return lines[~ok]


@dataclass
class _State:
    """Carried from block to block.

    Attributes:
        clock_ns: line time of the last event, ns (cumulated for ``timestamps relative``).
        frames: frames read.
        bad_frames: file line numbers of frame lines that do not parse (each a frame lost).
        bad_other: file line numbers of other lines that do not parse (no frame, e.g. a damaged header).
        cut_line: file line number of the last line when it is cut short (no newline) and does not parse.
        open_block: inside a trigger block (after ``Begin Triggerblock``, before its ``End TriggerBlock``);
            None before the first ``Begin``.
        last_line, last_stamp_ns: file line and line time (ns) of the last frame read.
        joined, joined_frames: file line numbers of frame lines holding more than one frame (a
            damaged line break), and the frames they hide.
    """

    clock_ns: int = 0
    frames: int = 0
    bad_frames: list[int] = field(default_factory=list)
    bad_other: list[int] = field(default_factory=list)
    cut_line: int | None = None
    open_block: bool | None = None
    last_line: int = 0
    last_stamp_ns: int = 0
    joined: list[int] = field(default_factory=list)
    joined_frames: int = 0


@dataclass
class _Parsed:
    """Frames of (part of) a block: block line index, line time and the can_raw columns."""

    line: np.ndarray
    stamp: np.ndarray
    cols: dict[str, np.ndarray]
    data: np.ndarray

    @staticmethod
    def merge(parts: list[_Parsed]) -> _Parsed:
        """The frames of ``parts`` in line order."""
        line = np.concatenate([p.line for p in parts])
        order = np.argsort(line, kind="stable")
        lengths = np.concatenate([p.cols["data_length"] for p in parts]).astype(np.int64)
        starts = np.cumsum(lengths) - lengths
        data = gather_ranges(np.concatenate([p.data for p in parts]), starts[order], lengths[order])
        cols = {k: np.concatenate([p.cols[k] for p in parts])[order] for k in parts[0].cols}
        return _Parsed(line[order], np.concatenate([p.stamp for p in parts])[order], cols, data)


_FRAME_WORDS = (b"Rx", b"Tx", b"ErrorFrame", b"CANFD")


def _holds_frame_word(tok: Tokens, lines: np.ndarray) -> np.ndarray:
    """Whether each line has an ``Rx`` / ``Tx`` / ``ErrorFrame`` / ``CANFD`` token (a frame line)."""
    owner, rank = expand_ranks(np.arange(len(lines)), np.zeros(len(lines)), tok.line_count[lines])
    index, _ = tok.at(lines[owner], rank)
    hit = np.zeros(len(index), dtype=bool)
    for word in _FRAME_WORDS:
        hit |= tok.equals(index, word)
    return np.bincount(owner[hit], minlength=len(lines)) > 0


def _one_byte_off(tok: Tokens, index: np.ndarray, word: bytes) -> np.ndarray:
    """Whether each token has the length of ``word`` and differs from it in exactly one byte."""
    off = sum((tok.char(index, j) != c).astype(np.int64) for j, c in enumerate(word))
    return (tok.length[index] == len(word)) & (off == 1)


def _direction_inside(tok: Tokens, index: np.ndarray) -> np.ndarray:
    """Whether each token is, begins or ends with ``Rx`` / ``Tx`` (a direction run into a neighbour)."""
    n = tok.length[index]
    head = ((tok.char(index, 0) == ord("R")) | (tok.char(index, 0) == ord("T"))) & (
        tok.char(index, 1) == ord("x")
    )
    end_r, end_x = tok.char(index, n - 2), tok.char(index, n - 1)
    tail = ((end_r == ord("R")) | (end_r == ord("T"))) & (end_x == ord("x"))
    return (n >= 2) & (head | tail)


def _damaged_frame_lines(tok: Tokens, lines: np.ndarray) -> np.ndarray:
    """Which timestamped lines that are no frame line of any kind are frame lines damaged past
    recognition: a channel-like second token (starting with a digit, a single character, or one
    byte off ``CANFD``; not a bus word like LIN's ``Li``) and a third to sixth token that is, begins
    or ends with ``Rx`` / ``Tx`` (tokens split or run together), or a third token one byte off
    ``ErrorFrame``."""
    if not len(lines):
        return np.zeros(0, dtype=bool)
    second, _ = tok.at(lines, 1)
    lead = tok.char(second, 0)
    digit = (lead >= ord("0")) & (lead <= ord("9"))
    channel = digit | (tok.length[second] == 1) | _one_byte_off(tok, second, b"CANFD")
    direction = np.zeros(len(lines), dtype=bool)
    for rank in range(2, 6):
        index, present = tok.at(lines, rank)
        direction |= present & _direction_inside(tok, index)
    third, present = tok.at(lines, 2)
    error = present & _one_byte_off(tok, third, b"ErrorFrame")
    return channel & (direction | error)


def _trigger_blocks(tok: Tokens, first: np.ndarray, keyword: np.ndarray, state: _State) -> None:
    """Follow ``Begin Triggerblock`` / ``End TriggerBlock`` lines (``first``: each line's first token,
    ``keyword``: the header-word lines) into ``state.open_block``."""
    second, present = tok.at(np.arange(tok.n_lines), 1)
    marks = keyword & present & tok.equals(second, b"triggerblock", ignore_case=True)
    if not marks.any():
        return
    last = np.flatnonzero(marks)[-1:]
    state.open_block = bool(tok.equals(first[last], b"begin", ignore_case=True)[0])


def _generic(block: bytes, header: AscHeader, state: _State) -> tuple[_Parsed | None, np.ndarray, np.ndarray]:
    """Token-based parse of whole lines: (frames, bad block lines, whether each bad line is a frame
    line: one with an ``Rx`` / ``Tx`` / ``ErrorFrame`` / ``CANFD`` token, or a timestamped line
    damaged past recognition, see :func:`_damaged_frame_lines`)."""
    tok = tokenize(block)
    all_lines = np.arange(tok.n_lines)
    has = tok.line_count > 0
    first, _ = tok.at(all_lines, 0)
    stamp, event = parse_fixed_point(tok, first, 9)
    event &= has
    if header.relative:
        clock = np.cumsum(np.where(event, stamp, 0)) + state.clock_ns
        state.clock_ns = int(clock[-1]) if len(clock) else state.clock_ns
        stamp = clock
    keyword = np.zeros(tok.n_lines, dtype=bool)
    for word in _HEADER_WORDS:
        keyword |= (
            tok.equals(first, word, ignore_case=True)
            if word != b"//"
            else ((tok.char(first, 0) == ord("/")) & (tok.char(first, 1) == ord("/")))
        )
    untimed = all_lines[has & ~event & ~keyword]
    bad = [untimed]
    second, _ = tok.at(all_lines, 1)
    _trigger_blocks(tok, first, keyword, state)
    third, _ = tok.at(all_lines, 2)
    fourth, _ = tok.at(all_lines, 3)
    fifth, _ = tok.at(all_lines, 4)
    canfd = event & tok.equals(second, b"CANFD")
    _, channel_like = parse_decimal(tok, second)
    channel_like &= event
    direction4 = tok.equals(fourth, b"Rx") | tok.equals(fourth, b"Tx")
    kind5 = tok.equals(fifth, b"d", True) | tok.equals(fifth, b"r", True)
    out = _Lines()
    classic = channel_like & (direction4 | kind5)
    error = channel_like & tok.equals(third, b"ErrorFrame")
    fd_error = canfd & tok.equals(fifth, b"ErrorFrame")
    bad.append(_classic(tok, all_lines[classic], header.hex_base, out))
    bad.append(_errors(tok, all_lines[error], 1, out))
    bad.append(_errors(tok, all_lines[fd_error], 2, out))
    bad.append(_canfd(tok, all_lines[canfd & ~fd_error], header.hex_base, out))
    other = all_lines[event & ~(classic | error | canfd)]
    damaged = other[_damaged_frame_lines(tok, other)]
    bad.append(damaged)
    bad_lines = np.sort(np.concatenate(bad))
    frame_like = np.isin(bad_lines, damaged)
    if not frame_like.all():
        frame_like[~frame_like] = _holds_frame_word(tok, bad_lines[~frame_like])
    if not out.line or not sum(len(x) for x in out.line):
        return None, bad_lines, frame_like
    line = np.concatenate(out.line)
    order = np.argsort(line, kind="stable")
    cols = {k: np.concatenate(v)[order] for k, v in out.columns.items()}
    byte_line = np.concatenate([p[0] for p in out.payload])
    byte_rank = np.concatenate([p[1] for p in out.payload])
    byte_value = np.concatenate([p[2] for p in out.payload])
    data = byte_value[np.lexsort((byte_rank, byte_line))]
    return _Parsed(line[order], stamp[line[order]], cols, data), bad_lines, frame_like


_POW10 = 10 ** np.arange(19, dtype=np.int64)
_WINDOW = 80
_FIXED_MIN_LINE = 30  # bytes: no shorter line fits the fixed column layout
_BLANK = np.zeros(256, dtype=bool)
_BLANK[[9, 10, 13, 32]] = True


def _fixed_group(
    sub: np.ndarray, length: np.ndarray, lead: int, stamp_end: int, two: bool
) -> tuple[np.ndarray, dict, np.ndarray]:
    """Parse lines of one column layout (``sub`` = their first bytes, ``length`` = line lengths):
    (ok mask, columns, stamps)."""
    n = len(sub)
    width = stamp_end - lead
    chars = sub[:, lead:stamp_end]
    point = chars == 46
    ok = (point.sum(axis=1) == 1) & (((chars >= 48) & (chars <= 57)) | point).all(axis=1)
    at = np.argmax(point, axis=1)
    ok &= (at >= 1) & (at + 9 >= width - 1)
    stamp = np.zeros(n, dtype=np.int64)
    if ok.any() and at.min() == at.max():
        dot = int(at[0])
        for j in range(width):
            if j != dot:
                stamp += (chars[:, j].astype(np.int64) - 48) * _POW10[
                    dot - 1 - j + 9 if j < dot else 9 - (j - dot)
                ]
    else:
        j = np.arange(width)
        exponent = np.where(j < at[:, None], at[:, None] - 1 - j + 9, 9 - (j - at[:, None]))
        use = ~point & (exponent >= 0) & (exponent <= 18)
        digits = chars.astype(np.int64) - 48
        stamp = (np.where(use, digits, 0) * _POW10[np.clip(exponent, 0, 18)]).sum(axis=1)
    cs = stamp_end + 1
    d0 = sub[:, cs].astype(np.int64) - 48
    if two:
        d1 = sub[:, cs + 1].astype(np.int64) - 48
        ok &= (d1 >= 0) & (d1 <= 9)
        bus = d0 * 10 + d1
    else:
        bus = d0
    ok &= (d0 >= 0) & (d0 <= 9)
    q = cs + (2 if two else 1)
    ok &= (sub[:, q] == 32) & (sub[:, q + 1] == 32) & (sub[:, q + 2] != 32) & (sub[:, q + 17] == 32)
    ok &= ((sub[:, q + 18] == ord("R")) | (sub[:, q + 18] == ord("T"))) & (sub[:, q + 19] == ord("x"))
    ok &= (sub[:, q + 20] == 32) & (sub[:, q + 21] == 32) & (sub[:, q + 22] == 32)
    ok &= (sub[:, q + 23] == ord("d")) & (sub[:, q + 24] == 32)
    idw = sub[:, q + 2 : q + 17]
    blank = idw == 32
    id_len = np.where(blank.any(axis=1), np.argmax(blank, axis=1), 15)
    ok &= ~(~blank & (np.arange(15) >= id_len[:, None])).any(axis=1)
    last = idw[np.arange(n), np.maximum(id_len - 1, 0)]
    extended = (last == ord("x")) | (last == ord("X"))
    hex_len = id_len - extended
    nib = _HEX_LUT[idw]
    ok &= ~((np.arange(15) < hex_len[:, None]) & (nib < 0)).any(axis=1) & (hex_len >= 1)
    ident = np.zeros(n, dtype=np.int64)
    for j in range(int(hex_len.max()) if n else 0):
        inside = j < hex_len
        ident = np.where(inside, ident * 16 + np.maximum(nib[:, j], 0), ident)
    ok &= ident <= 0x1FFFFFFF
    dlc = _HEX_LUT[sub[:, q + 25]]
    ok &= (dlc >= 0) & (dlc <= 8) & (length > q + 25)
    dlc = np.maximum(dlc, 0)
    ok &= length >= q + 26 + 3 * dlc
    after = sub[:, q + 26]
    ok &= (after == 32) | (after == 10) | (after == 13) | (after == 0)
    pairs = sub[:, q + 27 : q + 51].reshape(n, 8, 3)
    hi, lo, sep = _HEX_LUT[pairs[:, :, 0]], _HEX_LUT[pairs[:, :, 1]], pairs[:, :, 2]
    good = (hi >= 0) & (lo >= 0) & ((sep == 32) | (sep == 10) | (sep == 13) | (sep == 0))
    used = np.arange(8) < dlc[:, None]
    ok &= ~(used & ~good).any(axis=1)
    values = (np.maximum(hi, 0) * 16 + np.maximum(lo, 0)).astype(np.uint8)
    cols = {"bus": bus, "arbitration_id": ident, "is_extended": extended, "dlc": dlc, "values": values}
    return ok, cols, stamp


def _fixed_layout(raw: np.ndarray, starts: np.ndarray, ends: np.ndarray) -> tuple[np.ndarray, _Parsed]:
    """Classic data lines in CANoe's fixed column layout (``<t> <ch>  <id:15> <Rx|Tx:4> d <dlc> <bytes>``,
    hex base, DLC 0..8), parsed by column position per group of equal layout: (mask of the lines
    taken, their frames)."""
    buf = np.concatenate([raw, np.zeros(_WINDOW, dtype=np.uint8)])
    n = len(starts)
    window = np.lib.stride_tricks.sliding_window_view(buf, _WINDOW)[starts]
    line_length = ends - starts
    head = window[:, :24] != 32
    lead = np.argmax(head, axis=1)
    gap = ~head & (np.arange(24) > lead[:, None])
    stamp_end = np.where(gap.any(axis=1), np.argmax(gap, axis=1), 0)
    second = window[np.arange(n), np.minimum(stamp_end + 2, _WINDOW - 1)]
    two = (second >= 48) & (second <= 57)
    key = (lead * 32 + stamp_end) * 2 + two
    ok = np.zeros(n, dtype=bool)
    stamp = np.zeros(n, dtype=np.int64)
    bus = np.zeros(n, dtype=np.int64)
    ident = np.zeros(n, dtype=np.int64)
    extended = np.zeros(n, dtype=bool)
    dlc = np.zeros(n, dtype=np.int64)
    values = np.zeros((n, 8), dtype=np.uint8)
    for group in np.unique(key):
        g_lead, g_end, g_two = int(group) // 64, (int(group) // 2) % 32, bool(int(group) % 2)
        if g_end <= g_lead or g_end + 3 + 51 > _WINDOW:
            continue
        rows = np.flatnonzero(key == group)
        g_ok, cols, g_stamp = _fixed_group(window[rows], line_length[rows], g_lead, g_end, g_two)
        ok[rows], stamp[rows] = g_ok, g_stamp
        bus[rows], ident[rows], extended[rows] = cols["bus"], cols["arbitration_id"], cols["is_extended"]
        dlc[rows], values[rows] = cols["dlc"], cols["values"]
    taken = np.flatnonzero(ok)
    d = dlc[taken]
    zeros = np.zeros(len(taken), dtype=bool)
    cols = {
        "bus": bus[taken],
        "arbitration_id": ident[taken],
        "is_extended": extended[taken],
        "is_remote": zeros,
        "is_error": zeros,
        "is_fd": zeros,
        "dlc": d,
        "data_length": d,
    }
    data = values[taken][np.arange(8) < d[:, None]]
    return ok, _Parsed(taken, stamp[taken], cols, data)


def _count_joined(
    raw: np.ndarray, ends: np.ndarray, frame_lines: np.ndarray, first_line: int, state: _State
) -> None:
    """Count the frames hidden in frame lines that hold more than one ``Rx`` / ``Tx`` token (the line
    break between two frame lines is damaged: the line gives at most one frame) into ``state``."""
    x = np.flatnonzero(raw[2:] == ord("x")) + 2
    if not len(x):
        return
    after = np.concatenate([raw, [10]])[x + 1]
    word = ((raw[x - 1] == ord("R")) | (raw[x - 1] == ord("T"))) & _BLANK[raw[x - 2]] & _BLANK[after]
    per_line = np.bincount(np.searchsorted(ends, x[word]), minlength=len(ends))
    extra = np.maximum(per_line[frame_lines] - 1, 0)
    if extra.any():
        state.joined.extend(line_numbers(first_line, frame_lines[extra > 0]))
        state.joined_frames += int(extra.sum())


def _block_frames(block: bytes, first_line: int, header: AscHeader, state: _State) -> pa.Table | None:
    """The frames of one block of whole lines."""
    raw = np.frombuffer(block, dtype=np.uint8)
    newlines = np.flatnonzero(raw == 10)
    ends = np.concatenate([newlines, [len(raw)]]) if len(raw) and raw[-1] != 10 else newlines
    starts = np.concatenate([[0], ends[:-1] + 1]).astype(np.int64)
    parts: list[_Parsed] = []
    rest_lines = np.arange(len(starts))
    long = np.flatnonzero(ends - starts >= _FIXED_MIN_LINE)
    if header.hex_base and not header.relative and len(long):
        taken_long, fast = _fixed_layout(raw, starts[long], ends[long])
        fast.line = long[fast.line]
        if len(fast.line):
            parts.append(fast)
        taken = np.zeros(len(starts), dtype=bool)
        taken[long[taken_long]] = True
        rest_lines = np.flatnonzero(~taken)
    bad_lines = np.zeros(0, dtype=np.int64)
    frame_like = np.zeros(0, dtype=bool)
    if len(rest_lines):
        lengths = ends[rest_lines] - starts[rest_lines] + 1
        lengths[-1] = min(lengths[-1], len(raw) - starts[rest_lines[-1]])
        sub = gather_ranges(raw, starts[rest_lines], lengths).tobytes()
        generic, bad, frame_like = _generic(sub, header, state)
        bad_lines = rest_lines[bad]
        if generic is not None:
            generic.line = rest_lines[generic.line]
            parts.append(generic)
    last_open = len(block) and block[-1:] != b"\n"
    if last_open and len(bad_lines) and bad_lines[-1] == len(starts) - 1:
        state.cut_line = first_line + int(bad_lines[-1])
    state.bad_frames.extend(line_numbers(first_line, bad_lines[frame_like]))
    state.bad_other.extend(line_numbers(first_line, bad_lines[~frame_like]))
    frame_lines = np.concatenate([p.line for p in parts] + [bad_lines[frame_like]])
    _count_joined(raw, ends, frame_lines, first_line, state)
    if not parts:
        return None
    merged = parts[0] if len(parts) == 1 else _Parsed.merge(parts)
    state.frames += len(merged.line)
    state.last_line = first_line + int(merged.line[-1])
    state.last_stamp_ns = int(merged.stamp[-1])
    cols = merged.cols
    return frames_table(
        time_ns=merged.stamp + np.int64(header.start_ns or 0),
        bus=cols["bus"],
        arbitration_id=cols["arbitration_id"],
        is_extended=cols["is_extended"],
        is_remote=cols["is_remote"],
        is_error=cols["is_error"],
        is_fd=cols["is_fd"],
        dlc=cols["dlc"],
        data_length=cols["data_length"],
        data=merged.data,
        absolute=header.start_ns is not None,
    )


def read_asc(
    path: Path,
    notify: Notify,
    reader: str = "asc",
    block_bytes: int = 8 << 20,
    progress: Progress | None = None,
) -> Iterator[pa.Table]:
    """The frames of an ASC file as ``can_raw`` tables (one per block of lines), in line order.

    Unparseable lines are skipped and listed through ``notify``, the frames lost counted (see the
    module docstring); :class:`~ingest.errors.CorruptRecord` when lines are damaged and none holds a
    frame. ``progress`` is told the bytes parsed of the file size after each block of ``block_bytes``.
    """
    header = read_asc_header(path)
    state = _State()
    held: list[pa.Table] = []
    for block, first_line, _offset in iter_line_blocks(path, block_bytes, progress):
        table = _block_frames(block, first_line, header, state)
        if table is None:
            continue
        if header.start_ns is None:
            held.append(table)
        else:
            yield table
    if held:
        origin = first_time_ns(held)
        for table in held:
            yield shift_time(table, origin)
    _report(path, reader, state, notify)


def _report(path: Path, reader: str, state: _State, notify: Notify) -> None:
    """Tell ``notify`` what was lost: frame lines that do not parse (one frame each, counted) and a
    file cut off inside its trigger block (how many frames followed is unknown); other damaged lines
    only inform. :class:`~ingest.errors.CorruptRecord` when lines are damaged and none holds a frame."""
    bad = sorted(state.bad_frames + state.bad_other)
    if bad and state.frames == 0:
        raise CorruptRecord(path, reader, f"no line parses as a CAN frame; bad lines {describe_lines(bad)}")
    if state.frames == 0:
        return
    lost = "; ".join(
        part
        for part in (
            _skipped(state.bad_frames, state.cut_line, ""),
            f"{len(state.joined)} frame lines hold {state.joined_frames} more frames, unread (a line "
            f"break is damaged): {describe_lines(state.joined)}"
            if state.joined
            else "",
        )
        if part
    )
    if state.open_block:
        cut = (
            f"the file ends inside a trigger block (no End TriggerBlock after its Begin Triggerblock): "
            f"cut off after line {state.last_line}, the last frame read, at {state.last_stamp_ns / 1e9:.6f} s"
        )
        notify(cut + (f"; {lost}" if lost else ""), Loss("frames", state.frames, None))
    elif lost:
        missing = len(state.bad_frames) + state.joined_frames
        notify(lost, Loss("frames", state.frames, state.frames + missing))
    if state.bad_other:
        notify(_skipped(state.bad_other, state.cut_line, " that hold no frame"))


def _skipped(lines: list[int], cut_line: int | None, what: str) -> str:
    """``"skipped 3 unparseable lines (the last line is cut short): 5, 9, 12"``; ``""`` without lines."""
    if not lines:
        return ""
    cut = " (the last line is cut short)" if cut_line is not None and lines[-1] == cut_line else ""
    return f"skipped {len(lines)} unparseable lines{what}{cut}: {describe_lines(lines)}"
