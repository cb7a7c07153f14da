"""How many modes: the smallest NM x NN whose MZr is within a target of the converged value.

The truncation is set by a wavenumber cut-off c / l, with l = (D/K)^(1/4) the
characteristic length of the plate on its foundation (a point load makes a
basin about l across): NM = c L / (pi l), NN = c B / (pi l) (the cut-off
ladder of docs/MODEL.md section 7). :func:`modes` runs the configured case for
c = 1, 2, 3, ..., estimates the converged MZr from the sequence and returns
the smallest c within ``target`` of it.

**Converged value.** MZr(c) = M - A c^-p is fitted to the last four points
of the ladder (three while there are only three): Richardson extrapolation
with the order p estimated from the data, not assumed -- least squares in
M and A for each p, p minimising the residual in [0.5, 6]. With three points
the fit is exact (p from the ratio of the two increments). For a point load
on a thin plate the tail of the modal series falls like 1/c^2 (the modes
between wavenumbers k and k + dk are ~ k dk in number and each contributes ~
1/(D k^4)); the baseline's estimates give p = 1.6 ... 2.3 and alternate
with the parity of the rounded NN, which is why four points are fitted and
not three. When the increments do not shrink monotonically the fit uses
p = 2. The ladder stops once the last cut-off is within target of the
estimate and two successive estimates agree within target / 4.

By default the runs use the exponential integrator (integrator = 1) at
dt = 1 ms, whose MZr agrees with Zhai's at converged steps to about 1e-4
(docs/PERFORMANCE.md): a ladder up to c = 6 costs seconds, not minutes.

Command line (master/cli.py)::

    vrcosim modes --target 0.03 [--set NAME=VALUE ...] [--duration S]
"""
import time

import numpy as np

from pavement_fmu import Pavement, PavementParams
from pavement_fmu.params import EXPONENTIAL, ZHAI
from vrcommon.errors import ParameterError
from ..config import load_config
from ..reference import run_reference

#: default step of the exponential ladder runs (s)
EXPONENTIAL_DT = 1.0e-3
#: default simulated time of a ladder run (s); MZr is taken from run_in on
DURATION = 2.0
#: the ladder gives up above this cut-off (c = 10 is ~ 530,000 modes)
MAX_CUTOFF = 10
#: the fitted order is clamped to this range (outside it the three points
#: are not in the asymptotic regime)
ORDER_RANGE = (0.5, 6.0)


def characteristic_length(pavement):
    """l = (D/K)^(1/4) (m) of a PavementParams: the basin under a point load."""
    probe = Pavement(PavementParams(**{**pavement.__dict__, "NM": 1, "NN": 1,
                                       "fast_kernel": False}))
    return (probe.section.bending_stiffness / pavement.K) ** 0.25


def modes_for_cutoff(config, cutoff):
    """(NM, NN) reaching wavenumber cutoff / l on the configured plate."""
    p = config.pavement
    length = characteristic_length(p)
    return (max(1, int(round(cutoff * p.L / (np.pi * length)))),
            max(1, int(round(cutoff * p.B / (np.pi * length)))))


def _power_law_fit(c, x, order):
    """Least-squares (M, A) of x = M - A c^-order and the residual."""
    basis = np.column_stack([np.ones_like(c), -c ** -order])
    (limit, amplitude), *_ = np.linalg.lstsq(basis, x, rcond=None)
    return limit, float(np.sum((basis @ (limit, amplitude) - x) ** 2))


def richardson(cutoffs, values, points=4):
    """(converged value, order p) of values = M - A c^-p fitted through the last
    ``points`` (cutoff, value) pairs: least squares in M, A for each p, p by
    minimising the residual over ORDER_RANGE (with three points the fit is
    exact: classical Richardson extrapolation with an estimated order). When
    the last increments do not shrink monotonically p = 2, the point-load
    series' order."""
    c = np.asarray(cutoffs[-points:], dtype=float)
    x = np.asarray(values[-points:], dtype=float)
    d = np.diff(x)
    if not (np.all(d[1:] * d[:-1] > 0.0) and abs(d[-1]) < abs(d[0])):
        return float(_power_law_fit(c, x, 2.0)[0]), 2.0
    residual = lambda p: _power_law_fit(c, x, p)[1]
    grid = np.linspace(*ORDER_RANGE, 221)
    k = int(np.argmin([residual(p) for p in grid]))
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
    golden = (np.sqrt(5.0) - 1.0) / 2.0
    for _ in range(80):                                 # golden section on [lo, hi]
        a, b = hi - golden * (hi - lo), lo + golden * (hi - lo)
        lo, hi = (lo, b) if residual(a) < residual(b) else (a, hi)
    order = 0.5 * (lo + hi)
    return float(_power_law_fit(c, x, order)[0]), float(order)


def modes(target=0.03, config=None, duration=DURATION, integrator=EXPONENTIAL, dt=None,
          max_cutoff=MAX_CUTOFF, progress=None):
    """The smallest NM x NN on the cut-off ladder whose MZr is within ``target``
    (relative) of the converged MZr, estimated by Richardson extrapolation.

    Parameters
    ----------
    target : float, relative tolerance on MZr (0.03: 3 %)
    config : master.config.Config (default: the paper's)
    duration : simulated time of each run (s); MZr is taken over [run_in, duration]
    integrator : 0 Zhai, 1 exponential (default: quick)
    dt : step (s); default 1 ms (exponential) or min(config dt, 0.9 x the
        stability limit of each mode count) (Zhai)
    max_cutoff : largest cut-off c tried
    progress : callable(row) called after each run, or None

    Returns a dict: NM, NN, modes, cutoff, MZr (mm, at that cut-off),
    converged (mm, the estimate), order, error (relative, of that cut-off
    against the estimate), converged_ok (the stopping rule was met before
    max_cutoff) and ``ladder``: one row per run (cutoff, NM, NN, modes, dt,
    MZr, MA1, wall_s, estimate, order).
    """
    if not 0.0 < target < 1.0:
        raise ParameterError(f"target={target!r}: must be in (0, 1)")
    if integrator not in (ZHAI, EXPONENTIAL):
        raise ParameterError(f"integrator={integrator!r}: must be 0 (Zhai) or 1 (exponential)")
    config = config if config is not None else load_config()
    base = config.replace(duration=duration, integrator=integrator)
    ladder, estimates = [], []
    done = False
    for cutoff in range(1, int(max_cutoff) + 1):
        nm, nn = modes_for_cutoff(base, cutoff)
        cfg = base.replace(NM=nm, NN=nn)
        step = dt
        if step is None:
            step = (EXPONENTIAL_DT if integrator == EXPONENTIAL else
                    min(base.simulation.dt,
                        0.9 * Pavement(PavementParams(**{**cfg.pavement.__dict__,
                                                         "fast_kernel": False}))
                        .max_stable_step()))
        cfg = cfg.replace(dt=step)
        wall0 = time.perf_counter()
        _, summary = run_reference(cfg)
        row = dict(cutoff=cutoff, NM=nm, NN=nn, modes=nm * nn, dt=step, MZr=summary["MZr"],
                   MA1=summary["MA1"], wall_s=time.perf_counter() - wall0,
                   estimate=None, order=None)
        ladder.append(row)
        if len(ladder) >= 3:
            row["estimate"], row["order"] = richardson([r["cutoff"] for r in ladder],
                                                       [r["MZr"] for r in ladder])
            estimates.append(row["estimate"])
        if progress is not None:
            progress(row)
        if len(estimates) >= 2:
            est = estimates[-1]
            stable = abs(estimates[-1] - estimates[-2]) <= 0.25 * target * abs(est)
            if stable and abs(row["MZr"] - est) <= target * abs(est):
                done = True
                break
    if not estimates:
        raise ParameterError(f"max_cutoff={max_cutoff!r}: the estimate needs at least 3 cut-offs")
    converged = estimates[-1]
    within = [r for r in ladder if abs(r["MZr"] - converged) <= target * abs(converged)]
    best = within[0] if within else ladder[-1]
    return dict(NM=best["NM"], NN=best["NN"], modes=best["modes"], cutoff=best["cutoff"],
                MZr=best["MZr"], converged=converged, order=ladder[-1]["order"],
                error=abs(best["MZr"] - converged) / abs(converged), target=target,
                converged_ok=done, integrator=integrator, duration=duration, ladder=ladder)


def format_ladder(result):
    """The ladder as a Markdown table."""
    lines = ["| c | NM x NN | modes | dt (s) | MZr (mm) | MA1 (m/s^2) | estimate (mm) | order "
             "| wall (s) |", "|---|---|---|---|---|---|---|---|---|"]
    for r in result["ladder"]:
        est = "" if r["estimate"] is None else f"{r['estimate']:.5f}"
        order = "" if r["order"] is None else f"{r['order']:.2f}"
        lines.append(f"| {r['cutoff']} | {r['NM']} x {r['NN']} | {r['modes']} | {r['dt']:.3g} "
                     f"| {r['MZr']:.5f} | {r['MA1']:.5f} | {est} | {order} | "
                     f"{r['wall_s']:.1f} |")
    return "\n".join(lines)
