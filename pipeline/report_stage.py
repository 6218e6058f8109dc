"""The report stage: ``OUT/features/`` -> ``OUT/reports/`` (regressions, HTML) and ``OUT/recordings/``.

The reports folder is built in a hidden staging folder and swapped into place; each recording is
written to a temporary file and renamed, so a crash leaves the previous complete outputs or none.
"""

from __future__ import annotations

import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from ingest.writer import swap_in
from pipeline.errors import UsageError
from pipeline.report_inputs import ReportInputs, load_report_inputs
from pipeline.roles_io import load_roles, load_wheel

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


@dataclass(frozen=True)
class IngestedSignals:
    """The :class:`reports.inputs.SignalSource` of an OUT folder: the roles of its ingested runs."""

    out: Path

    def vehicle(self, run: str, roles: list[str]) -> dict:
        return load_roles(self.out / "ingested" / f"run={run}", list(roles))

    def wheel(self, run: str, wheel: str):
        return load_wheel(self.out / "ingested" / f"run={run}", wheel)


def clock_offsets(out: Path) -> pd.DataFrame:
    """Every run's clock-offset table (``stream=clock_offsets``) with a ``run`` column."""
    frames = []
    for path in sorted((out / "ingested").glob("run=*/stream=clock_offsets/*.parquet")):
        frame = pq.read_table(path).to_pandas()
        frame.insert(0, "run", path.parts[-3].split("=", 1)[1])
        frames.append(frame)
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()


def _regression_table(frame: pd.DataFrame) -> pa.Table:
    table = pa.Table.from_pandas(frame, preserve_index=False)
    fields = [f.with_metadata({"unit": REGRESSION_UNITS.get(f.name, "")}) for f in table.schema]
    return table.cast(pa.schema(fields))


def _write_reports(out: Path, files: dict[str, bytes]) -> Path:
    """Write ``files`` (relative name -> bytes) as ``OUT/reports/`` in one swap."""
    final = out / "reports"
    staging = out / f".reports-staging-{os.getpid()}"
    if staging.exists():
        shutil.rmtree(staging)
    for name, data in files.items():
        path = staging / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
    return swap_in(staging, final)


def _parquet_bytes(table: pa.Table) -> bytes:
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink, compression="zstd")
    return sink.getvalue().to_pybytes()


def build_reports(out: Path, inputs: ReportInputs) -> tuple[Path, dict[str, str]]:
    """Regressions, classifier and alignment tables and the HTML report into ``OUT/reports/``."""
    from reports import html, regressions

    regs = regressions.regressions(inputs)
    summary, confusion = regressions.pressure_classifier(inputs)
    alignment = regressions.alignment_table(inputs)
    offsets = clock_offsets(out)
    pages = html.render_report(
        inputs,
        regs,
        clock_offsets=offsets,
        signals=IngestedSignals(out),
        extra_tables={"Pressure classifier (confusion, windows)": confusion, "Wheel alignment": alignment},
    )
    files: dict[str, bytes] = {
        "regressions.parquet": _parquet_bytes(_regression_table(regs)),
        "regressions.csv": regs.to_csv(index=False).encode(),
        "regressions.md": regressions.to_markdown(regs).encode(),
        "pressure_confusion.csv": confusion.to_csv().encode(),
        "alignment.csv": alignment.to_csv(index=False).encode(),
        "notes.md": (
            f"# Notes\n\nReference forces: {inputs.reference}.\n\n"
            f"Pressure classifier: {summary}\n\nLTR: {regressions.ltr_note(inputs)}\n"
        ).encode(),
    }
    files.update({name: text.encode() for name, text in pages.items()})
    classifier = (
        f"accuracy {summary.get('accuracy', float('nan')):.2f} over {summary.get('n_windows', 0)} windows"
        f" ({summary.get('method', '')})"
        if summary
        else "no steady windows at equal speed"
    )
    notes = {"ltr": regressions.ltr_note(inputs), "pressure classifier": classifier}
    return _write_reports(out, files), notes


def build_recordings(out: Path, inputs: ReportInputs) -> tuple[list[Path], dict[str, float]]:
    """One Rerun recording per run into ``OUT/recordings/<run>.rrd`` (temporary file, then rename)."""
    from pipeline.recording_inputs import recording_inputs
    from reports import recording

    folder = out / "recordings"
    folder.mkdir(parents=True, exist_ok=True)
    written, seconds = [], {}
    for run in sorted(p.name.split("=", 1)[1] for p in (out / "ingested").glob("run=*") if p.is_dir()):
        started = time.perf_counter()
        final = folder / f"{run}.rrd"
        tmp = folder / f".{run}.rrd.tmp"
        try:
            recording.write_recording(tmp, run, **recording_inputs(out, inputs, run))
            os.replace(tmp, final)
        finally:
            tmp.unlink(missing_ok=True)
        written.append(final)
        seconds[run] = time.perf_counter() - started
    return written, seconds


def build_all(out: Path) -> ReportOutcome:
    if not (out / "features").is_dir():
        raise UsageError(f"{out / 'features'} does not exist: run 'tirepipe features' first")
    inputs = load_report_inputs(out)
    reports_dir, notes = build_reports(out, inputs)
    recordings, seconds = build_recordings(out, inputs)
    return ReportOutcome(
        reports_dir / "index.html",
        reports_dir / "regressions.parquet",
        recordings,
        seconds,
        [f"{k}: {v}" for k, v in notes.items()],
    )
