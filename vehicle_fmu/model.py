"""Equations of motion of the 7-DOF vehicle, the paper's eq. (1)-(3) and (7).

Coordinates ``Z = [zb, theta, phi, zt1, zt2, zt3, zt4]`` (m, rad, rad, m x 4),
up positive, measured from the static equilibrium on a flat, rigid road: the
paper writes its equations about that equilibrium, so gravity and the static
spring preloads cancel and every force law below acts on the *dynamic*
deflection. The linearisation at Z = 0 is then exactly the paper's Kv, Cv.

Corner kinematics (read off the paper's Kv): suspension extension at corner i
``ds_i = zb + a_i*theta + b_i*phi - zt_i`` with ``a = (-l1, +l2, -l1, +l2)``,
``b = (-df, -dr, +df, +dr)``.

Tire sign convention: compression ``dt_i = zc_i - zt_i`` (road surface
elevation under the tire minus wheel displacement, m, positive when the tire
is squeezed); the tire force ``Ft_i`` is the force of tire i *on the
pavement*, positive downward, equal to the upward force on the wheel.
"""
import numpy as np
from scipy import linalg, optimize

from vrcommon.errors import SimulationError
from vrcommon.integrators import ZhaiState, zhai_stability_limit
from .params import VehicleParams

N_DOF = 7


def tire_force(compression, compression_rate, kt, ct, beta1):
    """Dynamic tire force (N), eq. (1): kt*d + beta1*kt*d^2 + ct*d'.

    compression (m), compression_rate (m/s), kt (N/m), ct (N s/m), beta1 (1/m).
    """
    return kt * compression * (1.0 + beta1 * compression) + ct * compression_rate


def tire_stiffness(compression, kt, beta1):
    """Tangent stiffness of the tire (N/m), d(eq. 1)/d(compression):
    kt (1 + 2 beta1 d); compression d (m), kt (N/m), beta1 (1/m)."""
    return kt * (1.0 + 2.0 * beta1 * compression)


def suspension_spring_force(extension, ksl, beta2, beta3):
    """Suspension spring force (N, positive in tension), eq. (2).

    ksl*ds + beta2*ksl*ds^2 + beta3*ksl*ds^3 with ds the extension (m),
    ksl (N/m), beta2 (1/m), beta3 (1/m^2).
    """
    return ksl * extension * (1.0 + extension * (beta2 + beta3 * extension))


def damper_force(rate, csl, beta4, exponent):
    """Hydraulic damper force (N, positive when extending), eq. (3).

    csl*(1 + beta4*sgn(v))*|v|^(p-1)*v with v the extension rate (m/s) and
    p = ``exponent`` (1.25 in the paper, 1 for a linear damper); beta4 > 0
    makes rebound (extension) stiffer than compression.
    """
    # sgn(v) |v|^p rather than |v|^(p-1) v: the same for p >= 1, and finite
    # at v = 0 for p < 1 too
    direction = np.sign(rate)
    return csl * (1.0 + beta4 * direction) * direction * np.abs(rate) ** exponent


def suspension_extension(z, corner_map):
    """Extension of the four suspensions (m), ds_i = zb + a_i theta + b_i phi
    - zt_i, for coordinates z (7,); corner_map (4, 3) the map from (zb,
    theta, phi) to the corners (1, m, m)."""
    return corner_map @ z[:3] - z[3:]


def generalized_forces(z, v, dynamic_tire_force, corner_map, ksl, csl, beta2, beta3, beta4,
                       exponent):
    """Right-hand side of eq. (7) as forces (N, N m), shape (7,): the
    suspensions' spring (eq. 2) and damper (eq. 3) forces on the body and the
    wheels, and the tires' dynamic forces (N) on the wheels. z (7,) (m, rad),
    v (7,) (m/s, rad/s); corner_map as :func:`suspension_extension`; ksl
    (N/m), csl (N (s/m)^p), beta2 (1/m), beta3 (1/m^2), beta4 (1), exponent
    p (1) per eq. (2)-(3), one of each per corner where an array."""
    corner = (suspension_spring_force(suspension_extension(z, corner_map), ksl, beta2, beta3)
              + damper_force(suspension_extension(v, corner_map), csl, beta4, exponent))
    body = -corner_map.T @ corner
    wheels = corner + dynamic_tire_force
    return np.concatenate((body, wheels))


def accelerations(z, v, dynamic_tire_force, mass, corner_map, ksl, csl, beta2, beta3, beta4,
                  exponent):
    """Eq. (7) solved for Z'' (m/s^2, rad/s^2): :func:`generalized_forces`
    over the masses and inertias ``mass`` (7,) (kg, kg m^2)."""
    return generalized_forces(z, v, dynamic_tire_force, corner_map, ksl, csl, beta2, beta3,
                              beta4, exponent) / mass


class Vehicle:
    """The vehicle's equations of motion and its integrator state.

    Parameters
    ----------
    params : VehicleParams
    compiled : bool
        The accelerations by eq. (7) compiled (vehicle_fmu.kernels, bit for
        bit the numpy form) when numba imports: the reference solver's
        choice. Vehicle.fmu keeps numpy, so that a host's fresh process does
        not compile (or cache in the FMU's temporary folder).

    Attributes
    ----------
    state : ZhaiState
        Z, V, A of shape (7,), see the module docstring.
    """

    def __init__(self, params=None, compiled=False):
        self.params = params if params is not None else VehicleParams()
        self._compiled_acceleration = None
        if compiled:
            from . import kernels      # imported with the package already
            if kernels.available():
                self._compiled_acceleration = kernels.acceleration()
        p = self.params
        self.mass = np.array([p.m1, p.m2, p.m3, p.mt1, p.mt2, p.mt3, p.mt4])
        lever_pitch = np.array([-p.l1, p.l2, -p.l1, p.l2])
        lever_roll = np.array([-p.df, -p.dr, p.df, p.dr])
        #: (4, 3) map from body (zb, theta, phi) to the corner displacement
        self.corner_map = np.column_stack([np.ones(4), lever_pitch, lever_roll])
        self.ksl = np.array([p.ksl1, p.ksl2, p.ksl3, p.ksl4])
        self.csl = np.array([p.csl1, p.csl2, p.csl3, p.csl4])
        self.kt = np.array([p.kt1, p.kt2, p.kt3, p.kt4])
        self.ct = np.array([p.ct1, p.ct2, p.ct3, p.ct4])
        self.wheel_mass = self.mass[3:]
        #: contact point offsets from the centre of mass, along x and y (m)
        self.contact_dx = np.array([p.l1, -p.l2, p.l1, -p.l2])
        self.contact_dy = lever_roll
        self.static_wheel_load = self._static_wheel_loads()
        #: what :func:`accelerations` takes after z, v and the tire forces
        self.suspension = (self.mass, self.corner_map, self.ksl, self.csl, float(p.beta2),
                           float(p.beta3), float(p.beta4), float(p.damper_exponent))
        #: the tire law's constants (tire_law)
        self._tire_constants = (self.kt, self.ct, np.full(4, float(p.beta1)),
                                self.static_wheel_load if p.static_loads else np.zeros(0))
        self.state = ZhaiState(np.zeros(N_DOF), np.zeros(N_DOF), np.zeros(N_DOF))

    # -- kinematics and forces -------------------------------------------------
    def suspension_extension(self, z):
        """Extension of the four suspensions (m) for coordinates z (7,)."""
        return suspension_extension(z, self.corner_map)

    def contact_positions(self, t):
        """Contact points (x, y) on the plate (m) and their x-speed (m/s) at t (s)."""
        p = self.params
        x = p.x0 + p.v * t + self.contact_dx
        return x, p.y0 + self.contact_dy, np.full(4, p.v)

    def tire_forces(self, zc, vzc, z=None, v=None):
        """Dynamic tire forces (N, on the pavement, down positive), eq. (1).

        zc, vzc: road surface elevation under each tire (m, up) and its rate (m/s).
        Defaults to the current state.
        """
        z = self.state.z if z is None else z
        v = self.state.v if v is None else v
        p = self.params
        return tire_force(zc - z[3:], vzc - v[3:], self.kt, self.ct, p.beta1)

    def tire_stiffness(self, zc, z=None):
        """Tangent stiffness of each tire (N/m) on the road surface zc (m, up),
        at the current state unless z is given."""
        z = self.state.z if z is None else z
        return tire_stiffness(zc - z[3:], self.kt, self.params.beta1)

    def tire_law(self):
        """(wheel_z, wheel_v, kt, ct, beta1, static): the wheels' current
        displacement (m) and velocity (m/s) and each tire's law, eq. (1):
        kt (N/m), ct (N s/m), beta1 (1/m), and the static wheel load (N)
        that output_forces adds (an empty array when it adds none); shape
        (4,) each. What a compiled solve of the tire forces takes
        (master.coupling.yielding_tire_newton)."""
        return (self.state.z[3:], self.state.v[3:]) + self._tire_constants

    def output_forces(self, dynamic_tire_force):
        """Tire force on the pavement as output: dynamic part, plus the static
        wheel load when ``static_loads`` is set (N)."""
        if self.params.static_loads:
            return dynamic_tire_force + self.static_wheel_load
        return dynamic_tire_force

    def generalized_forces(self, z, v, dynamic_tire_force):
        """Right-hand side of eq. (7) as forces (N, N m), shape (7,)."""
        p = self.params
        return generalized_forces(z, v, dynamic_tire_force, self.corner_map, self.ksl, self.csl,
                                  p.beta2, p.beta3, p.beta4, p.damper_exponent)

    def acceleration(self, z, v, dynamic_tire_force):
        """Accelerations (m/s^2, rad/s^2), eq. (7) solved for Z''."""
        if self._compiled_acceleration is not None:
            return self._compiled_acceleration(z, v, np.asarray(dynamic_tire_force, dtype=float),
                                               *self.suspension)
        return accelerations(z, v, dynamic_tire_force, *self.suspension)

    def max_stable_step(self):
        """Largest Zhai step (s) for the linearised vehicle on a rigid road:
        the stability limit at the damping of its fastest mode."""
        K, C = self.linear_matrices()
        omega2, modes = linalg.eigh(K, np.diag(self.mass))
        fastest = modes[:, -1]
        omega = np.sqrt(omega2[-1])
        zeta = fastest @ C @ fastest / (2.0 * omega)   # modes are mass-normalised
        return zhai_stability_limit(min(zeta, 0.999)) / omega

    def linear_matrices(self):
        """Stiffness and (linear-damper) damping matrices at rest, tires on a
        rigid road: the paper's Kv, Cv plus the tires (N/m, N s/m)."""
        T = np.hstack([self.corner_map, -np.eye(4)])       # extension = T z
        W = np.hstack([np.zeros((4, 3)), np.eye(4)])       # wheel displacement = W z
        K = T.T @ (self.ksl[:, None] * T) + W.T @ (self.kt[:, None] * W)
        C = T.T @ (self.csl[:, None] * T) + W.T @ (self.ct[:, None] * W)
        return K, C

    # -- statics -----------------------------------------------------------
    def _static_wheel_loads(self):
        """Static load of each tire on the road (N).

        The body weight is shared by the four suspensions as the linear springs
        share it (statically indeterminate for four corners, determinate for a
        vehicle symmetric about its centre line); each tire adds its wheel.
        """
        p = self.params
        k_body = self.corner_map.T @ (self.ksl[:, None] * self.corner_map)
        body_load = np.array([p.m1 * p.g, 0.0, 0.0])
        deflection = np.linalg.solve(k_body, body_load)
        suspension_load = self.ksl * (self.corner_map @ deflection)
        return suspension_load + self.wheel_mass * p.g

    def static_equilibrium(self, zc):
        """Coordinates (7,) at rest on a road at elevations zc (m): forces vanish.

        Solved with the full nonlinear force laws (scipy.optimize.root).
        """
        zc = np.asarray(zc, dtype=float)
        zero = np.zeros(N_DOF)

        def residual(z):
            return self.generalized_forces(z, zero, self.tire_forces(zc, 0.0 * zc, z, zero))

        # the linear springs' equilibrium is close to the answer
        K, _ = self.linear_matrices()
        z_guess = np.linalg.solve(K, np.concatenate([np.zeros(3), self.kt * zc]))
        sol = optimize.root(residual, z_guess, tol=1e-13)
        # judge by the force balance, not the solver's progress flag: hybr
        # reports "not making good progress" once it sits at round-off
        imbalance = np.abs(residual(sol.x)).max()
        if not imbalance <= 1e-9 * self.kt.max() * (np.abs(zc).max() + 1e-3):
            raise SimulationError(f"no static equilibrium of the vehicle on the road "
                                  f"zc = {zc} m: {sol.message} (force imbalance "
                                  f"{imbalance:.3g} N)", 0.0)
        return sol.x

    # -- time stepping -------------------------------------------------------
    def start(self, zc, vzc, z=None, v=None):
        """Set the initial state and the initial acceleration from eq. (7).

        Without ``z``, the vehicle starts at rest in static equilibrium on the
        road at elevations zc (m). Returns the dynamic tire forces (N).
        """
        z = self.static_equilibrium(zc) if z is None else np.asarray(z, float)
        v = np.zeros(N_DOF) if v is None else np.asarray(v, float)
        force = self.tire_forces(zc, vzc, z, v)
        self.state = ZhaiState(z, v, self.acceleration(z, v, force))
        return force

    def predict(self, dt):
        """Zhai prediction of Z, V to the end of the step (s)."""
        self.state.predict(dt)

    def accept(self, zc, vzc, dynamic_tire_force=None):
        """Finish a step with the road at its end; returns dynamic tire forces
        (N): ``dynamic_tire_force``, when given, is tire_forces(zc, vzc) at the
        predicted state, already computed."""
        force = self.tire_forces(zc, vzc) if dynamic_tire_force is None else dynamic_tire_force
        self.state.accept(self.acceleration(self.state.z, self.state.v, force))
        return force

    def roll(self, surface, rate, dt):
        """One Zhai step of dt (s) per row of ``surface`` and ``rate`` (steps,
        4): the road's elevation under the tires (m, up) and its rate (m/s)
        at each step's end, as :meth:`accept` takes them; returns the
        dynamic tire forces (N) at the last step's end. A compiled vehicle
        runs the steps in one call (vehicle_fmu.kernels.roll), else
        predict and accept per row: the same numbers to the bit."""
        if self._compiled_acceleration is None:
            for zc, vzc in zip(surface, rate):
                self.predict(dt)
                force = self.accept(zc, vzc)
            return force
        from . import kernels      # imported with the package already
        return kernels.roll(self, surface, rate, dt)

    def body_acceleration(self):
        """Vertical acceleration of the body's centre of mass (m/s^2)."""
        return self.state.a[0]
