"""The nightly-reprocessing examples of ``deploy/`` and the Makefile's pipeline targets.

The unit files are parsed the way systemd reads them (sections, repeated keys, ``Environment=``
quoting, ``${VAR}`` and ``$VAR`` expansion of ``ExecStart=``); where ``systemd-analyze`` is installed
it verifies them too. The service's command, expanded with the example's settings, is run for real.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from pipeline.cli import main
from pipeline.lock import out_lock

ROOT = Path(__file__).resolve().parents[2]
DEPLOY = ROOT / "deploy"
SERVICE = DEPLOY / "tirepipe-reprocess.service"
TIMER = DEPLOY / "tirepipe-reprocess.timer"
ENV_EXAMPLE = DEPLOY / "tirepipe.env.example"
CRONTAB = DEPLOY / "crontab.example"
TIREPIPE = Path(sys.executable).parent / "tirepipe"  # the tirepipe of the environment running the tests
VARIABLE = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)\}|\$([A-Za-z_][A-Za-z0-9_]*)")
CRON_RANGES = ((0, 59), (0, 23), (1, 31), (1, 12), (0, 7))  # minute hour day-of-month month day-of-week


def _unit(path: Path) -> dict[str, list[tuple[str, str]]]:
    """The sections of a unit file, each as its ``(key, value)`` pairs in order (keys may repeat)."""
    sections: dict[str, list[tuple[str, str]]] = {}
    current = None
    for line in path.read_text().replace("\\\n", " ").splitlines():
        line = line.strip()
        if not line or line[0] in "#;":
            continue
        if line.startswith("[") and line.endswith("]"):
            current = sections.setdefault(line[1:-1], [])
            continue
        assert current is not None, f"{path.name}: {line!r} outside a section"
        key, sep, value = line.partition("=")
        assert sep, f"{path.name}: {line!r} is not key=value"
        current.append((key.strip(), value.strip()))
    return sections


def _values(section: list[tuple[str, str]], key: str) -> list[str]:
    return [value for k, value in section if k == key]


def _single(section: list[tuple[str, str]], key: str) -> str:
    values = _values(section, key)
    assert len(values) == 1, f"{key}= given {len(values)} times"
    return values[0]


def _unit_environment(service: dict[str, list[tuple[str, str]]]) -> dict[str, str]:
    """The variables of the service's ``Environment=`` lines (quoted words, as systemd splits them)."""
    env = {}
    for value in _values(service["Service"], "Environment"):
        for word in shlex.split(value):
            name, sep, setting = word.partition("=")
            assert sep and name, f"Environment= word {word!r} is not VAR=value"
            env[name] = setting
    return env


def _env_file(path: Path) -> dict[str, str]:
    """An ``EnvironmentFile=``: ``VAR=value`` lines, comments, optional quotes."""
    env = {}
    for line in path.read_text().splitlines():
        line = line.strip()
        if not line or line[0] in "#;":
            continue
        name, sep, value = line.partition("=")
        assert sep and re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name), f"{path.name}: bad line {line!r}"
        value = value.strip()
        env[name] = shlex.split(value)[0] if value and value[0] in "'\"" else value
    return env


def _expand(command: str, env: dict[str, str]) -> list[str]:
    """``ExecStart=`` as systemd runs it: a word ``$VAR`` becomes the value split at whitespace (zero
    or more words), ``${VAR}`` inside a word is replaced by the value as it is."""
    argv = []
    for word in shlex.split(command):
        whole = re.fullmatch(r"\$([A-Za-z_][A-Za-z0-9_]*)", word)
        if whole:
            argv.extend(env[whole.group(1)].split())
        else:
            argv.append(re.sub(r"\$\{([A-Za-z_][A-Za-z0-9_]*)\}", lambda m: env[m.group(1)], word))
    return argv


def _service_env(**overrides: str) -> dict[str, str]:
    """What the service's process sees: ``Environment=``, overridden by the environment file."""
    return {**_unit_environment(_unit(SERVICE)), **_env_file(ENV_EXAMPLE), **overrides}


def test_service_runs_reprocess_on_out():
    service = _unit(SERVICE)["Service"]
    assert _single(service, "Type") == "oneshot"
    assert _single(service, "EnvironmentFile").endswith("/tirepipe/tirepipe.env")
    command = _single(service, "ExecStart")
    assert command.split()[0].startswith("/"), "systemd needs an absolute executable path"
    argv = _expand(command, _service_env(TIREPIPE_OUT="/srv/some out", TIREPIPE_BIN="/opt/x/tirepipe"))
    assert "/opt/x/tirepipe" in argv
    at = argv.index("reprocess")
    assert argv[at - 1] == "/opt/x/tirepipe" and argv[at + 1] == "/srv/some out"
    unit_env = _unit_environment(_unit(SERVICE))
    assert unit_env["MPLBACKEND"] == "Agg"
    assert unit_env["RERUN_TELEMETRY_ENABLED"] == "false"
    assert unit_env["CI"] == "1"
    assert _single(service, "Nice") == "10" and _single(service, "IOSchedulingClass") == "idle"


def test_env_example_defines_every_variable_of_the_service():
    text = "\n".join(value for pairs in _unit(SERVICE).values() for _, value in pairs)
    used = {a or b for a, b in VARIABLE.findall(text)}
    assert {"TIREPIPE_OUT", "TIREPIPE_BIN", "TIREPIPE_WORKERS", "TIREPIPE_SCHEDULER"} <= used
    defined = set(_unit_environment(_unit(SERVICE))) | set(_env_file(ENV_EXAMPLE))
    assert used <= defined, f"used but never set: {sorted(used - defined)}"
    unused = set(_env_file(ENV_EXAMPLE)) - used
    assert not unused, f"set in {ENV_EXAMPLE.name} but not used by the service: {sorted(unused)}"
    example = _env_file(ENV_EXAMPLE)
    assert example["TIREPIPE_BIN"].startswith("/") and example["TIREPIPE_OUT"].startswith("/")


def test_timer_starts_the_service_nightly():
    timer = _unit(TIMER)
    section = timer["Timer"]
    assert re.fullmatch(r"\*-\*-\* \d\d:\d\d(:\d\d)?", _single(section, "OnCalendar"))
    assert _single(section, "Persistent") == "true"
    assert _values(section, "RandomizedDelaySec")
    unit = _values(section, "Unit") or [TIMER.with_suffix(".service").name]
    assert unit == [SERVICE.name]
    assert _single(timer["Install"], "WantedBy") == "timers.target"


def test_service_command_runs_and_respects_the_lock(tmp_path):
    logs, out = tmp_path / "logs", tmp_path / "out"
    logs.mkdir()
    assert TIREPIPE.is_file(), f"no tirepipe command next to {sys.executable}"
    assert main(["run", str(logs), "--out", str(out), "--workers", "1"]) == 0
    unit_env = _service_env(TIREPIPE_BIN=str(TIREPIPE), TIREPIPE_OUT=str(out), TIREPIPE_WORKERS="1")
    argv = _expand(_single(_unit(SERVICE)["Service"], "ExecStart"), unit_env)
    env = {**os.environ, **unit_env}
    done = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert f"reprocess of {out}" in done.stdout
    with out_lock(out, "test holder"):
        locked = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=60)
    assert locked.returncode == 1
    assert f"is locked by pid {os.getpid()}" in locked.stderr and "test holder" in locked.stderr


def _verify(folder: Path, *units: Path) -> subprocess.CompletedProcess:
    command = ["systemd-analyze", "verify", "--man=no", "--generators=no", *map(str, units)]
    done = subprocess.run(command, cwd=folder, capture_output=True, text=True, timeout=30)
    if "Failed to initialize manager" in done.stderr:
        pytest.skip(f"systemd-analyze cannot run here: {done.stderr.strip()}")
    return done


def _unit_warnings(done: subprocess.CompletedProcess) -> list[str]:
    return [line for line in done.stderr.splitlines() if "tirepipe-reprocess" in line]


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze is not installed")
def test_systemd_analyze_verify(tmp_path):
    env_file = tmp_path / "tirepipe.env"
    text = ENV_EXAMPLE.read_text()
    text = re.sub(r"(?m)^TIREPIPE_BIN=.*$", f"TIREPIPE_BIN={TIREPIPE}", text)
    env_file.write_text(re.sub(r"(?m)^TIREPIPE_OUT=.*$", f"TIREPIPE_OUT={tmp_path / 'out'}", text))
    service_text = SERVICE.read_text()
    assert "EnvironmentFile=%E/tirepipe/tirepipe.env" in service_text
    service = tmp_path / SERVICE.name
    service.write_text(service_text.replace("%E/tirepipe/tirepipe.env", str(env_file)))
    timer = tmp_path / TIMER.name
    shutil.copyfile(TIMER, timer)
    done = _verify(tmp_path, service, timer)
    assert done.returncode == 0 and not _unit_warnings(done), done.stderr
    # the same check sees a mistake: an unknown key is only a warning, with exit code 0
    service.write_text(service.read_text().replace("\nNice=10\n", "\nNicee=10\n"))
    broken = _verify(tmp_path, service, timer)
    assert any("Nicee" in line for line in _unit_warnings(broken)), broken.stderr


def _cron_field(text: str, low: int, high: int) -> bool:
    """Whether ``text`` is a valid numeric crontab field within ``low..high``."""
    for part in text.split(","):
        match = re.fullmatch(r"(\*|(\d+)(?:-(\d+))?)(?:/(\d+))?", part)
        if not match or (match.group(4) is not None and int(match.group(4)) == 0):
            return False
        if match.group(2) is not None:
            first = int(match.group(2))
            last = int(match.group(3)) if match.group(3) is not None else first
            if not low <= first <= last <= high:
                return False
    return True


def test_crontab_line():
    lines = [ln.strip() for ln in CRONTAB.read_text().splitlines() if ln.strip()]
    jobs = [ln for ln in lines if not ln.startswith("#") and not re.match(r"^[A-Za-z_]\w*\s*=", ln)]
    assert len(jobs) == 1, jobs
    fields = jobs[0].split(None, 5)
    assert len(fields) == 6
    for field, (low, high) in zip(fields[:5], CRON_RANGES, strict=True):
        assert _cron_field(field, low, high), f"bad schedule field {field!r}"
    command = fields[5]
    assert "%" not in command, "cron turns % into a newline"
    words = shlex.split(command)
    at = next(i for i, w in enumerate(words) if Path(w).name == "tirepipe" and words[i + 1] == "reprocess")
    assert words[at + 2].startswith("/"), "the OUT folder"
    assert "flock" not in words, "tirepipe locks OUT itself"
    assert ">>" in words and words[-1] == "2>&1"
    assert {"MPLBACKEND=Agg", "RERUN_TELEMETRY_ENABLED=false", "CI=1"} <= set(words[:at])


def _make(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in {"MAKEFLAGS", "MFLAGS", "MAKELEVEL"}}
    for name in ("LOGS", "OUT", "RUN_OPTS", "REPROCESS_OPTS", "DEMO_LOGS", "DEMO_OUT"):
        env.pop(name, None)
    command = ["make", "--no-print-directory", "-f", str(ROOT / "Makefile"), *args]
    return subprocess.run(command, cwd=cwd, env=env, capture_output=True, text=True, timeout=30)


def _printed(*args: str) -> list[str]:
    done = _make("-n", *args)
    assert done.returncode == 0, done.stderr
    return [line.strip() for line in done.stdout.splitlines()]


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (("run", "LOGS=a", "OUT=b"), "tirepipe run a --out b"),
        (("run", "LOGS=a", "OUT=b", "RUN_OPTS=--workers 2"), "tirepipe run a --out b --workers 2"),
        (("ingest", "LOGS=a", "OUT=b"), "tirepipe run a --out b --until ingest"),
        (("features", "LOGS=a", "OUT=b"), "tirepipe run a --out b --until features"),
        (("report", "LOGS=a", "OUT=b"), "tirepipe run a --out b"),
        (("reprocess", "OUT=b", "REPROCESS_OPTS=--since 7d --all"), "tirepipe reprocess b --since 7d --all"),
        (("status", "OUT=b"), "tirepipe status b"),
    ],
)
def test_make_pipeline_targets(args, expected):
    commands = [line for line in _printed(*args) if "bin/tirepipe " in line]
    assert len(commands) == 1, commands
    assert commands[0].endswith(expected), commands


def test_make_demo_runs_the_whole_pipeline():
    commands = [ln for ln in _printed("demo", "DEMO_LOGS=l", "DEMO_OUT=o") if "bin/tirepipe " in ln]
    assert [c.split("bin/", 1)[1] for c in commands] == [
        "tirepipe generate --campaign demo --seed 1 l",
        "tirepipe run l --out o",
        "tirepipe validate o l",
    ]
    printed = "\n".join(_printed("demo", "DEMO_LOGS=l", "DEMO_OUT=o"))
    assert "report: o/reports/index.html" in printed and "recordings: o/recordings/*.rrd" in printed


def test_phony_lists_every_target():
    text = (ROOT / "Makefile").read_text()
    phony = set(re.search(r"(?m)^\.PHONY:(.*)$", text).group(1).split())
    targets = set(re.findall(r"(?m)^([a-z][a-z_-]*):", text))
    assert targets >= {"setup", "demo", "test", "bench", "lint", "run", "ingest", "features", "report"}
    assert targets >= {"reprocess", "status", "clean"}
    assert phony == targets


def test_make_clean_refuses_what_is_not_an_out_folder(tmp_path):
    (tmp_path / "keep.txt").write_text("x")
    default_out = tmp_path / "demo" / "out"  # the Makefile's default OUT, relative to the folder
    default_out.mkdir(parents=True)
    (default_out / "manifest.sqlite").write_text("")
    logs = tmp_path / "logs"
    logs.mkdir()
    (logs / "daq.tdms").write_text("data")
    (logs / "campaign.toml").write_text("[vehicle]\n")  # a log folder has one too: not a mark of OUT
    for out, why in (("", "OUT is empty"), (".", "refusing to remove"), ("logs", "not a tirepipe OUT")):
        done = _make("clean", f"OUT={out}", cwd=tmp_path)
        assert done.returncode != 0, (out, done.stdout)
        assert f"make clean: {why}" in done.stderr or why in done.stderr, done.stderr
    assert (tmp_path / "keep.txt").read_text() == "x"
    assert (default_out / "manifest.sqlite").is_file() and (logs / "daq.tdms").is_file()


def test_make_clean_removes_an_out_folder(tmp_path):
    out = tmp_path / "out"
    (out / "ingested" / "run=a").mkdir(parents=True)
    (out / "sources.json").write_text("{}")
    sibling = tmp_path / "other.txt"
    sibling.write_text("x")
    done = _make("clean", f"OUT={out}", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert not out.exists() and sibling.is_file()


@pytest.mark.skipif(shutil.which("flock") is None, reason="make clean checks the lock with flock(1)")
def test_make_clean_refuses_a_locked_out(tmp_path):
    out = tmp_path / "out"
    (out / "ingested").mkdir(parents=True)
    with out_lock(out, "test holder"):
        done = _make("clean", f"OUT={out}", cwd=tmp_path)
    assert done.returncode != 0 and "holds its lock" in done.stderr
    assert (out / "ingested").is_dir()
