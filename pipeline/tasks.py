"""The per-run tasks of ``tirepipe run``, as plain functions an executor can send to a worker.

A task never touches the manifest: it does its work through paths and returns a
:class:`TaskOutcome`; the client records it. An error of the run's data comes back as the
outcome's ``error`` (the run is quarantined); a worker running other code than the client refuses
the task, so no output is ever recorded under the wrong code version.
"""

from __future__ import annotations

import dataclasses
import os
import socket
import time
from dataclasses import dataclass
from pathlib import Path

from pipeline import versions
from pipeline.config import CampaignConfig
from pipeline.errors import PipelineError
from pipeline.stage_notes import StageNote


class CodeMismatch(PipelineError):
    """A worker's stage code differs from the client's."""


@dataclass(frozen=True)
class TaskOutcome:
    error: str  # empty when the stage succeeded
    seconds: float
    worker: str  # host:pid that ran it
    files: tuple[str, ...] = ()  # what it wrote, relative to OUT (where it is not a whole folder)
    notes: tuple[StageNote, ...] = ()  # the ingest's notes on the run's files (losses counted)


def _worker() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def _check_code(stage: str, expected: str | None) -> None:
    if expected is not None and versions.loaded_code_versions()[stage] != expected:
        raise CodeMismatch(
            f"worker {_worker()} runs {stage} code {versions.loaded_code_versions()[stage][:12]}, the client "
            f"{expected[:12]}: install the same tirepipe on every worker"
        )


def _timed(work) -> TaskOutcome:
    """Run ``work()``, which returns an error text or the files it wrote."""
    started = time.perf_counter()
    files: tuple[str, ...] = ()
    try:
        result = work()
    except Exception as exc:  # a failing run is quarantined, the others go on
        result = f"{type(exc).__name__}: {exc}"
    if not isinstance(result, str):
        files, result = tuple(result), ""
    return TaskOutcome(result, time.perf_counter() - started, _worker(), files)


def ingest_task(
    run_dir: Path, out: Path, config: CampaignConfig, label: str = "", expected_version: str | None = None
) -> TaskOutcome:
    """Ingest one run folder into ``OUT/ingested/run=<run>/``; a file that takes long prints its
    progress to this process's stderr, headed ``label`` (``[ingest i/n] run``; empty: silent)."""
    _check_code("ingest", expected_version)

    notes: tuple[StageNote, ...] = ()

    def work() -> str:
        nonlocal notes
        from pipeline.ingest_stage import ingest_one_run
        from pipeline.progress import WithinItem

        outcome = ingest_one_run(run_dir, out, config, WithinItem(label) if label else None)
        notes = outcome.notes
        return "; ".join(outcome.errors())

    return dataclasses.replace(_timed(work), notes=notes)


def features_task(
    out: Path,
    run: str,
    config: CampaignConfig,
    noise: str | None,
    label: str = "",
    noise_missing: str = "",
    expected_version: str | None = None,
) -> TaskOutcome:
    """The features of one ingested run into ``OUT/features/<table>/run=<run>/``; a long one prints
    its progress to this process's stderr, headed ``label`` (empty: silent). ``noise_missing``: why
    the standstill record is not there (``noise`` None), a note of the outcome."""
    _check_code("features", expected_version)
    notes: tuple[StageNote, ...] = ()

    def work() -> str:
        nonlocal notes
        from pipeline.features_stage import features_for_run
        from pipeline.progress import WithinItem

        progress = WithinItem(label) if label else None
        result = features_for_run(out, run, config, noise, progress, noise_missing)
        notes = tuple(result.notes)
        return "; ".join(result.errors)

    return dataclasses.replace(_timed(work), notes=notes)


def run_report_task(out: Path, run: str, expected_version: str | None = None) -> TaskOutcome:
    """One run's report page and Rerun recording."""
    _check_code("report", expected_version)

    def work() -> tuple[str, ...]:
        from pipeline.report_stage import write_run_report

        return write_run_report(out, run)

    return _timed(work)


def campaign_report_task(
    out: Path, run_pages_elsewhere: tuple[str, ...], expected_version: str | None = None
) -> TaskOutcome:
    """The campaign's regressions, tables and ``index.html``, over the runs of the log folder
    (``run_pages_elsewhere``: each has its page from its own task)."""
    _check_code("report", expected_version)

    def work() -> tuple[str, ...]:
        from pipeline.report_stage import write_campaign_report

        return write_campaign_report(out, run_pages_elsewhere, run_pages_elsewhere).files

    return _timed(work)
