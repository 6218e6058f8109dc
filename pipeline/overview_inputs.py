"""The overview of every run, gathered from its ingested streams alone (``reports.overview`` draws it).

A run's overview needs no features and no roles: the inventory of its streams comes from the
Parquet footers (row counts, the ``time_ns`` statistics, the provenance metadata) plus the first
``HEAD_ROWS`` times of each file for the median sample interval, so a 2 GB stream costs
milliseconds. Only the channels that are drawn are read, in row batches folded into min/max bins
(:func:`envelopes`), so memory stays at one batch whatever the length.

The run clock: each file's times minus the clock offset ingest applied to it (``stream=clock_offsets``,
``offset_ns`` = device minus reference). A file on a clock of the other kind (a relative clock beside
Unix ones, or the reverse) with no offset to relate them is drawn from the run start, with a note.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from ingest.calibration import CLOCK_STREAM, DERIVED_PREFIXES, ROLES_PREFIX
from ingest.model import CAN_DECODING_DBC_STREAM, CAN_DECODING_UNMATCHED_STREAM, CAN_RAW_STREAM, TIME_COLUMN
from pipeline.features_stage import FAMILIES_TABLE
from pipeline.stage_notes import StageNote, read_notes_file
from reports.inputs import INGEST_NOTE_COLUMNS, ChannelPlot, ChannelSeries, Envelope, RunOverview, StreamPlot
from reports.overview import families_text

MAX_PLOTTED_CHANNELS = 12  # per stream; beyond it the most varying ones
PLOT_BINS = 600  # min/max bins per drawn channel: about one per pixel of a panel
HEAD_ROWS = 65_536  # times read per file for the median sample interval
SCORE_ROWS = 200_000  # rows read per channel to rank channels by how much they vary
BATCH_ROWS = 1_000_000
SMALL_VALUES = 2_000_000  # a stream of at most this many values is read for the recording at once
UNIX_MIN_NS = 10**17  # a time beyond 1973: a Unix-epoch clock (as reports.recording)
# channels that vary without carrying a signal: drawn only when nothing else is left
_HOUSEKEEPING = re.compile(r"checksum|crc|counter|alive|_cnt$|_chks", re.IGNORECASE)
# numeric columns that are timestamps: listed, never drawn or recorded
_TIMESTAMP = re.compile(r"(_ns$|(^|\.)stamp\.(sec|nanosec)$)")

CAN_DBC_COLUMNS = ["source_file", "bus", "dbc", "frames", "frames_decoded", "messages"]
CAN_UNMATCHED_COLUMNS = ["source_file", "bus", "arbitration_id", "is_extended", "frames"]
FAMILY_COLUMNS = ["family", "wheel", "status", "reason", "tables"]
CLOCK_COLUMNS = ["source_file", "reference", "offset_ns", "estimate_ns", "correlation", "applied", "method"]
INVENTORY_COLUMNS = [
    "stream",
    "source_file",
    "reader",
    "rows",
    "rate_hz",
    "rate_from",
    "duration_s",
    "start_s",
    "channels",
    "time_reference",
    "start_utc",
    "clock_offset_ns",
]
SUMMARY_COLUMNS = ["run", "streams", "source_files", "duration_s", "families", "data_lost"]


# ------------------------------------------------------------------------------------ stream files


@dataclass(frozen=True)
class StreamFile:
    """One ingested stream file and what its footer says: rows, first and last time (ns, the
    file's own clock; None when empty), provenance, and whether it holds CAN frames or messages."""

    stream: str
    path: Path
    schema: pa.Schema
    rows: int
    first_ns: int | None
    last_ns: int | None
    source_file: str
    reader: str
    time_reference: str
    is_can: bool


def _meta(schema: pa.Schema, key: bytes) -> str:
    """``key`` from the first field that has it (a channel's provenance), else from the schema."""
    for item in [*schema][1:] + [*schema][:1]:
        value = (item.metadata or {}).get(key)
        if value is not None:
            return value.decode()
    return (schema.metadata or {}).get(key, b"").decode()


def _time_span(parquet: pq.ParquetFile) -> tuple[int | None, int | None]:
    """First and last ``time_ns`` from the row-group statistics (the column when they are missing)."""
    meta = parquet.metadata
    index = parquet.schema_arrow.get_field_index(TIME_COLUMN)
    lows, highs = [], []
    for group in range(meta.num_row_groups):
        stats = meta.row_group(group).column(index).statistics
        if stats is None or not stats.has_min_max:
            times = parquet.read(columns=[TIME_COLUMN]).column(0).to_numpy()
            return (int(times.min()), int(times.max())) if len(times) else (None, None)
        lows.append(int(stats.min))
        highs.append(int(stats.max))
    return (min(lows), max(highs)) if lows else (None, None)


def read_stream_file(stream: str, path: Path) -> StreamFile:
    """The footer facts of one ingested stream file (no data pages are read)."""
    parquet = pq.ParquetFile(path)
    schema = parquet.schema_arrow
    first, last = _time_span(parquet) if parquet.metadata.num_rows else (None, None)
    reader, version = _meta(schema, b"reader"), _meta(schema, b"reader_version")
    return StreamFile(
        stream=stream,
        path=path,
        schema=schema,
        rows=parquet.metadata.num_rows,
        first_ns=first,
        last_ns=last,
        source_file=_meta(schema, b"source_file") or path.stem,
        reader=f"{reader} ({version})" if version else reader,
        time_reference=(schema.metadata or {}).get(b"time_reference", b"").decode(),
        is_can=stream == CAN_RAW_STREAM or b"frame_id" in (schema.metadata or {}),
    )


def stream_files(run_folder: Path) -> list[StreamFile]:
    """The ingested stream files of a run folder (``OUT/ingested/run=<run>``), by stream name;
    the derived streams (``roles.*``, ``clock_offsets``, ``can_decoding.*``) left out."""
    files = []
    for folder in sorted(run_folder.glob("stream=*")):
        stream = folder.name.split("=", 1)[1]
        if folder.is_dir() and not stream.startswith(DERIVED_PREFIXES):
            files += [read_stream_file(stream, path) for path in sorted(folder.glob("*.parquet"))]
    return files


def role_files(run_folder: Path) -> list[StreamFile]:
    """The ``roles.*`` stream files of a run folder."""
    return [
        read_stream_file(folder.name.split("=", 1)[1], path)
        for folder in sorted(run_folder.glob(f"stream={ROLES_PREFIX}*"))
        for path in sorted(folder.glob("*.parquet"))
    ]


def _read_folder(folder: Path) -> pd.DataFrame:
    """Every Parquet file of ``folder`` as one frame (empty without files)."""
    parts = [pq.read_table(path).to_pandas() for path in sorted(folder.glob("*.parquet"))]
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame()


def read_clock_offsets(run_folder: Path) -> pd.DataFrame:
    """The run's ``stream=clock_offsets`` rows (columns :data:`CLOCK_COLUMNS` and ``time_ns``), or
    an empty frame with those columns (a run without roles)."""
    frame = _read_folder(run_folder / f"stream={CLOCK_STREAM}")
    return frame if not frame.empty else pd.DataFrame(columns=[TIME_COLUMN, *CLOCK_COLUMNS])


def role_sources(run_folder: Path) -> set[tuple[str, str]]:
    """``(stream, column)`` of every ingested channel a role of the run is made from."""
    found = set()
    for item in role_files(run_folder):
        for column in [*item.schema][1:]:
            meta = column.metadata or {}
            if b"source_stream" in meta:
                found.add((meta[b"source_stream"].decode(), meta.get(b"source_column", b"").decode()))
    return found


# ------------------------------------------------------------------------------------ run clock


def _domain(t_ns: int) -> str:
    """``unix`` for a time (ns) after 1973, else ``relative`` (counted from a start)."""
    return "unix" if t_ns > UNIX_MIN_NS else "relative"


@dataclass(frozen=True)
class RunClock:
    """How each file's times reach the run clock: ``shift_ns[path]`` is subtracted from its times;
    ``t0_ns`` the run start on that clock; ``notes`` the files drawn without a known relation."""

    shift_ns: dict[Path, int]
    t0_ns: int
    notes: list[str] = field(default_factory=list)


def run_clock(files: Sequence[StreamFile], roles: Sequence[StreamFile], offsets: pd.DataFrame) -> RunClock:
    """The run clock of ``files``: the clock offsets applied; the roles' clock kind (Unix or
    relative) is the run's (without roles: Unix when any file has it); files on the other kind of
    clock start at the run start."""
    applied = dict(
        zip(offsets["source_file"].astype(str), offsets["offset_ns"].astype(np.int64), strict=True)
    )
    shifts = {f.path: int(applied.get(f.source_file, 0)) for f in files}
    firsts = {f.path: f.first_ns - shifts[f.path] for f in files if f.first_ns is not None}
    role_firsts = [r.first_ns for r in roles if r.first_ns is not None]
    kinds = {_domain(t) for t in firsts.values()}
    main = _domain(min(role_firsts)) if role_firsts else ("unix" if "unix" in kinds else "relative")
    starts = [t for t in firsts.values() if _domain(t) == main] + role_firsts
    t0 = min(starts) if starts else min(firsts.values(), default=0)
    notes = []
    for kind in sorted(kinds - {main}):
        paths = [p for p, t in firsts.items() if _domain(t) == kind]
        kind_t0 = min(firsts[p] for p in paths)
        for path in paths:
            shifts[path] += kind_t0 - t0
        names = ", ".join(sorted({f.stream for f in files if f.path in paths}))
        notes.append(
            f"{names}: on a {kind} clock with no known offset to the {main} clock of the run; "
            "drawn as if it started with the run"
        )
    return RunClock(shifts, t0, notes)


# ------------------------------------------------------------------------------------ inventory


def _rate(item: StreamFile) -> tuple[float, str]:
    """Sample rate, Hz, and how it was found: ``mean`` over the file for CAN (frames come when
    they come), else from the ``median interval`` of the first ``HEAD_ROWS`` samples."""
    if item.rows < 2 or item.first_ns is None or item.last_ns is None:
        return math.nan, ""
    if item.is_can:
        span = item.last_ns - item.first_ns
        return ((item.rows - 1) * 1e9 / span if span > 0 else math.nan), "mean"
    batch = next(pq.ParquetFile(item.path).iter_batches(batch_size=HEAD_ROWS, columns=[TIME_COLUMN]))
    step = np.diff(batch.column(0).to_numpy().astype(np.int64))
    median = float(np.median(step)) if len(step) else 0.0
    return (1e9 / median if median > 0 else math.nan), "median interval"


def _utc(t_ns: int | None, reference: str) -> str:
    """A Unix time (ns) as ``YYYY-MM-DD HH:MM:SS UTC``; "" for a relative clock."""
    if t_ns is None or reference != "unix":
        return ""
    return datetime.fromtimestamp(t_ns / 1e9, tz=UTC).strftime("%Y-%m-%d %H:%M:%S UTC")


def inventory(files: Sequence[StreamFile], clock: RunClock, offsets: pd.DataFrame) -> pd.DataFrame:
    """One row per stream file (:data:`INVENTORY_COLUMNS`, see :class:`reports.inputs.RunOverview`)."""
    applied = dict(
        zip(offsets["source_file"].astype(str), offsets["offset_ns"].astype(np.int64), strict=True)
    )
    rows = []
    for item in files:
        rate, how = _rate(item)
        span = (item.last_ns - item.first_ns) / 1e9 if item.first_ns is not None else math.nan
        start = (
            (item.first_ns - clock.shift_ns[item.path] - clock.t0_ns) / 1e9
            if item.first_ns is not None
            else math.nan
        )
        rows.append(
            {
                "stream": item.stream,
                "source_file": item.source_file,
                "reader": item.reader,
                "rows": item.rows,
                "rate_hz": rate,
                "rate_from": how,
                "duration_s": span,
                "start_s": start,
                "channels": len(item.schema) - 1,
                "time_reference": item.time_reference,
                "start_utc": _utc(item.first_ns, item.time_reference),
                "clock_offset_ns": int(applied.get(item.source_file, 0)),
            }
        )
    frame = pd.DataFrame(rows, columns=INVENTORY_COLUMNS)
    return frame.astype({"rows": np.int64, "channels": np.int64, "clock_offset_ns": np.int64})


# ------------------------------------------------------------------------------------ channels


def _is_number(kind: pa.DataType) -> bool:
    return pa.types.is_integer(kind) or pa.types.is_floating(kind) or pa.types.is_boolean(kind)


def signal_columns(item: StreamFile) -> tuple[list[str], list[str]]:
    """``(signals, listed)``: the numeric channels of a stream file that are signals, and the other
    columns (text, bytes, timestamps, the ``bus`` key of CAN messages), in file order."""
    signals, listed = [], []
    for column in [*item.schema][1:]:
        unit = (column.metadata or {}).get(b"unit", b"").decode()
        key = item.is_can and column.name == "bus"
        if _is_number(column.type) and unit != "ns" and not _TIMESTAMP.search(column.name) and not key:
            signals.append(column.name)
        else:
            listed.append(column.name)
    return signals, listed


def _unit(item: StreamFile, name: str) -> str:
    """The ``unit`` field metadata of column ``name``."""
    return (item.schema.field(name).metadata or {}).get(b"unit", b"").decode()


def variability(item: StreamFile, names: Sequence[str]) -> dict[str, tuple[bool, bool, float]]:
    """Sort keys of how much each channel varies, over its first ``SCORE_ROWS`` rows: (varies at all,
    not a counter or checksum, distinct values (up to 64) / 64 + std / range)."""
    batch = next(pq.ParquetFile(item.path).iter_batches(batch_size=SCORE_ROWS, columns=list(names)))
    keys = {}
    for name in names:
        x = batch.column(name).to_numpy(zero_copy_only=False).astype(np.float64)
        x = x[np.isfinite(x)]
        distinct = len(np.unique(x))
        spread = float(np.ptp(x)) if distinct > 1 else 0.0
        score = min(distinct, 64) / 64 + (float(np.std(x)) / spread if spread > 0 else 0.0)
        keys[name] = (distinct > 1, not _HOUSEKEEPING.search(name), score)
    return keys


def constant_channels(item: StreamFile, names: Sequence[str]) -> dict[str, float]:
    """The channels of ``names`` whose footer statistics give a single value over the whole file
    (name -> that value); a channel without statistics is not constant."""
    meta = pq.ParquetFile(item.path).metadata
    out = {}
    for name in names:
        index = item.schema.get_field_index(name)
        lows, highs = set(), set()
        for group in range(meta.num_row_groups):
            stats = meta.row_group(group).column(index).statistics
            if stats is None or not stats.has_min_max:
                lows.add(math.nan)
                break
            lows.add(float(stats.min))
            highs.add(float(stats.max))
        values = lows | highs
        if len(values) == 1 and not math.isnan(next(iter(values))):
            out[name] = next(iter(values)) + 0.0  # -0.0 (a float minimum) reads 0
    return out


def choose_channels(item: StreamFile, signals: Sequence[str], limit: int) -> tuple[list[str], list[str]]:
    """``(plotted, not_plotted)``: every signal when there are at most ``limit``, else the ``limit``
    most varying (:func:`variability`) in file order, and the rest."""
    if len(signals) <= limit:
        return list(signals), []
    keys = variability(item, signals)
    ranked = sorted(signals, key=lambda n: keys[n], reverse=True)
    chosen = set(ranked[:limit])
    return [n for n in signals if n in chosen], [n for n in signals if n not in chosen]


def _reduce_into(low: np.ndarray, high: np.ndarray, index: np.ndarray, x: np.ndarray) -> None:
    """Fold ``x`` (samples in bins ``index``, sorted) into the per-bin ``low`` / ``high``."""
    starts = np.flatnonzero(np.concatenate([[True], index[1:] != index[:-1]]))
    bins = index[starts]
    with np.errstate(invalid="ignore"):
        low[bins] = np.fmin(low[bins], np.fmin.reduceat(x, starts))
        high[bins] = np.fmax(high[bins], np.fmax.reduceat(x, starts))


def envelopes(
    item: StreamFile, names: Sequence[str], shift_ns: int, bins: int = PLOT_BINS
) -> dict[str, Envelope]:
    """Each channel of ``names`` as an :class:`Envelope` on the run clock (times minus ``shift_ns``):
    the samples themselves when the file has at most ``2 * bins`` rows, else the min and max of
    ``bins`` equal time bins over the file's span, read ``BATCH_ROWS`` rows at a time."""
    if item.first_ns is None or not names:
        empty = np.zeros(0)
        return {n: Envelope(empty.astype(np.int64), empty, empty, 0) for n in names}
    parquet = pq.ParquetFile(item.path)
    if item.rows <= 2 * bins:
        table = parquet.read(columns=[TIME_COLUMN, *names])
        t = table.column(0).to_numpy().astype(np.int64)
        order = np.argsort(t, kind="stable")
        out = {}
        for name in names:
            x = table.column(name).to_numpy(zero_copy_only=False).astype(np.float64)[order]
            out[name] = Envelope(t[order] - shift_ns, x, x, item.rows)
        return out
    span = max(item.last_ns - item.first_ns, 1)
    low = np.full((len(names), bins), np.nan)
    high = np.full((len(names), bins), np.nan)
    seen = np.zeros(bins, dtype=bool)
    for batch in parquet.iter_batches(batch_size=BATCH_ROWS, columns=[TIME_COLUMN, *names]):
        t = batch.column(0).to_numpy().astype(np.int64)
        index = np.minimum(((t - item.first_ns) / span * bins).astype(np.int64), bins - 1)
        order = None if np.all(index[1:] >= index[:-1]) else np.argsort(index, kind="stable")
        index = index if order is None else index[order]
        seen[index] = True
        for k, name in enumerate(names):
            x = batch.column(name).to_numpy(zero_copy_only=False).astype(np.float64)
            _reduce_into(low[k], high[k], index, x if order is None else x[order])
    centres = item.first_ns + ((np.arange(bins) + 0.5) * span / bins).astype(np.int64) - shift_ns
    return {
        name: Envelope(centres[seen], low[k][seen], high[k][seen], item.rows) for k, name in enumerate(names)
    }


def stream_plot(item: StreamFile, shift_ns: int, limit: int = MAX_PLOTTED_CHANNELS) -> StreamPlot:
    """What the overview draws of one stream file (:class:`reports.inputs.StreamPlot`): the channels
    that vary (at most ``limit``, the most varying), the constant ones by value, the rest by name."""
    signals, listed = signal_columns(item)
    constant = constant_channels(item, signals) if item.rows > 1 else {}
    plotted, rest = choose_channels(item, [n for n in signals if n not in constant], limit)
    drawn = envelopes(item, plotted, shift_ns)
    channels = [ChannelPlot(n, _unit(item, n), drawn[n]) for n in plotted]
    values = {n: (v, _unit(item, n)) for n, v in constant.items()}
    return StreamPlot(item.stream, item.source_file, channels, rest, listed, values)


def role_plots(roles: Sequence[StreamFile]) -> list[ChannelPlot]:
    """One :class:`reports.inputs.ChannelPlot` per role (SI unit), sorted by role name."""
    out = []
    for item in roles:
        names = [c.name for c in [*item.schema][1:]]
        drawn = envelopes(item, names, 0)
        out += [ChannelPlot(n, _unit(item, n), drawn[n]) for n in names]
    return sorted(out, key=lambda c: c.name)


# ------------------------------------------------------------------------------------ the overview


def _can_table(run_folder: Path, stream: str, columns: list[str]) -> pd.DataFrame:
    """A ``can_decoding.*`` stream of the run, or an empty frame with ``columns``."""
    frame = _read_folder(run_folder / f"stream={stream}")
    return frame if not frame.empty else pd.DataFrame(columns=columns)


def read_families(out: Path, run: str) -> pd.DataFrame:
    """The run's feature families (``OUT/features/families/run=<run>/``; :data:`FAMILY_COLUMNS`),
    or an empty frame with those columns."""
    frame = _read_folder(out / "features" / FAMILIES_TABLE / f"run={run}")
    if frame.empty:
        return pd.DataFrame(columns=FAMILY_COLUMNS)
    return frame.drop(columns=[c for c in ("run",) if c in frame]).fillna("").astype(str)


def run_overview(out: Path, run: str, limit: int = MAX_PLOTTED_CHANNELS) -> RunOverview:
    """Everything the overview of ``run`` shows (:class:`reports.inputs.RunOverview`), from
    ``OUT/ingested/run=<run>/`` and, where present, ``OUT/features/families/``."""
    folder = out / "ingested" / f"run={run}"
    files, roles = stream_files(folder), role_files(folder)
    offsets = read_clock_offsets(folder)
    clock = run_clock(files, roles, offsets)
    from_roles = {stream for stream, _ in role_sources(folder)}
    plots = [
        stream_plot(f, clock.shift_ns[f.path], limit)
        for f in files
        if f.stream not in from_roles and f.stream != CAN_RAW_STREAM
    ]
    return RunOverview(
        run=run,
        streams=inventory(files, clock, offsets),
        clock_offsets=offsets.drop(columns=[TIME_COLUMN], errors="ignore"),
        roles=role_plots(roles),
        plots=plots,
        can_decoding=_can_table(folder, CAN_DECODING_DBC_STREAM, CAN_DBC_COLUMNS),
        can_unmatched=_can_table(folder, CAN_DECODING_UNMATCHED_STREAM, CAN_UNMATCHED_COLUMNS),
        families=read_families(out, run),
        t0_ns=clock.t0_ns,
        notes=list(clock.notes),
        ingest_notes=ingest_notes_frame(read_notes_file(folder)),
    )


def ingest_notes_frame(notes: Sequence[StageNote]) -> pd.DataFrame:
    """The notes of a run's ingest as the overview's table (:data:`INGEST_NOTE_COLUMNS`), losses
    first."""
    rows = [
        {"file": n.file, "reader": n.reader, "lost": n.count_text(), "note": n.message}
        for n in sorted(notes, key=lambda n: not n.is_loss)
    ]
    return pd.DataFrame(rows, columns=INGEST_NOTE_COLUMNS)


def _lost_text(notes: Sequence[StageNote]) -> str:
    """``"can.asc, daq.tdms"``: the files of a run that lost data at ingest (``""``: none)."""
    return ", ".join(dict.fromkeys(n.file for n in notes if n.is_loss))


def overview_summary(out: Path, runs: Sequence[str]) -> pd.DataFrame:
    """One row per run for the campaign page (:data:`SUMMARY_COLUMNS`): stream files, source files,
    duration (s, first to last sample on the run clock), the feature families (ran / skipped) and
    the files that lost data at ingest (the run's page counts it).
    Footers only: no data page is read."""
    rows = []
    for run in runs:
        folder = out / "ingested" / f"run={run}"
        files = stream_files(folder)
        clock = run_clock(files, role_files(folder), read_clock_offsets(folder))
        lasts = [f.last_ns - clock.shift_ns[f.path] for f in files if f.last_ns is not None]
        rows.append(
            {
                "run": run,
                "streams": len(files),
                "source_files": len({f.source_file for f in files}),
                "duration_s": (max(lasts) - clock.t0_ns) / 1e9 if lasts else math.nan,
                "families": families_text(read_families(out, run)),
                "data_lost": _lost_text(read_notes_file(folder)),
            }
        )
    return pd.DataFrame(rows, columns=SUMMARY_COLUMNS)


# ------------------------------------------------------------------------------------ recording


class IngestedStreams:
    """The :class:`reports.inputs.StreamSource` of one ingested run: every signal channel
    (:func:`signal_columns`) of every stream but ``can_raw``, on the run clock, one at a time."""

    def __init__(self, run_folder: Path) -> None:
        self.files = [f for f in stream_files(run_folder) if f.stream != CAN_RAW_STREAM]
        self.clock = run_clock(self.files, role_files(run_folder), read_clock_offsets(run_folder))
        self.role_streams = {stream for stream, _ in role_sources(run_folder)}
        self.by_stream: dict[str, list[StreamFile]] = {}
        for item in self.files:
            self.by_stream.setdefault(item.stream, []).append(item)

    def channels(self) -> Mapping[str, Sequence[str]]:
        out: dict[str, list[str]] = {}
        for stream, files in self.by_stream.items():
            names = [n for f in files for n in signal_columns(f)[0]]
            if names:
                out[stream] = list(dict.fromkeys(names))
        return out

    def span_ns(self) -> tuple[int, int] | None:
        firsts = [f.first_ns - self.clock.shift_ns[f.path] for f in self.files if f.first_ns is not None]
        lasts = [f.last_ns - self.clock.shift_ns[f.path] for f in self.files if f.last_ns is not None]
        return (min(firsts), max(lasts)) if firsts else None

    def _tables(self, files: Sequence[StreamFile], names: Sequence[str]) -> dict[Path, pa.Table] | None:
        """The files of a small stream read whole (``time_ns`` and ``names``), or None for a large
        one, which is read a channel at a time (memory: one column)."""
        if sum(f.rows * len(names) for f in files) > SMALL_VALUES:
            return None
        return {
            f.path: pq.read_table(f.path, columns=[TIME_COLUMN, *(n for n in names if n in f.schema.names)])
            for f in files
        }

    @staticmethod
    def _column(item: StreamFile, name: str, tables: dict[Path, pa.Table] | None) -> np.ndarray:
        """One column of one file (NaN where the file lacks it)."""
        if name not in item.schema.names:
            return np.full(item.rows, np.nan)
        if tables is not None:
            column = tables[item.path].column(name)
        else:
            column = pq.read_table(item.path, columns=[name]).column(0)
        return column.to_numpy(zero_copy_only=False)

    def series(self) -> Iterator[ChannelSeries]:
        for stream, names in self.channels().items():
            files = [f for f in self.by_stream[stream] if f.rows]
            if not files:
                continue
            tables = self._tables(files, names)
            t = np.concatenate(
                [
                    self._column(f, TIME_COLUMN, tables).astype(np.int64) - self.clock.shift_ns[f.path]
                    for f in files
                ]
            )
            order = np.argsort(t, kind="stable")
            for name in names:
                values = np.concatenate([self._column(f, name, tables).astype(np.float64) for f in files])
                unit = next((_unit(f, name) for f in files if name in f.schema.names), "")
                yield ChannelSeries(stream, name, unit, t[order], values[order], stream in self.role_streams)
