"""The overview's inputs on a run with tire roles (the smoke campaign) and on written streams."""

from __future__ import annotations

from io import StringIO
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from pipeline.cli import main
from pipeline.overview_inputs import (
    MAX_PLOTTED_CHANNELS,
    PLOT_BINS,
    read_stream_file,
    run_overview,
    stream_plot,
)
from pipeline.report_stage import write_run_report
from reports import recording as rec  # sets the telemetry switches before rerun is imported
from reports.overview import render_overview

RUN = "braking_30mph"  # CSV DAQ on a relative clock, CAN and MCAP on Unix clocks, aligned by ingest


@pytest.fixture(scope="module")
def smoke_out(smoke_campaign, tmp_path_factory) -> Path:
    logdir = smoke_campaign(7)
    out = tmp_path_factory.mktemp("smoke_out")
    assert main(["ingest", str(logdir), "--out", str(out)]) == 0
    assert main(["features", str(out)]) == 0
    write_run_report(out, RUN)
    return out


def _folder(out: Path) -> Path:
    return out / "ingested" / f"run={RUN}"


def _offsets(out: Path) -> dict[str, int]:
    table = pq.read_table(_folder(out) / "stream=clock_offsets").to_pandas()
    return dict(zip(table.source_file, table.offset_ns.astype(np.int64), strict=True))


def test_tire_run_page_opens_with_the_overview(smoke_out):
    page = (smoke_out / "reports" / "runs" / f"{RUN}.html").read_text()
    assert page.index("<h2>Overview</h2>") < page.index("<h2>Data quality</h2>") < page.index("Tire state")
    (clock,) = pd.read_html(StringIO(page), attrs={"class": "clock-offsets"}, flavor="lxml")
    offsets = _offsets(smoke_out)
    assert dict(zip(clock.source_file, clock.offset_ns, strict=True)) == offsets  # once, exact
    (streams,) = pd.read_html(StringIO(page), attrs={"class": "streams"}, flavor="lxml")
    assert streams.clock_offset_ns.tolist() == [offsets.get(f, 0) for f in streams.source_file]
    assert "Role signals" in page and "Channels of the streams no role comes from" in page


def test_roles_and_the_streams_no_role_comes_from(smoke_out):
    overview = run_overview(smoke_out, RUN)
    folder = _folder(smoke_out)
    roles = {}
    sources = set()
    for path in folder.glob("stream=roles.*/*.parquet"):
        table = pq.read_table(path)
        for field in list(table.schema)[1:]:
            roles[field.name] = (
                table.column("time_ns").to_numpy(),
                table.column(field.name).to_numpy(),
                field,
            )
            sources.add(field.metadata[b"source_stream"].decode())
    assert [c.name for c in overview.roles] == sorted(roles)
    for channel in overview.roles:
        t, x, field = roles[channel.name]
        env = channel.envelope
        assert channel.unit == field.metadata[b"unit"].decode()
        if len(t) <= 2 * PLOT_BINS:
            assert env.whole
            np.testing.assert_array_equal(env.low, x)
        else:  # min/max bins: the extremes survive, at most PLOT_BINS points
            assert len(env.time_ns) <= PLOT_BINS and not env.whole
            assert np.nanmin(env.low) == np.nanmin(x) and np.nanmax(env.high) == np.nanmax(x)
    drawn = {p.stream for p in overview.plots}
    assert drawn and not drawn & sources and "can_raw" not in drawn
    assert {"TPMS", "vbox.fix"} <= drawn


def test_recording_holds_the_streams_on_the_run_clock(smoke_out):
    from rerun.chunk import RrdReader

    offsets = _offsets(smoke_out)
    folder = _folder(smoke_out)
    tpms = pq.read_table(folder / "stream=TPMS" / "can.asc.parquet")
    expected_t = tpms.column("time_ns").to_numpy() - offsets["can.asc"]
    firsts = [
        int(pq.read_table(p, columns=["time_ns"]).column(0).to_numpy().min())
        for p in folder.glob("stream=roles.*/*.parquet")
    ]
    for path in folder.glob("stream=*/*.parquet"):
        stream = path.parent.name.split("=", 1)[1]
        if not stream.startswith(("roles.", "clock_offsets", "can_raw", "can_decoding.")):
            t = pq.read_table(path, columns=["time_ns"]).column(0).to_numpy()
            firsts.append(
                int(t.min()) - offsets.get(pq.read_schema(path).field(1).metadata[b"source_file"].decode(), 0)
            )
    t0 = min(firsts)
    entities: dict[str, list] = {}
    for chunk in RrdReader(smoke_out / "recordings" / f"{RUN}.rrd").stream():
        batch = chunk.to_record_batch()
        if not chunk.is_static and "Scalars:scalars" in batch.schema.names:
            entities.setdefault(chunk.entity_path, []).append(batch)
    (batch,) = entities["/streams/TPMS/TirePressure_FL"]
    np.testing.assert_array_equal(batch.column("time").cast(pa.int64()).to_numpy(), expected_t - t0)
    np.testing.assert_array_equal(
        batch.column("Scalars:scalars").flatten().to_numpy(), tpms.column("TirePressure_FL").to_numpy()
    )
    # the raw DAQ (1 kHz, the source of the tire roles, in volts): its envelope only
    assert "/streams/daq/FR_Acc_Z/minmax" in entities and "/streams/daq/FR_Acc_Z" not in entities
    assert "/FR/raw/radial" in entities  # the same samples in SI, full rate, as before


def _write_stream(path: Path, columns: dict[str, np.ndarray], units: dict[str, str] | None = None) -> Path:
    units = units or {}
    fields = [pa.field("time_ns", pa.int64(), metadata={"unit": "ns"})]
    fields += [
        pa.field(n, pa.from_numpy_dtype(v.dtype), metadata={"unit": units.get(n, "")})
        for n, v in columns.items()
        if n != "time_ns"
    ]
    schema = pa.schema(fields, metadata={"time_reference": "relative"})
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(pa.table(columns, schema=schema), path, row_group_size=400_000)
    return path


def test_a_million_row_stream_is_drawn_from_min_max_bins(tmp_path):
    n = 1_000_000
    t = np.arange(n, dtype=np.int64) * 200_000  # 5 kHz, 200 s
    rng = np.random.default_rng(1)
    x = np.sin(np.arange(n) / 500.0) + 0.01 * rng.standard_normal(n)
    x[654_321] = 25.0  # one spike: a plot that thins samples would lose it
    folder = tmp_path / "ingested" / "run=big"
    _write_stream(folder / "stream=daq" / "daq.parquet", {"time_ns": t, "x": x, "y": -x}, {"x": "V"})
    overview = run_overview(tmp_path, "big")
    page = render_overview(overview)
    (plot,) = overview.plots
    env = plot.channels[0].envelope
    assert plot.channels[0].unit == "V" and len(env.time_ns) == PLOT_BINS and env.rows == n
    bins = np.minimum((t - t[0]) / (t[-1] - t[0]) * PLOT_BINS, PLOT_BINS - 1).astype(np.int64)
    np.testing.assert_array_equal(env.high, pd.Series(x).groupby(bins).max().to_numpy())
    np.testing.assert_array_equal(env.low, pd.Series(x).groupby(bins).min().to_numpy())
    assert env.high.max() == 25.0
    assert overview.streams.rows.tolist() == [n] and overview.streams.rate_hz.tolist() == [5000.0]
    assert "min and max per pixel column" in page


def test_channels_beyond_the_limit_are_the_most_varying(tmp_path):
    n = 5000
    k = np.arange(n)
    columns = {"time_ns": k.astype(np.int64) * 1_000_000}
    for i in range(12):
        columns[f"signal_{i}"] = np.sin(k / (20.0 + i))
    for i in range(3):
        columns[f"flag_{i}"] = (k % 1000 == 0).astype(np.float64)  # varies, two values only
    columns["AliveCounter"] = (k % 16).astype(np.float64)
    columns["Checksum"] = (k * 7 % 256).astype(np.float64)
    columns["constant"] = np.full(n, 3.5)
    columns["header.stamp.sec"] = (k // 1000).astype(np.int32)
    path = _write_stream(tmp_path / "stream=msg" / "m.parquet", columns, {"constant": "bar"})
    plot = stream_plot(read_stream_file("msg", path), 0)
    assert [c.name for c in plot.channels] == [f"signal_{i}" for i in range(MAX_PLOTTED_CHANNELS)]
    assert plot.not_plotted == ["flag_0", "flag_1", "flag_2", "AliveCounter", "Checksum"]
    assert plot.constant == {"constant": (3.5, "bar")}
    assert plot.listed == ["header.stamp.sec"]
    assert rec.entity_part("First  Channel") == "First__Channel"
