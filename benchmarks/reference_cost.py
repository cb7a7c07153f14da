"""Cost of the reference solver against the mode count.

Prints, per NM x NN, the wall time per step, the mode-steps per second, the
largest stable step and the projected wall time of the baseline run (at the
baseline dt, or the largest stable step if smaller). Measured on this machine
in one run; figures, not a timed test.

    python benchmarks/reference_cost.py [--steps 300]
"""
import argparse
import os
import platform
import time

from master.config import load_config
from master.reference import ReferenceSolver

GRID = [(10, 2), (30, 4), (100, 10), (300, 12), (550, 22), (1094, 44), (1458, 58), (2200, 88)]


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=300)
    args = ap.parse_args(argv)
    base = load_config()
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"python {platform.python_version()}")
    print("| NM x NN | modes | ms/step | Mmode-steps/s | stable dt (s) | baseline run (s) |")
    print("|---|---|---|---|---|---|")
    for nm, nn in GRID:
        cfg = base.replace(NM=nm, NN=nn)
        solver = None
        try:
            solver = ReferenceSolver(cfg)
        except Exception:
            cfg = cfg.replace(dt=1e-5)
            solver = ReferenceSolver(cfg)
        limit = solver.pavement.max_stable_step()
        for _ in range(20):
            solver.step()          # warm-up: the first steps compile the kernel
        t0 = time.perf_counter()
        for _ in range(args.steps):
            solver.step()
        per_step = (time.perf_counter() - t0) / args.steps
        dt = min(base.simulation.dt, limit)
        projected = per_step * base.simulation.duration / dt
        print(f"| {nm} x {nn} | {nm * nn} | {per_step * 1e3:.3f} | {nm * nn / per_step / 1e6:.1f} "
              f"| {limit:.3g} | {projected:.1f} |", flush=True)


if __name__ == "__main__":
    main()
