"""Tire contact patches (issue 15, item 1; docs/MODEL.md section 11.1).

A tire presses on the plate over a rectangle a x b (a along x, the direction
of travel; b across, m) centred on its contact point, with a uniform
pressure F / (a b). Its projection on the mode sin(a_m x) sin(b_n y) is

    R_mn = F/(a b) int_{x-a/2}^{x+a/2} sin(a_m s) ds int_{y-b/2}^{y+b/2} sin(b_n t) dt
         = F sin(a_m x) sinc_m sin(b_n y) sinc_n,
    sinc_m = sin(a_m a/2) / (a_m a/2),   sinc_n = sin(b_n b/2) / (b_n b/2),

from cos(a_m (x - a/2)) - cos(a_m (x + a/2)) = 2 sin(a_m x) sin(a_m a/2):
still separable, one factor per mode and direction on the sines of the
point load. a = b = 0 gives factors of exactly 1, the point load. The
patch must lie on the plate (the formula is then exact).

The mean deflection over the patch is the same sum with the same factors,
so the deflection the tire sees is the patch mean, the work-conjugate of a
uniform pressure (the coupling stays symmetric).
"""
import numpy as np

#: Huang's equivalent contact area (Pavement Analysis and Design, 2nd ed.,
#: section 2.1.3, after the PCA): area 0.5227 L^2, a rectangle 0.8712 L long
#: (along the travel) and 0.6 L wide
AREA_FACTOR = 0.5227
LENGTH_FACTOR = 0.8712
WIDTH_FACTOR = 0.6
#: inflation pressure of a loaded truck tire (Pa), a common design value
#: (100 psi = 0.69 MPa); the contact pressure is taken equal to it
TRUCK_TIRE_PRESSURE = 0.7e6


def truck_tire_patch(load, pressure=TRUCK_TIRE_PRESSURE):
    """(a, b) (m, m): the contact rectangle of a tire carrying ``load`` (N) at
    the contact pressure ``pressure`` (Pa), Huang's rectangle of area
    load / pressure, 0.8712 L along the travel and 0.6 L across, with
    L = sqrt(area / 0.5227). Arrays broadcast."""
    load, pressure = np.asarray(load, dtype=float), np.asarray(pressure, dtype=float)
    if np.any(load < 0) or np.any(pressure <= 0):
        raise ValueError("truck_tire_patch: the load must be >= 0 N and the pressure > 0 Pa")
    side = np.sqrt(load / pressure / AREA_FACTOR)
    return LENGTH_FACTOR * side, WIDTH_FACTOR * side


def patch_factors(wavenumbers, sizes):
    """sin(k s/2) / (k s/2) for every size s (m, shape (P,)) and wavenumber k
    (1/m, shape (K,)): shape (P, K); exactly 1 where s = 0 (a point load)."""
    half = 0.5 * np.asarray(sizes, dtype=float)[:, None] * np.asarray(wavenumbers, float)
    # np.sinc(u) = sin(pi u) / (pi u), 1 at u = 0
    return np.sinc(half / np.pi)
