"""``tirepipe status OUT``: the state of every run and stage, from the manifest and the log folder."""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from pipeline import manifest as mf
from pipeline.ingest_stage import SOURCES_FILE, run_folders
from pipeline.stage_inputs import (
    LoadedCampaign,
    features_fingerprint,
    gone_runs,
    ingest_fingerprint,
    load_campaign,
    noise_run,
    report_fingerprint,
    run_report_fingerprint,
    usable_noise,
)
from pipeline.stage_notes import loss_summary

SOURCE_GONE = "source gone (no such run folder in the log folder): left out of the report, kept until --prune"


@dataclass(frozen=True)
class StatusRow:
    run: str
    stage: str
    state: str  # "up to date", "stale (why)", "failed (error)"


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
    for the later stages of a failed run, ``quarantined (why)``; an ingest that lost data of a file
    adds ``; recovered with loss: <file>: kept <n> of <m> <unit> ...``.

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
    with mf.open_manifest_readonly(out) as manifest:
        if logdir is None or not Path(logdir).is_dir():
            return [StatusRow(r.run, r.stage, _state_of(r, None)) for r in manifest.status()]
        campaign = load_campaign(Path(logdir), config_path)
        folders = run_folders(Path(logdir))
        runs = [d.name for d in folders]
        noise = noise_run(campaign, runs)
        any_stale = False
        for run_dir in folders:
            run = run_dir.name
            for stage, state in _run_states(manifest, campaign, run_dir, noise):
                rows.append(StatusRow(run, stage, state))
                any_stale = any_stale or (stage != "report" and state.startswith("stale"))
        for run in gone_runs(manifest, runs):
            rows.append(StatusRow(run, "ingest", SOURCE_GONE))
        row = manifest.row(mf.CAMPAIGN, "report")
        why = "earlier stages stale" if any_stale else None
        if why is None and row is not None:
            why = manifest.needs(mf.CAMPAIGN, "report", report_fingerprint(manifest, campaign, runs))
        rows.append(StatusRow(mf.CAMPAIGN, "report", _state_of(row, why)))
    return rows


def _run_states(
    manifest: mf.Manifest, campaign: LoadedCampaign, run_dir: Path, noise: str | None
) -> list[tuple[str, str]]:
    """The state of each stage of one run, earliest first."""
    run = run_dir.name
    checks = (
        ("ingest", lambda: ingest_fingerprint(manifest, campaign, run_dir)),
        (
            "features",
            lambda: features_fingerprint(manifest, campaign, run, usable_noise(manifest, noise, run)[0]),
        ),
        ("report", lambda: run_report_fingerprint(manifest, campaign, run)),
    )
    states: list[tuple[str, str]] = []
    for index, (stage, fingerprint) in enumerate(checks):
        row = manifest.row(run, stage)
        why = manifest.needs(run, stage, fingerprint())
        states.append((stage, _state_of(row, why)))
        later = [name for name, _ in checks[index + 1 :]]
        if why or row is None:
            return states + [(name, f"stale ({stage} stale)") for name in later]
        if row.status != "ok":
            return states + [(name, f"quarantined ({stage} failed)") for name in later]
    return states


def _state_of(row: mf.StageRow | None, why: str | None) -> str:
    if row is None:
        return f"stale ({why or 'never run'})"
    state = _state(row.status, row.error, why)
    if why:
        return state
    lost = loss_summary(row.notes)
    notes = [f"note: {n.text()}" for n in row.notes if not n.is_loss and row.stage != "ingest"]
    return "; ".join([state, *([lost] if lost else []), *notes])


def _state(status_: str, error: str, why: str | None) -> str:
    if why:
        return f"stale ({why})"
    if status_ == "ok":
        return "up to date"
    return f"failed ({error}); quarantined until its inputs, configuration or code change"


def states_by_stage(rows: list[StatusRow]) -> Mapping[tuple[str, str], str]:
    return {(r.run, r.stage): r.state for r in rows}
