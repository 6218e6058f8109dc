"""Validity of revolutions: every rejected revolution keeps its row and says why; and saturated
sensors, whose revolutions stay valid but lose the features that need the clipped part.

Saturation (:func:`saturated_revolutions`): an accelerometer whose own measuring range is below the
signal delivers a flat top at its range, well inside the DAQ's voltage range (so the DAQ-rail check
``clipped`` does not see it). The sensor's own noise is clipped with the signal, so the top is
flatter than the noise of the rest of the revolution allows. Per channel and revolution, with
sigma the revolution's robust noise (``1.4826 median(|diff x|) / sqrt(2)``):

* a *plateau* is a run of consecutive samples within ``PLATEAU_BAND_NOISE`` sigma of the
  revolution's extreme (the one of the larger magnitude: a symmetric range is reached there first),
  each within ``PLATEAU_STEP_NOISE`` sigma of the previous one; a revolution whose maximum and
  minimum are not more than ``PLATEAU_MIN_SPAN`` sigma apart (no peak: a dead or noise-only channel)
  has none;
* a revolution is saturated when its longest plateau has ``PLATEAU_MIN_SAMPLES`` samples, or
  ``CEILING_MIN_SAMPLES`` on a *ceiling*: at least ``CEILING_MIN_REVOLUTIONS`` revolutions of the
  slice, each with a plateau that long, whose extremes lie within ``PLATEAU_BAND_NOISE`` sigma of
  the highest of them (the range is one level for every revolution that reaches it). The ceiling
  finds the narrow peaks, clipped over two to five samples only (high speeds, low sample rates).

Why these numbers: the band (1 sigma) holds the mains hum the cable adds after the sensor (at most
+/-0.8 m/s^2 in the generated campaigns, where sigma is 2.3 m/s^2 at 5 kHz on the radial axis); on
a flat top the steps are that hum's slope and the ADC step (0.1-0.2 m/s^2), well below 0.25 sigma,
while a clean sample is that close to the previous one with a probability of about 0.14, so five
such steps in a row (six samples) hardly ever happen. Measured on 74 clean generated runs (the demo
campaign with seeds 3, 4 and 5, six runs of 6-60 s including a class C road, 20 braking runs at
1, 2 and 5 kHz; 32,121 revolution-axes): none flagged, the longest plateau 4 samples, at most 3
revolutions on a ceiling. On those 20 braking runs with the sensor range at 75-90 % of the edge
peaks (20-50 mph): at 5 kHz 440 of the 448 clipped revolutions found (the other 8 clipped on a
single sample), at 2 kHz 269 of 331 (the other 62 on a single sample), at 1 kHz 14 of 46 (an edge
peak spans one or two samples there and is mostly clipped on one); none flagged that was not
clipped.
"""

from __future__ import annotations

import numpy as np

REASONS = ("clipped", "missing_edges", "speed_too_low", "encoder_glitch", "implausible_contact")
PLATEAU_BAND_NOISE = 1.0  # plateau samples lie within this many noise sigmas of the extreme ...
PLATEAU_STEP_NOISE = 0.25  # ... each within this many sigmas of the previous sample
PLATEAU_MIN_SAMPLES = 6  # a plateau this long is a saturated revolution
PLATEAU_MIN_SPAN = 20.0  # maximum - minimum of a revolution, in sigmas, below which it has no peak
CEILING_MIN_REVOLUTIONS = 5  # revolutions whose extremes meet at one level make a ceiling ...
CEILING_MIN_SAMPLES = 2  # ... on which a plateau this long is a saturated revolution
SATURATION_AXES = ("radial", "circ", "lat")
# the revolution features that need the clipped part of each axis: left empty (NaN) where it saturates
SATURATION_BLANKS = {
    "radial": ("radial_peak_diff", "radial_peak_lead", "radial_peak_trail"),
    "circ": (),
    "lat": ("lat_mean_rev", "lat_rms_rev", "lat_mean_cp", "lat_rms_cp", "defl_a2", "defl_a1", "defl_a0"),
}


def window_abs_max(x: np.ndarray, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """max |x| over each revolution window, in x's units.

    Windows are taken as the contiguous partition [start_k, start_k+1) (the revolutions of a wheel
    follow each other), the last one as [start, end]; bounds are fractional sample indices.
    """
    n_rev = len(start)
    if n_rev == 0:
        return np.zeros(0)
    n = len(x)
    lo = np.clip(np.floor(start).astype(np.int64), 0, n - 1)
    lo = np.maximum.accumulate(lo)
    magnitude = np.abs(x)
    out = np.maximum.reduceat(magnitude, lo).astype(float)
    last_hi = int(np.clip(np.ceil(end[-1]) + 1, lo[-1] + 1, n))
    out[-1] = magnitude[lo[-1] : last_hi].max()
    return out


def rejection_reasons(
    *,
    clipped: np.ndarray,
    missing_edges: np.ndarray,
    speed_too_low: np.ndarray,
    encoder_glitch: np.ndarray,
    implausible_contact: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """(valid, reason) per revolution; ``reason`` lists every failed check, ``;``-separated."""
    flags = {
        "clipped": clipped,
        "missing_edges": missing_edges,
        "speed_too_low": speed_too_low,
        "encoder_glitch": encoder_glitch,
        "implausible_contact": implausible_contact,
    }
    n = len(clipped)
    reason = np.full(n, "", dtype=object)
    for name in REASONS:
        mask = np.asarray(flags[name], dtype=bool)
        reason[mask] = np.where(reason[mask] == "", name, reason[mask] + ";" + name)
    valid = reason == ""
    return valid, reason.astype(str)


def _revolution_of_samples(n: int, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Index of the revolution each of ``n`` samples belongs to, -1 outside every revolution.

    Revolution k holds the integer samples in ``[ceil(start_k), ceil(end_k))`` (fractional
    sample indices, sorted, not overlapping).
    """
    if len(start) == 0:
        return np.full(n, -1, dtype=np.int64)
    s_int = np.clip(np.ceil(start).astype(np.int64), 0, n)
    e_int = np.clip(np.ceil(end).astype(np.int64), 0, n)
    k = np.arange(n)
    rev = np.searchsorted(s_int, k, side="right") - 1
    inside = (rev >= 0) & (k < e_int[np.clip(rev, 0, None)])
    return np.where(inside, rev, -1)


def _grouped(ufunc: np.ufunc, values: np.ndarray, rev: np.ndarray, n_rev: int, fill: float) -> np.ndarray:
    """``ufunc.reduce`` of ``values`` per revolution (``rev`` non-decreasing where >= 0), ``fill``
    for a revolution without samples."""
    out = np.full(n_rev, fill, dtype=np.float64)
    keep = rev >= 0
    ids, vals = rev[keep], values[keep]
    if len(ids) == 0:
        return out
    first = np.flatnonzero(np.diff(ids, prepend=-1))
    out[ids[first]] = ufunc.reduceat(vals, first)
    return out


def _grouped_median(values: np.ndarray, rev: np.ndarray, n_rev: int) -> np.ndarray:
    """Median of ``values`` (>= 0 or NaN) per revolution (``rev`` non-decreasing where >= 0); NaN for a
    revolution without finite values. One sort of all values, each revolution's shifted above the
    previous one's."""
    keep = (rev >= 0) & np.isfinite(values)
    ids, vals = rev[keep], values[keep]
    if len(vals) == 0:
        return np.full(n_rev, np.nan)
    vals = vals[np.argsort(ids * (float(vals.max()) + 1.0) + vals)]
    counts = np.bincount(ids, minlength=n_rev)
    offsets = np.concatenate([[0], np.cumsum(counts)[:-1]])
    lo = np.clip(offsets + (counts - 1) // 2, 0, len(vals) - 1)
    hi = np.clip(offsets + counts // 2, 0, len(vals) - 1)
    return np.where(counts > 0, 0.5 * (vals[lo] + vals[hi]), np.nan)


def _noise_sigma(x: np.ndarray, rev: np.ndarray, n_rev: int) -> np.ndarray:
    pair_rev = np.where(rev[1:] == rev[:-1], rev[1:], -1)
    return 1.4826 * _grouped_median(np.abs(np.diff(x)), pair_rev, n_rev) / np.sqrt(2.0)


def noise_sigma(x: np.ndarray, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Robust noise sigma of ``x`` per revolution, in x's units: ``1.4826 median(|diff x|) / sqrt(2)``
    over the sample pairs inside the revolution (NaN for a revolution of fewer than two samples)."""
    x = np.asarray(x, dtype=np.float64)
    return _noise_sigma(x, _revolution_of_samples(len(x), start, end), len(start))


def _plateaus(x: np.ndarray, rev: np.ndarray, n_rev: int) -> dict[str, np.ndarray]:
    """Per revolution: ``longest`` plateau (samples), ``sign`` of the extreme it is sought at (+1
    the maximum, -1 the minimum, 0 no peak: module docstring), ``extreme`` (x at it times the sign,
    x's units) and the noise ``sigma`` (x's units). ``rev``: :func:`_revolution_of_samples`."""
    sigma = _noise_sigma(x, rev, n_rev)
    top = _grouped(np.maximum, x, rev, n_rev, np.nan)
    bottom = _grouped(np.minimum, x, rev, n_rev, np.nan)
    with np.errstate(invalid="ignore"):
        standing = (top - bottom) > PLATEAU_MIN_SPAN * sigma
    sign = np.where(standing, np.where(np.abs(top) >= np.abs(bottom), 1.0, -1.0), 0.0)
    extreme = np.where(sign > 0, top, -bottom)
    safe = np.clip(rev, 0, None)
    y = sign[safe] * x  # the extreme of each revolution as a maximum
    with np.errstate(invalid="ignore"):
        near = (rev >= 0) & (sign[safe] != 0) & (y >= extreme[safe] - PLATEAU_BAND_NOISE * sigma[safe])
        flat = np.abs(np.diff(y, prepend=np.nan)) <= PLATEAU_STEP_NOISE * sigma[safe]
    joined = near & np.concatenate([[False], near[:-1]]) & flat & (np.diff(rev, prepend=-2) == 0)
    k = np.arange(len(x))
    run_start = np.where(near & ~joined, k - 1, np.where(near, -1, k))
    length = np.where(near, k - np.maximum.accumulate(run_start), 0).astype(np.float64)
    longest = _grouped(np.maximum, length, rev, n_rev, 0.0).astype(np.int64)
    return {"longest": longest, "sign": sign, "extreme": np.where(sign != 0, extreme, np.nan), "sigma": sigma}


def _saturated(x: np.ndarray, rev: np.ndarray, n_rev: int) -> np.ndarray:
    """:func:`saturated_revolutions` of ``x`` with its samples' revolutions ``rev`` already found."""
    if n_rev == 0 or len(x) < 2:
        return np.zeros(n_rev, dtype=bool)
    p = _plateaus(x, rev, n_rev)
    saturated = p["longest"] >= PLATEAU_MIN_SAMPLES
    for side in (1.0, -1.0):
        candidates = (p["sign"] == side) & (p["longest"] >= CEILING_MIN_SAMPLES)
        if not candidates.any():
            continue
        ceiling = np.max(p["extreme"][candidates])
        on_it = candidates & (p["extreme"] >= ceiling - PLATEAU_BAND_NOISE * p["sigma"])
        if on_it.sum() >= CEILING_MIN_REVOLUTIONS:
            saturated |= on_it
    return saturated


def plateau_samples(x: np.ndarray, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """Longest plateau at the extreme of each revolution, samples (0: none; module docstring).

    ``x`` in any unit, shape (n,); ``start`` / ``end`` fractional sample indices of the
    revolutions (sorted, not overlapping).
    """
    x = np.asarray(x, dtype=np.float64)
    if len(start) == 0 or len(x) < 2:
        return np.zeros(len(start), dtype=np.int64)
    return _plateaus(x, _revolution_of_samples(len(x), start, end), len(start))["longest"]


def saturated_revolutions(x: np.ndarray, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """True where revolution k of ``x`` is saturated: a plateau of ``PLATEAU_MIN_SAMPLES``, or of
    ``CEILING_MIN_SAMPLES`` on a ceiling shared by ``CEILING_MIN_REVOLUTIONS`` revolutions (module
    docstring). ``x`` in any unit; ``start`` / ``end`` fractional sample indices."""
    x = np.asarray(x, dtype=np.float64)
    return _saturated(x, _revolution_of_samples(len(x), start, end), len(start))


def saturation_flags(
    signals: dict[str, np.ndarray], start: np.ndarray, end: np.ndarray
) -> dict[str, np.ndarray]:
    """Per axis (``radial``, ``circ``, ``lat``: m/s^2 arrays of one length, on one time base), True
    where the revolution is saturated (:func:`saturated_revolutions`); revolutions as fractional
    sample indices."""
    arrays = {axis: np.asarray(x, dtype=np.float64) for axis, x in signals.items()}
    n = len(next(iter(arrays.values()))) if arrays else 0
    rev = _revolution_of_samples(n, start, end)
    return {axis: _saturated(x, rev, len(start)) for axis, x in arrays.items()}


def blank_saturated(
    columns: dict[str, np.ndarray], saturated: dict[str, np.ndarray]
) -> dict[str, np.ndarray]:
    """``columns`` with the features that need a saturated axis's clipped part (``SATURATION_BLANKS``)
    set to NaN on its saturated revolutions, and a ``saturated_<axis>`` flag column per axis."""
    out = dict(columns)
    for axis, flags in saturated.items():
        for name in SATURATION_BLANKS[axis]:
            if name in out:
                out[name] = np.where(flags, np.nan, out[name])
        out[f"saturated_{axis}"] = np.asarray(flags, dtype=bool)
    return out
