"""End to end: ``tirepipe report`` on the demo writes the report, the regressions and the recordings."""

from __future__ import annotations

import subprocess

import pyarrow.parquet as pq
import pytest

from pipeline.cli import main
from reports.recording import rerun_env, view_command

CONTRACT = ["run", "wheel", "feature", "target", "slope", "intercept", "rmse", "r2", "n"]


@pytest.fixture(scope="module")
def reported(demo_campaign):
    assert main(["features", str(demo_campaign.out)]) == 0
    assert main(["report", str(demo_campaign.out)]) == 0
    return demo_campaign


def test_regressions_table_follows_the_contract(reported):
    table = pq.read_table(reported.out / "reports" / "regressions.parquet")
    assert set(CONTRACT) <= set(table.column_names)
    frame = table.to_pandas()
    assert len(frame) > 50
    lateral = frame[
        (frame.feature == "defl_a2") & (frame.target == "fy_n") & frame.run.str.startswith("sine")
    ]
    assert len(lateral) >= 4 and (lateral[lateral.method == "ols"].r2 >= 0.95).all()
    for name in ("regressions.csv", "regressions.md", "pressure_confusion.csv", "alignment.csv", "notes.md"):
        assert (reported.out / "reports" / name).stat().st_size > 0


def test_html_report_is_self_contained_and_links_every_run(reported):
    index = (reported.out / "reports" / "index.html").read_text()
    runs = sorted(p.name.split("=", 1)[1] for p in (reported.out / "features" / "revolutions").glob("run=*"))
    for run in runs:
        assert f"runs/{run}.html" in index
        page = (reported.out / "reports" / "runs" / f"{run}.html").read_text()
        assert "http://" not in page and "https://" not in page and "<script src" not in page
    assert "data:image/png;base64," in index


def test_every_run_has_a_valid_recording(reported):
    recordings = sorted((reported.out / "recordings").glob("*.rrd"))
    runs = sorted(p.name.split("=", 1)[1] for p in (reported.out / "features" / "revolutions").glob("run=*"))
    assert [p.stem for p in recordings] == runs
    assert not list((reported.out / "recordings").glob(".*tmp"))
    for path in recordings[:3]:
        command = [view_command(path)[0], "rrd", "verify", str(path)]
        result = subprocess.run(command, env=rerun_env(), capture_output=True, text=True, timeout=120)
        assert result.returncode == 0, result.stderr


def test_view_prints_how_to_open_without_a_display(reported, capsys, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["view", "sine_med_30mph", "--out", str(reported.out)]) == 0
    assert "sine_med_30mph.rrd" in capsys.readouterr().out
    assert main(["view", "no_such_run", "--out", str(reported.out)]) == 2


def test_html_regressions_equal_the_parquet(reported):
    from io import StringIO

    import pandas as pd

    stored = pq.read_table(reported.out / "reports" / "regressions.parquet").to_pandas()
    tables = pd.read_html(StringIO((reported.out / "reports" / "index.html").read_text()))
    shown = pd.concat([t for t in tables if {"feature", "target", "slope", "r2"} <= set(t.columns)])
    assert len(shown) == len(stored)
    key = ["analysis", "run", "wheel", "feature", "target", "method"]
    merged = stored.merge(shown, on=key, suffixes=("", "_html"))
    assert len(merged) == len(stored)
    for column in ("slope", "intercept", "rmse", "r2", "n"):
        a, b = merged[column].to_numpy(float), merged[f"{column}_html"].to_numpy(float)
        both = ~(pd.isna(a) | pd.isna(b))
        assert (pd.isna(a) == pd.isna(b)).all(), column
        assert abs(a[both] - b[both]).max() <= 1e-6 * (abs(a[both]).max() + 1), column
