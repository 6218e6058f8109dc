"""Generator throughput, and the vectorised liner-signal model against a per-sample Python loop."""

from __future__ import annotations

import math
import tempfile
import time
from pathlib import Path

import numpy as np

from datasets.campaigns import get_campaign
from datasets.generate import generate_campaign
from datasets.intelligent_tire import PatchShape, liner_accelerations
from datasets.params import G, TireParams


def _loop_radial(
    theta: np.ndarray, omega: float, length: float, radius: float, shape: PatchShape
) -> list[float]:
    """Reference: the radial liner acceleration one sample at a time (same formula, plain Python)."""
    out = []
    half = 0.5 * length
    w = shape.radial_edge_width * length
    pw, po = shape.radial_peak_width * length, shape.radial_peak_offset * length
    for th in theta:
        s = radius * ((th + math.pi) % (2 * math.pi) - math.pi)
        box = 0.5 * (math.tanh((s + half) / w) - math.tanh((s - half) / w))
        lead = shape.radial_peak_amplitude * math.exp(-0.5 * ((s + half + po) / pw) ** 2)
        trail = shape.radial_peak_amplitude * math.exp(-0.5 * ((s - half - po) / pw) ** 2)
        out.append(omega**2 * radius * (1 - shape.radial_depth * box + lead + trail) + G * math.cos(th))
    return out


def bench_liner_model(n: int = 200_000) -> None:
    theta = np.linspace(0, 2 * np.pi * 60, n)
    ones = np.ones(n)
    zeros = np.zeros(n)
    started = time.perf_counter()
    fast = liner_accelerations(
        theta,
        40 * ones,
        zeros,
        0.12 * ones,
        4000 * ones,
        zeros,
        zeros,
        zeros,
        zeros,
        zeros,
        0.316,
        TireParams(),
    )["radial"]
    vectorised = time.perf_counter() - started
    started = time.perf_counter()
    slow = _loop_radial(theta, 40.0, 0.12, 0.316, PatchShape())
    loop = time.perf_counter() - started
    assert np.allclose(fast, slow)
    print(
        f"liner model, {n} samples x 3 axes: vectorised {vectorised * 1e3:.1f} ms, "
        f"per-sample loop (radial only) {loop * 1e3:.1f} ms -> {loop / vectorised:.1f}x"
    )


def bench_generate(campaign: str = "demo") -> None:
    with tempfile.TemporaryDirectory() as tmp:
        started = time.perf_counter()
        summaries = generate_campaign(campaign, 1, Path(tmp))
        wall = time.perf_counter() - started
        size = sum(s.bytes_written for s in summaries)
    simulated = sum(r.duration_s for r in get_campaign(campaign).runs)
    print(
        f"generate {campaign}: {len(summaries)} runs, {simulated:.0f} s of driving, {size / 1e6:.0f} MB "
        f"in {wall:.1f} s -> {simulated / wall:.1f}x real time"
    )


def main() -> None:
    bench_liner_model()
    bench_generate()
