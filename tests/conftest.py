"""Shared fixtures: a generated demo campaign, ingested once per test session."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest

from pipeline.cli import main

DEMO_SEED = 3


@dataclass(frozen=True)
class Campaign:
    logdir: Path  # the generated logs (with truth/)
    out: Path  # OUT after `tirepipe ingest`

    def run(self, run_id: str) -> Path:
        """The ingested run folder ``OUT/ingested/run=<run_id>``."""
        return self.out / "ingested" / f"run={run_id}"


@pytest.fixture(scope="session")
def demo_campaign(tmp_path_factory) -> Campaign:
    """The demo campaign (16 runs, every maneuver, 1 and 5 kHz), generated and ingested."""
    root = tmp_path_factory.mktemp("demo_campaign")
    logdir, out = root / "logs", root / "out"
    assert main(["generate", "--campaign", "demo", "--seed", str(DEMO_SEED), str(logdir)]) == 0
    assert main(["ingest", str(logdir), "--out", str(out)]) == 0
    return Campaign(logdir, out)
