"""The vibration family: per wheel, the torsional mode of the tire in the ABS toothed wheel's speed
(seed 002 §4) and the corner's unsprung resonance in the hub acceleration (seed 000 §2.2).

Needs ``<wheel>.tooth_count`` (one sample per tooth edge, option ``teeth``) or ``<wheel>.acc_hub``.
Tables: ``vibration_modes`` (the mode frequency over time per method: ``fft``, ``ar2_rls``,
``kalman``), ``tooth_offsets`` (per tooth at the end of the run: the relative error of its interval
``offset``, the angle error of its edge ``edge_offset_rad`` and the once-per-revolution ratio),
``speed_spectrum`` (the wheel speed's PSD before and after the tooth calibration),
``corner_psd`` (per window: the hub PSD peak, its frequency and its loss against the calibration) and
``vibration_alarms`` (``event``: ``deflation`` / ``imbalance``, ``detected_ns``, ``estimate``,
``method``: ``fft``, ``ar2_rls``, ``kalman``, ``quarter_car``, ``tooth_pattern``), which the report adds
to ``reports/tpms.parquet``. The first ``calibration_s`` of the run learn the nominal values (the tires
are right then); decisions hold ``hold_s``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyarrow as pa
from scipy import signal

from features.family import Family, FamilyContext, RoleData, RoleSeries, RolesMissing, to_arrow
from features.vibration import corner, modes, teeth
from features.vibration.params import VibrationParams
from features.wheel_speed.decision import onsets
from features.wheel_speed.grid import Grid, step_means

ALARM_UNITS = {"detected_ns": "ns", "estimate": "1"}
ALARM_COLUMNS = ("event", "detected_ns", "estimate", "method", "surface")  # the wheel is the partition


@dataclass(frozen=True)
class Alarm:
    event: str
    time_ns: int
    estimate: float
    method: str


def speed_spectra(
    edges: np.ndarray, count: int, calibration: teeth.ToothCalibration, params: VibrationParams
) -> dict[str, np.ndarray]:
    """The Welch PSD ((rad/s)^2/Hz, 4 s segments) of the wheel speed after the calibration time, with the
    nominal tooth pitch (``raw_psd``: the tooth errors' harmonics) and with the calibrated teeth
    (``compensated_psd``: the torsional mode stands out), seed 002 figs. 4-5."""
    fs = params.grid_rate_hz
    out = {}
    for name, (middle, omega) in (
        ("raw_psd", teeth.raw_speed(edges, count)),
        ("compensated_psd", teeth.compensated_speed(edges, count, calibration)),
    ):
        grid_t, speed = teeth.uniform_speed(middle, omega, fs)
        late = speed[grid_t >= grid_t[0] + params.calibration_s * 1e9]
        if len(late) < 8 * fs:
            late = speed
        f, pxx = signal.welch(late - np.mean(late), fs=fs, nperseg=int(4 * fs), detrend="linear")
        out["freq_hz"], out[name] = f, pxx
    return out


def _tracks(
    series: RoleSeries, params: VibrationParams
) -> tuple[dict[str, modes.ModeTrack], teeth.ToothCalibration]:
    count = int(series.options.get("teeth", 0))
    if count <= 0:
        raise RolesMissing(f"{series.role}: the toothed wheel's teeth are not configured")
    edges = np.asarray(series.time_ns, dtype=np.int64)
    if len(edges) < 10 * count:
        raise RolesMissing(f"{series.role}: fewer than ten revolutions of tooth edges")
    # the calibration numbers the teeth by counting edges: an edge out of order or a gap in the count
    # (a logger that dropped edges) would shift every tooth after it, so such a record is refused
    backwards = int(np.sum(np.diff(edges) <= 0))
    if backwards:
        raise RolesMissing(f"{series.role}: {backwards} tooth edges are not later than the one before")
    gaps = int(np.sum(np.diff(np.asarray(series.values, dtype=np.float64)) != 1.0))
    if gaps:
        raise RolesMissing(f"{series.role}: the edge count does not step by one at {gaps} edges (edges lost)")
    calibration = teeth.calibrate(edges, count, params.tooth_memory_revs)
    middle, omega = teeth.compensated_speed(edges, count, calibration)
    fs = params.grid_rate_hz
    grid_t, speed = teeth.uniform_speed(middle, omega, fs)
    band = (params.band_low_hz, params.band_high_hz)
    passed = modes.band_pass(speed, fs, band)
    tracks = {
        "fft": modes.fft_mode(grid_t, speed, fs, params.fft_batch_s, band),
        "ar2_rls": modes.ar2_rls(grid_t, passed, fs, params.rls_memory_s),
        "kalman": modes.ar2_kalman(grid_t, passed, fs, params.kalman_rate_hz, params.kalman_q, band),
    }
    return tracks, calibration


def _resampled(track: modes.ModeTrack, rate_hz: float, smooth_s: float) -> modes.ModeTrack:
    """A per-sample track as step means at ``rate_hz``, then a moving mean over ``smooth_s``."""
    ok = np.isfinite(track.freq_hz)
    step_ns = round(1e9 / rate_hz)
    t = track.time_ns[ok]
    grid = Grid(np.arange(int(t[0]), int(t[-1]) - step_ns + 1, step_ns, dtype=np.int64), 1.0 / rate_hz)
    freq = step_means(grid, t, track.freq_hz[ok])
    width = max(1, round(smooth_s * rate_hz))
    smooth = np.convolve(freq, np.ones(width) / width, mode="full")[: len(freq)]
    smooth[: width - 1] = np.nan
    return modes.ModeTrack(grid.centre_ns, smooth, np.full(len(freq), np.nan))


def _deflations(track: modes.ModeTrack, warn_hz: float, method: str, params: VibrationParams) -> list[Alarm]:
    """A deflation where the frequency stays ``warn_hz`` below the calibration's median for ``hold_s``;
    the estimate is the loss the drop means (``mode_drop_per_loss``)."""
    start = track.time_ns[0]
    calibrating = track.time_ns < start + params.calibration_s * 1e9
    nominal = float(np.nanmedian(track.freq_hz[calibrating])) if np.any(calibrating) else np.nan
    if not np.isfinite(nominal):
        return []
    drop = nominal - track.freq_hz
    steps = max(1, round(params.hold_s / max(np.median(np.diff(track.time_ns)) / 1e9, 1e-3)))
    first = int(np.searchsorted(track.time_ns, start + params.calibration_s * 1e9))
    found = onsets(drop, warn_hz, 0.5 * warn_hz, np.isfinite(drop), steps, first)
    return [
        Alarm(
            "deflation",
            int(track.time_ns[o.index]),
            float(drop[o.index] / nominal / params.mode_drop_per_loss),
            method,
        )
        for o in found
    ]


def _imbalance(calibration: teeth.ToothCalibration, params: VibrationParams) -> list[Alarm]:
    """An imbalance where the tooth offsets' first harmonic moves ``imbalance_change`` (relative
    angle, 1) away from its value at the end of the calibration and stays for ``hold_s``: the
    manufacturing errors are fixed, so a change of the once-per-revolution pattern is a new unbalance
    (a lost balance weight) or run-out (seed 002 §4). The estimate is the change's amplitude (1)."""
    if len(calibration.offsets) == 0:
        return []
    t_s = (calibration.time_ns - calibration.time_ns[0]) / 1e9
    reference = (t_s >= 0.5 * params.calibration_s) & (t_s < params.calibration_s)
    if not np.any(reference):
        return []
    harmonic = teeth.first_harmonic(calibration.offsets)
    change = np.abs(harmonic - harmonic[reference].mean())
    steps = max(1, int(np.searchsorted(t_s, t_s[0] + params.hold_s)))
    first = int(np.flatnonzero(reference)[-1]) + 1
    found = onsets(
        change,
        params.imbalance_change,
        0.5 * params.imbalance_change,
        np.ones(len(change), bool),
        steps,
        first,
    )
    return [
        Alarm("imbalance", int(calibration.time_ns[o.index]), float(change[o.index]), "tooth_pattern")
        for o in found
    ]


def _alarm_table(alarms: list[Alarm]) -> pa.Table:
    columns = {
        "event": np.array([a.event for a in alarms], dtype=object),
        "detected_ns": np.array([a.time_ns for a in alarms], dtype=np.int64),
        "estimate": np.array([a.estimate for a in alarms], dtype=np.float64),
        "method": np.array([a.method for a in alarms], dtype=object),
        "surface": np.array([""] * len(alarms), dtype=object),
    }
    schema = pa.schema(
        [
            pa.field(
                name,
                pa.int64() if name == "detected_ns" else pa.float64() if name == "estimate" else pa.string(),
                metadata={"unit": ALARM_UNITS.get(name, "")},
            )
            for name in ALARM_COLUMNS
        ]
    )
    return pa.Table.from_pydict(columns, schema=schema)


def compute(data: RoleData, wheel: str, context: FamilyContext) -> dict[str, pa.Table]:
    """The vibration tables of one wheel."""
    params = VibrationParams.from_config(context.family_params.get("vibration", {}))
    series = data.load([f"{wheel}.tooth_count", f"{wheel}.acc_hub"])
    alarms: list[Alarm] = []
    tables: dict[str, pa.Table] = {}
    rows: dict[str, list] = {"time_ns": [], "method": [], "freq_hz": [], "power_db": []}
    offsets = {
        "tooth": np.zeros(0, dtype=np.int64),
        "offset": np.zeros(0),
        "first_harmonic_ratio": np.zeros(0),
    }
    spectra = {"freq_hz": np.zeros(0), "raw_psd": np.zeros(0), "compensated_psd": np.zeros(0)}
    tooth = series.get(f"{wheel}.tooth_count")
    if tooth is not None:
        tracks, calibration = _tracks(tooth, params)
        warn = {"fft": params.fft_warn_hz, "ar2_rls": params.rls_warn_hz, "kalman": params.kalman_warn_hz}
        for method, track in tracks.items():
            shown = (
                track if method == "fft" else _resampled(track, params.output_rate_hz, params.track_smooth_s)
            )
            alarms += _deflations(shown, warn[method], method, params)
            rows["time_ns"].append(shown.time_ns)
            rows["method"].append(np.array([method] * len(shown.time_ns), dtype=object))
            rows["freq_hz"].append(shown.freq_hz)
            rows["power_db"].append(shown.power)
        alarms += _imbalance(calibration, params)
        edges = np.asarray(tooth.time_ns, dtype=np.int64)
        spectra = speed_spectra(edges, int(tooth.options["teeth"]), calibration, params)
        final = calibration.final
        offsets = {
            "tooth": np.arange(len(final), dtype=np.int64),
            "offset": final,
            "edge_offset_rad": teeth.edge_offsets_rad(final) if len(final) else np.zeros(0),
            "first_harmonic_ratio": np.full(
                len(final), teeth.first_harmonic_ratio(final)[0] if len(final) else np.nan
            ),
        }
    hub = series.get(f"{wheel}.acc_hub")
    psd = {
        "time_ns": np.zeros(0, dtype=np.int64),
        "peak_hz": np.zeros(0),
        "peak": np.zeros(0),
        "peak_loss": np.zeros(0),
    }
    if hub is not None and hub.sample_rate_hz > 0:
        peaks = corner.psd_peaks(hub.time_ns, hub.values, hub.sample_rate_hz, params.psd_window_s)
        if len(peaks.time_ns):
            loss = corner.peak_loss(peaks, int(hub.time_ns[0] + params.calibration_s * 1e9))
            psd = {"time_ns": peaks.time_ns, "peak_hz": peaks.freq_hz, "peak": peaks.peak, "peak_loss": loss}
            first = int(np.searchsorted(peaks.time_ns, hub.time_ns[0] + params.calibration_s * 1e9))
            for o in onsets(
                loss, params.psd_loss_warn, 0.5 * params.psd_loss_warn, np.isfinite(loss), 2, first
            ):
                alarms.append(
                    Alarm("deflation", int(peaks.time_ns[o.index]), float(loss[o.index]), "quarter_car")
                )
    if tooth is None and hub is None:
        raise RolesMissing(f"{data.run_id}: wheel {wheel} has neither tooth edges nor a hub accelerometer")
    cat = {k: np.concatenate(v) if v else np.zeros(0) for k, v in rows.items()}
    cat["time_ns"] = cat["time_ns"].astype(np.int64)
    cat["method"] = cat["method"].astype(object)
    tables["vibration_modes"] = to_arrow(
        cat, {"time_ns": "ns", "method": "", "freq_hz": "Hz", "power_db": "dB"}
    )
    tables["tooth_offsets"] = to_arrow(
        offsets, {"tooth": "1", "offset": "1", "edge_offset_rad": "rad", "first_harmonic_ratio": "1"}
    )
    psd_unit = "(rad/s)^2/Hz"
    tables["speed_spectrum"] = to_arrow(
        spectra, {"freq_hz": "Hz", "raw_psd": psd_unit, "compensated_psd": psd_unit}
    )
    tables["corner_psd"] = to_arrow(
        psd, {"time_ns": "ns", "peak_hz": "Hz", "peak": "(m/s^2)^2/Hz", "peak_loss": "1"}
    )
    alarms.sort(key=lambda a: (a.time_ns, a.method))
    tables["vibration_alarms"] = _alarm_table(alarms)
    clock = {b"time_reference": b"relative" if (tooth or hub).relative_time else b"unix"}
    return {name: table.replace_schema_metadata(clock) for name, table in tables.items()}


def summary(tables: dict[str, pa.Table]) -> str:
    """``3 mode methods, 48 teeth calibrated, 18 PSD windows, 2 alarms (deflation: ar2_rls, kalman)``."""
    alarms = tables["vibration_alarms"]
    methods = sorted(set(tables["vibration_modes"].column("method").to_pylist()))
    parts = []
    if methods:
        parts.append(f"modes by {', '.join(methods)}, {tables['tooth_offsets'].num_rows} teeth calibrated")
    if tables["corner_psd"].num_rows:
        parts.append(f"{tables['corner_psd'].num_rows} hub PSD windows")
    events = list(zip(alarms.column("event").to_pylist(), alarms.column("method").to_pylist(), strict=True))
    listed = "; ".join(
        f"{event}: {', '.join(m for e, m in events if e == event)}"
        for event in dict.fromkeys(e for e, _ in events)
    )
    parts.append(f"{len(events)} alarm{'s' if len(events) != 1 else ''}" + (f" ({listed})" if listed else ""))
    return ", ".join(parts)


FAMILY = Family(
    name="vibration",
    scope="wheel",
    needs=(("{wheel}.tooth_count", "{wheel}.acc_hub"),),
    tables=("vibration_modes", "tooth_offsets", "speed_spectrum", "corner_psd", "vibration_alarms"),
    compute=compute,
    summary=summary,
    description="ABS tooth edges and hub accelerations: torsional mode, tooth calibration, imbalance, "
    "quarter-car PSD (seeds 002 §4, 000 §2.2)",
)
