"""Vehicle.fmu: the 7-DOF vehicle (vehicle_fmu.Vehicle) as an FMI 2.0
co-simulation slave.

Inputs zc1..zc4, vzc1..vzc4: road surface elevation under each tire (m, up,
roughness and pavement deflection included) and its rate (m/s). Outputs:
tire forces on the pavement Ft1..Ft4 (N, down), contact points xt, yt (m) and
their x-speed vxt (m/s), body acceleration ab (m/s^2), coordinates zb, theta,
phi, zt1..zt4. Parameters: every VehicleParams field, the start state below,
``fast_kernel`` (the accelerations and a doStep's sub-steps compiled, bit for bit
the same) and ``step``.

Step semantics: an input set before doStep(t, H) is its value at t + H. The
step is taken in k = ceil(H/step) sub-steps h = H/k, the inputs interpolated
linearly from their previous communication point value; one sub-step is
``predict(h); Ft = output_forces(accept(zc, vzc))``, as master/reference.py.
At exitInitializationMode (and when an output is read in initialization mode)
the vehicle starts on the road given by the inputs: at rest in static
equilibrium (start_at_rest) or from the start_* values; the outputs at the
start time are set.
"""
from dataclasses import dataclass

import numpy as np

from vrcommon.integrators import check_stable_step
from vrcommon.params import spec, validate
from vehicle_fmu import Vehicle as VehicleModel, VehicleParams
# pythonfmu's loader finds the slave class by matching "class X(Fmi2Slave):"
# in this file, so the shared base goes by that name here
from fmu_src.common import ModelSlave as Fmi2Slave, Signal, tire_names

#: the coordinates Z (name, unit, meaning), as the order of Vehicle.state.z
COORDINATES = (("zb", "m", "body vertical displacement, up positive"),
               ("theta", "rad", "body pitch angle, positive raises the rear axle (nose down)"),
               ("phi", "rad", "body roll angle, positive raises the right side"),
               ("zt1", "m", "wheel 1 vertical displacement"),
               ("zt2", "m", "wheel 2 vertical displacement"),
               ("zt3", "m", "wheel 3 vertical displacement"),
               ("zt4", "m", "wheel 4 vertical displacement"))

_AT = (" (signs as the outputs), from the static equilibrium on a flat road (used when "
       "start_at_rest is false)")


@dataclass(frozen=True)
class StartParams:
    """Initial state of the vehicle FMU."""
    start_zb: float = spec(0.0, "m", "initial body displacement" + _AT)
    start_theta: float = spec(0.0, "rad", "initial body pitch angle" + _AT)
    start_phi: float = spec(0.0, "rad", "initial body roll angle" + _AT)
    start_zt1: float = spec(0.0, "m", "initial wheel 1 displacement" + _AT)
    start_zt2: float = spec(0.0, "m", "initial wheel 2 displacement" + _AT)
    start_zt3: float = spec(0.0, "m", "initial wheel 3 displacement" + _AT)
    start_zt4: float = spec(0.0, "m", "initial wheel 4 displacement" + _AT)
    start_vzb: float = spec(0.0, "m/s", "initial body vertical velocity" + _AT)
    start_vtheta: float = spec(0.0, "rad/s", "initial body pitch rate" + _AT)
    start_vphi: float = spec(0.0, "rad/s", "initial body roll rate" + _AT)
    start_vzt1: float = spec(0.0, "m/s", "initial wheel 1 velocity" + _AT)
    start_vzt2: float = spec(0.0, "m/s", "initial wheel 2 velocity" + _AT)
    start_vzt3: float = spec(0.0, "m/s", "initial wheel 3 velocity" + _AT)
    start_vzt4: float = spec(0.0, "m/s", "initial wheel 4 velocity" + _AT)
    start_at_rest: bool = spec(True, "", "start at rest in static equilibrium on the road "
                               "given by the inputs zc at the start time (false: from the "
                               "start_* values)", kind=bool)

    def __post_init__(self):
        validate(self)

    def coordinates(self):
        """(z, v) of shape (7,) from the start_* values."""
        return (np.array([getattr(self, f"start_{n}") for n, _, _ in COORDINATES]),
                np.array([getattr(self, f"start_v{n}") for n, _, _ in COORDINATES]))


@dataclass(frozen=True)
class KernelParams:
    """How the vehicle FMU computes."""
    fast_kernel: bool = spec(False, "", "the accelerations (eq. 7) compiled by numba, and a "
                             "doStep's sub-steps in one compiled call, bit for bit the numpy "
                             "form and some 30 us a sub-step less; the first instance in a "
                             "process loads them from numba's cache, or compiles them (a few "
                             "seconds, in a fresh host process whose FMU folder is new); "
                             "without numba the numpy form", kind=bool)


class Vehicle(Fmi2Slave):
    """The vehicle FMU; see the module docstring."""

    parameter_classes = (VehicleParams, StartParams, KernelParams)
    inputs = (
        Signal("zc", "m", "road surface elevation under tire {i} ({tire}), up positive, "
               "roughness and pavement deflection included"),
        Signal("vzc", "m/s", "rate of the road surface elevation under tire {i} ({tire})"),
    )
    outputs = (
        Signal("Ft", "N", "force of tire {i} ({tire}) on the pavement, down positive "
               "(dynamic part; plus the static wheel load when static_loads)"),
        Signal("xt", "m", "contact point of tire {i} ({tire}) on the plate, along x"),
        Signal("yt", "m", "contact point of tire {i} ({tire}) on the plate, across (y)"),
        Signal("vxt", "m/s", "speed of the contact point of tire {i} ({tire}) along x"),
        Signal("ab", "m/s2", "body vertical acceleration at the centre of mass", (0.0,)),
        *(Signal(n, u, w, (0.0,)) for n, u, w in COORDINATES[:3]),
        Signal("zt", "m", "wheel {i} ({tire}) vertical displacement, up positive"),
    )
    feedthrough = {ft: (zc, vzc) for ft, zc, vzc in
                   zip(tire_names("Ft"), tire_names("zc"), tire_names("vzc"))}

    def make_model(self, params, initial, kernel):
        self.initial = initial
        model = VehicleModel(params, compiled=kernel.fast_kernel)
        check_stable_step(model, self.step_size, "step")
        return model

    def start_model(self, u):
        zc, vzc = u
        if self.initial.start_at_rest:
            force = self.model.start(zc, vzc)
        else:
            force = self.model.start(zc, vzc, *self.initial.coordinates())
        return self.model.output_forces(force)

    def substep(self, h, t, u):
        zc, vzc = u
        self.model.predict(h)
        return self.model.output_forces(self.model.accept(zc, vzc))

    def run_substeps(self, h, t_base, n, inputs):
        # the road under the tires is known for the whole step: one call
        # when the model is compiled (fast_kernel), the same numbers
        return self.model.output_forces(self.model.roll(inputs[:, 0], inputs[:, 1], h))

    def publish(self, t, force):
        m = self.model
        x, y, vx = m.contact_positions(t)
        self.write_outputs(force, x, y, vx, (m.body_acceleration(),), m.state.z)

    def get_model_state(self):
        return self.model.state.get_state()

    def set_model_state(self, state):
        self.model.state.set_state(state)
