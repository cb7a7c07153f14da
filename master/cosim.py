"""The fmpy co-simulation of Vehicle.fmu and Pavement.fmu.

``run_cosim`` instantiates both FMUs, sets their parameters from the same
Config as the reference solver, makes the start consistent with the same
start-up loop, and steps them with a coupling algorithm at a fixed
communication step H (default: the reference solver's dt), recording the
reference solver's columns at every communication point.
"""
import dataclasses
import time as _time
from pathlib import Path

import numpy as np

from vrcommon.errors import ParameterError, SimulationError
from vehicle_fmu import Vehicle
from pavement_fmu import RoadProfile
from .algorithms import make_algorithm
from .coupling import CONNECTIONS, FORCES, PAVEMENT_TO_VEHICLE, POSITIONS, consistent_start
from .observers import RecordingObserver
from .reference import preroll_vehicle
from .results import responses

VEHICLE_START = ["start_zb", "start_theta", "start_phi", "start_zt1", "start_zt2", "start_zt3",
                 "start_zt4"]
VEHICLE_START_RATE = ["start_vzb", "start_vtheta", "start_vphi", "start_vzt1", "start_vzt2",
                      "start_vzt3", "start_vzt4"]


def fmu_parameters(config):
    """(vehicle, pavement) FMU start values from a Config: every physical
    parameter by its own name, the internal step, and the vehicle's start
    state (its pre-roll, computed with the same model code as the reference)."""
    vehicle = dataclasses.asdict(config.vehicle)
    pavement = dataclasses.asdict(config.pavement)
    vehicle["step"] = pavement["step"] = config.simulation.dt
    if config.simulation.preroll > 0:
        z, v = preroll_vehicle(Vehicle(config.vehicle), RoadProfile.from_params(config.pavement),
                               config.simulation.preroll, config.simulation.dt)
        vehicle.update(zip(VEHICLE_START, z))
        vehicle.update(zip(VEHICLE_START_RATE, v))
        vehicle["start_at_rest"] = False
    else:
        vehicle["start_at_rest"] = True
    return vehicle, pavement


def initialize(slaves):
    """Consistent start of the coupled FMUs in initialization mode (the same
    start-up loop as the reference solver), then leave initialization."""
    vehicle, pavement = slaves["vehicle"], slaves["pavement"]
    positions = dict(zip(POSITIONS, vehicle.get_outputs(POSITIONS)))

    def vehicle_forces(zc, vzc):
        vehicle.set_inputs(dict(zip(PAVEMENT_TO_VEHICLE, np.concatenate([zc, vzc]))))
        return np.asarray(vehicle.get_outputs(FORCES))

    def pavement_surface(force):
        pavement.set_inputs({**positions, **dict(zip(FORCES, np.zeros(4) if force is None
                                                     else force))})
        values = np.asarray(pavement.get_outputs(PAVEMENT_TO_VEHICLE))
        return values[:4], values[4:]

    consistent_start(vehicle_forces, pavement_surface)
    for slave in slaves.values():
        slave.exit_initialization()


def open_slaves(config, fmu_dir=None):
    """Instantiate both FMUs (built on demand) in initialization mode."""
    from .build import ensure_fmus
    from .slaves import FMUSlave
    vehicle_path, pavement_path = ensure_fmus(fmu_dir)
    vehicle_values, pavement_values = fmu_parameters(config)
    slaves = {}
    try:
        slaves["vehicle"] = FMUSlave(vehicle_path, "vehicle")
        slaves["pavement"] = FMUSlave(pavement_path, "pavement")
        stop = config.simulation.duration
        slaves["vehicle"].enter_initialization(vehicle_values, stop_time=stop)
        slaves["pavement"].enter_initialization(pavement_values, stop_time=stop)
    except Exception:
        close_slaves(slaves)
        raise
    return slaves


def close_slaves(slaves):
    for slave in slaves.values():
        slave.close()


def run_cosim(config, algorithm="jacobi", step=None, extrapolation=None, fmu_dir=None,
              observer=None, **options):
    """Co-simulate the configured system.

    Parameters
    ----------
    config : master.config.Config
    algorithm : 'jacobi', 'gauss-seidel' or 'iterative'
    step : communication step H (s); default config.simulation.dt
    extrapolation : 0, 1 or 2 (default 0; the iterative scheme's first guess: 1)
    options : passed to the algorithm (order, tolerance, max_iterations)

    Returns (rows, summary) like run_reference, the summary with
    ``algorithm``, ``step``, ``extrapolation`` and the largest iteration count.
    A failure raises SimulationError with ``.rows`` holding what was recorded.
    """
    sim = config.simulation
    step = sim.dt if step is None else float(step)
    if not step > 0:
        raise ParameterError(f"parameter step={step!r} is out of range: must be > 0 s")
    steps = int(round(sim.duration / step))
    wall0 = _time.perf_counter()
    observer = observer if observer is not None else RecordingObserver(steps + 1)
    slaves = open_slaves(config, fmu_dir)
    max_iterations = 1
    try:
        alg = make_algorithm(algorithm, slaves, CONNECTIONS, step, extrapolation, **options)
        initialize(slaves)
        alg.initialize()
        observer.observe(0.0, slaves)
        for n in range(steps):
            report = alg.do_step(n)
            max_iterations = max(max_iterations, report.iterations)
            observer.observe(alg.time(n + 1), slaves)
    except SimulationError as exc:
        exc.rows = observer.rows()
        raise
    finally:
        close_slaves(slaves)
    rows = observer.rows()
    summary = dict(responses(rows, sim.run_in), wall_s=_time.perf_counter() - wall0,
                   algorithm=algorithm, step=step,
                   extrapolation=alg.extrapolation, steps=steps,
                   modes=config.pavement.NM * config.pavement.NN, max_iterations=max_iterations)
    return rows, summary
