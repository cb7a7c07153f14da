"""Throughput of the pavement's modal update against the mode count, per kernel.

For each mode count from 1e2 to 3e5 (NM x NN in the plate's aspect ratio,
NM/NN ~ L/B) it times the pavement step the reference solver takes --
predict(dt), contact(x, y, vx), accept(F, x, y) with moving tires -- for the
plain numpy path, the fused numba kernel on one thread and on all of numba's
threads, and prints mode-steps per second (NM*NN per step / wall time of a
step, best of three repeats). Then the largest relative difference of the
contact outputs between the paths over the timed steps (the schemes are the
same: fast paths = plain path to round-off).

Also the fused pass alone (the kernel called again with one step's
arguments, no Python around it): the per-core throughput of the kernel.
Figures, not a timed test; a shared machine makes them noisy (the load
average is printed before and after).

    python benchmarks/kernels.py [--integrator 0|1] [--modes 1e2,...,3e5] [--seconds 0.3]
"""
import argparse
import os
import platform
import time

import numpy as np

from pavement_fmu import Pavement, PavementParams, kernels

MODES = [1e2, 3e2, 1e3, 3e3, 1e4, 3e4, 1e5, 3e5]
X0 = np.array([283.29, 278.52, 283.29, 278.52])
Y0 = np.array([10.1, 10.2, 13.9, 13.8])
F0 = np.array([3e4, 5e4, 3e4, 5e4])


def shape_for(modes, aspect=25.0):
    """(NM, NN) with NM * NN ~ modes and NM / NN ~ aspect (L/B of the plate)."""
    nn = max(1, int(round(np.sqrt(modes / aspect))))
    return max(1, int(round(modes / nn))), nn


def machine():
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            cpu = next(line.split(":", 1)[1].strip() for line in fh if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    layer = ""
    if kernels.available():
        layer = f", numba {kernels.numba.__version__} ({kernels.max_threads()} threads)"
    return f"{cpu}, {os.cpu_count()} cores, python {platform.python_version()}{layer}"


class Run:
    """A pavement started under the tire forces, stepped with moving tires."""

    def __init__(self, nm, nn, integrator, fast, threads, dt):
        self.pav = Pavement(PavementParams(NM=nm, NN=nn, integrator=integrator,
                                           fast_kernel=fast, threads=threads))
        self.pav.start(F0, X0, Y0)
        self.dt = dt
        self.k = 0
        self.out = []

    def step(self):
        self.k += 1
        t = self.k * self.dt
        x = X0 + 10.0 * t
        pav = self.pav
        pav.predict(self.dt)
        zc, vzc, w = pav.contact(x, Y0, np.full(4, 10.0))
        pav.accept(F0 * (1.0 + 0.2 * np.sin(30.0 * t + np.arange(4))), x, Y0)
        self.out.append(np.concatenate([w, vzc]))


def best_time(call, seconds):
    """Best wall time (s) of ``call()`` over three repeats of ~seconds/3 each,
    after one untimed call (compile, warm up) and one to size the repeats."""
    call()
    t0 = time.perf_counter()
    call()
    per = max(time.perf_counter() - t0, 1e-6)
    repeats = max(3, int(seconds / 3 / per))
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(repeats):
            call()
        best = min(best, (time.perf_counter() - t0) / repeats)
    return best


def time_run(run, seconds):
    """Best wall time of one step (s)."""
    return best_time(run.step, seconds)


def time_kernel(run, seconds):
    """Best wall time (s) of the fused pass alone: the kernel called again
    with the arguments of one step (no Python around it)."""
    fast = run.pav.fast
    # a step between steps has its accept pending: the PENDING pass
    saved, calls = fast.passes, []
    kernel = saved[kernels.PENDING]
    fast.passes = {**saved, kernels.PENDING: lambda *a: calls.append(a)}
    run.step()
    fast.passes = saved
    if fast.threads > 1:
        kernels.numba.set_num_threads(fast.threads)
    return best_time(lambda: kernel(*calls[0]), seconds)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--integrator", type=int, choices=[0, 1], default=0)
    ap.add_argument("--modes", default=",".join(f"{m:g}" for m in MODES))
    ap.add_argument("--seconds", type=float, default=0.6, help="timing budget per cell")
    args = ap.parse_args(argv)
    threads = kernels.max_threads()
    print(f"machine: {machine()}")
    print(f"load average before: {os.getloadavg()[0]:.2f}")
    name = "Zhai" if args.integrator == 0 else "exponential"
    kinds = [("numpy", False, 1)]
    if kernels.available():
        kinds += [("numba serial", True, 1), (f"numba parallel ({threads})", True, threads)]
    print(f"\n{name} integrator: mode-steps per second (M/s) of a full pavement step "
          "(predict + contact + accept), and of the fused pass alone")
    alone = [f"{k}, pass alone" for k, fast, _ in kinds if fast]
    print("| NM x NN | modes | dt (s) | " + " | ".join([k for k, _, _ in kinds] + alone)
          + " | max rel. diff. fast/numpy |")
    print("|---|---|---|" + "---|" * (len(kinds) + len(alone)) + "---|")
    for target in (float(m) for m in args.modes.split(",")):
        nm, nn = shape_for(target)
        probe = Pavement(PavementParams(NM=nm, NN=nn, integrator=args.integrator,
                                        fast_kernel=False))
        dt = 1e-3 if args.integrator == 1 else min(2e-4, 0.9 * probe.max_stable_step())
        cells, outputs, alone = [], [], []
        for _, fast, n in kinds:
            run = Run(nm, nn, args.integrator, fast, n, dt)
            per = time_run(run, args.seconds)
            cells.append(f"{nm * nn / per / 1e6:.1f}")
            outputs.append(np.array(run.out))
            if fast:
                alone.append(f"{nm * nn / time_kernel(run, args.seconds) / 1e6:.1f}")
        n = min(len(o) for o in outputs)
        diff = max(np.abs(o[:n] - outputs[0][:n]).max() / np.abs(outputs[0][:n]).max()
                   for o in outputs[1:]) if len(outputs) > 1 else 0.0
        print(f"| {nm} x {nn} | {nm * nn} | {dt:.3g} | " + " | ".join(cells + alone)
              + f" | {diff:.1e} |", flush=True)
    print(f"\nload average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
