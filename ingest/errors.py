"""Exceptions of the ``ingest`` package.

Every error names the file, the reader and what is wrong (and the byte offset where known), so
that the pipeline can list the failure, quarantine the file and go on with the others.
"""

from __future__ import annotations

from pathlib import Path


class IngestError(Exception):
    """A file could not be ingested.

    Attributes:
        path: the offending file (or bag folder).
        reader: name of the reader that failed (``"tdms"``, ``"blf"`` ...), or ``""``.
        reason: what is wrong, in words.
        offset: byte offset of the damage, where known.
    """

    def __init__(self, path: Path | str, reader: str, reason: str, offset: int | None = None) -> None:
        super().__init__(Path(path), reader, reason, offset)
        self.path = Path(path)
        self.reader = reader
        self.reason = reason
        self.offset = offset

    def __str__(self) -> str:
        where = f" at byte {self.offset}" if self.offset is not None else ""
        by = f" ({self.reader} reader)" if self.reader else ""
        return f"{self.path}{by}: {self.reason}{where}"


class TruncatedFile(IngestError):
    """The file ends before its structure says it should."""


class CorruptRecord(IngestError):
    """A record, block or segment of the file is damaged (bad magic, length, checksum, compression)."""


class ReaderCrashed(IngestError):
    """The process reading the file died (a signal, an abort, out of memory) instead of answering."""


class UnsupportedFile(IngestError):
    """The file is of a known kind but uses a variant no reader supports."""


class DbcError(IngestError):
    """A DBC file cannot be parsed, or does not fit the frames it is applied to."""


class ConfigurationError(IngestError):
    """The calibration / role configuration does not match the ingested channels."""


class ReaderPluginError(Exception):
    """A reader named in ``TIREPIPE_READERS`` cannot be loaded (no such module or attribute, or not
    a :class:`ingest.model.Reader`)."""
