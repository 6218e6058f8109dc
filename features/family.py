"""Feature families: which features a run gets is decided by the roles it has.

A family declares the roles it needs (per wheel, or for the whole run), the tables it writes and
one function that builds them. :func:`plan` matches the families against the roles a run has:
a family whose roles are all there runs, the others are recorded as skipped with the roles they
lack. The pipeline reads the roles and writes the tables; a family only sees arrays, through a
:class:`RoleData` the pipeline provides.

Role names are ``<owner>.<kind>`` (``FR.acc_radial``, ``vehicle.speed``); in a family's
declaration ``{wheel}`` stands for the wheel a per-wheel family runs on.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np
import pyarrow as pa

from features.tables import FeatureParams

WHEELS = ("FL", "FR", "RL", "RR")
RAN = "ran"
SKIPPED = "skipped"


class RolesMissing(LookupError):
    """A run has no roles stream holding the requested role."""


@dataclass(frozen=True)
class RoleSeries:
    """One role: times (ns, reference clock), values in SI units, and the role's metadata."""

    role: str
    time_ns: np.ndarray
    values: np.ndarray
    unit: str
    options: dict = field(default_factory=dict)
    relative_time: bool = False

    @property
    def sample_rate_hz(self) -> float:
        if len(self.time_ns) < 2:
            return 0.0
        return 1e9 / float(np.median(np.diff(self.time_ns)))


@dataclass(frozen=True)
class WheelSignals:
    """The in-tire signals of one wheel on one time base (the DAQ).

    ``radial``, ``circ``, ``lat`` in m/s^2 (CONTRACT.md axes), ``encoder`` as logged (V for a
    sawtooth, counts for a pulse counter), ``encoder_index`` the index counter where there is one.
    """

    wheel: str
    time_ns: np.ndarray
    sample_rate_hz: float
    radial: np.ndarray
    circ: np.ndarray
    lat: np.ndarray
    encoder: np.ndarray | None
    encoder_options: dict
    encoder_index: np.ndarray | None = None
    relative_time: bool = False
    n_samples: int = 0  # samples of the whole record (a schema's arrays are empty), 0: unknown


class RoleData(Protocol):
    """The roles of one ingested run as arrays; the pipeline implements it over ``OUT/ingested``."""

    run_id: str

    def roles(self) -> frozenset[str]:
        """Every role the run has."""
        ...

    def load(self, roles: Sequence[str]) -> Mapping[str, RoleSeries]:
        """The requested roles that exist (missing ones are left out)."""
        ...

    def wheel(self, wheel: str) -> WheelSignals:
        """All in-tire signals of ``wheel`` at once; :class:`RolesMissing` without them."""
        ...

    def wheel_schema(self, wheel: str) -> WheelSignals:
        """Sample rate, clock and encoder options of ``wheel``, with empty arrays."""
        ...

    def wheel_chunks(
        self, wheel: str, chunk_samples: int, margin_samples: int
    ) -> Iterator[tuple[WheelSignals, int, int]]:
        """The wheel's signals in overlapping slices: (slice, core start, core end) indices."""
        ...


@dataclass(frozen=True)
class FamilyContext:
    """Plain values a family may use besides the run's roles.

    ``radius_m``: wheel -> nominal radius, m; ``clip_m_s2``: wheel -> axis -> the ADC full scale in
    m/s^2 (None: unknown); ``mains_hz``: the DAQ's mains hum, Hz; ``noise``: the roles of the
    campaign's standstill record, for SNRs (None: there is none); ``progress(what, fraction)``:
    told how far a long computation is (None: nobody listens); ``vehicle``: ``[vehicle]`` of
    campaign.toml (lengths m, mass kg); ``family_params``: a family's own section (``[wheel_speed]``)
    by family name.
    """

    params: FeatureParams = field(default_factory=FeatureParams)
    radius_m: Mapping[str, float] = field(default_factory=dict)
    clip_m_s2: Mapping[str, Mapping[str, float | None]] = field(default_factory=dict)
    mains_hz: float | None = None
    noise: RoleData | None = None
    progress: Callable[[str, float], None] | None = None
    vehicle: Mapping[str, float | str] = field(default_factory=dict)
    family_params: Mapping[str, Mapping[str, float]] = field(default_factory=dict)


Compute = Callable[[RoleData, str, FamilyContext], dict[str, pa.Table]]
Summary = Callable[[Mapping[str, pa.Table]], str]


def rows_summary(tables: Mapping[str, pa.Table]) -> str:
    """The default one-line summary of what a family computed: rows per table."""
    return ", ".join(f"{table.num_rows} {name} rows" for name, table in tables.items())


@dataclass(frozen=True)
class Family:
    """A feature family.

    ``needs``: each entry a tuple of role names any one of which will do (``{wheel}`` is the
    wheel for a per-wheel family); ``uses``: roles taken where present; ``tables``: the names of
    the tables ``compute`` returns; ``needs_radius``: the wheel's ``radius_m`` must be configured;
    ``summary``: one line on what ``compute`` returned, for the command line.
    ``compute(data, wheel, context)`` gets ``wheel == ""`` for a family of the whole run.
    """

    name: str
    scope: Literal["wheel", "run"]
    needs: tuple[tuple[str, ...], ...]
    tables: tuple[str, ...]
    compute: Compute
    uses: tuple[str, ...] = ()
    needs_radius: bool = False
    description: str = ""
    summary: Summary = rows_summary

    def roles_for(self, wheel: str) -> tuple[tuple[str, ...], tuple[str, ...]]:
        """``needs`` and ``uses`` with ``{wheel}`` filled in."""
        needs = tuple(tuple(name.format(wheel=wheel) for name in group) for group in self.needs)
        return needs, tuple(name.format(wheel=wheel) for name in self.uses)

    def missing(self, present: frozenset[str], wheel: str) -> tuple[str, ...]:
        """The needed roles that are absent, each as ``A`` or ``A or B``."""
        needs, _ = self.roles_for(wheel)
        return tuple(" or ".join(group) for group in needs if not any(name in present for name in group))


@dataclass(frozen=True)
class FamilyPlan:
    """One family for one wheel (``""``: the whole run): run it, or skip it and say why."""

    family: Family
    wheel: str
    missing: tuple[str, ...]

    @property
    def status(self) -> str:
        return SKIPPED if self.missing else RAN

    @property
    def reason(self) -> str:
        return f"needs {_join(self.missing)}" if self.missing else ""


def _join(items: Sequence[str]) -> str:
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


def plan(present: frozenset[str], families: Sequence[Family]) -> list[FamilyPlan]:
    """Which family runs where, from the roles a run has.

    A per-wheel family is planned for each wheel that has any of its roles (skipped there when one
    is missing); when no wheel has any, it is one skipped entry with ``wheel == ""`` whose reason
    names the roles with ``<wheel>`` in place of a wheel.
    """
    plans = []
    for family in families:
        if family.scope == "run":
            plans.append(FamilyPlan(family, "", family.missing(present, "")))
            continue
        touched = []
        own = [n for group in family.needs for n in group if "{wheel}" in n]
        own += [n for n in family.uses if "{wheel}" in n]
        for wheel in WHEELS:
            if any(name.format(wheel=wheel) in present for name in own):
                touched.append(wheel)
        if not touched:
            plans.append(FamilyPlan(family, "", family.missing(frozenset(), "<wheel>")))
        plans.extend(FamilyPlan(family, wheel, family.missing(present, wheel)) for wheel in touched)
    return plans


def to_arrow(
    columns: Mapping[str, np.ndarray],
    units: Mapping[str, str],
    null_where: Mapping[str, np.ndarray] | None = None,
) -> pa.Table:
    """Columns as an Arrow table with each column's ``unit`` in its field metadata; where a mask of
    ``null_where`` is False the value is null."""
    fields, arrays = [], []
    for name, values in columns.items():
        mask = (null_where or {}).get(name)
        array = pa.array(values, mask=None if mask is None else ~mask)
        fields.append(pa.field(name, array.type, metadata={"unit": units.get(name, "")}))
        arrays.append(array)
    return pa.Table.from_arrays(arrays, schema=pa.schema(fields))
