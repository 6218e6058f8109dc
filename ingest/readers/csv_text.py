"""DAQ text files: CSV (comma, semicolon or tab separated) and LabVIEW ``.lvm`` measurement files.

Stream: one per file, named after the file stem; columns = the file's channel names.

Layout detection (from the first 256 KB):

* lines starting with ``#``, ``%`` or ``//`` are comments; a data line is one whose fields are all
  numbers (decimal point or decimal comma), ISO timestamps or empty; the header is the non-comment
  line just before the first data line when it has as many fields (else the columns are named
  ``col_0``, ``col_1`` ...); a non-numeric line between the header and the data with as many fields
  is a unit line;
* delimiter: the one of ``,`` ``;`` tab that splits the data lines into the same number (> 1) of
  fields; a decimal comma is assumed when the delimiter is ``;`` or tab and numbers contain ``,``;
* ``name [unit]`` / ``name (unit)`` headers give the column ``name`` with that unit (the field's
  ``source_channel`` keeps the full header text); a trailing empty field on every line is dropped.
* a header that looks like CAN frames (an ``ID`` column with ``DLC`` / ``Data`` / ``LEN`` ...) is not
  this reader's: :func:`can_read` returns False.

LabVIEW ``.lvm``: the file header and the channel header (each ended by ``***End_of_Header***``)
give the separator, decimal separator, channel names, ``Y_Unit_Label`` units, ``X0``, ``Delta_X`` and
``Date`` / ``Time``. Only the first segment of a multi-segment LVM file is supported.

Time (``time_ns``, int64 ns):

* a time column (``time``, ``time_s``, ``t``, ``timestamp``, ``Time (s)``, ``X_Value`` ..., case-insensitive)
  is used and not repeated as a column: ISO timestamps -> Unix time (no zone means UTC); numbers in
  seconds (or the column's unit ``ms`` / ``us`` / ``ns``) -> ``relative`` time since the first sample,
  except a column named like ``epoch`` / ``unix`` -> Unix time;
* LVM without an X column: ``X0`` + k * ``Delta_X``; LVM times become Unix time when the header has
  ``Time_Pref Absolute`` and x values are seconds since 1904 (x >= 1e8), or when it has ``Date`` and
  ``Time`` (taken as UTC) plus x; else relative;
* otherwise ``[csv] sample_rate_hz`` from the configuration (relative time k / rate); without it
  :class:`~ingest.errors.UnsupportedFile` says to set it.

Numeric columns are int64 when every sampled value is an integer, else float64; others are strings.

Damage: rows with the wrong number of fields, rows that are not UTF-8 and rows with a value that is
not a number in a numeric column (read as text and checked once a value fails to parse) are dropped;
one notice carries the file's :class:`~ingest.model.Loss` in rows: kept of kept + dropped, or, when
the last line is cut short (no newline at the end, too few fields), kept of an unknown total (a text
file announces no count) with the time of the last row read.
"""

from __future__ import annotations

import codecs
import io
import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
from pyarrow import csv as pacsv

from ingest.errors import CorruptRecord, UnsupportedFile
from ingest.model import (
    SOURCE_CHANNEL_KEY,
    TIME_COLUMN,
    TIME_REFERENCE_KEY,
    TIME_RELATIVE,
    TIME_UNIX,
    UNIT_KEY,
    Chunk,
    Loss,
    Notice,
    ReadContext,
    Reader,
)

NAME = "csv"
VERSION = f"pyarrow.csv {pa.__version__}"
SAMPLE_BYTES = 256 * 1024
LVM_MAGIC = "LabVIEW Measurement"
LVM_END = "***End_of_Header***"
TDMS_EPOCH_TO_UNIX_S = 2_082_844_800
_COMMENT_PREFIXES = ("#", "%", "//")
_DELIMITERS = (",", ";", "\t")
_TIME_NAMES = {
    "time",
    "time_s",
    "t",
    "timestamp",
    "x_value",
    "zeit",
    "datetime",
    "date_time",
    "time_ns",
    "times",
}
_CAN_ID_NAMES = {"id", "can_id", "canid", "arbitration_id", "identifier", "msgid", "message id"}
_CAN_PAYLOAD_NAMES = {"dlc", "len", "datalength", "databytes", "data", "d1", "byte0", "b0", "extended", "ide"}
_NUMBER = re.compile(r"^[+-]?(\d+([.,]\d*)?|[.,]\d+)([eE][+-]?\d+)?$")
_ISO = re.compile(r"^\d{4}-\d\d-\d\d[T ]\d\d:\d\d(:\d\d(\.\d+)?)?(Z|[+-]\d\d:?\d\d)?$")
_UNIT = re.compile(r"^(.*?)\s*[\[(]([^\[\]()]*)[\])]\s*$")
_LOOKS_INTEGER = r"^\s*[+-]?\d+\s*$"
_LOOKS_FLOAT = r"^\s*[+-]?((\d+(\.\d*)?|\.\d+)(e[+-]?\d+)?|nan|inf|infinity)\s*$"
_TIME_SCALE = {"s": 1e9, "sec": 1e9, "ms": 1e6, "us": 1e3, "µs": 1e3, "ns": 1.0}


@dataclass
class Layout:
    """Where the data of a text file start and how to parse them.

    Attributes:
        data_offset: byte offset of the first data line.
        names: column names (unit suffix removed), one per data field.
        sources: the header text of each column.
        units: unit of each column ("" if unknown).
        delimiter: field separator.
        decimal_comma: numbers use ``,`` as the decimal point.
        integer: per column, True when all sampled values are integers.
        numeric: per column, True when all sampled values are numbers (else a string column).
        iso: per column, True when the sampled values are ISO timestamps.
        drop_last: the last field of every line is an empty trailer (dropped).
        lvm: LabVIEW header keys (file and channel header), empty for CSV.
        line_bytes: mean bytes per data line in the sample.
    """

    data_offset: int
    names: list[str]
    sources: list[str]
    units: list[str]
    delimiter: str
    decimal_comma: bool
    integer: list[bool]
    numeric: list[bool]
    iso: list[bool]
    drop_last: bool = False
    lvm: dict[str, list[str]] = field(default_factory=dict)
    line_bytes: float = 32.0


def _is_comment(line: str) -> bool:
    return line.lstrip().startswith(_COMMENT_PREFIXES)


def _is_value(text: str) -> bool:
    text = text.strip().strip('"')
    return text == "" or bool(_NUMBER.match(text)) or bool(_ISO.match(text))


def _is_data(fields: list[str]) -> bool:
    """A data line: some field is a number or timestamp, and at least half of the non-empty fields are."""
    filled = [f for f in fields if f.strip().strip('"')]
    values = sum(_is_value(f) for f in filled)
    return values > 0 and 2 * values >= len(filled)


def split_unit(header: str) -> tuple[str, str]:
    """``"Speed [km/h]"`` -> ``("Speed", "km/h")``; ``"Time (s)"`` -> ``("Time", "s")``."""
    header = header.strip().strip('"').strip()
    found = _UNIT.match(header)
    if found and found.group(1):
        return found.group(1).strip(), found.group(2).strip()
    return header, ""


def looks_like_can_frames(names: list[str]) -> bool:
    """True for a header of logged CAN frames (an ID column and a DLC / data column)."""
    lowered = {n.strip().strip('"').lower() for n in names}
    return bool(lowered & _CAN_ID_NAMES) and bool(lowered & _CAN_PAYLOAD_NAMES)


def _lines_with_offsets(raw: bytes) -> list[tuple[int, str]]:
    out, pos = [], 0
    for line in raw.split(b"\n"):
        out.append((pos, line.decode("utf-8", errors="replace").rstrip("\r")))
        pos += len(line) + 1
    if not raw.endswith(b"\n") and len(out) > 1:
        out.pop()  # the sample may end inside a line
    return out


def _choose_delimiter(lines: list[str]) -> str | None:
    """The delimiter that splits the first data line into fields (> 1) and every other sampled line
    into as many, or (10 lines or more) at least 90 % of them: a damaged row does not hide the layout
    (it is dropped, counted, when the data are read)."""
    for delimiter in ("\t", ";", ","):
        counts = [len(line.split(delimiter)) for line in lines]
        if not counts or counts[0] < 2 or not _is_data(lines[0].split(delimiter)):
            continue
        agree = sum(c == counts[0] for c in counts)
        if agree == len(counts) or (len(counts) >= 10 and agree >= 0.9 * len(counts)):
            return delimiter
    counts1 = [line for line in lines if line.strip()]
    if counts1 and all(_is_value(line) for line in counts1):
        return ","
    return None


def _lvm_header(lines: list[tuple[int, str]]) -> tuple[dict[str, list[str]], int]:
    """Keys of the LVM file header and first channel header (the latter wins), and the data start line."""
    keys: dict[str, list[str]] = {}
    ends = 0
    for i, (_off, line) in enumerate(lines):
        parts = [p.strip() for p in re.split(r"[\t,]" if "\t" not in line else "\t", line)]
        if parts[0] == LVM_END:
            ends += 1
            if ends == 2:
                return keys, i + 1
        elif parts[0]:
            keys[parts[0]] = [p for p in parts[1:] if p]
    return keys, len(lines)


def detect_layout(path: Path) -> Layout:
    """Find header, units, delimiter and decimal separator from the start of the file."""
    with path.open("rb") as handle:
        raw = handle.read(SAMPLE_BYTES)
    lines = _lines_with_offsets(raw)
    lvm: dict[str, list[str]] = {}
    start = 0
    if lines and lines[0][1].startswith(LVM_MAGIC):
        lvm, start = _lvm_header(lines)
    body = [(off, line) for off, line in lines[start:] if line.strip() and not _is_comment(line)]
    data_at = None
    for i, (_off, line) in enumerate(body):
        if any(_is_data(line.split(d)) for d in _DELIMITERS) and (
            i + 1 >= len(body) or any(_is_data(body[i + 1][1].split(d)) for d in _DELIMITERS)
        ):
            data_at = i
            break
    if data_at is None:
        raise UnsupportedFile(path, NAME, "no numeric data lines found in the first 256 KB")
    data_lines = [line for _off, line in body[data_at : data_at + 200]]
    data_lines = [ln for ln in data_lines if any(_is_data(ln.split(d)) for d in _DELIMITERS)]
    separator = (lvm.get("Separator") or [""])[0].lower()
    delimiter = {"tab": "\t", "comma": ","}.get(separator) or _choose_delimiter(data_lines[:-1] or data_lines)
    if delimiter is None:
        raise UnsupportedFile(path, NAME, "cannot tell the field delimiter (comma, semicolon or tab)")
    n_fields = len(data_lines[0].split(delimiter))
    data_lines = [ln for ln in data_lines if len(ln.split(delimiter)) == n_fields]
    before = [line for _off, line in body[:data_at]]
    header = before[-1].split(delimiter) if before else []
    units_row: list[str] = []
    if len(before) >= 2 and len(before[-2].split(delimiter)) == len(header) and not lvm:
        units_row, header = header, before[-2].split(delimiter)
    drop_last = all(not ln.split(delimiter)[-1].strip() for ln in data_lines) and n_fields > 1
    width = n_fields - 1 if drop_last else n_fields
    if len(header) > width and "".join(header[width:]).strip('" ').lower() not in ("", "comment"):
        header = []
    header = header[:width]
    if len(header) < width:
        header = (
            [f"col_{i}" for i in range(width)]
            if not header
            else header + [f"col_{i}" for i in range(len(header), width)]
        )
    names, units = zip(*(split_unit(h) for h in header), strict=True) if header else ((), ())
    names, units = list(names), list(units)
    if units_row:
        units = [u or split_unit(r)[0] for u, r in zip(units, units_row[:width], strict=False)]
    if lvm.get("Y_Unit_Label"):
        labels = lvm["Y_Unit_Label"]
        offset = 1 if names and names[0].lower() == "x_value" else 0
        for k, label in enumerate(labels):
            if k + offset < len(units) and not units[k + offset]:
                units[k + offset] = label
    decimal_comma = (lvm.get("Decimal_Separator") or ["."])[0] == "," or (
        delimiter != "," and any("," in f for ln in data_lines for f in ln.split(delimiter))
    )
    columns = [[ln.split(delimiter)[k].strip().strip('"') for ln in data_lines] for k in range(width)]
    integer = [all(re.fullmatch(r"[+-]?\d+", v) for v in col if v) and any(col) for col in columns]
    numeric = [all(_NUMBER.match(v) for v in col if v) for col in columns]
    iso = [any(col) and all(_ISO.match(v) for v in col if v) for col in columns]
    used: set[str] = {TIME_COLUMN}
    unique_names = []
    for name in names:
        candidate, n = name or "col", 2
        while candidate in used:
            candidate, n = f"{name}_{n}", n + 1
        used.add(candidate)
        unique_names.append(candidate)
    data_bytes = sum(len(ln) + 1 for ln in data_lines)
    return Layout(
        data_offset=body[data_at][0],
        names=unique_names,
        sources=[h.strip().strip('"') for h in header],
        units=list(units),
        delimiter=delimiter,
        decimal_comma=decimal_comma,
        integer=integer,
        numeric=numeric,
        iso=iso,
        drop_last=drop_last,
        lvm=lvm,
        line_bytes=data_bytes / max(1, len(data_lines)),
    )


def can_read(path: Path) -> bool:
    """True for a numeric DAQ text table (or LVM file); False for CAN-frame CSVs and other text."""
    try:
        with Path(path).open("rb") as handle:
            head = handle.read(SAMPLE_BYTES)
        if b"\x00" in head[:4096]:
            return False
        if head.startswith(LVM_MAGIC.encode()):
            return True
        lines = [ln for _o, ln in _lines_with_offsets(head)[:400]]
        if any(looks_like_can_frames(re.split(r"[,;\t]", ln)) for ln in lines):
            return False
        detect_layout(Path(path))
        return True
    except (OSError, UnsupportedFile, ValueError):
        return False


def _time_column(layout: Layout) -> int | None:
    for k, name in enumerate(layout.names):
        if name.strip().lower() in _TIME_NAMES or name.lower().startswith(("time_", "timestamp")):
            return k
    for k, name in enumerate(layout.names):
        if layout.iso[k] or "epoch" in name.lower() or "unix" in name.lower():
            return k
    return None


def _lvm_start_ns(lvm: dict[str, list[str]]) -> int | None:
    """Date + Time of the LVM channel (else file) header as Unix ns (taken as UTC)."""
    date, time = (lvm.get("Date") or [""])[0], (lvm.get("Time") or [""])[0]
    if not date or not time:
        return None
    whole, _, frac = time.replace(",", ".").partition(".")
    try:
        start = datetime.strptime(f"{date.replace('-', '/')} {whole}", "%Y/%m/%d %H:%M:%S").replace(
            tzinfo=UTC
        )
    except ValueError:
        return None
    frac_ns = int((frac + "000000000")[:9]) if frac.isdigit() else 0
    return int(start.timestamp()) * 1_000_000_000 + frac_ns


def _convert_options(layout: Layout, time_k: int | None) -> pacsv.ConvertOptions:
    types: dict[str, pa.DataType] = {}
    for k, name in enumerate(layout.names):
        if layout.iso[k]:
            types[name] = pa.string()
        elif k == time_k:
            types[name] = pa.float64()
        elif layout.integer[k]:
            types[name] = pa.int64()
        elif layout.numeric[k]:
            types[name] = pa.float64()
        else:
            types[name] = pa.string()
    return pacsv.ConvertOptions(
        column_types=types,
        include_columns=layout.names,
        decimal_point="," if layout.decimal_comma else ".",
        strings_can_be_null=True,
        quoted_strings_can_be_null=True,
    )


@dataclass
class _Clock:
    """Turns the time column (or the row index) of successive batches into ``time_ns``."""

    layout: Layout
    time_k: int | None
    rate_hz: float | None
    reference: bytes = TIME_RELATIVE
    first: float | None = None
    rows: int = 0

    def times(self, batch: pa.RecordBatch, path: Path) -> np.ndarray:
        n = batch.num_rows
        lvm = self.layout.lvm
        if self.time_k is not None:
            column = batch.column(self.layout.names[self.time_k])
            if self.layout.iso[self.time_k]:
                self.reference = TIME_UNIX
                return _iso_ns(column, path)
            seconds = column.to_numpy(zero_copy_only=False).astype(np.float64)
            scale = _TIME_SCALE.get(self.layout.units[self.time_k].lower(), 1e9)
            if self.layout.names[self.time_k].lower() == "time_ns":
                scale = 1.0
        elif lvm and (lvm.get("Delta_X") or [""])[0]:
            x0 = float((lvm.get("X0") or ["0"])[0].replace(",", "."))
            dx = float(lvm["Delta_X"][0].replace(",", "."))
            seconds, scale = x0 + dx * np.arange(self.rows, self.rows + n, dtype=np.float64), 1e9
        else:
            seconds, scale = (
                np.arange(self.rows, self.rows + n, dtype=np.float64) / float(self.rate_hz or 1),
                1e9,
            )
        self.rows += n
        return self._absolute(seconds, scale)

    def _absolute(self, values: np.ndarray, scale: float) -> np.ndarray:
        lvm = self.layout.lvm
        name = self.layout.names[self.time_k].lower() if self.time_k is not None else ""
        if lvm and scale == 1e9:
            absolute = (lvm.get("Time_Pref") or [""])[0].lower() == "absolute"
            if absolute and len(values) and values[0] >= 1e8:
                self.reference = TIME_UNIX
                return np.rint((values - TDMS_EPOCH_TO_UNIX_S) * 1e9).astype(np.int64)
            start = _lvm_start_ns(lvm)
            if start is not None:
                self.reference = TIME_UNIX
                return start + np.rint(values * 1e9).astype(np.int64)
        if "epoch" in name or "unix" in name:
            self.reference = TIME_UNIX
            return np.rint(values * scale).astype(np.int64)
        if self.first is None and len(values):
            self.first = float(values[0])
        return np.rint((values - (self.first or 0.0)) * scale).astype(np.int64)


def _iso_ns(column: pa.Array, path: Path) -> np.ndarray:
    """ISO 8601 text (``T`` or space; zone offset or none = UTC) -> Unix ns."""
    text = pc.replace_substring_regex(column, r"^(\d{4}-\d\d-\d\d) ", r"\1T")
    zoned = pc.any(pc.match_substring_regex(text, r"(Z|[+-]\d\d:?\d\d)$")).as_py()
    try:
        stamps = pc.cast(text, pa.timestamp("ns", tz="UTC") if zoned else pa.timestamp("ns"))
    except pa.ArrowInvalid as exc:
        raise CorruptRecord(path, NAME, f"cannot parse the ISO timestamps: {exc}") from exc
    return pc.cast(stamps, pa.int64()).to_numpy(zero_copy_only=False)


_CHECK_BYTES = 16 << 20


def _is_utf8(handle: io.BufferedIOBase) -> bool:
    """Whether the rest of ``handle`` is valid UTF-8 (ASCII blocks pass at memory speed; the
    position is left at the end)."""
    decoder = codecs.getincrementaldecoder("utf-8")()
    try:
        while block := handle.read(_CHECK_BYTES):
            if not (block.isascii() and not decoder.getstate()[0]):
                decoder.decode(block)
        decoder.decode(b"", final=True)
    except UnicodeDecodeError:
        return False
    return True


class _Utf8Lines(io.RawIOBase):
    """The lines of ``handle`` (from its position) that are valid UTF-8; the others are dropped and
    listed in ``dropped`` as ``line <number in the file>: <first bytes>``."""

    def __init__(self, handle: io.BufferedIOBase, first_line: int) -> None:
        super().__init__()
        self._handle = handle
        self._buffer = bytearray()
        self._number = first_line - 1
        self.dropped: list[str] = []

    def readable(self) -> bool:
        return True

    def readinto(self, target: bytearray | memoryview) -> int:  # type: ignore[override]
        while len(self._buffer) < len(target):
            line = self._handle.readline()
            if not line:
                break
            self._number += 1
            try:
                line.decode("utf-8")
            except UnicodeDecodeError:
                self.dropped.append(f"line {self._number}: {line[:60]!r}")
                continue
            self._buffer += line
        size = min(len(target), len(self._buffer))
        target[:size] = self._buffer[:size]
        del self._buffer[:size]
        return size


def _data_source(handle: io.BufferedIOBase, offset: int) -> io.BufferedIOBase | _Utf8Lines:
    """``handle`` at the data (``offset``, bytes) when the data is UTF-8 (the fast path), else a
    :class:`_Utf8Lines` over it that skips the lines that are not."""
    handle.seek(offset)
    if _is_utf8(handle):
        handle.seek(offset)
        return handle
    handle.seek(0)
    first_line = handle.read(offset).count(b"\n") + 1
    return _Utf8Lines(handle, first_line)


def read(path: Path, ctx: ReadContext) -> Iterator[Chunk]:
    """Yield the file as one stream named after the file stem (see the module docstring)."""
    path = Path(path)
    layout = detect_layout(path)
    time_k = _time_column(layout)
    rate_hz = ctx.options.get("csv", {}).get("sample_rate_hz")
    has_lvm_x = bool(layout.lvm and (layout.lvm.get("Delta_X") or [""])[0])
    if time_k is None and not has_lvm_x and not rate_hz:
        raise UnsupportedFile(
            path, NAME, "no time column found: set sample_rate_hz in the [csv] section of the configuration"
        )
    dropped = _Dropped(_header_lines(path, layout.data_offset))
    clock = _Clock(layout, time_k, rate_hz)
    fields = None
    with path.open("rb") as handle:
        for batch in _batches(path, handle, layout, time_k, ctx, dropped):
            if batch.num_rows == 0:
                continue
            times = clock.times(batch, path)
            if fields is None:
                fields = _fields(layout, time_k, batch)
            arrays = [pa.array(times, pa.int64())] + [
                batch.column(name) for k, name in enumerate(layout.names) if k != time_k
            ]
            schema = pa.schema(fields, metadata={TIME_REFERENCE_KEY: clock.reference})
            dropped.kept += batch.num_rows
            dropped.last_time_ns = int(times[-1])
            yield Chunk(path.stem, pa.Table.from_arrays(arrays, schema=schema))
    notice = dropped.notice(path, _cut_last_line(path, dropped.fields))
    if notice is not None:
        ctx.notices.append(notice)


@dataclass
class _Dropped:
    """Rows of one text file that were left out, and the rows kept (for the file's :class:`Loss`).

    Attributes:
        header_lines: lines of the file before the data (to turn data row numbers into line numbers).
        kept: rows read.
        last_time_ns: ``time_ns`` of the last row read.
        fields: (line number, text) of the rows with the wrong number of fields.
        not_utf8: ``line N: bytes`` of the rows that are not UTF-8 (see :class:`_Utf8Lines`).
        values: rows with a value that is not a number in a numeric column, and up to 3 examples.
    """

    header_lines: int
    kept: int = 0
    last_time_ns: int | None = None
    fields: list[tuple[int, str]] = field(default_factory=list)
    not_utf8: list[str] = field(default_factory=list)
    values: int = 0
    value_examples: list[str] = field(default_factory=list)

    def wrong_fields(self, row: pacsv.InvalidRow) -> str:
        """pyarrow's handler of a row with the wrong number of fields: keep its line, skip it."""
        line = self.header_lines + row.number if row.number and row.number > 0 else 0
        self.fields.append((line, row.text))
        return "skip"

    def notice(self, path: Path, cut_line: int | None) -> Notice | None:
        """One notice with the file's loss: rows dropped are known (``expected`` = kept + dropped), a last
        line cut short leaves how many rows followed unknown (``expected`` = None)."""
        middle = [(n, t) for n, t in self.fields if n != cut_line or cut_line is None]
        parts = []
        if self.not_utf8:
            parts.append(f"skipped {len(self.not_utf8)} rows that are not UTF-8 text: {self.not_utf8[:3]}")
        if middle:
            shown = [f"line {n}: {t[:60]!r}" if n else repr(t[:60]) for n, t in middle[:3]]
            parts.append(f"dropped {len(middle)} rows with the wrong number of fields: {shown}")
        if self.values:
            parts.append(
                f"dropped {self.values} rows with values that are not numbers: {self.value_examples}"
            )
        if cut_line is not None:
            text = next(t for n, t in self.fields if n == cut_line)
            when = (
                f"; the last row read is at time_ns {self.last_time_ns}"
                if self.last_time_ns is not None
                else ""
            )
            parts.append(
                f"the last line {cut_line} is cut short ({text[:60]!r}: the wrong number of fields), "
                f"dropped{when}"
            )
        if not parts:
            return None
        lost = len(self.not_utf8) + len(middle) + self.values
        loss = Loss("rows", self.kept, None if cut_line is not None else self.kept + lost, path.stem)
        return Notice(path, NAME, f"{'; '.join(parts)} ({loss.describe()})", loss)


def _header_lines(path: Path, offset: int) -> int:
    """Lines of the file before byte ``offset`` (the data start; within the 256 KB layout sample)."""
    with path.open("rb") as handle:
        return handle.read(offset).count(b"\n")


def _cut_last_line(path: Path, wrong: list[tuple[int, str]]) -> int | None:
    """The line number of the last line when it is cut short: the file does not end with a newline and
    its last line is the last row with the wrong number of fields; else None."""
    if not wrong:
        return None
    size = path.stat().st_size
    with path.open("rb") as handle:
        handle.seek(max(0, size - 4096))
        tail = handle.read()
    if not tail or tail.endswith(b"\n"):
        return None
    last = tail.rsplit(b"\n", 1)[-1].decode("utf-8", errors="replace").rstrip("\r")
    line, text = wrong[-1]
    return line if text.rstrip("\r") == last else None


def _batches(
    path: Path,
    handle: io.BufferedIOBase,
    layout: Layout,
    time_k: int | None,
    ctx: ReadContext,
    dropped: _Dropped,
) -> Iterator[pa.RecordBatch]:
    """The typed record batches of the data. When a value does not parse (a damaged byte), the data are
    read again as text from the start, the rows already given skipped, and from there each batch is
    checked: rows with a value that is not a number in a numeric column are dropped and counted."""
    names = [*layout.names, "__trailer__"] if layout.drop_last else layout.names
    block = int(min(max(layout.line_bytes * max(1, ctx.chunk_rows), 1 << 16), 1 << 28))
    read_opts = pacsv.ReadOptions(column_names=names, block_size=block, use_threads=False)
    parse_opts = pacsv.ParseOptions(delimiter=layout.delimiter, invalid_row_handler=dropped.wrong_fields)
    convert = _convert_options(layout, time_k)
    given = 0
    source = _data_source(handle, layout.data_offset)
    try:
        for batch in pacsv.open_csv(source, read_opts, parse_opts, convert):
            given += batch.num_rows
            yield batch
        _keep_not_utf8(source, dropped)
        return
    except pa.ArrowInvalid as exc:
        if "conversion error" not in str(exc):
            raise CorruptRecord(path, NAME, f"cannot parse the data: {exc}") from exc
    dropped.fields.clear()
    source = _data_source(handle, layout.data_offset)
    as_text = pacsv.ConvertOptions(
        column_types={name: pa.string() for name in layout.names},
        include_columns=layout.names,
        strings_can_be_null=True,
        quoted_strings_can_be_null=True,
    )
    try:
        for batch in pacsv.open_csv(source, read_opts, parse_opts, as_text):
            checked = _checked(batch, convert.column_types, layout.decimal_comma, dropped)
            skip = min(given, checked.num_rows)
            given -= skip
            yield checked.slice(skip)
    except pa.ArrowInvalid as exc:
        raise CorruptRecord(path, NAME, f"cannot parse the data: {exc}") from exc
    _keep_not_utf8(source, dropped)


def _keep_not_utf8(source: io.BufferedIOBase | _Utf8Lines, dropped: _Dropped) -> None:
    if isinstance(source, _Utf8Lines):
        dropped.not_utf8 = list(source.dropped)


def _checked(
    batch: pa.RecordBatch, types: dict[str, pa.DataType], decimal_comma: bool, dropped: _Dropped
) -> pa.RecordBatch:
    """A text batch cast to ``types``, without the rows that have a value of a numeric column that is
    not a number (counted in ``dropped``)."""
    numeric = [n for n in batch.schema.names if n in types and types[n] != pa.string()]
    masks = {name: _parses(batch.column(name), types[name], decimal_comma) for name in numeric}
    good = np.logical_and.reduce([*masks.values(), np.ones(batch.num_rows, dtype=bool)])
    bad = np.flatnonzero(~good)
    for row in bad[: max(0, 3 - len(dropped.value_examples))]:
        name = next(n for n, mask in masks.items() if not mask[row])
        dropped.value_examples.append(f"{name}={batch.column(name)[int(row)].as_py()!r}"[:80])
    dropped.values += len(bad)
    kept = batch.filter(pa.array(good)) if len(bad) else batch
    arrays = [
        _cast(kept.column(n), types[n], decimal_comma) if n in numeric else kept.column(n)
        for n in kept.schema.names
    ]
    return pa.RecordBatch.from_arrays(arrays, names=kept.schema.names)


def _cast(column: pa.Array, type_: pa.DataType, decimal_comma: bool) -> pa.Array:
    text = pc.replace_substring(column, ",", ".") if decimal_comma else column
    return pc.cast(pc.utf8_trim_whitespace(text), type_)


def _parses(column: pa.Array, type_: pa.DataType, decimal_comma: bool) -> np.ndarray:
    """Per value: null, or text that casts to ``type_``. Values that do not look like a number of the
    type (:data:`_LOOKS_INTEGER` / :data:`_LOOKS_FLOAT`) are each tried with pyarrow's cast; the others
    are cast with the whole column."""
    pattern = _LOOKS_INTEGER if pa.types.is_integer(type_) else _LOOKS_FLOAT
    text = pc.replace_substring(column, ",", ".") if decimal_comma else column
    looks = pc.fill_null(pc.match_substring_regex(text, pattern, ignore_case=True), True)
    ok = np.asarray(looks.to_numpy(zero_copy_only=False), dtype=bool)
    for k in np.flatnonzero(~ok):
        try:
            _cast(pa.array([column[int(k)].as_py()], pa.string()), type_, decimal_comma)
            ok[k] = True
        except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
            pass
    return ok


def _fields(layout: Layout, time_k: int | None, batch: pa.RecordBatch) -> list[pa.Field]:
    source = layout.sources[time_k] if time_k is not None else ""
    out = [pa.field(TIME_COLUMN, pa.int64(), metadata={UNIT_KEY: b"ns", SOURCE_CHANNEL_KEY: source.encode()})]
    for k, name in enumerate(layout.names):
        if k == time_k:
            continue
        meta = {UNIT_KEY: layout.units[k].encode(), SOURCE_CHANNEL_KEY: layout.sources[k].encode()}
        out.append(pa.field(name, batch.schema.field(name).type, metadata=meta))
    return out


# ``.txt`` is read only by content (a numeric table): a readme or notes file is skipped, not failed
READER = Reader(name=NAME, suffixes=(".csv", ".lvm"), can_read=can_read, read=read, version=VERSION)
