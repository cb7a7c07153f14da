"""The vehicle's equations compiled: many steps on a prescribed road in one
call (:func:`roll`), and the accelerations of one step (:func:`acceleration`).

A pre-roll (master.reference.preroll_vehicle) is the vehicle alone on the
rigid road for tens of thousands of steps, where every step in Python costs
some 80 us of numpy calls on 7-vectors (2 s of a 4 s baseline run). The
road under the tires is known beforehand there, so the whole loop runs
compiled: :func:`roll` takes the surface and its rate at every step.

The equations are the Python functions of :mod:`vehicle_fmu.model` and
:mod:`vrcommon.integrators`, compiled by numba unchanged (registered as
jitable, so the model module itself does not import numba); the loop is
:meth:`vehicle_fmu.model.Vehicle.predict` then ``accept`` with the same
operations in the same order, and its steps are bit for bit those of the
Python loop (tests/test_vehicle.py). numba caches the compiled loop on
disk; it only watches this file, so the loop closes over a fingerprint of
the law functions' code, as pavement_fmu.kernels does: editing a law
recompiles.
"""
import numpy as np

from vrcommon.compiled import code_fingerprint, import_numba
from vrcommon import integrators
from . import model

#: numba and the error its import raised, once asked for (:func:`available`):
#: the package imports this module, an FMU of it need not import numba
_NUMBA = []


def numba_module():
    """numba, or None when it does not import (imported at the first call)."""
    if not _NUMBA:
        _NUMBA.extend(import_numba())
    return _NUMBA[0]


#: the Python functions the compiled code runs: their code is in the cache key
LAWS = (model.tire_force, model.tire_stiffness, model.suspension_spring_force, model.damper_force,
        model.suspension_extension, model.generalized_forces, model.accelerations,
        integrators.zhai_update, integrators.zhai_weights)


def available():
    """True when numba imports (else :func:`roll` is not used)."""
    return numba_module() is not None


def import_error():
    """Why numba did not import (None when it did)."""
    numba_module()
    return _NUMBA[1]


_REGISTERED = set()


def register(functions=()):
    """Register LAWS and ``functions`` (plain Python, numba-compilable) as
    jitable: compiled loops call them, Python keeps calling them as they
    are. Each once."""
    for law in LAWS + tuple(functions):
        if law not in _REGISTERED:
            numba_module().extending.register_jitable(law)
            _REGISTERED.add(law)


_ACCELERATION = []


def acceleration():
    """model.accelerations (eq. 7 solved for Z'') compiled, bit for bit the
    numpy form: a few us a call against some 30 us of numpy calls on
    7-vectors (Vehicle(compiled=True)): f(z, v, dynamic_tire_force,
    *Vehicle.suspension)."""
    if not _ACCELERATION:
        register()
        fingerprint = code_fingerprint(LAWS)

        @numba_module().njit(cache=True)
        def compiled_acceleration(z, v, dynamic_tire_force, mass, corner_map, ksl, csl, beta2,
                                  beta3, beta4, exponent):
            _key = len(fingerprint)    # noqa: F841
            return model.accelerations(z, v, dynamic_tire_force, mass, corner_map, ksl, csl,
                                       beta2, beta3, beta4, exponent)

        _ACCELERATION.append(compiled_acceleration)
    return _ACCELERATION[0]


_LOOP = []


def rigid_road_loop():
    """The pre-roll's loop compiled: f(z, v, a, a_prev, first, surface,
    rate, dt, psi, phi, kt, ct, beta1, *Vehicle.suspension) -> z, v, a,
    a_prev, the dynamic tire forces at the last step (:func:`roll`)."""
    if not _LOOP:
        register()
        fingerprint = code_fingerprint(LAWS)

        @numba_module().njit(cache=True)
        def compiled_loop(z, v, a, a_prev, first, surface, rate, dt, psi, phi, kt, ct, beta1,
                          mass, corner_map, ksl, csl, beta2, beta3, beta4, exponent):
            """Zhai steps of ``dt`` (s) over the rows of surface, rate (steps,
            4) (m, m/s: the road under the tires at each step's end);
            ``first``: the first of them is the integrator's first step."""
            _key = len(fingerprint)    # noqa: F841
            force = np.zeros(4)
            for k in range(surface.shape[0]):
                weights = integrators.zhai_weights(dt, psi, phi, first and k == 0)
                z, v = integrators.zhai_update(z, v, a, a_prev, dt, weights[0], weights[1],
                                               weights[2], weights[3])
                force = model.tire_force(surface[k] - z[3:], rate[k] - v[3:], kt, ct, beta1)
                a_prev, a = a, model.accelerations(z, v, force, mass, corner_map, ksl, csl,
                                                   beta2, beta3, beta4, exponent)
            return z, v, a, a_prev, force

        _LOOP.append(compiled_loop)
    return _LOOP[0]


def roll(vehicle, surface, rate, dt):
    """Advance ``vehicle`` (vehicle_fmu.Vehicle, started) by one Zhai step of
    ``dt`` (s) per row of ``surface`` and ``rate`` (steps, 4): the road's
    elevation under the tires (m, up) and its rate (m/s) at each step's end,
    as Vehicle.accept would take them. Its state is left as the Python loop
    of predict and accept leaves it; returns the dynamic tire forces (N)
    that the last accept returns."""
    state = vehicle.state
    _, _, kt, ct, beta1, _ = vehicle.tire_law()
    z, v, a, a_prev, force = rigid_road_loop()(
        state.z, state.v, state.a, state.a_prev, state.steps == 0, surface, rate, float(dt),
        state.psi, state.phi, kt, ct, beta1, *vehicle.suspension)
    state.z, state.v, state.a, state.a_prev = z, v, a, a_prev
    state.steps += len(surface)
    return force
