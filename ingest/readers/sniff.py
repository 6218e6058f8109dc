"""Recognising a file by its first bytes."""

from __future__ import annotations

from pathlib import Path


def starts_with(path: Path, *magics: bytes) -> bool:
    """True when ``path`` is a readable file that begins with one of ``magics``."""
    try:
        with Path(path).open("rb") as stream:
            head = stream.read(max(len(m) for m in magics))
    except OSError:
        return False
    return any(head.startswith(m) for m in magics)
