"""What a macro step costs, at a small pavement (9 modes by default), for
the fixed-step Jacobi scheme and the adaptive one with each estimator: the
time of the run loop (the drivers' do_step and the observers) per
communication step, split three ways:

- models: the slaves' model hooks (``substep``, ``publish``: the vehicle's
  and the plate's own equations), timed inside the FMUs' Python;
- FMI: the rest of the FMI calls (fmpy's ctypes call, the FMU's loader
  and its signal window or pythonfmu's C++ bridge, the slaves' adapter
  fmu_src/common.py: input checks and interpolation, getReal/setReal, the
  state), timed around each call of the slave interface, less the models'
  time (the timers' own Python per call is in it too: for the parts
  measured alone, without timers, see benchmarks/macro_step_cost.py);
- master: the rest (algorithm, extrapolation, estimator, energy ledger,
  observers).

"Own cost" = FMI + master: what a macro step costs beyond the models (issue
13's third target: at most 50 us at 9 modes). Only calls made inside the
run loop are counted: instantiation, the vehicle's pre-roll, the start-up
loop and the final fatigue read are not.

    python benchmarks/adaptive_cost.py [--duration 1] [--repeat 3] [--set NAME=VALUE ...]
"""
import argparse
import statistics
import sys
import time
from collections import defaultdict
from pathlib import Path

from master.config import load_config
from master.cosim import run_cosim
from master.cosim.adaptive import AdaptiveAlgorithm, FixedSteps
from master.cosim.observers import EnergyObserver, RecordingObserver
from master.cosim.slaves import FMUSlave
from master.export.build import ensure_fmus

CALLS = ("set_inputs", "get_outputs", "do_step", "get_state", "set_state", "free_state")
HOOKS = ("substep", "publish")


class Timers:
    """Seconds per key, counted only while ``inside`` (the run loop);
    ``clock``: time.perf_counter (wall) or time.process_time (the process's
    CPU time: steadier on a shared machine)."""

    def __init__(self, clock=time.perf_counter):
        self.totals = defaultdict(float)
        self.inside = False
        self.clock = clock

    def wrap(self, owners, key, outermost=False):
        """Time the methods (class, name) in ``owners`` into totals[key];
        ``outermost``: the call also marks ``inside``."""
        for cls, name in owners:
            original = getattr(cls, name)

            def wrapper(obj, *args, _original=original):
                if not (self.inside or outermost):
                    return _original(obj, *args)
                was, self.inside = self.inside, True
                t0 = self.clock()
                try:
                    return _original(obj, *args)
                finally:
                    self.totals[key] += self.clock() - t0
                    self.inside = was
            setattr(cls, name, wrapper)


def slave_classes():
    """The FMUs' slave classes, as pythonfmu loaded them from the unpacked
    FMUs' resources (the same interpreter runs them)."""
    temp = Path(__import__("tempfile").gettempdir())
    found = []
    for module in list(sys.modules.values()):
        path = getattr(module, "__file__", None) or ""
        if path.startswith(str(temp)) and "vrcosim-" in path:
            for name in ("Vehicle", "Pavement"):
                cls = getattr(module, name, None)
                if isinstance(cls, type) and cls not in found and hasattr(cls, "substep"):
                    found.append(cls)
    return found


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=1.0)
    ap.add_argument("--repeat", type=int, default=3, help="runs per row; the median is shown")
    ap.add_argument("--set", action="append", default=["NM=3", "NN=3"])
    ap.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                    help="wall (perf_counter) or the process's CPU time (process_time)")
    ap.add_argument("--runs", help="comma-separated row numbers (default all)")
    args = ap.parse_args(argv)
    cfg = load_config(overrides=args.set + [f"duration={args.duration}", "run_in=0",
                                            "preroll=1"])
    ensure_fmus()
    timers = Timers(time.perf_counter if args.clock == "wall" else time.process_time)
    timers.wrap([(FMUSlave, name) for name in CALLS], "fmi")
    timers.wrap([(AdaptiveAlgorithm, "do_step"), (FixedSteps, "do_step"),
                 (RecordingObserver, "observe"), (EnergyObserver, "observe")], "loop",
                outermost=True)
    run_cosim(cfg.replace(duration=0.01), "jacobi", extrapolation=1)      # warm-up, loads
    classes = slave_classes()
    timers.wrap([(cls, name) for cls in classes for name in HOOKS], "models")
    print(f"{cfg.pavement.NM} x {cfg.pavement.NN} modes, dt = {cfg.simulation.dt:g} s, "
          f"{args.duration:g} s simulated, median of {args.repeat} runs, {args.clock} clock; "
          "slave classes "
          f"timed: {', '.join(c.__name__ for c in classes)}")
    print("| run | steps | run loop (s) | per step (us) | models (us) | FMI calls (us) | "
          "master (us) | own cost: FMI + master (us) |")
    print("|---|---|---|---|---|---|---|---|")
    runs = (("jacobi, extrap. 1, H = dt", dict(extrapolation=1)),
            ("jacobi, extrap. 1, H = 8 dt", dict(extrapolation=1, step=8 * cfg.simulation.dt)),
            ("adaptive energy, extrap. 1, TOL 1e-3",
             dict(extrapolation=1, adaptive=1e-3, estimator="energy")),
            ("adaptive richardson, extrap. 1, TOL 1e-3",
             dict(extrapolation=1, adaptive=1e-3, estimator="richardson")),
            ("adaptive defect, extrap. 1, TOL 1e-3",
             dict(extrapolation=1, adaptive=1e-3, estimator="defect")),
            ("adaptive defect, extrap. 2, TOL 1e-3",
             dict(extrapolation=2, adaptive=1e-3, estimator="defect")))
    if args.runs:
        runs = [runs[int(i)] for i in args.runs.split(",")]
    for label, options in runs:
        samples = []
        for _ in range(args.repeat):
            timers.totals.clear()
            _, s = run_cosim(cfg, "jacobi", **options)
            t, n = timers.totals, s["steps"]
            samples.append((t["loop"], t["models"], t["fmi"] - t["models"],
                            t["loop"] - t["fmi"]))
        loop, models, fmi, master = (statistics.median(x) for x in zip(*samples))
        us = lambda x: f"{1e6 * x / n:.0f}"
        print(f"| {label} | {n} | {loop:.2f} | {us(loop)} | {us(models)} | {us(fmi)} | "
              f"{us(master)} | {us(fmi + master)} |", flush=True)
    print("(the timers themselves add about 0.5 us a call: some 5 us a step)")


if __name__ == "__main__":
    main()
