"""Static flexibility of the simply supported plate on its foundation: the
deflection at a point under a unit point load elsewhere, exactly (a single
series), and the part of it that the retained modes carry.

The first piece of the static tail (issue 12, docs/MODEL.md section 10):
the tail's flexibility is ``static_flexibility - retained_flexibility``. It
is the linear, elastic problem

    D lap^2 w + K w = P delta(x - xi) delta(y - eta)   on [0, L] x [0, B],
    w = lap w = 0 on the edges,

with D the plate's bending stiffness (N m) and K the foundation modulus
(N/m^3). Which D the tail should use for the viscoelastic asphalt is the
open question of the issue; these functions take D as given.

Navier's double series (the modes of pavement_fmu.model, whose static part
is phi_i phi_j / K1 with K1 = LB/4 (D k^4 + K)):

    w = sum_mn 4/(LB) sin(a x) sin(a xi) sin(b y) sin(b eta) / (D (a^2 + b^2)^2 + K)

with a = m pi / L, b = n pi / B. Levy's form sums n in closed form: with
k^4 = K/D, 1/(s^2 + k^4) = Im[1/(s - i k^2)] / k^2 for s = a^2 + b^2, and

    2/B sum_n sin(b y) sin(b eta) / (b^2 + c^2) = (F(theta1) - F(theta2)) / (2c),
    F(theta) = cosh(alpha (pi - theta)) / sinh(alpha pi),  alpha = c B / pi,

theta1 = pi |y - eta| / B, theta2 = pi (y + eta) / B (from
sum_n cos(n theta) / (n^2 + alpha^2) = pi cosh(alpha (pi - theta)) /
(2 alpha sinh(alpha pi)) - 1 / (2 alpha^2) on [0, 2 pi]), so that

    w = sum_m 2/L sin(a x) sin(a xi) Im[(F(theta1) - F(theta2)) / (2 c)] / (D k^2),
    c = sqrt(a^2 - i k^2)  (Re c > 0).

The m series converges like the point load's own deflection, with terms
1/(4 D a^3) (the strip without foundation) once a >> k: after M terms the
rest at the load point is about (k / a_M)^2 / pi of the whole. The sum is
taken to a_M = ``reach`` k and the rest of the coincident points is added
from that asymptotic term (sum over m > M of 1/m^3 by Euler-Maclaurin, the
sin^2 factor by its mean 1/2); for points apart the rest oscillates and is
of the order of (k / a_M)^3.
"""
import numpy as np

#: the m series runs until a_m = REACH k (the rest is then about 1e-12 of a
#: coincident pair's value, after the asymptotic correction)
REACH = 2.0e3
#: m terms summed at once
BLOCK = 20_000


def _strip_sum(c, y, eta, B):
    """(2/B) sum_n sin(b_n y) sin(b_n eta) / (b_n^2 + c^2), summed exactly;
    c complex with Re c > 0 (shape (M,)), y and eta scalars (m)."""
    alpha = c * B / np.pi
    theta1, theta2 = np.pi * abs(y - eta) / B, np.pi * (y + eta) / B

    def f(theta):
        # cosh(alpha (pi - theta)) / sinh(alpha pi), without overflow
        return (np.exp(-alpha * theta) + np.exp(-alpha * (2 * np.pi - theta))) / \
            (1.0 - np.exp(-2 * np.pi * alpha))
    return (f(theta1) - f(theta2)) / (2.0 * c)


def strip_flexibility(D, K, a, y, eta, B):
    """S(a) = (2/B) sum_n sin(b_n y) sin(b_n eta) / (D (a^2 + b_n^2)^2 + K), every n,
    in closed form (m^2/N): the plate's flexibility is
    sum_m (2/L) sin(a_m x) sin(a_m xi) S(a_m). a (1/m) shape (M,); y, eta (m)."""
    k2 = np.sqrt(K / D)
    c = np.sqrt(np.asarray(a, float) ** 2 - 1j * k2)
    return _strip_sum(c, y, eta, B).imag / (D * k2)


def retained_strip_flexibility(D, K, a, NN, y, eta, B):
    """The part n <= NN of :func:`strip_flexibility`, summed term by term."""
    b = np.arange(1, NN + 1) * np.pi / B
    weights = (2.0 / B) * np.sin(b * y) * np.sin(b * eta)
    return (weights / (D * (np.asarray(a, float)[:, None] ** 2 + b ** 2) ** 2 + K)).sum(axis=1)


def coincident_rest(D, L, count):
    """What the m series of the flexibility leaves out beyond m = count where
    load and point coincide (m/N): its terms (2/L) sin^2(a x) / (4 D a^3),
    sin^2 by its mean 1/2, summed over m > count by Euler-Maclaurin."""
    rest_of_inverse_cubes = 1.0 / (2.0 * count ** 2) - 1.0 / (2.0 * count ** 3) \
        + 1.0 / (4.0 * count ** 4)
    return (1.0 / L) * (L / np.pi) ** 3 * rest_of_inverse_cubes / (4.0 * D)


def static_flexibility(D, K, L, B, x, y, xi=None, eta=None, reach=REACH):
    """Deflection at (x_i, y_i) under a unit load at (xi_j, eta_j), m/N.

    Parameters
    ----------
    D : float
        Bending stiffness of the plate (N m).
    K : float
        Foundation modulus (N/m^3).
    L, B : float
        Plate length (x) and width (y) (m).
    x, y : array_like, shape (n,)
        Points where the deflection is wanted (m).
    xi, eta : array_like, shape (p,), optional
        Load points (m); default the same points as (x, y).
    reach : float
        The m series runs to a_M = reach * (K/D)^(1/4) (see the module
        docstring for the rest).

    Returns
    -------
    ndarray, shape (n, p)
        R[i, j] (m/N), symmetric when the two point sets are the same.
    """
    x, y = np.atleast_1d(np.asarray(x, float)), np.atleast_1d(np.asarray(y, float))
    xi = x if xi is None else np.atleast_1d(np.asarray(xi, float))
    eta = y if eta is None else np.atleast_1d(np.asarray(eta, float))
    k2 = np.sqrt(K / D)
    count = int(np.ceil(reach * np.sqrt(k2) * L / np.pi))
    R = np.zeros((x.size, xi.size))
    for start in range(1, count + 1, BLOCK):
        m = np.arange(start, min(start + BLOCK, count + 1), dtype=float)
        a = m * np.pi / L
        sx = np.sin(np.outer(a, x))                       # (M, n)
        sxi = np.sin(np.outer(a, xi))                     # (M, p)
        for i in range(x.size):
            for j in range(xi.size):
                strip = strip_flexibility(D, K, a, y[i], eta[j], B)
                R[i, j] += (2.0 / L) * np.dot(sx[:, i] * sxi[:, j], strip)
    R += coincident_rest(D, L, count) * (np.equal.outer(x, xi) & np.equal.outer(y, eta))
    return R


def retained_flexibility(D, K, L, B, NM, NN, x, y, xi=None, eta=None):
    """The static part of the retained modes m <= NM, n <= NN: Navier's
    double series truncated, m/N, shape (n, p) as static_flexibility."""
    x, y = np.atleast_1d(np.asarray(x, float)), np.atleast_1d(np.asarray(y, float))
    xi = x if xi is None else np.atleast_1d(np.asarray(xi, float))
    eta = y if eta is None else np.atleast_1d(np.asarray(eta, float))
    a = np.arange(1, NM + 1) * np.pi / L
    b = np.arange(1, NN + 1) * np.pi / B
    inverse = 4.0 / (L * B) / (D * (a[:, None] ** 2 + b[None, :] ** 2) ** 2 + K)   # (NM, NN)
    sx, sxi = np.sin(np.outer(x, a)), np.sin(np.outer(xi, a))                       # (., NM)
    sy, seta = np.sin(np.outer(y, b)), np.sin(np.outer(eta, b))                     # (., NN)
    # R_ij = sum_mn sx_im sy_in inverse_mn sxi_jm seta_jn
    return np.einsum("im,in,mn,jm,jn->ij", sx, sy, inverse, sxi, seta, optimize=True)
