"""Peak memory of ``tirepipe ingest`` on a large TDMS file (goal: 2 GB in, peak RSS < 1 GB)."""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from nptdms import ChannelObject, GroupObject, RootObject, TdmsWriter

CHANNELS = 8
SEGMENT_SAMPLES = 1_000_000


def write_big_tdms(path: Path, total_bytes: float) -> int:
    """A TDMS of ``CHANNELS`` float64 channels written segment by segment; returns samples per channel."""
    segments = max(1, int(total_bytes / (CHANNELS * 8 * SEGMENT_SAMPLES)))
    rng = np.random.default_rng(0)
    block = rng.standard_normal((CHANNELS, SEGMENT_SAMPLES))
    with TdmsWriter(path) as writer:
        for k in range(segments):
            props = {"wf_start_time": np.datetime64("2017-06-14T14:00:00", "ns"), "wf_increment": 1 / 5000.0}
            objects = [RootObject(), GroupObject("DAQ")]
            objects += [
                ChannelObject("DAQ", f"ch{c}", block[c] + k, properties=props if k == 0 else {})
                for c in range(CHANNELS)
            ]
            writer.write_segment(objects)
    return segments * SEGMENT_SAMPLES


def main(total_bytes: float = 2.0e9) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        run = Path(tmp) / "logs" / "big_run"
        run.mkdir(parents=True)
        started = time.perf_counter()
        samples = write_big_tdms(run / "daq.tdms", total_bytes)
        size = (run / "daq.tdms").stat().st_size
        written = time.perf_counter() - started
        started = time.perf_counter()
        # the child reports its own peak (RUSAGE_CHILDREN would include earlier benchmarks' children)
        script = (
            "import resource, sys; from pipeline.cli import main; code = main(sys.argv[1:]);"
            " print('MAXRSS_KB', resource.getrusage(resource.RUSAGE_SELF).ru_maxrss); sys.exit(code)"
        )
        result = subprocess.run(
            [sys.executable, "-c", script, "ingest", str(run.parent), "--out", str(Path(tmp) / "out")],
            capture_output=True,
            text=True,
            check=False,
        )
        elapsed = time.perf_counter() - started
        reported = [line.split()[1] for line in result.stdout.splitlines() if line.startswith("MAXRSS_KB")]
        peak_mb = int(reported[0]) / 1024 if reported else float("nan")
        status = (
            "ok" if result.returncode == 0 else f"exit {result.returncode}: {result.stderr.strip()[:300]}"
        )
        print(
            f"ingest of a {size / 1e9:.2f} GB TDMS ({CHANNELS} x {samples} samples,"
            f" written in {written:.0f} s):"
            f" {elapsed:.1f} s, {size / 1e6 / elapsed:.0f} MB/s, peak RSS {peak_mb:.0f} MB (goal < 1024 MB)"
            f" [{status}]"
        )


if __name__ == "__main__":
    main()
