"""``tirepipe run`` over 8 generated runs: ``--workers 1`` against ``--workers 2`` (a LocalCluster), each a
fresh process into a fresh OUT (imports and the cluster's start and stop included), with byte-identical
Parquet; then a no-change rerun.

Two sets of 8 runs: the first 8 of the demo campaign (short runs, 5-15 s of driving each, where the
cluster's start-up weighs most) and the ``bench`` campaign (8 runs of 12-60 s at full length).
"""

from __future__ import annotations

import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

import tomli_w

from datasets.generate import generate_campaign
from pipeline.executors import SerialExecutor, open_executor
from pipeline.run_stage import run_campaign

RUNS = 8
WORKERS = 2
REPEATS = 3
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
    config = logdir / "campaign.toml"  # its [[runs]] must have their folders (a strict check)
    document = tomllib.loads(config.read_text(encoding="utf-8"))
    document["runs"] = [entry for entry in document.get("runs", []) if entry["id"] in runs[:RUNS]]
    config.write_text(tomli_w.dumps(document), encoding="utf-8")
    return runs[:RUNS]


def _cli_run(logs: Path, out: Path, workers: int) -> float:
    """Wall time of one ``tirepipe run`` process (its imports and, with workers, its cluster included)."""
    started = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-m", "pipeline", "run", str(logs), "--out", str(out), "--workers", str(workers)],
        capture_output=True,
        text=True,
        env={**os.environ, "MPLBACKEND": "Agg", "RERUN_TELEMETRY_ENABLED": "false"},
        check=False,
    )
    if done.returncode != 0:
        raise RuntimeError(f"benchmark run failed: {done.stderr}")
    return time.perf_counter() - started


def _cluster_start_stop() -> tuple[float, float]:
    """Seconds until a fresh LocalCluster's workers are up (tasks run in this process meanwhile), and
    to stop it."""
    started = time.perf_counter()
    with open_executor(WORKERS) as executor:
        executor.wait_started()
        up = time.perf_counter() - started
        closing = time.perf_counter()
    return up, time.perf_counter() - closing


def compare(campaign: str, root: Path) -> None:
    folder = root / campaign
    logs = folder / "logs"
    kept = generated_runs(campaign, logs)
    serial, parallel = [], []
    for repeat in range(REPEATS):  # alternated: this machine's speed drifts by 10-20 %
        serial.append(_cli_run(logs, folder / f"serial{repeat}", 1))
        parallel.append(_cli_run(logs, folder / f"parallel{repeat}", WORKERS))
    same = all(_parquet(folder / f"parallel{r}") == _parquet(folder / "serial0") for r in range(REPEATS))
    rerun_cli_s = _cli_run(logs, folder / "serial0", 1)
    started = time.perf_counter()
    again = run_campaign(logs, folder / "serial0", executor=SerialExecutor())
    rerun_s = time.perf_counter() - started
    up_s, down_s = _cluster_start_stop()
    serial_s, parallel_s = statistics.median(serial), statistics.median(parallel)
    print(
        f"pipeline, {len(kept)} runs of the {campaign} campaign: tirepipe run (ingest -> features -> report)"
    )
    print(f"  --workers 1 (serial)         {serial_s:6.2f} s  median of {_list(serial)}")
    print(f"  --workers {WORKERS} (LocalCluster)    {parallel_s:6.2f} s  median of {_list(parallel)}")
    print(f"  (workers up after ~{up_s:.2f} s, tasks run in the client until then; stop ~{down_s:.2f} s)")
    print(f"  speed-up                     {serial_s / parallel_s:6.2f} x  (goal >= 1.7 x on 2 cores)")
    print(f"  Parquet byte-identical       {same}")
    print(
        f"  no-change rerun              {rerun_s * 1000:6.1f} ms in process"
        f" ({rerun_s * 1000 / len(kept):.1f} ms per run, did work: {again.did_work}),"
        f" {rerun_cli_s:.2f} s as a command"
    )


def _list(values: list[float]) -> str:
    return ", ".join(f"{v:.2f}" for v in values)


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        for campaign in ("demo", "bench"):
            compare(campaign, Path(tmp))


if __name__ == "__main__":
    main()
