"""Processing a run in slices gives the same features as processing it whole."""

from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq

from features import tire
from pipeline import features_stage
from pipeline.config import load_config


def _revolutions(campaign, run: str, wheel: str):
    path = campaign.out / "features" / "revolutions" / f"run={run}" / f"wheel={wheel}" / "part-0.parquet"
    return pq.read_table(path).to_pandas()


def test_sliced_run_equals_whole_run(demo_campaign, monkeypatch):
    config = load_config(demo_campaign.out / "campaign.toml")
    run = "lane_change_45mph"
    noise = features_stage.noise_record(demo_campaign.out, config)
    features_stage.features_for_run(demo_campaign.out, run, config, noise)
    whole = {w: _revolutions(demo_campaign, run, w) for w in ("FR", "RL")}
    monkeypatch.setattr(tire, "CHUNK_S", 2.5)
    monkeypatch.setattr(tire, "MARGIN_S", 0.8)
    seen: dict[str, list[float]] = {}
    features_stage.features_for_run(
        demo_campaign.out, run, config, noise, lambda what, f: seen.setdefault(what, []).append(f)
    )
    assert sorted(seen) == ["tire FR", "tire RL"]
    for fractions in seen.values():  # one report per slice, increasing to the whole record
        assert len(fractions) > 3 and fractions == sorted(fractions) and fractions[-1] == 1.0
    for wheel, reference in whole.items():
        sliced = _revolutions(demo_campaign, run, wheel)
        assert len(sliced) == len(reference) > 100
        np.testing.assert_array_equal(sliced.t_start_ns, reference.t_start_ns)
        np.testing.assert_array_equal(sliced.rev, np.arange(len(sliced)))
        np.testing.assert_allclose(sliced.contact_length_m, reference.contact_length_m, rtol=1e-6)
        np.testing.assert_allclose(sliced.radial_peak_diff, reference.radial_peak_diff, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(sliced.defl_a2, reference.defl_a2, rtol=0.02, atol=1e-3)
        np.testing.assert_allclose(sliced.lat_mean_cp, reference.lat_mean_cp, rtol=0.02, atol=0.05)
    features_stage.features_for_run(demo_campaign.out, run, config, noise)  # leave the whole-run result
