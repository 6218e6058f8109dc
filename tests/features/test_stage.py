"""End to end: ``tirepipe features`` on the demo campaign, and its accuracy against the ground truth."""

from __future__ import annotations

import numpy as np
import pyarrow.dataset as ds
import pyarrow.parquet as pq
import pytest

from pipeline.cli import main
from pipeline.validate import validate_campaign

CONTRACT_COLUMNS = [
    "rev",
    "t_start_ns",
    "t_end_ns",
    "omega_rad_s",
    "t_lead_ns",
    "t_trail_ns",
    "contact_time_s",
    "contact_length_m",
    "radial_peak_diff",
    "lat_mean_rev",
    "lat_rms_rev",
    "lat_mean_cp",
    "lat_rms_cp",
    "defl_a2",
    "defl_a1",
    "defl_a0",
    "valid",
]
MODE_COLUMNS = ["t_start_ns", "t_end_ns", "speed_m_s", "mode", "freq_hz", "power_db"]


@pytest.fixture(scope="module")
def featured(demo_campaign):
    assert main(["features", str(demo_campaign.out)]) == 0
    table, separations = validate_campaign(demo_campaign.out, demo_campaign.logdir)
    return demo_campaign, table, separations


def test_tables_follow_the_contract(featured):
    campaign, _, _ = featured
    revs = ds.dataset(
        campaign.out / "features" / "revolutions", format="parquet", partitioning="hive"
    ).to_table()
    assert set(CONTRACT_COLUMNS) <= set(revs.column_names)
    assert {"run", "wheel"} <= set(revs.column_names)
    for name in CONTRACT_COLUMNS:
        field = revs.schema.field(name)
        assert b"unit" in (field.metadata or {}), name
    for name in ("t_start_ns", "t_end_ns", "t_lead_ns", "t_trail_ns"):
        assert str(revs.schema.field(name).type) == "int64"
    assert str(revs.schema.field("valid").type) == "bool"
    modes = ds.dataset(campaign.out / "features" / "modes", format="parquet", partitioning="hive").to_table()
    assert set(MODE_COLUMNS) <= set(modes.column_names)
    quality = pq.read_table(campaign.out / "features" / "quality" / "run=straight_30mph_30psi" / "wheel=FR")
    assert quality.column("sample_rate_hz")[0].as_py() == 5000.0
    assert "samples" in quality.column("sampling_advice")[0].as_py()


def test_every_revolution_is_found_with_its_bounds(featured):
    _, table, _ = featured
    rolling = table[table.true_revolutions > 0]
    assert (rolling.found == rolling.true_revolutions).all(), rolling[
        ["run", "wheel", "found", "true_revolutions"]
    ]
    assert (rolling.extra == 0).all(), rolling[["run", "wheel", "extra"]]
    assert (rolling.boundary_err_max <= 1.0).all(), rolling[["run", "wheel", "boundary_err_max"]]


def test_contact_length_and_edges(featured):
    _, table, _ = featured
    rolling = table[table.true_revolutions > 0]
    fast = rolling[rolling.sample_rate_hz == 5000.0]
    slow = rolling[rolling.sample_rate_hz == 1000.0]
    assert (fast.length_median_abs_err_pct <= 1.0).all(), fast[["run", "wheel", "length_median_abs_err_pct"]]
    assert (slow.length_median_abs_err_pct <= 3.0).all(), slow[["run", "wheel", "length_median_abs_err_pct"]]
    assert (rolling.edge_within_one_sample >= 0.95).all(), rolling[["run", "wheel", "edge_within_one_sample"]]


def test_radial_peak_difference_follows_fx(featured):
    _, table, _ = featured
    strong = table[table.fx_n >= 10]
    assert len(strong) >= 2  # braking (both wheels) and acceleration (driven front wheel)
    assert (strong.fx_sign_agreement >= 0.98).all(), strong[["run", "wheel", "fx_sign_agreement", "fx_n"]]


def test_lateral_features_follow_fy_on_sine_steer(featured):
    _, table, _ = featured
    sine = table[table.run.str.startswith("sine_")]
    assert len(sine) == 4
    assert (sine.r2_defl_a2 >= 0.95).all(), sine[["run", "wheel", "r2_defl_a2"]]
    assert (sine.r2_lat_mean_cp >= 0.95).all(), sine[["run", "wheel", "r2_lat_mean_cp"]]


def test_first_mode_separates_the_pressure_runs(featured):
    _, _, separations = featured
    at_30mph = [s for s in separations if abs(s.speed_m_s - 13.4) < 0.1]
    assert {s.wheel for s in at_30mph} == {"FR", "RL"}
    for item in at_30mph:
        assert len(item.by_pressure) >= 3 and item.separated, item
        lows = [item.by_pressure[p][0] for p in sorted(item.by_pressure)]
        assert np.all(np.diff(lows) > 0)  # higher pressure, higher first-mode frequency


def test_rejected_revolutions_are_kept_with_a_reason(featured):
    campaign, _, _ = featured
    table = pq.read_table(
        campaign.out / "features" / "revolutions" / "run=braking_40mph" / "wheel=FR"
    ).to_pandas()
    rejected = table[~table.valid]
    assert (rejected.reject_reason != "").all()
    assert (table[table.valid].reject_reason == "").all()
    # braking to a stop: the last slow revolutions are flagged, not dropped
    assert "speed_too_low" in ";".join(rejected.reject_reason) or table.speed_m_s.min() >= 2.0
