"""``tirepipe run``: ingest -> features -> report for every run of a log folder, incrementally.

Each stage of each run is checked against ``OUT/manifest.sqlite`` (:mod:`pipeline.manifest`) and
runs only when its input files, its configuration or its code version changed, or its recorded
outputs are gone. A run that fails is recorded failed (quarantined) with its error; the other runs
go on. Runs are independent and go in parallel on an executor (:mod:`pipeline.executors`); only
this process (the client) writes the manifest. What a stage depends on is in
:mod:`pipeline.stage_inputs`, ``tirepipe status`` in :mod:`pipeline.status`.
"""

from __future__ import annotations

import heapq
import shutil
import time
from concurrent.futures import FIRST_COMPLETED, Executor, Future, wait
from dataclasses import dataclass, field
from pathlib import Path

from pipeline import manifest as mf
from pipeline.config import check_run_folders
from pipeline.executors import SerialExecutor, slots
from pipeline.ingest_stage import (
    CONFIG_FILE,
    CONFIGURATION_ERROR,
    keep_config,
    keep_sources,
    run_folders,
)
from pipeline.lock import out_lock
from pipeline.progress import Progress, Silent
from pipeline.report_stage import run_report_files
from pipeline.stage_inputs import (
    LoadedCampaign,
    features_fingerprint,
    features_outputs,
    gone_runs,
    has_ingested,
    ingest_fingerprint,
    load_campaign,
    noise_run,
    report_fingerprint,
    run_outputs,
    run_report_fingerprint,
    usable_noise,
)
from pipeline.stage_notes import StageNote, losses
from pipeline.tasks import (
    TaskOutcome,
    campaign_report_task,
    features_task,
    ingest_task,
    run_report_task,
)


@dataclass(frozen=True)
class StageResult:
    run: str  # manifest.CAMPAIGN for the report
    stage: str
    action: str  # ran | skipped | failed
    reason: str  # why it ran or was skipped
    error: str = ""
    seconds: float = 0.0
    notes: tuple[StageNote, ...] = ()  # an ingest's notes on the run's files


@dataclass(frozen=True)
class Recovered:
    """A run whose files were ingested with data lost (counted in ``losses``)."""

    run: str
    losses: tuple[StageNote, ...]


@dataclass
class RunSummary:
    """What a call did (``stages``) and what stays failed from before (``quarantined``: manifest
    rows of the log folder's runs whose last attempt failed and that this call did not redo)."""

    stages: list[StageResult] = field(default_factory=list)
    seconds: float = 0.0
    quarantined: list[mf.StageRow] = field(default_factory=list)
    recovered: list[Recovered] = field(default_factory=list)  # now or before: the manifest's state
    gone: list[str] = field(default_factory=list)  # runs in OUT whose folder is not in the log folder
    pruned: list[str] = field(default_factory=list)  # of those, the runs removed from OUT (--prune)

    @property
    def did_work(self) -> bool:
        return any(s.action != "skipped" for s in self.stages)

    @property
    def failed(self) -> list[StageResult]:
        return [s for s in self.stages if s.action == "failed"]

    @property
    def ok(self) -> bool:
        """Nothing failed now and nothing stays quarantined: the exit code 0 of ``run``."""
        return not self.failed and not self.quarantined

    @property
    def configuration_failed(self) -> bool:
        """A stage failed (now or before) on the configuration (a role's channel): exit code 2."""
        errors = [s.error for s in self.failed] + [r.error for r in self.quarantined]
        return any(e.startswith(CONFIGURATION_ERROR) for e in errors)

    def get(self, run: str, stage: str) -> StageResult | None:
        return next((s for s in self.stages if s.run == run and s.stage == stage), None)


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


# what a worker takes first: the earlier stages (the campaign report waits for every run's features),
# then the campaign report, then the runs' pages and recordings
PRIORITY = {"ingest": 3, "features": 2, "report": 0}
REFILL_S = 0.1  # how often free workers are looked for while tasks run, s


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
    result in the manifest as it comes back (the client alone writes the manifest).

    Per run: ingest, then features (once the standstill run the SNRs need is ingested), then the
    run's report page and recording. The campaign report follows the last features.
    """

    def __init__(
        self,
        manifest: mf.Manifest,
        campaign: LoadedCampaign,
        executor: Executor,
        selection: Selection,
        progress: Progress,
        runs: list[str],
    ) -> None:
        self.manifest, self.campaign, self.executor = manifest, campaign, executor
        self.selection, self.progress, self.runs = selection, progress, runs
        self.out = manifest.out
        self.noise = noise_run(campaign, runs)
        self.remote = not isinstance(executor, SerialExecutor)
        self.pending: dict[Future, _Pending] = {}
        self.ready: list[tuple] = []  # a heap of (-priority, order, item, fn, args)
        self.submitted = 0
        self.settled: dict[str, str | None] = {}  # run -> why its ingest is stale (None: it is not)
        self.features_seen: set[str] = set()
        self.wanted: set[str] = set()
        self.campaign_started = False
        self.results: list[StageResult] = []
        self.position: dict[str, str] = {}  # run -> "i/n", its place in the ingest order

    def _add(self, result: StageResult) -> None:
        self.results.append(result)
        what = result.reason
        if result.action == "ran":
            what = f"ran ({result.reason}) {result.seconds:.1f} s"
        elif result.action == "failed":
            what = f"FAILED: {result.error}"
        self.progress.done(result.stage, result.run, what)

    def _skip(self, run: str, stages: tuple[str, ...], why: str) -> None:
        for stage in stages:
            self._add(StageResult(run, stage, "skipped", why))

    def _submit(self, run: str, stage: str, fingerprint: mf.Fingerprint, reason: str, fn, *args) -> None:
        """Queue the task; :meth:`_fill` hands it to the executor when a worker is free."""
        expected = self.campaign.versions[stage] if self.remote else None
        priority = PRIORITY[stage] + (run == mf.CAMPAIGN)
        item = _Pending(run, stage, fingerprint, reason, 0.0, self.submitted)
        heapq.heappush(self.ready, (-priority, self.submitted, item, fn, (*args, expected)))
        self.submitted += 1

    def _fill(self) -> None:
        """Start the most urgent queued tasks while workers are free: the executor never holds a
        queue of its own, so a later, more urgent task (a features) never waits behind a page."""
        free = slots(self.executor) - len(self.pending) if self.ready else 0
        while self.ready and free > 0:
            _, _, item, fn, args = heapq.heappop(self.ready)
            item.started_at = time.time()
            self.pending[self.executor.submit(fn, *args)] = item
            free -= 1

    def _decide(self, run: str, stage: str, fingerprint: mf.Fingerprint, why: str | None, fn, *args) -> bool:
        """Submit the stage if it must run (or is forced); else record it skipped. True: submitted."""
        reason = self.selection.reason(stage, why)
        if reason:
            self._submit(run, stage, fingerprint, reason, fn, *args)
            return True
        self._add(_skipped(self.manifest, run, stage, fingerprint))
        return False

    def ingest(self, run_dir: Path) -> None:
        run = run_dir.name
        fingerprint = ingest_fingerprint(self.manifest, self.campaign, run_dir)
        why = self.manifest.needs(run, "ingest", fingerprint)
        if "ingest" not in self.selection.stages:
            self.settled[run] = why
            self._skip(run, ("ingest",), f"not selected, stale: {why}" if why else "not selected")
            return
        config = self.campaign.config
        label = "" if isinstance(self.progress, Silent) else f"[ingest {self.position[run]}] {run}"
        if not self._decide(run, "ingest", fingerprint, why, ingest_task, run_dir, self.out, config, label):
            self.settled[run] = None

    def _noise_ready(self) -> bool:
        return self.noise is None or self.noise in self.settled or self.noise not in self.wanted

    def start_ready(self) -> None:
        """Start the features of every ingested run (once the noise run is in), and the campaign
        report once no ingest or features is left."""
        if self._noise_ready():
            for run in [r for r in self.settled if r not in self.features_seen]:
                self.features_seen.add(run)
                self.features(run)
        queued = [*self.pending.values(), *(entry[2] for entry in self.ready)]
        busy = any(item.stage in ("ingest", "features") for item in queued)
        if not self.campaign_started and not busy and self.features_seen >= self.wanted:
            self.campaign_started = True
            self.campaign_report()

    def features(self, run: str) -> None:
        row = self.manifest.row(run, "ingest")
        stale = self.settled[run]
        if row is None or row.status != "ok" or stale:
            if stale:
                self._skip(run, ("features", "report"), f"ingest stale ({stale})")
            else:
                self._skip(
                    run, ("features", "report"), "quarantined (ingest failed)" if row else "not ingested"
                )
            return
        if "features" not in self.selection.stages:
            self._skip(run, ("features",), "not selected")
            self.run_report(run)
            return
        noise, missing = usable_noise(self.manifest, self.noise, run)
        fingerprint = features_fingerprint(self.manifest, self.campaign, run, noise)
        why = self.manifest.needs(run, "features", fingerprint)
        label = "" if isinstance(self.progress, Silent) else f"[features {self.position[run]}] {run}"
        args = (self.out, run, self.campaign.config, noise, label, missing)
        if not self._decide(run, "features", fingerprint, why, features_task, *args):
            self.run_report(run)

    def run_report(self, run: str) -> None:
        if "report" not in self.selection.stages:
            self._skip(run, ("report",), "not selected")
            return
        row = self.manifest.row(run, "features")
        if row is None or row.status != "ok":
            self._skip(run, ("report",), "quarantined (features failed)" if row else "no features")
            return
        fingerprint = run_report_fingerprint(self.manifest, self.campaign, run)
        why = self.manifest.needs(run, "report", fingerprint)
        self._decide(run, "report", fingerprint, why, run_report_task, self.out, run)

    def campaign_report(self) -> None:
        if "report" not in self.selection.stages:
            self._skip(mf.CAMPAIGN, ("report",), "not selected")
            return
        if not has_ingested(self.out):
            self._skip(mf.CAMPAIGN, ("report",), "no run ingested")
            return
        fingerprint = report_fingerprint(self.manifest, self.campaign, self.runs)
        why = self.manifest.needs(mf.CAMPAIGN, "report", fingerprint)
        if not why and not (self.out / "reports" / "index.html").is_file():
            why = "output missing: reports/index.html"
        pages_elsewhere = tuple(self.runs)  # every run folder's page comes from its own task
        self._decide(mf.CAMPAIGN, "report", fingerprint, why, campaign_report_task, self.out, pages_elsewhere)

    def _outputs(self, item: _Pending, outcome: TaskOutcome) -> dict[str, mf.FileState]:
        if item.stage == "ingest":
            files = run_outputs(self.out, item.run)
        elif item.stage == "features":
            files = features_outputs(self.out, item.run)
        else:
            files = {name: self.out / name for name in outcome.files if (self.out / name).is_file()}
        try:
            return mf.file_states(files)
        except OSError:
            return {}

    def finish(self, future: Future) -> None:
        item = self.pending.pop(future)
        try:
            outcome: TaskOutcome = future.result()
        except Exception as exc:  # the worker died or refused the task (other code): not the run's
            error = f"{type(exc).__name__}: {exc} (not recorded: retried by the next run)"
            self._add(StageResult(item.run, item.stage, "failed", item.reason, error))
            if item.stage == "ingest":
                self.settled[item.run] = "its ingest did not complete"
            elif item.stage == "features":
                self._skip(item.run, ("report",), "features did not complete")
            return
        status_ = "failed" if outcome.error else "ok"
        self.manifest.record(
            item.run,
            item.stage,
            item.fingerprint,
            self._outputs(item, outcome),
            status_,
            outcome.error,
            item.started_at,
            time.time(),
            outcome.seconds,
            outcome.notes,
        )
        action = "failed" if outcome.error else "ran"
        result = StageResult(
            item.run, item.stage, action, item.reason, outcome.error, outcome.seconds, outcome.notes
        )
        self._add(result)
        if item.stage == "ingest":
            self.settled[item.run] = None
        elif item.stage == "features":
            if outcome.error:
                self._skip(item.run, ("report",), "quarantined (features failed)")
            else:
                self.run_report(item.run)

    def run(self, folders: list[Path]) -> None:
        folders = sorted(folders, key=lambda d: d.name != self.noise)  # every features waits for it
        self.wanted = {d.name for d in folders}
        self.position = {d.name: f"{i}/{len(folders)}" for i, d in enumerate(folders, 1)}
        for stage in ("ingest", "features", "report"):
            self.progress.add(stage, len(folders))
        self.progress.add("report", 1)
        for run_dir in folders:
            self.ingest(run_dir)
        self.start_ready()
        self._fill()
        while self.pending:
            # the timeout: an executor may gain workers (a cluster still starting, or growing)
            done, _ = wait(list(self.pending), timeout=REFILL_S, return_when=FIRST_COMPLETED)
            for future in sorted(done, key=lambda f: self.pending[f].order):
                self.finish(future)
            self.start_ready()
            self._fill()


def _skipped(manifest: mf.Manifest, run: str, stage: str, fingerprint: mf.Fingerprint) -> StageResult:
    manifest.refresh_inputs(run, stage, fingerprint)
    row = manifest.row(run, stage)
    if row is not None and row.status == "failed":
        return StageResult(run, stage, "skipped", "quarantined: failed before, inputs unchanged", row.error)
    return StageResult(run, stage, "skipped", "up to date")


def _still_failed(manifest: mf.Manifest, runs: list[str], done: list[StageResult]) -> list[mf.StageRow]:
    """The failed manifest rows of the log folder's runs (and the campaign report) that this call
    did not attempt: they stay quarantined until their inputs change."""
    attempted = {(s.run, s.stage) for s in done if s.action != "skipped"}
    failed_now = {s.run for s in done if s.action == "failed"}
    known = {*runs, mf.CAMPAIGN}
    order = {run: i for i, run in enumerate(runs)}
    rows = [
        row
        for row in manifest.status()
        if row.status == "failed"
        and row.run in known
        and (row.run, row.stage) not in attempted
        and row.run not in failed_now
    ]
    return sorted(rows, key=lambda r: (order.get(r.run, len(order)), mf.STAGES.index(r.stage)))


def recovered_runs(manifest: mf.Manifest, runs: list[str]) -> list[Recovered]:
    """The runs of the log folder whose recorded ingest lost data of a file, in run order."""
    found = []
    for run in runs:
        row = manifest.row(run, "ingest")
        lost = tuple(losses(row.notes)) if row is not None else ()
        if lost:
            found.append(Recovered(run, lost))
    return found


def remove_run_outputs(manifest: mf.Manifest, run: str, everything: bool) -> None:
    """Remove the page and recording of a run whose folder is gone (and its manifest row), and with
    ``everything`` also its ingested data and features and all its manifest rows."""
    out = manifest.out
    for name in run_report_files(run):
        (out / name).unlink(missing_ok=True)
    manifest.forget(run, "report")
    if not everything:
        return
    folders = [out / "ingested" / f"run={run}", *(out / "features").glob(f"*/run={run}")]
    for folder in folders:
        shutil.rmtree(folder, ignore_errors=True)
    for stage in ("ingest", "features"):
        manifest.forget(run, stage)


def clean_leftovers(out: Path) -> list[Path]:
    """Remove what an interrupted run left behind (staging folders, half-swapped folders, temporary
    files: all hidden, never read); call it only while holding the OUT lock."""
    patterns = (
        "ingested/.staging-*",
        "ingested/.old-*",
        "features/*/.staging-*",
        "features/*/.old-*",
        "reports/.*.tmp-*",
        "reports/runs/.*.tmp-*",
        "recordings/.*.tmp-*",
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
    prune: bool = False,
) -> RunSummary:
    """Bring ``out`` up to date with ``logdir``: ingest, features and report where needed.

    A run of OUT whose folder is gone from ``logdir`` is left out of the campaign report, its page
    and recording are removed; its ingested data and features stay (``summary.gone``, "source gone"
    in ``tirepipe status``) until a call with ``prune`` removes them and its manifest rows.

    Holds the OUT lock (:mod:`pipeline.lock`) for its whole duration. Runs go in parallel on
    ``executor`` (default: in this process); the features of every run wait for the ingest of
    the campaign's standstill run, whose noise they compute SNRs against.
    """
    started = time.perf_counter()
    logdir, out = Path(logdir).resolve(), Path(out).resolve()  # workers may start elsewhere
    selection = selection or Selection()
    progress = progress or Silent()
    campaign = load_campaign(logdir, config_path)
    summary = RunSummary()
    folders = run_folders(logdir)
    runs = [d.name for d in folders]
    check_run_folders(campaign.config, runs)  # before anything is written to OUT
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
        summary.quarantined = _still_failed(manifest, runs, summary.stages)
        summary.recovered = recovered_runs(manifest, runs)
        summary.gone = gone_runs(manifest, runs)
        for run in summary.gone:
            remove_run_outputs(manifest, run, everything=prune)
        summary.pruned = list(summary.gone) if prune else []
    summary.seconds = time.perf_counter() - started
    return summary


def _differs(a: Path, b: Path) -> bool:
    return not b.is_file() or a.read_bytes() != b.read_bytes()
