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

The per-mode laws are the functions of :mod:`pavement_fmu.laws`
(:func:`~pavement_fmu.laws.modal_coefficients`, :func:`~pavement_fmu.laws.cubic_force`,
:func:`~pavement_fmu.laws.restoring_force`, :func:`~pavement_fmu.laws.nonlinear_force`,
:func:`~pavement_fmu.laws.modal_force`, :func:`~pavement_fmu.laws.modal_acceleration`)
and the integrators' per-mode updates those of :mod:`vrcommon.integrators`:
plain arithmetic that the numpy path applies to whole arrays and the fused
kernels of :mod:`pavement_fmu.kernels` compile for one mode at a time, so
the equations are written once.

:class:`Pavement` owns the model and its state: it builds the state
(``start``, ``set_state``) and hands it whole to a stepper, which keeps it
between resets, steps it and gives it back (``state``, ``get_state``), by
the written contract :class:`ModeStepper`. The steppers are
:class:`NumpyModes`, this module's numpy path and the readable reference,
and, with ``fast_kernel`` (default), :class:`pavement_fmu.kernels.FusedModes`,
one pass over the modes per step, tested equal to the numpy path
(``tests/test_kernels.py::test_fused_kernel_equals_the_numpy_path_*``).
"""
from typing import Protocol

import numpy as np

from vrcommon.errors import ParameterError, SimulationError
from vrcommon.integrators import (ZHAI_PHI, ZHAI_PSI, ExponentialState, ZhaiState,
                                  relaxation_coefficients, relaxation_update,
                                  rk4_affine_coefficients, rk4_affine_update,
                                  zhai_stability_limit)
from .fatigue import damage_along_line
from .laws import (cubic_force, modal_acceleration, modal_coefficients, modal_force,
                   nonlinear_force, restoring_force)
from .params import EXPONENTIAL, PavementParams
from .patch import patch_factors
from .plate import burgers_relaxation, plate_section
from .road import make_road
from .tail import StaticTail


#: the multiples j and i B of the angle in _mode_sines' blocks, per (count, block)
_SINE_MULTIPLES = {}


def _mode_sines(positions, base, count, block=64, kernel=None):
    """sin(k base p) for k = 1..count at each position p: shape (len(p), count).

    Positions that coincide (tires side by side share x) are evaluated once,
    and long series by angle addition in blocks, sin((i B + j) t) =
    sin(i B t) cos(j t) + cos(i B t) sin(j t): 2 (B + count/B) sines and
    cosines per position instead of count, to a few ulp. ``kernel``: the
    compiled twin of the block sum (pavement_fmu.kernels.block_sines, the
    same operations: tested bit-identical), else numpy.
    """
    unique, index = [], []
    for value in np.asarray(positions, dtype=float).tolist():
        if value not in unique:
            unique.append(value)
        index.append(unique.index(value))
    theta = np.array(unique)[:, None] * base
    if count <= 4 * block:
        return np.sin(theta * np.arange(1, count + 1))[index]
    multiples = _SINE_MULTIPLES.get((count, block))
    if multiples is None:
        # j = 0..B-1, then i B for i = 0..count/B: one sine and one cosine call
        multiples = np.concatenate([np.arange(block), np.arange((count + block) // block) * block])
        _SINE_MULTIPLES[(count, block)] = multiples = multiples.astype(float)
    if kernel is not None:
        out = np.empty((len(unique), count))
        kernel(theta[:, 0], multiples, block, out)
        return out[index]
    angles = theta * multiples
    sines, cosines = np.sin(angles), np.cos(angles)
    sj, si = sines[:, :block], sines[:, block:]
    cj, ci = cosines[:, :block], cosines[:, block:]
    s = si[:, :, None] * cj[:, None, :] + ci[:, :, None] * sj[:, None, :]
    return s.reshape(len(unique), -1)[:, 1:count + 1][index]


def _odd_sine_cube_integral(k, length):
    """int_0^length sin^3(k pi s / length) ds: 4 length / (3 k pi) for odd k, else 0."""
    return np.where(k % 2 == 1, 4.0 * length / (3.0 * np.pi * k), 0.0)


#: the strain outputs of a pavement without ``strain`` (Pavement.strain_outputs)
NO_STRAIN_OUTPUTS = np.zeros(12)
NO_STRAIN_OUTPUTS.flags.writeable = False
#: the tires of one vehicle: a pavement loaded by N vehicles has TIRES_PER_VEHICLE * N
TIRES_PER_VEHICLE = 4
#: the most sines along x that Pavement.expect_positions computes ahead (1 MB)
AHEAD_VALUES = 1 << 17


class Pavement:
    """Modal plate model and its state (Zhai for U, RK4 for X1, X2; or the
    exponential integrator), stepped by a :class:`ModeStepper`.

    Parameters
    ----------
    params : PavementParams
    tires : int
        The tires that load it (4 per vehicle; default one vehicle). Tire
        4 k + i is tire i of vehicle k (0-based k), and takes the contact
        patch ``patch_a{i}`` x ``patch_b{i}``: the patch parameters are per
        tire of a vehicle.
    """

    def __init__(self, params=None, tires=TIRES_PER_VEHICLE):
        self.params = p = params if params is not None else PavementParams()
        if tires < TIRES_PER_VEHICLE or tires % TIRES_PER_VEHICLE:
            raise ParameterError(f"a pavement is loaded by {TIRES_PER_VEHICLE} tires per "
                                 f"vehicle, not {tires}")
        if p.strain and tires != TIRES_PER_VEHICLE:
            raise ParameterError("strain = true is for one vehicle only (the strain gauge's "
                                 "tables are for four tires)")
        #: the tires that load the plate (4 per vehicle)
        self.tire_count = tires
        vehicles = tires // TIRES_PER_VEHICLE
        self.road = make_road(p)
        self.section = s = plate_section(p.h1, p.h2, p.E1, p.E2, p.nu1, p.nu2, p.rho1, p.rho2)
        m = np.arange(1, p.NM + 1)
        n = np.arange(1, p.NN + 1)
        self.wavenumber_x = m * np.pi / p.L          # 1/m, shape (NM,)
        self.wavenumber_y = n * np.pi / p.B          # 1/m, shape (NN,)
        area4 = p.L * p.B / 4.0                      # int sin^2 sin^2 dA (m^2)
        area_quartic = 9.0 * p.L * p.B / 64.0        # int sin^4 sin^4 dA (m^2)
        shear1 = s.q1 * (1.0 - p.nu1) / 2.0          # asphalt shear modulus G1 (Pa)
        #: the scalars of modal_coefficients
        self.coefficient_constants = (
            area4, s.bending_stiffness, p.K, s.q1 * p.beta5 * s.i3_asphalt,
            area_quartic * p.beta6 * s.i4_asphalt, s.q1, p.nu1, 16.0 * shear1,
            area_quartic * p.beta7 * p.K, area4 * s.d_asphalt / p.E1, 1.0 / p.E1)
        #: row factors (a_m^2, S3(m, L)), shape (2, NM), and column factors
        #: (b_n^2, S3(n, B)), shape (2, NN), of modal_coefficients
        self.row_factors = np.array([self.wavenumber_x ** 2, _odd_sine_cube_integral(m, p.L)])
        self.col_factors = np.array([self.wavenumber_y ** 2, _odd_sine_cube_integral(n, p.B)])
        (K1, K2, K3, A1, A2, A3) = modal_coefficients(
            self.row_factors[0][:, None], self.col_factors[0][None, :],
            self.row_factors[1][:, None], self.col_factors[1][None, :],
            self.coefficient_constants)

        #: modal mass (kg) and damping (N s/m), the same for every mode
        self.modal_mass = area4 * s.rho_h
        self.inverse_mass = 1.0 / self.modal_mass
        self.modal_damping = area4 * p.C
        #: linear modal stiffness (N/m): D k^4 plus the foundation, "D1 + LB/4 K"
        self.modal_stiffness = K1
        #: quadratic (N/m^2) and cubic (N/m^3) modal stiffness, diagonal Galerkin
        self.modal_stiffness2 = K2
        self.modal_stiffness3 = K3
        #: asphalt share per unit modulus (m^2, m, 1/m): G = A1 U + A2 U^2 + A3 U^3
        self.hereditary_coef = (A1, A2, A3)
        A, alpha, B, beta = burgers_relaxation(p.E1, p.E3, p.eta2, p.eta3)
        self.burgers = dict(A=A, alpha=alpha, B=B, beta=beta)
        self._relax_rate = np.array([alpha, beta])[:, None, None]
        self._relax_gain = np.array([A * alpha, B * beta])[:, None, None]
        self.exponential = p.integrator == EXPONENTIAL
        #: Zhai's psi, phi from the second step on (eq. 19)
        self.zhai_parameters = (ZHAI_PSI, ZHAI_PHI)
        self._rk4_cache = (None, None, None)
        self._dt = 0.0                      # the step being taken (s)
        self._relax_cache = (None, None, None, None)
        #: ((x bytes, patch sines, point sines), (y bytes, ...)) of the last positions
        self._shape_cache = ((None, None, None), (None, None, None))
        #: {x bytes + y bytes: (patch sines, point sines) along x} of the
        #: positions of coming steps (expect_positions)
        self._shapes_ahead = {}
        #: contact patches a x b (m), shape (tires,) each, and their modal factors
        #: (tires, NM), (tires, NN) on the sines at the tires, or None for point
        #: loads (pavement_fmu.patch: R_mn and the patch-mean deflection)
        self.patch_size = (np.tile([p.patch_a1, p.patch_a2, p.patch_a3, p.patch_a4], vehicles),
                           np.tile([p.patch_b1, p.patch_b2, p.patch_b3, p.patch_b4], vehicles))
        self.patch_factors = None
        if np.any(self.patch_size[0] > 0) or np.any(self.patch_size[1] > 0):
            self.patch_factors = (patch_factors(self.wavenumber_x, self.patch_size[0]),
                                  patch_factors(self.wavenumber_y, self.patch_size[1]))
        compiled = None
        if p.fast_kernel:
            from . import kernels
            if kernels.available():
                compiled = kernels
            else:
                kernels.warn_unavailable()
        #: with ``fast_kernel``, the compiled twins of the sines at the tires and
        #: of the tails' table interpolation (bit-identical), else None: numpy
        self._sine_kernel = compiled.block_sines if compiled else None
        self.table_kernel = compiled.table_lookup if compiled else None
        #: the truncated modes' quasi-static share of w (pavement_fmu.tail), or None
        self.tail = StaticTail(self) if p.static_tail else None
        #: strains at the tires and along the line of output points
        #: (pavement_fmu.strain), or None without ``strain``
        self.strain = None
        if p.strain:
            from .strain import StrainGauge
            self.strain = StrainGauge(self)
        #: the fused kernel (pavement_fmu.kernels.FusedModes) or None: the numpy path
        self.fast = compiled.FusedModes(self) if compiled else None
        #: what steps the modes and keeps their state (a ModeStepper): the fused
        #: kernel or the numpy path; the plate at rest until start
        self._modes = self.fast if self.fast is not None else NumpyModes(self)

    def integrator_state(self, z, v, third, prev=None, steps=0, copy=True):
        """The integrator's state of modal arrays (NM, NN): :class:`ZhaiState`
        (U, U', U'', U''_{n-1}) or, with ``integrator = 1``,
        :class:`ExponentialState` (U, U', f, f_{n-1}) of the modal mass,
        damping and stiffness. ``prev`` None: none yet (as at the start);
        ``steps`` the steps taken; ``copy`` False: over the arrays given."""
        if self.exponential:
            return ExponentialState(z, v, third, self.modal_mass, self.modal_damping,
                                    self.modal_stiffness, f_prev=prev, steps=steps, copy=copy)
        return ZhaiState(z, v, third, *self.zhai_parameters, a_prev=prev, steps=steps,
                         copy=copy)

    @property
    def state(self):
        """The modal integrator state: :class:`ZhaiState` (U, U', U'') or, with
        ``integrator = 1``, :class:`ExponentialState` (U, U', f); to read (its
        arrays may be the stepper's own: copy to keep)."""
        return self._modes.state()[0]

    @property
    def internal(self):
        """Hereditary internal variables X1, X2 (N), shape (2, NM, NN); to read."""
        return self._modes.state()[1]

    # -- stiffness and stability ---------------------------------------------
    @property
    def mode_count(self):
        return self.params.NM * self.params.NN

    def natural_frequencies(self):
        """Linear undamped modal angular frequencies (rad/s), shape (NM, NN)."""
        return np.sqrt(self.modal_stiffness / self.modal_mass)

    def max_stable_step(self):
        """Largest stable step (s).

        Zhai: the stability limit for the highest linear mode, damping
        included. Exponential: none (infinite): the linear oscillators and
        the hereditary relaxation are integrated exactly, and the explicit
        feedback of the hereditary force on a mode has a gain below one at any
        step (docs/PERFORMANCE.md); the vehicle's own limit still applies.
        """
        if self.exponential:
            return np.inf
        omega = self.natural_frequencies()
        omega_max = omega.max()
        zeta = self.modal_damping / (2.0 * self.modal_mass * omega_max)
        return zhai_stability_limit(zeta) / omega_max

    # -- shapes ----------------------------------------------------------------
    def mode_shapes(self, x, y):
        """sin(a_m x_i), shape (tires, NM), and sin(b_n y_i), shape (tires, NN),
        at the tires, each times tire i's patch factor (pavement_fmu.patch; 1
        for a point load)."""
        p = self.params
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        # cached by the bytes of the positions: asked for three times a step,
        # and the tires' y rarely changes
        kx, ky = x.tobytes(), y.tobytes()
        (cx, sx, rx), (cy, sy, ry) = self._shape_cache
        if cx == kx and cy == ky:
            return sx, sy
        # positions announced by expect_positions were checked there
        ahead = self._shapes_ahead.get(kx + ky) if cx != kx else None
        if ahead is not None:
            sx, rx = ahead
        else:
            self.check_positions(x, y)
            if cx != kx:
                sx = rx = _mode_sines(x, np.pi / p.L, p.NM, kernel=self._sine_kernel)
                if self.patch_factors is not None:
                    sx = rx * self.patch_factors[0]
        if cy != ky:
            sy = ry = _mode_sines(y, np.pi / p.B, p.NN)
            if self.patch_factors is not None:
                sy = ry * self.patch_factors[1]
        self._shape_cache = ((kx, sx, rx), (ky, sy, ry))
        return sx, sy

    def check_positions(self, x, y):
        """Raise SimulationError naming the first tire whose contact point
        (x, y) (m) is off the plate or not finite; x, y of shape (tires,),
        or (steps, tires) for several instants."""
        p = self.params
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        # a NaN position fails every comparison (plain floats: four of each is
        # cheaper so than in numpy)
        if not (all(0.0 <= v <= p.L for v in x.ravel().tolist())
                and all(0.0 <= v <= p.B for v in y.ravel().tolist())):
            off = (x < 0) | (x > p.L) | (y < 0) | (y > p.B) | ~np.isfinite(x) | ~np.isfinite(y)
            i = int(np.flatnonzero(off.ravel())[0])
            tire, xi, yi = i % x.shape[-1], x.flat[i], y.flat[i]
            raise SimulationError(f"tire {tire + 1} at (x, y) = ({xi:.6g}, {yi:.6g}) m is off "
                                  f"the plate [0, {p.L:g}] x [0, {p.B:g}] m")

    def expect_positions(self, x, y):
        """Compute the sines at the tires' positions x, y (m) of coming steps,
        one row per step (shape (steps, tires)), in one call (the first rows,
        up to AHEAD_VALUES sines): mode_shapes then finds them, the same
        numbers as it would compute. The rows it takes are checked
        (check_positions), the others when mode_shapes meets them. A
        co-simulation step knows the positions of its sub-steps beforehand."""
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        p = self.params
        rows = max(1, AHEAD_VALUES // (x.shape[1] * p.NM))
        x, y = x[:rows], y[:rows]
        self.check_positions(x, y)
        point = _mode_sines(x.ravel(), np.pi / p.L, p.NM,
                            kernel=self._sine_kernel).reshape(x.shape + (p.NM,))
        patch = point if self.patch_factors is None else point * self.patch_factors[0]
        self._shapes_ahead = {x[j].tobytes() + y[j].tobytes(): (patch[j], point[j])
                              for j in range(len(x))}

    def point_shapes(self, x, y):
        """sin(a_m x_i), shape (tires, NM), and sin(b_n y_i), shape (tires, NN),
        at the points themselves (no patch factor): what a strain or deflection
        at the patch centres is read with."""
        self.mode_shapes(x, y)
        return self._shape_cache[0][2], self._shape_cache[1][2]

    def modal_load(self, force, x, y):
        """R_mn = sum_s F_s sin(a_m x_s) sin(b_n y_s) (N), eq. (11), each sine
        times the tire's patch factor (pavement_fmu.patch)."""
        sx, sy = self.mode_shapes(x, y)
        return sx.T @ (np.asarray(force, dtype=float)[:, None] * sy)

    def deflection(self, x, y, U=None, V=None):
        """w and dw/dt (m, m/s, down positive) at the points (x_i, y_i)."""
        U = self.state.z if U is None else U
        V = self.state.v if V is None else V
        sx, sy = self.mode_shapes(x, y)
        return ((sx @ U) * sy).sum(axis=1), ((sx @ V) * sy).sum(axis=1)

    def contact(self, x, y, vx, force=None):
        """Road surface under the tires: elevation zc (m, up), its rate vzc (m/s)
        and the deflection w (m, down).

        zc = r(x) - w; vzc = r'(x) vx - dw/dt, with the partial dw/dt of the
        paper (the convective term w_x vx is left out, see docs/MODEL.md).
        With the static tail, w adds the truncated modes' share: their memory,
        and ``contact_flexibility(x, y) @ force`` when ``force`` (N, the tire
        forces at the same instant) is given; the reference solver leaves
        force out and adds that term as it solves for the forces. The tail's
        rate is not in vzc (docs/MODEL.md section 10).
        """
        w, w_rate = self._modes.contact(x, y)
        if self.tail is not None:
            w = w + self.tail.memory(x, y, vx)
            if force is not None:
                w = w + self.tail.flexibility(x, y) @ np.asarray(force, dtype=float)
        r, r_rate = self.road.rigid_surface(x, vx)
        return r - w, r_rate - w_rate, w

    def tire_strain(self, x, y, force):
        """Strains (eps_x, eps_y) (m/m, tension positive), shape (4,) each, at
        depth ``strain_depth`` under the centres of the tires at (x, y) (m)
        with forces ``force`` (N) of the same instant, from the current modal
        amplitudes and the strain's static tail (pavement_fmu.strain); 0
        without ``strain`` (not computed)."""
        if self.strain is None:
            return np.zeros(4), np.zeros(4)
        return self.strain.at_tires(self._modes.displacement(), x, y, force)

    def strain_outputs(self, x, y, force):
        """epsx1..4, epsy1..4, eps1..4 (microstrain; eps the larger of the two),
        shape (12,): :meth:`tire_strain` in the order of the result columns
        and Pavement.fmu's outputs; 0 without ``strain`` (not computed, and
        not paid for), three per tire for several vehicles (no strain)."""
        if self.strain is None:
            return NO_STRAIN_OUTPUTS if self.tire_count == TIRES_PER_VEHICLE \
                else np.zeros(3 * self.tire_count)
        from .strain import strain_microstrain
        return strain_microstrain(*self.tire_strain(x, y, force))

    def strain_history(self):
        """The strains (m/m) at the line of output points, one sample at the
        start and one per accepted step: shape (2, samples, strain_points)
        (eps_x, eps_y)."""
        if self.strain is None:
            return np.zeros((2, 0, 0))
        return self.strain.history()

    def line_fatigue(self):
        """(x (m), damage per pass, largest tensile strain (m/m)) along the
        line of strain output points, from its strain history so far (empty
        arrays and 0 without a line)."""
        if self.strain is None or self.strain.line_x.size == 0:
            return np.zeros(0), np.zeros(0), 0.0
        damage, peak = damage_along_line(self.strain_history(), self.params)
        return self.strain.line_x.copy(), damage, peak

    def contact_flexibility(self, x, y):
        """The static tail's flexibility at the tires (m/N), shape (tires, tires): w_i
        grows by R_ij F_j; None without the tail."""
        return None if self.tail is None else self.tail.flexibility(x, y)

    # -- modal dynamics --------------------------------------------------------
    def hereditary_strain(self, U):
        """G = A1 U + A2 U^2 + A3 U^3, the asphalt strain measure per mode (m^2 ... )."""
        return cubic_force(U, *self.hereditary_coef)

    def internal_force(self, U):
        """K1 U + K2 U^2 + K3 U^3 (N)."""
        return cubic_force(U, self.modal_stiffness, self.modal_stiffness2, self.modal_stiffness3)

    def hereditary_force(self, internal):
        """X1 + X2 (N), or 0 for an elastic asphalt."""
        return internal[0] + internal[1] if self.params.viscoelastic else 0.0

    def acceleration(self, U, V, internal, load):
        """Modal accelerations (m/s^2), eq. (15) solved for U''."""
        restoring = restoring_force(U, V, self.hereditary_force(internal), self.modal_damping,
                                    self.modal_stiffness, self.modal_stiffness2,
                                    self.modal_stiffness3)
        return modal_acceleration(load, restoring, self.inverse_mass)

    def explicit_force(self, U, internal, load):
        """What the exponential integrator takes explicitly (N): the load and
        the nonlinear and hereditary forces, R - K2 U^2 - K3 U^3 - X1 - X2."""
        return modal_force(load, nonlinear_force(U, self.hereditary_force(internal),
                                                 self.modal_stiffness2, self.modal_stiffness3))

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

    def internal_exact_coefficients(self, dt):
        """(E, W0, W1), shape (2, 1, 1) each: X_{n+1} = E X_n + W0 g_n + W1 g_{n+1},
        g = -(A alpha, B beta) G, the exact step of eq. (14) with G linear
        over the step (exponential integrator; cached per dt)."""
        if self._relax_cache[0] != dt:
            E, W0, W1 = relaxation_coefficients(self._relax_rate, dt)
            self._relax_cache = (dt, E, -W0 * self._relax_gain, -W1 * self._relax_gain)
        return self._relax_cache[1:]

    def internal_rk4_coefficients(self, dt):
        """(keep, gain), shape (2, 1, 1) each: X_{n+1} = keep X_n + gain G(U_n), the
        RK4 step of eq. (14) with U held at U_n in closed form (cached per dt)."""
        if self._rk4_cache[0] != dt:
            P, Q = rk4_affine_coefficients(self._relax_rate, dt)
            self._rk4_cache = (dt, P, -Q * self._relax_gain)
        return self._rk4_cache[1:]

    # -- time stepping ---------------------------------------------------------
    def start(self, force, x, y, static=True):
        """Initial state under tire forces (N) at (x, y) (m).

        ``static``: start at rest in static equilibrium under those forces
        (zero when the forces are zero); else from U = 0. X1 = X2 = 0: no
        strain history before t = 0. The acceleration comes from eq. (15)
        (exponential integrator: the explicit force at the start).
        """
        load = self.modal_load(force, x, y)
        shape = load.shape
        U = self.static_deflection(load) if static else np.zeros(shape)
        V = np.zeros(shape)
        internal = np.zeros((2,) + shape)
        third = (self.explicit_force(U, internal, load) if self.exponential
                 else self.acceleration(U, V, internal, load))
        self._modes.reset(self.integrator_state(U, V, third).get_state(), internal)
        if self.tail is not None:
            self.tail.start(force, y)
        if self.strain is not None:
            self.strain.clear()
            self.strain.record(U, x, y, force)

    def predict(self, dt):
        """Advance X1, X2 by RK4 with U held at U_n, then U, U' by Zhai (s);
        exponential integrator: U, U' exactly, then X1, X2 exactly with the
        strain linear over the step."""
        if self.tail is not None:
            self.tail.predict(dt)
        self._modes.predict(dt)
        self._dt = dt

    def accept(self, force, x, y):
        """Finish a step with the tire forces (N) at (x, y) (m) at its end."""
        if self.tail is not None:
            self.tail.accept(force)
        self._modes.accept(force, x, y)
        if self.strain is not None:
            self.strain.record(self._modes.displacement(), x, y, force, self._dt)

    def advance(self, dt, force, x, y, vx):
        """One whole step of dt (s) whose surface is not read: ``predict(dt);
        contact(x, y, vx, force); accept(force, x, y)`` without computing the
        contact (the state after it is the same to the bit; the tail takes
        the tracks y and speeds vx (m/s) as a contact would). Forces (N) and
        positions (m) are those at the step's end. A co-simulation slave's
        sub-steps before a communication point are such steps."""
        self.predict(dt)
        if self.tail is not None:
            self.tail.follow(y, vx)
        self.accept(force, x, y)

    def roll(self, dt, force, x, y, vx):
        """Steps of dt (s) whose surface is not read, one per row of force
        (N), x, y (m) and vx (m/s) (steps, tires): :meth:`advance` per row,
        the modes' steps in one call where the stepper takes them so
        (FusedModes.roll), the same state to the bit. A co-simulation
        slave's sub-steps before a communication point are such steps."""
        if not len(force):
            return
        if self.strain is not None:
            # the gauge records every step's displacement
            for row in zip(force, x, y, vx):
                self.advance(dt, *row)
            return
        self._modes.roll(dt, force, x, y)
        if self.tail is not None:
            # the tail's memory does not see the modes, nor they it
            for f, yi, v in zip(force, y, vx):
                self.tail.predict(dt)
                self.tail.follow(yi, v)
                self.tail.accept(f)
        self._dt = dt

    def get_state(self, exact=False):
        """The plate's state: the modes' integrator state and X1, X2 as the
        numpy path keeps them (any stepper takes it), the tail's and the
        strain gauge's. ``exact`` (between two steps, with the fused kernel):
        the fused stepper's own state instead (FusedModes.snapshot, under
        "fused"), taken without the pass over the modes that completing its
        pending accept costs, and restored only into a Pavement of the same
        parameters on the fused kernel; the steps that follow it are bitwise
        those that would have followed. Pavement.fmu's states are exact (a
        master takes one per macro step to roll back)."""
        snapshot = self._modes.snapshot() if exact else None
        if snapshot is not None:
            saved = {"fused": snapshot}
        else:
            state, internal = self._modes.state()
            key = "exponential" if self.exponential else "zhai"
            saved = {key: state.get_state(), "internal": internal.copy()}
        if self.tail is not None:
            saved["tail"] = self.tail.get_state()
        if self.strain is not None:
            # the line's history is not state: a restore cuts it back to here
            saved["strain_samples"] = self.strain.samples
            saved["strain_memory"] = self.strain.memory_state()
        return saved

    def set_state(self, state):
        if "fused" in state:
            self._modes.restore(state["fused"])
        else:
            key = "exponential" if self.exponential else "zhai"
            self._modes.reset(state[key], state["internal"])
        if self.tail is not None:
            self.tail.set_state(state["tail"])
        if "strain_samples" in state:
            self.strain.truncate(int(state["strain_samples"]))
            self.strain.set_memory_state(state["strain_memory"])


# -- how the modes are stepped ---------------------------------------------------------------
class ModeStepper(Protocol):
    """What steps a :class:`Pavement`'s modes and keeps their state: the
    written contract between the Pavement and its two steppers,
    :class:`NumpyModes` (the numpy path, the readable reference) and
    :class:`pavement_fmu.kernels.FusedModes` (``fast_kernel``, one pass over
    the modes per step).

    **What a stepper gets.** The Pavement, at construction, to read: its
    parameters and coefficients (``params``, ``exponential``,
    ``modal_mass``, ``inverse_mass``, ``modal_damping``, ``modal_stiffness``,
    ``modal_stiffness2``, ``modal_stiffness3``, ``hereditary_coef``,
    ``row_factors``, ``col_factors``, ``coefficient_constants``,
    ``zhai_parameters``) and its methods that evaluate the equations on
    arrays (``mode_shapes``, ``modal_load``, ``deflection``,
    ``acceleration``, ``explicit_force``, ``hereditary_strain``,
    ``internal_rk4_coefficients``, ``internal_exact_coefficients``,
    ``integrator_state``). A stepper writes nothing of the Pavement's. The
    state comes whole, by :meth:`reset`.

    **What it keeps.** The modal state between two resets, in any layout:
    the integrator state (U, U', U'' or f, their values a step earlier, the
    steps taken) and the hereditary variables X1, X2. A new stepper holds the
    plate at rest (every value 0, no step taken).

    **Call order.** A step is ``predict(dt)``, ``contact(x, y)`` at t_{n+1}
    (any number of times), ``accept(force, x, y)``; a stepper may do the
    work of one call in a later one (FusedModes does the predict in the
    contact and the accept in the next pass). predict twice without an
    accept raises SimulationError; accept without a predict recomputes
    U''_n (f_n) at the same state and shifts the history, as the numpy path
    does. ``state()`` and ``reset()`` may come at any point.
    """

    def reset(self, saved, internal):
        """Take the state whole (Pavement.start, set_state): ``saved`` the
        integrator state's arrays and step count as ``ZhaiState.get_state()``
        (z, v, a, a_prev, steps) or ``ExponentialState.get_state()`` (z, v,
        f, f_prev, steps) give them, ``internal`` X1, X2 (N), (2, NM, NN);
        copied. Nothing is pending after it."""

    def predict(self, dt):
        """Advance U, U', X1, X2 from t_n to t_{n+1} = t_n + dt (s)."""

    def contact(self, x, y):
        """(w, dw/dt) at the points (x_i, y_i) (m): the deflection (m, down
        positive) and its rate (m/s) from the predicted state."""

    def accept(self, force, x, y):
        """Finish the step with the tire forces (N) at (x, y) (m) at t_{n+1}:
        U''_{n+1} (f_{n+1}) from eq. (15) at the predicted state; the steps
        taken count one more."""

    def roll(self, dt, force, x, y):
        """Steps whose contact is not read, one per row of force (N), x, y (m)
        (steps, tires): ``predict(dt); accept(force, x, y)`` per row, or
        the same numbers in fewer calls."""

    def displacement(self):
        """U (m), (NM, NN), after a contact or an accept: the predicted
        amplitudes, to read, without completing a pending accept."""

    def state(self):
        """(integrator state, X1 and X2): the state as the numpy path has it
        at this point of the step, to read (its arrays may be the stepper's
        own). Between a contact and its accept (mid-step) a stepper need not
        keep U''_{n-1} (f_{n-1}): NaN then."""

    def snapshot(self):
        """The stepper's own state between two steps, cheaper than state()
        to take and put back (:meth:`restore`, into a stepper of the same
        kind and Pavement parameters; the steps after it bitwise those that
        would have followed), or None where state() costs nothing more or
        mid-step."""

    def restore(self, snapshot):
        """Put back a :meth:`snapshot`; ParameterError for a stepper that
        takes none."""


class NumpyModes:
    """The numpy path (a :class:`ModeStepper`): the modes stepped by whole-array
    operations on the Pavement's laws, each step in the three calls, the
    readable reference of the fused kernel.

    Parameters
    ----------
    pavement : Pavement
    """

    def __init__(self, pavement):
        self.pav = pavement
        shape = (pavement.params.NM, pavement.params.NN)
        # one integrator state for the stepper's life: reset restores into it
        # and it keeps the exponential propagator cached per dt
        self._state = pavement.integrator_state(np.zeros(shape), np.zeros(shape),
                                                np.zeros(shape))
        self._internal = np.zeros((2,) + shape)

    def reset(self, saved, internal):
        self._state.set_state(saved)
        self._internal = np.array(internal, dtype=float)

    def predict(self, dt):
        pav, st = self.pav, self._state
        if pav.exponential:
            # U exactly with the explicit force through f_n, f_{n-1}; then X
            # exactly with the strain linear between U_n and U_{n+1}
            strain = pav.hereditary_strain(st.z) if pav.params.viscoelastic else None
            st.predict(dt)
            if strain is not None:
                self._internal = relaxation_update(self._internal,
                                                   *pav.internal_exact_coefficients(dt),
                                                   strain, pav.hereditary_strain(st.z))
            return
        if pav.params.viscoelastic:
            # RK4 of eq. (14) with U frozen at U_n is affine in X: closed form
            self._internal = rk4_affine_update(self._internal, *pav.internal_rk4_coefficients(dt),
                                               pav.hereditary_strain(st.z))
        st.predict(dt)

    def contact(self, x, y):
        return self.pav.deflection(x, y, self._state.z, self._state.v)

    def accept(self, force, x, y):
        pav, st = self.pav, self._state
        load = pav.modal_load(force, x, y)
        if pav.exponential:
            st.accept(pav.explicit_force(st.z, self._internal, load))
        else:
            st.accept(pav.acceleration(st.z, st.v, self._internal, load))

    def roll(self, dt, force, x, y):
        for row in zip(force, x, y):
            self.predict(dt)
            self.accept(*row)

    def state(self):
        return self._state, self._internal

    def snapshot(self):
        # state() is already the whole state, as it is
        return None

    def restore(self, snapshot):
        raise ParameterError("a state of the fused kernel (get_state(exact=True)) cannot be "
                             "set on the numpy path (fast_kernel = false, or numba missing)")

    def displacement(self):
        return self._state.z
