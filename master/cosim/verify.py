"""Coupling verification: every scheme at a range of communication steps H
against the monolithic reference, with the observed order of convergence.

The co-simulation FMUs integrate internally with the reference's dt, so the
difference to the reference is the coupling error alone.
"""
import numpy as np

from .run import run_cosim
from ..reference import run_reference

#: (algorithm, extrapolation order) pairs verified by default
SCHEMES = (("jacobi", 0), ("jacobi", 1), ("jacobi", 2), ("gauss-seidel", 0),
           ("gauss-seidel", 1), ("iterative", 1))
SIGNALS = ("ab", "w1", "Ft1")


def coupling_errors(rows, reference):
    """Max relative errors of the co-simulation rows against the reference
    (rows at the reference's times, matched by time), per signal and in MA1,
    MZr: max |y - y_ref| / max |y_ref|."""
    idx = np.searchsorted(reference["time"], rows["time"] - 1e-9)
    if not np.allclose(reference["time"][idx], rows["time"], rtol=0, atol=1e-9):
        raise ValueError("communication points are not reference time points")
    out = {}
    for name in SIGNALS:
        ref = reference[name][idx]
        out[name] = float(np.abs(rows[name] - ref).max() / max(np.abs(ref).max(), 1e-300))
    return out


def verify(config, multiples=(8, 4, 2, 1), schemes=SCHEMES, fmu_dir=None, progress=None):
    """Run the reference once and each scheme at H = m * dt for m in multiples.

    Returns a list of dicts: algorithm, extrapolation, step, iterations, the
    relative errors of SIGNALS, MA1 and MZr, and the observed order against
    the next larger H (None for the largest).
    """
    ref_rows, ref = run_reference(config)
    dt = config.simulation.dt
    table = []
    for algorithm, order in schemes:
        previous = None
        for m in sorted(multiples, reverse=True):
            step = m * dt
            rows, summary = run_cosim(config, algorithm, step, order, fmu_dir=fmu_dir)
            entry = dict(algorithm=algorithm, extrapolation=order, step=step,
                         iterations=summary["max_iterations"], wall_s=summary["wall_s"],
                         **coupling_errors(rows, ref_rows),
                         MA1=abs(summary["MA1"] - ref["MA1"]) / ref["MA1"],
                         MZr=abs(summary["MZr"] - ref["MZr"]) / ref["MZr"])
            if previous is not None:
                entry["order"] = {s: _order(previous, entry, s) for s in SIGNALS}
            else:
                entry["order"] = None
            table.append(entry)
            previous = entry
            if progress:
                progress(entry)
    return dict(reference=ref, table=table)


def _order(coarse, fine, signal):
    e1, e2 = coarse[signal], fine[signal]
    if e1 <= 0 or e2 <= 0:
        return None
    return float(np.log(e1 / e2) / np.log(coarse["step"] / fine["step"]))


def format_table(result):
    """Markdown table of a verify() result."""
    lines = ["| scheme | extrap. | H (s) | iter. | err ab | err w1 | err Ft1 | err MA1 | err MZr "
             "| order ab | order w1 | order Ft1 |", "|" + "---|" * 12]
    fmt = lambda x: "-" if x is None else f"{x:.2f}"
    for e in result["table"]:
        o = e["order"] or {}
        lines.append(f"| {e['algorithm']} | {e['extrapolation']} | {e['step']:.3g} | "
                     f"{e['iterations']} | {e['ab']:.2e} | {e['w1']:.2e} | {e['Ft1']:.2e} | "
                     f"{e['MA1']:.2e} | {e['MZr']:.2e} | {fmt(o.get('ab'))} | "
                     f"{fmt(o.get('w1'))} | {fmt(o.get('Ft1'))} |")
    return "\n".join(lines)
