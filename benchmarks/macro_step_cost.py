"""A macro step's own cost, each part measured alone (issue 13's third
target: the FMI calls and the master at most 50 us a step at 9 modes):

- FMI: the six calls of a Jacobi macro step (setReal, doStep, getReal on
  each FMU, through master.cosim.slaves.FMUSlave) with the models' hooks
  (substep, publish, check_inputs) replaced by no-ops inside the FMUs: what
  fmpy's ctypes call, the FMU's loader, pythonfmu (or the signal window) and
  the slave adapter fmu_src/common.py cost. With the signal window, and
  with VRCOSIM_FMU_WINDOW=off (every call through pythonfmu's bridge).
- master: the run loop of run_cosim (FixedSteps over Jacobi with linear
  extrapolation, the recording and energy observers, interrupts.check) over
  two slaves that do nothing but hand back an array.

- yardstick: a fixed mix of small numpy and Python calls (yardstick_cost),
  the machine's speed at the kind of work the other two parts are made
  of; the own cost over it is a figure that a slower day moves less.

Each figure is the process's CPU time per macro step, the smallest of
``--rounds`` rounds, each part in a fresh process. Figures, not a timed
test; on a shared machine they are noisy.

    python benchmarks/macro_step_cost.py [--rounds 7] [--steps 4000]
"""
import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def fmi_cost(rounds, steps):
    """CPU us per macro step of the six FMI calls, models as no-ops."""
    import gc
    import numpy as np
    from master.config import load_config
    from master.cosim.run import initialize, open_slaves
    from master.coupling import FORCES, PAVEMENT_TO_VEHICLE, POSITIONS, TIRES
    from master.export.build import ensure_fmus
    cfg = load_config(overrides={"NM": 3, "NN": 3, "duration": 1e4, "preroll": 0.1})
    slaves = open_slaves(cfg, ensure_fmus(None))
    initialize(slaves)
    vehicle, pavement = slaves["vehicle"], slaves["pavement"]
    for model in [o for o in gc.get_objects()
                  if type(o).__name__ in ("Vehicle", "Pavement") and hasattr(o, "_do_step")]:
        result = model.substep(cfg.simulation.dt, model.time, model._read_inputs())
        model.substep = lambda h, t, u, _result=result: _result
        model.publish = lambda t, result: None
        model.check_inputs = lambda u: None
    vehicle_in, pavement_in = tuple(PAVEMENT_TO_VEHICLE), tuple(POSITIONS) + tuple(FORCES)
    vehicle_out = tuple(FORCES) + tuple(POSITIONS) + ("ab", "zb", "theta", "phi") + tuple(
        f"zt{i}" for i in TIRES)
    pavement_out = tuple(PAVEMENT_TO_VEHICLE) + tuple(f"w{i}" for i in TIRES)
    u_vehicle = pavement.get_outputs(vehicle_in)
    u_pavement = np.concatenate([vehicle.get_outputs(tuple(POSITIONS)),
                                 vehicle.get_outputs(tuple(FORCES))])
    h, clock = cfg.simulation.dt, [vehicle.time]

    def run(n):
        for _ in range(n):
            vehicle.set_inputs(vehicle_in, u_vehicle)
            pavement.set_inputs(pavement_in, u_pavement)
            vehicle.do_step(clock[0], h)
            pavement.do_step(clock[0], h)
            vehicle.get_outputs(vehicle_out)
            pavement.get_outputs(pavement_out)
            clock[0] += h
    return best_of(run, rounds, steps)


class IdleSlave:
    """A slave that steps nothing and reads the same values each time."""

    def __init__(self):
        import numpy as np
        self._values, self._rng = {}, np.random.default_rng(1)

    def set_inputs(self, names, values):
        pass

    def get_outputs(self, names):
        if names not in self._values:
            self._values[names] = self._rng.random(len(names))
        return self._values[names].copy()

    def do_step(self, t, h):
        pass

    def get_state(self):            # the start-up step is iterated with rollback
        return None

    def set_state(self, state):
        pass

    def free_state(self, state):
        pass


def master_cost(rounds, steps):
    """CPU us per macro step of run_cosim's loop over idle slaves."""
    from master import interrupts
    from master.cosim.adaptive import FixedSteps
    from master.cosim.algorithms import make_algorithm
    from master.cosim.observers import EnergyObserver, RecordingObserver
    from master.coupling import convoy_bonds, convoy_connections
    slaves = {"vehicle": IdleSlave(), "pavement": IdleSlave()}
    runs = []

    def prepare():
        observer = RecordingObserver(steps + 1)
        algorithm = make_algorithm("jacobi", slaves, convoy_connections(1), 5e-4, 1,
                                   observed=observer.outputs)
        driver = FixedSteps(algorithm, steps)
        energy = EnergyObserver(convoy_bonds(1), algorithm, steps + 1)
        first = driver.initialize()
        observer.observe(0.0, first.latest)
        energy.start(first)
        runs.append((driver, observer, energy))

    def run(_n):
        driver, observer, energy = runs.pop()
        while not driver.finished:
            interrupts.check()
            for point in driver.do_step().points:
                observer.observe(point.time, point.latest)
                energy.observe(point)
    return best_of(run, rounds, steps, prepare)


def yardstick_cost(rounds, steps):
    """CPU us of a fixed mix of small numpy and Python calls (an affine
    combination and a comparison of two 24-value arrays, a copy, a sum of
    their list), the kind the master's and the adapter's steps are made of:
    the machine's speed at this work, so that figures of different days can
    be told apart from changes of the code."""
    import numpy as np
    a, b = np.linspace(0.0, 1.0, 24), np.linspace(1.0, 2.0, 24)

    def run(n):
        for _ in range(n):
            x = 2.0 * a - b
            np.copyto(x, a, where=a == b)
            sum(x.copy().tolist())
    return best_of(run, rounds, 10 * steps)


def best_of(run, rounds, steps, prepare=None):
    if prepare:
        prepare()
    run(min(steps, 500))                   # warm: caches, first-call costs
    best = float("inf")
    for _ in range(rounds):
        if prepare:
            prepare()
        t0 = time.process_time()
        run(steps)
        best = min(best, time.process_time() - t0)
    return 1e6 * best / steps


def child(part, rounds, steps):
    parts = {"fmi": fmi_cost, "master": master_cost, "yardstick": yardstick_cost}
    cost = parts[part](rounds, steps)
    print(json.dumps({"us": cost}))


def measure(part, rounds, steps, window=True):
    env = dict(os.environ)
    if not window:
        env["VRCOSIM_FMU_WINDOW"] = "off"
    out = subprocess.run([sys.executable, __file__, "--child", part, f"--rounds={rounds}",
                          f"--steps={steps}"], cwd=ROOT, env=env, check=True,
                         capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])["us"]


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--steps", type=int, default=4000)
    ap.add_argument("--child", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        return child(args.child, args.rounds, args.steps)
    fmi = measure("fmi", args.rounds, args.steps)
    fmi_off = measure("fmi", args.rounds, args.steps, window=False)
    master = measure("master", args.rounds, args.steps)
    yardstick = measure("yardstick", args.rounds, args.steps)
    print(f"9 modes, CPU time per macro step, the smallest of {args.rounds} rounds of "
          f"{args.steps} steps (load average {os.getloadavg()[0]:.1f})")
    print("| part | us |\n|---|---|")
    print(f"| FMI calls, signal window | {fmi:.1f} |")
    print(f"| FMI calls, VRCOSIM_FMU_WINDOW=off | {fmi_off:.1f} |")
    print(f"| master (idle slaves) | {master:.1f} |")
    print(f"| own cost (window + master) | {fmi + master:.1f} |")
    print(f"\nyardstick (yardstick_cost: the machine's speed at small numpy and Python calls): "
          f"{yardstick:.2f} us; own cost = {(fmi + master) / yardstick:.1f} yardsticks")


if __name__ == "__main__":
    main()
