"""What a macro step costs the master, at a small pavement (9 modes by
default), for the fixed-step Jacobi scheme and the adaptive one with each
estimator: the time of the run loop (the drivers' do_step and the
observers) per communication step, split into the FMI calls (timed around
each call of the slave interface) and the master's own Python (the rest:
algorithm, extrapolation, estimator, energy ledger, observers).
Instantiation, the vehicle's pre-roll and the start are not counted.

    python benchmarks/adaptive_cost.py [--duration 1] [--set NAME=VALUE ...]
"""
import argparse
import time
from collections import defaultdict

from master.config import load_config
from master.cosim import run_cosim
from master.cosim.adaptive import AdaptiveAlgorithm, FixedSteps
from master.cosim.observers import EnergyObserver, RecordingObserver
from master.cosim.slaves import FMUSlave
from master.export.build import ensure_fmus

CALLS = ("set_inputs", "get_outputs", "do_step", "get_state", "set_state", "free_state")


def timed(owners, totals, key):
    """Wrap the methods (class, name) in ``owners`` with a timer adding to totals[key] (s)."""
    for cls, name in owners:
        original = getattr(cls, name)

        def wrapper(self, *args, _original=original):
            t0 = time.perf_counter()
            try:
                return _original(self, *args)
            finally:
                totals[key] += time.perf_counter() - t0
        setattr(cls, name, wrapper)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=1.0)
    ap.add_argument("--set", action="append", default=["NM=3", "NN=3"])
    args = ap.parse_args(argv)
    cfg = load_config(overrides=args.set + [f"duration={args.duration}", "run_in=0",
                                            "preroll=1"])
    ensure_fmus()
    totals = defaultdict(float)
    timed([(FMUSlave, name) for name in CALLS], totals, "fmi")
    timed([(AdaptiveAlgorithm, "do_step"), (FixedSteps, "do_step"),
           (RecordingObserver, "observe"), (EnergyObserver, "observe")], totals, "loop")
    print(f"{cfg.pavement.NM} x {cfg.pavement.NN} modes, dt = {cfg.simulation.dt:g} s, "
          f"{args.duration:g} s simulated")
    print("| run | steps | run loop (s) | per step (us) | FMI calls per step (us) | "
          "master per step (us) |")
    print("|---|---|---|---|---|---|")
    runs = (("jacobi, extrap. 1, H = dt", {}),
            ("jacobi, extrap. 1, H = 8 dt", dict(step=8 * cfg.simulation.dt)),
            ("adaptive energy, TOL 1e-3", dict(adaptive=1e-3, estimator="energy")),
            ("adaptive richardson, TOL 1e-3", dict(adaptive=1e-3, estimator="richardson")))
    run_cosim(cfg.replace(duration=0.01), "jacobi", extrapolation=1)      # warm-up
    for label, options in runs:
        _, s = run_cosim(cfg, "jacobi", extrapolation=1, **options)
        totals.clear()
        _, s = run_cosim(cfg, "jacobi", extrapolation=1, **options)
        loop, calls, n = totals["loop"], totals["fmi"], s["steps"]
        print(f"| {label} | {n} | {loop:.2f} | {1e6 * loop / n:.0f} | {1e6 * calls / n:.0f} | "
              f"{1e6 * (loop - calls) / n:.0f} |", flush=True)
    print("(each run twice, the second measured; the FMI column also holds the few calls "
          "of the start-up loop)")


if __name__ == "__main__":
    main()
