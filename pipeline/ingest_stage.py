"""The ingest stage: every run folder of a log folder -> ``OUT/ingested/run=<run>/``."""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from ingest.calibration import RolesResult, build_roles
from ingest.run import RunIngest, ingest_run_files
from ingest.writer import publish_run, staging_folder
from pipeline.config import CampaignConfig, load_config

CONFIG_FILE = "campaign.toml"
SOURCES_FILE = "sources.json"


@dataclass
class RunOutcome:
    run_id: str
    ingest: RunIngest
    roles: RolesResult = field(default_factory=RolesResult)


def run_folders(logdir: Path) -> list[Path]:
    """The run folders of a log folder (a folder of loose files is one run of its own)."""
    folders = [p for p in sorted(logdir.iterdir()) if p.is_dir() and not p.name.startswith(".")]
    if not folders and any(p.is_file() and p.name != CONFIG_FILE for p in logdir.iterdir()):
        return [logdir]
    return folders


def campaign_config(logdir: Path, config_path: Path | None) -> CampaignConfig:
    """``--config`` if given (it must exist), else ``LOGDIR/campaign.toml`` if present."""
    if config_path is not None:
        return load_config(config_path, required=True)
    return load_config(logdir / CONFIG_FILE, required=False)


def ingest_one_run(run_dir: Path, out: Path, config: CampaignConfig) -> RunOutcome:
    """Ingest one run folder into a staging folder, add its roles, publish it."""
    ingested = out / "ingested"
    run_id = run_dir.name
    staging = staging_folder(ingested, run_id)
    options = {k: dict(v) for k, v in config.ingest_options.items()}
    result = ingest_run_files(run_dir, run_id, staging, config.dbc_files, options)
    outcome = RunOutcome(run_id, result)
    if config.channels:
        outcome.roles = build_roles(staging, config.channels)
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


def ingest_campaign(logdir: Path, out: Path, config_path: Path | None = None) -> list[RunOutcome]:
    """Ingest every run of ``logdir`` into ``out``; a failing file never stops the others."""
    config = campaign_config(logdir, config_path)
    out.mkdir(parents=True, exist_ok=True)
    keep_config(config, out)
    keep_sources(logdir, out, config_path)
    return [ingest_one_run(run_dir, out, config) for run_dir in run_folders(logdir)]
