"""Wall time of the co-simulation (Jacobi and iterative, H = dt) and of the
reference solver on the same baseline, measured in one run, and their ratio.

    python benchmarks/cosim_vs_reference.py [--duration 1] [--set NAME=VALUE ...]
"""
import argparse
import os
import platform

from master.export.build import ensure_fmus
from master.config import load_config
from master.cosim import run_cosim
from master.reference import run_reference


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=1.0)
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--algorithms", default="jacobi,iterative")
    args = ap.parse_args(argv)
    cfg = load_config(overrides=args.set + [f"duration={args.duration}", "run_in=0"])
    ensure_fmus()                 # building is not part of the measurement
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores; "
          f"{cfg.pavement.NM} x {cfg.pavement.NN} modes, dt = {cfg.simulation.dt:g} s, "
          f"{args.duration:g} s simulated (+ {cfg.simulation.preroll:g} s vehicle pre-roll)")
    # untimed: the first use of the kernels may compile them (clean checkout)
    run_reference(load_config(overrides=args.set + ["duration=0.05", "run_in=0"]))
    _, ref = run_reference(cfg)
    print("| run | wall (s) | ratio to reference | MA1 | MZr |")
    print("|---|---|---|---|---|")
    print(f"| reference | {ref['wall_s']:.2f} | 1.00 | {ref['MA1']:.6f} | {ref['MZr']:.6f} |")
    for algorithm in args.algorithms.split(","):
        _, s = run_cosim(cfg, algorithm)
        print(f"| co-simulation, {algorithm} | {s['wall_s']:.2f} | {s['wall_s'] / ref['wall_s']:.2f} "
              f"| {s['MA1']:.6f} | {s['MZr']:.6f} |", flush=True)


if __name__ == "__main__":
    main()
