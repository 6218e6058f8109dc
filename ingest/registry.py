"""The readers, in the order they are asked, and the choice of a reader for a path.

A reader is chosen by content first (``can_read``), then by suffix: a damaged file whose content
no longer looks like its format still goes to the reader of its suffix, which names the damage.
A new format is one module in ``ingest/readers`` and one line here; a site's own format can be a
reader in a module of its own, named in the ``TIREPIPE_READERS`` environment variable.
"""

from __future__ import annotations

import importlib
import os
from functools import cache
from pathlib import Path

from ingest.errors import ReaderPluginError
from ingest.model import Reader

SIDE_FILE_SUFFIXES = (".dbc",)  # inputs of other readers, not streams themselves
BAG_METADATA = "metadata.yaml"
#: ``module:attribute`` of readers of a site's own formats, comma-separated; each attribute is a
#: :class:`~ingest.model.Reader` or a tuple of them, asked before the readers of tirepipe.
READERS_ENV = "TIREPIPE_READERS"


def readers() -> tuple[Reader, ...]:
    """Every reader: those of ``TIREPIPE_READERS`` first, then tirepipe's, more specific formats
    before more general ones (CAN-frame CSV before generic CSV)."""
    return _readers(os.environ.get(READERS_ENV, ""))


def reader_named(name: str, extra_readers: str = "") -> Reader:
    """The reader called ``name`` among tirepipe's and those of ``extra_readers`` (the value of
    ``TIREPIPE_READERS`` under which it was chosen)."""
    found = next((r for r in _readers(extra_readers) if r.name == name), None)
    if found is None:
        raise ReaderPluginError(f"no reader is called {name!r}")
    return found


@cache
def _readers(extra: str) -> tuple[Reader, ...]:
    from ingest.readers import can_logs, csv_text, mcap_file, mdf, ros1, ros2, tdms

    return (
        *_plugin_readers(extra),
        tdms.READER,
        mdf.READER,
        mcap_file.READER,
        ros1.READER,
        ros2.READER,
        *can_logs.READERS,
        csv_text.READER,
    )


def _plugin_readers(spec: str) -> tuple[Reader, ...]:
    """The readers named by a ``TIREPIPE_READERS`` value (``"pkg.mod:READER, other:READERS"``)."""
    found: list[Reader] = []
    for item in filter(None, (part.strip() for part in spec.split(","))):
        module_name, _, attribute = item.partition(":")
        try:
            value = getattr(importlib.import_module(module_name), attribute or "READER")
        except (ImportError, AttributeError) as exc:
            raise ReaderPluginError(f"{READERS_ENV}: cannot load {item!r}: {exc}") from exc
        values = value if isinstance(value, tuple) else (value,)
        if not all(isinstance(v, Reader) for v in values):
            raise ReaderPluginError(f"{READERS_ENV}: {item!r} is not an ingest.model.Reader")
        found.extend(values)
    return tuple(found)


def _safe_can_read(reader: Reader, path: Path) -> bool:
    try:
        return bool(reader.can_read(path))
    except OSError:
        return False


def reader_for(path: Path) -> Reader | None:
    """The reader for ``path`` (a file or a bag folder), or None when no reader knows it."""
    suffix = path.suffix.lower()
    ordered = sorted(readers(), key=lambda r: suffix not in r.suffixes)  # stable: registry order
    for reader in ordered:
        if _safe_can_read(reader, path):
            return reader
    if path.is_file():
        return next((r for r in ordered if suffix in r.suffixes), None)
    return None


def run_entries(run_dir: Path) -> list[Path]:
    """The inputs of a run folder, sorted: files and ROS 2 bag folders (not ``truth/``).

    A run folder that is itself a ROS 2 bag (``metadata.yaml`` inside) is one input.
    """
    if (run_dir / BAG_METADATA).is_file():
        return [run_dir]
    entries: list[Path] = []
    for path in sorted(run_dir.iterdir()):
        if path.name.startswith("."):
            continue
        if path.is_dir():
            if (path / BAG_METADATA).is_file():
                entries.append(path)
            elif path.name != "truth":
                entries.extend(run_entries(path))
        elif path.is_file():
            entries.append(path)
    return entries
