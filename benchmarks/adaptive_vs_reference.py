"""The adaptive co-simulation against the reference solver, side by side in
one process (issue 13's first target): wall time of the reference at its
default step and of adaptive runs at one tolerance, taken in turn and
repeated (the machine is shared: each round runs every case once, so a
slow spell hits all of them), with the true errors in MA1 and MZr (and
the largest of ab, w1, Ft1) against that reference.

    python benchmarks/adaptive_vs_reference.py [--tolerance 1e-3] [--repeat 3]
        [--duration S] [--set NAME=VALUE ...]

Default: the baseline (master/data/paper.toml), 4 s simulated. The
wall times are run_cosim's and run_reference's own ``wall_s`` (from the
start of the run to its summary: the FMUs' instantiation, the vehicle's
pre-roll and the start-up loop included; the FMUs' build is not). Beside
them the process's CPU time of each whole call (time.process_time: the FMUs
run in this process), a steadier measure on a shared machine.
"""
import argparse
import os
import statistics
import time

from master.config import load_config
from master.cosim import adaptive as adaptive_module
from master.cosim.run import run_cosim
from master.cosim.verify import SIGNALS, true_errors
from master.reference import run_reference


class NoRollback(adaptive_module.AdaptiveAlgorithm):
    """The defect estimator that only sets the next H (rollback=False)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, rollback=False, **kwargs)


#: (label, run_cosim options, driver class)
CASES = (
    ("adaptive defect, extrap. 2", dict(extrapolation=2, estimator="defect"), None),
    ("adaptive defect, extrap. 2, no rollback", dict(extrapolation=2, estimator="defect"),
     NoRollback),
    ("adaptive defect, extrap. 1", dict(extrapolation=1, estimator="defect"), None),
    ("adaptive energy, extrap. 1", dict(extrapolation=1, estimator="energy"), None),
    ("adaptive richardson, extrap. 1", dict(extrapolation=1, estimator="richardson"), None),
)


def adaptive_run(config, tolerance, options, driver):
    original = adaptive_module.AdaptiveAlgorithm
    if driver is not None:
        adaptive_module.AdaptiveAlgorithm = driver
    try:
        return run_cosim(config, "jacobi", adaptive=tolerance, **options)
    finally:
        adaptive_module.AdaptiveAlgorithm = original


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--tolerance", type=float, default=1e-3)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--duration", type=float)
    ap.add_argument("--cases", help="comma-separated case numbers (default all): "
                    + "; ".join(f"{i} {label}" for i, (label, _, _) in enumerate(CASES)))
    ap.add_argument("--set", action="append", default=[])
    args = ap.parse_args(argv)
    overrides = list(args.set) + ([f"duration={args.duration}"] if args.duration else [])
    config = load_config(overrides=overrides)
    cases = CASES if not args.cases else [CASES[int(i)] for i in args.cases.split(",")]
    short = config.replace(duration=min(0.05, config.simulation.duration), run_in=0)
    run_reference(short)                       # warm-up: imports, compiled kernels, FMU build
    run_cosim(short, "jacobi", extrapolation=1)
    walls = {"reference": []}
    cpus = {"reference": []}
    results = {}
    for round_ in range(args.repeat):
        cpu = time.process_time()
        ref_rows, ref = run_reference(config)
        cpus["reference"].append(time.process_time() - cpu)
        walls["reference"].append(ref["wall_s"])
        for label, options, driver in cases:
            cpu = time.process_time()
            rows, summary = adaptive_run(config, args.tolerance, options, driver)
            cpus.setdefault(label, []).append(time.process_time() - cpu)
            walls.setdefault(label, []).append(summary["wall_s"])
            results[label] = (summary, true_errors(rows, summary, ref_rows, ref))
        print(f"round {round_ + 1}: " + ", ".join(f"{k} {v[-1]:.2f} s" for k, v in walls.items()),
              flush=True)
    ref_wall = statistics.median(walls["reference"])
    ref_cpu = statistics.median(cpus["reference"])
    print(f"\n{config.pavement.NM * config.pavement.NN} modes, dt = {config.simulation.dt:g} s, "
          f"{config.simulation.duration:g} s simulated, TOL {args.tolerance:g}, median of "
          f"{args.repeat} rounds (load average at the end: "
          f"{', '.join(f'{x:.1f}' for x in os.getloadavg())})")
    print("| run | steps | rej. | H (ms) | wall (s), rounds | wall / reference | CPU (s) | "
          "CPU / reference | estimate | true MA1 | true MZr | largest true of ab, w1, Ft1 |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    rounds = lambda xs: ", ".join(f"{x:.2f}" for x in xs)
    print(f"| reference solver | {ref['steps']} | - | {config.simulation.dt * 1e3:g} | "
          f"{ref_wall:.2f} ({rounds(walls['reference'])}) | 1 | {ref_cpu:.2f} "
          f"({rounds(cpus['reference'])}) | 1 | - | - | - | - |")
    for label, _, _ in cases:
        s, t = results[label]
        wall, cpu = statistics.median(walls[label]), statistics.median(cpus[label])
        print(f"| {label} | {s['steps']} | {s['rejected_steps']} | "
              f"{s['H_min'] * 1e3:.3g}-{s['H_max'] * 1e3:.3g} | {wall:.2f} "
              f"({rounds(walls[label])}) | {wall / ref_wall:.2f} | {cpu:.2f} "
              f"({rounds(cpus[label])}) | {cpu / ref_cpu:.2f} | "
              f"{s['error_estimate']:.2e} | {t['MA1']:.2e} | {t['MZr']:.2e} | "
              f"{max(t[k] for k in SIGNALS):.2e} |")


if __name__ == "__main__":
    main()
