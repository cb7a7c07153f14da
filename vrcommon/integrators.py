"""Time integrators of the paper's section III, written once for every user.

* :class:`ZhaiState` -- Zhai's explicit two-step method (W. M. Zhai, "Two simple
  fast integration methods for large-scale dynamic problems in engineering",
  IJNME 39:4199-4214, 1996), the paper's eq. (19)-(21); its predictor is
  :func:`zhai_update` with the weights of :func:`zhai_weights`.
* :func:`rk4_step` -- the classical fourth-order Runge-Kutta step, eq. (20).
* :func:`zhai_amplification` / :func:`zhai_stability_limit` -- the linear
  stability analysis of Zhai's method for a damped oscillator.

The contract of :class:`ZhaiState` is predict-then-accept::

    state.predict(dt)          # z_{n+1}, v_{n+1} from z_n, v_n, a_n, a_{n-1}
    a = acceleration(state.z, state.v)   # the equations of motion at t_{n+1}
    state.accept(a)            # a_{n+1} = a; the history shifts by one

**Each per-mode update is written once**, as a function of plain arithmetic
(no calls, so numba compiles it unchanged): :func:`zhai_update`,
:func:`exponential_update`, :func:`rk4_affine_update`,
:func:`relaxation_update`. :class:`ZhaiState` and :class:`ExponentialState`
apply them to whole arrays (the vehicle, the pavement's numpy path), the
fused kernels of ``pavement_fmu.kernels`` to one mode at a time.
"""
import math

import numpy as np

from .errors import ParameterError

#: Zhai's parameters psi = phi after the first step (the first step uses 0).
ZHAI_PSI = 0.5
ZHAI_PHI = 0.5


class ZhaiState:
    """Displacement, velocity and acceleration history of Zhai's method.

    Parameters
    ----------
    z, v, a : array_like, same shape
        Displacement, velocity and acceleration at the current time (the
        acceleration from the equations of motion).
    psi, phi : float
        Zhai's parameters used from the second step on (1/2 in the paper).
    a_prev : array_like, optional
        The acceleration a step earlier (default 0: none yet).
    steps : int
        The steps taken (default 0); the first uses psi = phi = 0, i.e. a
        Taylor step, because there is no a_{n-1} yet.
    copy : bool
        False: keep the given float arrays (views of a larger store) rather
        than copies.
    """

    def __init__(self, z, v, a, psi=ZHAI_PSI, phi=ZHAI_PHI, a_prev=None, steps=0, copy=True):
        take = np.array if copy else np.asarray
        self.z = take(z, dtype=float)
        self.v = take(v, dtype=float)
        self.a = take(a, dtype=float)
        self.a_prev = np.zeros_like(self.a) if a_prev is None else take(a_prev, dtype=float)
        self.psi = float(psi)
        self.phi = float(phi)
        self.steps = int(steps)

    def predict(self, dt):
        """Advance z and v by ``dt`` (s) with eq. (19); a is left for accept()."""
        weights = zhai_weights(dt, self.psi, self.phi, first=self.steps == 0)
        self.z, self.v = zhai_update(self.z, self.v, self.a, self.a_prev, dt, *weights)

    def accept(self, a):
        """Store the acceleration at the new time and shift the history."""
        self.a_prev, self.a = self.a, np.array(a, dtype=float)
        self.steps += 1

    def get_state(self):
        """Every array and counter of the integrator, copied."""
        return dict(z=self.z.copy(), v=self.v.copy(), a=self.a.copy(),
                    a_prev=self.a_prev.copy(), steps=self.steps)

    def set_state(self, state):
        """Restore what :meth:`get_state` returned."""
        self.z = np.array(state["z"], dtype=float)
        self.v = np.array(state["v"], dtype=float)
        self.a = np.array(state["a"], dtype=float)
        self.a_prev = np.array(state["a_prev"], dtype=float)
        self.steps = int(state["steps"])


def zhai_weights(dt, psi, phi, first=False):
    """The weights of Zhai's predictor, eq. (19), for a step ``dt`` (s):
    (cz, cz_prev, cv, cv_prev) = ((1/2 + psi) dt^2, psi dt^2, (1 + phi) dt, phi dt)
    (s^2, s^2, s, s), with psi = phi = 0 on the ``first`` step (no a_{n-1}
    yet: a Taylor step)."""
    if first:
        psi = phi = 0.0
    dt2 = dt * dt
    return (0.5 + psi) * dt2, psi * dt2, (1.0 + phi) * dt, phi * dt


def zhai_update(z, v, a, a_prev, dt, cz, cz_prev, cv, cv_prev):
    """Zhai's predictor, eq. (19): z_{n+1}, v_{n+1} from z_n, v_n, a_n, a_{n-1}::

        z_{n+1} = z_n + v_n dt + (1/2 + psi) a_n dt^2 - psi a_{n-1} dt^2
        v_{n+1} = v_n + (1 + phi) a_n dt - phi a_{n-1} dt

    with the weights cz, cz_prev, cv, cv_prev of :func:`zhai_weights`
    (z in m, v in m/s, a in m/s^2, dt in s, or any consistent units). Plain
    arithmetic on arrays or scalars.
    """
    return z + ((v * dt + cz * a) - cz_prev * a_prev), v + (cv * a - cv_prev * a_prev)


def rk4_step(f, t, x, dt):
    """One classical Runge-Kutta step of x' = f(t, x), the paper's eq. (20).

    Parameters
    ----------
    f : callable (t, x) -> array like x
    t : float, time (s); x : ndarray, state; dt : float, step (s)
    """
    k1 = f(t, x)
    k2 = f(t + 0.5 * dt, x + 0.5 * dt * k1)
    k3 = f(t + 0.5 * dt, x + 0.5 * dt * k2)
    k4 = f(t + dt, x + dt * k3)
    return x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def rk4_affine_coefficients(rate, dt):
    """The RK4 step of x' = -rate*x + c, with c frozen over the step, in closed form.

    Classical RK4 applied to this affine ODE reduces exactly to
    ``x_{n+1} = P*x_n + Q*c`` with P = 1 - z + z^2/2 - z^3/6 + z^4/24 and
    Q = dt*(1 - z/2 + z^2/6 - z^3/24), z = rate*dt; the truncated Taylor series
    of the exact solution. Same numbers as :func:`rk4_step` (to round-off),
    two array operations instead of twenty. rate (1/s), dt (s); returns (P, Q).
    """
    z = np.asarray(rate, dtype=float) * dt
    P = 1.0 - z + z ** 2 / 2.0 - z ** 3 / 6.0 + z ** 4 / 24.0
    Q = dt * (1.0 - z / 2.0 + z ** 2 / 6.0 - z ** 3 / 24.0)
    return P, Q


def rk4_affine_update(x, keep, gain, c):
    """x_{n+1} = keep x_n + gain c: the RK4 step of x' = -rate x + c with c
    frozen over the step, keep = P and gain = Q (times whatever scales c) of
    :func:`rk4_affine_coefficients`. Plain arithmetic on arrays or scalars."""
    return x * keep + gain * c


def zhai_amplification(omega_dt, zeta=0.0, psi=ZHAI_PSI, phi=ZHAI_PHI):
    """Amplification matrix of Zhai's method for z'' + 2 zeta w z' + w^2 z = 0.

    The state is (z_n, v_n*dt, a_n*dt^2, a_{n-1}*dt^2); ``omega_dt`` = w*dt.
    The method is stable when the spectral radius is <= 1.
    """
    w2 = omega_dt ** 2
    c = 2.0 * zeta * omega_dt
    # z_{n+1}, v_{n+1} dt as rows acting on the state
    z_row = np.array([1.0, 1.0, 0.5 + psi, -psi])
    v_row = np.array([0.0, 1.0, 1.0 + phi, -phi])
    a_row = -w2 * z_row - c * v_row
    return np.array([z_row, v_row, a_row, [0.0, 0.0, 1.0, 0.0]])


def zhai_stability_limit(zeta=0.0, psi=ZHAI_PSI, phi=ZHAI_PHI):
    """Largest w*dt for which Zhai's method is stable at damping ratio ``zeta``.

    Found by bisection on the spectral radius of :func:`zhai_amplification`
    (2.0 for zeta = 0 with psi = phi = 1/2).
    """
    def stable(x):
        rho = np.max(np.abs(np.linalg.eigvals(zhai_amplification(x, zeta, psi, phi))))
        return rho <= 1.0 + 1e-12

    lo, hi = 1e-6, 4.0
    while not stable(lo):
        lo /= 2.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return lo


def check_stable_step(model, dt, what="dt"):
    """Refuse a step (s) above the stability limit of the model's fastest mode.

    ``model`` has ``max_stable_step()`` (Vehicle, Pavement). Raises
    ParameterError naming the parameter and the largest stable step.
    """
    limit = model.max_stable_step()
    if dt > limit:
        raise ParameterError(f"parameter {what}={dt!r} s is above the stability limit of "
                             f"Zhai's method for the fastest mode of the "
                             f"{type(model).__name__.lower()}: largest stable step {limit:.6g} s")


# -- exponential integration of linear oscillators ------------------------------------------
def relaxation_coefficients(rate, dt):
    """Exact step of x' = -rate x + g(t) with g linear over the step.

    x_{n+1} = E x_n + W0 g_n + W1 g_{n+1} with E = exp(-z), z = rate dt,
    W0 = dt (phi1(-z) - phi2(-z)), W1 = dt phi2(-z) (trapezoidal weights
    dt/2, dt/2 as z -> 0). rate (1/s, array), dt (s); returns (E, W0, W1).
    The exponential integrator advances the hereditary variables with it,
    g from the strain at both ends of the step: unlike U held at U_n (eq. 20),
    a strain oscillating at the step's Nyquist frequency then averages out
    instead of feeding the modes back with a one-step lag (which makes the
    modes with omega dt near pi unstable; docs/PERFORMANCE.md).
    """
    z = -np.asarray(rate, dtype=float) * dt
    phi = _phi(z.astype(complex))
    phi1, phi2 = phi[1].real, phi[2].real
    return phi[0].real, dt * (phi1 - phi2), dt * phi2


def relaxation_update(x, e, w0, w1, g0, g1):
    """x_{n+1} = E x_n + W0 g_n + W1 g_{n+1}, the exact step of
    :func:`relaxation_coefficients` (E, W0, W1) for the forcing g_n, g_{n+1}
    at the ends of the step. Plain arithmetic on arrays or scalars."""
    return x * e + (w0 * g0 + w1 * g1)


def oscillator_propagator(mass, damping, stiffness, dt):
    """Exact one-step map of linear oscillators m z'' + c z' + k z = f(t).

    Over [t_n, t_n + dt] the force is taken linear, f(t_n + s dt) = f_n + s df
    (0 <= s <= 1); with df = f_n - f_{n-1} that is the linear extrapolation of
    the last two values (the exponential time differencing scheme ETD2), with
    df = 0 the force held (ETD1). Then, exactly,

        z_{n+1} = P[0] z_n + P[1] v_n + P[2] f_n + P[3] df
        v_{n+1} = P[4] z_n + P[5] v_n + P[6] f_n + P[7] df

    mass (kg), damping (N s/m), stiffness (N/m, > 0): arrays or scalars that
    broadcast; dt (s). Returns P, shape (8,) + the broadcast shape.

    With y = (z, v) and A = [[0, 1], [-k/m, -c/m]], the step is
    y_{n+1} = e^{A dt} y_n + dt phi1(A dt) e2 f_n/m + dt phi2(A dt) e2 df/m,
    phi1(x) = (e^x - 1)/x, phi2(x) = (e^x - 1 - x)/x^2. Damping ratios below
    1/2 (every plate mode: 0.0085 at most) take the closed form through the
    eigenvalue z = (-zeta + i sqrt(1 - zeta^2)) omega dt of A dt, phi_k(z) by
    its series for |z| < 1 -- fast and accurate for any omega dt; the rest
    (heavily damped) the matrix exponential of the system augmented with the
    force and its slope (scipy.linalg.expm, batched). P[4], P[5], P[6] follow
    from P[0], P[1] (:func:`propagator_velocity_row`). tests/test_kernels.py
    checks both branches against the closed-form forced responses.
    """
    m, c, k = np.broadcast_arrays(*(np.asarray(q, dtype=float) for q in (mass, damping, stiffness)))
    shape = m.shape
    m, c, k = (q.ravel() for q in (m, c, k))
    if np.any(k <= 0) or np.any(m <= 0) or np.any(c < 0):
        raise ParameterError("oscillator_propagator needs mass > 0, stiffness > 0, damping >= 0")
    P = np.empty((8, m.size))
    light = c * c < k * m                     # zeta < 1/2: 4 zeta^2 k m = c^2
    for rows, fill in ((light, _light_propagator), (~light, _expm_propagator)):
        if rows.any():
            P[:, rows] = fill(m[rows], c[rows], k[rows], dt)
    inverse_mass = 1.0 / m
    P[4], P[5], P[6] = propagator_velocity_row(P[0], P[1], k, inverse_mass, c * inverse_mass)
    return P.reshape((8,) + shape)


def _phi(z):
    """phi0, phi1, phi2 of complex z: the series below |z| = 1, else the
    definitions (cancellation bounded by e there)."""
    small = np.abs(z) < 1.0
    phi = [np.empty_like(z) for _ in range(3)]
    if small.any():
        zs = z[small]
        for k in range(3):
            # sum_j z^j / (j + k)!, 22 terms: |z|^22 / 22! < 1e-21
            acc = np.full_like(zs, 1.0 / math.factorial(21 + k))
            for j in range(20, -1, -1):
                acc = acc * zs + 1.0 / math.factorial(j + k)
            phi[k][small] = acc
    large = ~small
    if large.any():
        zl = z[large]
        e = np.exp(zl)
        phi[0][large] = e
        phi[1][large] = (e - 1.0) / zl
        phi[2][large] = (phi[1][large] - 1.0) / zl
    return phi


def _light_propagator(m, c, k, dt):
    """Rows 0, 1, 2, 3, 7 of the propagator for zeta < 1/2, closed form.

    A dt has eigenvalues -a +- i b (a = c dt / 2m, b = omega_d dt); for a
    function F, F(A dt) = alpha A dt + beta I with alpha = Im F(z)/b and
    beta = Re F(z) + a Im F(z)/b, z = -a + i b.
    """
    a = c * dt / (2.0 * m)
    b = np.sqrt(k / m - (c / (2.0 * m)) ** 2) * dt
    phi = _phi(-a + 1j * b)
    alpha = [f.imag / b for f in phi]
    beta = [f.real + a * al for f, al in zip(phi, alpha)]
    P = np.zeros((8, m.size))
    P[0] = beta[0]
    P[1] = alpha[0] * dt
    P[2] = alpha[1] * dt * dt / m
    P[3] = alpha[2] * dt * dt / m
    P[7] = (beta[2] - 2.0 * a * alpha[2]) * dt / m
    return P


def _expm_propagator(m, c, k, dt):
    """Rows 0, 1, 2, 3, 7 of the propagator by the matrix exponential of the
    augmented system, any damping: state (r z, dt v, g, g') in time s = t/dt,
    r = omega dt, g = f dt^2/m."""
    from scipy.linalg import expm

    r = np.sqrt(k / m) * dt
    aug = np.zeros((m.size, 4, 4))
    aug[:, 0, 1] = r
    aug[:, 1, 0] = -r
    aug[:, 1, 1] = -c * dt / m
    aug[:, 1, 2] = 1.0
    aug[:, 2, 3] = 1.0
    E = expm(aug)
    g = dt * dt / m
    P = np.zeros((8, m.size))
    P[0], P[1] = E[:, 0, 0], E[:, 0, 1] * dt / r
    P[2], P[3] = E[:, 0, 2] * g / r, E[:, 0, 3] * g / r
    P[7] = E[:, 1, 3] * g / dt
    return P


def propagator_velocity_row(p0, p1, stiffness, inverse_mass, damping_rate):
    """(P[4], P[5], P[6]) of :func:`oscillator_propagator` from P[0], P[1].

    Exact identities: the step matrix commutes with the system matrix
    [[0, 1], [-k/m, -c/m]], so P4 = -(k/m) P1 and P5 = P0 - (c/m) P1; and
    v stays 0 at the static solution z = f/k, so P6 = P1/m. inverse_mass = 1/m,
    damping_rate = c/m. Plain arithmetic: the fused kernels use it to keep
    five of the eight coefficients in memory, not eight.
    """
    return -(stiffness * inverse_mass) * p1, p0 - damping_rate * p1, p1 * inverse_mass


def oscillator_acceleration(z, v, f, mass, damping, stiffness):
    """(f - c v - k z) / m: the acceleration of m z'' + c z' + k z = f."""
    return (f - damping * v - stiffness * z) / mass


def exponential_update(z, v, f, f_prev, hold, p0, p1, p2, p3, p4, p5, p6, p7):
    """z_{n+1}, v_{n+1} from the propagator P of :func:`oscillator_propagator`
    (ETD2): the force linear over the step with the slope df = f_n - f_{n-1}
    times ``hold``, 1, or 0 on the first step (the force held: no f_{n-1}
    yet). Plain arithmetic on arrays or scalars.
    """
    df = (f - f_prev) * hold
    return (((p0 * z + p1 * v) + p2 * f) + p3 * df,
            ((p4 * z + p5 * v) + p6 * f) + p7 * df)


class ExponentialState:
    """Exponential (ETD2) integration of linear oscillators with an explicit force.

    m z'' + c z' + k z = f: the linear part is integrated exactly over each
    step (:func:`oscillator_propagator`), the force f -- whatever the model
    does not put in k and c: loads, nonlinear and hereditary forces -- is
    taken linear over the step through f_{n-1} and f_n (held at f_n on the
    first step, like Zhai's psi = phi = 0 start). Second order in dt, and no
    stability limit from k and c: the step is limited only by how fast f
    varies and by the explicit feedback of f on z.

    The contract is predict-then-accept, as :class:`ZhaiState`::

        state.predict(dt)            # z_{n+1}, v_{n+1} from z_n, v_n, f_n, f_{n-1}
        state.accept(f)              # f_{n+1}, from the model at the new state

    Parameters
    ----------
    z, v, f : array_like, same shape; mass, damping : float; stiffness : array_like
    f_prev : array_like, optional
        The force a step earlier (default f: none yet).
    steps : int
        The steps taken (default 0; the first holds the force).
    copy : bool
        False: keep the given float arrays (views of a larger store) rather
        than copies.
    """

    def __init__(self, z, v, f, mass, damping, stiffness, f_prev=None, steps=0, copy=True):
        take = np.array if copy else np.asarray
        self.z = take(z, dtype=float)
        self.v = take(v, dtype=float)
        self.f = take(f, dtype=float)
        self.f_prev = self.f.copy() if f_prev is None else take(f_prev, dtype=float)
        self.mass = mass
        self.damping = damping
        self.stiffness = stiffness
        self.steps = int(steps)
        self._cache = (None, None)

    def propagator(self, dt):
        """:func:`oscillator_propagator` for this state's oscillators, cached per dt."""
        if self._cache[0] != dt:
            self._cache = (dt, oscillator_propagator(self.mass, self.damping, self.stiffness, dt))
        return self._cache[1]

    def predict(self, dt):
        """Advance z and v by ``dt`` (s); f is left for accept()."""
        P = self.propagator(dt)
        hold = 0.0 if self.steps == 0 else 1.0
        self.z, self.v = exponential_update(self.z, self.v, self.f, self.f_prev, hold, *P)

    def accept(self, f):
        """Store the force at the new time and shift the history."""
        self.f_prev, self.f = self.f, np.array(f, dtype=float)
        self.steps += 1

    @property
    def a(self):
        """Acceleration (f - c v - k z)/m at the current time."""
        return oscillator_acceleration(self.z, self.v, self.f, self.mass, self.damping,
                                       self.stiffness)

    def get_state(self):
        return dict(z=self.z.copy(), v=self.v.copy(), f=self.f.copy(),
                    f_prev=self.f_prev.copy(), steps=self.steps)

    def set_state(self, state):
        self.z = np.array(state["z"], dtype=float)
        self.v = np.array(state["v"], dtype=float)
        self.f = np.array(state["f"], dtype=float)
        self.f_prev = np.array(state["f_prev"], dtype=float)
        self.steps = int(state["steps"])
