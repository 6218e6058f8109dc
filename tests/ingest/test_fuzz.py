"""A fixed-seed byte-flip fuzz over one real file of each binary format (written by other tools):
every mutant ends in success, a counted loss or a clean error naming the file and the reader —
never an unexpected exception, a dead pipeline (a crash of a reader library is one failed file) or
rows lost without a note counting them.

Half the flips fall in the first 4 KiB, where the headers and block tables are, half anywhere.
The classes per format are printed (``pytest -s``) for the record.
"""

from __future__ import annotations

import random
import shutil
from collections import Counter
from pathlib import Path

import pytest
from real_files import REAL

from ingest.run import RunIngest, ingest_run_files

MUTANTS = 16
SEED = 20261218
HEADER_BYTES = 4096
FILES = {
    "blf": "blf/python-can/issue_1905.blf",
    "mf4 (bus logging)": "mf4_bus/css-api-examples/17BD1DB7/00000006/00000170.MF4",
    "mf4 (DAQ)": "mdf4/openatfx-asam-examples/datatypes/real_types/Vector_RealTypes.MF4",
    "mcap": "mcap/lichtblick/example_logs.mcap",
    "tdms": "tdms/npTDMS/raw1.tdms",
    "ros1 bag": "ros1bag/rosbag.js/example-unsorted-chunks.bag",
}
CLEAN = ("ok", "counted loss", "clean error", "reader crashed (one failed file)")


def _ingest(path: Path, root: Path) -> RunIngest:
    run = root / "run"
    if run.exists():
        shutil.rmtree(run)
    run.mkdir(parents=True)
    shutil.copy2(path, run / path.name)
    staging = root / "staging"
    if staging.exists():
        shutil.rmtree(staging)
    staging.mkdir()
    return ingest_run_files(run, "run", staging)


def _rows(result: RunIngest) -> int:
    return sum(n for source in result.sources for _, n in source.rows)


def classify(result: RunIngest, intact_rows: int) -> str:
    """What became of one mutant."""
    (source,) = [s for s in result.sources if s.status != "side"]
    if source.status == "failed":
        if "the reader crashed" in source.error:
            return "reader crashed (one failed file)"
        if "unexpected" in source.error or source.relative_name not in source.error:
            return "unexpected error"
        return "clean error"
    if any(n.loss is not None for n in result.notices):
        return "counted loss"
    if _rows(result) < intact_rows:
        return "uncounted loss"
    return "ok"


def mutants(data: bytes, seed: int) -> list[tuple[int, int]]:
    """(offset, new byte value) of each mutant: a flip to a different value."""
    rng = random.Random(seed)
    chosen = []
    for i in range(MUTANTS):
        limit = min(HEADER_BYTES, len(data)) if i % 2 == 0 else len(data)
        offset = rng.randrange(limit)
        chosen.append((offset, (data[offset] + rng.randrange(1, 256)) % 256))
    return chosen


@pytest.mark.parametrize("kind", list(FILES))
def test_byte_flips_end_cleanly(kind: str, tmp_path: Path) -> None:
    source = REAL / FILES[kind]
    intact = _ingest(source, tmp_path / "intact")
    assert [s.status for s in intact.sources] == ["ingested"]
    assert not [n for n in intact.notices if n.loss is not None]
    intact_rows = _rows(intact)
    data = source.read_bytes()
    classes: Counter[str] = Counter()
    unclean = []
    for offset, value in mutants(data, SEED + len(kind)):
        mutant = tmp_path / "mutants" / source.name
        mutant.parent.mkdir(exist_ok=True)
        mutant.write_bytes(data[:offset] + bytes([value]) + data[offset + 1 :])
        result = _ingest(mutant, tmp_path / "work")
        outcome = classify(result, intact_rows)
        classes[outcome] += 1
        if outcome not in CLEAN:
            unclean.append((offset, value, outcome, [s.error for s in result.sources]))
    print(f"\n{kind}: {dict(classes)}")
    assert sum(classes.values()) == MUTANTS
    assert unclean == []
