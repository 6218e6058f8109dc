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
Rows with the wrong number of fields (a truncated last line) are dropped with a notice.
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
    for delimiter in ("\t", ";", ","):
        counts = [len(line.split(delimiter)) for line in lines]
        if counts and min(counts) > 1 and len(set(counts)) == 1 and _is_data(lines[0].split(delimiter)):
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
    bad_rows: list[str] = []

    def skip(row: pacsv.InvalidRow) -> str:
        bad_rows.append(f"line {row.number}: {row.text[:60]!r}" if row.number else repr(row.text[:60]))
        return "skip"

    names = [*layout.names, "__trailer__"] if layout.drop_last else layout.names
    block = int(min(max(layout.line_bytes * max(1, ctx.chunk_rows), 1 << 16), 1 << 28))
    read_opts = pacsv.ReadOptions(column_names=names, block_size=block, use_threads=False)
    parse_opts = pacsv.ParseOptions(delimiter=layout.delimiter, invalid_row_handler=skip)
    clock = _Clock(layout, time_k, rate_hz)
    fields = None
    with path.open("rb") as handle:
        source = _data_source(handle, layout.data_offset)
        try:
            reader = pacsv.open_csv(source, read_opts, parse_opts, _convert_options(layout, time_k))
            for batch in reader:
                if batch.num_rows == 0:
                    continue
                times = clock.times(batch, path)
                if fields is None:
                    fields = _fields(layout, time_k, batch)
                arrays = [pa.array(times, pa.int64())] + [
                    batch.column(name) for k, name in enumerate(layout.names) if k != time_k
                ]
                schema = pa.schema(fields, metadata={TIME_REFERENCE_KEY: clock.reference})
                yield Chunk(path.stem, pa.Table.from_arrays(arrays, schema=schema))
        except pa.ArrowInvalid as exc:
            raise CorruptRecord(path, NAME, f"cannot parse the data: {exc}") from exc
    if bad_rows:
        ctx.notices.append(
            Notice(
                path, NAME, f"dropped {len(bad_rows)} rows with the wrong number of fields: {bad_rows[:3]}"
            )
        )
    if isinstance(source, _Utf8Lines) and source.dropped:
        dropped = source.dropped
        ctx.notices.append(
            Notice(path, NAME, f"skipped {len(dropped)} rows that are not UTF-8 text: {dropped[:3]}")
        )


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
