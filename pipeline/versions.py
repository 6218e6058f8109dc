"""The code version of each stage: a hash of the source files its results depend on."""

from __future__ import annotations

from pathlib import Path

from pipeline import manifest as mf

ROOT = Path(__file__).resolve().parent.parent
PIPELINE = ROOT / "pipeline"
CODE = {
    "ingest": ([ROOT / "ingest"], [PIPELINE / "ingest_stage.py", PIPELINE / "config.py"]),
    "features": ([ROOT / "features"], [PIPELINE / "features_stage.py", PIPELINE / "roles_io.py"]),
    "report": (
        [ROOT / "reports"],
        [
            PIPELINE / "report_stage.py",
            PIPELINE / "report_inputs.py",
            PIPELINE / "recording_inputs.py",
        ],
    ),
}


def stage_code_versions() -> dict[str, str]:
    """The code version of each stage, read from the source files now."""
    return {stage: mf.code_version(folders, files) for stage, (folders, files) in CODE.items()}


_AT_IMPORT = stage_code_versions()  # the code this process imported (a fork server's workers inherit it)


def loaded_code_versions() -> dict[str, str]:
    """The code versions of the source this process imported: a worker's answer to "which code runs
    here" (a long-lived worker whose files changed on disk since still runs, and reports, the old code)."""
    return dict(_AT_IMPORT)
