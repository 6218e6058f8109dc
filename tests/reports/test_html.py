"""The HTML report of the demo campaign: self-contained pages, tables equal to their frames."""

from __future__ import annotations

import base64
import dataclasses
import re
import time
from html.parser import HTMLParser
from io import StringIO
from xml.etree import ElementTree

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pyarrow.dataset as ds
import pytest

from pipeline.cli import main
from pipeline.report_inputs import load_report_inputs
from pipeline.report_stage import IngestedSignals
from reports import plots
from reports.html import (
    format_value,
    frame_to_html,
    ltr_pairs,
    regression_points,
    render_report,
    run_page_name,
)
from reports.regressions import alignment_table, fit_line, pressure_classifier, regressions

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _clock_offsets(out) -> pd.DataFrame:
    parts = []
    for folder in sorted((out / "ingested").glob("run=*")):
        stream = folder / "stream=clock_offsets"
        if stream.is_dir():
            frame = ds.dataset(stream, format="parquet").to_table().to_pandas()
            frame.insert(0, "run", folder.name.removeprefix("run="))
            parts.append(frame)
    return pd.concat(parts, ignore_index=True)


@pytest.fixture(scope="module")
def report(demo_campaign):
    assert main(["features", str(demo_campaign.out)]) == 0
    inputs = load_report_inputs(demo_campaign.out)
    fits = regressions(inputs)
    offsets = _clock_offsets(demo_campaign.out)
    _, confusion = pressure_classifier(inputs)
    extra = {"pressure classifier confusion": confusion, "alignment": alignment_table(inputs)}
    start = time.perf_counter()
    pages = render_report(
        inputs, fits, offsets, signals=IngestedSignals(demo_campaign.out), extra_tables=extra
    )
    seconds = time.perf_counter() - start
    return inputs, fits, offsets, pages, seconds


class _Collect(HTMLParser):
    """The hrefs and img srcs of a page."""

    def __init__(self) -> None:
        super().__init__()
        self.hrefs: list[str] = []
        self.images: list[str] = []

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if tag == "a" and "href" in attrs:
            self.hrefs.append(attrs["href"])
        if tag == "img":
            self.images.append(attrs.get("src", ""))


def _collect(page: str) -> _Collect:
    parser = _Collect()
    parser.feed(page)
    return parser


def _tables(page: str, css_class: str) -> list[pd.DataFrame]:
    return pd.read_html(StringIO(page), attrs={"class": css_class}, flavor="lxml")


def test_every_run_has_a_page_linked_from_the_index(report):
    inputs, _, _, pages, seconds = report
    runs = set(inputs.runs.run) | set(inputs.quality.run)
    assert len(runs) == 16
    assert set(pages) == {"index.html"} | {run_page_name(r) for r in runs}
    links = set(_collect(pages["index.html"]).hrefs)
    assert {run_page_name(r) for r in runs} <= links
    for run in runs:
        assert "../index.html" in _collect(pages[run_page_name(run)]).hrefs
    print(f"rendered {len(pages)} pages in {seconds:.1f} s")


def test_pages_are_self_contained_and_images_are_png_or_svg_data_uris(report):
    *_, pages, _ = report
    for name, page in pages.items():
        lowered = page.lower()
        assert "http://" not in lowered and "https://" not in lowered, name
        assert "<script" not in lowered, name
        assert "<link" not in lowered, name  # no external style sheet
        for src in _collect(page).images:
            data = base64.b64decode(src.split(",", 1)[1], validate=True)
            if src.startswith("data:image/svg+xml;base64,"):  # the overview's strip charts
                assert ElementTree.fromstring(data).tag == "{http://www.w3.org/2000/svg}svg", name
            else:
                assert src.startswith("data:image/png;base64,"), (name, src[:40])
                assert data.startswith(PNG_MAGIC)
    images = {name: len(_collect(page).images) for name, page in pages.items()}
    assert images["index.html"] >= 5  # cross-run comparisons + campaign-wide fit
    # time plot, tire state, spectra, one scatter per (analysis, wheel, feature, target): 3 x 2
    assert images[run_page_name("lane_change_45mph")] == 3 + 6
    assert images[run_page_name("straight_30mph_30psi")] == 3  # no fit on a straight run alone
    assert images[run_page_name("standstill_noise")] == 0


def test_index_regression_tables_equal_the_frame(report):
    _, fits, _, pages, _ = report
    assert len(fits) > 100
    parsed = pd.concat(_tables(pages["index.html"], "regressions"), ignore_index=True)
    order = {a: i for i, a in enumerate(dict.fromkeys(fits.analysis))}
    expected = fits.sort_values("analysis", key=lambda s: s.map(order), kind="stable").reset_index(drop=True)
    assert list(parsed.columns) == list(fits.columns)
    assert len(parsed) == len(fits)
    for column in ("analysis", "run", "wheel", "feature", "target", "method"):
        assert parsed[column].astype(str).tolist() == expected[column].astype(str).tolist(), column
    assert parsed.note.fillna("").astype(str).tolist() == expected.note.fillna("").astype(str).tolist()
    for column in ("slope", "intercept", "rmse", "r2", "n"):
        np.testing.assert_allclose(
            parsed[column].to_numpy(float), expected[column].to_numpy(float), rtol=1e-6, equal_nan=True
        )
    assert "pressure classifier confusion" in pages["index.html"]


def test_scatter_points_are_the_points_that_were_fitted(report):
    inputs, fits, _, _, _ = report
    drawn = 0
    for row in fits[fits.method == "ols"].to_dict("records"):
        xy = regression_points(inputs, row)
        if row["analysis"] == "alignment":  # constant fits: nothing to scatter
            assert xy is None
            continue
        refit = fit_line(*xy)
        assert refit.n == row["n"], row
        assert refit.slope == pytest.approx(row["slope"], rel=1e-9), row
        assert refit.intercept == pytest.approx(row["intercept"], rel=1e-9, abs=1e-9), row
        drawn += 1
    assert drawn >= 50


def test_run_page_lists_clock_offsets_snr_and_its_regressions(report):
    inputs, fits, offsets, pages, _ = report
    run = "braking_40mph"
    page = pages[run_page_name(run)]
    (clock,) = _tables(page, "clock-offsets")
    mine = offsets[offsets.run == run].reset_index(drop=True)
    assert clock.source_file.tolist() == mine.source_file.tolist()
    assert clock.offset_ns.tolist() == mine.offset_ns.tolist()  # integers, exact
    assert clock.estimate_ns.tolist() == mine.estimate_ns.tolist()
    np.testing.assert_allclose(clock.correlation, mine.correlation, rtol=1e-6)
    (quality,) = _tables(page, "quality")
    expected = inputs.quality[inputs.quality.run == run].reset_index(drop=True)
    assert quality.wheel.tolist() == expected.wheel.tolist()
    for column in ("snr_radial_db", "snr_circ_db", "snr_lat_db", "valid_ratio", "sample_rate_hz"):
        np.testing.assert_allclose(quality[column], expected[column], rtol=1e-6)
    assert "rejected_clipped" in quality
    for advice in expected.sampling_advice:
        assert advice.split(":")[0] in page
    table = pd.concat(_tables(page, "regressions"), ignore_index=True)
    assert len(table) == (fits.run == run).sum() > 0
    assert set(table.run) == {run}
    assert "Tire state plot" in page
    assert (inputs.modes.run == run).sum() == 0  # braking to a stop: no steady window
    assert "No steady-state window" in page
    run = "lane_change_45mph"
    page = pages[run_page_name(run)]
    (modes,) = _tables(page, "modes")
    expected = inputs.modes[inputs.modes.run == run].sort_values(["wheel", "t_start_ns", "mode"])
    assert modes.t_start_ns.tolist() == expected.t_start_ns.tolist()
    np.testing.assert_allclose(modes.freq_hz, expected.freq_hz, rtol=1e-6)
    assert "Envelope of the circumferential Welch spectrum" in page  # the mode spectra figure


def test_pages_say_what_is_missing(report):
    inputs, fits, _, pages, _ = report
    index = pages["index.html"]
    assert "LTR" in index and "not available" in index  # FR + RL: no axle or side has both wheels
    assert "No revolutions in this run" in pages[run_page_name("standstill_noise")]
    # without OUT there are no spectra, and the page says so; without offsets the same
    one = dataclasses.replace(
        inputs,
        revolutions=inputs.revolutions[inputs.revolutions.run == "pressure_30psi_30mph"],
        quality=inputs.quality[inputs.quality.run == "pressure_30psi_30mph"],
        modes=inputs.modes[inputs.modes.run == "pressure_30psi_30mph"],
        runs=inputs.runs[inputs.runs.run == "pressure_30psi_30mph"],
    )
    small = render_report(one, fits.iloc[:0], None, signals=None)
    assert set(small) == {"index.html", run_page_name("pressure_30psi_30mph")}
    page = small[run_page_name("pressure_30psi_30mph")]
    assert "Mode spectra are not drawn" in page
    assert "No clock offsets were given" in page
    assert "No regressions." in small["index.html"]
    assert len(_collect(page).images) == 2  # time plot and tire state, no spectra


def test_load_transfer_points_start_at_the_steering_onset(report):
    inputs, *_ = report
    row = {"run": "sine_low_25mph", "wheel": "FR", "feature": "delta_contact_length_m",
           "target": "delta_fz_n", "analysis": "load_transfer", "slope": 1.0}  # fmt: skip
    x, y = regression_points(inputs, row)
    revs = inputs.revolutions
    revs = revs[(revs.run == "sine_low_25mph") & (revs.wheel == "FR") & revs.valid]
    assert 0.5 * len(revs) < len(x) < len(revs)  # the straight part before the onset is left out
    assert abs(np.median(x[:3])) < 0.005 and abs(np.median(y[:3])) < 300  # zeroed at the onset
    plain = regression_points(
        inputs, {**row, "feature": "contact_length_m", "target": "fz_n", "analysis": "x"}
    )
    assert len(plain[0]) == len(revs)
    assert regression_points(inputs, {**row, "feature": "no_such_feature"}) is None


def test_ltr_where_a_pair_is_instrumented(report):
    """A mirror of RL as RR (its load and contact length reflected about their means, as a lateral
    load transfer would) makes RL+RR (axle) and FR+RR (side) pairs: fits, scatter and plot."""
    inputs, *_ = report
    run = "sine_med_30mph"
    revs = inputs.revolutions[inputs.revolutions.run == run]
    rr = revs[revs.wheel == "RL"].copy()
    rr["wheel"] = "RR"
    for column in ("contact_length_m", "fz_n"):
        rr[column] = 2 * rr[column].mean() - rr[column]
    quality = inputs.quality[inputs.quality.run == run]
    four = dataclasses.replace(
        inputs,
        revolutions=pd.concat([revs, rr], ignore_index=True),
        quality=pd.concat([quality, quality[quality.wheel == "RL"].assign(wheel="RR")], ignore_index=True),
        modes=inputs.modes.iloc[:0],
        runs=inputs.runs[inputs.runs.run == run],
    )
    fits = regressions(four)
    ltr = fits[fits.analysis == "ltr"]
    assert set(ltr.wheel) == {"RL+RR", "FR+RR"}
    assert [p[0] for p in ltr_pairs(["FR", "RL", "RR"])] == ["RL+RR", "FR+RR"]
    pages = render_report(four, ltr, None, signals=None)
    page = pages[run_page_name(run)]
    assert "Load transfer ratio from contact lengths" in page
    assert "is computed for RL+RR, FR+RR" in pages["index.html"]
    assert len(_collect(page).images) == 3 + 2  # time, tire state, LTR; one scatter per pair
    for row in ltr[ltr.method == "ols"].to_dict("records"):
        refit = fit_line(*regression_points(four, row))
        assert refit.n == row["n"] and refit.slope == pytest.approx(row["slope"], rel=1e-9)


def test_formatting_round_trips_and_escapes():
    for value in (1234.56789012, -1.5e-7, 3.0, 0.1 + 0.2, 2.0**60):
        assert float(format_value(value)) == pytest.approx(value, rel=1e-6)
    assert format_value(np.int64(1497457800000000000)) == "1497457800000000000"
    assert format_value(float("nan")) == "NaN"
    assert format_value(np.True_) == "True"
    frame = pd.DataFrame({"name": ["<b>&", None], "x": [1.0, np.nan]})
    html = frame_to_html(frame, "t")
    assert "&lt;b&gt;&amp;" in html and "<b>" not in html
    (back,) = pd.read_html(StringIO(html), flavor="lxml")
    assert back.x.iloc[0] == 1.0 and np.isnan(back.x.iloc[1]) and pd.isna(back.name.iloc[1])


def test_ltr_pairs():
    assert ltr_pairs(["FR", "RL"]) == []
    assert [p[0] for p in ltr_pairs(["FL", "FR", "RL"])] == ["FL+FR", "FL+RL"]
    assert len(ltr_pairs(["FL", "FR", "RL", "RR"])) == 4


def test_plots_return_png_and_close_their_figures():
    plt.close("all")
    t = np.linspace(0.0, 2.0, 50)
    uris = [
        plots.stacked_time_plot(
            [("a, m", [("FR", t, np.sin(t))]), ("b, m", [("FR", t, np.full(50, np.nan))])]
        ),
        plots.scatter_fit_plot(t, 2 * t + 1, [("ols", 2.0, 1.0)], "x, m", "y, N"),
        plots.scatter_fit_plot(np.array([np.nan]), np.array([1.0]), [], "x", "y"),
        plots.grouped_scatter_plot([("FR", {"a": (t, t)}), ("RL", {})], "x", "y", "t"),
        plots.bar_plot(["r1", "r2"], {"FR": [1.0, np.nan]}, "ratio", errors={"FR": [0.1, 0.1]}),
        plots.spectra_plot([("FR", [("w", t * 100, t, [50.0])]), ("RL", [])]),
    ]
    assert plt.get_fignums() == []
    for uri in uris:
        assert re.fullmatch(r"data:image/png;base64,[A-Za-z0-9+/=]+", uri)
        assert base64.b64decode(uri.split(",", 1)[1]).startswith(PNG_MAGIC)
