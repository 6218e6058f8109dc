"""Everything the reports need, as plain tables: features joined with their targets.

A target is what a feature is regressed against: the reference forces of the campaign where
there are any (the ground truth of a generated campaign, like the CarSim forces of seed 001), and
the logged vehicle signals (IMU accelerations, speed, steering) at each revolution's centre.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.dataset as ds
import pyarrow.parquet as pq

from pipeline.config import load_config
from pipeline.ingest_stage import SOURCES_FILE
from pipeline.roles_io import load_roles
from reports.inputs import ReportInputs

VEHICLE_ROLES = {
    "vehicle.ax": "ax_m_s2",
    "vehicle.ay": "ay_m_s2",
    "vehicle.speed": "vehicle_speed_m_s",
    "vehicle.steer_angle": "steer_rad",
    "vehicle.yaw_rate": "yaw_rate_rad_s",
}
TRUTH_COLUMNS = {
    "fz_n": "fz_n",
    "fx_n": "fx_n",
    "fy_n": "fy_n",
    "contact_length_m": "true_contact_length_m",
    "slip_angle_deg": "slip_angle_deg",
}


def _table(out: Path, name: str, runs: Sequence[str] | None = None) -> pd.DataFrame:
    root = out / "features" / name
    if not root.is_dir() or not any(root.glob("run=*")):
        return pd.DataFrame()
    dataset = ds.dataset(root, format="parquet", partitioning=ds.partitioning(flavor="hive"))
    wanted = None if runs is None else ds.field("run").isin(list(runs))
    frame = dataset.to_table(filter=wanted).to_pandas()
    for column in ("run", "wheel"):
        frame[column] = frame[column].astype(str)
    return frame


def _logdir(out: Path) -> Path | None:
    path = out / SOURCES_FILE
    if not path.is_file():
        return None
    logdir = Path(json.loads(path.read_text())["logdir"])
    return logdir if logdir.is_dir() else None


def match_revolutions(
    starts_ns: np.ndarray, periods_ns: np.ndarray, truth_starts_ns: np.ndarray
) -> np.ndarray:
    """For each revolution, the index of the reference revolution starting nearest to it (within a
    quarter revolution), or -1."""
    if len(truth_starts_ns) == 0:
        return np.full(len(starts_ns), -1)
    order = np.argsort(truth_starts_ns)
    sorted_starts = truth_starts_ns[order]
    pos = np.clip(np.searchsorted(sorted_starts, starts_ns), 1, max(len(sorted_starts) - 1, 1))
    left = sorted_starts[pos - 1]
    right = sorted_starts[np.minimum(pos, len(sorted_starts) - 1)]
    nearest = np.where(np.abs(starts_ns - left) <= np.abs(starts_ns - right), pos - 1, pos)
    nearest = np.minimum(nearest, len(sorted_starts) - 1)
    close = np.abs(sorted_starts[nearest] - starts_ns) < 0.25 * periods_ns
    return np.where(close, order[nearest], -1)


def truth_time_shift_ns(features: pq.ParquetFile, logdir: Path, run: str) -> int:
    """What to subtract from the truth's times to put them on the features' clock: 0 on the Unix
    clock; the run's first DAQ sample when the features count from it (``time_reference`` relative)."""
    meta = features.schema_arrow.metadata or {}
    if meta.get(b"time_reference") != b"relative":
        return 0
    signals = pq.read_table(logdir / run / "truth" / "signals.parquet", columns=["time_ns"])
    return int(signals.column(0)[0].as_py())


def _truth_targets(revs: pd.DataFrame, out: Path, logdir: Path | None) -> tuple[pd.DataFrame, bool]:
    for column in TRUTH_COLUMNS.values():
        revs[column] = np.nan
    if logdir is None:
        return revs, False
    found = False
    for (run, wheel), group in revs.groupby(["run", "wheel"]):
        truth_path = logdir / run / "truth" / "revolutions.parquet"
        if not truth_path.is_file():
            continue
        truth = pq.read_table(truth_path).to_pandas()
        truth = truth[truth.wheel == wheel]
        features = out / "features" / "revolutions" / f"run={run}" / f"wheel={wheel}" / "part-0.parquet"
        shift = truth_time_shift_ns(pq.ParquetFile(features), logdir, run) if features.is_file() else 0
        index = match_revolutions(
            group.t_start_ns.to_numpy(),
            (group.t_end_ns - group.t_start_ns).to_numpy(),
            truth.t_start_ns.to_numpy() - shift,
        )
        ok = index >= 0
        for source, target in TRUTH_COLUMNS.items():
            values = np.full(len(group), np.nan)
            values[ok] = truth[source].to_numpy()[index[ok]]
            revs.loc[group.index, target] = values
        found = found or bool(ok.any())
    return revs, found


def _vehicle_targets(revs: pd.DataFrame, out: Path) -> pd.DataFrame:
    for column in VEHICLE_ROLES.values():
        revs[column] = np.nan
    for run, group in revs.groupby("run"):
        roles = load_roles(out / "ingested" / f"run={run}", list(VEHICLE_ROLES))
        centre = ((group.t_start_ns + group.t_end_ns) / 2).to_numpy(dtype=np.float64)
        for role, column in VEHICLE_ROLES.items():
            series = roles.get(role)
            if series is not None and len(series.values) > 1:
                revs.loc[group.index, column] = np.interp(
                    centre, series.time_ns.astype(np.float64), series.values
                )
    return revs


def load_report_inputs(out: Path, runs: Sequence[str] | None = None) -> ReportInputs:
    """The features of ``out`` joined with their targets, plus the run conditions and the feature
    families of each run (``OUT/features/families/``; empty tables where the features stage wrote none).

    ``runs``: only these runs' features (a run's page and recording need nothing else); the
    conditions of every configured run are kept.
    """
    config = load_config(out / "campaign.toml", required=False)
    revs = _table(out, "revolutions", runs)
    conditions = pd.DataFrame(
        [
            {
                "run": r.run_id,
                "maneuver": r.maneuver,
                "speed_m_s": r.speed_m_s,
                **{f"pressure_kpa_{w}": p for w, p in r.pressure_kpa.items()},
            }
            for r in config.runs.values()
        ]
    )
    reference = "none"
    if not revs.empty:
        revs["t_centre_ns"] = (revs.t_start_ns + revs.t_end_ns) // 2
        revs, has_truth = _truth_targets(revs, out, _logdir(out))
        revs = _vehicle_targets(revs, out)
        reference = "ground truth of the generated campaign" if has_truth else "logged vehicle signals"
        maneuver = {r.run_id: r.maneuver for r in config.runs.values()}
        revs["maneuver"] = revs.run.map(maneuver).fillna("")
        revs["pressure_kpa"] = [
            config.run(run).pressure_kpa.get(wheel, np.nan)
            for run, wheel in zip(revs.run, revs.wheel, strict=True)
        ]
    return ReportInputs(
        revs,
        _table(out, "modes", runs),
        _table(out, "quality", runs),
        conditions,
        config,
        reference,
        _table(out, "families", runs),
    )
