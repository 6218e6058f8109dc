"""Runs of campaign ``vibration``: the ABS toothed wheels' edges and hub accelerometers of the production car.

A :class:`VibrationRunSpec` is straight driving on an ISO 8608 road at a scripted speed (held, or a
ramp between two speeds) with what happens to the wheels: deflations (:class:`~datasets.road_runs.Deflation`)
and unbalance masses at the rim. Every run drives at least :data:`CALIBRATION_S` with nothing wrong
first (the calibration window of the vibration family); an unbalance appears after it (a balance weight
comes off).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from datasets.corner_vibration import PSI_TO_KPA
from datasets.model import WHEELS, RunFormats
from datasets.road_runs import NOMINAL_PRESSURE_KPA, Deflation

KMH = 1.0 / 3.6
CALIBRATION_S = 90.0  # nothing wrong before a deflation starts
SUDDEN_LOSS_S = 5.0  # a sudden loss takes this long
SPEED_WOBBLE_M_S = 0.1  # rms of the driver's speed holding around the target


@dataclass(frozen=True)
class VibrationRunSpec:
    """One planned vibration run: a Vector logger's MDF4 (tooth edges, corner accelerations), CAN and nav.

    Attributes:
        speed_kmh: (start, end) target speed, km/h; the speed holds at ``start`` for ``ramp_start_s``,
            then changes linearly to ``end`` over ``ramp_s`` and holds there.
        start_pressure_kpa: every wheel's pressure at the start, kPa.
        unbalance_kg: wheel -> unbalance mass at the rim, kg, from ``unbalance_from_s`` on (over 1 s).
        road_class: ISO 8608 class of the road (A-D).
    """

    run_id: str
    duration_s: float
    speed_kmh: tuple[float, float]
    ramp_start_s: float = 0.0
    ramp_s: float = 0.0
    start_pressure_kpa: float = NOMINAL_PRESSURE_KPA
    deflations: tuple[Deflation, ...] = ()
    unbalance_kg: dict[str, float] = field(default_factory=dict)
    unbalance_from_s: float = 0.0
    road_class: str = "B"
    formats: RunFormats = field(default_factory=lambda: RunFormats(daq="mdf4"))
    description: str = ""

    maneuver = "road"
    wheel_speed_rate_hz = 100.0

    @property
    def pressure_kpa(self) -> dict[str, float]:
        """Starting pressure of each wheel, kPa."""
        return dict.fromkeys(WHEELS, self.start_pressure_kpa)

    def unbalance_share(self, t_s: np.ndarray) -> np.ndarray:
        """How much of ``unbalance_kg`` acts at the times ``t_s`` (s): 0 before ``unbalance_from_s``,
        rising linearly to 1 over the next second."""
        return np.clip(np.asarray(t_s) - self.unbalance_from_s, 0.0, 1.0)

    def target_speed_m_s(self, t_s: np.ndarray) -> np.ndarray:
        """The scripted speed (m/s) at the times ``t_s`` (s)."""
        start, end = self.speed_kmh[0] * KMH, self.speed_kmh[1] * KMH
        if self.ramp_s == 0.0:
            return np.full(len(t_s), start)
        return start + (end - start) * np.clip((np.asarray(t_s) - self.ramp_start_s) / self.ramp_s, 0.0, 1.0)


def _sudden(run_id: str, wheel: str, percent: int) -> VibrationRunSpec:
    return VibrationRunSpec(
        run_id,
        240.0,
        (90.0, 90.0),
        deflations=(Deflation((wheel,), percent / 100.0, CALIBRATION_S, SUDDEN_LOSS_S, "sudden"),),
        description=(
            f"straight at 90 km/h on a class B road; {wheel} loses {percent} % of its pressure over "
            f"{SUDDEN_LOSS_S:.0f} s from {CALIBRATION_S:.0f} s"
        ),
    )


def _imbalance(run_id: str, wheel: str, grams: int) -> VibrationRunSpec:
    return VibrationRunSpec(
        run_id,
        180.0,
        (100.0, 100.0),
        unbalance_kg={wheel: grams / 1000.0},
        unbalance_from_s=CALIBRATION_S,
        description=(
            f"straight at 100 km/h on a class B road; {wheel} loses a balance weight at "
            f"{CALIBRATION_S:.0f} s: {grams} g of unbalance at the rim from then on"
        ),
    )


def quarter_car_run() -> VibrationRunSpec:
    """Seed 000 section 2.2: all four at 35 psi, FL deflates to 5 psi over 50 s, class C road, 60 km/h."""
    start = 35.0 * PSI_TO_KPA
    loss = 1.0 - 5.0 / 35.0
    return VibrationRunSpec(
        "vib_quarter_car_FL_35_to_5psi",
        180.0,
        (60.0, 60.0),
        start_pressure_kpa=start,
        deflations=(Deflation(("FL",), loss, CALIBRATION_S, 50.0, "gradual"),),
        road_class="C",
        description=(
            "straight at 60 km/h on a class C road, all four at 35 psi; FL deflates linearly from 35 to "
            f"5 psi over 50 s from {CALIBRATION_S:.0f} s (seed 000 figs. 14-19)"
        ),
    )


def vibration_runs() -> tuple[VibrationRunSpec, ...]:
    """Every run of the ``vibration`` campaign."""
    return (
        VibrationRunSpec(
            "vib_nominal_100kmh",
            180.0,
            (100.0, 100.0),
            description="straight at 100 km/h on a class B road; no deflation, no unbalance",
        ),
        VibrationRunSpec(
            "vib_speed_sweep",
            240.0,
            (60.0, 120.0),
            ramp_start_s=60.0,
            ramp_s=150.0,
            description=(
                "straight on a class B road, 60 km/h for 60 s, then up to 120 km/h over 150 s; nothing wrong"
            ),
        ),
        _sudden("vib_FL_30pct_sudden", "FL", 30),
        _sudden("vib_RR_15pct_sudden", "RR", 15),
        _imbalance("vib_FR_imbalance_30g", "FR", 30),
        _imbalance("vib_RL_imbalance_60g", "RL", 60),
        quarter_car_run(),
    )
