"""Tire-road friction: the longitudinal slip curve of each road surface (seed 002 section 2, fig. 1).

The normalised traction force mu = Fx / Fz follows a magic-formula slip curve
``mu(s) = mu_max sin(C atan(B s))`` of the slip ratio ``s = omega r / v - 1``; ``B = k / (C mu_max)``
makes its initial slope the surface's slip slope ``k`` (dimensionless, mu per unit slip: the linear
range ``mu = k s`` that the road friction indicator estimates), ``mu_max`` is the peak (the friction
limit) and ``C`` the tire's longitudinal shape factor (1.65 for the 195/65 R15). The surfaces:

=========  =====  ======
surface    k      mu_max
=========  =====  ======
asphalt    30     1.0
gravel     16     0.6
snow       8      0.3
=========  =====  ======

(dry asphalt, loose gravel, packed snow: the slopes of the three slip curves of seed 002 fig. 1,
where a smaller slope goes with a lower friction limit).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datasets.errors import DatasetError

MAX_FRICTION_SHARE = 0.98  # the slip curve is inverted up to this share of mu_max (the peak slip)


@dataclass(frozen=True)
class Surface:
    """A road surface: name, slip slope ``k`` (1) and friction limit ``mu_max`` (1)."""

    name: str
    slip_slope: float
    mu_max: float


SURFACES: dict[str, Surface] = {
    s.name: s
    for s in (Surface("asphalt", 30.0, 1.0), Surface("gravel", 16.0, 0.6), Surface("snow", 8.0, 0.3))
}


def surface(name: str) -> Surface:
    """The surface called ``name`` (asphalt, gravel or snow)."""
    try:
        return SURFACES[name]
    except KeyError:
        raise DatasetError(f"unknown road surface {name!r}; choose one of {', '.join(SURFACES)}") from None


def mu_for_slip(slip: np.ndarray, slip_slope: np.ndarray, mu_max: np.ndarray, shape_c: float) -> np.ndarray:
    """Normalised traction force mu (1) at slip ratio ``slip`` (1) on the slip curve of (k, mu_max)."""
    b = np.asarray(slip_slope) / (shape_c * np.asarray(mu_max))
    return np.asarray(mu_max) * np.sin(shape_c * np.arctan(b * np.asarray(slip)))


def slip_for_mu(mu: np.ndarray, slip_slope: np.ndarray, mu_max: np.ndarray, shape_c: float) -> np.ndarray:
    """Slip ratio (1) that gives the normalised traction force ``mu`` (1): the inverse of
    :func:`mu_for_slip`, ``mu / k`` in the linear range, held at the slip of 98 % of ``mu_max`` beyond."""
    mu_max = np.asarray(mu_max)
    b = np.asarray(slip_slope) / (shape_c * mu_max)
    share = np.clip(np.asarray(mu) / mu_max, -MAX_FRICTION_SHARE, MAX_FRICTION_SHARE)
    return np.tan(np.arcsin(share) / shape_c) / b
