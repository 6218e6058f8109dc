"""Ingest every input of one run folder into a staging folder of the canonical dataset."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ingest.errors import IngestError
from ingest.model import Notice, ReadContext
from ingest.registry import SIDE_FILE_SUFFIXES, reader_for, run_entries
from ingest.writer import SourceInfo, SourceWriter, file_sha256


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
    """Result of ingesting one run folder."""

    run_id: str
    sources: list[SourceResult] = field(default_factory=list)
    notices: list[Notice] = field(default_factory=list)

    @property
    def failures(self) -> list[SourceResult]:
        return [s for s in self.sources if s.status == "failed"]


def ingest_run_files(
    run_dir: Path,
    run_id: str,
    staging: Path,
    extra_dbc: tuple[Path, ...] = (),
    options: dict[str, dict[str, Any]] | None = None,
) -> RunIngest:
    """Read every input of ``run_dir`` with its reader and write its streams into ``staging``.

    A file that fails leaves no output and is reported; the other files still ingest. DBC files of
    the run folder (and ``extra_dbc``) decode every CAN log of the run.
    """
    entries = run_entries(run_dir)
    dbcs = tuple(p for p in entries if p.suffix.lower() in SIDE_FILE_SUFFIXES) + tuple(extra_dbc)
    ctx = ReadContext(dbc_paths=dbcs, options=dict(options or {}))
    result = RunIngest(run_id)
    for path in entries:
        relative = path.name if path == run_dir else str(path.relative_to(run_dir))
        if path.suffix.lower() in SIDE_FILE_SUFFIXES:
            result.sources.append(SourceResult(relative, "side", sha256=file_sha256(path)))
            continue
        reader = reader_for(path)
        if reader is None:
            result.sources.append(SourceResult(relative, "skipped", error="no reader knows this file"))
            continue
        started = time.perf_counter()
        sha = file_sha256(path)
        writer = SourceWriter(staging, SourceInfo(path, relative, sha, reader.name, reader.version), run_id)
        try:
            for chunk in reader.read(path, ctx):
                writer.write(chunk)
            rows = writer.commit()
        except Exception as exc:  # one bad file must not stop the others; a library's own error is reported
            writer.abort()
            message = (
                str(exc)
                if isinstance(exc, IngestError)
                else (f"{path} ({reader.name} reader): unexpected {type(exc).__name__}: {exc}")
            )
            result.sources.append(
                SourceResult(
                    relative, "failed", reader.name, sha, error=message, seconds=time.perf_counter() - started
                )
            )
            continue
        except BaseException:
            writer.abort()
            raise
        result.sources.append(
            SourceResult(
                relative,
                "ingested",
                reader.name,
                sha,
                tuple(sorted(rows.items())),
                seconds=time.perf_counter() - started,
            )
        )
    result.notices.extend(ctx.notices)
    return result
