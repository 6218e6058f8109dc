"""The report stage: ``OUT/features/`` -> ``OUT/reports/`` (regressions, HTML) and ``OUT/recordings/``.

The work is split into tasks that an executor (:mod:`pipeline.executors`) may run in parallel: the
campaign analysis (regressions, index page), one page per run and one recording per run. The
reports folder is built in a hidden staging folder and swapped into place; each recording is
written to a temporary file and renamed, so a crash leaves the previous complete outputs or none.
"""

from __future__ import annotations

import os
import shutil
import time
from collections.abc import Callable
from concurrent.futures import Executor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from ingest.writer import swap_in
from pipeline.errors import UsageError
from pipeline.executors import SerialExecutor
from pipeline.report_inputs import load_report_inputs
from pipeline.roles_io import load_roles, load_wheel

STAGING_PREFIX = ".reports-staging-"
REGRESSIONS_FILE = "regressions.parquet"
REGRESSION_UNITS = {
    "slope": "target unit per feature unit",
    "intercept": "target unit",
    "rmse": "target unit",
    "r2": "1",
    "n": "1",
}


@dataclass
class ReportOutcome:
    index: Path
    regressions: Path
    recordings: list[Path] = field(default_factory=list)
    recording_seconds: dict[str, float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    tasks: int = 0


@dataclass(frozen=True)
class IngestedSignals:
    """The :class:`reports.inputs.SignalSource` of an OUT folder: the roles of its ingested runs."""

    out: Path

    def vehicle(self, run: str, roles: list[str]) -> dict:
        return load_roles(self.out / "ingested" / f"run={run}", list(roles))

    def wheel(self, run: str, wheel: str):
        return load_wheel(self.out / "ingested" / f"run={run}", wheel)


def clock_offsets(out: Path, run: str = "*") -> pd.DataFrame:
    """The clock-offset tables (``stream=clock_offsets``) of every run (or of ``run``), with a
    ``run`` column."""
    frames = []
    for path in sorted((out / "ingested").glob(f"run={run}/stream=clock_offsets/*.parquet")):
        frame = pq.read_table(path).to_pandas()
        frame.insert(0, "run", path.parts[-3].split("=", 1)[1])
        frames.append(frame)
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def _regression_table(frame: pd.DataFrame) -> pa.Table:
    table = pa.Table.from_pandas(frame, preserve_index=False)
    fields = [f.with_metadata({"unit": REGRESSION_UNITS.get(f.name, "")}) for f in table.schema]
    return table.cast(pa.schema(fields))


def _parquet_bytes(table: pa.Table) -> bytes:
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink, compression="zstd")
    return sink.getvalue().to_pybytes()


def new_staging(out: Path) -> Path:
    """A fresh hidden folder the report's tasks write into before it replaces ``OUT/reports/``."""
    staging = out / f"{STAGING_PREFIX}{os.getpid()}"
    if staging.exists():
        shutil.rmtree(staging)
    staging.mkdir(parents=True)
    return staging


def _write(staging: Path, name: str, data: bytes) -> None:
    path = staging / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)


@dataclass(frozen=True)
class Analysis:
    """What :func:`write_analysis` found: the runs that get a page, the regressions the pages list,
    the campaign page's extra tables and notes for the console."""

    page_runs: list[str]
    regressions: pd.DataFrame
    extra_tables: dict[str, pd.DataFrame]
    notes: dict[str, str]


def write_analysis(out: Path, staging: Path) -> Analysis:
    """Regressions, classifier and alignment tables and notes into ``staging``.

    A task: it reads every run's features and their targets.
    """
    from reports import html, regressions

    inputs = load_report_inputs(out)
    regs = regressions.regressions(inputs)
    summary, confusion = regressions.pressure_classifier(inputs)
    alignment = regressions.alignment_table(inputs)
    ltr = regressions.ltr_note(inputs)
    files: dict[str, bytes] = {
        REGRESSIONS_FILE: _parquet_bytes(_regression_table(regs)),
        "regressions.csv": regs.to_csv(index=False).encode(),
        "regressions.md": regressions.to_markdown(regs).encode(),
        "pressure_confusion.csv": confusion.to_csv().encode(),
        "alignment.csv": alignment.to_csv(index=False).encode(),
        "notes.md": (
            f"# Notes\n\nReference forces: {inputs.reference}.\n\n"
            f"Pressure classifier: {summary}\n\nLTR: {ltr}\n"
        ).encode(),
    }
    for name, data in files.items():
        _write(staging, name, data)
    classifier = (
        f"accuracy {summary.get('accuracy', float('nan')):.2f} over {summary.get('n_windows', 0)} windows"
        f" ({summary.get('method', '')})"
        if summary
        else "no steady windows at equal speed"
    )
    extra = {"Pressure classifier (confusion, windows)": confusion, "Wheel alignment": alignment}
    notes = {"ltr": ltr, "pressure classifier": classifier}
    return Analysis(html.report_runs(inputs), regs, extra, notes)


def write_index(out: Path, staging: Path, regs: pd.DataFrame, extra_tables: dict[str, pd.DataFrame]) -> str:
    """The campaign page ``index.html`` into ``staging``. A task: it reads every run's features."""
    from reports import html

    page = html.render_index(load_report_inputs(out), regs, extra_tables)
    _write(staging, "index.html", page.encode())
    return "index.html"


def write_run_page(out: Path, staging: Path, run: str, regs: pd.DataFrame) -> str:
    """The page of ``run`` (listing its rows of ``regs``) into ``staging``; returns its relative
    name. A task: it reads only this run's features and signals."""
    from reports import html

    inputs = load_report_inputs(out, [run])
    offsets = clock_offsets(out, run)
    name = html.run_page_name(run)
    page = html.render_run_page(inputs, run, regs, offsets, IngestedSignals(out))
    _write(staging, name, page.encode())
    return name


def recording_runs(out: Path) -> list[str]:
    """The ingested runs, each of which gets a recording."""
    return sorted(p.name.split("=", 1)[1] for p in (out / "ingested").glob("run=*") if p.is_dir())


def write_run_recording(out: Path, run: str) -> tuple[Path, float]:
    """``OUT/recordings/<run>.rrd`` (a temporary file, then renamed); returns it and its seconds.
    A task: it reads only this run's features and signals."""
    from pipeline.recording_inputs import recording_inputs
    from reports import recording

    started = time.perf_counter()
    folder = out / "recordings"
    folder.mkdir(parents=True, exist_ok=True)
    final = folder / f"{run}.rrd"
    tmp = folder / f".{run}.rrd.tmp-{os.getpid()}"
    try:
        inputs = load_report_inputs(out, [run])
        recording.write_recording(tmp, run, **recording_inputs(out, inputs, run))
        os.replace(tmp, final)
    finally:
        tmp.unlink(missing_ok=True)
    return final, time.perf_counter() - started


def build_all(
    out: Path, executor: Executor | None = None, done: Callable[[str], None] | None = None
) -> ReportOutcome:
    """The report stage: every task on ``executor`` (default: in this process), then the staging
    folder swapped in as ``OUT/reports/``. ``done(item)`` is called as each task finishes."""
    if not (out / "features").is_dir():
        raise UsageError(f"{out / 'features'} does not exist: run 'tirepipe features' first")
    executor = executor or SerialExecutor()
    note = done or (lambda item: None)
    staging = new_staging(out)
    try:
        analysis_future = executor.submit(write_analysis, out, staging)
        recordings = {run: executor.submit(write_run_recording, out, run) for run in recording_runs(out)}
        analysis = analysis_future.result()
        note("campaign analysis")
        regs = analysis.regressions
        pages = [executor.submit(write_index, out, staging, regs, analysis.extra_tables)]
        pages += [executor.submit(write_run_page, out, staging, run, regs) for run in analysis.page_runs]
        for future in as_completed(pages):
            note(future.result())
        written, seconds = [], {}
        for run, future in recordings.items():
            path, took = future.result()
            written.append(path)
            seconds[run] = took
            note(f"recording {run}")
        reports_dir = swap_in(staging, out / "reports")
    finally:
        if staging.exists():
            shutil.rmtree(staging, ignore_errors=True)
    return ReportOutcome(
        reports_dir / "index.html",
        reports_dir / REGRESSIONS_FILE,
        written,
        seconds,
        [f"{k}: {v}" for k, v in analysis.notes.items()],
        len(pages) + len(written) + 1,
    )
