"""Fixtures shared by the pipeline tests."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from pipeline import versions
from pipeline.cli import main

SMOKE_RUNS = ("braking_30mph", "sine_med_30mph", "standstill_noise", "straight_30mph_30psi")


@pytest.fixture(scope="session")
def code_versions_at_start() -> dict[str, str]:
    """The code versions, computed once: editing the tree while the tests run is not a code change."""
    return versions.stage_code_versions()


@pytest.fixture
def pinned_code_versions(monkeypatch, code_versions_at_start) -> dict[str, str]:
    """Every stage's code version fixed at :func:`code_versions_at_start` for one test."""
    monkeypatch.setattr(versions, "stage_code_versions", lambda: dict(code_versions_at_start))
    return code_versions_at_start


@pytest.fixture(scope="session")
def smoke_campaign(tmp_path_factory) -> Callable[[int], Path]:
    """``smoke_campaign(seed)``: the smoke campaign with ``seed`` in a fresh folder (its 4 runs checked)."""

    def generate(seed: int) -> Path:
        folder = tmp_path_factory.mktemp("smoke") / "logs"
        assert main(["generate", "--campaign", "smoke", "--seed", str(seed), str(folder)]) == 0
        assert sorted(p.name for p in folder.iterdir() if p.is_dir()) == list(SMOKE_RUNS)
        return folder

    return generate
