"""The paper's monolithic coupled solver (section III), the project's yardstick.

Zhai's explicit method advances the coupled second-order system
[vehicle Z; pavement U] (eq. 18-21) with psi = phi = 0 at the first step and
1/2 afterwards; classical RK4 advances the hereditary variables X1, X2 over
each step with U held at U_n (eq. 20). Because Zhai's prediction of Z_{n+1},
V_{n+1} is explicit, the coupling quantities at t_{n+1} (contact elevations,
tire forces) follow from the predicted states, and then both accelerations.
The solver composes the same Vehicle and Pavement objects the FMUs wrap.
"""
import time as _time

import numpy as np

from vrcommon.errors import SimulationError
from vrcommon.finite import all_finite
from vrcommon.integrators import check_stable_step
from vehicle_fmu import Vehicle
from pavement_fmu import Pavement
from . import interrupts
from .config import step_count, with_strain_line
from .convoy import Convoy
from .coupling import YieldingTires, consistent_start
from .results import Recorder, convoy_summary, fatigue_summary, recorded_run


def preroll_vehicle(vehicle, road, duration, dt):
    """Run the vehicle alone on the rigid rough road over [-duration, 0] (s).

    It starts at rest in static equilibrium on the road and arrives at t = 0
    close to its periodic response to the road, so the coupled run does not
    begin with a start-up transient (which decays over about 10 s, see
    docs/MODEL.md). Returns (z, v) at t = 0, shape (7,) each. A compiled
    ``vehicle`` (Vehicle(compiled=True)) takes the steps in one call.
    """
    steps = int(round(duration / dt))
    t_start = -steps * dt
    x, _, vx = vehicle.contact_positions(t_start)
    vehicle.start(*road.rigid_surface(x, vx))
    if steps:
        # the road under the tires at every step, then the steps (in one
        # call for a compiled vehicle: Vehicle.roll)
        x, _, vx = vehicle.contact_positions(t_start + np.arange(1, steps + 1)[:, None] * dt)
        surface, rate = road.rigid_surface(x.ravel(), np.broadcast_to(vx, x.shape).ravel())
        vehicle.roll(surface.reshape(x.shape), rate.reshape(x.shape), dt)
    return vehicle.state.z.copy(), vehicle.state.v.copy()


class ReferenceSolver:
    """Monolithic coupled solver with a ``step`` method.

    Parameters
    ----------
    config : master.config.Config

    Attributes: ``vehicle``, ``pavement``, ``t`` (s), ``n`` (steps taken).
    ``vehicle`` is a vehicle_fmu.Vehicle, or for several vehicles a
    master.convoy.Convoy of them (4 tires each, in the configuration's
    order), ``vehicles`` the Vehicle models.
    """

    def __init__(self, config):
        self.config = config
        self.dt = config.simulation.dt
        self._convoy = len(config.vehicles) > 1
        # the accelerations compiled: bit for bit numpy's, some 25 us a step less
        self.vehicle = (Convoy(config.vehicles, compiled=True) if self._convoy
                        else Vehicle(config.vehicle, compiled=True))
        self.vehicles = self.vehicle.members if self._convoy else [self.vehicle]
        self.pavement = Pavement(config.pavement, tires=4 * len(self.vehicles))
        check_stable_step(self.pavement, self.dt)
        for vehicle in self.vehicles:
            check_stable_step(vehicle, self.dt)
        #: the tire forces on the surface that yields to them (static tail)
        self.tires = YieldingTires(self.vehicle)
        self.n = 0
        self._start()

    @property
    def t(self):
        return self.n * self.dt

    def _start(self):
        """Initial state (docs/MODEL.md, "Start of a run"): the vehicle in the
        state its pre-roll on the rigid road ends in (or at rest in static
        equilibrium on the road when preroll = 0), the pavement at rest in
        static equilibrium under the tire forces, the two made consistent by
        the start-up loop of master.coupling; accelerations from the equations
        of motion."""
        veh, pav = self.vehicle, self.pavement
        x, y, vx = veh.contact_positions(0.0)
        self._positions = (x, y)
        # each vehicle prerolled alone on the rigid road
        states = [(None, None)] * len(self.vehicles)
        if self.config.simulation.preroll > 0:
            states = [preroll_vehicle(v, pav.road, self.config.simulation.preroll, self.dt)
                      for v in self.vehicles]

        def vehicle_forces(zc, vzc):
            self.zc = zc
            started = (veh.start(zc, vzc, states) if self._convoy
                       else veh.start(zc, vzc, *states[0]))
            self.force = veh.output_forces(started)
            return self.force

        def pavement_surface(force):
            if force is None:
                self.w = np.zeros(pav.tire_count)
                return pav.road.rigid_surface(x, vx)
            pav.start(force, x, y)
            zc, vzc, self.w = pav.contact(x, y, vx, force)
            return zc, vzc

        consistent_start(vehicle_forces, pavement_surface)

    def step(self):
        """Advance the coupled system by one time step dt."""
        veh, pav, dt = self.vehicle, self.pavement, self.dt
        pav.predict(dt)
        veh.predict(dt)
        self.n += 1
        x, y, vx = veh.contact_positions(self.t)
        self._positions = (x, y)
        self.zc, vzc, self.w = pav.contact(x, y, vx)
        flexibility = pav.contact_flexibility(x, y)
        dynamic = None
        if flexibility is not None:
            # the static tail: the surface yields to the forces of this instant
            surface, dynamic = self.tires.solve(self.zc, vzc, flexibility, self.force, self.t)
            self.zc, self.w = surface, self.w + (self.zc - surface)
        self.force = veh.output_forces(veh.accept(self.zc, vzc, dynamic))
        pav.accept(self.force, x, y)
        if not (all_finite(self.force) and self._vehicles_finite()):
            raise SimulationError(f"reference solver diverged at t = {self.t:.6g} s", self.t)

    def _vehicles_finite(self):
        veh = self.vehicle
        return veh.is_finite() if self._convoy else all_finite(veh.state.a)

    def record(self, recorder):
        veh = self.vehicle
        x, y = self._positions
        strain = self.pavement.strain_outputs(x, y, self.force)
        if self._convoy:
            recorder.append_row([self.t, *veh.outputs(), *self.force, *self.w, *self.zc,
                                 *strain])
            return
        recorder.append_row([self.t, *veh.state.z, veh.body_acceleration(), *self.force,
                             *self.w, *self.zc, *strain])


def run_reference(config, recorder=None, sink=None, progress=None, profile=False):
    """Run the reference solver over config.simulation.duration.

    Returns (rows, summary) with the structured result array and a dict with
    MA1 (m/s^2), MZr (mm), wall_s, steps, modes. ``sink``: a
    master.results.CsvStream the rows are streamed to (with a new recorder);
    ``progress``: a master.progress.RunProgress shown as the run goes.
    ``profile``: the summary also holds ``damage_profile``, (x (m), damage
    per pass) along the line of strain output points (master.study.damage).
    On a failure or an interruption (master.interrupts) the exception gets
    ``.rows``, the rows recorded so far, all handed to the sink, and is
    re-raised.
    """
    config = with_strain_line(config)
    sim = config.simulation
    steps = step_count(sim.duration, sim.dt)
    wall0 = _time.perf_counter()
    solver = ReferenceSolver(config)
    recorder = (recorder if recorder is not None
                else Recorder(steps + 1, sink, progress, vehicles=len(config.vehicles)))
    with recorded_run(recorder, progress):
        solver.record(recorder)
        for _ in range(steps):
            interrupts.check()
            solver.step()
            solver.record(recorder)
    wall = _time.perf_counter() - wall0
    rows = recorder.rows()
    line_x, damage, fatigue = line_damage(solver.pavement)
    summary = dict(convoy_summary(rows, config, [v.static_wheel_load for v in solver.vehicles],
                                  fatigue),
                   wall_s=wall,
                   steps=steps,
                   modes=solver.pavement.mode_count, dt=sim.dt, duration=sim.duration)
    if profile:
        summary["damage_profile"] = (line_x, damage)
    return rows, summary


def line_damage(pavement):
    """(x (m), damage per pass, master.results.fatigue_summary) along the
    pavement's line of strain output points, from its strain history (empty
    arrays and no damage without a line)."""
    line_x, damage, peak = pavement.line_fatigue()
    if damage.size == 0:
        return line_x, damage, fatigue_summary()
    worst = int(np.argmax(damage))
    return line_x, damage, fatigue_summary(damage[worst], peak, line_x[worst])
