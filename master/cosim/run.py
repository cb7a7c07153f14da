"""The fmpy co-simulation of Vehicle.fmu and Pavement.fmu.

``run_cosim`` instantiates both FMUs, sets their parameters from the same
Config as the reference solver, makes the start consistent with the same
start-up loop, and steps them with a coupling algorithm at a fixed
communication step H (default: the reference solver's dt), recording the
reference solver's columns at every communication point.

How the run starts (``start``): ``"loop"`` (default) runs the start-up loop
in initialization mode; ``"generic"`` starts the way a generic master does
with an exported system (master/export/toolchains.py): the FMU inputs get the start
values the loop would end with (``start_inputs``), initialization mode is
left at once, and the first step's inputs are the outputs read after it;
``"fmpy-ssp"`` is ``"generic"`` with the first step's inputs 0, as fmpy
0.3.32's SSP loop (its connectors all start at 0). See docs/TOOLCHAINS.md.
"""
import dataclasses
import time as _time

import numpy as np

from vrcommon.errors import ParameterError, SimulationError
from vehicle_fmu import Vehicle
from pavement_fmu import Pavement, make_road
from pavement_fmu.road import FILE
from .. import interrupts
from .algorithms import make_algorithm
from ..config import step_count, with_strain_line
from ..coupling import (FORCES, PAVEMENT_TO_VEHICLE, POSITIONS, TIRES, consistent_start,
                        convoy_bonds, convoy_connections, pavement_port, vehicle_slaves)
from .observers import EnergyObserver, RecordingObserver
from ..reference import preroll_vehicle
from ..results import convoy_summary, fatigue_summary, recorded_run

VEHICLE_START = ["start_zb", "start_theta", "start_phi", "start_zt1", "start_zt2", "start_zt3",
                 "start_zt4"]
VEHICLE_START_RATE = ["start_vzb", "start_vtheta", "start_vphi", "start_vzt1", "start_vzt2",
                      "start_vzt3", "start_vzt4"]


def fmu_parameters(config):
    """(vehicle, pavement) FMU start values from a Config: every physical
    parameter by its own name, the internal step, and the vehicle's start
    state (its pre-roll, computed with the same model code as the reference).
    The vehicle is config.vehicle (a convoy's: :func:`convoy_parameters`)."""
    return vehicle_parameters(config, config.vehicle), pavement_parameters(config)


def convoy_parameters(config):
    """([vehicle, ...], pavement) FMU start values: one Vehicle.fmu's per
    vehicle of the configuration (each prerolled alone), Pavement.fmu's."""
    return ([vehicle_parameters(config, v) for v in config.vehicles],
            pavement_parameters(config))


def pavement_parameters(config):
    """Pavement.fmu's start values: its parameters and the internal step."""
    pavement = dataclasses.asdict(config.pavement)
    pavement["step"] = config.simulation.dt
    if config.pavement.road != FILE:
        # the FMU's default (no file) and not used: exports stay as they were
        del pavement["road_file"], pavement["road_file_max_spacing"]
    return pavement


def vehicle_parameters(config, params):
    """Vehicle.fmu's start values for the vehicle of VehicleParams ``params``:
    its parameters, the internal step and its start state."""
    vehicle = dataclasses.asdict(params)
    vehicle["step"] = config.simulation.dt
    # an export's value, the FMU's default: a host's fresh process would
    # compile (open_slaves sets it for this process, whose cache serves it)
    vehicle["fast_kernel"] = False
    if config.simulation.preroll > 0:
        z, v = preroll_vehicle(Vehicle(params, compiled=True), make_road(config.pavement),
                               config.simulation.preroll, config.simulation.dt)
        vehicle.update(zip(VEHICLE_START, z))
        vehicle.update(zip(VEHICLE_START_RATE, v))
        vehicle["start_at_rest"] = False
    else:
        vehicle["start_at_rest"] = True
    return vehicle


def start_inputs(config, vehicle_values=None):
    """The inputs the FMUs hold when the start-up loop of :func:`initialize`
    ends, computed with the plain models (the same calls in the same order as
    the FMUs make in the loop, so the same numbers): {"vehicle": {zc1..,
    vzc1..}, "pavement": {Ft1.., xt1.., yt1.., vxt1..}} (a convoy: one entry
    per vehicle slave, master.coupling.vehicle_slaves, and the pavement's
    4 N ports). An FMU whose inputs start at these values starts
    consistently without any exchange in initialization mode.
    ``vehicle_values``: fmu_parameters(config)[0], or a list of them, one
    per vehicle (convoy_parameters(config)[0]; computed when omitted)."""
    if vehicle_values is None:
        vehicle_values = convoy_parameters(config)[0]
    if isinstance(vehicle_values, dict):
        vehicle_values = [vehicle_values]
    vehicles = [Vehicle(p) for p in config.vehicles]
    tires = 4 * len(vehicles)
    pavement = Pavement(config.pavement, tires=tires)
    x, y, vx = (np.concatenate(c) for c in zip(*(v.contact_positions(0.0) for v in vehicles)))
    states = []
    for values in vehicle_values:
        if values["start_at_rest"]:
            states.append((None, None))
        else:
            states.append((np.array([values[n] for n in VEHICLE_START]),
                           np.array([values[n] for n in VEHICLE_START_RATE])))
    parts = [slice(4 * k, 4 * k + 4) for k in range(len(vehicles))]
    last = {}

    def vehicle_forces(zc, vzc):
        last["vehicles"] = [np.concatenate([zc[part], vzc[part]]) for part in parts]
        return np.concatenate([vehicle.output_forces(vehicle.start(zc[part], vzc[part], z, v))
                               for vehicle, part, (z, v) in zip(vehicles, parts, states)])

    def pavement_surface(force):
        force = np.zeros(tires) if force is None else np.asarray(force, dtype=float)
        last["pavement"] = force
        pavement.start(force, x, y)
        zc, vzc, _ = pavement.contact(x, y, vx, force)
        return zc, vzc

    consistent_start(vehicle_forces, pavement_surface)
    out = {name: dict(zip(PAVEMENT_TO_VEHICLE, map(float, values)))
           for name, values in zip(vehicle_slaves(len(vehicles)), last["vehicles"])}
    ports = [f"{n}{i}" for n in ("Ft", "xt", "yt", "vxt") for i in range(1, tires + 1)]
    out["pavement"] = dict(zip(ports, map(float, np.concatenate([last["pavement"], x, y, vx]))))
    return out


START_MODES = ("loop", "generic", "fmpy-ssp")


def initialize(slaves, start="loop", inputs=None):
    """Start the coupled FMUs in initialization mode, then leave it.

    ``start="loop"``: the consistent start-up loop (the same as the reference
    solver's). Otherwise the inputs are set to ``inputs`` ({slave: {name:
    value}}, see :func:`start_inputs`) and initialization is left at once.
    """
    if start != "loop":
        for name, slave in slaves.items():
            slave.set_inputs(tuple(inputs[name]), list(inputs[name].values()))
            slave.exit_initialization()
        return
    pavement = slaves["pavement"]
    # every vehicle (one, or a convoy's: vehicle k's tire i is the pavement's 4 k + i)
    vehicles = [slave for name, slave in slaves.items() if name != "pavement"]
    ports = lambda names: [pavement_port(n, k) for k in range(len(vehicles)) for n in names]
    positions = np.concatenate([v.get_outputs(POSITIONS) for v in vehicles])
    surface_ports = [f"zc{i}" for i in range(1, 4 * len(vehicles) + 1)] + \
        [f"vzc{i}" for i in range(1, 4 * len(vehicles) + 1)]
    inputs_of_pavement = ports(POSITIONS) + ports(FORCES)

    def vehicle_forces(zc, vzc):
        forces = []
        for k, vehicle in enumerate(vehicles):
            part = slice(4 * k, 4 * k + 4)
            vehicle.set_inputs(PAVEMENT_TO_VEHICLE, np.concatenate([zc[part], vzc[part]]))
            forces.append(vehicle.get_outputs(FORCES))
        return np.concatenate(forces)

    def pavement_surface(force):
        force = np.zeros(4 * len(vehicles)) if force is None else force
        pavement.set_inputs(inputs_of_pavement, np.concatenate([positions, force]))
        values = pavement.get_outputs(surface_ports)
        half = len(values) // 2
        return values[:half], values[half:]

    consistent_start(vehicle_forces, pavement_surface)
    for slave in slaves.values():
        slave.exit_initialization()


def open_slaves(config, paths, values=None):
    """Instantiate the FMUs, ``paths`` = (Vehicle.fmu, Pavement.fmu), in
    initialization mode: one Vehicle.fmu per vehicle (master.coupling.
    vehicle_slaves names them) and Pavement.fmu; ``values``:
    convoy_parameters(config) (or fmu_parameters(config) for one vehicle),
    computed when omitted."""
    from .slaves import FMUSlave
    vehicle_path, pavement_path = paths
    vehicle_values, pavement_values = convoy_parameters(config) if values is None else values
    if isinstance(vehicle_values, dict):
        vehicle_values = [vehicle_values]
    slaves = {}
    try:
        names = vehicle_slaves(len(vehicle_values))
        for name in names:
            slaves[name] = FMUSlave(vehicle_path, name)
        slaves["pavement"] = FMUSlave(pavement_path, "pavement")
        stop = config.simulation.duration
        for name, values_of_vehicle in zip(names, vehicle_values):
            if "fast_kernel" in slaves[name].variables:
                # this process's numba cache serves it (not an export's
                # setting: a host's fresh process would compile)
                values_of_vehicle = dict(values_of_vehicle, fast_kernel=True)
            slaves[name].enter_initialization(values_of_vehicle, stop_time=stop)
        slaves["pavement"].enter_initialization(pavement_values, stop_time=stop)
    except Exception:
        close_slaves(slaves)
        raise
    return slaves


def close_slaves(slaves):
    for slave in slaves.values():
        slave.close()


#: what the Richardson estimate of an adaptive run looks at: the exchanged
#: forces and surface, the body acceleration and the deflections
ESTIMATED = {"vehicle": tuple(FORCES) + ("ab",),
             "pavement": tuple(PAVEMENT_TO_VEHICLE) + tuple(f"w{i}" for i in TIRES)}


def estimated(vehicles=1):
    """ESTIMATED for ``vehicles`` Vehicle.fmu instances on one Pavement.fmu."""
    if vehicles == 1:
        return ESTIMATED
    out = {name: ESTIMATED["vehicle"] for name in vehicle_slaves(vehicles)}
    out["pavement"] = tuple(pavement_port(n, k) for n in ESTIMATED["pavement"]
                            for k in range(vehicles))
    return out


def pavement_fatigue(slave, params):
    """The fatigue result (master.results.fatigue_summary) from Pavement.fmu's
    damage_per_pass, damage_x and line_max_strain_ue, which it sets at the
    stop time from the line's strain history."""
    if params.strain_points == 0:
        return fatigue_summary()
    damage, where, peak = slave.get_outputs(("damage_per_pass", "damage_x",
                                             "line_max_strain_ue"))
    return fatigue_summary(damage, peak * 1e-6, where)


def run_cosim(config, algorithm="jacobi", step=None, extrapolation=None, fmu_dir=None,
              observer=None, start="loop", sink=None, progress=None, adaptive=None,
              estimator="richardson", step_min=None, step_max=None, defect_weighting=None,
              **options):
    """Co-simulate the configured system.

    Parameters
    ----------
    config : master.config.Config
    algorithm : 'jacobi', 'gauss-seidel' or 'iterative'
    step : communication step H (s); default config.simulation.dt (adaptive:
        the first H, default step_min)
    extrapolation : 0, 1 or 2 (default 0; the iterative scheme's first guess: 1)
    start : 'loop', 'generic' or 'fmpy-ssp' (module docstring)
    sink : master.results.CsvStream the recorded rows are streamed to
        (with the default observer)
    progress : master.progress.RunProgress shown as the run goes (with the
        default observer)
    adaptive : None (fixed H) or the tolerance of the error-controlled step
        (master/cosim/adaptive.py), with ``estimator`` ('richardson',
        'energy', 'defect') and the bounds ``step_min``, ``step_max`` (s, multiples of
        config.simulation.dt)
    defect_weighting : the defect estimator's 'force' (its default:
        master.cosim.adaptive.RUN_WEIGHTING, with each vehicle's kt<i> (N/m)
        and ct<i> (N s/m) of config.vehicles) or 'input' weighting
        (master.cosim.adaptive.InputDefect); None: the default
    options : passed to the algorithm (order, tolerance, max_iterations)

    Returns (rows, summary) like run_reference, the summary with
    ``algorithm``, ``step``, ``extrapolation``, the largest iteration count,
    ``steps`` (communication steps taken), ``rejected_steps``, ``H_min``,
    ``H_max`` (s), ``defect_weighting`` (the defect estimator's, else
    None), ``error_estimate`` (adaptive: the largest accepted estimate;
    fixed H: the largest energy indicator) and the interface
    energy (master.cosim.observers.EnergyObserver.summary).
    A failure raises SimulationError, an interruption (master.interrupts)
    Interrupted, with ``.rows`` holding what was recorded, all handed to the
    sink; the FMUs are freed and their unpacked copies removed either way.
    """
    from .adaptive import AdaptiveAlgorithm, FixedSteps, run_weighting, step_bounds, tire_weights
    defect_weighting = run_weighting(estimator, defect_weighting)
    config = with_strain_line(config)
    sim = config.simulation
    if adaptive is None:
        step = sim.dt if step is None else float(step)
        if not step > 0:
            raise ParameterError(f"parameter step={step!r} is out of range: must be > 0 s")
        steps = step_count(sim.duration, step, "step")
    else:
        steps = step_count(sim.duration, sim.dt)
        step_bounds(sim.dt, adaptive, estimator, step_min, step_max, step,  # before any FMU
                    algorithm, defect_weighting)
    if start not in START_MODES:
        raise ParameterError(f"unknown start {start!r} (known: {', '.join(START_MODES)})")
    vehicles = len(config.vehicles)
    from ..export.build import ensure_fmus
    # a build on demand is not part of the run's wall time
    paths = ensure_fmus(fmu_dir, tires=4 * vehicles)
    wall0 = _time.perf_counter()
    observer = (observer if observer is not None
                else RecordingObserver(steps + 1, sink, progress, vehicles))
    values = convoy_parameters(config)
    inputs = None if start == "loop" else start_inputs(config, values[0])
    connections, bonds = convoy_connections(vehicles), convoy_bonds(vehicles)
    max_iterations = 1
    with recorded_run(observer, progress):
        slaves = open_slaves(config, paths, values)
        driver = None
        try:
            alg = make_algorithm(algorithm, slaves, connections, sim.dt if step is None else step,
                                 extrapolation, observed=observer.outputs, **options)
            if adaptive is None:
                driver = FixedSteps(alg, steps)
            else:
                tires = (tire_weights(dict(zip(vehicle_slaves(vehicles), config.vehicles)),
                                      TIRES) if defect_weighting == "force" else None)
                driver = AdaptiveAlgorithm(alg, sim.dt, steps, adaptive, estimator, step_min,
                                           step_max, step, signals=estimated(vehicles),
                                           bonds=bonds, weighting=defect_weighting,
                                           tires=tires)
            energy = EnergyObserver(bonds, alg, steps + 1)
            initialize(slaves, start, inputs)
            first = driver.initialize()
            if start == "fmpy-ssp":
                alg.extrapolator.set_state(([np.zeros_like(alg.extrapolator.history[0])], [0]))
            observer.observe(0.0, first.latest)
            energy.start(first)
            while not driver.finished:
                interrupts.check()
                report = driver.do_step()
                max_iterations = max(max_iterations, report.iterations)
                for point in report.points:
                    observer.observe(point.time, point.latest)
                    energy.observe(point)
            fatigue = pavement_fatigue(slaves["pavement"], config.pavement)
        finally:
            try:
                if driver is not None:
                    driver.close()
            finally:
                close_slaves(slaves)
    rows = observer.rows()
    energy_summary = energy.summary()
    loads = [Vehicle(v).static_wheel_load for v in config.vehicles]
    summary = dict(convoy_summary(rows, config, loads, fatigue),
                   wall_s=_time.perf_counter() - wall0,
                   algorithm=algorithm, step=step,
                   extrapolation=alg.extrapolation, steps=energy.count - 1,
                   modes=config.pavement.NM * config.pavement.NN, max_iterations=max_iterations,
                   rejected_steps=driver.rejected, H_min=driver.h_used[0],
                   H_max=driver.h_used[1], adaptive=adaptive,
                   estimator=estimator if adaptive is not None else "energy",
                   defect_weighting=(defect_weighting if adaptive is not None
                                     and estimator == "defect" else None),
                   error_estimate=(driver.error_estimate if adaptive is not None
                                   else energy_summary["energy_indicator_max"]),
                   tolerance_violations=driver.violations, **energy_summary)
    return rows, summary
