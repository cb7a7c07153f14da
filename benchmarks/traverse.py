"""The full traverse: the truck crossing the 600 m plate, reference solver and
co-simulation (master.cosim.run_cosim, Jacobi, H = dt) in one run.

The paper's parameters at the baseline's mode count (default 729 x 29,
c = 2, with the static tail: MZr 0.1 % from the converged value;
--find-modes runs ``vrcosim modes`` first), and the reference once more at
``--against`` (default 1823 x 73, c = 5, the baseline before the tail)
without the tail, with the wall-time ratio (issue 12's target: at most 0.2). The vehicle starts with its rear tires ``margin`` from the near edge
(x0 = margin + l2) and runs until its front tires are ``margin`` from the far
edge: duration = (L - 2 margin - l1 - l2) / v, after the configured pre-roll
on the rigid road. Exponential integrator (integrator = 1) at dt = 2 ms by
default: the step the vehicle's accuracy allows (docs/PERFORMANCE.md); any
NAME=VALUE override with --set.

Each solver runs in its own subprocess, which reports its wall time (the
solver's own summary: construction, start, pre-roll, run; FMUs built before),
its peak resident memory (resource.getrusage, ru_maxrss; the interpreter and
libraries after import are given as "base") and MA1, MZr. Figures, not a
timed test; on a shared machine they are noisy (load average printed).

    python benchmarks/traverse.py [--modes 1823x73 | --find-modes] [--dt 2e-3]
                                  [--margin 1.0] [--set NAME=VALUE ...] [--skip-cosim]
                                  [--repeat N]
"""
import argparse
import json
import math
import os
import platform
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
#: c = 2 on the baseline's cut-off ladder (master.study.modes), with the
#: static tail (docs/MODEL.md section 10): MZr 0.1 % from converged
DEFAULT_MODES = "729x29"
#: the traverse it is measured against: c = 5 without the tail, 2.2 % low
AGAINST_MODES = "1823x73"


def traverse_overrides(base, margin, dt=None):
    """x0 and duration (flat overrides) for the crossing with ``margin`` (m)
    between the outermost tires and the plate's edges."""
    v, p = base.vehicle, base.pavement
    x0 = margin + v.l2
    duration = (p.L - 2.0 * margin - v.l1 - v.l2) / v.v
    if dt is not None:
        # a whole number of steps (master.config.step_count refuses the rest)
        duration = round(math.floor(duration / dt + 1e-9) * dt, 9)
    return {"x0": x0, "duration": duration}


def child(solver, overrides, extrapolation=None):
    """Run one solver here; print a JSON line with the figures."""
    import resource
    from master.config import load_config
    base_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    config = load_config(overrides=overrides)
    if solver == "reference":
        from master.reference import run_reference
        _, summary = run_reference(config)
    else:
        from master.cosim import run_cosim
        _, summary = run_cosim(config, "jacobi", extrapolation=extrapolation)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(json.dumps(dict(solver=solver, wall_s=summary["wall_s"], steps=summary["steps"],
                          MA1=summary["MA1"], MZr=summary["MZr"], peak_mb=peak,
                          base_mb=base_rss)))


def run_child(solver, overrides, extrapolation=None):
    cmd = [sys.executable, str(Path(__file__).resolve()), "--child", solver,
           "--overrides-json", json.dumps(overrides)]
    if extrapolation is not None:
        cmd += ["--extrapolation", str(extrapolation)]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"{solver} failed:\n{proc.stderr}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--modes", default=DEFAULT_MODES, metavar="NMxNN")
    ap.add_argument("--find-modes", action="store_true", help="run master.study.modes.modes first")
    ap.add_argument("--target", type=float, default=0.03)
    ap.add_argument("--dt", type=float, default=2e-3)
    ap.add_argument("--integrator", type=int, default=1)
    ap.add_argument("--margin", type=float, default=1.0)
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--skip-cosim", action="store_true")
    ap.add_argument("--against", default=AGAINST_MODES, metavar="NMxNN",
                    help="also run the reference at these modes without the static tail "
                         "and give the wall-time ratio ('' to skip; default %(default)s)")
    ap.add_argument("--repeat", type=int, default=1,
                    help="run the pair this many times, alternating (default 1)")
    ap.add_argument("--extrapolation", type=int, choices=[0, 1, 2],
                    help="co-simulation input extrapolation (default: run_cosim's, 0)")
    ap.add_argument("--child")
    ap.add_argument("--overrides-json")
    args = ap.parse_args(argv)
    if args.child:
        child(args.child, json.loads(args.overrides_json), args.extrapolation)
        return

    from master.export.build import ensure_fmus
    from master.config import load_config
    from pavement_fmu import kernels

    base = load_config(overrides=args.set)
    nm, nn = (int(s) for s in args.modes.lower().split("x"))
    if args.find_modes:
        from master.study.modes import modes
        found = modes(args.target, base)
        nm, nn = found["NM"], found["NN"]
        print(f"modes(target={args.target}): NM x NN = {nm} x {nn} (c = {found['cutoff']}, "
              f"MZr {found['MZr']:.5f} mm, converged ~ {found['converged']:.5f} mm)")
    overrides = dict(NM=nm, NN=nn, dt=args.dt, integrator=args.integrator,
                     **traverse_overrides(base, args.margin, args.dt))
    overrides = args.set + [f"{k}={v!r}" for k, v in overrides.items()]
    cfg = load_config(overrides=overrides)
    steps = int(round(cfg.simulation.duration / cfg.simulation.dt))
    cpu = platform.processor()
    try:
        with open("/proc/cpuinfo") as fh:
            cpu = next(line.split(":", 1)[1].strip() for line in fh if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    threads = kernels.resolve_threads(cfg.pavement.threads, nm * nn)
    print(f"machine: {cpu}, {os.cpu_count()} cores; load average {os.getloadavg()[0]:.2f}")
    print(f"traverse: x0 = {cfg.vehicle.x0:.2f} m, {cfg.simulation.duration:.3f} s at "
          f"{cfg.vehicle.v:g} m/s after {cfg.simulation.preroll:g} s pre-roll; "
          f"{nm} x {nn} = {nm * nn} modes, integrator {cfg.pavement.integrator}, "
          f"dt = {cfg.simulation.dt:g} s ({steps} steps), fast_kernel "
          f"{cfg.pavement.fast_kernel}, {threads} kernel thread(s)")
    ensure_fmus()
    # a short untimed run of each first: from a clean checkout the first
    # process to use the kernels compiles them into numba's cache
    warm = [o for o in overrides if not o.startswith("duration=")] + ["duration=0.05", "run_in=0"]
    run_child("reference", warm)
    if not args.skip_cosim:
        run_child("cosim", warm, args.extrapolation)
    # the two solvers alternate, so that a change of the machine's load
    # falls on both alike; the ratio is taken pair by pair
    results = []
    against = None
    if args.against:
        anm, ann = (int(s) for s in args.against.lower().split("x"))
        against = overrides + [f"NM={anm}", f"NN={ann}", "static_tail=false"]
        run_child("reference", [o for o in against if not o.startswith("duration=")]
                  + ["duration=0.05", "run_in=0"])
    compared = []
    for _ in range(args.repeat):
        results.append(run_child("reference", overrides))
        if not args.skip_cosim:
            results.append(run_child("cosim", overrides, args.extrapolation))
        if against is not None:
            compared.append(run_child("reference", against))
    print("\n| solver | wall (s) | ms/step | peak RSS (MB) | base RSS (MB) | MA1 (m/s^2) "
          "| MZr (mm) |")
    print("|---|---|---|---|---|---|---|")
    for r in results:
        label = ("reference" if r["solver"] == "reference" else
                 f"co-simulation (Jacobi, H = dt, extrapolation {args.extrapolation or 0})")
        print(f"| {label} | {r['wall_s']:.1f} | {1e3 * r['wall_s'] / r['steps']:.3f} "
              f"| {r['peak_mb']:.0f} | {r['base_mb']:.0f} | {r['MA1']:.6f} | {r['MZr']:.6f} |")
    if not args.skip_cosim:
        refs, cosims = results[0::2], results[1::2]
        ratios = [c["wall_s"] / r["wall_s"] for r, c in zip(refs, cosims)]
        best = min(c["wall_s"] for c in cosims) / min(r["wall_s"] for r in refs)
        ref, cos = refs[0], cosims[0]
        print(f"\nwall ratio co-simulation / reference, pair by pair: "
              f"{', '.join(f'{x:.2f}' for x in ratios)}; best against best: {best:.2f}; "
              f"relative difference MA1 {abs(cos['MA1'] / ref['MA1'] - 1):.1e}, "
              f"MZr {abs(cos['MZr'] / ref['MZr'] - 1):.1e}")
    if compared:
        tail_on = [r for r in results if r["solver"] == "reference"]
        ratios = [r["wall_s"] / c["wall_s"] for r, c in zip(tail_on, compared)]
        print(f"\nreference at {args.against} without the static tail: "
              + "; ".join(f"{c['wall_s']:.1f} s, MA1 {c['MA1']:.6f}, MZr {c['MZr']:.6f}"
                          for c in compared)
              + f"\nwall ratio {nm} x {nn} (static_tail = {cfg.pavement.static_tail}) / "
              f"{args.against} without it, pair by pair: {', '.join(f'{x:.3f}' for x in ratios)}")
    print(f"load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    main()
