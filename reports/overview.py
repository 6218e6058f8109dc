"""The overview every run's page opens with, and the one-line run summaries of the campaign page.

Rendered from a :class:`reports.inputs.RunOverview` (the pipeline gathers it from the ingested
streams alone, so a run without roles or features has one too): the stream inventory, the clock
offsets, the feature families, the CAN decoding per bus and DBC, the role signals and the channels
of the streams no role comes from. Tables are the frames' values (:func:`reports.markup.frame_to_html`);
plots are SVG strip charts of min/max envelopes (:func:`reports.strip_chart.strip_chart`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
import pandas as pd

from reports import plots
from reports.inputs import ChannelPlot, RunOverview, StreamPlot
from reports.markup import esc, figure, format_value, frame_to_html, note, scroll
from reports.strip_chart import strip_chart

__all__ = [
    "campaign_families_note",
    "count",
    "duration_text",
    "families_text",
    "hex_id",
    "render_overview",
    "render_run_summaries",
    "unmatched_table",
]

MAX_LISTED_NAMES = 40  # names listed under a stream's plot before "and N more"
TOP_UNMATCHED = 15  # unmatched arbitration ids shown per source file and bus
FAR_START_S = 60.0  # a stream starting later than this (and than its own length) gets its own time axis
MAX_RUNS_NAMED = 6
MAX_BANDS = 40  # channels per strip chart of the streams
RUN_AXIS = "time from the run start, s"


# ---------------------------------------------------------------- text helpers


def _names(names: Sequence[str], limit: int = MAX_LISTED_NAMES) -> str:
    shown = ", ".join(names[:limit])
    return shown + (f" and {len(names) - limit} more" if len(names) > limit else "")


def count(n: int, noun: str) -> str:
    """``1 stream``, ``3 streams``."""
    return f"{n} {noun}" + ("" if n == 1 else "s")


def duration_text(seconds: float) -> str:
    """``12.5 s``, or for long spans ``1.39963e+08 s (about 4.4 years)``: files recorded apart."""
    text = f"{format_value(seconds)} s"
    for unit, size in (("years", 365.25 * 86400.0), ("days", 86400.0), ("h", 3600.0), ("min", 60.0)):
        if seconds >= 2 * size:
            return f"{text} (about {seconds / size:.1f} {unit})"
    return text


def hex_id(arbitration_id: int, extended: bool) -> str:
    """A CAN arbitration id as hex: 8 digits for an extended (29-bit) id, 3 for a standard one."""
    return f"0x{int(arbitration_id):08X}" if extended else f"0x{int(arbitration_id):03X}"


def families_text(families: pd.DataFrame) -> str:
    """The feature families of one run in a line: ``tire ran (FR, RL); wheel_speed skipped: needs ...``."""
    if families.empty:
        return ""
    parts = []
    for family, group in families.groupby("family", sort=False):
        ran = group[group["status"] == "ran"]
        skipped = group[group["status"] != "ran"]
        text = str(family)
        if not ran.empty:
            wheels = [str(w) for w in ran["wheel"] if str(w)]
            text += " ran" + (f" ({', '.join(wheels)})" if wheels else "")
        if not skipped.empty:
            wheels = [str(w) for w in skipped["wheel"] if str(w)]
            reasons = list(dict.fromkeys(str(r) for r in skipped["reason"] if str(r)))
            text += (", " if not ran.empty else " ") + "skipped"
            text += f" ({', '.join(wheels)})" if wheels and not ran.empty else ""
            text += f": {'; '.join(reasons)}" if reasons else ""
        parts.append(text)
    return "; ".join(parts)


def _runs_text(runs: Sequence[str]) -> str:
    runs = sorted(dict.fromkeys(runs))
    if len(runs) <= MAX_RUNS_NAMED:
        return ", ".join(runs)
    return f"{len(runs)} runs"


def campaign_families_note(families: pd.DataFrame) -> str:
    """Which feature family ran where over the campaign (``families`` with a ``run`` column), e.g.
    ``tire ran on a, b (FR, RL), skipped on c (needs FR.encoder or FR.encoder_count)``; "" when
    no families table was written."""
    if families.empty or "run" not in families:
        return ""
    parts = []
    for family, group in families.groupby("family", sort=False):
        ran = group[group["status"] == "ran"]
        skipped = group[(group["status"] != "ran") & ~group["run"].isin(set(ran["run"]))]
        text = str(family)
        if not ran.empty:
            wheels = sorted({str(w) for w in ran["wheel"] if str(w)})
            text += f" ran on {_runs_text(list(ran['run']))}" + (f" ({', '.join(wheels)})" if wheels else "")
        else:
            text += " ran on no run"
        if not skipped.empty:
            reasons = "; ".join(dict.fromkeys(str(r) for r in skipped["reason"] if str(r)))
            text += f", skipped on {_runs_text(list(skipped['run']))}" + (f" ({reasons})" if reasons else "")
        parts.append(text)
    return "Feature families: " + "; ".join(parts) + "."


# ---------------------------------------------------------------- sections


def _streams_section(ov: RunOverview) -> str:
    streams = ov.streams
    if streams.empty:
        return note("No ingested stream in this run.", warn=True)
    return scroll(frame_to_html(streams, "streams")) + note(
        "One row per ingested stream file. rate_hz: from the median sample interval (over the first "
        "65 536 samples), or the mean rate over the file for CAN (frames come when they come); "
        "duration_s: first to last sample; start_s: after the run start; channels: columns besides "
        "time_ns; start_utc: the file's first sample (Unix clocks only); clock_offset_ns: the offset "
        "ingest applied (device minus reference clock)."
    )


def _clock_section(ov: RunOverview) -> str:
    parts = ["<h3>Clock offsets</h3>"]
    if ov.clock_offsets.empty:
        parts.append(note("No clock offsets: no roles are mapped, every file keeps its own clock."))
        return "\n".join(parts)
    parts.append(scroll(frame_to_html(ov.clock_offsets.reset_index(drop=True), "clock-offsets")))
    parts.append(
        note(
            "offset_ns: the shift applied to the source's times; estimate_ns: the cross-correlation "
            "estimate (applied False: kept for information only)."
        )
    )
    return "\n".join(parts)


def _ingest_notes_section(ov: RunOverview) -> str:
    notes = ov.ingest_notes
    if notes.empty:
        return ""
    lost = notes["lost"].astype(str).str.len() > 0
    parts = ["<h3>Ingest notes</h3>"]
    if lost.any():
        files = notes.loc[lost, "file"].nunique()
        parts.append(
            note(f"Data lost at ingest in {count(files, 'file')}: the lost column counts it.", warn=True)
        )
    parts.append(scroll(frame_to_html(notes.reset_index(drop=True), "ingest-notes")))
    return "\n".join(parts)


def _families_section(ov: RunOverview) -> str:
    if ov.families.empty:
        return ""
    table = ov.families.reset_index(drop=True)
    return "<h3>Feature families</h3>\n" + frame_to_html(table, "families")


def unmatched_table(unmatched: pd.DataFrame, top: int = TOP_UNMATCHED) -> tuple[pd.DataFrame, list[str]]:
    """The most frequent ``top`` arbitration ids no DBC decoded, per source file and bus (hex ids),
    and one line per group with more: ``and N more ids (K frames)``."""
    columns = ["source_file", "bus", "arbitration_id", "is_extended", "frames"]
    rows, more = [], []
    for (source, bus), group in unmatched.groupby(["source_file", "bus"], sort=True):
        group = group.sort_values(["frames", "arbitration_id"], ascending=[False, True])
        for row in group.head(top).itertuples(index=False):
            rows.append(
                {
                    "source_file": source,
                    "bus": int(bus),
                    "arbitration_id": hex_id(row.arbitration_id, bool(row.is_extended)),
                    "is_extended": bool(row.is_extended),
                    "frames": int(row.frames),
                }
            )
        if len(group) > top:
            rest = group.iloc[top:]
            more.append(
                f"{source}, bus {int(bus)}: and {len(rest)} more ids ({int(rest['frames'].sum())} frames)"
            )
    return pd.DataFrame(rows, columns=columns), more


def _can_section(ov: RunOverview) -> str:
    decoding = ov.can_decoding
    if decoding.empty:
        return ""
    parts = ["<h3>CAN decoding</h3>"]
    table = decoding[["source_file", "bus", "dbc", "frames", "frames_decoded", "messages"]].copy()
    table["dbc"] = table["dbc"].replace("", "(no DBC)")
    with np.errstate(divide="ignore", invalid="ignore"):
        share = 100.0 * table["frames_decoded"].astype(float) / table["frames"].astype(float)
    table.insert(5, "decoded_pct", share.round(1))
    parts.append(frame_to_html(table.reset_index(drop=True), "can-decoding"))
    parts.append(
        note("Per source file, bus and DBC: frames on the bus, frames the DBC decoded, messages decoded.")
    )
    if not ov.can_unmatched.empty:
        shown, more = unmatched_table(ov.can_unmatched)
        parts.append("<h4>Arbitration ids no DBC decoded</h4>")
        parts.append(frame_to_html(shown, "can-unmatched"))
        parts.extend(note(line) for line in more)
    return "\n".join(parts)


def _bands(channels: Sequence[ChannelPlot], origin_ns: int) -> tuple[list[plots.Band], list[str]]:
    """Strip-chart bands of the channels with finite values (time in s from ``origin_ns``) and the
    names of those without."""
    bands, empty = [], []
    for channel in channels:
        env = channel.envelope
        if not (np.isfinite(env.low).any() or np.isfinite(env.high).any()):
            empty.append(channel.name)
            continue
        bands.append((channel.name, channel.unit, (env.time_ns - origin_ns) / 1e9, env.low, env.high))
    return bands, empty


def _roles_section(ov: RunOverview) -> str:
    if not ov.roles:
        return ""
    bands, empty = _bands(ov.roles, ov.t0_ns)
    parts = ["<h3>Role signals</h3>"]
    if bands:
        decimated = any(not c.envelope.whole for c in ov.roles)
        how = " (min and max per pixel column where a role has more samples than the plot has pixels)"
        parts.append(
            figure(
                strip_chart([("", bands)], xlabel="time from the run start, s"),
                "Every role of the run in SI units, one band each, scaled to its range (right)"
                + (how if decimated else "")
                + ".",
                "wide",
            )
        )
    if empty:
        parts.append(note(f"Roles without a finite value: {_names(empty)}.", warn=True))
    return "\n".join(parts)


def _stream_origin(plot: StreamPlot, t0_ns: int) -> tuple[int, str]:
    """The time origin of a stream's plot: the run start, or the stream's own first sample when it
    starts far later (a file recorded at another time), with the x-axis label."""
    firsts = [int(c.envelope.time_ns[0]) for c in plot.channels if len(c.envelope.time_ns)]
    lasts = [int(c.envelope.time_ns[-1]) for c in plot.channels if len(c.envelope.time_ns)]
    if not firsts:
        return t0_ns, RUN_AXIS
    start_s = (min(firsts) - t0_ns) / 1e9
    if start_s > max(FAR_START_S, (max(lasts) - min(firsts)) / 1e9):
        return min(
            firsts
        ), f"time from the stream's first sample ({format_value(start_s)} s after the run start), s"
    return t0_ns, RUN_AXIS


def _stream_notes(plot: StreamPlot, empty: Sequence[str]) -> list[str]:
    """What a stream's figure does not show: channels beyond the limit, constants, text columns."""
    notes = []
    if plot.not_plotted:
        notes.append(
            f"not plotted ({len(plot.not_plotted)} more numeric channels; the plot shows the "
            f"{len(plot.channels)} that vary most): {_names(plot.not_plotted)}"
        )
    if plot.constant:
        values = [f"{n} = {format_value(v)} {u}".rstrip() for n, (v, u) in plot.constant.items()]
        notes.append(f"constant over the file: {_names(values)}")
    if empty:
        notes.append(f"without a finite value: {_names(empty)}")
    if plot.listed:
        notes.append(f"listed, not plotted (text, bytes, timestamps, keys): {_names(plot.listed)}")
    return notes


def _pack_figure(group: Sequence[tuple[str, StreamPlot, list[plots.Band]]], xlabel: str) -> str:
    """One strip chart of several streams (a title row each) and its caption."""
    decimated = any(not c.envelope.whole for _, plot, _ in group for c in plot.channels)
    bands = sum(len(b) for _, _, b in group)
    caption = (
        f"{count(bands, 'channel')} of {count(len(group), 'stream')}, each scaled to its range (right)"
        + (
            ", min and max per pixel column where a channel has more samples than the plot has pixels"
            if decimated
            else ""
        )
        + "."
    )
    return figure(strip_chart([(name, b) for name, _, b in group], xlabel=xlabel), caption, "wide")


def _channels_section(ov: RunOverview) -> str:
    """The streams' channels in strip charts of at most ``MAX_BANDS`` bands (streams that start far
    from the run get a figure of their own, on their own time axis), then one line per stream."""
    if not ov.plots:
        return ""
    heading = "Stream channels" if not ov.roles else "Channels of the streams no role comes from"
    parts = [f"<h3>{heading}</h3>"]
    if ov.roles:
        parts.append(note("The streams the roles come from are drawn as their roles above."))
    counts = pd.Series([p.stream for p in ov.plots]).value_counts()
    packs: list[tuple[str, list[tuple[str, StreamPlot, list[plots.Band]]]]] = []
    lines = []
    for plot in ov.plots:
        name = f"{plot.stream} ({plot.source_file})" if counts[plot.stream] > 1 else plot.stream
        origin, xlabel = _stream_origin(plot, ov.t0_ns)
        bands, empty = _bands(plot.channels, origin)
        if bands:
            fits = packs and packs[-1][0] == xlabel == RUN_AXIS
            if not fits or sum(len(b) for _, _, b in packs[-1][1]) + len(bands) > MAX_BANDS:
                packs.append((xlabel, []))
            packs[-1][1].append((name, plot, bands))
        notes = _stream_notes(plot, empty)
        drawn = f"{count(len(bands), 'channel')} plotted" if bands else "nothing to plot"
        lines.append(f"<li><b>{esc(name)}</b>: {esc('; '.join([drawn, *notes]))}</li>")
    parts.extend(_pack_figure(group, xlabel) for xlabel, group in packs)
    parts.append('<ul class="listing">' + "".join(lines) + "</ul>")
    return "\n".join(parts)


def _summary_line(ov: RunOverview) -> str:
    streams = ov.streams
    if streams.empty:
        return "No ingested stream."
    ends = streams["start_s"] + streams["duration_s"]
    duration = float(ends.max()) if ends.notna().any() else math.nan
    readers = ", ".join(dict.fromkeys(streams["reader"].astype(str)))
    kinds = ", ".join(dict.fromkeys(streams["time_reference"].astype(str)))
    text = (
        f"{count(len(streams), 'stream')} from {count(streams['source_file'].nunique(), 'source file')} "
        f"({readers}); "
        f"{duration_text(duration)} from the run start to the last sample; time reference {kinds}."
    )
    families = families_text(ov.families)
    return text + (f" Feature families: {families}." if families else "")


def render_overview(ov: RunOverview) -> str:
    """The overview section of a run page (HTML): summary line, streams, clock offsets, feature
    families, CAN decoding, role signals and stream channels (sections the run has nothing for are
    left out)."""
    parts = ["<h2>Overview</h2>", note(_summary_line(ov))]
    parts.extend(note(n, warn=True) for n in ov.notes)
    parts.append(_ingest_notes_section(ov))
    parts.append("<h3>Streams</h3>")
    parts.append(_streams_section(ov))
    parts.append(_clock_section(ov))
    parts.append(_families_section(ov))
    parts.append(_can_section(ov))
    parts.append(_roles_section(ov))
    parts.append(_channels_section(ov))
    return "\n".join(p for p in parts if p)


def render_run_summaries(summary: pd.DataFrame, link: Callable[[object], str | None]) -> str:
    """The campaign page's table of runs, one line each (``run``, ``streams``, ``source_files``,
    ``duration_s``, ``families``, ``data_lost``), the run linked with ``link``."""
    if summary.empty:
        return note("No ingested run.", warn=True)
    table = summary.reset_index(drop=True)
    for column in ("families", "data_lost"):  # no features stage output / no loss: left out
        if column in table and not table[column].astype(str).str.len().any():
            table = table.drop(columns=column)
    return scroll(frame_to_html(table, "runs", {"run": link}))
