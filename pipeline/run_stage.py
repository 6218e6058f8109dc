"""``tirepipe run``: ingest -> features -> report for every run of a log folder, incrementally.

Each stage of each run is checked against ``OUT/manifest.sqlite`` (:mod:`pipeline.manifest`) and
runs only when its input files, its configuration or its code version changed, or its recorded
outputs are gone. A run that fails is recorded failed (quarantined) with its error; the other runs
go on. Serial execution.
"""

from __future__ import annotations

import json
import time
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from ingest.registry import run_entries
from pipeline import manifest as mf
from pipeline.config import CampaignConfig
from pipeline.ingest_stage import CONFIG_FILE, campaign_config, keep_config, keep_sources, run_folders

ROOT = Path(__file__).resolve().parent.parent
PIPELINE = ROOT / "pipeline"
CODE = {
    "ingest": ([ROOT / "ingest"], [PIPELINE / "ingest_stage.py", PIPELINE / "config.py"]),
    "features": ([ROOT / "features"], [PIPELINE / "features_stage.py", PIPELINE / "roles_io.py"]),
    "report": (
        [ROOT / "reports"],
        [PIPELINE / "report_stage.py", PIPELINE / "report_inputs.py", PIPELINE / "recording_inputs.py"],
    ),
}
FEATURE_TABLES = ("features", "wheels", "daq", "channels")


@dataclass(frozen=True)
class StageResult:
    run: str  # manifest.CAMPAIGN for the report
    stage: str
    action: str  # ran | skipped | failed
    reason: str  # why it ran or was skipped
    error: str = ""
    seconds: float = 0.0


@dataclass
class RunSummary:
    stages: list[StageResult] = field(default_factory=list)
    seconds: float = 0.0

    @property
    def did_work(self) -> bool:
        return any(s.action != "skipped" for s in self.stages)

    @property
    def failed(self) -> list[StageResult]:
        return [s for s in self.stages if s.action == "failed"]

    def get(self, run: str, stage: str) -> StageResult | None:
        return next((s for s in self.stages if s.run == run and s.stage == stage), None)


@dataclass(frozen=True)
class StatusRow:
    run: str
    stage: str
    state: str  # "up to date", "stale (why)", "failed (error)"


def stage_code_versions() -> dict[str, str]:
    """The code version of each stage: a hash of its packages' and modules' source files."""
    return {stage: mf.code_version(folders, files) for stage, (folders, files) in CODE.items()}


@dataclass(frozen=True)
class _Campaign:
    logdir: Path
    config: CampaignConfig
    document: dict
    config_text_hash: str
    versions: dict[str, str]


def _load(logdir: Path, config_path: Path | None) -> _Campaign:
    config = campaign_config(logdir, config_path)
    raw = config.source.read_bytes() if config.source is not None else b""
    document = tomllib.loads(raw.decode()) if raw else {}
    return _Campaign(logdir, config, document, mf.text_hash(raw), stage_code_versions())


def _noise_run(campaign: _Campaign, runs: list[str]) -> str | None:
    """The standstill run the features compute SNRs against (as ``features_stage.noise_record``)."""
    for run in campaign.config.runs.values():
        if run.maneuver == "standstill" and run.run_id in runs:
            return run.run_id
    return None


def _ingest_files(run_dir: Path, config: CampaignConfig) -> dict[str, Path]:
    files: dict[str, Path] = {}
    for entry in run_entries(run_dir):
        if entry.is_dir():  # a ROS 2 bag folder
            files.update(mf.tree_files(entry, f"{entry.relative_to(run_dir).as_posix()}/"))
        else:
            files[entry.relative_to(run_dir).as_posix() if entry != run_dir else entry.name] = entry
    for dbc in config.dbc_files:
        files[f"dbc:{dbc}"] = dbc
    return files


def _run_outputs(out: Path, run: str) -> dict[str, Path]:
    return mf.tree_files(out / "ingested" / f"run={run}", f"ingested/run={run}/")


def _features_outputs(out: Path, run: str) -> dict[str, Path]:
    files: dict[str, Path] = {}
    root = out / "features"
    if root.is_dir():
        for table in sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")):
            files.update(mf.tree_files(table / f"run={run}", f"features/{table.name}/run={run}/"))
    return files


def _features_config(campaign: _Campaign, noise: str | None) -> str:
    section = {name: campaign.document.get(name, {}) for name in FEATURE_TABLES}
    section["noise_run"] = noise
    return mf.text_hash(json.dumps(section, sort_keys=True, default=str))


def _report_files(out: Path, logdir: Path, runs: list[str]) -> dict[str, Path]:
    files = mf.tree_files(out / "features", "features/")
    files.update(mf.tree_files(out / "ingested", "ingested/"))
    for run in runs:
        files.update(mf.tree_files(logdir / run / "truth", f"truth:{run}/"))
    return files


def _report_outputs(out: Path) -> dict[str, Path]:
    files = mf.tree_files(out / "reports", "reports/")
    files.update(mf.tree_files(out / "recordings", "recordings/"))
    return files


def _execute(
    manifest: mf.Manifest,
    run: str,
    stage: str,
    fingerprint: mf.Fingerprint,
    reason: str,
    work,
    outputs,
) -> StageResult:
    """Run ``work()`` (which returns an error text, empty when all went well) and record it."""
    wall, started = time.time(), time.perf_counter()
    try:
        error = work()
    except Exception as exc:  # a failing run is quarantined, the others go on
        error = f"{type(exc).__name__}: {exc}"
    seconds = time.perf_counter() - started
    try:
        states = mf.file_states(outputs())
    except OSError:
        states = {}
    status = "failed" if error else "ok"
    manifest.record(run, stage, fingerprint, states, status, error, wall, time.time(), seconds)
    return StageResult(run, stage, "failed" if error else "ran", reason, error, seconds)


def _skipped(
    manifest: mf.Manifest, run: str, stage: str, fingerprint: mf.Fingerprint | None = None
) -> StageResult:
    if fingerprint is not None:
        manifest.refresh_inputs(run, stage, fingerprint)
    row = manifest.row(run, stage)
    if row is not None and row.status == "failed":
        return StageResult(run, stage, "skipped", "quarantined: failed before, inputs unchanged", row.error)
    return StageResult(run, stage, "skipped", "up to date")


def _ingest_fingerprint(manifest: mf.Manifest, campaign: _Campaign, run_dir: Path) -> mf.Fingerprint:
    return manifest.fingerprint(
        run_dir.name,
        "ingest",
        _ingest_files(run_dir, campaign.config),
        campaign.config_text_hash,
        campaign.versions["ingest"],
    )


def _features_fingerprint(
    manifest: mf.Manifest, campaign: _Campaign, run: str, noise: str | None
) -> mf.Fingerprint:
    out = manifest.out
    files = _run_outputs(out, run)
    if noise is not None and noise != run:
        files.update(_run_outputs(out, noise))
    known = manifest.known_inputs(run, "features")
    for source in {run, noise} - {None}:
        row = manifest.row(source, "ingest")
        if row is not None:
            known = {**known, **row.outputs}
    states = mf.file_states(files, known)
    return mf.Fingerprint(states, _features_config(campaign, noise), campaign.versions["features"])


def _report_fingerprint(manifest: mf.Manifest, campaign: _Campaign, runs: list[str]) -> mf.Fingerprint:
    known: dict[str, mf.FileState] = dict(manifest.known_inputs(mf.CAMPAIGN, "report"))
    for run in runs:
        for stage in ("ingest", "features"):
            row = manifest.row(run, stage)
            if row is not None:
                known.update(row.outputs)
    states = mf.file_states(_report_files(manifest.out, campaign.logdir, runs), known)
    return mf.Fingerprint(states, campaign.config_text_hash, campaign.versions["report"])


def _ingest_work(run_dir: Path, out: Path, config: CampaignConfig):
    def work() -> str:
        from pipeline.ingest_stage import ingest_one_run

        outcome = ingest_one_run(run_dir, out, config)
        errors = [s.error or f"{s.relative_name} failed" for s in outcome.ingest.failures]
        errors += [f"configuration: {e.reason}" for e in outcome.roles.errors]
        return "; ".join(errors)

    return work


def _features_work(out: Path, run: str, config: CampaignConfig, noise: str | None):
    def work() -> str:
        from pipeline.features_stage import features_for_run

        return "; ".join(features_for_run(out, run, config, noise).errors)

    return work


def _report_work(out: Path):
    def work() -> str:
        from pipeline.report_stage import build_all

        build_all(out)
        return ""

    return work


def run_campaign(logdir: Path, out: Path, config_path: Path | None = None) -> RunSummary:
    """Bring ``out`` up to date with ``logdir``: ingest, features and report where needed."""
    started = time.perf_counter()
    logdir, out = Path(logdir), Path(out)
    campaign = _load(logdir, config_path)
    out.mkdir(parents=True, exist_ok=True)
    summary = RunSummary()
    folders = run_folders(logdir)
    runs = [d.name for d in folders]
    noise = _noise_run(campaign, runs)
    if noise is not None:  # the noise run first: every other run's features read it
        folders.sort(key=lambda d: d.name != noise)
    with mf.open_manifest(out) as manifest:
        if campaign.config.source is not None and _differs(campaign.config.source, out / CONFIG_FILE):
            keep_config(campaign.config, out)
        keep_sources(logdir, out)
        for run_dir in folders:
            run = run_dir.name
            fingerprint = _ingest_fingerprint(manifest, campaign, run_dir)
            reason = manifest.needs(run, "ingest", fingerprint)
            if reason:
                result = _execute(
                    manifest,
                    run,
                    "ingest",
                    fingerprint,
                    reason,
                    _ingest_work(run_dir, out, campaign.config),
                    lambda run=run: _run_outputs(out, run),
                )
            else:
                result = _skipped(manifest, run, "ingest", fingerprint)
            summary.stages.append(result)
            ingest_row = manifest.row(run, "ingest")
            if ingest_row is None or ingest_row.status != "ok":
                summary.stages.append(StageResult(run, "features", "skipped", "ingest failed"))
                continue
            fingerprint = _features_fingerprint(manifest, campaign, run, noise)
            reason = manifest.needs(run, "features", fingerprint)
            if reason:
                result = _execute(
                    manifest,
                    run,
                    "features",
                    fingerprint,
                    reason,
                    _features_work(out, run, campaign.config, noise),
                    lambda run=run: _features_outputs(out, run),
                )
            else:
                result = _skipped(manifest, run, "features", fingerprint)
            summary.stages.append(result)
        summary.stages.append(_report(manifest, campaign, runs))
    summary.seconds = time.perf_counter() - started
    return summary


def _differs(a: Path, b: Path) -> bool:
    return not b.is_file() or a.read_bytes() != b.read_bytes()


def _report(manifest: mf.Manifest, campaign: _Campaign, runs: list[str]) -> StageResult:
    out = manifest.out
    if not _features_outputs_any(out):
        return StageResult(mf.CAMPAIGN, "report", "skipped", "no features")
    fingerprint = _report_fingerprint(manifest, campaign, runs)
    reason = manifest.needs(mf.CAMPAIGN, "report", fingerprint)
    if not reason and not (out / "reports" / "index.html").is_file():
        reason = "output missing: reports/index.html"
    if not reason:
        return _skipped(manifest, mf.CAMPAIGN, "report", fingerprint)
    return _execute(
        manifest, mf.CAMPAIGN, "report", fingerprint, reason, _report_work(out), lambda: _report_outputs(out)
    )


def _features_outputs_any(out: Path) -> bool:
    return bool(mf.tree_files(out / "features"))


def _logdir_of(out: Path) -> Path | None:
    path = out / "sources.json"
    if not path.is_file():
        return None
    return Path(json.loads(path.read_text())["logdir"])


def status(out: Path, logdir: Path | None = None, config_path: Path | None = None) -> list[StatusRow]:
    """Per run and stage: ``up to date``, ``stale (why)`` or ``failed (error)``.

    Compares the manifest with the log folder (by default the one recorded in ``OUT/sources.json``)
    without running or recording anything.
    """
    out = Path(out)
    logdir = Path(logdir) if logdir is not None else _logdir_of(out)
    if not (out / mf.MANIFEST_FILE).is_file():
        return []
    rows: list[StatusRow] = []
    with mf.open_manifest(out) as manifest:
        if logdir is None or not logdir.is_dir():
            return [StatusRow(r.run, r.stage, _state(r.status, r.error, None)) for r in manifest.status()]
        campaign = _load(logdir, config_path)
        folders = run_folders(logdir)
        runs = [d.name for d in folders]
        noise = _noise_run(campaign, runs)
        any_stale = False
        for run_dir in folders:
            run = run_dir.name
            ingest_row = manifest.row(run, "ingest")
            why = manifest.needs(run, "ingest", _ingest_fingerprint(manifest, campaign, run_dir))
            rows.append(StatusRow(run, "ingest", _state_of(ingest_row, why)))
            if why or ingest_row is None or ingest_row.status != "ok":
                any_stale = any_stale or bool(why)
                reason = "ingest stale" if why else "ingest failed"
                rows.append(StatusRow(run, "features", f"stale ({reason})"))
                continue
            row = manifest.row(run, "features")
            why = manifest.needs(run, "features", _features_fingerprint(manifest, campaign, run, noise))
            any_stale = any_stale or bool(why)
            rows.append(StatusRow(run, "features", _state_of(row, why)))
        row = manifest.row(mf.CAMPAIGN, "report")
        why = "earlier stages stale" if any_stale else None
        if why is None and row is not None:
            why = manifest.needs(mf.CAMPAIGN, "report", _report_fingerprint(manifest, campaign, runs))
        rows.append(StatusRow(mf.CAMPAIGN, "report", _state_of(row, why)))
    return rows


def _state_of(row: mf.StageRow | None, why: str | None) -> str:
    if row is None:
        return f"stale ({why or 'never run'})"
    return _state(row.status, row.error, why)


def _state(status_: str, error: str, why: str | None) -> str:
    if why:
        return f"stale ({why})"
    return "up to date" if status_ == "ok" else f"failed ({error})"


def states_by_stage(rows: list[StatusRow]) -> Mapping[tuple[str, str], str]:
    return {(r.run, r.stage): r.state for r in rows}
