"""Every real log file written by other tools goes to the right reader and ingests through the facade."""

from __future__ import annotations

from pathlib import Path

import pytest

from ingest.model import ReadContext
from ingest.registry import BAG_METADATA, reader_for, run_entries

REAL = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "real"
EXPECTED_READER = {
    "asc": "asc",
    "blf": "blf",
    "candump": "candump",
    "csv": "can_csv",
    "mcap": "mcap",
    "mdf4": "mdf",
    "mf4_bus": "mdf",
    "ros1bag": "ros1",
    "ros2bag": "ros2",
    "tdms": "tdms",
    "trc": "trc",
}
pytestmark = pytest.mark.skipif(not REAL.is_dir(), reason=f"real sample files not found at {REAL}")


def _inputs() -> list[Path]:
    if not REAL.is_dir():
        return []
    found: list[Path] = []
    for kind in sorted(EXPECTED_READER):
        for folder in sorted({p.parent for p in (REAL / kind).rglob("*") if p.is_file()}):
            if (folder / BAG_METADATA).is_file():
                found.append(folder)
            elif not any((parent / BAG_METADATA).is_file() for parent in folder.parents):
                found += [p for p in run_entries(folder) if p.suffix.lower() not in (".json", ".md")]
    return sorted(set(found))


INPUTS = _inputs()


def test_the_sample_set_is_complete():
    conformance = [p for p in INPUTS if "conformance" in p.parts]
    assert len(conformance) == len(list((REAL / "mcap" / "conformance").rglob("*.mcap"))) > 400
    assert len(INPUTS) - len(conformance) >= 80


@pytest.mark.parametrize("path", INPUTS, ids=[str(p.relative_to(REAL)) for p in INPUTS])
def test_real_file_ingests_with_the_right_reader(path: Path):
    kind = path.relative_to(REAL).parts[0]
    reader = reader_for(path)
    assert reader is not None and reader.name == EXPECTED_READER[kind]
    ctx = ReadContext()
    rows = 0
    for chunk in reader.read(path, ctx):
        assert chunk.table.schema.names[0] == "time_ns"
        assert str(chunk.table.schema.field("time_ns").type) == "int64"
        rows += chunk.table.num_rows
    empty = {"NoData", "OneAttachment", "OneMetadata", "no-messages"}
    if not any(tag in path.name for tag in empty):
        assert rows > 0, path
