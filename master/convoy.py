"""Several vehicles on one pavement, seen by the coupling as one vehicle of
4 N tires (issue 14, item 4; docs/MODEL.md section 12).

:class:`Convoy` stacks N vehicle_fmu.Vehicle models behind the calls the
reference solver and master.coupling.YieldingTires make on a vehicle: tire
quantities are arrays of 4 N values, vehicle k's tires at 4 k .. 4 k + 3.
The vehicles do not interact except through the pavement, so the tire law,
its tangent stiffness and the static wheel loads are the vehicles' own,
side by side (the tire system's Jacobian is block-diagonal in the
vehicles before the pavement's flexibility couples them). One vehicle is
never wrapped: the reference solver uses the Vehicle itself, so a run of
one vehicle takes the calls it always took.
"""
import numpy as np

from vehicle_fmu import Vehicle
from vrcommon.finite import all_finite

#: the tires of one vehicle
TIRES = 4


class Convoy:
    """N vehicles as one of 4 N tires.

    Parameters
    ----------
    params : sequence of VehicleParams, one per vehicle
    compiled : each Vehicle's ``compiled``

    Attributes: ``members`` (the Vehicle models), ``static_wheel_load`` (N,
    shape (4 N,)).
    """

    def __init__(self, params, compiled=False):
        self.members = [Vehicle(p, compiled) for p in params]
        self.static_wheel_load = np.concatenate([m.static_wheel_load for m in self.members])
        self._parts = [slice(TIRES * k, TIRES * (k + 1)) for k in range(len(self.members))]

    def _each(self, method, *arrays):
        """method(member, its part of each array) per vehicle, joined."""
        return np.concatenate([method(m, *(a[part] for a in arrays))
                               for m, part in zip(self.members, self._parts)])

    def contact_positions(self, t):
        """(x, y, vx) of every tire at t (s): m, m, m/s, shape (4 N,) each."""
        x, y, vx = zip(*(m.contact_positions(t) for m in self.members))
        return np.concatenate(x), np.concatenate(y), np.concatenate(vx)

    def tire_forces(self, zc, vzc):
        """Dynamic tire forces (N), eq. (1), on the surface zc (m, up) at the
        rate vzc (m/s), from each vehicle's current state."""
        return self._each(Vehicle.tire_forces, zc, vzc)

    def tire_stiffness(self, zc):
        """Tangent stiffness of every tire (N/m) on the surface zc (m, up)."""
        return self._each(Vehicle.tire_stiffness, zc)

    def tire_law(self):
        """Every tire's Vehicle.tire_law, joined (the static loads as zeros for
        a vehicle that outputs none, when another does)."""
        laws = [m.tire_law() for m in self.members]
        static = [law[5] for law in laws]
        if any(s.size for s in static):
            static = [s if s.size else np.zeros(TIRES) for s in static]
        return tuple(np.concatenate(parts) for parts in zip(*[law[:5] for law in laws])) + (
            np.concatenate(static),)

    def output_forces(self, dynamic_tire_force):
        """The forces on the pavement (N): each vehicle's output_forces."""
        return self._each(Vehicle.output_forces, dynamic_tire_force)

    def start(self, zc, vzc, states=None):
        """Start every vehicle on the surface zc, vzc (m, m/s; shape (4 N,)):
        ``states`` a (z, v) per vehicle (its pre-roll's end), or None: at rest
        in static equilibrium. Returns the dynamic tire forces (N)."""
        states = states or [(None, None)] * len(self.members)
        return np.concatenate([m.start(zc[part], vzc[part], z, v) for m, part, (z, v)
                               in zip(self.members, self._parts, states)])

    def predict(self, dt):
        for m in self.members:
            m.predict(dt)

    def accept(self, zc, vzc, dynamic_tire_force=None):
        """Finish the step on the surface at its end; returns the dynamic tire
        forces (N) (``dynamic_tire_force``: already computed there)."""
        if dynamic_tire_force is None:
            dynamic_tire_force = self.tire_forces(zc, vzc)
        for m, part in zip(self.members, self._parts):
            m.accept(zc[part], vzc[part], dynamic_tire_force[part])
        return dynamic_tire_force

    def is_finite(self):
        """Every vehicle's accelerations are finite."""
        return all(all_finite(m.state.a) for m in self.members)

    def outputs(self):
        """Each vehicle's coordinates (7) and body acceleration, joined in the
        order of master.results.result_columns."""
        return np.concatenate([np.append(m.state.z, m.body_acceleration())
                               for m in self.members])
