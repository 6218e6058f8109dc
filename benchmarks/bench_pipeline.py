"""``tirepipe run`` over 8 generated runs: serial against ``--workers 2`` (a LocalCluster, its start and
stop included), both into fresh OUT folders with byte-identical Parquet; then a no-change rerun."""

from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path

from datasets.generate import generate_campaign
from pipeline.executors import SerialExecutor, open_executor
from pipeline.run_stage import run_campaign

RUNS = 8
WORKERS = 2
CAMPAIGN, SEED = "demo", 1


def _parquet(out: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(out)): p.read_bytes()
        for p in sorted(out.rglob("*.parquet"))
        if not any(part.startswith(".") for part in p.relative_to(out).parts)
    }


def eight_runs(logdir: Path) -> list[str]:
    """Generate the demo campaign into ``logdir`` and keep its standstill run and 7 driving runs."""
    summaries = generate_campaign(CAMPAIGN, SEED, logdir)
    runs = [s.run_id for s in summaries]
    keep = runs[:RUNS]
    for run in runs[RUNS:]:
        shutil.rmtree(logdir / run)
    return keep


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        logs = root / "logs"
        kept = eight_runs(logs)

        started = time.perf_counter()
        serial = run_campaign(logs, root / "serial", executor=SerialExecutor())
        serial_s = time.perf_counter() - started

        started = time.perf_counter()
        with open_executor(WORKERS) as executor:
            parallel = run_campaign(logs, root / "parallel", executor=executor)
        parallel_s = time.perf_counter() - started
        if serial.failed or parallel.failed:
            raise RuntimeError(f"benchmark runs failed: {serial.failed or parallel.failed}")
        same = _parquet(root / "serial") == _parquet(root / "parallel")

        started = time.perf_counter()
        again = run_campaign(logs, root / "serial", executor=SerialExecutor())
        rerun_s = time.perf_counter() - started

        report = {s.stage: s.seconds for s in serial.stages if s.stage == "report"}
        print(f"pipeline: {len(kept)} generated runs ({CAMPAIGN} seed {SEED}), ingest -> features -> report")
        print(f"  serial (in process)          {serial_s:6.2f} s  (report {report.get('report', 0):.2f} s)")
        print(f"  --workers {WORKERS} (LocalCluster)    {parallel_s:6.2f} s  incl. cluster start and stop")
        print(f"  speed-up                     {serial_s / parallel_s:6.2f} x  (goal >= 1.7 x on 2 cores)")
        print(f"  Parquet byte-identical       {same}")
        print(
            f"  no-change rerun              {rerun_s * 1000:6.1f} ms"
            f" ({rerun_s * 1000 / len(kept):.1f} ms per run, did work: {again.did_work})"
        )


if __name__ == "__main__":
    main()
