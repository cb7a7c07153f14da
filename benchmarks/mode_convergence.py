"""Mode-convergence study: MZr and MA1 of the baseline against NM x NN.

The truncation is set by a wavenumber cut-off c / l, with l = (D/K)^(1/4) the
plate's characteristic length: NM = c L / (pi l), NN = c B / (pi l)
(master.study.modes.modes_for_cutoff; ``vrcosim modes`` / master.study.modes.modes find
the smallest cut-off within a target of the extrapolated converged MZr).
Prints a Markdown table (docs/MODEL.md quotes it).

    python benchmarks/mode_convergence.py [--cutoffs 1,2,3,4,5,6] [--duration 2]
"""
import argparse
import time

from master.config import load_config
from master.study.modes import modes_for_cutoff
from master.reference import run_reference
from pavement_fmu import Pavement


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--cutoffs", default="1,2,3,4,5,6")
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--set", action="append", default=[])
    args = ap.parse_args(argv)
    base = load_config(overrides=args.set + [f"duration={args.duration}"])
    print("| c | NM x NN | modes | dt (s) | MZr (mm) | MA1 (m/s^2) | wall (s) |")
    print("|---|---|---|---|---|---|---|")
    for c in [float(s) for s in args.cutoffs.split(",")]:
        nm, nn = modes_for_cutoff(base, c)
        cfg = base.replace(NM=nm, NN=nn)
        limit = Pavement(cfg.pavement).max_stable_step()
        dt = min(base.simulation.dt, 0.9 * limit)
        cfg = cfg.replace(dt=dt)
        t0 = time.perf_counter()
        _, s = run_reference(cfg)
        print(f"| {c:g} | {nm} x {nn} | {nm * nn} | {dt:.3g} | {s['MZr']:.5f} | {s['MA1']:.5f} "
              f"| {time.perf_counter() - t0:.1f} |", flush=True)


if __name__ == "__main__":
    main()
