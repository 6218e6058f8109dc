"""``tirepipe validate OUT LOGDIR``: features of a generated campaign against its ground truth."""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import pairwise
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq

from pipeline.config import load_config
from pipeline.report_inputs import match_revolutions, truth_time_shift_ns

FX_THRESHOLD_N = 500.0
MIN_SPEED_M_S = 3.0


@dataclass
class WheelValidation:
    """Accuracy of one wheel of one run; times in DAQ samples, lengths in %."""

    run: str
    wheel: str
    sample_rate_hz: float
    true_revolutions: int
    found: int
    extra: int
    boundary_err_max: float
    edge_err_p95: float
    edge_within_one_sample: float  # share of matched revolutions with both edges within 1 sample
    length_median_abs_err_pct: float
    fx_sign_agreement: float  # nan where no |Fx| > 500 N
    fx_n: int
    r2_defl_a2: float
    r2_lat_mean_cp: float
    fy_span_n: float


@dataclass
class ModeSeparation:
    speed_m_s: float
    wheel: str
    by_pressure: dict[float, tuple[float, float]] = field(default_factory=dict)  # kPa -> (min, max) Hz

    @property
    def separated(self) -> bool:
        ranges = [self.by_pressure[p] for p in sorted(self.by_pressure)]
        return len(ranges) > 1 and all(a[1] < b[0] for a, b in pairwise(ranges))


def _r2(x: np.ndarray, y: np.ndarray) -> float:
    ok = np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 5 or np.ptp(x[ok]) == 0:
        return float("nan")
    return float(np.corrcoef(x[ok], y[ok])[0, 1] ** 2)


def validate_wheel(out: Path, logdir: Path, run: str, wheel: str) -> WheelValidation | None:
    feature_path = out / "features" / "revolutions" / f"run={run}" / f"wheel={wheel}" / "part-0.parquet"
    truth_path = logdir / run / "truth" / "revolutions.parquet"
    if not feature_path.is_file() or not truth_path.is_file():
        return None
    parquet = pq.ParquetFile(feature_path)
    shift = truth_time_shift_ns(parquet, logdir, run)
    feats = parquet.read().to_pandas()
    truth = pq.read_table(truth_path).to_pandas()
    truth = truth[truth.wheel == wheel].reset_index(drop=True)
    for column in ("t_start_ns", "t_end_ns", "t_lead_ns", "t_trail_ns"):
        truth[column] = truth[column] - shift
    quality = pq.read_table(out / "features" / "quality" / f"run={run}" / f"wheel={wheel}").to_pandas()
    fs = float(quality.sample_rate_hz.iloc[0])
    sample_ns = 1e9 / fs
    if len(truth) == 0 or len(feats) == 0:
        return WheelValidation(
            run, wheel, fs, len(truth), 0, len(feats), *([float("nan")] * 5), 0, *([float("nan")] * 3)
        )
    # each true revolution -> the feature revolution starting nearest to it (within a quarter turn)
    pick = match_revolutions(
        truth.t_start_ns.to_numpy(),
        (truth.t_end_ns - truth.t_start_ns).to_numpy(),
        feats.t_start_ns.to_numpy(),
    )
    matched = pick >= 0
    f = feats.iloc[pick[matched]].reset_index(drop=True)
    t = truth[matched].reset_index(drop=True)
    boundary = np.maximum(np.abs(f.t_start_ns - t.t_start_ns), np.abs(f.t_end_ns - t.t_end_ns)) / sample_ns
    edge = np.maximum(np.abs(f.t_lead_ns - t.t_lead_ns), np.abs(f.t_trail_ns - t.t_trail_ns)) / sample_ns
    rolling = (t.speed_m_s > MIN_SPEED_M_S).to_numpy() & f.valid.to_numpy()
    length_err = np.abs(f.contact_length_m / t.contact_length_m - 1.0)[rolling] * 100.0
    # a revolution whose radial sensor saturated has no peak difference (NaN): not a disagreement
    strong = (
        rolling & (np.abs(t.fx_n) > FX_THRESHOLD_N).to_numpy() & np.isfinite(f.radial_peak_diff).to_numpy()
    )
    agree = (np.sign(f.radial_peak_diff) == np.sign(t.fx_n))[strong]
    return WheelValidation(
        run=run,
        wheel=wheel,
        sample_rate_hz=fs,
        true_revolutions=len(truth),
        found=int(matched.sum()),
        extra=int(len(feats) - len(np.unique(pick[matched]))),
        boundary_err_max=float(np.nanmax(boundary)) if len(boundary) else float("nan"),
        edge_err_p95=float(np.nanpercentile(edge[rolling], 95)) if rolling.any() else float("nan"),
        edge_within_one_sample=float(np.mean(edge[rolling] <= 1.0)) if rolling.any() else float("nan"),
        length_median_abs_err_pct=float(np.median(length_err)) if len(length_err) else float("nan"),
        fx_sign_agreement=float(np.mean(agree)) if len(agree) else float("nan"),
        fx_n=int(strong.sum()),
        r2_defl_a2=_r2(f.defl_a2.to_numpy()[rolling], t.fy_n.to_numpy()[rolling]),
        r2_lat_mean_cp=_r2(f.lat_mean_cp.to_numpy()[rolling], t.fy_n.to_numpy()[rolling]),
        fy_span_n=float(np.ptp(t.fy_n[rolling])) if rolling.any() else float("nan"),
    )


def mode_separation(out: Path, logdir: Path) -> list[ModeSeparation]:
    """First-mode frequency ranges of straight runs at equal speed and different pressures."""
    config = load_config(logdir / "campaign.toml", required=False)
    groups: dict[tuple[float, str], ModeSeparation] = {}
    for run in config.runs.values():
        if run.maneuver != "straight" or run.speed_m_s is None:
            continue
        for folder in sorted((out / "features" / "modes" / f"run={run.run_id}").glob("wheel=*")):
            wheel = folder.name.split("=", 1)[1]
            table = pq.read_table(folder).to_pandas()
            first = table[table["mode"] == 1].freq_hz
            if first.empty or wheel not in run.pressure_kpa:
                continue
            key = (round(run.speed_m_s, 1), wheel)
            group = groups.setdefault(key, ModeSeparation(key[0], wheel))
            pressure = run.pressure_kpa[wheel]
            if pressure in group.by_pressure:  # two runs at one pressure: merge their ranges
                low, high = group.by_pressure[pressure]
                group.by_pressure[pressure] = (min(low, first.min()), max(high, first.max()))
            else:
                group.by_pressure[pressure] = (float(first.min()), float(first.max()))
    return [g for g in groups.values() if len(g.by_pressure) > 1]


def validate_campaign(out: Path, logdir: Path) -> tuple[pd.DataFrame, list[ModeSeparation]]:
    rows = []
    for run_dir in sorted(p for p in logdir.iterdir() if (p / "truth").is_dir()):
        for wheel in ("FL", "FR", "RL", "RR"):
            result = validate_wheel(out, logdir, run_dir.name, wheel)
            if result is not None:
                rows.append(result.__dict__)
    return pd.DataFrame(rows), mode_separation(out, logdir)
