"""``tirepipe reprocess OUT``: bring an OUT folder up to date with the logs it was made from.

What is stale (new or changed logs, a changed configuration, a new code version) is redone by
default; ``--all`` forces the selected stages for every selected run (after a change the manifest
cannot see, e.g. in a library); ``--stage S`` starts at stage S (the earlier stages are left as they
are); ``--since DATE`` looks only at runs with a log file modified since then.
"""

from __future__ import annotations

import re
from datetime import UTC, datetime, timedelta
from pathlib import Path

from pipeline import manifest as mf
from pipeline.errors import UsageError
from pipeline.ingest_stage import run_folders
from pipeline.run_stage import Selection
from pipeline.status import read_sources

_RELATIVE = re.compile(r"^(\d+(?:\.\d+)?)\s*([wdhm])$")
_UNITS = {"w": "weeks", "d": "days", "h": "hours", "m": "minutes"}
TRUTH_FOLDER = "truth"  # a generated campaign's ground truth: not an input


def parse_since(text: str, now: datetime | None = None) -> datetime:
    """An ISO date or date-time (local time unless it names a zone), or an age such as ``36h``,
    ``7d``, ``2w``, ``90m``, as an aware datetime."""
    now = now or datetime.now(UTC)
    match = _RELATIVE.match(text.strip())
    if match:
        return now - timedelta(**{_UNITS[match.group(2)]: float(match.group(1))})
    try:
        moment = datetime.fromisoformat(text.strip())
    except ValueError:
        raise UsageError(
            f"--since {text!r}: give an ISO date (2026-12-01), a date-time (2026-12-01T18:00) or an "
            "age (36h, 7d, 2w)"
        ) from None
    return moment if moment.tzinfo else moment.astimezone()


def runs_modified_since(logdir: Path, since: datetime) -> frozenset[str]:
    """The runs of ``logdir`` with a log file modified at or after ``since``."""
    limit = since.timestamp()
    runs = set()
    for folder in run_folders(logdir):
        for path in folder.rglob("*"):
            relative = path.relative_to(folder).parts
            if relative and relative[0] == TRUTH_FOLDER:
                continue
            if path.is_file() and path.stat().st_mtime >= limit:
                runs.add(folder.name)
                break
    return frozenset(runs)


def reprocess_plan(
    out: Path, since: str | None = None, stage: str | None = None, force_all: bool = False
) -> tuple[Path, Path | None, Selection]:
    """The log folder, ``--config`` file and :class:`Selection` of a reprocess of ``out``."""
    sources = read_sources(out)
    if sources is None:
        raise UsageError(f"{out} has no sources.json: run 'tirepipe run LOGDIR --out {out}' first")
    logdir, config = sources
    if not logdir.is_dir():
        raise UsageError(f"the log folder of {out}, {logdir}, does not exist any more")
    if stage is not None and stage not in mf.STAGES:
        raise UsageError(f"--stage {stage!r}: one of {', '.join(mf.STAGES)}")
    stages = mf.STAGES[mf.STAGES.index(stage) :] if stage else mf.STAGES
    force = frozenset(stages) if force_all else frozenset()
    runs = runs_modified_since(logdir, parse_since(since)) if since else None
    return logdir, config, Selection(stages=stages, force=force, runs=runs)
