"""A campaign without tire features: the regressions give empty tables with their columns, and the
campaign page says which feature family ran where instead of drawing empty plots."""

from __future__ import annotations

import pandas as pd

from pipeline.config import EMPTY_CONFIG
from reports.html import render_index
from reports.inputs import ReportInputs
from reports.regressions import (
    COLUMNS,
    alignment_table,
    longitudinal_comparison,
    ltr_note,
    pressure_classifier,
    regressions,
)

FAMILIES = pd.DataFrame(
    {
        "run": ["can_only", "can_only", "ros_only"],
        "family": ["tire", "tire", "tire"],
        "wheel": ["FR", "RL", "FR"],
        "status": ["skipped", "skipped", "skipped"],
        "reason": ["needs FR.encoder or FR.encoder_count", "needs RL.acc_radial", "needs FR.acc_radial"],
        "tables": ["", "", ""],
    }
)


def _inputs(families: pd.DataFrame | None = None) -> ReportInputs:
    empty = pd.DataFrame()
    return ReportInputs(
        empty, empty, empty, empty, EMPTY_CONFIG, "none", families if families is not None else empty
    )


def test_regressions_of_nothing_are_empty_tables_with_their_columns():
    inputs = _inputs()
    frame = regressions(inputs)
    assert frame.empty and list(frame.columns) == COLUMNS
    aligned = alignment_table(inputs)
    assert aligned.empty
    assert list(aligned.columns[:4]) == ["run", "wheel", "axle", "n"]
    assert {"lat_mean_cp_mean", "defl_a0_std", "defl_a2_median", "fy_est_n", "fy_mean_n"} <= set(
        aligned.columns
    )
    summary, confusion = pressure_classifier(inputs)
    assert summary["n_windows"] == 0 and confusion.empty
    assert confusion.index.name == "true_kpa" and confusion.columns.name == "predicted_kpa"
    comparison = longitudinal_comparison(inputs)
    assert comparison.empty and "phase" in comparison.columns
    assert ltr_note(inputs) == "LTR not computed: no run has tire features"


def test_the_ltr_note_says_which_family_ran_where():
    note = ltr_note(_inputs(FAMILIES))
    assert "no wheel" not in note
    assert "tire ran on no run, skipped on can_only, ros_only" in note
    assert "needs FR.encoder or FR.encoder_count" in note and "needs RL.acc_radial" in note


def test_campaign_page_without_tire_features():
    summary = pd.DataFrame(
        {
            "run": ["can_only", "ros_only"],
            "streams": [39, 2],
            "source_files": [1, 1],
            "duration_s": [9.1, 4.5],
            "families": ["tire skipped", "tire skipped"],
        }
    )
    inputs = _inputs(FAMILIES)
    _, confusion = pressure_classifier(inputs)
    extra = {"Pressure classifier": confusion, "Wheel alignment": alignment_table(inputs)}
    page = render_index(inputs, regressions(inputs), extra, summary=summary)
    assert "no wheel" not in page and "instrumented wheels none" not in page
    assert "No tire features in this campaign" in page and "tire ran on no run" in page
    assert "<tbody></tbody>" not in page and "<img" not in page  # no empty table, no empty plot
    assert "Cross-run comparisons" not in page and "Test conditions" not in page
    assert 'href="runs/can_only.html"' in page and 'href="runs/ros_only.html"' in page
