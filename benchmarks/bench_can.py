"""CAN log ingest: our vectorised BLF / ASC readers + DBC decoding against python-can + cantools.

Both sides go from the log file to Parquet: ours runs the reader (``can_raw`` chunks and the
decoded message chunks) and writes every table; the baseline iterates python-can's reader, decodes
every frame with cantools ``decode_message``, builds one column list per signal and writes a table
per message. Frames: the messages of the generator's vehicle DBC in a round-robin mix, 100 µs
apart, with random signal values.
"""

from __future__ import annotations

import tempfile
import time
from collections import defaultdict
from pathlib import Path

import can
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from datasets.writers.can_bus import VEHICLE_DBC, vehicle_dbc
from ingest.model import ReadContext
from ingest.readers.can_logs import ASC_READER, BLF_READER
from ingest.writer import SourceInfo, SourceWriter

_START_S = 1_700_000_000.0
_POOL = 512  # distinct payloads per message


def make_frames(n: int, seed: int = 7) -> list[can.Message]:
    """``n`` frames of the vehicle DBC messages, round robin, 100 µs apart (Unix s times)."""
    db = vehicle_dbc()
    rng = np.random.default_rng(seed)
    pools = []
    for message in db.messages:
        payloads = []
        for _ in range(_POOL):
            values = {}
            for signal in message.signals:
                low = signal.minimum if signal.minimum is not None else 0
                high = signal.maximum if signal.maximum is not None else 1
                values[signal.name] = low + (high - low) * float(rng.random())
            if message.is_multiplexed():
                mux = next(s for s in message.signals if s.is_multiplexer)
                pick = int(rng.integers(0, 4))
                values = {
                    k: v
                    for k, v in values.items()
                    if k == mux.name or k.endswith(("FL", "FR", "RL", "RR")[pick])
                }
                values[mux.name] = pick
            payloads.append(db.encode_message(message.frame_id, values, strict=False))
        pools.append((message, payloads))
    frames = []
    for k in range(n):
        message, payloads = pools[k % len(pools)]
        frames.append(
            can.Message(
                timestamp=_START_S + k * 1e-4,
                arbitration_id=message.frame_id,
                is_extended_id=message.is_extended_frame,
                data=payloads[(k // len(pools)) % _POOL],
                channel=0,
            )
        )
    return frames


def write_log(frames: list[can.Message], path: Path) -> Path:
    """Write ``frames`` with python-can's BLF or ASC writer (by suffix)."""
    writer = can.BLFWriter(path) if path.suffix == ".blf" else can.ASCWriter(path)
    with writer:
        for frame in frames:
            writer.on_message_received(frame)
    return path


def ours(path: Path, dbc: Path, out: Path) -> int:
    """Reader -> can_raw + decoded chunks -> the canonical dataset writer; returns the frames read."""
    reader = BLF_READER if path.suffix == ".blf" else ASC_READER
    ctx = ReadContext(dbc_paths=(dbc,), chunk_rows=1_000_000)
    writer = SourceWriter(out, SourceInfo(path, path.name, "0" * 64, reader.name, reader.version), "bench")
    frames = 0
    for chunk in reader.read(path, ctx):
        if chunk.stream == "can_raw":
            frames += chunk.table.num_rows
        writer.write(chunk)
    writer.commit()
    return frames


def baseline(path: Path, out: Path) -> int:
    """python-can reader + cantools per frame + column lists (the same can_raw columns and one table
    per message) -> Parquet; returns the frames read."""
    db = vehicle_dbc()
    reader = can.BLFReader(path) if path.suffix == ".blf" else can.ASCReader(path, relative_timestamp=False)
    raw: dict[str, list] = defaultdict(list)
    decoded: dict[str, dict[str, list]] = defaultdict(lambda: defaultdict(list))
    known = {m.frame_id: m for m in db.messages}
    for msg in reader:
        raw["time_ns"].append(round(msg.timestamp * 1e9))
        raw["bus"].append(msg.channel + 1)
        raw["arbitration_id"].append(msg.arbitration_id)
        raw["is_extended"].append(msg.is_extended_id)
        raw["is_remote"].append(msg.is_remote_frame)
        raw["is_error"].append(msg.is_error_frame)
        raw["is_fd"].append(msg.is_fd)
        raw["dlc"].append(msg.dlc)
        raw["data"].append(bytes(msg.data))
        message = known.get(msg.arbitration_id)
        if message is None:
            continue
        values = db.decode_message(msg.arbitration_id, msg.data, decode_choices=False)
        columns = decoded[message.name]
        columns["time_ns"].append(round(msg.timestamp * 1e9))
        for signal in message.signals:
            columns[signal.name].append(values.get(signal.name))
    pq.write_table(pa.table(dict(raw)), out / "can_raw.parquet")
    for name, columns in decoded.items():
        pq.write_table(pa.table(dict(columns)), out / f"{name}.parquet")
    return len(raw["time_ns"])


def _timed(fn, *args) -> tuple[int, float]:
    started = time.perf_counter()
    count = fn(*args)
    return count, time.perf_counter() - started


def bench(suffix: str, n: int, n_baseline: int, tmp: Path) -> None:
    """Time both pipelines on one format and print frames/s and the ratio."""
    dbc = tmp / "vehicle.dbc"
    dbc.write_text(VEHICLE_DBC, encoding="utf-8")
    big = write_log(make_frames(n), tmp / f"big{suffix}")
    small = big if n_baseline == n else write_log(make_frames(n_baseline), tmp / f"small{suffix}")
    for name in ("ours", "base"):
        (tmp / f"{name}{suffix}").mkdir()
    count, ours_s = _timed(ours, big, dbc, tmp / f"ours{suffix}")
    base_count, base_s = _timed(baseline, small, tmp / f"base{suffix}")
    ours_rate, base_rate = count / ours_s, base_count / base_s
    note = (
        ""
        if small is big
        else f" (baseline timed on a {base_count}-frame file; ~{base_s * n / base_count:.0f} s for {n})"
    )
    print(
        f"{suffix[1:].upper()} {count} frames -> can_raw + decoded Parquet: ours {ours_s:.2f} s "
        f"({ours_rate / 1e3:.0f} k frames/s), python-can + cantools {base_rate / 1e3:.1f} k frames/s "
        f"-> {ours_rate / base_rate:.1f}x{note}"
    )


def main(n: int = 1_000_000, n_baseline: int = 100_000) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        for suffix in (".blf", ".asc"):
            bench(suffix, n, n_baseline, Path(tmp))


if __name__ == "__main__":
    main()
