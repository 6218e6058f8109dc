"""The ingest stage: every run folder of a log folder -> ``OUT/ingested/run=<run>/``."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from ingest.calibration import RolesResult, build_roles
from ingest.registry import SIDE_FILE_SUFFIXES
from ingest.run import FileProgress, RunIngest, ingest_run_files
from ingest.writer import publish_run, staging_folder
from pipeline.config import CampaignConfig, load_config
from pipeline.stage_notes import StageNote, notes_from_notices, write_notes_file

CONFIG_FILE = "campaign.toml"
CONFIGURATION_ERROR = "configuration error: "  # how a stage's error text starts when campaign.toml is wrong
SOURCES_FILE = "sources.json"


@dataclass
class RunOutcome:
    run_id: str
    ingest: RunIngest
    roles: RolesResult = field(default_factory=RolesResult)
    run_dir: Path = Path()

    @property
    def notes(self) -> tuple[StageNote, ...]:
        """The readers' notices on the run's files, the losses among them counted."""
        return notes_from_notices(self.ingest.notices, self.run_dir)

    @property
    def configuration_errors(self) -> list[str]:
        """The roles whose channel is wrong, when that is the configuration's fault: none while a
        file of the run failed (the channels may be in it; the file's error is what to fix)."""
        return [] if self.ingest.failures else [e.reason for e in self.roles.errors]

    def errors(self) -> list[str]:
        """What failed the run, the configuration's errors first."""
        errors = [f"{CONFIGURATION_ERROR}{reason}" for reason in self.configuration_errors]
        errors += [s.error or f"{s.relative_name} failed" for s in self.ingest.failures]
        if self.ingest.failures and self.roles.errors:
            missing = sorted(e.reason.split(":", 1)[0].removeprefix("role ") for e in self.roles.errors)
            errors.append(f"roles not built, their channels are not ingested: {', '.join(missing)}")
        return errors


def run_folders(logdir: Path) -> list[Path]:
    """The run folders of a log folder (a folder of loose files is one run of its own)."""
    folders = [p for p in sorted(logdir.iterdir()) if p.is_dir() and not p.name.startswith(".")]
    if not folders and any(p.is_file() and p.name != CONFIG_FILE for p in logdir.iterdir()):
        return [logdir]
    return folders


def logdir_dbc_files(logdir: Path) -> tuple[Path, ...]:
    """The DBC files at the top of LOGDIR, beside the run folders, sorted by name (absolute paths):
    they decode the CAN logs of every run. None when LOGDIR is itself the one run (a folder of loose
    files, see :func:`run_folders`): its DBCs are then that run's own."""
    logdir = Path(logdir)
    if not logdir.is_dir() or run_folders(logdir) == [logdir]:
        return ()
    return tuple(
        p.resolve()
        for p in sorted(logdir.iterdir())
        if p.is_file() and not p.name.startswith(".") and p.suffix.lower() in SIDE_FILE_SUFFIXES
    )


def campaign_config(logdir: Path, config_path: Path | None) -> CampaignConfig:
    """``--config`` if given (it must exist), else ``LOGDIR/campaign.toml`` if present.

    Its ``dbc_files`` are the DBC files at the top of LOGDIR (:func:`logdir_dbc_files`) followed by
    those of ``[can] dbc``: with each run folder's own DBCs first, that is the order in which the DBCs
    decode a run (the first that defines an id wins), and every one of them is an input of every
    run's ingest fingerprint (``stage_inputs.ingest_files``).
    """
    if config_path is not None:
        config = load_config(config_path, required=True)
    else:
        config = load_config(logdir / CONFIG_FILE, required=False)
    top = logdir_dbc_files(logdir)
    if not top:
        return config
    configured = tuple(p for p in config.dbc_files if p.resolve() not in top)
    return dataclasses.replace(config, dbc_files=top + configured)


def ingest_one_run(
    run_dir: Path, out: Path, config: CampaignConfig, progress: FileProgress | None = None
) -> RunOutcome:
    """Ingest one run folder into a staging folder, add its roles, publish it.

    ``progress(file, fraction)`` is told how far the reading of each file of the run is.
    """
    ingested = out / "ingested"
    run_id = run_dir.name
    staging = staging_folder(ingested, run_id)
    options = {k: dict(v) for k, v in config.ingest_options.items()}
    result = ingest_run_files(run_dir, run_id, staging, config.dbc_files, options, progress)
    outcome = RunOutcome(run_id, result, run_dir=run_dir)
    if config.channels:
        outcome.roles = build_roles(staging, config.channels_for(run_id))
    if outcome.roles.errors:  # a role's channel is wrong: a configuration error, nothing published
        shutil.rmtree(staging, ignore_errors=True)
        return outcome
    write_notes_file(staging, outcome.notes)
    publish_run(staging, ingested, run_id)
    return outcome


def keep_config(config: CampaignConfig, out: Path) -> None:
    """Copy the configuration used into ``OUT/campaign.toml`` for the later stages (atomically)."""
    if config.source is None:
        return
    tmp = out / f".{CONFIG_FILE}.tmp"
    shutil.copyfile(config.source, tmp)
    os.replace(tmp, out / CONFIG_FILE)


def keep_sources(logdir: Path, out: Path, config_path: Path | None = None) -> None:
    """Record where the logs and the ``--config`` file are (``OUT/sources.json``): reports look
    there for reference forces, ``tirepipe reprocess`` for the campaign to bring up to date."""
    tmp = out / f".{SOURCES_FILE}.tmp"
    config = str(Path(config_path).resolve()) if config_path is not None else None
    tmp.write_text(json.dumps({"logdir": str(logdir.resolve()), "config": config}, indent=2) + "\n")
    os.replace(tmp, out / SOURCES_FILE)


def ingest_campaign(
    logdir: Path,
    out: Path,
    config_path: Path | None = None,
    progress: Callable[[int, int, str], FileProgress] | None = None,
) -> list[RunOutcome]:
    """Ingest every run of ``logdir`` into ``out``; a failing file never stops the others.

    ``progress(i, n, run)`` gives the callback told how far each file of the i-th of n runs is read.
    """
    config = campaign_config(logdir, config_path)
    out.mkdir(parents=True, exist_ok=True)
    keep_config(config, out)
    keep_sources(logdir, out, config_path)
    folders = run_folders(logdir)
    return [
        ingest_one_run(d, out, config, None if progress is None else progress(i, len(folders), d.name))
        for i, d in enumerate(folders, 1)
    ]
