"""The adaptive co-simulation against the reference solver, side by side in
one benchmark (issue 13's first target): wall time of the reference at its
default step and of adaptive runs at one tolerance, taken in turn and
repeated (the machine is shared: each round runs every case once, so a
slow spell hits all of them), with the true errors in MA1 and MZr (and
the largest of ab, w1, Ft1) against that reference.

Each timed run is a fresh process of this script (``--one CASE``): in one
process a co-simulation run after a reference run was measured 2 to 3
times slower than alone, the reference after co-simulations up to 6
times (cause not found), which would bias any ordering. The errors are
computed here from the rows the child saves, against one reference run
of this process.

    python benchmarks/adaptive_vs_reference.py [--tolerance 1e-3] [--repeat 3]
        [--warmup 1] [--duration S] [--set NAME=VALUE ...]

Default: the baseline (master/data/paper.toml), 4 s simulated. The
wall times are run_cosim's and run_reference's own ``wall_s`` (from the
start of the run to its summary: the FMUs' instantiation, the vehicle's
pre-roll and the start-up loop included; the FMUs' build is not). Beside
them the process's CPU time of each whole call (time.process_time: the FMUs
run in this process), a steadier measure on a shared machine, and the
paired ratio: each round's run over that round's reference (run just
before it), whose median a slow spell of the machine shifts less than the
ratio of the medians.
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from master.config import load_config
from master.cosim import adaptive as adaptive_module
from master.cosim.run import run_cosim
from master.cosim.verify import SIGNALS, true_errors
from master.reference import run_reference


class NoRollback(adaptive_module.AdaptiveAlgorithm):
    """The defect estimator that only sets the next H (rollback=False)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, rollback=False, **kwargs)


class RollbackWhenGrowing(adaptive_module.AdaptiveAlgorithm):
    """The defect estimator saving the states only before a step longer
    than the last one accepted (rollback="growing")."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, rollback="growing", **kwargs)


#: (label, run_cosim options, driver class)
CASES = (
    ("adaptive defect, extrap. 2", dict(extrapolation=2, estimator="defect"), None),
    ("adaptive defect, extrap. 2, no rollback", dict(extrapolation=2, estimator="defect"),
     NoRollback),
    ("adaptive defect, extrap. 1", dict(extrapolation=1, estimator="defect"), None),
    ("adaptive energy, extrap. 1", dict(extrapolation=1, estimator="energy"), None),
    ("adaptive richardson, extrap. 1", dict(extrapolation=1, estimator="richardson"), None),
    ("adaptive defect, extrap. 2, rollback when growing",
     dict(extrapolation=2, estimator="defect"), RollbackWhenGrowing),
)


def adaptive_run(config, tolerance, options, driver):
    original = adaptive_module.AdaptiveAlgorithm
    if driver is not None:
        adaptive_module.AdaptiveAlgorithm = driver
    try:
        return run_cosim(config, "jacobi", adaptive=tolerance, **options)
    finally:
        adaptive_module.AdaptiveAlgorithm = original


def one(config, tolerance, case, rows_path):
    """Run one case (-1: the reference) here and print its figures as JSON."""
    cpu = time.process_time()
    if case < 0:
        rows, summary = run_reference(config)
    else:
        _, options, driver = CASES[case]
        rows, summary = adaptive_run(config, tolerance, options, driver)
    cpu = time.process_time() - cpu
    np.save(rows_path, rows)
    keys = ("wall_s", "steps", "rejected_steps", "H_min", "H_max", "error_estimate", "MA1",
            "MZr")
    print(json.dumps(dict({k: summary.get(k) for k in keys}, cpu_s=cpu)))


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--tolerance", type=float, default=1e-3)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--warmup", type=int, default=1,
                    help="untimed rounds first (default 1): a checkout's first runs compile "
                         "numba's caches, the vehicle's sub-step loop among them")
    ap.add_argument("--duration", type=float)
    ap.add_argument("--cases", help="comma-separated case numbers (default all): "
                    + "; ".join(f"{i} {label}" for i, (label, _, _) in enumerate(CASES)))
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--one", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--rows", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    overrides = list(args.set) + ([f"duration={args.duration}"] if args.duration else [])
    config = load_config(overrides=overrides)
    if args.one is not None:
        return one(config, args.tolerance, args.one, args.rows)
    cases = list(range(len(CASES))) if not args.cases else [int(i) for i in args.cases.split(",")]
    ref_rows, ref = run_reference(config)            # the errors' yardstick (not timed)
    run_cosim(config.replace(duration=min(0.05, config.simulation.duration), run_in=0),
              "jacobi", extrapolation=1)           # builds the FMUs if needed
    forwarded = [f"--tolerance={args.tolerance}"] + [f"--set={o}" for o in overrides]
    labels = {-1: "reference solver", **{c: CASES[c][0] for c in cases}}
    walls, cpus, results = {}, {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        for round_ in range(-args.warmup, args.repeat):
            for case in [-1] + cases:
                path = Path(tmp) / f"rows{case}.npy"
                out = subprocess.run([sys.executable, __file__, f"--one={case}",
                                      f"--rows={path}", *forwarded], check=True,
                                     capture_output=True, text=True).stdout
                figures = json.loads(out.strip().splitlines()[-1])
                if round_ < 0:
                    continue
                walls.setdefault(case, []).append(figures["wall_s"])
                cpus.setdefault(case, []).append(figures["cpu_s"])
                if case >= 0:
                    rows = np.load(path)
                    results[case] = (figures, true_errors(rows, figures, ref_rows, ref))
            if round_ < 0:
                print(f"warm-up round {args.warmup + round_ + 1} (not counted)", flush=True)
                continue
            print(f"round {round_ + 1}: " + ", ".join(f"{labels[c]} {walls[c][-1]:.2f} s"
                                                    for c in [-1] + cases), flush=True)
    ref_wall, ref_cpu = statistics.median(walls[-1]), statistics.median(cpus[-1])
    print(f"\n{config.pavement.NM * config.pavement.NN} modes, dt = {config.simulation.dt:g} s, "
          f"{config.simulation.duration:g} s simulated, TOL {args.tolerance:g}, median of "
          f"{args.repeat} rounds, each run a fresh process (load average at the end: "
          f"{', '.join(f'{x:.1f}' for x in os.getloadavg())})")
    print("| run | steps | rej. | H (ms) | wall (s), rounds | wall / reference | "
          "paired: rounds' wall / reference, median (range) | CPU (s) | "
          "CPU / reference | estimate | true MA1 | true MZr | largest true of ab, w1, Ft1 |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    rounds = lambda xs: ", ".join(f"{x:.2f}" for x in xs)
    print(f"| reference solver | {ref['steps']} | - | {config.simulation.dt * 1e3:g} | "
          f"{ref_wall:.2f} ({rounds(walls[-1])}) | 1 | 1 | {ref_cpu:.2f} ({rounds(cpus[-1])}) | "
          "1 | - | - | - | - |")
    for case in cases:
        s, t = results[case]
        wall, cpu = statistics.median(walls[case]), statistics.median(cpus[case])
        # each round's runs follow one another: a slow spell of the machine
        # hits the reference and the run of its round alike
        paired = [w / r for w, r in zip(walls[case], walls[-1])]
        print(f"| {labels[case]} | {s['steps']} | {s['rejected_steps']} | "
              f"{s['H_min'] * 1e3:.3g}-{s['H_max'] * 1e3:.3g} | {wall:.2f} "
              f"({rounds(walls[case])}) | {wall / ref_wall:.2f} | "
              f"{statistics.median(paired):.2f} ({min(paired):.2f}-{max(paired):.2f}) | {cpu:.2f} "
              f"({rounds(cpus[case])}) | {cpu / ref_cpu:.2f} | "
              f"{s['error_estimate']:.2e} | {t['MA1']:.2e} | {t['MZr']:.2e} | "
              f"{max(t[k] for k in SIGNALS):.2e} |")


if __name__ == "__main__":
    main()
