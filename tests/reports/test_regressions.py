"""reports.regressions: the line fits on hand-made data, and seed 001 chapter 4 on the demo campaign."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from pipeline.cli import main
from pipeline.config import EMPTY_CONFIG
from pipeline.report_inputs import ReportInputs, load_report_inputs
from reports.regressions import (
    ANALYSES,
    METHODS,
    alignment_table,
    detect_onset,
    fit_line,
    fit_location,
    longitudinal_comparison,
    ltr_note,
    pressure_classifier,
    regressions,
    to_markdown,
)

CONTRACT = ["run", "wheel", "feature", "target", "slope", "intercept", "rmse", "r2", "n"]
KEY = ["analysis", "run", "wheel", "feature", "target", "method"]
THESIS_LOAD_TRANSFER_R2 = (0.53, 0.91)  # seed 001 §4.3


# ------------------------------------------------------------------------------------ hand-made data


def _noisy_line(n: int = 200, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = rng.uniform(-2.0, 3.0, n)
    return x, 2.5 * x - 1.0 + rng.normal(0.0, 0.2, n)


@pytest.mark.parametrize("method", METHODS)
def test_exact_line_is_recovered_by_every_method(method):
    x = np.linspace(0.0, 10.0, 21)
    fit = fit_line(x, 3.0 * x + 4.0, method)
    assert fit.slope == pytest.approx(3.0)
    assert fit.intercept == pytest.approx(4.0)
    assert fit.r2 == pytest.approx(1.0)
    assert fit.rmse == pytest.approx(0.0, abs=1e-9)
    assert fit.n == 21


def test_nans_are_dropped_and_counted_out():
    x = np.array([0.0, 1.0, np.nan, 3.0, 4.0, 5.0])
    y = np.array([1.0, 3.0, 5.0, np.nan, 9.0, np.inf])
    fit = fit_line(x, y)
    assert fit.n == 3
    assert (fit.slope, fit.intercept) == pytest.approx((2.0, 1.0))


def test_degenerate_and_bad_input():
    assert math.isnan(fit_line([1.0], [2.0]).slope)
    constant_x = fit_line([2.0, 2.0, 2.0], [1.0, 2.0, 3.0], "huber")
    assert math.isnan(constant_x.slope) and constant_x.n == 3
    with pytest.raises(ValueError, match="method"):
        fit_line([1, 2], [1, 2], "lasso")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="length"):
        fit_line([1, 2, 3], [1, 2])


def test_ols_matches_numpy_and_scores_are_of_the_line():
    x, y = _noisy_line()
    fit = fit_line(x, y, "ols")
    slope, intercept = np.polyfit(x, y, 1)
    assert (fit.slope, fit.intercept) == pytest.approx((slope, intercept))
    residual = y - (slope * x + intercept)
    assert fit.rmse == pytest.approx(np.sqrt(np.mean(residual**2)))
    assert fit.r2 == pytest.approx(np.corrcoef(x, y)[0, 1] ** 2)


def test_theil_sen_is_scipys():
    x, y = _noisy_line(60)
    fit = fit_line(x, y, "theil_sen")
    reference = stats.theilslopes(y, x)
    assert (fit.slope, fit.intercept) == pytest.approx((reference.slope, reference.intercept))
    # r2 / rmse are those of the Theil-Sen line, not of OLS
    residual = y - (reference.slope * x + reference.intercept)
    assert fit.rmse == pytest.approx(np.sqrt(np.mean(residual**2)))


def test_robust_and_ols_agree_on_clean_data():
    x, y = _noisy_line()
    fits = {m: fit_line(x, y, m) for m in METHODS}
    for fit in fits.values():
        assert fit.slope == pytest.approx(2.5, abs=0.05)
        assert fit.intercept == pytest.approx(-1.0, abs=0.1)
        assert fit.r2 > 0.99
    assert fits["huber"].slope == pytest.approx(fits["ols"].slope, abs=0.01)


def test_robust_fits_resist_injected_outliers_where_ols_does_not():
    x, y = _noisy_line(200, seed=7)
    y = y.copy()
    outliers = np.argsort(x)[-20:]  # the 10 % of points with the largest x, pulled far down
    y[outliers] -= 40.0
    ols, theil_sen, huber = (fit_line(x, y, m) for m in METHODS)
    assert abs(ols.slope - 2.5) > 2.0  # OLS is dragged by the outliers
    assert theil_sen.slope == pytest.approx(2.5, abs=0.5)
    assert huber.slope == pytest.approx(2.5, abs=0.3)
    assert abs(huber.slope - ols.slope) > 2.0 and abs(theil_sen.slope - ols.slope) > 1.5
    # every method scores its own line on all the data: the robust lines have larger rmse
    assert huber.rmse > ols.rmse and huber.n == ols.n == 200


def test_fit_location_mean_median_huber():
    y = np.r_[np.random.default_rng(3).normal(5.0, 0.1, 50), [100.0, np.nan]]
    mean, median, huber = (fit_location(y, m) for m in METHODS)
    assert mean.n == 51 and math.isnan(mean.slope) and math.isnan(mean.r2)
    assert mean.intercept == pytest.approx(np.nanmean(y))
    assert median.intercept == pytest.approx(np.nanmedian(y))
    assert huber.intercept == pytest.approx(5.0, abs=0.05)
    assert mean.intercept > 6.5


def test_detect_onset_of_a_ramp():
    t = np.arange(0.0, 10.0, 0.1)
    rng = np.random.default_rng(0)
    signal = np.clip(t - 3.0, 0.0, 1.0) * 0.8 + rng.normal(0, 0.002, len(t))
    onset = detect_onset(t, signal, min_peak=0.1, noise_floor=0.005)
    assert onset is not None and t[onset] == pytest.approx(3.05, abs=0.15)
    assert detect_onset(t, rng.normal(0, 0.002, len(t)), min_peak=0.1, noise_floor=0.005) is None


def test_to_markdown_table():
    frame = pd.DataFrame(
        {"run": ["a|b", "*"], "slope": [23394.55, 0.000012345], "r2": [0.91234, np.nan], "n": [10, 3]}
    )
    text = to_markdown(frame)
    lines = text.strip().split("\n")
    assert lines[0] == "| run | slope | r2 | n |"
    assert lines[1] == "|---|---:|---:|---:|"
    assert lines[2] == "| a\\|b | 23395 | 0.9123 | 10 |"
    assert lines[3] == "| * | 1.234e-05 |  | 3 |"


def _empty_inputs(revolutions: pd.DataFrame | None = None) -> ReportInputs:
    empty = pd.DataFrame()
    revs = empty if revolutions is None else revolutions
    return ReportInputs(revs, empty, empty, empty, EMPTY_CONFIG, "none")


def test_empty_campaign_gives_empty_tables():
    inputs = _empty_inputs()
    frame = regressions(inputs)
    assert frame.empty and set(CONTRACT) <= set(frame.columns)
    summary, confusion = pressure_classifier(inputs)
    assert summary["n_windows"] == 0 and confusion.empty
    assert "not computed" in ltr_note(inputs)


def _four_wheel_steering() -> pd.DataFrame:
    """FL and FR on different revolution clocks, load swinging between them with a sine."""
    rng = np.random.default_rng(5)
    frames = []
    for wheel, sign, t0 in (("FL", -1.0, 0.0), ("FR", 1.0, 0.037)):
        t = t0 + np.arange(0.0, 12.0, 0.12)
        fz = 4000.0 + sign * 1200.0 * np.sin(2 * np.pi * 0.3 * t)
        frames.append(
            pd.DataFrame(
                {
                    "run": "sine",
                    "wheel": wheel,
                    "t_centre_ns": (t * 1e9).astype(np.int64),
                    "contact_length_m": 0.06 + 1.5e-5 * fz + rng.normal(0, 5e-4, len(t)),
                    "fz_n": fz,
                    "valid": True,
                    "maneuver": "other",
                }
            )
        )
    return pd.concat(frames, ignore_index=True)


def test_ltr_where_both_wheels_of_an_axle_are_instrumented():
    inputs = _empty_inputs(_four_wheel_steering())
    frame = regressions(inputs)
    ltr = frame[frame["analysis"] == "ltr"]
    assert set(ltr["wheel"]) == {"FL+FR"} and set(ltr["method"]) == set(METHODS)
    assert set(ltr["feature"]) == {"ltr_contact_length"} and set(ltr["target"]) == {"ltr_fz"}
    run = ltr[(ltr["run"] == "sine") & (ltr["method"] == "ols")].iloc[0]
    assert run["r2"] > 0.95 and run["slope"] > 1.0  # contact length moves less than load
    assert "from contact lengths for FL+FR" in ltr_note(inputs)


# ------------------------------------------------------------------------------------ demo campaign


@pytest.fixture(scope="module")
def inputs(demo_campaign) -> ReportInputs:
    assert main(["features", str(demo_campaign.out)]) == 0
    return load_report_inputs(demo_campaign.out)


@pytest.fixture(scope="module")
def table(inputs) -> pd.DataFrame:
    return regressions(inputs)


def _select(table: pd.DataFrame, **where: str) -> pd.DataFrame:
    mask = np.ones(len(table), dtype=bool)
    for column, value in where.items():
        mask &= table[column] == value
    return table[mask]


def test_table_shape(table):
    assert list(table.columns[:2]) == ["analysis", "run"] and set(CONTRACT) <= set(table.columns)
    assert not table.duplicated(KEY).any()
    assert set(table["analysis"]) <= set(ANALYSES)
    assert set(table["analysis"]) == set(ANALYSES) - {"ltr"}  # FR + RL: no axle or side pair
    counts = table.groupby(KEY[:-1]).size()
    assert (counts == len(METHODS)).all()  # every fit has its OLS, Theil-Sen and Huber rows
    assert (table["n"] >= 5).all() and table["r2"].dropna().le(1.0).all()
    assert (table["run"] == "*").any()


def test_lateral_fits_on_the_sine_runs(inputs, table):
    steering_runs = inputs.revolutions.query("maneuver in ['sine_steer', 'lane_change', 'steady_state']")
    lateral = _select(table, analysis="lateral")
    assert set(lateral["run"]) == {*steering_runs["run"].unique(), "*"}
    sine = lateral[lateral["run"].str.startswith("sine")]
    assert set(sine["wheel"]) == {"FR", "RL"}
    assert (sine["r2"] >= 0.95).all(), sine[["run", "wheel", "feature", "method", "r2"]]
    assert (sine.loc[sine["feature"] == "defl_a2", "slope"] < 0).all()
    assert len(sine) == 2 * 2 * 2 * len(METHODS)  # runs x wheels x features x methods


def test_load_transfer_on_the_steering_runs(inputs, table):
    fits = _select(table, analysis="load_transfer", method="ols")
    steering = fits[fits["note"].str.contains("steering onset") & (fits["run"] != "*")]
    names = set(inputs.revolutions.query("maneuver in ['sine_steer', 'lane_change', 'steady_state']").run)
    assert set(steering["run"]) == names
    assert (steering["r2"] >= THESIS_LOAD_TRANSFER_R2[0]).all(), steering[["run", "wheel", "r2"]]
    assert (steering["slope"] > 0).all()  # more contact length, more load
    # the reset leaves out the revolutions before the onset
    total = inputs.revolutions.groupby(["run", "wheel"]).size()
    for row in steering.itertuples():
        assert row.n < total[(row.run, row.wheel)]
    pooled = _select(fits, run="*")
    assert set(pooled["wheel"]) == {"FR", "RL"} and (pooled["r2"] >= THESIS_LOAD_TRANSFER_R2[0]).all()


def test_longitudinal_regressor_on_braking(table, inputs):
    braking = _select(table, analysis="longitudinal", run="braking_40mph", target="fx_n")
    assert set(braking["wheel"]) == {"FR", "RL"}
    assert (braking["slope"] > 0).all()
    assert len(_select(table, analysis="longitudinal", run="*", target="ax_m_s2")) == 2 * len(METHODS)
    phases = longitudinal_comparison(inputs).set_index(["wheel", "phase"])
    # front-wheel drive: the front tire's regressor is positive when driving, the rear's is not
    assert phases.loc[("FR", "driving"), "mean"] > phases.loc[("RL", "driving"), "mean"] + 50
    assert phases.loc[("FR", "braking"), "mean"] < 0 and phases.loc[("RL", "braking"), "mean"] < 0


def test_pressure_classifier_separates_25_30_35_psi(inputs, table):
    psi = [172.4, 206.8, 241.3]  # 25, 30, 35 psi
    pressure_runs = {"pressure_25psi_30mph", "pressure_30psi_30mph", "pressure_35psi_30mph"}
    first, confusion_first = pressure_classifier(inputs)  # the first mode alone
    assert first["speed_m_s"] == pytest.approx(13.4) and first["modes"] == [1]
    assert set(psi) <= set(confusion_first.index) and first["accuracy"] >= 0.9
    assert confusion_first.to_numpy().sum() == first["n_windows"] == len(first["windows"])
    for window in first["windows"]:  # every window of the three pressure runs right
        if window["run"] in pressure_runs:
            assert window["predicted_kpa"] == window["true_kpa"], window
    centroids = [first["centroids_hz"][k][0] for k in psi]
    assert centroids == sorted(centroids)  # stiffer tire, higher first mode
    # the first two modes together: every window right, the 155 kPa underinflated FR included
    both, confusion = pressure_classifier(inputs, modes=(1, 2))
    assert both["accuracy"] == 1.0
    assert (confusion.to_numpy() == np.diag(np.diag(confusion.to_numpy()))).all(), confusion
    assert all(confusion.loc[k, k] > 0 for k in psi)
    pressure = _select(table, analysis="pressure", wheel="*", method="ols")
    assert len(pressure) == 1 and pressure["slope"].iloc[0] > 0 and pressure["r2"].iloc[0] > 0.8


def test_alignment_offsets(inputs, table):
    offsets = _select(table, analysis="alignment", target="straight_offset")
    assert set(offsets["wheel"]) == {"FR", "RL"} and offsets["slope"].isna().all()
    aligned = alignment_table(inputs).set_index(["run", "wheel"])
    both = aligned.loc["*"]
    assert set(both.index) == {"FR", "RL"}
    for wheel in ("FR", "RL"):
        # the straight-run deflection, through the lateral fit, gives the force of the toe
        est, true = both.loc[wheel, "fy_est_n"], both.loc[wheel, "fy_mean_n"]
        assert abs(true) > 50 and np.sign(est) == np.sign(true) and abs(est - true) < 0.25 * abs(true)


def test_no_ltr_on_the_demo(inputs, table):
    assert _select(table, analysis="ltr").empty
    note = ltr_note(inputs)
    assert "not computed" in note and "FR, RL" in note


def test_markdown_of_the_demo_table(table):
    text = to_markdown(table.drop(columns="note"))
    assert text.count("\n") == len(table) + 2
    assert "| lateral | sine_low_25mph | FR | defl_a2 | fy_n | ols |" in text
