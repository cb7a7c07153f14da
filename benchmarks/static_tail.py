"""The static tail against brute force: MZr and the deflection histories of the
baseline with the tail at small cut-offs, against the ladder without it up to
c = 14 (1.04 million modes) and its extrapolation.

Settings of the mode ladder (master.study.modes): exponential integrator at
1 ms, 2 s, MZr over [run_in, 2] s. For each cut-off c (NM = c L / (pi l),
NN = c B / (pi l)) the baseline runs with ``static_tail`` true and false;
the brute-force runs (tail off) give the converged MZr by the ladder's own
Richardson fit (master.study.modes.richardson, four points) and the
reference histories w1..w4 at the largest cut-off. Prints Markdown tables
(docs/MODEL.md section 10 quotes them); figures, not a timed test.

    python benchmarks/static_tail.py [--tail-cutoffs 1,1.5,2,3] [--brute 5,7,10,12,14]
                                     [--duration 2] [--set NAME=VALUE ...]
"""
import argparse
import time

import numpy as np

from master.config import load_config
from master.reference import run_reference
from master.study.modes import EXPONENTIAL_DT, modes_for_cutoff, richardson

TIRES = ("w1", "w2", "w3", "w4")


def run(base, cutoff, tail):
    nm, nn = modes_for_cutoff(base, cutoff)
    t0 = time.perf_counter()
    rows, s = run_reference(base.replace(NM=nm, NN=nn, static_tail=tail))
    return dict(c=cutoff, nm=nm, nn=nn, rows=rows, MZr=s["MZr"], MA1=s["MA1"],
                wall=time.perf_counter() - t0)


def history_error(rows, reference, run_in):
    """max |w_i - w_i,ref| / max |w_i,ref| over the window, the largest over the tires."""
    keep = reference["time"] >= run_in - 1e-12
    return max(np.abs(rows[w][keep] - reference[w][keep]).max() / np.abs(reference[w][keep]).max()
               for w in TIRES)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--tail-cutoffs", default="1,1.5,2,3")
    ap.add_argument("--brute", default="5,7,10,12,14")
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--set", action="append", default=[])
    args = ap.parse_args(argv)
    base = load_config(overrides=[f"duration={args.duration}", "integrator=1",
                                  f"dt={EXPONENTIAL_DT}"] + args.set)
    run_in = base.simulation.run_in
    brute = [run(base, float(c), False) for c in args.brute.split(",")]
    converged, order = richardson([b["c"] for b in brute[-4:]], [b["MZr"] for b in brute[-4:]])
    finest = brute[-1]
    fitted = ", ".join(f"{b['c']:g}" for b in brute[-4:])
    print(f"brute force, no tail: converged MZr {converged:.6f} mm (order {order:.2f}, fit to "
          f"c = {fitted})\n")
    print("| c | NM x NN | modes | tail | MZr (mm) | MZr / converged - 1 | MA1 (m/s^2) "
          f"| w1..w4 against c = {finest['c']:g} | wall (s) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for c in [float(s) for s in args.tail_cutoffs.split(",")]:
        for tail in (True, False):
            r = run(base, c, tail)
            print(f"| {c:g} | {r['nm']} x {r['nn']} | {r['nm'] * r['nn']} | {'on' if tail else 'off'} "
                  f"| {r['MZr']:.6f} | {r['MZr'] / converged - 1:+.2%} | {r['MA1']:.5f} "
                  f"| {history_error(r['rows'], finest['rows'], run_in):.2%} | {r['wall']:.1f} |",
                  flush=True)
    for b in brute:
        print(f"| {b['c']:g} | {b['nm']} x {b['nn']} | {b['nm'] * b['nn']} | off | {b['MZr']:.6f} "
              f"| {b['MZr'] / converged - 1:+.2%} | {b['MA1']:.5f} "
              f"| {history_error(b['rows'], finest['rows'], run_in):.2%} | {b['wall']:.1f} |")


if __name__ == "__main__":
    main()
