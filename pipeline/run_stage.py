"""``tirepipe run``: ingest -> features -> report for every run of a log folder, incrementally.

Each stage of each run is checked against ``OUT/manifest.sqlite`` (:mod:`pipeline.manifest`) and
runs only when its input files, its configuration or its code version changed, or its recorded
outputs are gone. A run that fails is recorded failed (quarantined) with its error; the other runs
go on. Serial execution.
"""

from __future__ import annotations

import json
import shutil
import time
import tomllib
from collections.abc import Mapping
from concurrent.futures import FIRST_COMPLETED, Executor, Future, wait
from dataclasses import dataclass, field
from pathlib import Path

from ingest.registry import run_entries
from pipeline import manifest as mf
from pipeline import versions
from pipeline.config import CampaignConfig
from pipeline.executors import SerialExecutor
from pipeline.ingest_stage import (
    CONFIG_FILE,
    SOURCES_FILE,
    campaign_config,
    keep_config,
    keep_sources,
    run_folders,
)
from pipeline.lock import out_lock
from pipeline.progress import Progress, Silent
from pipeline.report_stage import STAGING_PREFIX
from pipeline.tasks import TaskOutcome, features_task, ingest_task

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
    return _Campaign(logdir, config, document, mf.text_hash(raw), versions.stage_code_versions())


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


@dataclass(frozen=True)
class Selection:
    """What a call may do: the stages it runs (the others are left as they are), the stages it runs
    even when up to date, and the runs it looks at (None: all; the report always covers all)."""

    stages: tuple[str, ...] = mf.STAGES
    force: frozenset[str] = frozenset()
    runs: frozenset[str] | None = None

    def reason(self, stage: str, why: str | None) -> str | None:
        if stage in self.force:
            return "forced" + (f" ({why})" if why else "")
        return why


@dataclass
class _Pending:
    run: str
    stage: str
    fingerprint: mf.Fingerprint
    reason: str
    started_at: float
    order: int


class _Runner:
    """Submits the stages of every run to an executor as their inputs become ready and records each
    result in the manifest as it comes back (the client alone writes the manifest)."""

    def __init__(
        self,
        manifest: mf.Manifest,
        campaign: _Campaign,
        executor: Executor,
        selection: Selection,
        progress: Progress,
        runs: list[str],
    ) -> None:
        self.manifest, self.campaign, self.executor = manifest, campaign, executor
        self.selection, self.progress, self.runs = selection, progress, runs
        self.out = manifest.out
        self.noise = _noise_run(campaign, runs)
        self.remote = not isinstance(executor, SerialExecutor)
        self.pending: dict[Future, _Pending] = {}
        self.settled: dict[str, str | None] = {}  # run -> why its ingest is stale (None: it is not)
        self.features_seen: set[str] = set()
        self.wanted: set[str] = set()
        self.results: list[StageResult] = []

    def _expected(self, stage: str) -> str | None:
        return self.campaign.versions[stage] if self.remote else None

    def _add(self, result: StageResult) -> None:
        self.results.append(result)
        what = result.action if result.action != "skipped" else result.reason
        if result.action == "ran":
            what = f"ran ({result.reason}) {result.seconds:.1f} s"
        elif result.action == "failed":
            what = f"FAILED: {result.error}"
        self.progress.done(result.stage, result.run, what)

    def _submit(self, run: str, stage: str, fingerprint: mf.Fingerprint, reason: str, fn, *args) -> None:
        future = self.executor.submit(fn, *args, self._expected(stage))
        self.pending[future] = _Pending(run, stage, fingerprint, reason, time.time(), len(self.pending))

    def ingest(self, run_dir: Path) -> None:
        run = run_dir.name
        fingerprint = _ingest_fingerprint(self.manifest, self.campaign, run_dir)
        why = self.manifest.needs(run, "ingest", fingerprint)
        if "ingest" not in self.selection.stages:
            self.settled[run] = why
            note = f"not selected, stale: {why}" if why else "not selected"
            self._add(StageResult(run, "ingest", "skipped", note))
            return
        reason = self.selection.reason("ingest", why)
        if reason:
            config = self.campaign.config
            self._submit(run, "ingest", fingerprint, reason, ingest_task, run_dir, self.out, config)
        else:
            self._add(_skipped(self.manifest, run, "ingest", fingerprint))
            self.settled[run] = None

    def _noise_ready(self) -> bool:
        return self.noise is None or self.noise in self.settled or self.noise not in self.wanted

    def start_ready_features(self) -> None:
        if not self._noise_ready():
            return
        for run in [r for r in self.settled if r not in self.features_seen]:
            self.features_seen.add(run)
            self.features(run)

    def features(self, run: str) -> None:
        row = self.manifest.row(run, "ingest")
        stale = self.settled[run]
        if row is None or row.status != "ok" or stale:
            why = f"ingest stale ({stale})" if stale else "ingest failed" if row else "not ingested"
            self._add(StageResult(run, "features", "skipped", why))
            return
        if "features" not in self.selection.stages:
            self._add(StageResult(run, "features", "skipped", "not selected"))
            return
        fingerprint = _features_fingerprint(self.manifest, self.campaign, run, self.noise)
        reason = self.selection.reason("features", self.manifest.needs(run, "features", fingerprint))
        if reason:
            args = (self.out, run, self.campaign.config, self.noise)
            self._submit(run, "features", fingerprint, reason, features_task, *args)
        else:
            self._add(_skipped(self.manifest, run, "features", fingerprint))

    def finish(self, future: Future) -> None:
        item = self.pending.pop(future)
        try:
            outcome: TaskOutcome = future.result()
        except Exception as exc:  # the worker died or refused the task (other code): not the run's
            error = f"{type(exc).__name__}: {exc} (not recorded: retried by the next run)"
            self._add(StageResult(item.run, item.stage, "failed", item.reason, error))
            if item.stage == "ingest":
                self.settled[item.run] = "its ingest did not complete"
            return
        outputs = _run_outputs if item.stage == "ingest" else _features_outputs
        try:
            states = mf.file_states(outputs(self.out, item.run))
        except OSError:
            states = {}
        status_ = "failed" if outcome.error else "ok"
        self.manifest.record(
            item.run,
            item.stage,
            item.fingerprint,
            states,
            status_,
            outcome.error,
            item.started_at,
            time.time(),
            outcome.seconds,
        )
        action = "failed" if outcome.error else "ran"
        self._add(StageResult(item.run, item.stage, action, item.reason, outcome.error, outcome.seconds))
        if item.stage == "ingest":
            self.settled[item.run] = None

    def run(self, folders: list[Path]) -> None:
        self.wanted = {d.name for d in folders}
        self.progress.add("ingest", len(folders))
        self.progress.add("features", len(folders))
        for run_dir in folders:
            self.ingest(run_dir)
        self.start_ready_features()
        while self.pending:
            done, _ = wait(list(self.pending), return_when=FIRST_COMPLETED)
            for future in sorted(done, key=lambda f: self.pending[f].order):
                self.finish(future)
            self.start_ready_features()
        self.report()

    def report(self) -> None:
        self.progress.add("report", 1)
        if "report" not in self.selection.stages:
            self._add(StageResult(mf.CAMPAIGN, "report", "skipped", "not selected"))
            return
        if not _features_outputs_any(self.out):
            self._add(StageResult(mf.CAMPAIGN, "report", "skipped", "no features"))
            return
        fingerprint = _report_fingerprint(self.manifest, self.campaign, self.runs)
        why = self.manifest.needs(mf.CAMPAIGN, "report", fingerprint)
        if not why and not (self.out / "reports" / "index.html").is_file():
            why = "output missing: reports/index.html"
        reason = self.selection.reason("report", why)
        if not reason:
            self._add(_skipped(self.manifest, mf.CAMPAIGN, "report", fingerprint))
            return
        from pipeline.report_stage import build_all, recording_runs

        self.progress.add("report", 2 * len(recording_runs(self.out)) + 2)
        started_at, started = time.time(), time.perf_counter()
        try:
            build_all(self.out, self.executor, lambda item: self.progress.done("report", item, "done"))
            error = ""
        except Exception as exc:  # recorded failed; the previous reports stay in place
            error = f"{type(exc).__name__}: {exc}"
        seconds = time.perf_counter() - started
        states = mf.file_states(_report_outputs(self.out))
        status_ = "failed" if error else "ok"
        self.manifest.record(
            mf.CAMPAIGN, "report", fingerprint, states, status_, error, started_at, time.time(), seconds
        )
        self._add(StageResult(mf.CAMPAIGN, "report", "failed" if error else "ran", reason, error, seconds))


def _skipped(
    manifest: mf.Manifest, run: str, stage: str, fingerprint: mf.Fingerprint | None = None
) -> StageResult:
    if fingerprint is not None:
        manifest.refresh_inputs(run, stage, fingerprint)
    row = manifest.row(run, stage)
    if row is not None and row.status == "failed":
        return StageResult(run, stage, "skipped", "quarantined: failed before, inputs unchanged", row.error)
    return StageResult(run, stage, "skipped", "up to date")


def clean_leftovers(out: Path) -> list[Path]:
    """Remove what an interrupted run left behind (staging folders, half-swapped folders, temporary
    files: all hidden, never read); call it only while holding the OUT lock."""
    patterns = (
        "ingested/.staging-*",
        "ingested/.old-*",
        "features/*/.staging-*",
        "features/*/.old-*",
        f"{STAGING_PREFIX}*",
        ".old-reports-*",
        "recordings/.*.tmp*",
        ".*.tmp",
    )
    removed = []
    for pattern in patterns:
        for path in out.glob(pattern):
            if path.is_dir():
                shutil.rmtree(path, ignore_errors=True)
            else:
                path.unlink(missing_ok=True)
            removed.append(path)
    return removed


def run_campaign(
    logdir: Path,
    out: Path,
    config_path: Path | None = None,
    *,
    executor: Executor | None = None,
    selection: Selection | None = None,
    progress: Progress | None = None,
) -> RunSummary:
    """Bring ``out`` up to date with ``logdir``: ingest, features and report where needed.

    Holds the OUT lock (:mod:`pipeline.lock`) for its whole duration. Runs go in parallel on
    ``executor`` (default: in this process); the features of every run wait for the ingest of
    the campaign's standstill run, whose noise they compute SNRs against.
    """
    started = time.perf_counter()
    logdir, out = Path(logdir), Path(out)
    selection = selection or Selection()
    progress = progress or Silent()
    campaign = _load(logdir, config_path)
    summary = RunSummary()
    folders = run_folders(logdir)
    runs = [d.name for d in folders]
    with out_lock(out, f"tirepipe run {logdir}"), mf.open_manifest(out) as manifest:
        clean_leftovers(out)
        if campaign.config.source is not None and _differs(campaign.config.source, out / CONFIG_FILE):
            keep_config(campaign.config, out)
        keep_sources(logdir, out, config_path)
        wanted = [d for d in folders if selection.runs is None or d.name in selection.runs]
        runner = _Runner(manifest, campaign, executor or SerialExecutor(), selection, progress, runs)
        try:
            runner.run(wanted)
        finally:
            progress.close()
        order = {run: i for i, run in enumerate(runs)}
        summary.stages = sorted(
            runner.results, key=lambda r: (order.get(r.run, len(order)), mf.STAGES.index(r.stage))
        )
    summary.seconds = time.perf_counter() - started
    return summary


def _differs(a: Path, b: Path) -> bool:
    return not b.is_file() or a.read_bytes() != b.read_bytes()


def _features_outputs_any(out: Path) -> bool:
    return bool(mf.tree_files(out / "features"))


def read_sources(out: Path) -> tuple[Path, Path | None] | None:
    """The log folder and ``--config`` file recorded in ``OUT/sources.json``, if any."""
    path = out / SOURCES_FILE
    if not path.is_file():
        return None
    sources = json.loads(path.read_text())
    config = sources.get("config")
    return Path(sources["logdir"]), Path(config) if config else None


def status(out: Path, logdir: Path | None = None, config_path: Path | None = None) -> list[StatusRow]:
    """Per run and stage: ``up to date``, ``stale (why)``, ``failed (error); quarantined ...`` or,
    for the later stages of a failed run, ``quarantined (why)``.

    Compares the manifest with the log folder (by default the one recorded in ``OUT/sources.json``)
    without running or recording anything.
    """
    out = Path(out)
    sources = read_sources(out)
    if logdir is None and sources is not None:
        logdir, config_path = sources
    if not (out / mf.MANIFEST_FILE).is_file():
        return []
    rows: list[StatusRow] = []
    with mf.open_manifest(out) as manifest:
        if logdir is None or not Path(logdir).is_dir():
            return [StatusRow(r.run, r.stage, _state(r.status, r.error, None)) for r in manifest.status()]
        campaign = _load(Path(logdir), config_path)
        folders = run_folders(Path(logdir))
        runs = [d.name for d in folders]
        noise = _noise_run(campaign, runs)
        any_stale = False
        for run_dir in folders:
            run = run_dir.name
            ingest_row = manifest.row(run, "ingest")
            why = manifest.needs(run, "ingest", _ingest_fingerprint(manifest, campaign, run_dir))
            rows.append(StatusRow(run, "ingest", _state_of(ingest_row, why)))
            if why or ingest_row is None:
                any_stale = True
                rows.append(StatusRow(run, "features", "stale (ingest stale)"))
                continue
            if ingest_row.status != "ok":
                rows.append(StatusRow(run, "features", "quarantined (ingest failed)"))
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
    if status_ == "ok":
        return "up to date"
    return f"failed ({error}); quarantined until its inputs, configuration or code change"


def states_by_stage(rows: list[StatusRow]) -> Mapping[tuple[str, str], str]:
    return {(r.run, r.stage): r.state for r in rows}
