"""The canonical dataset writer: chunks -> ``ingested/run=<run>/stream=<stream>/<source>.parquet``.

A run is written into a hidden staging folder and swapped into place when complete; each source
file's streams are written to temporary files that become visible (inside the staging folder) only
when the whole source has been read. A source that fails leaves nothing behind, and a crash at any
moment leaves the previous complete run folder (or none). Output bytes depend only on the inputs.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from ingest.errors import IngestError
from ingest.model import SOURCE_CHANNEL_KEY, TIME_COLUMN, TIME_REFERENCE_KEY, TIME_UNIX, UNIT_KEY, Chunk

_UNSAFE = re.compile(r"[^A-Za-z0-9_.-]")
# zstd level 1: within 1.4x of level 3's size on CAN payloads at a third of the time; dictionary
# encoding only for text columns (on payload bytes and measurements it costs time and saves nothing)
PARQUET_OPTIONS = {"compression": "zstd", "compression_level": 1}
ROW_GROUP_ROWS = 1_000_000


def stream_name(raw: str) -> str:
    """Canonical stream name: a topic loses its leading ``/`` and ``/`` becomes ``.``; characters
    outside ``A-Za-z0-9_.-`` become ``_``."""
    name = raw.lstrip("/").replace("/", ".") if raw.startswith("/") else raw
    return _UNSAFE.sub("_", name) or "_"


def file_sha256(path: Path) -> str:
    """SHA-256 of a file, or of a folder (its files' relative names and contents, sorted)."""
    digest = hashlib.sha256()
    files = [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())
    for item in files:
        if path.is_dir():
            digest.update(str(item.relative_to(path)).encode() + b"\0")
        with open(item, "rb") as stream:
            for block in iter(lambda: stream.read(1 << 20), b""):
                digest.update(block)
    return digest.hexdigest()


@dataclass(frozen=True)
class SourceInfo:
    """Provenance of one input, stamped on every column it produced."""

    path: Path
    relative_name: str  # path relative to the run folder
    sha256: str
    reader: str
    reader_version: str

    def field_metadata(self) -> dict[bytes, bytes]:
        return {
            b"source_file": self.relative_name.encode(),
            b"source_sha256": self.sha256.encode(),
            b"reader": self.reader.encode(),
            b"reader_version": self.reader_version.encode(),
        }


def stamp_schema(schema: pa.Schema, source: SourceInfo, run_id: str, stream: str) -> pa.Schema:
    """Add provenance (and defaults for unit / source channel) to every field and to the schema."""
    extra = source.field_metadata()
    fields = []
    for item in schema:
        meta = dict(item.metadata or {})
        meta.setdefault(UNIT_KEY, b"ns" if item.name == TIME_COLUMN else b"")
        meta.setdefault(SOURCE_CHANNEL_KEY, item.name.encode())
        meta.update(extra)
        fields.append(item.with_metadata(meta))
    meta = dict(schema.metadata or {})
    meta.setdefault(TIME_REFERENCE_KEY, TIME_UNIX)
    meta.update(extra)
    meta[b"run"] = run_id.encode()
    meta[b"stream"] = stream.encode()
    return pa.schema(fields, metadata=meta)


def _parquet_writer(path: Path, schema: pa.Schema) -> pq.ParquetWriter:
    text = [f.name for f in schema if pa.types.is_string(f.type) or pa.types.is_large_string(f.type)]
    return pq.ParquetWriter(path, schema, use_dictionary=text or False, **PARQUET_OPTIONS)


@dataclass
class _OpenStream:
    tmp_path: Path
    final_path: Path
    writer: pq.ParquetWriter
    schema: pa.Schema
    rows: int = 0


@dataclass
class SourceWriter:
    """Writes the chunks of one source into the staging folder; ``commit`` makes them visible."""

    staging: Path
    source: SourceInfo
    run_id: str
    _open: dict[str, _OpenStream] = field(default_factory=dict)

    def write(self, chunk: Chunk) -> None:
        name = stream_name(chunk.stream)
        table = chunk.table
        if table.num_columns == 0 or table.schema.names[0] != TIME_COLUMN:
            raise IngestError(
                self.source.path,
                self.source.reader,
                f"stream {chunk.stream!r}: first column must be {TIME_COLUMN}",
            )
        current = self._open.get(name)
        if current is None:
            schema = stamp_schema(table.schema, self.source, self.run_id, name)
            folder = self.staging / f"stream={name}"
            folder.mkdir(parents=True, exist_ok=True)
            final = folder / f"{stream_name(self.source.relative_name)}.parquet"
            tmp = folder / f".{final.name}.tmp"
            current = _OpenStream(tmp, final, _parquet_writer(tmp, schema), schema)
            self._open[name] = current
        if table.schema.names != current.schema.names or table.schema.types != current.schema.types:
            raise IngestError(
                self.source.path,
                self.source.reader,
                f"stream {chunk.stream!r} changed its columns within the file",
            )
        table = pa.Table.from_arrays(table.columns, schema=current.schema)
        current.writer.write_table(table, row_group_size=ROW_GROUP_ROWS)
        current.rows += table.num_rows

    def rows(self) -> dict[str, int]:
        """Rows written so far per stream (nothing is closed or made visible)."""
        return {name: item.rows for name, item in self._open.items()}

    def commit(self) -> dict[str, int]:
        """Close every stream and move it into place; returns rows per stream."""
        rows = {}
        for name, item in self._open.items():
            item.writer.close()
            os.replace(item.tmp_path, item.final_path)
            rows[name] = item.rows
        self._open.clear()
        return rows

    def abort(self) -> None:
        """Drop everything this source wrote."""
        for item in self._open.values():
            try:
                item.writer.close()
            finally:
                item.tmp_path.unlink(missing_ok=True)
        self._open.clear()


def staging_folder(ingested_dir: Path, run_id: str) -> Path:
    """A fresh hidden staging folder for ``run_id`` next to its final folder."""
    staging = ingested_dir / f".staging-run={run_id}-{os.getpid()}"
    if staging.exists():
        shutil.rmtree(staging)
    staging.mkdir(parents=True)
    return staging


def swap_in(staging: Path, final: Path) -> Path:
    """Replace the folder ``final`` by the complete folder ``staging`` (renames on one file
    system); the old folder is removed after, and left-overs of an interrupted swap with it."""
    old = final.with_name(f".old-{final.name}-{os.getpid()}")
    if final.exists():
        final.rename(old)
    staging.rename(final)
    for stale in final.parent.glob(f".old-{final.name}-*"):
        shutil.rmtree(stale, ignore_errors=True)
    return final


def publish_run(staging: Path, ingested_dir: Path, run_id: str) -> Path:
    """Swap the staging folder into ``run=<run_id>``."""
    return swap_in(staging, ingested_dir / f"run={run_id}")


def write_batches(
    staging: Path, stream: str, file_name: str, schema: pa.Schema, batches: Iterable[pa.RecordBatch]
) -> Path:
    """Write a derived stream batch by batch into the staging folder atomically."""
    folder = staging / f"stream={stream_name(stream)}"
    folder.mkdir(parents=True, exist_ok=True)
    final = folder / f"{file_name}.parquet"
    tmp = folder / f".{final.name}.tmp"
    try:
        with _parquet_writer(tmp, schema) as writer:
            for batch in batches:
                writer.write_batch(batch, row_group_size=ROW_GROUP_ROWS)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, final)
    return final


def write_table(staging: Path, stream: str, file_name: str, table: pa.Table) -> Path:
    """Write a derived table (roles, clock offsets) into the staging folder atomically."""
    folder = staging / f"stream={stream_name(stream)}"
    folder.mkdir(parents=True, exist_ok=True)
    final = folder / f"{file_name}.parquet"
    tmp = folder / f".{final.name}.tmp"
    with _parquet_writer(tmp, table.schema) as writer:
        writer.write_table(table, row_group_size=ROW_GROUP_ROWS)
    os.replace(tmp, final)
    return final
