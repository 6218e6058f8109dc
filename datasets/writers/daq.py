"""Writers for the DAQ recording: NI TDMS (npTDMS), ASAM MDF4 (asammdf) and CSV.

All three store the :class:`~datasets.model.DaqRecording` values exactly as given (volts, or
integer counts for counter channels), sampled at ``sample_rate_hz`` from ``start_time_ns``.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
from asammdf import MDF, Signal
from asammdf.blocks.v4_blocks import FileHistory
from nptdms import ChannelObject, GroupObject, RootObject, TdmsWriter
from nptdms.timestamp import TdmsTimestamp

from datasets.errors import WriterError
from datasets.model import DaqChannel, DaqRecording, GroupedDaq, SimulatedRun
from datasets.writers.atomic import atomic_path

AUTHOR = "tirepipe synthetic test campaign"
WRITER_VERSION = "1.0"  # revision of the generated file layout
TDMS_SEGMENT_S = 1.0  # seconds of data per TDMS segment, as LabVIEW streams them

# Seconds from the TDMS epoch (1904-01-01 UTC) to the Unix epoch.
_TDMS_EPOCH_OFFSET_S = 2_082_844_800
_NS_PER_S = 1_000_000_000

# MDF4 time flag: the UTC offset fields of the block are valid (here: 0, i.e. UTC).
_MDF_TIME_OFFSET_VALID = 2


def tdms_timestamp(epoch_ns: int) -> TdmsTimestamp:
    """Unix epoch ns -> TDMS timestamp (seconds since 1904 + 2^-64 s fractions), ns-exact.

    The fraction is that of the instant half a nanosecond later, so a reader that truncates the
    fraction to ns (npTDMS ``as_datetime64("ns")``) or µs gets the exact original value back.
    """
    seconds, rem_ns = divmod(int(epoch_ns), _NS_PER_S)
    fractions = ((2 * rem_ns + 1) << 64) // (2 * _NS_PER_S)
    return TdmsTimestamp(seconds + _TDMS_EPOCH_OFFSET_S, fractions)


def utc_datetime(epoch_ns: int) -> datetime:
    """Unix epoch ns -> timezone-aware UTC datetime (µs resolution)."""
    seconds, rem_ns = divmod(int(epoch_ns), _NS_PER_S)
    return datetime.fromtimestamp(seconds, tz=UTC).replace(microsecond=rem_ns // 1000)


def _channel_values(channel: DaqChannel, path: Path) -> np.ndarray:
    """The channel's values as a contiguous native-endian 1-D array of its own dtype."""
    values = np.ascontiguousarray(channel.values)
    if values.ndim != 1:
        raise WriterError(path, f"channel {channel.name!r} is not one-dimensional")
    if values.dtype.kind not in "fiu":
        raise WriterError(path, f"channel {channel.name!r} has unsupported dtype {values.dtype}")
    return values.astype(values.dtype.newbyteorder("="), copy=False)


def _check_lengths(daq: DaqRecording, path: Path) -> None:
    """All channels must have the same number of samples."""
    lengths = {ch.name: len(ch.values) for ch in daq.channels}
    if len(set(lengths.values())) != 1:
        raise WriterError(path, f"DAQ channels differ in length: {lengths}")


def _tdms_channel_properties(daq: DaqRecording, channel: DaqChannel) -> dict[str, object]:
    """NI waveform properties of one channel (times in s, start as TDMS timestamp)."""
    return {
        "wf_start_time": tdms_timestamp(daq.start_time_ns),
        "wf_increment": 1.0 / daq.sample_rate_hz,
        "wf_start_offset": 0.0,
        "wf_samples": daq.n_samples,
        "unit_string": channel.unit,
        "NI_ChannelName": channel.name,
        "description": channel.description,
    }


def write_tdms(run: SimulatedRun, path: Path) -> Path:
    """Write ``run.daq`` as a TDMS file: one group, one channel per DAQ channel.

    The data go in segments of :data:`TDMS_SEGMENT_S` seconds each; properties are written with
    the first segment only, as LabVIEW does when streaming.
    """
    daq = run.daq
    with atomic_path(path) as tmp:
        _check_lengths(daq, path)
        values = {ch.name: _channel_values(ch, path) for ch in daq.channels}
        step = max(1, round(TDMS_SEGMENT_S * daq.sample_rate_hz))
        start_time = tdms_timestamp(daq.start_time_ns)
        root = RootObject({"name": run.run_id, "author": AUTHOR, "datetime": start_time})
        group = GroupObject(
            daq.group, {"description": f"NI DAQ, {daq.sample_rate_hz:g} Hz, run {run.run_id}"}
        )
        with TdmsWriter(tmp) as writer:
            for start in range(0, max(daq.n_samples, 1), step):
                first = start == 0
                channels = [
                    ChannelObject(
                        daq.group,
                        ch.name,
                        values[ch.name][start : start + step],
                        _tdms_channel_properties(daq, ch) if first else None,
                    )
                    for ch in daq.channels
                ]
                writer.write_segment([root, group, *channels] if first else channels)
    return path


def _mdf_file_history(start_time_ns: int) -> FileHistory:
    """A file-history block dated at the measurement start (not the time of writing)."""
    history = FileHistory()
    history.abs_time = int(start_time_ns)
    history.tz_offset = 0
    history.daylight_save_time = 0
    history.time_flags = _MDF_TIME_OFFSET_VALID
    history.comment = (
        "<FHcomment>\n"
        "    <TX>created</TX>\n"
        "    <tool_id>tirepipe datasets.writers</tool_id>\n"
        "    <tool_vendor>tirepipe</tool_vendor>\n"
        f"    <tool_version>{WRITER_VERSION}</tool_version>\n"
        "</FHcomment>"
    )
    return history


def _mdf_header(mdf: MDF, start_time_ns: int, subject: str) -> None:
    mdf.header.start_time = utc_datetime(start_time_ns)
    mdf.header.abs_time = int(start_time_ns)
    mdf.header.author = AUTHOR
    mdf.header.project = "tirepipe"
    mdf.header.subject = subject
    mdf.file_history.append(_mdf_file_history(start_time_ns))


def _signals(channels: Sequence[DaqChannel], timestamps: np.ndarray, path: Path) -> list[Signal]:
    """The asammdf signals of DAQ ``channels`` on the master ``timestamps`` (s since the header start)."""
    return [
        Signal(
            samples=_channel_values(ch, path),
            timestamps=timestamps,
            name=ch.name,
            unit=ch.unit,
            comment=ch.description,
        )
        for ch in channels
    ]


def write_mdf4_groups(run: SimulatedRun, path: Path) -> Path:
    """Write a :class:`~datasets.model.GroupedDaq` as MDF 4.10: one channel group per group, each with
    its own master channel (seconds since the header start time, float64; irregular for edge groups)."""
    daq = run.daq
    with atomic_path(path) as tmp:
        mdf = MDF(version="4.10")
        try:
            _mdf_header(mdf, daq.start_time_ns, run.run_id)
            for group in daq.groups:
                if any(len(ch.values) != len(group.time_s) for ch in group.channels):
                    raise WriterError(path, f"group {group.name!r}: channels and times differ in length")
                signals = _signals(group.channels, np.asarray(group.time_s, dtype=np.float64), path)
                mdf.append(signals, acq_name=group.name, comment=group.comment)
            mdf.save(tmp, overwrite=True, add_history_block=False)
        finally:
            mdf.close()
    return path


def write_mdf4(run: SimulatedRun, path: Path) -> Path:
    """Write ``run.daq`` as MDF 4.10: one channel group (acquisition name = DAQ group), or one per
    group of a :class:`~datasets.model.GroupedDaq` (:func:`write_mdf4_groups`).

    Timestamps are seconds since the header start time, which is the first sample (UTC, ns-exact
    in the header's ``abs_time``).
    """
    if isinstance(run.daq, GroupedDaq):
        return write_mdf4_groups(run, path)
    daq = run.daq
    with atomic_path(path) as tmp:
        _check_lengths(daq, path)
        signals = _signals(daq.channels, daq.time_s(), path)
        mdf = MDF(version="4.10")
        try:
            _mdf_header(mdf, daq.start_time_ns, run.run_id)
            mdf.append(signals, acq_name=daq.group, comment=f"NI DAQ, {daq.sample_rate_hz:g} Hz")
            mdf.save(tmp, overwrite=True, add_history_block=False)
        finally:
            mdf.close()
    return path


CSV_BLOCK_ROWS = 65_536  # rows converted to Python numbers at a time


def write_csv(run: SimulatedRun, path: Path) -> Path:
    """Write ``run.daq`` as CSV: header ``time_s,<channels>``, one row per sample.

    ``time_s`` is seconds since the first sample. Floats are written with ``repr`` (shortest text
    that reads back to the same float64), so the values are exact; counter channels are written as
    integers.
    """
    daq = run.daq
    with atomic_path(path) as tmp:
        _check_lengths(daq, path)
        columns = [daq.time_s(), *(_channel_values(ch, path) for ch in daq.channels)]
        with tmp.open("w", newline="", encoding="utf-8") as handle:
            writer = csv.writer(handle, lineterminator="\n")
            writer.writerow(["time_s", *(ch.name for ch in daq.channels)])
            for start in range(0, daq.n_samples, CSV_BLOCK_ROWS):
                block = [col[start : start + CSV_BLOCK_ROWS].tolist() for col in columns]
                writer.writerows(zip(*block, strict=True))
    return path


DAQ_FILE_NAMES: dict[str, str] = {"tdms": "daq.tdms", "mdf4": "daq.mf4", "csv": "daq.csv"}
_DAQ_WRITERS = {"tdms": write_tdms, "mdf4": write_mdf4, "csv": write_csv}


def write_daq(run: SimulatedRun, run_dir: Path) -> Path:
    """Write the DAQ recording in ``run.formats.daq`` into ``run_dir``; returns the file path."""
    fmt = run.formats.daq
    if isinstance(run.daq, GroupedDaq) and fmt != "mdf4":
        raise WriterError(run_dir, f"a logger of several time bases is written as mdf4, not {fmt!r}")
    if fmt not in _DAQ_WRITERS:
        raise WriterError(run_dir, f"unknown DAQ format {fmt!r} (expected one of {sorted(_DAQ_WRITERS)})")
    return _DAQ_WRITERS[fmt](run, run_dir / DAQ_FILE_NAMES[fmt])
