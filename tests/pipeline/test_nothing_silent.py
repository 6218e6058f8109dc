"""Nothing silent in ``tirepipe run``: a file recovered with loss is counted in the summary, the
status and the run page (``--strict`` makes it exit 1); a run folder that disappears is left out of
the report and shown as source gone until ``--prune``; runs whose SNR reference (the standstill run)
is quarantined get a note and are recomputed once it is back."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from pipeline.cli import main

LOSS = re.compile(r"daq\.tdms: kept (\d+) of (\d+) rows of stream (\S+)")


@pytest.fixture
def logs(smoke_campaign, tmp_path: Path, pinned_code_versions) -> Path:
    folder = tmp_path / "logs"
    shutil.copytree(smoke_campaign(4), folder)
    return folder


def _run(capsys, *argv: str) -> tuple[int, str]:
    capsys.readouterr()
    code = main(list(argv))
    return code, capsys.readouterr().out


def test_a_loss_is_counted_in_summary_status_and_page(logs: Path, tmp_path: Path, capsys) -> None:
    daq = logs / "straight_30mph_30psi" / "daq.tdms"
    data = daq.read_bytes()
    daq.write_bytes(data[: len(data) // 2])
    out = tmp_path / "out"
    code, printed = _run(capsys, "run", str(logs), "--out", str(out), "--workers", "1")
    assert code == 0, printed
    found = LOSS.search(printed)
    assert found and "recovered with loss (1 files in 1 runs)" in printed, printed
    kept, expected, stream = int(found[1]), int(found[2]), found[3]
    assert 0 < kept < expected
    ingested = out / "ingested" / "run=straight_30mph_30psi" / f"stream={stream}" / "daq.tdms.parquet"
    assert pq.ParquetFile(ingested).metadata.num_rows == kept  # the count is what was written

    code, printed = _run(capsys, "status", str(out))
    line = next(ln for ln in printed.splitlines() if "straight_30mph_30psi" in ln and " ingest " in ln)
    assert "up to date; recovered with loss: " + found[0] in line
    page = (out / "reports" / "runs" / "straight_30mph_30psi.html").read_text()
    assert "Ingest notes" in page and f"kept {kept} of {expected} rows" in page
    index = (out / "reports" / "index.html").read_text()
    assert "data_lost" in index and '<td class="text">daq.tdms</td>' in index

    code, printed = _run(capsys, "run", str(logs), "--out", str(out), "--workers", "1")
    assert code == 0 and "nothing to do" in printed and found[0] in printed  # still said, nothing redone
    assert main(["run", str(logs), "--out", str(out), "--workers", "1", "--strict"]) == 1


def _drop_run_section(config: Path, run: str) -> None:
    """Remove the ``[[runs]]`` table of ``run`` from a campaign.toml."""
    blocks = config.read_text().split("[[runs]]\n")
    kept = [b for b in blocks[1:] if f'id = "{run}"' not in b]
    assert len(kept) == len(blocks) - 2
    config.write_text("[[runs]]\n".join([blocks[0], *kept]))


def test_a_listed_run_without_folder_is_a_configuration_error(logs: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    shutil.rmtree(logs / "braking_30mph")
    capsys.readouterr()
    assert main(["run", str(logs), "--out", str(out), "--workers", "1"]) == 2
    assert "run 'braking_30mph' has no folder in the log folder" in capsys.readouterr().err
    assert not out.exists()


def test_a_gone_run_is_left_out_until_prune(logs: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "out"
    assert main(["run", str(logs), "--out", str(out), "--workers", "1"]) == 0
    gone = "braking_30mph"
    shutil.rmtree(logs / gone)
    _drop_run_section(logs / "campaign.toml", gone)  # listed and gone is a configuration error (exit 2)
    code, printed = _run(capsys, "run", str(logs), "--out", str(out), "--workers", "1")
    assert code == 0 and f"source gone (1): {gone}" in printed
    index = (out / "reports" / "index.html").read_text()
    assert f"runs/{gone}.html" not in index and "runs/sine_med_30mph.html" in index
    assert not (out / "reports" / "runs" / f"{gone}.html").exists()
    assert not (out / "recordings" / f"{gone}.rrd").exists()
    assert (out / "ingested" / f"run={gone}").is_dir()  # its data is kept
    code, printed = _run(capsys, "status", str(out))
    assert code == 0
    assert re.search(rf"{gone}\s+ingest\s+source gone", printed), printed
    assert "stale" not in printed

    code, printed = _run(capsys, "run", str(logs), "--out", str(out), "--workers", "1", "--prune")
    assert code == 0 and f"pruned (1), folder gone from the log folder: {gone}" in printed
    assert not (out / "ingested" / f"run={gone}").exists()
    assert not list((out / "features").glob(f"*/run={gone}"))
    code, printed = _run(capsys, "status", str(out))
    assert gone not in printed


def _snr(out: Path, run: str) -> float:
    quality = pq.read_table(out / "features" / "quality" / f"run={run}").to_pandas()
    return float(quality["snr_radial_db"].iloc[0])


def test_a_quarantined_reference_is_a_note_and_the_runs_follow_it_back(
    logs: Path, tmp_path: Path, capsys
) -> None:
    out = tmp_path / "out"
    noise_daq = logs / "standstill_noise" / "daq.tdms"
    good = noise_daq.read_bytes()
    noise_daq.write_bytes(b"TDSm" + bytes(200))  # a lead-in and nothing valid after it
    code, printed = _run(capsys, "run", str(logs), "--out", str(out), "--workers", "1")
    assert code == 1
    note = "SNRs not computed (NaN): the standstill run standstill_noise is quarantined"
    for run in ("braking_30mph", "sine_med_30mph", "straight_30mph_30psi"):
        assert f"note: {run}: {note}" in printed
        assert _snr(out, run) != _snr(out, run)  # NaN
    code, printed = _run(capsys, "status", str(out))
    assert printed.count(note) == 3

    noise_daq.write_bytes(good)
    code, printed = _run(capsys, "run", str(logs), "--out", str(out), "--workers", "1")
    assert code == 0, printed
    assert note not in printed
    for run in ("braking_30mph", "sine_med_30mph", "straight_30mph_30psi"):
        assert _snr(out, run) > 0  # recomputed against the standstill record
