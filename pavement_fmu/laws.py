"""Per-mode laws of the pavement's modal equations, eq. (10)-(15): one function each.

Plain arithmetic, no calls (numba compiles each unchanged): the numpy path
of :class:`pavement_fmu.model.Pavement` applies them to whole (NM, NN)
arrays, the fused passes of :mod:`pavement_fmu.kernels` to one mode at a
time. Both import them from here, so neither imports the other's module
for them and the equations are written once.
"""


def cubic_force(u, c1, c2, c3):
    """c1 U + c2 U^2 + c3 U^3 by Horner: the internal force K1 U + K2 U^2 + K3 U^3
    (N) with the modal stiffnesses, the hereditary strain G (eq. 14) with A1..A3."""
    return u * (c1 + u * (c2 + u * c3))


def restoring_force(u, v, hereditary, damping, k1, k2, k3):
    """Every modal force of eq. (15) but inertia and load, on the right-hand side:
    -(C U' + K1 U + K2 U^2 + K3 U^3) - (X1 + X2) (N)."""
    return -(damping * v + u * (k1 + u * (k2 + u * k3))) - hereditary


def nonlinear_force(u, hereditary, k2, k3):
    """The part of :func:`restoring_force` outside the linear oscillator
    M U'' + C U' + K1 U: -(K2 U^2 + K3 U^3) - (X1 + X2) (N); the exponential
    integrator takes it (plus the load) explicitly."""
    return -(u * (u * (k2 + u * k3))) - hereditary


def modal_force(load, nonlinear):
    """Eq. (15) with the linear oscillator M U'' + C U' + K1 U on the left: the
    force on it, R + nonlinear force (N), which the exponential integrator
    takes explicitly."""
    return load + nonlinear


def modal_acceleration(load, restoring, inverse_mass):
    """Eq. (15) solved for U'' (m/s^2): (R + restoring force) / M, with 1/M given
    (a product: a division per mode would cost more than the rest of the step)."""
    return (load + restoring) * inverse_mass


def modal_coefficients(a2, b2, s3x, s3y, c):
    """Modal coefficients of mode (m, n), eq. (10)-(13), diagonal Galerkin.

    a2 = a_m^2, b2 = b_n^2 (1/m^2); s3x = S3(m, L), s3y = S3(n, B) (m), the
    sine-cube integrals; c = Pavement.coefficient_constants. Returns
    (K1, K2, K3, A1, A2, A3): the linear (N/m), quadratic (N/m^2) and cubic
    (N/m^3) modal stiffnesses and the asphalt's share per unit modulus
    G = A1 U + A2 U^2 + A3 U^3 of the hereditary term (docs/MODEL.md 3.2-3.3):

        K1 = LB/4 (D k^4 + K),  k^2 = a^2 + b^2
        K2 = Q1 beta5 I3 [a^6 + b^6 + nu1 a^2 b^2 (a^2 + b^2)] S3(m,L) S3(n,B)
        K3 = 9LB/64 {beta6 I4 [Q1 (a^8 + b^8 + nu1 a^2 b^2 (a^4 + b^4)) + 16 G1 a^4 b^4] + beta7 K}
        A1 = LB/4 k^4 D_asphalt / E1,  A2 = K2 / E1,  A3 = (K3 - 9LB/64 beta7 K) / E1

    The numpy path evaluates it on (NM, 1) x (1, NN) arrays once; the fused
    kernels evaluate it per mode from the row and column factors, so they
    read no coefficient arrays.
    """
    (area4, bending, foundation, quad_c, cubic_c, q1, nu1, shear16, foundation3, asphalt_c,
     inv_e1) = c
    k2 = a2 + b2
    k4 = k2 * k2
    ab = a2 * b2
    a4 = a2 * a2
    b4 = b2 * b2
    quad = quad_c * (s3x * s3y) * ((a4 * a2 + b4 * b2) + nu1 * ab * k2)
    cubic = cubic_c * (q1 * ((a4 * a4 + b4 * b4) + nu1 * ab * (a4 + b4)) + shear16 * (ab * ab))
    return (area4 * (bending * k4 + foundation), quad, cubic + foundation3,
            asphalt_c * k4, quad * inv_e1, cubic * inv_e1)
