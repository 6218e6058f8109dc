"""Exceptions raised while building a synthetic test campaign."""

from __future__ import annotations

from pathlib import Path


class DatasetError(Exception):
    """Base class of every error raised by the ``datasets`` package."""


class WriterError(DatasetError):
    """A raw-format writer could not produce a file.

    Attributes:
        path: the file that was being written (it is not left behind half-written).
        reason: what went wrong.
    """

    def __init__(self, path: Path | str, reason: str) -> None:
        super().__init__(Path(path), reason)
        self.path = Path(path)
        self.reason = reason

    def __str__(self) -> str:
        return f"cannot write {self.path}: {self.reason}"
