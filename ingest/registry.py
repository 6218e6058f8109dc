"""The readers, in the order they are asked, and the choice of a reader for a path.

A reader is chosen by content first (``can_read``), then by suffix: a damaged file whose content
no longer looks like its format still goes to the reader of its suffix, which names the damage.
A new format is one module in ``ingest/readers`` and one line here.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

from ingest.model import Reader

SIDE_FILE_SUFFIXES = (".dbc",)  # inputs of other readers, not streams themselves
BAG_METADATA = "metadata.yaml"


@cache
def readers() -> tuple[Reader, ...]:
    """Every reader; more specific formats come first (CAN-frame CSV before generic CSV)."""
    from ingest.readers import can_logs, csv_text, mcap_file, mdf, ros1, ros2, tdms

    return (
        tdms.READER,
        mdf.READER,
        mcap_file.READER,
        ros1.READER,
        ros2.READER,
        *can_logs.READERS,
        csv_text.READER,
    )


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
