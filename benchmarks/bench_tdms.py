"""TDMS ingest: the streaming reader against a bare npTDMS read, in time and in peak memory.

A TDMS file of 8 float64 channels at 10 kHz, written in 1-s segments with npTDMS's ``TdmsWriter``
(about 200 MB for 310 s), is converted to Parquet twice:

* ours: ``READER.read`` chunk by chunk, each chunk written with a ``pyarrow.parquet.ParquetWriter``
  per stream;
* bare: ``TdmsFile.read(path)``, one Arrow table of all channels, ``pyarrow.parquet.write_table``.

Each is run in its own subprocess, which reports its wall time (s) and peak RSS
(``resource.getrusage`` ``ru_maxrss``, MB). Goal: ours <= 1.3 x bare in time, with peak RSS bounded
by the chunk size instead of the file size. ``TIREPIPE_BENCH_TDMS_SECONDS`` sets the recording length;
the peak RSS of ours is then measured again on a file :data:`BIG_FACTOR` times larger (skipped when
``TIREPIPE_BENCH_TDMS_BIG=0``).
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from nptdms import ChannelObject, GroupObject, RootObject, TdmsFile, TdmsWriter

from ingest.model import ReadContext
from ingest.readers.tdms import READER

RATE_HZ = 10_000
CHANNELS = 8
DEFAULT_SECONDS = 310  # 8 x 3.1 M float64 samples, about 200 MB
BIG_FACTOR = 8  # the memory check reads a file this many times larger (about 1.6 GB)
START_NS = 1_700_000_000_000_000_000


def write_file(path: Path, seconds: int) -> int:
    """Write the benchmark TDMS file (1-s segments); returns its size in bytes."""
    from datasets.writers.daq import tdms_timestamp  # kept out of the measured subprocesses

    rng = np.random.default_rng(0)
    props = {"wf_start_time": tdms_timestamp(START_NS), "wf_increment": 1.0 / RATE_HZ, "unit_string": "V"}
    with TdmsWriter(path) as writer:
        for s in range(seconds):
            first = s == 0
            channels = [
                ChannelObject("DAQ", f"ch{c}", rng.standard_normal(RATE_HZ), props if first else None)
                for c in range(CHANNELS)
            ]
            writer.write_segment([RootObject(), GroupObject("DAQ"), *channels] if first else channels)
    return path.stat().st_size


def convert_ours(path: Path, out: Path) -> int:
    """READER.read -> one ParquetWriter per stream; returns rows written."""
    writers: dict[str, pq.ParquetWriter] = {}
    rows = 0
    try:
        for chunk in READER.read(path, ReadContext(chunk_rows=500_000)):
            if chunk.stream not in writers:
                writers[chunk.stream] = pq.ParquetWriter(out / f"{chunk.stream}.parquet", chunk.table.schema)
            writers[chunk.stream].write_table(chunk.table)
            rows += chunk.table.num_rows
    finally:
        for writer in writers.values():
            writer.close()
    return rows


def convert_bare(path: Path, out: Path) -> int:
    """TdmsFile.read -> one table -> write_table; returns rows written."""
    tdms = TdmsFile.read(path)
    group = tdms["DAQ"]
    columns = {ch.name: ch[:] for ch in group.channels()}
    table = pa.table(columns)
    pq.write_table(table, out / "DAQ.parquet")
    return table.num_rows


def _child(mode: str, path: str, out: str) -> None:
    """Subprocess entry: convert, then print wall time and peak RSS as JSON."""
    started = time.perf_counter()
    rows = (convert_ours if mode == "ours" else convert_bare)(Path(path), Path(out))
    elapsed = time.perf_counter() - started
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    sys.stdout.write(json.dumps({"seconds": elapsed, "peak_mb": peak_mb, "rows": rows}) + "\n")


def _run(mode: str, path: Path, out: Path) -> dict[str, float]:
    out.mkdir(parents=True, exist_ok=True)
    code = f"from benchmarks.bench_tdms import _child; _child({mode!r}, {str(path)!r}, {str(out)!r})"
    done = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    seconds = int(os.environ.get("TIREPIPE_BENCH_TDMS_SECONDS", DEFAULT_SECONDS))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.tdms"
        started = time.perf_counter()
        size = write_file(path, seconds)
        print(
            f"tdms: wrote {size / 1e6:.0f} MB ({CHANNELS} x {seconds * RATE_HZ} float64) in "
            f"{time.perf_counter() - started:.1f} s"
        )
        ours = _run("ours", path, Path(tmp) / "ours")
        bare = _run("bare", path, Path(tmp) / "bare")
        assert ours["rows"] == bare["rows"] == seconds * RATE_HZ
        for label, run in (
            ("ours (READER.read + ParquetWriter)", ours),
            ("bare (TdmsFile.read + write_table)", bare),
        ):
            print(f"tdms: {label} {run['seconds']:.2f} s, peak RSS {run['peak_mb']:.0f} MB")
        ratio = ours["seconds"] / bare["seconds"]
        print(f"tdms: ratio ours/bare {ratio:.2f} (goal <= 1.30: {'met' if ratio <= 1.3 else 'NOT met'})")
        if os.environ.get("TIREPIPE_BENCH_TDMS_BIG", "1") != "0":
            path.unlink()
            (Path(tmp) / "ours" / "DAQ.parquet").unlink()
            big = Path(tmp) / "big.tdms"
            size = write_file(big, seconds * BIG_FACTOR)
            run = _run("ours", big, Path(tmp) / "big_out")
            print(
                f"tdms: ours on {size / 1e6:.0f} MB: {run['seconds']:.2f} s, peak RSS {run['peak_mb']:.0f} MB"
            )


if __name__ == "__main__":
    main()
