"""What the vehicle and the pavement exchange, and how a coupled start is
made consistent. Shared by the reference solver and the co-simulation."""
import math
from dataclasses import dataclass

import numpy as np

from vehicle_fmu import kernels as vehicle_kernels
from vehicle_fmu.model import tire_force, tire_stiffness
from vrcommon.compiled import code_fingerprint
from vrcommon.errors import SimulationError

TIRES = (1, 2, 3, 4)
VEHICLE_TO_PAVEMENT = ([f"Ft{i}" for i in TIRES] + [f"xt{i}" for i in TIRES]
                       + [f"yt{i}" for i in TIRES] + [f"vxt{i}" for i in TIRES])
PAVEMENT_TO_VEHICLE = [f"zc{i}" for i in TIRES] + [f"vzc{i}" for i in TIRES]
POSITIONS = VEHICLE_TO_PAVEMENT[4:]
FORCES = VEHICLE_TO_PAVEMENT[:4]

#: the start-up fixed point (tire forces <-> contact elevations) is iterated
#: until the forces change by less than this (relative, N floor)
INIT_RTOL = 1e-13
INIT_ATOL_N = 1e-9
INIT_MAX_ITERATIONS = 50


@dataclass(frozen=True)
class Connection:
    """Output ``output`` of slave ``source`` feeds input ``input`` of ``target``."""
    source: str
    output: str
    target: str
    input: str


#: vehicle <-> pavement, same variable names on both sides
CONNECTIONS = tuple([Connection("vehicle", n, "pavement", n) for n in VEHICLE_TO_PAVEMENT]
                    + [Connection("pavement", n, "vehicle", n) for n in PAVEMENT_TO_VEHICLE])


@dataclass(frozen=True)
class PowerBond:
    """A force and a velocity exchanged in opposite directions (a power
    bond): ``force`` is an output of ``force_source`` and an input of
    ``velocity_source``, ``velocity`` the other way round. The power it
    carries from ``force_source`` to the other side is ``sign * force *
    velocity`` (W). The inputs they arrive at have the same names unless
    ``force_input`` (of ``velocity_source``) or ``velocity_input`` (of
    ``force_source``) say otherwise (a convoy's vehicle k: its vzc1 is the
    pavement's vzc<4 k + 1>)."""
    force_source: str
    force: str
    velocity_source: str
    velocity: str
    sign: float = 1.0
    force_input: str = None
    velocity_input: str = None


#: one bond per tire: the tire force Ft_i (N, down on the pavement) against
#: the surface rate vzc_i (m/s, up); the vehicle delivers -Ft_i * vzc_i (W)
#: to the pavement
BONDS = tuple(PowerBond("vehicle", f"Ft{i}", "pavement", f"vzc{i}", sign=-1.0) for i in TIRES)


def vehicle_slaves(vehicles=1):
    """The slave names of the vehicles: "vehicle" for one, "vehicle1" ..
    "vehicleN" for a convoy."""
    return ["vehicle"] if vehicles == 1 else [f"vehicle{k}" for k in range(1, vehicles + 1)]


def pavement_port(name, vehicle):
    """Pavement.fmu's port of vehicle ``vehicle``'s (0-based) tire variable
    ``name`` (Ft3, zc1, ...): its tire i is the pavement's tire 4 vehicle + i."""
    stem, tire = name.rstrip("0123456789"), int(name[len(name.rstrip("0123456789")):])
    return f"{stem}{4 * vehicle + tire}"


def convoy_connections(vehicles=1):
    """The connections of ``vehicles`` Vehicle.fmu instances with one
    Pavement.fmu of 4 ``vehicles`` tire ports (CONNECTIONS for one)."""
    if vehicles == 1:
        return CONNECTIONS
    out = []
    for k, slave in enumerate(vehicle_slaves(vehicles)):
        out += [Connection(slave, n, "pavement", pavement_port(n, k)) for n in VEHICLE_TO_PAVEMENT]
    for k, slave in enumerate(vehicle_slaves(vehicles)):
        out += [Connection("pavement", pavement_port(n, k), slave, n) for n in PAVEMENT_TO_VEHICLE]
    return tuple(out)


def convoy_bonds(vehicles=1):
    """One power bond per tire of every vehicle (BONDS for one)."""
    if vehicles == 1:
        return BONDS
    return tuple(PowerBond(slave, f"Ft{i}", "pavement", pavement_port(f"vzc{i}", k), sign=-1.0,
                           force_input=pavement_port(f"Ft{i}", k), velocity_input=f"vzc{i}")
                 for k, slave in enumerate(vehicle_slaves(vehicles)) for i in TIRES)


def start_forces_converged(new, old):
    """True when two successive start-up tire forces (N) agree."""
    new, old = np.asarray(new), np.asarray(old)
    return bool(np.all(np.abs(new - old) <= INIT_RTOL * np.abs(new).max() + INIT_ATOL_N))


def consistent_start(vehicle_forces, pavement_surface):
    """Solve the start-up loop: tire forces depend on the road surface, the
    surface (deflection) on the forces.

    vehicle_forces(zc, vzc) -> forces (N); pavement_surface(forces) -> (zc, vzc)
    with forces=None meaning the undeformed road. Returns the number of
    iterations. Both callables keep their own state; on return the pavement
    was last set with forces F_{k-1} and the vehicle with the surface under
    them, producing F_k, and F_k agrees with F_{k-1}.
    """
    zc, vzc = pavement_surface(None)
    old = None
    for k in range(1, INIT_MAX_ITERATIONS + 1):
        new = vehicle_forces(zc, vzc)
        if old is not None and start_forces_converged(new, old):
            return k
        old = new
        zc, vzc = pavement_surface(new)
    raise SimulationError(f"the coupled start did not converge in {INIT_MAX_ITERATIONS} "
                          f"iterations (tire forces {np.asarray(new)} N)", 0.0)


#: the tire forces on a yielding surface (the static tail) are solved to the
#: start-up loop's tolerance in at most this many Newton steps
TIRE_SOLVE_MAX_ITERATIONS = 20
#: ... or until the change stops halving below this (relative): round-off
ROUND_OFF_FLOOR = 1e-9


#: the Neumann series for (I + G)^-1 r is used up to this row-sum norm of G
#: (beyond it a general solve) ...
NEUMANN_MAX_GAIN = 0.1
#: ... and summed until its remainder is below this share of the tolerance
NEUMANN_TARGET = 1e-3


def _neumann_terms(norm, size, target):
    """Terms of the series for a remainder at most ``target``: it is bounded
    by norm^k size / (1 - norm) after k terms (norm the row-sum norm of G
    below 1, size that of r). With the loop gain 2e-3 at c = 2: five terms
    for the first Newton step (17 N), one for the last (1e-10 N)."""
    if size <= target or norm <= 0.0:
        return 1
    return max(1, math.ceil(math.log(target * (1.0 - norm) / size) / math.log(norm)))


def _neumann_solve(gain, residual, terms):
    """(I + G)^-1 r by r - G r + G^2 r - ... (``terms`` terms): for the small
    loop gain G (4 x 4) of the tires on the yielding surface, cheaper than a
    general 4 x 4 solve."""
    term = residual
    total = residual
    for _ in range(terms - 1):
        term = -(gain @ term)
        total = total + term
    return total


#: what :func:`yielding_tire_newton` ends with
CONVERGED, NOT_FINITE, NOT_CONVERGED = range(3)


def yielding_tire_newton(zc, vzc, flexibility, guess, wheel_z, wheel_v, kt, ct, beta1, static):
    """Newton on F - f(zc - R F) = 0 (the class doc of :class:`YieldingTires`).

    zc, vzc (m, m/s) the surface without the yielding and its rate;
    flexibility R (m/N), (tires, tires); guess a first F (N), or an empty
    array: the forces on the unyielding surface; wheel_z, wheel_v (m, m/s)
    the wheels' predicted displacement and velocity; kt (N/m), ct (N s/m),
    beta1 (1/m) each tire's law (eq. 1); static (N) each tire's static load
    when the vehicle outputs it, else an empty array.

    Returns (status, surface, dynamic, forces, size, scale, evaluations):
    CONVERGED with the surface (m) and the dynamic forces on it (N);
    NOT_FINITE with the forces found non-finite; NOT_CONVERGED after
    TIRE_SOLVE_MAX_ITERATIONS. ``size`` (N) the last residual, ``scale`` (N)
    the largest force, ``evaluations`` of the tire law. Plain arithmetic on
    arrays, so numba compiles it unchanged (:func:`_compiled_newton`).
    """
    have_force = guess.size > 0
    force = guess
    surface = zc
    dynamic = np.zeros(zc.size)
    stiffness = np.zeros(zc.size)
    gain = np.zeros(flexibility.shape)
    have_gain = False
    norm = 0.0
    last = np.inf
    size = 0.0
    scale = 0.0
    evaluations = 0
    for _ in range(TIRE_SOLVE_MAX_ITERATIONS):
        if have_force:
            surface = zc - flexibility @ force
        dynamic = tire_force(surface - wheel_z, vzc - wheel_v, kt, ct, beta1)
        evaluations += 1
        new = dynamic + static if static.size > 0 else dynamic
        if not have_force:
            force = new
            have_force = True
            continue
        residual = new - force
        # a NaN fails every comparison below, so test it first
        if not np.isfinite(new.sum()):
            return NOT_FINITE, surface, dynamic, new, size, scale, evaluations
        size = np.abs(residual).max()
        scale = np.abs(new).max()
        tolerance = INIT_RTOL * scale + INIT_ATOL_N
        if not have_gain:
            stiffness = tire_stiffness(surface - wheel_z, kt, beta1)
            gain = stiffness.reshape(-1, 1) * flexibility
            # the series needs |G| < 1 (its row-sum norm bounds it); a
            # loop gain that large only comes with a run far off physics
            norm = np.abs(gain).sum(axis=1).max()
            have_gain = True
        if norm < NEUMANN_MAX_GAIN:
            step = _neumann_solve(gain, residual,
                                  _neumann_terms(norm, size, NEUMANN_TARGET * tolerance))
        else:
            step = np.linalg.solve(np.eye(gain.shape[0]) + gain, residual)
        # at forces far above the tires' (a run on its way to diverging)
        # round-off sets a floor above that tolerance: stop at it
        if size <= tolerance or (size > 0.5 * last and size <= ROUND_OFF_FLOOR * scale):
            # the last Newton step, taken on the surface and on the tire
            # law linearised there: what it leaves is beta1 kt (R step)^2,
            # far below round-off, so the pair is the fixed point to
            # round-off rather than to the tolerance
            shift = flexibility @ step
            return CONVERGED, surface - shift, dynamic - stiffness * shift, new, size, scale, \
                evaluations
        force = force + step
        last = size
    return NOT_CONVERGED, surface, dynamic, force, size, scale, evaluations


_COMPILED_NEWTON = []


def _compiled_newton():
    """:func:`yielding_tire_newton` compiled by numba (cached on disk, keyed
    on the tire laws' code as vehicle_fmu.kernels is), or the function
    itself when numba does not import."""
    if not _COMPILED_NEWTON:
        if not vehicle_kernels.available():
            _COMPILED_NEWTON.append(yielding_tire_newton)
            return yielding_tire_newton
        numba = vehicle_kernels.numba_module()
        own = (_neumann_terms, _neumann_solve, yielding_tire_newton)
        vehicle_kernels.register(own)
        fingerprint = code_fingerprint(vehicle_kernels.LAWS + own)

        @numba.njit(cache=True)
        def newton(zc, vzc, flexibility, guess, wheel_z, wheel_v, kt, ct, beta1, static):
            _key = len(fingerprint)    # noqa: F841
            return yielding_tire_newton(zc, vzc, flexibility, guess, wheel_z, wheel_v, kt, ct,
                                        beta1, static)

        _COMPILED_NEWTON.append(newton)
    return _COMPILED_NEWTON[0]


class YieldingTires:
    """Tire forces on the pavement (N) when the surface under the tires gives
    way to them (the static tail): F = vehicle force at the surface zc - R F.

    Newton on F - f(zc - R F) = 0 with its Jacobian I + diag(k) R, k the
    tires' tangent stiffness (eq. 1's derivative) at the first iterate, taken
    once per call and inverted by its Neumann series (the loop gain k R_ii is
    about 1e-3, so that Jacobian is right to about 1e-3 times the relative
    change of k over the step). From
    the last step's forces one Newton step reaches round-off: two
    evaluations of the tire law; the second confirms the first step, and
    the last step found is applied to the surface and, linearised, to that
    evaluation, which the vehicle keeps. :func:`yielding_tire_newton`,
    compiled, does the iterations; ``evaluations`` counts its tire law's
    evaluations at the last call.
    """

    def __init__(self, vehicle):
        self.vehicle = vehicle
        self.evaluations = 0
        self._no_guess = np.zeros(0)

    def solve(self, zc, vzc, flexibility, guess=None, t=0.0):
        """(surface, dynamic): the surface zc - R F (m, up) under the forces F
        it yields to, and the vehicle's dynamic tire forces there (N; with
        the static wheel loads when the vehicle outputs them, they are F to
        the start-up loop's tolerance). zc, vzc the surface (m, up) and its
        rate (m/s) without the yielding, flexibility R (m/N) shape (4, 4),
        guess a first estimate of F (default: the forces on the unyielding
        surface); the vehicle's predicted state is used."""
        wheel_z, wheel_v, kt, ct, beta1, static = self.vehicle.tire_law()
        guess = self._no_guess if guess is None else np.asarray(guess, dtype=float)
        status, surface, dynamic, forces, size, scale, self.evaluations = _compiled_newton()(
            np.ascontiguousarray(zc, dtype=float), np.ascontiguousarray(vzc, dtype=float),
            np.ascontiguousarray(flexibility, dtype=float), guess, wheel_z, wheel_v, kt, ct,
            beta1, static)
        if status == CONVERGED:
            return surface, dynamic
        if status == NOT_FINITE:
            raise SimulationError(f"diverged at t = {t:.6g} s: tire forces {forces.tolist()} N "
                                  f"on the yielding surface", t)
        # a Jacobian taken once is only wrong by the change of the tangent
        # stiffness over the iterations, of order one at compressions of tens
        # of metres: a run that has left physics
        raise SimulationError(f"diverged at t = {t:.6g} s: the tire forces on the yielding "
                              f"surface did not converge (forces up to {scale:.3g} N, last "
                              f"change {size:.3g} N)", t)
