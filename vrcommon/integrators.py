"""Time integrators of the paper's section III, written once for every user.

* :class:`ZhaiState` -- Zhai's explicit two-step method (W. M. Zhai, "Two simple
  fast integration methods for large-scale dynamic problems in engineering",
  IJNME 39:4199-4214, 1996), the paper's eq. (19)-(21).
* :func:`rk4_step` -- the classical fourth-order Runge-Kutta step, eq. (20).
* :func:`zhai_amplification` / :func:`zhai_stability_limit` -- the linear
  stability analysis of Zhai's method for a damped oscillator.

The contract of :class:`ZhaiState` is predict-then-accept::

    state.predict(dt)          # z_{n+1}, v_{n+1} from z_n, v_n, a_n, a_{n-1}
    a = acceleration(state.z, state.v)   # the equations of motion at t_{n+1}
    state.accept(a)            # a_{n+1} = a; the history shifts by one
"""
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

    ``steps`` counts the steps taken; the first uses psi = phi = 0, i.e. a
    Taylor step, because there is no a_{n-1} yet.
    """

    def __init__(self, z, v, a, psi=ZHAI_PSI, phi=ZHAI_PHI):
        self.z = np.array(z, dtype=float)
        self.v = np.array(v, dtype=float)
        self.a = np.array(a, dtype=float)
        self.a_prev = np.zeros_like(self.a)
        self.psi = float(psi)
        self.phi = float(phi)
        self.steps = 0

    def predict(self, dt):
        """Advance z and v by ``dt`` (s) with eq. (19); a is left for accept()."""
        psi, phi = (0.0, 0.0) if self.steps == 0 else (self.psi, self.phi)
        dt2 = dt * dt
        self.z += self.v * dt + (0.5 + psi) * dt2 * self.a - psi * dt2 * self.a_prev
        self.v += (1.0 + phi) * dt * self.a - phi * dt * self.a_prev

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
