"""CAN bus logs: Vector BLF and ASC, PEAK TRC, candump ``-L`` logs and CAN-frame CSV files.

Each reader yields the frames as ``can_raw`` chunks of at most ``ctx.chunk_rows`` rows (columns of
``ingest.model.CAN_RAW_SCHEMA``, every frame as logged, in file order) and, when the run has DBC
files (``ctx.dbc_paths``), after each of them the decoded message streams of its frames (with the
frames' ``bus``). At the end of the file the accounting of its decoding (frames per bus, frames each
DBC decoded, ids no DBC knows) goes to ``ctx.can_decoding``. The text readers tell
``ctx.report_progress`` the bytes parsed after every 8 MiB block. ``bus``
is the channel number as the file writes it: BLF / ASC / TRC / CSS CSV channels are 1-based
(``CAN 1`` -> 1), candump's is the trailing number of the interface name (``can0`` -> 0), SavvyCAN's
``Bus`` column is written 0-based and kept so. Damaged files: frames before the damage are kept and
a :class:`~ingest.model.Notice` with a :class:`~ingest.model.Loss` counts what was lost, against
what the file announces: BLF objects against the header's object count, TRC records against their
message numbers, ASC / candump / CSV frames one per damaged record line, ``expected`` None where
the file was cut off and announces no count (an ASC without ``End TriggerBlock``, a BLF whose
writer never completed its header). A clean file gets no loss. Without any frame an
:class:`~ingest.errors.IngestError` subclass is raised.
"""

from __future__ import annotations

import re
import struct
import zlib
from collections.abc import Callable, Iterator
from pathlib import Path

import pyarrow as pa

from ingest.can.asc import read_asc
from ingest.can.blf import MAGIC, read_blf
from ingest.can.dbc import LogDecoding
from ingest.can.frames import Progress, rechunk
from ingest.can.text_logs import read_can_csv, read_candump, read_trc, sniff_csv
from ingest.errors import CorruptRecord
from ingest.model import CAN_RAW_STREAM, Chunk, Loss, Notice, ReadContext, Reader
from ingest.readers.sniff import starts_with

VERSION = "tirepipe-can 1.0"
_SNIFF_BYTES = 4096

Parser = Callable[..., Iterator[pa.Table]]  # (path, notify, reader[, progress=]) -> can_raw tables

_ASC_LINE = re.compile(r"^\s*\d+\.\d+\s+(\d+\s+(\S+\s+(Rx|Tx)\b|ErrorFrame)|CANFD\s)", re.IGNORECASE)
_ASC_HEADER = re.compile(
    r"^(date\s+\S+|base\s+(hex|dec)\b|(no\s+)?internal\s+events\s+logged)", re.IGNORECASE
)
_TRC_V1_LINE = re.compile(r"^\s*\d+\)\s+\d+(\.\d+)?\s+")
_CANDUMP_LINE = re.compile(r"^\(\d+(\.\d+)?\)\s+\S+\s+[0-9A-Fa-f]+#")


def _head_lines(path: Path, count: int = 40) -> list[str]:
    """The first non-empty lines of the first few KB (empty when the file cannot be read)."""
    try:
        with path.open("rb") as fh:
            head = fh.read(_SNIFF_BYTES)
    except OSError:
        return []
    if b"\0" in head:
        return []
    return [ln for ln in head.decode("latin-1").splitlines() if ln.strip()][:count]


def can_read_blf(path: Path) -> bool:
    """A BLF file starts with ``LOGG``."""
    return starts_with(path, MAGIC)


def can_read_asc(path: Path) -> bool:
    """ASC: a ``date`` / ``base`` / ``internal events`` header line or an ASC frame line up front."""
    return any(_ASC_HEADER.match(ln.strip()) or _ASC_LINE.match(ln) for ln in _head_lines(path))


def can_read_trc(path: Path) -> bool:
    """TRC: a ``;$FILEVERSION`` line, or ``;`` comment lines followed by ``N)`` message lines."""
    lines = _head_lines(path)
    if any(ln.startswith(";$FILEVERSION") for ln in lines):
        return True
    return bool(lines) and lines[0].startswith(";") and any(_TRC_V1_LINE.match(ln) for ln in lines)


def can_read_candump(path: Path) -> bool:
    """candump ``-L``: the first line is ``(seconds) interface id#data``."""
    lines = _head_lines(path, 1)
    return bool(lines) and bool(_CANDUMP_LINE.match(lines[0].strip()))


def can_read_can_csv(path: Path) -> bool:
    """A CSV whose header is one of the CAN-frame dialects (not a DAQ CSV of numeric channels)."""
    lines = _head_lines(path, 64)
    return bool(lines) and sniff_csv("\n".join(lines)) is not None


def _guarded(path: Path, name: str, tables: Iterator[pa.Table]) -> Iterator[pa.Table]:
    """``tables``, with a parser's stray library error turned into :class:`CorruptRecord`."""
    try:
        yield from tables
    except (ValueError, IndexError, OverflowError, struct.error, zlib.error, UnicodeDecodeError) as exc:
        raise CorruptRecord(path, name, f"cannot parse the file ({type(exc).__name__}: {exc})") from exc


def _reader(
    name: str, parse: Parser, reports_progress: bool, frames_required: bool = True
) -> Callable[[Path, ReadContext], Iterator[Chunk]]:
    """The ``read`` of a CAN log format; ``reports_progress``: ``parse`` takes a ``progress`` keyword;
    ``frames_required``: a file without a single frame (0 bytes, or a header only) is a failed file
    (:class:`CorruptRecord`), not a log of 0 rows (when the parser noted why it read nothing, the
    ingest names those reasons instead)."""

    def read(path: Path, ctx: ReadContext) -> Iterator[Chunk]:
        """``can_raw`` chunks, each followed by its decoded DBC message chunks."""

        def notify(message: str, loss: Loss | None = None) -> None:
            ctx.notices.append(Notice(path, name, message, loss))

        progress: dict[str, Progress] = {"progress": ctx.report_progress} if reports_progress else {}
        decoding = LogDecoding(ctx)
        tables = _guarded(path, name, parse(path, notify, name, **progress))
        frames, first_notice = 0, len(ctx.notices)
        for table in rechunk(tables, ctx.chunk_rows):
            frames += table.num_rows
            yield Chunk(CAN_RAW_STREAM, table)
            yield from decoding.decode(table)
        if frames_required and frames == 0 and not any(n.path == path for n in ctx.notices[first_notice:]):
            raise CorruptRecord(path, name, _no_frames(path))
        decoding.finish(path)

    return read


def _no_frames(path: Path) -> str:
    """Why a CAN text log without frames failed: empty, or its header only."""
    size = path.stat().st_size
    what = "the file is empty (0 bytes)" if size == 0 else f"no CAN frame in its {size} bytes (a header only)"
    return f"{what}: not a CAN log"


BLF_READER = Reader("blf", (".blf",), can_read_blf, _reader("blf", read_blf, True, False), VERSION)
ASC_READER = Reader("asc", (".asc",), can_read_asc, _reader("asc", read_asc, True), VERSION)
TRC_READER = Reader("trc", (".trc",), can_read_trc, _reader("trc", read_trc, True), VERSION)
CANDUMP_READER = Reader(
    "candump", (".log",), can_read_candump, _reader("candump", read_candump, True), VERSION
)
# no suffix: a ``.csv`` is a CAN-frame CSV only by its header; any other CSV (empty, damaged, a DAQ
# table) goes to the generic CSV reader, which names what is wrong with it
CAN_CSV_READER = Reader("can_csv", (), can_read_can_csv, _reader("can_csv", read_can_csv, True), VERSION)

READERS = (BLF_READER, ASC_READER, TRC_READER, CANDUMP_READER, CAN_CSV_READER)
