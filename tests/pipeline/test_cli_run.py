"""``tirepipe run`` and ``tirepipe status`` from the command line."""

from __future__ import annotations

from pathlib import Path

from pipeline.cli import main


def test_run_twice_then_status(tmp_path: Path, capsys):
    logs, out = tmp_path / "logs", tmp_path / "out"
    assert main(["generate", "--campaign", "smoke", "--seed", "2", str(logs)]) == 0
    assert main(["run", str(logs), "--out", str(out)]) == 0
    assert (out / "reports" / "index.html").is_file() and list((out / "recordings").glob("*.rrd"))
    capsys.readouterr()
    assert main(["run", str(logs), "--out", str(out)]) == 0
    assert "nothing to do" in capsys.readouterr().out
    assert main(["status", str(out)]) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.strip()]
    assert lines and all("up to date" in ln for ln in lines)
    assert main(["run", str(logs), "--out", str(out), "--workers", "0"]) == 2
    assert "--workers must be at least 1" in capsys.readouterr().err
