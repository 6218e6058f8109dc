"""Raw-format writers: turn a :class:`~datasets.model.SimulatedRun` into the files of a test car.

Files written into the run directory (names fixed, see the ``*_FILE_NAMES`` tables):

- DAQ: ``daq.tdms`` (TDMS), ``daq.mf4`` (MDF 4.10) or ``daq.csv``, after ``run.formats.daq``; none for
  a run without in-tire sensors (``run.formats.daq`` = ``none``, ``run.daq`` None);
- CAN: ``vehicle.dbc`` always, plus ``can.blf`` or ``can.asc`` (``run.formats.can``);
- IMU / GPS: ``nav.mcap`` (ROS 2 messages) or ``nav.bag`` (ROS 1), after ``run.formats.nav``.

Every file is written under a temporary name and moved into place when complete; a failing writer
raises :class:`~datasets.errors.WriterError`.
"""

from __future__ import annotations

from pathlib import Path

from datasets.errors import WriterError
from datasets.model import NO_DAQ, SimulatedRun
from datasets.writers.can_bus import CAN_FILE_NAMES, DBC_FILE_NAME, VEHICLE_DBC, vehicle_dbc, write_can
from datasets.writers.daq import DAQ_FILE_NAMES, write_daq
from datasets.writers.nav import NAV_FILE_NAMES, write_nav

__all__ = [
    "CAN_FILE_NAMES",
    "DAQ_FILE_NAMES",
    "DBC_FILE_NAME",
    "NAV_FILE_NAMES",
    "VEHICLE_DBC",
    "check_formats",
    "vehicle_dbc",
    "write_raw_files",
]


def check_formats(run: SimulatedRun, run_dir: Path) -> None:
    """Raise :class:`WriterError` (before anything is written) if a format of the run is unknown, or
    if the DAQ format and the presence of a DAQ recording disagree."""
    if (run.formats.daq == NO_DAQ) != (run.daq is None):
        has = "no" if run.daq is None else "a"
        raise WriterError(run_dir, f"DAQ format {run.formats.daq!r} for a run with {has} DAQ recording")
    for kind, fmt, known in (
        ("DAQ", run.formats.daq, {**DAQ_FILE_NAMES, NO_DAQ: ""}),
        ("CAN", run.formats.can, CAN_FILE_NAMES),
        ("nav", run.formats.nav, NAV_FILE_NAMES),
    ):
        if fmt not in known:
            raise WriterError(run_dir, f"unknown {kind} format {fmt!r} (expected one of {sorted(known)})")


def write_raw_files(run: SimulatedRun, run_dir: Path) -> list[Path]:
    """Write every raw file of ``run`` into ``run_dir`` (created if missing); returns them sorted."""
    run_dir = Path(run_dir)
    check_formats(run, run_dir)
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise WriterError(run_dir, f"cannot create the run directory: {exc}") from exc
    daq = [] if run.daq is None else [write_daq(run, run_dir)]
    return sorted([*daq, *write_can(run, run_dir), write_nav(run, run_dir)])
