"""Ingest every input of one run folder into a staging folder of the canonical dataset."""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import pyarrow as pa

from ingest.can.accounting import dbc_table, unmatched_table
from ingest.errors import ReaderCrashed
from ingest.model import (
    CAN_DECODING_DBC_STREAM,
    CAN_DECODING_UNMATCHED_STREAM,
    CanDecoding,
    Notice,
    ReadContext,
)
from ingest.reader_process import ReadRequest, ReadResult, prestart, read_isolated
from ingest.registry import READERS_ENV, SIDE_FILE_SUFFIXES, reader_for, run_entries
from ingest.writer import SourceInfo, file_sha256, stamp_schema, stream_name, write_table

NO_LOG_FILES = "no log files in the run folder (nothing to ingest)"

#: ``progress(file name relative to the run folder, fraction 0..1 of that file read)``
FileProgress = Callable[[str, float], None]


@dataclass(frozen=True)
class SourceResult:
    """What became of one input: ``status`` is ``ingested``, ``failed``, ``skipped`` or ``side``
    (a DBC used to decode others)."""

    relative_name: str
    status: str
    reader: str = ""
    sha256: str = ""
    rows: tuple[tuple[str, int], ...] = ()
    error: str = ""
    seconds: float = 0.0


@dataclass
class RunIngest:
    """Result of ingesting one run folder.

    Attributes:
        dbc_files: every DBC the run's CAN logs were decoded with, in the order of precedence.
        can_decoding: the accounting of each CAN log ingested (also written as the
            ``can_decoding.dbc`` and ``can_decoding.unmatched`` streams).
    """

    run_id: str
    sources: list[SourceResult] = field(default_factory=list)
    notices: list[Notice] = field(default_factory=list)
    dbc_files: tuple[Path, ...] = ()
    can_decoding: list[CanDecoding] = field(default_factory=list)

    @property
    def failures(self) -> list[SourceResult]:
        return [s for s in self.sources if s.status == "failed"]


def ingest_run_files(
    run_dir: Path,
    run_id: str,
    staging: Path,
    extra_dbc: tuple[Path, ...] = (),
    options: dict[str, dict[str, Any]] | None = None,
    progress: FileProgress | None = None,
) -> RunIngest:
    """Read every input of ``run_dir`` with its reader and write its streams into ``staging``.

    A file that fails leaves no output and is reported; the other files still ingest. DBC files of
    the run folder, then ``extra_dbc`` (LOGDIR's, the config's), decode every CAN log of the run; a
    message id the run's own DBC defines is decoded with it. ``progress`` is called with the relative
    name of the file being read and the fraction read, increasing, 1.0 when the file is done.
    A run folder with no input but DBC files gets the notice :data:`NO_LOG_FILES`.
    """
    entries = run_entries(run_dir)
    dbcs = _unique(tuple(p for p in entries if p.suffix.lower() in SIDE_FILE_SUFFIXES) + tuple(extra_dbc))
    ctx = ReadContext(dbc_paths=dbcs, options=dict(options or {}))
    result = RunIngest(run_id, dbc_files=dbcs)
    if not any(p.suffix.lower() not in SIDE_FILE_SUFFIXES for p in entries):
        result.notices.append(Notice(run_dir, "ingest", NO_LOG_FILES))
    else:
        prestart()  # its start overlaps with choosing the readers and hashing the first file
    for path in entries:
        relative = path.name if path == run_dir else str(path.relative_to(run_dir))
        if path.suffix.lower() in SIDE_FILE_SUFFIXES:
            result.sources.append(SourceResult(relative, "side", sha256=file_sha256(path)))
            continue
        reader = reader_for(path)
        if reader is None:
            result.sources.append(SourceResult(relative, "skipped", error="no reader knows this file"))
            continue
        _start_file(ctx, relative, progress)
        started = time.perf_counter()
        sha = file_sha256(path)
        request = ReadRequest(
            path,
            relative,
            reader.name,
            sha,
            run_id,
            staging,
            ctx.dbc_paths,
            ctx.options,
            ctx.chunk_rows,
            os.environ.get(READERS_ENV, ""),
            report_progress=ctx.progress is not None,
        )
        try:
            read = read_isolated(request, ctx.progress)
        except ReaderCrashed as exc:
            read = ReadResult(error=str(exc))
        ctx.notices.extend(read.notices)
        seconds = time.perf_counter() - started
        if read.error:
            result.sources.append(
                SourceResult(relative, "failed", reader.name, sha, error=read.error, seconds=seconds)
            )
            continue
        result.sources.append(
            SourceResult(
                relative, "ingested", reader.name, sha, tuple(sorted(read.rows.items())), seconds=seconds
            )
        )
        ctx.can_decoding[:] = read.can_decoding
        source = SourceInfo(path, relative, sha, reader.name, reader.version)
        _finish_file(ctx, source, staging, result)
    ctx.progress = None
    result.notices.extend(ctx.notices)
    return result


def _unique(paths: tuple[Path, ...]) -> tuple[Path, ...]:
    """``paths`` without repeats of one file (the first place it is given is kept)."""
    seen: set[Path] = set()
    kept = []
    for path in paths:
        key = path.resolve()
        if key not in seen:
            seen.add(key)
            kept.append(path)
    return tuple(kept)


def _start_file(ctx: ReadContext, relative: str, progress: FileProgress | None) -> None:
    """Point the context's per-file state (progress hook, CAN accounting) at the file ``relative``."""
    ctx.can_decoding.clear()
    if progress is None:
        ctx.progress = None
        return
    last = -1.0

    def report(fraction: float) -> None:
        nonlocal last
        if fraction > last:
            last = fraction
            progress(relative, fraction)

    ctx.progress = report


def _finish_file(ctx: ReadContext, source: SourceInfo, staging: Path, result: RunIngest) -> None:
    """After a file ingested: progress 1.0, and its CAN accounting written and kept in ``result``."""
    ctx.report_progress(1.0, 1.0)
    for decoding in ctx.can_decoding:
        decoding = replace(decoding, source_file=source.relative_name)
        _write_decoding(staging, source, result.run_id, decoding)
        result.can_decoding.append(decoding)
    ctx.can_decoding.clear()


def _write_decoding(staging: Path, source: SourceInfo, run_id: str, decoding: CanDecoding) -> None:
    """``stream=can_decoding.dbc/<source>.parquet`` and ``stream=can_decoding.unmatched/...``."""
    for stream, table in (
        (CAN_DECODING_DBC_STREAM, dbc_table(decoding)),
        (CAN_DECODING_UNMATCHED_STREAM, unmatched_table(decoding)),
    ):
        schema = stamp_schema(table.schema, source, run_id, stream)
        stamped = pa.Table.from_arrays(table.columns, schema=schema)
        write_table(staging, stream, stream_name(source.relative_name), stamped)
