"""``tirepipe run`` over 8 generated runs: serial against ``--workers 2`` (a LocalCluster, its start and
stop included), both into fresh OUT folders with byte-identical Parquet; then a no-change rerun.

Two sets of 8 runs: the first 8 of the demo campaign (short runs, 5-15 s of driving each, where the
cluster's start-up weighs most) and the ``bench`` campaign (8 runs of 12-60 s at full length).
"""

from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path

from datasets.generate import generate_campaign
from pipeline.executors import SerialExecutor, open_executor
from pipeline.run_stage import RunSummary, run_campaign

RUNS = 8
WORKERS = 2
SEED = 1


def _parquet(out: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(out)): p.read_bytes()
        for p in sorted(out.rglob("*.parquet"))
        if not any(part.startswith(".") for part in p.relative_to(out).parts)
    }


def generated_runs(campaign: str, logdir: Path) -> list[str]:
    """Generate ``campaign`` into ``logdir`` and keep its first 8 runs (the standstill run first)."""
    runs = [s.run_id for s in generate_campaign(campaign, SEED, logdir)]
    for run in runs[RUNS:]:
        shutil.rmtree(logdir / run)
    return runs[:RUNS]


def _timed(logs: Path, out: Path, workers: int) -> tuple[RunSummary, float]:
    started = time.perf_counter()
    if workers == 1:
        summary = run_campaign(logs, out, executor=SerialExecutor())
    else:
        with open_executor(workers) as executor:
            summary = run_campaign(logs, out, executor=executor)
    if summary.failed:
        raise RuntimeError(f"benchmark run failed: {summary.failed}")
    return summary, time.perf_counter() - started


def compare(campaign: str, root: Path) -> None:
    logs = root / campaign / "logs"
    kept = generated_runs(campaign, logs)
    serial, serial_s = _timed(logs, root / campaign / "serial", 1)
    _, parallel_s = _timed(logs, root / campaign / "parallel", WORKERS)
    same = _parquet(root / campaign / "serial") == _parquet(root / campaign / "parallel")
    started = time.perf_counter()
    again = run_campaign(logs, root / campaign / "serial", executor=SerialExecutor())
    rerun_s = time.perf_counter() - started
    report = next(s.seconds for s in serial.stages if s.stage == "report")
    print(f"pipeline, {len(kept)} runs of the {campaign} campaign: ingest -> features -> report")
    print(f"  serial (in process)          {serial_s:6.2f} s  (of which report {report:.2f} s)")
    print(f"  --workers {WORKERS} (LocalCluster)    {parallel_s:6.2f} s  incl. cluster start and stop")
    print(f"  speed-up                     {serial_s / parallel_s:6.2f} x  (goal >= 1.7 x on 2 cores)")
    print(f"  Parquet byte-identical       {same}")
    print(
        f"  no-change rerun              {rerun_s * 1000:6.1f} ms"
        f" ({rerun_s * 1000 / len(kept):.1f} ms per run, did work: {again.did_work})"
    )


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        for campaign in ("demo", "bench"):
            compare(campaign, Path(tmp))


if __name__ == "__main__":
    main()
