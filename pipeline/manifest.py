"""The manifest of an OUT folder: ``OUT/manifest.sqlite`` (SQLite, WAL mode).

One row per run and stage (``ingest``, ``features``; the campaign-wide ``report`` under the run name
:data:`CAMPAIGN`) records the stage's input files (size, mtime_ns, sha256), the hash of the
configuration it used, its code version, its output files, status, error and wall-clock timings.
Wall-clock times live only here, never in the data.

A file whose size and mtime_ns are those recorded is not hashed again (the fast path), so an
unchanged folder is checked without reading its logs.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import sqlite3
import tempfile
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ingest.writer import file_sha256
from pipeline.errors import OutFolderError
from pipeline.stage_notes import StageNote, dump_notes, load_notes

MANIFEST_FILE = "manifest.sqlite"
CAMPAIGN = "*"  # the run name of campaign-wide stages (report)
STAGES = ("ingest", "features", "report")
SCHEMA_VERSION = 2

_SCHEMA = """
CREATE TABLE IF NOT EXISTS stages (
    run TEXT NOT NULL,
    stage TEXT NOT NULL,
    status TEXT NOT NULL,           -- ok | failed
    error TEXT NOT NULL DEFAULT '',
    config_hash TEXT NOT NULL,
    code_version TEXT NOT NULL,
    inputs TEXT NOT NULL,           -- JSON: name -> [size, mtime_ns, sha256]
    outputs TEXT NOT NULL,          -- JSON: name -> [size, mtime_ns, sha256]
    started_at REAL NOT NULL,       -- Unix time, s
    ended_at REAL NOT NULL,
    duration_s REAL NOT NULL,
    notes TEXT NOT NULL DEFAULT '[]', -- JSON: the stage's notes (stage_notes)
    PRIMARY KEY (run, stage)
)
"""
_COLUMNS = (
    "run, stage, status, error, config_hash, code_version, inputs, outputs, started_at, ended_at, "
    "duration_s, notes"
)
_ADD_NOTES = "ALTER TABLE stages ADD COLUMN notes TEXT NOT NULL DEFAULT '[]'"  # a version-1 manifest


@dataclass(frozen=True)
class FileState:
    size: int
    mtime_ns: int
    sha256: str

    def as_list(self) -> list:
        return [self.size, self.mtime_ns, self.sha256]


@dataclass(frozen=True)
class Fingerprint:
    """What a stage's result depends on: its input files, its configuration and its code."""

    files: Mapping[str, FileState]
    config_hash: str
    code_version: str


@dataclass(frozen=True)
class StageRow:
    run: str
    stage: str
    status: str
    error: str
    config_hash: str
    code_version: str
    inputs: dict[str, FileState]
    outputs: dict[str, FileState]
    started_at: float
    ended_at: float
    duration_s: float
    notes: tuple[StageNote, ...] = ()


def text_hash(text: str | bytes) -> str:
    return hashlib.sha256(text.encode() if isinstance(text, str) else text).hexdigest()


def code_version(folders: Iterable[Path], files: Iterable[Path] = ()) -> str:
    """Hash of the contents of every ``*.py`` under ``folders`` and of ``files``, by sorted path."""
    paths: dict[str, Path] = {}
    for folder in folders:
        for path in folder.rglob("*.py"):
            if "__pycache__" not in path.parts:
                paths[f"{folder.name}/{path.relative_to(folder).as_posix()}"] = path
    for path in files:
        paths[f"{path.parent.name}/{path.name}"] = path
    digest = hashlib.sha256()
    for name in sorted(paths):
        digest.update(name.encode() + b"\0" + paths[name].read_bytes() + b"\0")
    return digest.hexdigest()


def file_states(
    files: Mapping[str, Path], known: Mapping[str, FileState] | None = None
) -> dict[str, FileState]:
    """Size, mtime_ns and sha256 of each file; a file whose size and mtime_ns equal those in
    ``known`` keeps its known sha256 without being read."""
    known = known or {}
    states = {}
    for name in sorted(files):
        stat = files[name].stat()
        previous = known.get(name)
        if previous is not None and previous.size == stat.st_size and previous.mtime_ns == stat.st_mtime_ns:
            states[name] = previous
        else:
            states[name] = FileState(stat.st_size, stat.st_mtime_ns, file_sha256(files[name]))
    return states


def tree_files(root: Path, prefix: str = "") -> dict[str, Path]:
    """Every file under ``root`` (hidden files and folders left out), by ``prefix`` + relative path."""
    if not root.is_dir():
        return {}
    files = {}
    for path in root.rglob("*"):
        relative = path.relative_to(root)
        if any(part.startswith(".") for part in relative.parts) or not path.is_file():
            continue
        files[prefix + relative.as_posix()] = path
    return files


def _states(document: str) -> dict[str, FileState]:
    return {name: FileState(*value) for name, value in json.loads(document).items()}


def _dump(states: Mapping[str, FileState]) -> str:
    return json.dumps({k: v.as_list() for k, v in sorted(states.items())}, separators=(",", ":"))


def _compare_files(old: Mapping[str, FileState], new: Mapping[str, FileState]) -> str | None:
    added = sorted(set(new) - set(old))
    if added:
        return f"new input: {', '.join(added)}"
    removed = sorted(set(old) - set(new))
    if removed:
        return f"input removed: {', '.join(removed)}"
    changed = sorted(name for name in new if new[name].sha256 != old[name].sha256)
    if changed:
        return f"input changed: {', '.join(changed)}"
    return None


def outputs_intact(outputs: Mapping[str, FileState], root: Path) -> str | None:
    """None when every recorded output exists with its recorded size and mtime, else why not."""
    for name, state in sorted(outputs.items()):
        path = root / name
        try:
            stat = path.stat()
        except FileNotFoundError:
            return f"output missing: {name}"
        if stat.st_size != state.size or stat.st_mtime_ns != state.mtime_ns:
            return f"output changed: {name}"
    return None


@dataclass
class Manifest:
    """The manifest of one OUT folder (open it with :func:`open_manifest`)."""

    out: Path
    connection: sqlite3.Connection = field(repr=False)
    _selected: str = field(init=False, repr=False)

    def __post_init__(self) -> None:
        # a version-1 manifest opened read-only cannot gain its notes column: it reads as no note
        has_notes = "notes" in _column_names(self.connection)
        self._selected = _COLUMNS if has_notes else _COLUMNS.replace("notes", "'[]' AS notes")

    def row(self, run: str, stage: str) -> StageRow | None:
        found = self.connection.execute(
            f"SELECT {self._selected} FROM stages WHERE run = ? AND stage = ?", (run, stage)
        ).fetchone()
        return None if found is None else _row(found)

    def known_inputs(self, run: str, stage: str) -> dict[str, FileState]:
        """The recorded input states of a stage (for the fast path of :func:`file_states`)."""
        row = self.row(run, stage)
        return {} if row is None else row.inputs

    def fingerprint(
        self, run: str, stage: str, files: Mapping[str, Path], config_hash: str, version: str
    ) -> Fingerprint:
        """The fingerprint of a stage's inputs, hashing only files whose size or mtime changed."""
        return Fingerprint(file_states(files, self.known_inputs(run, stage)), config_hash, version)

    def needs(self, run: str, stage: str, fingerprint: Fingerprint) -> str | None:
        """Why the stage must run again, or None when its recorded result still holds.

        A failed stage with unchanged inputs, configuration and code stays failed (quarantined):
        running it again would fail the same way.
        """
        row = self.row(run, stage)
        if row is None:
            return "new input"
        reason = _compare_files(row.inputs, fingerprint.files)
        if reason:
            return reason
        if row.config_hash != fingerprint.config_hash:
            return "config changed"
        if row.code_version != fingerprint.code_version:
            return "code changed"
        if row.status == "ok":
            return outputs_intact(row.outputs, self.out)
        return None

    def record(
        self,
        run: str,
        stage: str,
        fingerprint: Fingerprint,
        outputs: Mapping[str, FileState],
        status: str,
        error: str,
        started_at: float,
        ended_at: float,
        duration_s: float,
        notes: Sequence[StageNote] = (),
    ) -> None:
        if status not in ("ok", "failed"):
            raise ValueError(f"status is ok or failed, got {status!r}")
        with self.connection:
            self.connection.execute(
                f"INSERT OR REPLACE INTO stages ({_COLUMNS}) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    run,
                    stage,
                    status,
                    error,
                    fingerprint.config_hash,
                    fingerprint.code_version,
                    _dump(fingerprint.files),
                    _dump(outputs),
                    started_at,
                    ended_at,
                    duration_s,
                    dump_notes(notes),
                ),
            )

    def refresh_inputs(self, run: str, stage: str, fingerprint: Fingerprint) -> None:
        """Store new mtimes of inputs found unchanged by content, so the next check skips hashing them."""
        row = self.row(run, stage)
        if row is not None and row.inputs != dict(fingerprint.files):
            with self.connection:
                self.connection.execute(
                    "UPDATE stages SET inputs = ? WHERE run = ? AND stage = ?",
                    (_dump(fingerprint.files), run, stage),
                )

    def forget(self, run: str, stage: str) -> None:
        with self.connection:
            self.connection.execute("DELETE FROM stages WHERE run = ? AND stage = ?", (run, stage))

    def status(self) -> list[StageRow]:
        """Every recorded row, by run (campaign rows last) and stage order."""
        rows = [_row(r) for r in self.connection.execute(f"SELECT {self._selected} FROM stages")]
        return sorted(rows, key=lambda r: (r.run == CAMPAIGN, r.run, STAGES.index(r.stage)))

    def close(self) -> None:
        self.connection.close()

    def __enter__(self) -> Manifest:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _row(found: tuple) -> StageRow:
    run, stage, status, error, config_hash, version, inputs, outputs, started, ended, duration, notes = found
    return StageRow(
        run,
        stage,
        status,
        error,
        config_hash,
        version,
        _states(inputs),
        _states(outputs),
        started,
        ended,
        duration,
        load_notes(notes),
    )


def open_manifest(out: Path) -> Manifest:
    """Open (creating it if needed) ``OUT/manifest.sqlite`` in WAL mode."""
    out.mkdir(parents=True, exist_ok=True)
    connection = sqlite3.connect(out / MANIFEST_FILE)
    connection.execute("PRAGMA journal_mode=WAL")
    connection.execute("PRAGMA synchronous=NORMAL")
    connection.execute(_SCHEMA)
    if "notes" not in _column_names(connection):
        connection.execute(_ADD_NOTES)
    connection.execute(f"PRAGMA user_version={SCHEMA_VERSION}")
    connection.commit()
    return Manifest(out, connection)


def open_manifest_readonly(out: Path) -> Manifest:
    """Open an existing ``OUT/manifest.sqlite`` only to read it, also on a read-only OUT.

    A WAL database is opened with ``mode=ro`` where SQLite can use (or create) its ``-wal`` and
    ``-shm`` files beside it. Where it cannot (a read-only folder): without a ``-wal`` file the last
    writer closed cleanly (its checkpoint emptied and removed the WAL), so ``immutable=1`` reads the
    main file alone; with one (a writer killed), the database and its WAL are copied to a temporary
    folder and read into memory there, so no committed row is missed.
    """
    path = (out / MANIFEST_FILE).resolve()
    connection = _try_connect(f"{path.as_uri()}?mode=ro")
    if connection is None and not Path(f"{path}-wal").exists():
        connection = _try_connect(f"{path.as_uri()}?mode=ro&immutable=1")
    if connection is None:
        connection = _copy_to_memory(path)
    if connection is None:
        raise OutFolderError(f"OUT {out}: {MANIFEST_FILE} cannot be read (not a tirepipe manifest?)")
    return Manifest(out, connection)


def _column_names(connection: sqlite3.Connection) -> list[str]:
    return [row[1] for row in connection.execute("PRAGMA table_info(stages)")]


def _try_connect(uri: str) -> sqlite3.Connection | None:
    """A connection to ``uri`` that can read the stages table, or None."""
    connection = sqlite3.connect(uri, uri=True)
    try:
        connection.execute("SELECT count(*) FROM stages").fetchone()
    except sqlite3.DatabaseError:
        connection.close()
        return None
    return connection


def _copy_to_memory(path: Path) -> sqlite3.Connection | None:
    """The database ``path`` with its ``-wal`` applied, in memory (read through a temporary copy)."""
    with tempfile.TemporaryDirectory(prefix="tirepipe-manifest-") as folder:
        copy = Path(folder) / path.name
        for suffix in ("", "-wal"):
            if Path(f"{path}{suffix}").exists():
                shutil.copyfile(f"{path}{suffix}", f"{copy}{suffix}")
        source = _try_connect(str(copy))
        if source is None:
            return None
        memory = sqlite3.connect(":memory:")
        source.backup(memory)
        source.close()
    return memory


def now() -> tuple[float, float]:
    """Wall-clock and monotonic time, for :meth:`Manifest.record`."""
    return time.time(), time.perf_counter()


__all__ = [
    "CAMPAIGN",
    "MANIFEST_FILE",
    "FileState",
    "Fingerprint",
    "Manifest",
    "StageRow",
    "code_version",
    "file_states",
    "open_manifest",
    "text_hash",
    "tree_files",
]
