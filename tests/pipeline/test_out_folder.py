"""An OUT that cannot be used is one line and exit 2 from every command that writes OUT (no traceback);
``tirepipe status`` only reads, and works on a read-only OUT, also with a WAL left by a killed writer.

The read-only folder is made for real: a read-only bind mount, else ``chattr +i`` (tests run as root,
where chmod does not stop writes); a test that can make neither is skipped with the reason."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from pipeline import manifest as mf
from pipeline import versions
from pipeline.cli import main
from pipeline.errors import OutFolderError
from pipeline.lock import out_lock
from pipeline.status import status

WRITERS = ("ingest", "features", "report", "run", "reprocess")


def _argv(command: str, logdir: Path, out: Path) -> list[str]:
    if command in ("ingest", "run"):
        return [command, str(logdir), "--out", str(out)]
    return [command, str(out)]


def _writable(folder: Path) -> bool:
    probe = folder / ".probe"
    try:
        probe.write_text("x")
    except OSError:
        return False
    probe.unlink()
    return True


def _run(*argv: str) -> bool:
    return subprocess.run(argv, capture_output=True, check=False).returncode == 0


@contextmanager
def read_only(folder: Path) -> Iterator[Path]:
    """``folder`` made read-only for real (its view at the yielded path), undone afterwards."""
    view = folder.with_name(folder.name + "-ro")
    view.mkdir()
    if _run("mount", "--bind", str(folder), str(view)):
        try:
            if _run("mount", "-o", "remount,bind,ro", str(view)) and not _writable(view):
                yield view
                return
        finally:
            _run("umount", str(view))
    view.rmdir()
    if _run("chattr", "+i", str(folder)):
        try:
            if not _writable(folder):
                yield folder
                return
        finally:
            _run("chattr", "-i", str(folder))
    pytest.skip("cannot make a read-only folder here (no read-only bind mount, no chattr +i)")


@pytest.fixture(scope="module")
def ingested(smoke_campaign, tmp_path_factory, code_versions_at_start) -> tuple[Path, Path]:
    """A smoke campaign and an OUT after ``tirepipe run --until ingest`` (copy it before changing it),
    with the code versions of the session's start (the tree may be edited while the tests run)."""
    logdir = smoke_campaign(7)
    out = tmp_path_factory.mktemp("out_folder") / "out"
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(versions, "stage_code_versions", lambda: dict(code_versions_at_start))
        assert main(["run", str(logdir), "--out", str(out), "--until", "ingest"]) == 0
    return logdir, out


def _one_error_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


@pytest.mark.parametrize("command", WRITERS)
def test_an_out_that_is_a_file_is_one_line_and_exit_2(ingested, tmp_path, capsys, command):
    logdir, _ = ingested
    out = tmp_path / "out"
    out.write_text("not a folder")
    assert main(_argv(command, logdir, out)) == 2
    line = _one_error_line(capsys.readouterr().err)
    if command == "reprocess":  # it takes the OUT of an earlier run only
        assert (
            line == f"tirepipe: error: OUT {out} is a file, not a folder: give the folder of an earlier run"
        )
    else:
        assert (
            line == f"tirepipe: error: OUT {out} is a file, not a folder: give a folder (new or earlier OUT)"
        )
    assert out.read_text() == "not a folder"


def test_status_of_an_out_that_is_a_file_says_so(tmp_path, capsys):
    out = tmp_path / "out"
    out.write_text("not a folder")
    assert main(["status", str(out)]) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert line == f"tirepipe: error: OUT {out} is a file, not a folder: give the folder of an earlier run"


def test_an_out_below_a_file_is_one_line_and_exit_2(ingested, tmp_path, capsys):
    logdir, _ = ingested
    (tmp_path / "file").write_text("x")
    out = tmp_path / "file" / "out"
    assert main(["run", str(logdir), "--out", str(out)]) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert f"OUT {out} cannot be created: {tmp_path / 'file'} is a file, not a folder" in line


def test_the_lock_raises_out_folder_error(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(OutFolderError, match="is a file"), out_lock(tmp_path / "f"):
        pass


@pytest.mark.parametrize("command", WRITERS)
def test_a_read_only_out_is_one_line_and_exit_2(ingested, tmp_path, capsys, command):
    logdir, built = ingested
    out = tmp_path / "out"
    shutil.copytree(built, out)
    before = sorted(p.relative_to(out) for p in out.rglob("*"))
    with read_only(out) as view:
        assert main(_argv(command, logdir, view)) == 2
        line = _one_error_line(capsys.readouterr().err)
        assert f"OUT {view.resolve() if command in ('run', 'reprocess') else view} cannot be written" in line
        assert "Read-only file system" in line or "Operation not permitted" in line, line
    assert sorted(p.relative_to(out) for p in out.rglob("*")) == before


def test_a_read_only_new_out_is_one_line_and_exit_2(ingested, tmp_path, capsys):
    logdir, _ = ingested
    parent = tmp_path / "parent"
    parent.mkdir()
    with read_only(parent) as view:
        assert main(["ingest", str(logdir), "--out", str(view / "out")]) == 2
        line = _one_error_line(capsys.readouterr().err)
        assert f"OUT {view / 'out'} cannot be written" in line
        assert not (view / "out").exists()


def _status_text(capsys, out: Path) -> tuple[int, str]:
    code = main(["status", str(out)])
    captured = capsys.readouterr()
    assert captured.err == ""
    return code, captured.out


@pytest.mark.usefixtures("pinned_code_versions")
def test_status_works_on_a_read_only_out(ingested, tmp_path, capsys):
    _, built = ingested
    out = tmp_path / "out"
    shutil.copytree(built, out)
    assert not Path(f"{out / mf.MANIFEST_FILE}-wal").exists()  # the writer closed cleanly
    expected = _status_text(capsys, out)
    assert expected[1].count("ingest    up to date") == 4, expected[1]
    with read_only(out) as view:
        assert _status_text(capsys, view) == expected


def _kill_a_writer_after(out: Path, run: str) -> None:
    """A process that forgets ``run``'s ingest in the manifest and dies without closing it."""
    code = (
        "import os, sys; from pathlib import Path; from pipeline import manifest as mf; "
        "m = mf.open_manifest(Path(sys.argv[1])); m.forget(sys.argv[2], 'ingest'); os._exit(0)"
    )
    subprocess.run([sys.executable, "-c", code, str(out), run], check=True, cwd=Path(__file__).parents[2])


@pytest.mark.usefixtures("pinned_code_versions")
@pytest.mark.parametrize("keep_shm", [True, False], ids=["wal+shm", "wal-only"])
def test_status_on_a_read_only_out_reads_the_wal_of_a_killed_writer(ingested, tmp_path, capsys, keep_shm):
    _, built = ingested
    out = tmp_path / "out"
    shutil.copytree(built, out)
    _kill_a_writer_after(out, "braking_30mph")
    wal = Path(f"{out / mf.MANIFEST_FILE}-wal")
    assert wal.stat().st_size > 0  # the deletion is in the WAL only
    if not keep_shm:
        os.unlink(f"{out / mf.MANIFEST_FILE}-shm")
    with read_only(out) as view:
        rows = {(r.run, r.stage): r.state for r in status(view)}
        assert rows[("braking_30mph", "ingest")] == "stale (new input)"
        assert rows[("sine_med_30mph", "ingest")] == "up to date"
        assert main(["status", str(view)]) == 0
        assert "braking_30mph              ingest    stale (new input)" in capsys.readouterr().out
