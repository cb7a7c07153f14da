"""Coupling verification: every scheme at a range of communication steps H
against the monolithic reference, with the observed order of convergence.

The co-simulation FMUs integrate internally with the reference's dt, so the
difference to the reference is the coupling error alone.
"""
import numpy as np

from .adaptive import ESTIMATORS, run_weighting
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


def true_errors(rows, summary, ref_rows, ref):
    """{signal: relative error} of a co-simulation against the reference:
    coupling_errors of SIGNALS, and |MA1 - MA1_ref| / MA1_ref, the same for MZr."""
    return dict(coupling_errors(rows, ref_rows),
                MA1=abs(summary["MA1"] - ref["MA1"]) / ref["MA1"],
                MZr=abs(summary["MZr"] - ref["MZr"]) / ref["MZr"])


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
                         **true_errors(rows, summary, ref_rows, ref))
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


#: tolerances of ``verify --adaptive`` and of the work-precision diagram
TOLERANCES = (1e-2, 1e-3, 1e-4, 1e-5)
#: the fixed-step base scheme of the adaptive runs: Jacobi, linear extrapolation
ADAPTIVE_SCHEME = ("jacobi", 1)
ESTIMATED = SIGNALS + ("MA1", "MZr")


def _adaptive_entry(config, scheme, estimator, tolerance, ref_rows, ref, fmu_dir,
                    defect_weighting=None):
    algorithm, order = scheme
    # the weighting is the defect estimator's: the others run as they are
    weighting = run_weighting(estimator, defect_weighting if estimator == "defect" else None)
    rows, summary = run_cosim(config, algorithm, extrapolation=order, fmu_dir=fmu_dir,
                              adaptive=tolerance, estimator=estimator,
                              defect_weighting=weighting)
    return dict(algorithm=algorithm, extrapolation=order, estimator=estimator,
                defect_weighting=weighting, tolerance=tolerance, steps=summary["steps"],
                rejected_steps=summary["rejected_steps"], H_min=summary["H_min"],
                H_max=summary["H_max"], wall_s=summary["wall_s"],
                estimate=summary["error_estimate"],
                energy_residual_ratio=summary["energy_residual_ratio"],
                true=true_errors(rows, summary, ref_rows, ref))


def verify_adaptive(config, tolerances=TOLERANCES, estimators=ESTIMATORS,
                    scheme=ADAPTIVE_SCHEME, fmu_dir=None, progress=None,
                    defect_weighting=None):
    """The adaptive co-simulation at each tolerance and estimator against the
    reference: per run the estimate (the largest accepted normalized local
    estimate, master/cosim/adaptive.py), the true relative errors of
    ESTIMATED, their ratios true / estimate, steps, rejected steps, H range
    and wall time; ``defect_weighting`` the defect estimator's ('force' or
    'input', master.cosim.adaptive.InputDefect; None: run_cosim's default,
    'force'). Returns
    dict(reference=summary, table=[entry, ...])."""
    ref_rows, ref = run_reference(config)
    table = []
    for estimator in estimators:
        for tolerance in tolerances:
            entry = _adaptive_entry(config, scheme, estimator, tolerance, ref_rows, ref,
                                    fmu_dir, defect_weighting)
            entry["ratio"] = {k: (v / entry["estimate"] if entry["estimate"] > 0 else None)
                              for k, v in entry["true"].items()}
            table.append(entry)
            if progress:
                progress(entry)
    return dict(reference=ref, table=table)


def format_adaptive_table(result):
    """Markdown table of a verify_adaptive() result."""
    head = " | ".join(f"true {k}" for k in ESTIMATED)
    ratios = " | ".join(f"true/est {k}" for k in ESTIMATED)
    lines = [f"| estimator | TOL | steps | rej. | H (ms) | wall (s) | estimate | {head} | "
             f"{ratios} |", "|" + "---|" * (7 + 2 * len(ESTIMATED))]
    fmt = lambda x: "-" if x is None else f"{x:.2f}"
    for e in result["table"]:
        lines.append(
            f"| {e['estimator']} | {e['tolerance']:.0e} | {e['steps']} | {e['rejected_steps']} | "
            f"{e['H_min'] * 1e3:.3g}-{e['H_max'] * 1e3:.3g} | {e['wall_s']:.2f} | "
            f"{e['estimate']:.2e} | " + " | ".join(f"{e['true'][k]:.2e}" for k in ESTIMATED)
            + " | " + " | ".join(fmt(e["ratio"][k]) for k in ESTIMATED) + " |")
    wall = result["reference"]["wall_s"]
    lines.append(f"\nreference solver: wall {wall:.2f} s")
    return "\n".join(lines)


#: the fixed-step schemes of the work-precision diagram
WORK_PRECISION_SCHEMES = (("jacobi", 0), ("jacobi", 1), ("jacobi", 2), ("gauss-seidel", 0),
                          ("gauss-seidel", 1), ("gauss-seidel", 2), ("iterative", 1))
WORK_PRECISION_MULTIPLES = (1, 2, 4, 8, 16)
WORK_PRECISION_COLUMNS = ("method", "extrapolation", "H_s", "tolerance", "wall_s", "steps",
                          "error", *ESTIMATED)


def work_precision(config, multiples=WORK_PRECISION_MULTIPLES, schemes=WORK_PRECISION_SCHEMES,
                   tolerances=TOLERANCES, estimators=ESTIMATORS,
                   adaptive_scheme=ADAPTIVE_SCHEME, fmu_dir=None, progress=None):
    """Error against wall time of every fixed-step scheme at H = m dt for m
    in ``multiples`` and of the adaptive one at each tolerance and
    estimator. ``error`` is the largest of the SIGNALS' relative errors
    against the reference. Returns dict(reference=summary, rows=[{column:
    value}, ...]) with WORK_PRECISION_COLUMNS."""
    ref_rows, ref = run_reference(config)
    dt = config.simulation.dt
    out = []
    for algorithm, order in schemes:
        for m in multiples:
            rows, summary = run_cosim(config, algorithm, m * dt, order, fmu_dir=fmu_dir)
            errors = true_errors(rows, summary, ref_rows, ref)
            out.append(dict(method=algorithm, extrapolation=order, H_s=m * dt, tolerance=None,
                            wall_s=summary["wall_s"], steps=summary["steps"],
                            error=max(errors[k] for k in SIGNALS), **errors))
            if progress:
                progress(out[-1])
    for estimator in estimators:
        for tolerance in tolerances:
            e = _adaptive_entry(config, adaptive_scheme, estimator, tolerance, ref_rows, ref,
                                fmu_dir)
            out.append(dict(method=f"adaptive-{estimator}", extrapolation=e["extrapolation"],
                            H_s=None, tolerance=tolerance, wall_s=e["wall_s"],
                            steps=e["steps"], error=max(e["true"][k] for k in SIGNALS),
                            **e["true"]))
            if progress:
                progress(out[-1])
    return dict(reference=ref, rows=out)


def format_work_precision(result):
    """Markdown table of a work_precision() result."""
    cols = WORK_PRECISION_COLUMNS
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for row in result["rows"]:
        cells = []
        for c in cols:
            v = row[c]
            cells.append("-" if v is None else f"{v:.3g}" if isinstance(v, float) else str(v))
        lines.append("| " + " | ".join(cells) + " |")
    lines.append(f"\nreference solver: wall {result['reference']['wall_s']:.2f} s")
    return "\n".join(lines)


def write_work_precision(result, out_dir):
    """work_precision.csv, work_precision.md and work_precision.png (error
    against wall time, log-log) into the folder ``out_dir`` (created if
    missing; the command line checks it before the study); returns the paths."""
    import csv
    from pathlib import Path
    from ..plot import plot_work_precision
    folder = Path(out_dir)
    folder.mkdir(parents=True, exist_ok=True)
    paths = [folder / f"work_precision.{ext}" for ext in ("csv", "md", "png")]
    with open(paths[0], "w", newline="") as fh:
        writer = csv.DictWriter(fh, WORK_PRECISION_COLUMNS)
        writer.writeheader()
        writer.writerows(result["rows"])
    paths[1].write_text(format_work_precision(result) + "\n")
    plot_work_precision(result, paths[2])
    return paths
