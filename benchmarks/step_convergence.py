"""Time-step study of the reference solver: MA1, MZr and the histories of ab
and w1 against dt, each compared with the finest step.

    python benchmarks/step_convergence.py [--steps 4e-4,2e-4,1e-4,5e-5] [--set NAME=VALUE]
"""
import argparse

import numpy as np

from master.config import load_config
from master.reference import run_reference


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", default="4e-4,2e-4,1e-4,5e-5")
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--set", action="append", default=[])
    args = ap.parse_args(argv)
    steps = sorted((float(s) for s in args.steps.split(",")), reverse=True)
    runs = {}
    for dt in steps:
        cfg = load_config(overrides=args.set + [f"duration={args.duration}", f"dt={dt}"])
        runs[dt] = run_reference(cfg)
    fine_rows, fine = runs[steps[-1]]
    print("| dt (s) | MA1 (m/s^2) | MZr (mm) | max err ab / max ab | max err w1 / max w1 | wall (s) |")
    print("|---|---|---|---|---|---|")
    for dt in steps:
        rows, s = runs[dt]
        # compare on the coarse grid's times (every dt is a multiple of the finest)
        t_fine = fine_rows["time"]
        idx = np.searchsorted(t_fine, rows["time"] - 1e-12)
        err = lambda c: np.abs(rows[c] - fine_rows[c][idx]).max() / np.abs(fine_rows[c]).max()
        tag = " (reference)" if dt == steps[-1] else ""
        print(f"| {dt:g}{tag} | {s['MA1']:.6f} | {s['MZr']:.6f} | {err('ab'):.2e} | {err('w1'):.2e} "
              f"| {s['wall_s']:.1f} |", flush=True)


if __name__ == "__main__":
    main()
