"""Coefficients the paper leaves to its ref. [10]: the bonded two-layer plate
section and the Burgers relaxation function. Derivations: docs/MODEL.md.
"""
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PlateSection:
    """Bending properties of the bonded two-layer Kirchhoff plate.

    ``zeta`` is the distance below the neutral plane (m); z0 the depth of the
    neutral plane below the surface. I_k = int zeta^k dzeta over a layer.
    """
    z0: float               #: neutral plane depth below the surface (m)
    q1: float               #: asphalt plane-stress modulus E1/(1-nu1^2) (Pa)
    q2: float               #: base plane-stress modulus E2/(1-nu2^2) (Pa)
    i2_asphalt: float       #: int zeta^2 over the asphalt (m^3)
    i2_base: float          #: int zeta^2 over the base (m^3)
    i3_asphalt: float       #: int zeta^3 over the asphalt (m^4), negative: above z0
    i4_asphalt: float       #: int zeta^4 over the asphalt (m^5)
    rho_h: float            #: mass per unit area (kg/m^2)

    @property
    def d_asphalt(self):
        """Asphalt share of the bending stiffness (N m)."""
        return self.q1 * self.i2_asphalt

    @property
    def d_base(self):
        """Base share of the bending stiffness (N m)."""
        return self.q2 * self.i2_base

    @property
    def bending_stiffness(self):
        """Composite bending stiffness D (N m)."""
        return self.d_asphalt + self.d_base


def _moment(k, top, bottom):
    """int_top^bottom zeta^k dzeta."""
    return (bottom ** (k + 1) - top ** (k + 1)) / (k + 1)


def plate_section(h1, h2, E1, E2, nu1, nu2, rho1, rho2):
    """Section of the bonded plate: asphalt (h1, E1, nu1, rho1) over base (h2, ...).

    SI units: m, Pa, kg/m^3. The neutral plane is where the plane-stress
    moduli Q_i = E_i/(1 - nu_i^2) have zero first moment.
    """
    q1 = E1 / (1.0 - nu1 ** 2)
    q2 = E2 / (1.0 - nu2 ** 2)
    z0 = (q1 * h1 ** 2 / 2.0 + q2 * (h1 * h2 + h2 ** 2 / 2.0)) / (q1 * h1 + q2 * h2)
    top, interface, bottom = -z0, h1 - z0, h1 + h2 - z0
    return PlateSection(
        z0=z0, q1=q1, q2=q2,
        i2_asphalt=_moment(2, top, interface), i2_base=_moment(2, interface, bottom),
        i3_asphalt=_moment(3, top, interface), i4_asphalt=_moment(4, top, interface),
        rho_h=rho1 * h1 + rho2 * h2)


def burgers_relaxation(E1, E3, eta2, eta3):
    """Relaxation function E(t) = A exp(-alpha t) + B exp(-beta t) of the Burgers model.

    Maxwell spring E1 and dashpot eta2 in series with a Kelvin element (spring
    E3, dashpot eta3); Pa and Pa s. Returns (A, alpha, B, beta) in Pa, 1/s,
    Pa, 1/s with alpha < beta and A + B = E1 = E(0).
    """
    p1 = eta2 / E1 + eta2 / E3 + eta3 / E3
    p2 = eta2 * eta3 / (E1 * E3)
    q1 = eta2
    q2 = eta2 * eta3 / E3
    s = np.sqrt(p1 ** 2 - 4.0 * p2)
    alpha = (p1 - s) / (2.0 * p2)
    beta = (p1 + s) / (2.0 * p2)
    return (q1 - q2 * alpha) / s, alpha, -(q1 - q2 * beta) / s, beta
