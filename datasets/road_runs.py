"""Road runs of a car without in-tire sensors: its CAN bus and a GPS speed box (campaign ``tpms``).

A :class:`RoadRunSpec` is minutes of driving in a style of :mod:`datasets.road_drive` with what happens
to the tires: deflations (:class:`Deflation`), other surfaces under some wheels (:class:`SurfacePatch`,
asphalt elsewhere), a spare wheel of another size, a load in the boot. Every run starts from the
nominal 206.8 kPa (30 psi) on all four wheels and drives at least 60 s before any deflation (the
known-good state a wheel-speed TPMS calibrates on).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from datasets.model import NO_DAQ, WHEELS, RunFormats

NOMINAL_PRESSURE_KPA = 206.8  # 30 psi
DETECTABLE_LOSS = 0.15  # one or two tires: the loss an indirect TPMS must flag (NIRA, SAE 2002-01-1250)
DETECTABLE_DIFFUSION_LOSS = 0.25  # all four (FMVSS 138)
CALIBRATION_S = 90.0  # known-good driving before a deflation starts
SUDDEN_S = 8.0  # a sudden loss takes this long
AFTER_DETECTABLE_S = 150.0  # driving after the loss reaches the detectable level
AFTER_LOSS_S = 60.0  # driving after a gradual loss has ended
BOOT_FROM_FRONT_AXLE_M = 3.2  # where a load in the boot sits, behind the front axle (wheelbase 2.51 m)
SPARE_RADIUS_SCALE = 0.975  # a spare wheel 2.5 % smaller in rolling radius

_BLF_ROS1 = RunFormats(daq=NO_DAQ, nav="ros1")
_ASC = RunFormats(daq=NO_DAQ, can="asc")


@dataclass(frozen=True)
class Deflation:
    """A pressure loss of ``wheels``: from ``start_s`` (s) the lost fraction of the starting pressure
    grows linearly to ``fraction`` over ``duration_s`` (s) and stays there.

    ``kind``: ``sudden`` (seconds), ``gradual`` (minutes) or ``diffusion`` (all four, tens of minutes).
    """

    wheels: tuple[str, ...]
    fraction: float
    start_s: float
    duration_s: float
    kind: str

    @property
    def detectable_loss(self) -> float:
        """The lost fraction an indirect TPMS must flag: 0.25 for diffusion, 0.15 otherwise."""
        return DETECTABLE_DIFFUSION_LOSS if self.kind == "diffusion" else DETECTABLE_LOSS

    def loss(self, t_s: np.ndarray) -> np.ndarray:
        """Lost fraction of the starting pressure (1) at the times ``t_s`` (s)."""
        return self.fraction * np.clip((np.asarray(t_s) - self.start_s) / self.duration_s, 0.0, 1.0)

    def detectable_s(self) -> float | None:
        """When the loss first reaches :attr:`detectable_loss`, s (None: never)."""
        if self.fraction < self.detectable_loss:
            return None
        return self.start_s + self.duration_s * self.detectable_loss / self.fraction


@dataclass(frozen=True)
class SurfacePatch:
    """Road surface ``surface`` under ``wheels`` from ``start_s`` to ``end_s`` (s, when the front
    wheels reach its ends; the rear wheels get there a wheelbase later)."""

    surface: str
    start_s: float
    end_s: float
    wheels: tuple[str, ...] = WHEELS


@dataclass(frozen=True)
class RoadRunSpec:
    """One planned road run (``maneuver = "road"``): no DAQ, CAN and nav logs only.

    Attributes:
        style: driving style of :data:`datasets.road_drive.STYLES`.
        duration_s: length of the run, s.
        radius_scale: wheel -> factor on its rolling radius from the start (a spare wheel).
        boot_load_kg: extra mass at :data:`BOOT_FROM_FRONT_AXLE_M` behind the front axle, kg.
        wheel_speed_rate_hz: rate of the ABS WheelSpeeds message, Hz (100 or 50).
    """

    run_id: str
    style: str
    duration_s: float
    deflations: tuple[Deflation, ...] = ()
    surfaces: tuple[SurfacePatch, ...] = ()
    radius_scale: dict[str, float] = field(default_factory=dict)
    boot_load_kg: float = 0.0
    wheel_speed_rate_hz: float = 100.0
    formats: RunFormats = field(default_factory=lambda: RunFormats(daq=NO_DAQ))
    description: str = ""

    maneuver = "road"

    @property
    def pressure_kpa(self) -> dict[str, float]:
        """Starting pressure of each wheel, kPa."""
        return dict.fromkeys(WHEELS, NOMINAL_PRESSURE_KPA)


def _whole_10_s(seconds: float) -> float:
    return 10.0 * math.ceil(seconds / 10.0 - 1e-9)


def _deflation_run(
    wheels: tuple[str, ...], percent: int, kind: str, ramp_s: float, style: str, **options
) -> RoadRunSpec:
    """A run with one deflation after the calibration: long enough for the detectable level to be
    reached and driven on for :data:`AFTER_DETECTABLE_S` (and a gradual loss to end)."""
    loss = Deflation(wheels, percent / 100.0, CALIBRATION_S, ramp_s, kind)
    detectable = loss.detectable_s() or CALIBRATION_S
    duration = _whole_10_s(max(detectable + AFTER_DETECTABLE_S, CALIBRATION_S + ramp_s + AFTER_LOSS_S))
    names = "+".join(wheels)
    how = f"over {ramp_s:.0f} s" if kind == "sudden" else f"linearly over {ramp_s / 60:.0f} min"
    return RoadRunSpec(
        run_id=f"defl_{'_'.join(wheels)}_{percent}pct_{kind}",
        style=style,
        duration_s=duration,
        deflations=(loss,),
        description=(
            f"{style} driving; {names} {'lose' if len(wheels) > 1 else 'loses'} {percent} % of the pressure "
            f"{kind}ly ({how}) from {CALIBRATION_S:.0f} s, 15 % reached at {detectable:.0f} s, "
            f"run ends at {duration:.0f} s"
        ),
        **options,
    )


# (wheel, percent, kind): every wheel loses 15, 20 and 30 %, suddenly and gradually on each wheel
SINGLE_DEFLATIONS: tuple[tuple[str, int, str], ...] = (
    ("FL", 15, "sudden"),
    ("FL", 20, "gradual"),
    ("FL", 30, "sudden"),
    ("FR", 15, "gradual"),
    ("FR", 20, "sudden"),
    ("FR", 30, "gradual"),
    ("RL", 15, "sudden"),
    ("RL", 20, "gradual"),
    ("RL", 30, "gradual"),
    ("RR", 15, "gradual"),
    ("RR", 20, "sudden"),
    ("RR", 30, "sudden"),
)
GRADUAL_RAMP_S = {15: 60.0, 20: 120.0, 30: 180.0}  # 1-3 min
WHEEL_SPEEDS_50_HZ = ("defl_FR_20pct_sudden", "defl_RL_30pct_gradual", "defl_RR_15pct_gradual")
ASC_RUNS = ("defl_FL_20pct_gradual", "defl_RR_30pct_sudden")
ROS1_RUNS = ("defl_RL_15pct_sudden",)


def _run_options(run_id: str) -> dict[str, object]:
    """Log formats and wheel-speed rate of a run, where they differ from BLF + MCAP at 100 Hz."""
    options: dict[str, object] = {}
    if run_id in WHEEL_SPEEDS_50_HZ:
        options["wheel_speed_rate_hz"] = 50.0
    if run_id in ASC_RUNS:
        options["formats"] = _ASC
    elif run_id in ROS1_RUNS:
        options["formats"] = _BLF_ROS1
    return options


def single_tire_runs() -> list[RoadRunSpec]:
    runs = []
    for index, (wheel, percent, kind) in enumerate(SINGLE_DEFLATIONS):
        ramp = SUDDEN_S if kind == "sudden" else GRADUAL_RAMP_S[percent]
        run_id = f"defl_{wheel}_{percent}pct_{kind}"
        style = "rural" if index % 2 == 0 else "highway"
        runs.append(_deflation_run((wheel,), percent, kind, ramp, style, **_run_options(run_id)))
    return runs


def two_tire_runs() -> list[RoadRunSpec]:
    return [
        _deflation_run(("FL", "RL"), 20, "sudden", SUDDEN_S, "rural"),  # same side
        _deflation_run(("RL", "RR"), 20, "gradual", 120.0, "highway"),  # same axle
        _deflation_run(("FR", "RL"), 20, "sudden", SUDDEN_S, "rural", wheel_speed_rate_hz=50.0),  # diagonal
    ]


def diffusion_run() -> RoadRunSpec:
    loss = Deflation(WHEELS, 0.25, 120.0, 1200.0, "diffusion")
    return RoadRunSpec(
        run_id="diffusion_25pct_20min",
        style="rural",
        duration_s=1500.0,
        deflations=(loss,),
        description=(
            "rural driving at 50-100 km/h; all four tires lose 25 % linearly over 20 min from 120 s "
            "(diffusion), 25 % reached at 1320 s, run ends at 1500 s"
        ),
    )


def _split_mu(segments: tuple[tuple[float, float], ...]) -> tuple[SurfacePatch, ...]:
    return tuple(SurfacePatch("gravel", start, end, ("FL", "RL")) for start, end in segments)


def no_deflation_runs() -> list[RoadRunSpec]:
    return [
        RoadRunSpec(
            "nodefl_cornering",
            "cornering",
            240.0,
            formats=_ASC,
            description="long curves left and right at 45-70 km/h, |ay| 3-5 m/s^2; no pressure change",
        ),
        RoadRunSpec(
            "nodefl_braking",
            "braking",
            240.0,
            description="cruising at 50-90 km/h with stops at 3-8 m/s^2 (ABS level); no pressure change",
        ),
        RoadRunSpec(
            "nodefl_acceleration",
            "acceleration",
            240.0,
            description="full-throttle sprints from 20 to 120 km/h; no pressure change",
        ),
        RoadRunSpec(
            "nodefl_split_mu",
            "gentle",
            300.0,
            surfaces=_split_mu(((80.0, 110.0), (150.0, 175.0), (210.0, 250.0))),
            description=(
                "gentle driving at 40-70 km/h, the left wheels on gravel at 80-110 s, 150-175 s and "
                "210-250 s (split-mu, after the first minute's calibration); no pressure change"
            ),
        ),
        RoadRunSpec(
            "nodefl_friction_change",
            "gentle",
            300.0,
            surfaces=(SurfacePatch("gravel", 80.0, 130.0), SurfacePatch("snow", 130.0, 200.0)),
            description=(
                "gentle driving at 40-70 km/h on asphalt (the first minute's calibration), gravel from 80 s, "
                "snow from 130 s, asphalt again from 200 s; no pressure change"
            ),
        ),
        RoadRunSpec(
            "nodefl_spare_RR",
            "rural",
            180.0,
            radius_scale={"RR": SPARE_RADIUS_SCALE},
            wheel_speed_rate_hz=50.0,
            description="a spare wheel 2.5 % smaller in rolling radius on RR from the start; no deflation",
        ),
        RoadRunSpec(
            "nodefl_boot_load_250kg",
            "rural",
            180.0,
            boot_load_kg=250.0,
            description="250 kg in the boot (more load on the rear axle) from the start; no pressure loss",
        ),
    ]


def tpms_runs() -> tuple[RoadRunSpec, ...]:
    """Every run of the ``tpms`` campaign."""
    return (*single_tire_runs(), *two_tire_runs(), diffusion_run(), *no_deflation_runs())
