"""Pavement.fmu: the modal plate on its foundation (pavement_fmu.Pavement) as
an FMI 2.0 co-simulation slave.

Inputs Ft1..Ft4: force of each tire on the pavement (N, down positive), at the
contact points xt, yt (m) moving at vxt along x (m/s). Outputs: road surface
elevation under each tire zc1..zc4 (m, up; roughness minus deflection), its
rate vzc1..vzc4 (m/s) and the deflection w1..w4 (m, down). Parameters: every
PavementParams field and ``step``.

Step semantics: an input set before doStep(t, H) is its value at t + H. The
step is taken in k = ceil(H/step) sub-steps h = H/k, the inputs interpolated
linearly from their previous communication point value; one sub-step from t_j
is ``predict(h); zc, vzc, w = contact(x, y, vx, F); accept(F, x, y)`` with
the inputs at t_j + h, as master/reference.py: zc at the end of a step comes
from the predicted modal state and the positions and, with the static tail
(``static_tail``, default true), from the forces at the end as well: w
grows by R F, the truncated modes' flexibility (docs/MODEL.md section 10),
so zc and w depend directly on Ft1..Ft4 and the master sees an algebraic
loop with the vehicle (loop gain kt R_ii, about 2e-3). At exitInitializationMode (and when an output is read in initialization
mode) the plate starts at rest in static equilibrium under the input forces;
the outputs at the start time are set.

A relative ``road_file`` (a measured profile, road = 2) names a file in the
FMU's resources/roads folder, where ``vrcosim build`` puts the configured
one; an absolute path is used as it is.

Tire ports: four per vehicle (TIRE_COUNT, fixed when the FMU is built: a
model description cannot change). ``vrcosim build`` for a configuration of
N vehicles writes TIRE_COUNT = 4 N into the FMU's copy of this script
(master.export.build.stage_tire_count): ports Ft1..Ft<4 N> and the rest,
tire 4 (k - 1) + i being tire i of vehicle k.
"""
import os

from vrcommon.integrators import check_stable_step
from pavement_fmu import Pavement as PavementModel, PavementParams
# pythonfmu's loader finds the slave class by matching "class X(Fmi2Slave):"
# in this file, so the shared base goes by that name here
from fmu_src.common import TIME_SLACK, ModelSlave as Fmi2Slave, Signal, tire_names

#: the tires the FMU has ports for (the build sets it: module docstring)
TIRE_COUNT = 4
#: contact points of the default vehicle at t = 0 (x0 = 280 m + (l1, -l2), y0 =
#: 12 m + (-df, -dr, df, dr)), so the FMU runs alone on the default plate; the
#: further vehicles of a convoy 20 m behind one another
DEFAULT_X = tuple(x - 20.0 * k for k in range(TIRE_COUNT // 4)
                  for x in (283.29, 278.52, 283.29, 278.52))
DEFAULT_Y = (10.1, 10.2, 13.9, 13.8) * (TIRE_COUNT // 4)
#: no start value given: 0 at every tire
ZEROS = (0.0,) * TIRE_COUNT
#: the folder in the FMU's resources a relative road_file is looked up in
ROADS_FOLDER = "roads"
#: with paper_phase the rear tires (2, 4) sample the roughness from the front
#: tire on their side, so their surface depends on that tire's x as well
PHASE_TIRE = (1, 1, 3, 3)


def _feedthrough():
    """Direct dependencies of the outputs on the inputs. With the static tail
    (static_tail = true, the default) the deflection under every tire depends
    on every tire's force and position (R_ij F_j) and on its own speed (the
    tail's memory); those are declared always, as a structural parameter
    cannot change the model description."""
    ft, xt, yt, vxt = (tire_names(n, TIRE_COUNT) for n in ("Ft", "xt", "yt", "vxt"))
    tail = tuple(ft) + tuple(xt) + tuple(yt)
    deps = {}
    phases = [4 * (i // 4) + PHASE_TIRE[i % 4] for i in range(TIRE_COUNT)]
    for i, phase in enumerate(phases):
        surface = (xt[i], yt[i]) + ((xt[phase - 1],) if phase != i + 1 else ())
        deflection = tail + (vxt[i],)
        # the surface's inputs are among the deflection's but paper_phase's
        deps[f"zc{i + 1}"] = tuple(dict.fromkeys(surface + deflection))
        deps[f"vzc{i + 1}"] = surface + (vxt[i],)
        deps[f"w{i + 1}"] = deflection
        # the strain tail: every tire's force and position (issue 15)
        for name in ("epsx", "epsy", "eps"):
            deps[f"{name}{i + 1}"] = tail
    deps["damage_per_pass"] = deps["damage_x"] = deps["line_max_strain_ue"] = tail
    return deps


class Pavement(Fmi2Slave):
    """The pavement FMU; see the module docstring."""

    parameter_classes = (PavementParams,)
    inputs = (
        Signal("Ft", "N", "force of tire {i} ({tire}) on the pavement, down positive", ZEROS),
        Signal("xt", "m", "contact point of tire {i} ({tire}) on the plate, along x", DEFAULT_X),
        Signal("yt", "m", "contact point of tire {i} ({tire}) on the plate, across (y)",
               DEFAULT_Y),
        Signal("vxt", "m/s", "speed of the contact point of tire {i} ({tire}) along x", ZEROS),
    )
    outputs = (
        Signal("zc", "m", "road surface elevation under tire {i} ({tire}), up positive: "
               "roughness minus deflection", ZEROS),
        Signal("vzc", "m/s", "rate of the road surface elevation under tire {i} ({tire})",
               ZEROS),
        Signal("w", "m", "plate deflection under tire {i} ({tire}), down positive", ZEROS),
        Signal("epsx", "1", "longitudinal strain (microstrain, tension positive) at depth "
               "strain_depth (0: the bottom of the asphalt) under the centre of tire {i} "
               "({tire})", ZEROS),
        Signal("epsy", "1", "transverse strain (microstrain, tension positive) at depth "
               "strain_depth under the centre of tire {i} ({tire})", ZEROS),
        Signal("eps", "1", "the larger of epsx{i} and epsy{i} (microstrain)", ZEROS),
        Signal("damage_per_pass", "1", "the largest Miner fatigue damage over the line of "
               "strain output points (strain_points > 0), from the run's strain history; "
               "set at the stop time of fmi2SetupExperiment (0 before, and without a line)",
               (0.0,)),
        Signal("damage_x", "m", "x of the line's output point with the largest damage "
               "(damage_per_pass); set with damage_per_pass (0 before, and without a line)",
               (0.0,)),
        Signal("line_max_strain_ue", "1", "the largest tensile strain on the line of strain "
               "output points over the run (microstrain); set with damage_per_pass", (0.0,)),
    )
    feedthrough = _feedthrough()

    def parameter_values(self, cls):
        values = super().parameter_values(cls)
        name = values.get("road_file")
        if name and not os.path.isabs(name) and self.resources:
            values["road_file"] = os.path.join(self.resources, ROADS_FOLDER, name)
        return values

    def make_model(self, params):
        model = PavementModel(params, tires=TIRE_COUNT)
        check_stable_step(model, self.step_size, "step")
        return model

    def state_is_finite(self):
        # w and dw/dt at the tires are sums over every mode of U and U' (times
        # sines): a NaN or inf anywhere makes them non-finite (IEEE: nan * 0
        # and inf * 0 are nan), and U'', X1, X2 enter U at the next step. So
        # the output check already covers the state, without a pass over the
        # modes per step.
        return True

    def start_model(self, u):
        force, x, y, vx = u
        self._last_inputs = u
        self.model.start(force, x, y)
        return self.model.contact(x, y, vx, force)

    def check_inputs(self, u):
        # the plate is convex: end points on it keep every sub-step on it, and
        # the model's own check fails before the state is touched
        self.model.check_positions(u[1], u[2])

    def substep(self, h, t, u):
        force, x, y, vx = u
        self._last_inputs = u
        self.model.predict(h)
        contact = self.model.contact(x, y, vx, force)
        self.model.accept(force, x, y)
        return contact

    def run_substeps(self, h, t_base, n, inputs):
        # the sub-steps' positions are known: their sines in one call; the
        # surface of a sub-step before the step's last is not published, so
        # not computed (the tail's memory, its flexibility, the road), and
        # those sub-steps' passes over the modes are one call
        self.model.expect_positions(inputs[:, 1], inputs[:, 2])
        last = len(inputs) - 1
        self.model.roll(h, *inputs[:last].transpose(1, 0, 2))
        return self.substep(h, t_base + (n + last) * h, inputs[last])

    def publish(self, t, contact):
        force, x, y, _ = self._last_inputs
        strain = self.model.strain_outputs(x, y, force)
        self.write_outputs(*contact, strain, self._fatigue(t))    # zc, vzc, w, eps..., damage

    def _fatigue(self, t):
        """(damage_per_pass, damage_x, line_max_strain_ue): from the line's
        history at the stop time (rainflow over the whole history, once), else 0."""
        stop = self._stop_time
        if self.model.params.strain_points == 0 or stop is None or \
                t < stop - TIME_SLACK * max(abs(stop), 1.0):
            return [0.0, 0.0, 0.0]
        line_x, damage, peak = self.model.line_fatigue()
        worst = int(damage.argmax())
        return [float(damage[worst]), float(line_x[worst]), peak * 1e6]

    def get_model_state(self):
        # exact: no pass over the modes to take it, the steps after it bitwise
        # as without it (Pavement.get_state)
        return self.model.get_state(exact=True)

    def set_model_state(self, state):
        self.model.set_state(state)
