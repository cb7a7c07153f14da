"""Modal equations of the pavement, the paper's eq. (9)-(17).

Deflection ``w(x, y, t) = sum_mn U_mn(t) sin(a_m x) sin(b_n y)`` (m, down
positive, measured from the plate's equilibrium under its own weight), with
a_m = m pi / L, b_n = n pi / B. Per mode (diagonal Galerkin, eq. 11/15):

    M U'' + C U' + K1 U + K2 U^2 + K3 U^3 + X1 + X2 = R
    X1' = -alpha X1 - A alpha G,  X2' = -beta X2 - B beta G,     (eq. 14)
    G = A1 U + A2 U^2 + A3 U^3

Every modal array has shape (NM, NN). The sine products are separable, so
evaluating w at the tires and projecting the tire forces are two small
matrix products, never a loop over modes.
"""
import numpy as np

from vrcommon.errors import SimulationError
from vrcommon.integrators import ZhaiState, rk4_affine_coefficients, zhai_stability_limit
from .params import PavementParams
from .plate import burgers_relaxation, plate_section
from .road import RoadProfile


def _odd_sine_cube_integral(k, length):
    """int_0^length sin^3(k pi s / length) ds: 4 length / (3 k pi) for odd k, else 0."""
    return np.where(k % 2 == 1, 4.0 * length / (3.0 * np.pi * k), 0.0)


class Pavement:
    """Modal plate model and its state (Zhai for U, RK4 for X1, X2).

    Parameters
    ----------
    params : PavementParams
    """

    def __init__(self, params=None):
        self.params = p = params if params is not None else PavementParams()
        self.road = RoadProfile.from_params(p)
        self.section = s = plate_section(p.h1, p.h2, p.E1, p.E2, p.nu1, p.nu2, p.rho1, p.rho2)
        m = np.arange(1, p.NM + 1)
        n = np.arange(1, p.NN + 1)
        self.wavenumber_x = m * np.pi / p.L          # 1/m, shape (NM,)
        self.wavenumber_y = n * np.pi / p.B          # 1/m, shape (NN,)
        a2 = self.wavenumber_x[:, None] ** 2
        b2 = self.wavenumber_y[None, :] ** 2
        k4 = (a2 + b2) ** 2
        area4 = p.L * p.B / 4.0                      # int sin^2 sin^2 dA (m^2)
        area_quartic = 9.0 * p.L * p.B / 64.0        # int sin^4 sin^4 dA (m^2)
        cube = (_odd_sine_cube_integral(m, p.L)[:, None]
                * _odd_sine_cube_integral(n, p.B)[None, :])   # int sin^3 sin^3 dA (m^2)
        shear1 = s.q1 * (1.0 - p.nu1) / 2.0          # asphalt shear modulus G1 (Pa)

        #: modal mass (kg) and damping (N s/m), the same for every mode
        self.modal_mass = area4 * s.rho_h
        self.modal_damping = area4 * p.C
        #: linear modal stiffness (N/m): D k^4 plus the foundation, "D1 + LB/4 K"
        self.modal_stiffness = area4 * (s.bending_stiffness * k4 + p.K)
        #: quadratic (N/m^2) and cubic (N/m^3) modal stiffness, diagonal Galerkin
        quad_plate = (s.q1 * p.beta5 * s.i3_asphalt * cube
                      * (a2 ** 3 + b2 ** 3 + p.nu1 * a2 * b2 * (a2 + b2)))
        cubic_plate = (area_quartic * p.beta6 * s.i4_asphalt
                       * (s.q1 * (a2 ** 4 + b2 ** 4 + p.nu1 * a2 * b2 * (a2 ** 2 + b2 ** 2))
                          + 16.0 * shear1 * a2 ** 2 * b2 ** 2))
        self.modal_stiffness2 = quad_plate
        self.modal_stiffness3 = cubic_plate + area_quartic * p.beta7 * p.K
        #: asphalt share per unit modulus (m^2, m, 1/m): G = A1 U + A2 U^2 + A3 U^3
        self.hereditary_coef = (area4 * k4 * s.d_asphalt / p.E1,
                                quad_plate / p.E1, cubic_plate / p.E1)
        A, alpha, B, beta = burgers_relaxation(p.E1, p.E3, p.eta2, p.eta3)
        self.burgers = dict(A=A, alpha=alpha, B=B, beta=beta)
        self._relax_rate = np.array([alpha, beta])[:, None, None]
        self._relax_gain = np.array([A * alpha, B * beta])[:, None, None]
        shape = (p.NM, p.NN)
        self.state = ZhaiState(np.zeros(shape), np.zeros(shape), np.zeros(shape))
        #: hereditary internal variables X1, X2 (N), stacked: shape (2, NM, NN)
        self.internal = np.zeros((2,) + shape)
        self._rk4_cache = (None, None, None)
        self._shape_cache = (None, None, None, None)

    # -- stiffness and stability ---------------------------------------------
    @property
    def mode_count(self):
        return self.params.NM * self.params.NN

    def natural_frequencies(self):
        """Linear undamped modal angular frequencies (rad/s), shape (NM, NN)."""
        return np.sqrt(self.modal_stiffness / self.modal_mass)

    def max_stable_step(self):
        """Largest Zhai step (s) for the highest linear mode, damping included."""
        omega = self.natural_frequencies()
        omega_max = omega.max()
        zeta = self.modal_damping / (2.0 * self.modal_mass * omega_max)
        return zhai_stability_limit(zeta) / omega_max

    # -- shapes ----------------------------------------------------------------
    def mode_shapes(self, x, y):
        """sin(a_m x_i), shape (4, NM), and sin(b_n y_i), shape (4, NN)."""
        p = self.params
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        cx, cy, sx, sy = self._shape_cache
        if cx is not None and np.array_equal(cx, x) and np.array_equal(cy, y):
            return sx, sy
        off = (x < 0) | (x > p.L) | (y < 0) | (y > p.B) | ~np.isfinite(x) | ~np.isfinite(y)
        if off.any():
            i = int(np.flatnonzero(off)[0])
            raise SimulationError(f"tire {i + 1} at (x, y) = ({x[i]:.6g}, {y[i]:.6g}) m is off "
                                  f"the plate [0, {p.L:g}] x [0, {p.B:g}] m")
        sx = np.sin(np.outer(x, self.wavenumber_x))
        sy = np.sin(np.outer(y, self.wavenumber_y))
        self._shape_cache = (x.copy(), y.copy(), sx, sy)
        return sx, sy

    def modal_load(self, force, x, y):
        """R_mn = sum_s F_s sin(a_m x_s) sin(b_n y_s) (N), eq. (11)."""
        sx, sy = self.mode_shapes(x, y)
        return sx.T @ (np.asarray(force, dtype=float)[:, None] * sy)

    def deflection(self, x, y, U=None, V=None):
        """w and dw/dt (m, m/s, down positive) at the points (x_i, y_i)."""
        U = self.state.z if U is None else U
        V = self.state.v if V is None else V
        sx, sy = self.mode_shapes(x, y)
        return ((sx @ U) * sy).sum(axis=1), ((sx @ V) * sy).sum(axis=1)

    def contact(self, x, y, vx):
        """Road surface under the tires: elevation zc (m, up), its rate vzc (m/s)
        and the deflection w (m, down).

        zc = r(x) - w; vzc = r'(x) vx - dw/dt, with the partial dw/dt of the
        paper (the convective term w_x vx is left out, see docs/MODEL.md).
        """
        w, w_rate = self.deflection(x, y)
        r, r_rate = self.road.rigid_surface(x, vx)
        return r - w, r_rate - w_rate, w

    # -- modal dynamics --------------------------------------------------------
    def hereditary_strain(self, U):
        """G = A1 U + A2 U^2 + A3 U^3, the asphalt strain measure per mode (m^2 ... )."""
        a1, a2, a3 = self.hereditary_coef
        return U * (a1 + U * (a2 + U * a3))

    def internal_force(self, U):
        """K1 U + K2 U^2 + K3 U^3 (N)."""
        return U * (self.modal_stiffness + U * (self.modal_stiffness2 + U * self.modal_stiffness3))

    def acceleration(self, U, V, internal, load):
        """Modal accelerations (m/s^2), eq. (15) solved for U''."""
        hereditary = internal[0] + internal[1] if self.params.viscoelastic else 0.0
        return (load - self.modal_damping * V - self.internal_force(U) - hereditary) / self.modal_mass

    def static_deflection(self, load):
        """Modal amplitudes U (m) at rest under modal loads R (N), instantaneous
        moduli and X = 0: K1 U + K2 U^2 + K3 U^3 = R, Newton per mode."""
        U = load / self.modal_stiffness
        for _ in range(50):
            residual = self.internal_force(U) - load
            slope = self.modal_stiffness + U * (2.0 * self.modal_stiffness2 + 3.0 * U * self.modal_stiffness3)
            step = residual / slope
            U = U - step
            if np.all(np.abs(step) <= 1e-15 * (np.abs(U) + 1e-300)):
                break
        return U

    def internal_rate(self, internal, strain):
        """dX/dt of eq. (14) for internal variables X (2, NM, NN) and strain G."""
        return -self._relax_rate * internal - self._relax_gain * strain

    def _rk4_coefficients(self, dt):
        if self._rk4_cache[0] != dt:
            P, Q = rk4_affine_coefficients(self._relax_rate, dt)
            self._rk4_cache = (dt, P, -Q * self._relax_gain)
        return self._rk4_cache[1:]

    # -- time stepping ---------------------------------------------------------
    def start(self, force, x, y, static=True):
        """Initial state under tire forces (N) at (x, y) (m).

        ``static``: start at rest in static equilibrium under those forces
        (zero when the forces are zero); else from U = 0. X1 = X2 = 0: no
        strain history before t = 0. The acceleration comes from eq. (15).
        """
        load = self.modal_load(force, x, y)
        shape = load.shape
        U = self.static_deflection(load) if static else np.zeros(shape)
        V = np.zeros(shape)
        self.internal = np.zeros((2,) + shape)
        self.state = ZhaiState(U, V, self.acceleration(U, V, self.internal, load))

    def predict(self, dt):
        """Advance X1, X2 by RK4 with U held at U_n, then U, U' by Zhai (s)."""
        if self.params.viscoelastic:
            # RK4 of eq. (16) with U frozen at U_n is affine in X: closed form
            keep, gain = self._rk4_coefficients(dt)
            strain = self.hereditary_strain(self.state.z)
            self.internal *= keep
            self.internal += gain * strain
        self.state.predict(dt)

    def accept(self, force, x, y):
        """Finish a step with the tire forces (N) at (x, y) (m) at its end."""
        load = self.modal_load(force, x, y)
        self.state.accept(self.acceleration(self.state.z, self.state.v, self.internal, load))

    def get_state(self):
        return dict(zhai=self.state.get_state(), internal=self.internal.copy())

    def set_state(self, state):
        self.state.set_state(state["zhai"])
        self.internal = np.array(state["internal"], dtype=float)
