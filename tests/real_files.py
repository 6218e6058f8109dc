"""The real log files written by other tools (``../shared/data/real/``), for tests that build log
folders from them. Importable from any test: pytest puts ``tests/`` on the path for its conftest."""

from __future__ import annotations

import shutil
from pathlib import Path

REAL = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "real"  # ../shared/data/real


def copy_real_files(logdir: Path, runs: dict[str, list[str]]) -> Path:
    """A log folder of real files: ``runs`` maps a run folder to files (or bag folders) under
    ``REAL``, copied unchanged."""
    for run, files in runs.items():
        folder = logdir / run
        folder.mkdir(parents=True)
        for name in files:
            source = REAL / name
            if source.is_dir():
                shutil.copytree(source, folder / source.name)
            else:
                shutil.copy2(source, folder / source.name)
    return logdir
