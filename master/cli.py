"""``vrcosim``: command-line front end. Each subcommand maps to a library
function of the same name and arguments; the library works without it.

A user error (bad parameter, bad file, an ``--out`` that cannot be
written) prints one line ``vrcosim: error: ...`` and exits with status 2, a
run that failed part-way with status 1, one stopped by Ctrl-C or SIGTERM
with 130 or 143 (master.interrupts); ``--debug`` shows the traceback
instead. ``reference`` and ``run`` keep the rows of a run that stopped
early (README, "Command line").
"""
import argparse
import json
import logging
import sys

from vrcommon.errors import ConfigError, ParameterError, SimulationError, VrcosimError

log = logging.getLogger("vrcosim")


# -- options shared by several commands ------------------------------------------------
def _add_config_args(p, duration=None, duration_help="simulated time (s)",
                     set_help="override one parameter (repeatable)"):
    """--config, --set NAME=VALUE (``overrides``) and --duration, for every
    command that takes a configuration; read back by :func:`_config`."""
    p.add_argument("--config", metavar="FILE.toml", help="TOML overriding the paper's parameters")
    p.add_argument("--set", dest="overrides", metavar="NAME=VALUE", action="append", default=[],
                   help=set_help)
    p.add_argument("--duration", type=float, default=duration, metavar="S", help=duration_help)


def _add_dt(p):
    p.add_argument("--dt", type=float, metavar="S", help="time step (s)")


def _add_json(p):
    p.add_argument("--json", action="store_true", help="print a JSON summary as the last line")


def _add_step(p):
    p.add_argument("--step", type=float, metavar="H",
                   help="communication step (s); default: the reference dt")


def _add_fmu_dir(p):
    p.add_argument("--fmu-dir", metavar="DIR", help="where the FMUs are (built if missing)")


def _add_workers(p):
    """--jobs and --scheduler: where the runs of a sweep go."""
    p.add_argument("--jobs", type=int, metavar="N", help="worker processes (default: all cores)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on this Dask distributed scheduler, e.g. tcp://host:8786")


def _add_run_args(p, dt=True, out=("FILE.csv", "write the time histories as CSV")):
    """The options of one solver run (reference, run, compare)."""
    _add_config_args(p)
    if dt:
        _add_dt(p)
    p.add_argument("--out", metavar=out[0], help=out[1])
    _add_json(p)


def _add_cosim_args(p):
    from .cosim.algorithms import ALGORITHMS, EXTRAPOLATION_WEIGHTS
    p.add_argument("--algorithm", default="jacobi", choices=list(ALGORITHMS))
    _add_step(p)
    p.add_argument("--extrapolation", type=int, choices=list(EXTRAPOLATION_WEIGHTS),
                   help="input extrapolation order (default 0; iterative: first guess, 1)")
    _add_fmu_dir(p)


def _add_weighting_arg(p, when):
    from .cosim.adaptive import WEIGHTINGS
    p.add_argument("--defect-weighting", choices=WEIGHTINGS,
                   help=f"{when}: a tire's zc, vzc as the tire force kt dzc + ct dvzc they "
                        "make (force, default) or each input over its own scale (input)")


def _add_adaptive_args(p):
    from .cosim.adaptive import ESTIMATORS
    p.add_argument("--adaptive", type=float, metavar="TOL",
                   help="choose H at every step from a local error estimate kept below TOL "
                        "(relative; --step is then the first H)")
    p.add_argument("--estimator", choices=ESTIMATORS,
                   help="with --adaptive: step doubling with rollback (richardson, default), "
                        "the power-bond energy residual (energy, no rollback) or the input "
                        "defect (defect: no extra step, rollback)")
    _add_weighting_arg(p, "with --adaptive --estimator defect")
    p.add_argument("--step-min", type=float, metavar="H",
                   help="with --adaptive: smallest H (s), a multiple of dt (default dt)")
    p.add_argument("--step-max", type=float, metavar="H",
                   help="with --adaptive: largest H (s), a multiple of dt (default 16 dt)")


def _config(args, given=("duration", "dt"), defaults=None):
    """The Config of a command's --config and --set, with the options named
    in ``given`` (--duration, --dt) applied when given, and ``defaults``
    ({name: value}) where --set does not name them."""
    from .config import load_config, parse_overrides
    overrides = parse_overrides(args.overrides)
    for name in given:
        if getattr(args, name, None) is not None:
            overrides[name] = getattr(args, name)
    for name, value in (defaults or {}).items():
        overrides.setdefault(name, value)
    return load_config(args.config, overrides)


def _progress(config, label):
    from .progress import RunProgress
    return RunProgress(config.simulation.duration, label)


def _report(args, summary, label):
    print(f"{label}: MA1 = {summary['MA1']:.6g} m/s^2, MZr = {summary['MZr']:.6g} mm "
          f"({summary.get('modes', '?')} modes, wall {summary['wall_s']:.2f} s)")
    if args.json:
        print(json.dumps(summary))


def _recorded_run(out, run, fallback, vehicles=1):
    """``run(sink)`` -> (rows, summary) with its rows streamed to ``out`` (a
    path, or None).

    The path is checked before the run (one line, status 2). Whatever ends
    the run, the rows recorded so far are kept as a complete CSV under the
    final name (without ``--out``, a failed or interrupted run's rows go to
    ``fallback``), and the exception is re-raised with one line saying
    where they are. A write failure is reported beside the run's outcome,
    never instead of it. ``vehicles``: the run's vehicles (its columns,
    master.results.result_columns). Returns (summary, write failure or None).
    """
    from . import interrupts
    from .results import CsvStream, result_columns
    sink = CsvStream(out, result_columns(vehicles)) if out else None
    try:
        _, summary = run(sink)
        with interrupts.deferred():         # a signal now must not cut the rename short
            if sink is not None:
                sink.close()
    except BaseException as exc:
        with interrupts.deferred():
            kept = _keep_rows(exc, sink, fallback)
        if kept is not None and isinstance(exc, (SimulationError, interrupts.Interrupted)):
            count, last_time, path, failure = kept
            if isinstance(exc, SimulationError):
                where = f"written to {path}" if failure is None else f"but not written: {failure}"
                exc.args = (f"{exc.args[0]} ({count} rows recorded up to t = {last_time:.6g} s "
                            f"{where})",)
            else:
                exc.time = last_time
                exc.note = (f"{count} rows written to {path}" if failure is None else
                            f"{count} rows recorded but not written: {failure}")
        raise
    return summary, (sink.describe_error() if sink is not None and sink.error else None)


def _keep_rows(exc, sink, fallback):
    """Keep the rows of a run that ``exc`` stopped: (how many, time of the
    last one, the file, why they could not be written or None), or None
    when there were none."""
    from .results import CsvStream
    rows = getattr(exc, "rows", None)
    if sink is None:
        if rows is None or not len(rows):
            return None
        try:
            sink = CsvStream(fallback, rows.dtype.names)
        except ConfigError as error:
            return len(rows), float(rows["time"][-1]), None, str(error)
        sink.write(rows.view((float, len(rows.dtype.names))).reshape(len(rows), -1))
    if not sink.rows and sink.error is None:
        sink.discard()                      # nothing recorded: no file
        return None
    path = sink.close()
    if sink.error is None:
        return sink.rows, sink.last_time, path, None
    if rows is None or not len(rows):
        return None
    return len(rows), float(rows["time"][-1]), None, sink.describe_error()


def _report_unwritten_rows(message):
    print(f"vrcosim: error: the run finished but its rows were not written: {message}",
          file=sys.stderr)
    return 1


def cmd_reference(args):
    from .reference import run_reference
    config = _config(args)
    summary, write_failure = _recorded_run(
        args.out, lambda sink: run_reference(config, sink=sink, progress=_progress(config, "reference")),
        "reference-partial.csv", len(config.vehicles))
    _report(args, summary, "reference")
    return _report_unwritten_rows(write_failure) if write_failure else 0


def _cosim_options(args):
    options = {}
    if getattr(args, "order", None):
        options["order"] = [name.strip() for name in args.order.split(",")]
    if getattr(args, "tolerance", None) is not None:
        options["tolerance"] = args.tolerance
    if getattr(args, "max_iterations", None) is not None:
        options["max_iterations"] = args.max_iterations
    return options


def _adaptive_options(args):
    """run_cosim's adaptive, estimator, step_min, step_max, defect_weighting
    from --adaptive TOL, --estimator, --step-min, --step-max,
    --defect-weighting (the last four need the first)."""
    if args.adaptive is None:
        given = [f"--{name.replace('_', '-')}" for name in ("estimator", "step_min", "step_max",
                                                            "defect_weighting")
                 if getattr(args, name) is not None]
        if given:
            raise ParameterError(f"{given[0]} needs --adaptive TOL (the error-controlled step)")
        return {}
    options = dict(adaptive=args.adaptive, step_min=args.step_min, step_max=args.step_max)
    if args.estimator is not None:
        options["estimator"] = args.estimator
    if args.defect_weighting is not None:
        options["defect_weighting"] = args.defect_weighting
    return options


def cmd_run(args):
    from .cosim.run import run_cosim
    config = _config(args)
    summary, write_failure = _recorded_run(
        args.out, lambda sink: run_cosim(config, args.algorithm, args.step, args.extrapolation,
                                     fmu_dir=args.fmu_dir, sink=sink,
                                     progress=_progress(config, "co-simulation"),
                                     **_adaptive_options(args), **_cosim_options(args)),
        "cosim-partial.csv", len(config.vehicles))
    if summary["adaptive"] is None:
        how = f"H = {summary['step']:g} s"
    else:
        how = (f"adaptive {summary['estimator']}, TOL {summary['adaptive']:g}: "
               f"{summary['steps']} steps, {summary['rejected_steps']} rejected, H "
               f"{summary['H_min']:g}..{summary['H_max']:g} s, estimate "
               f"{summary['error_estimate']:.2g}")
    _report(args, summary, f"co-simulation ({summary['algorithm']}, {how})")
    return _report_unwritten_rows(write_failure) if write_failure else 0


def _output_folder(path, writes):
    """The folder ``--out`` names, created; a path that is there and is not a
    folder is one ConfigError, raised before any run (``writes``: what goes
    into it, for the message)."""
    from pathlib import Path
    folder = Path(path)
    if folder.exists() and not folder.is_dir():
        raise ConfigError(f"--out {folder}: not a folder ({writes} into it)")
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def cmd_compare(args):
    from .cosim.run import run_cosim
    from .reference import run_reference
    config = _config(args)
    paths = {}
    if args.out:
        folder = _output_folder(args.out, "compare writes reference.csv, cosim.csv and "
                                          "compare.png")
        paths = {name: folder / f"{name}.csv" for name in ("reference", "cosim")}
    ref, failure = _recorded_run(
        paths.get("reference"),
        lambda sink: run_reference(config, sink=sink, progress=_progress(config, "reference")),
        "reference-partial.csv", len(config.vehicles))
    if failure:
        return _report_unwritten_rows(failure)
    cos, failure = _recorded_run(
        paths.get("cosim"),
        lambda sink: run_cosim(config, args.algorithm, args.step, args.extrapolation,
                               fmu_dir=args.fmu_dir, sink=sink,
                               progress=_progress(config, "co-simulation")),
        "cosim-partial.csv", len(config.vehicles))
    if failure:
        return _report_unwritten_rows(failure)
    print(f"{'':24s} {'MA1 (m/s^2)':>12s} {'MZr (mm)':>12s} {'wall (s)':>9s}")
    print(f"{'reference':24s} {ref['MA1']:12.6g} {ref['MZr']:12.6g} {ref['wall_s']:9.2f}")
    label = f"{cos['algorithm']} (H={cos['step']:g} s)"
    print(f"{label:24s} {cos['MA1']:12.6g} {cos['MZr']:12.6g} {cos['wall_s']:9.2f}")
    print(f"relative difference: MA1 {abs(cos['MA1'] - ref['MA1']) / ref['MA1']:.2e}, "
          f"MZr {abs(cos['MZr'] - ref['MZr']) / ref['MZr']:.2e}; "
          f"wall ratio co-sim/reference {cos['wall_s'] / ref['wall_s']:.2f}")
    if paths:
        from .plot import plot_histories
        figure = plot_histories(paths.values(), paths["reference"].with_name("compare.png"))
        print(f"wrote {paths['reference']}, {paths['cosim']} and {figure}")
    if args.json:
        print(json.dumps(dict(reference=ref, cosim=cos)))
    return 0


def _number_list(option, text, kind, example):
    """A comma-separated list of numbers, or one ParameterError naming ``option``."""
    try:
        values = [kind(v) for v in text.split(",")]
    except ValueError:
        what = "whole numbers" if kind is int else "numbers"
        raise ParameterError(f"{option} {text!r}: give {what} separated by commas, "
                             f"e.g. {example}") from None
    if not values:
        raise ParameterError(f"{option} {text!r}: give at least one number")
    return values


def cmd_verify(args):
    from .cosim import verify as v
    # a short verification run compares whole histories: measure MA1 and
    # MZr over all of it unless asked otherwise
    config = _config(args, defaults={"run_in": "0"})
    if args.adaptive and args.work_precision:
        raise ParameterError("--adaptive and --work-precision are two studies: give one")
    if args.out and not args.work_precision:
        raise ParameterError("--out DIR is where --work-precision writes its table and figure")
    default = "1,2,4,8,16" if args.work_precision else "8,4,2,1"
    multiples = _number_list("--multiples", args.multiples or default, int, "8,4,2,1")
    if min(multiples) < 1:
        raise ParameterError(f"--multiples {args.multiples!r}: each multiple of dt must be >= 1")
    tolerances = _number_list("--tolerances", args.tolerances, float, "1e-2,1e-3")
    if not all(t > 0 for t in tolerances):
        raise ParameterError(f"--tolerances {args.tolerances!r}: each tolerance must be > 0")
    from .cosim.adaptive import ESTIMATORS
    estimators = ESTIMATORS if args.estimator is None else (args.estimator,)
    if args.extrapolation is not None and not (args.adaptive or args.work_precision):
        raise ParameterError("--extrapolation sets the adaptive runs' scheme: it needs "
                             "--adaptive or --work-precision")
    if args.defect_weighting is not None and not args.adaptive:
        raise ParameterError("--defect-weighting is the defect estimator's: it needs --adaptive")
    scheme = (v.ADAPTIVE_SCHEME if args.extrapolation is None
              else (v.ADAPTIVE_SCHEME[0], args.extrapolation))
    if args.work_precision:
        # checked before the study, which takes many runs
        folder = _output_folder(args.out or "work-precision", "--work-precision writes "
                                "work_precision.csv, .md and .png")
    say = None if args.json else lambda text: print(f"  {text}", file=sys.stderr, flush=True)
    if args.adaptive:
        result = v.verify_adaptive(config, tolerances, estimators, scheme, fmu_dir=args.fmu_dir,
                                   defect_weighting=args.defect_weighting,
                                   progress=say and (lambda e: say(
                                       f"adaptive {e['estimator']} TOL {e['tolerance']:g}: "
                                       f"estimate {e['estimate']:.2e}, true ab "
                                       f"{e['true']['ab']:.2e}")))
        print(v.format_adaptive_table(result))
    elif args.work_precision:
        result = v.work_precision(config, multiples, tolerances=tolerances,
                                  estimators=estimators, adaptive_scheme=scheme,
                                  fmu_dir=args.fmu_dir,
                                  progress=say and (lambda r: say(
                                      f"{r['method']} ext {r['extrapolation']} "
                                      f"H={r['H_s']} TOL={r['tolerance']}: error "
                                      f"{r['error']:.2e}, wall {r['wall_s']:.2f} s")))
        print(v.format_work_precision(result))
        paths = v.write_work_precision(result, folder)
        print("wrote " + ", ".join(map(str, paths)))
    else:
        result = v.verify(config, multiples, fmu_dir=args.fmu_dir,
                          progress=say and (lambda e: say(
                              f"{e['algorithm']} ext {e['extrapolation']} H={e['step']:g}: "
                              f"err ab {e['ab']:.2e}")))
        print(v.format_table(result))
    if args.json:
        print(json.dumps(result))
    return 0


def cmd_build(args):
    from .export.build import DEFAULT_TIRES, build_fmus, fmu_folder
    # a configured measured profile (road = 2) goes into Pavement.fmu's
    # resources; a convoy sets Pavement.fmu's tire ports (4 per vehicle)
    config = _config(args, given=()) if (args.config or args.overrides) else None
    pavement = config.pavement if config is not None else None
    tires = 4 * len(config.vehicles) if config is not None else DEFAULT_TIRES
    for path in build_fmus(fmu_folder(tires) if args.out is None else args.out, pavement, tires):
        print(path)
    return 0


def cmd_modes(args):
    """``vrcosim modes``: exit 0 when the ladder converged, 1 when it stopped
    at --max-cutoff first (the result is then the best found)."""
    from .study.modes import format_ladder, modes
    config = _config(args, given=())        # --duration and --dt are the ladder's own
    result = modes(args.target, config, duration=args.duration, integrator=args.integrator,
                   dt=args.dt, max_cutoff=args.max_cutoff,
                   progress=None if args.json else lambda r: print(
                       f"  c = {r['cutoff']}: {r['NM']} x {r['NN']}, MZr = {r['MZr']:.6g} mm"
                       + ("" if r["estimate"] is None else
                          f", converged ~ {r['estimate']:.6g} mm (order {r['order']:.2f})"),
                       file=sys.stderr, flush=True))
    print(format_ladder(result))
    status = "" if result["converged_ok"] else " (max cut-off reached before the estimate settled)"
    print(f"smallest within {100 * args.target:g} % of the converged MZr "
          f"{result['converged']:.6g} mm: c = {result['cutoff']}, NM = {result['NM']}, "
          f"NN = {result['NN']} ({result['modes']} modes, MZr {result['MZr']:.6g} mm, "
          f"{100 * result['error']:.2f} % low){status}")
    if args.json:
        print(json.dumps(result))
    return 0 if result["converged_ok"] else 1


def cmd_plot(args):
    from pathlib import Path
    from .plot import plot_histories
    out = args.out or Path(args.results[0]).with_suffix(".png")
    print(plot_histories(args.results, out))
    return 0


def cmd_road(args):
    """``vrcosim road``: the profile a run would use, as CSV (and a PNG)."""
    import numpy as np
    from pavement_fmu.road import road_table
    from .results import CsvStream
    from .config import traverse
    config = _config(args)
    if not args.step > 0:
        raise ParameterError(f"--step {args.step!r}: must be > 0 m")
    # the plate and every x a tire reaches, pre-roll included
    first, last = traverse(config.vehicle, config.simulation)
    x, left, right = road_table(config.pavement, min(0.0, first),
                                max(config.pavement.L, last), args.step)
    # units in the header: the file reads back as a measured profile (road = 2)
    stream = CsvStream(args.out, ("x [m]", "left [m]", "right [m]"))
    stream.write(np.column_stack([x, left, right]))
    if stream.close() is None:
        raise ConfigError(f"the profile was not written: {stream.describe_error()}")
    print(args.out)
    if args.plot:
        from .plot import plot_road
        print(plot_road(config.pavement, x, (left, right), args.plot))
    return 0


def cmd_sweep(args):
    """``vrcosim sweep``: exit 0 when every run succeeded, 1 otherwise."""
    from pathlib import Path
    from .study.sweep import failed, format_rows, sweep
    rows = sweep(args.param, args.values, solver=args.solver, algorithm=args.algorithm,
                 overrides=args.overrides, config_path=args.config, duration=args.duration,
                 jobs=args.jobs, out_dir=args.out, scheduler=args.scheduler)
    print(format_rows(args.param, rows))
    out = Path(args.out)
    print(f"wrote {out / 'sweep.csv'} and {out / 'sweep.png'}")
    bad = failed(rows)
    if bad:
        print(f"vrcosim: error: {len(bad)} of {len(rows)} runs failed (see {out / 'sweep.csv'})",
              file=sys.stderr)
        return 1
    return 0


def cmd_paper(args):
    """``vrcosim paper``: exit 0 when every run succeeded or failed where the
    report documents that the model leaves its range (fig. 3's beta2 above
    150 1/m), 1 when any other run failed."""
    from .study.report import FIGURES, paper
    summary = paper(out_dir=args.out, quick=args.quick, jobs=args.jobs, scheduler=args.scheduler)
    for item in summary["conclusions"]:
        print(f"{item['verdict']:>14s}  {item['conclusion']}")
    print(f"wrote {summary['html']} and {summary['markdown']} "
          f"({summary['runs']} runs, wall {summary['wall_s']:.0f} s)")
    expected = summary["expected_failures"]
    if summary["failed"] > expected:
        print(f"vrcosim: error: {summary['failed'] - expected} of {summary['runs']} runs "
              f"failed unexpectedly (see the report)", file=sys.stderr)
        return 1
    if expected:
        ranges = ", ".join(f"fig. {f.fig}: {f.param} above {f.diverges_above:g} {f.unit}"
                           for f in FIGURES if f.diverges_above is not None)
        print(f"vrcosim: {expected} runs failed where the report documents that the model "
              f"leaves its range ({ranges})", file=sys.stderr)
    return 0


def _export_config(args):
    # the measurement window plays no part in an export (nothing is measured):
    # a short --duration must not clash with the paper's run_in
    return _config(args, defaults={"run_in": 0.0})


def cmd_export_ssp(args):
    from .export.toolchains import export_ssp
    path = export_ssp(args.out, _export_config(args), args.step, fmu_dir=args.fmu_dir)
    print(path)
    return 0


def cmd_export_container(args):
    from .export.toolchains import export_container
    path = export_container(args.out, _export_config(args), args.step, fmu_dir=args.fmu_dir)
    print(path)
    return 0


#: subcommand -> handler(args) -> exit status
COMMANDS = {"reference": cmd_reference, "run": cmd_run, "compare": cmd_compare,
            "verify": cmd_verify, "build": cmd_build, "modes": cmd_modes, "plot": cmd_plot,
            "road": cmd_road,
            "sweep": cmd_sweep, "paper": cmd_paper, "export-ssp": cmd_export_ssp,
            "export-container": cmd_export_container}


def build_parser():
    from pavement_fmu.params import EXPONENTIAL, ZHAI
    from pavement_fmu.road import TABLE_STEP
    from .cosim.algorithms import ALGORITHMS
    from .export.toolchains import DEFAULT_CONTAINER, DEFAULT_SSP
    from .study.modes import DURATION, MAX_CUTOFF
    from .study.sweep import SOLVERS

    parser = argparse.ArgumentParser(prog="vrcosim", description=__doc__.splitlines()[0])
    parser.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("reference", help="run the paper's monolithic coupled solver")
    _add_run_args(p)

    p = sub.add_parser("run", help="co-simulate Vehicle.fmu and Pavement.fmu with fmpy")
    _add_run_args(p, dt=False)
    _add_cosim_args(p)
    p.add_argument("--order", metavar="A,B", help="Gauss-Seidel order, e.g. pavement,vehicle")
    p.add_argument("--tolerance", type=float, help="iterative: relative tolerance (1e-10)")
    p.add_argument("--max-iterations", type=int, help="iterative: iteration cap (20)")
    _add_adaptive_args(p)

    p = sub.add_parser("compare", help="reference and co-simulation side by side")
    _add_run_args(p, dt=False, out=("DIR", "write reference.csv, cosim.csv and compare.png "
                                           "(the two overlaid) into DIR"))
    _add_cosim_args(p)

    p = sub.add_parser("verify", help="coupling error of every scheme against the reference")
    _add_config_args(p, duration=0.5, duration_help="simulated time (s, default 0.5)")
    p.add_argument("--multiples", help="H as multiples of dt (default 8,4,2,1; "
                                       "--work-precision: 1,2,4,8,16)")
    p.add_argument("--adaptive", action="store_true",
                   help="the adaptive scheme at each of --tolerances: estimated against true "
                        "error")
    p.add_argument("--work-precision", action="store_true",
                   help="error against wall time of every scheme and the adaptive one: "
                        "table (CSV, markdown) and log-log PNG into --out")
    p.add_argument("--tolerances", default="1e-2,1e-3,1e-4,1e-5",
                   help="with --adaptive or --work-precision (default 1e-2,1e-3,1e-4,1e-5)")
    from .cosim.adaptive import ESTIMATORS
    p.add_argument("--estimator", choices=ESTIMATORS,
                   help="with --adaptive or --work-precision: only this one (default all)")
    from .cosim.algorithms import EXTRAPOLATION_WEIGHTS
    p.add_argument("--extrapolation", type=int, choices=list(EXTRAPOLATION_WEIGHTS),
                   help="with --adaptive or --work-precision: the adaptive runs' Jacobi "
                        "extrapolation order (default 1)")
    _add_weighting_arg(p, "with --adaptive: the defect estimator's weighting")
    p.add_argument("--out", metavar="DIR",
                   help="--work-precision: folder of work_precision.csv, .md, .png "
                        "(default work-precision)")
    _add_fmu_dir(p)
    _add_json(p)

    p = sub.add_parser("build", help="build Vehicle.fmu and Pavement.fmu")
    # the folder run and compare look in, wherever vrcosim is started
    p.add_argument("--out", default=None, metavar="DIR",
                   help="default: the checkout's build/fmus (master/export/build.py "
                        "DEFAULT_DIR; a convoy's build/fmus/tires<4N>)")
    p.add_argument("--config", metavar="FILE.toml",
                   help="with road = 2 (file): Pavement.fmu carries road_file in "
                        "resources/roads/; with a [[vehicle]] array of N vehicles it has "
                        "4 N tire ports")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="NAME=VALUE", help="as for reference (road, road_file)")

    p = sub.add_parser("modes", help="smallest NM x NN whose MZr is within a target of "
                                     "the converged value")
    p.add_argument("--target", type=float, default=0.03, help="relative tolerance (0.03)")
    _add_config_args(p, duration=DURATION,
                     duration_help=f"simulated time of each run (s, default {DURATION:g})")
    p.add_argument("--integrator", type=int, choices=[ZHAI, EXPONENTIAL], default=EXPONENTIAL,
                   help="0 Zhai, 1 exponential (default, quick)")
    _add_dt(p)
    p.add_argument("--max-cutoff", type=int, default=MAX_CUTOFF, metavar="C",
                   help=f"largest cut-off tried (default {MAX_CUTOFF})")
    _add_json(p)

    p = sub.add_parser("plot", help="draw body acceleration, tire forces and deflections "
                                    "of one or more result CSVs (overlaid)")
    p.add_argument("results", nargs="+", metavar="RESULT.csv",
                   help="CSV written by reference, run or compare --out")
    p.add_argument("--out", metavar="FILE.png", help="default: the first CSV's name with .png")

    p = sub.add_parser("road", help="write the road profile a run would use (x, one elevation "
                                    "column per wheel track, m) and draw its PSD")
    _add_config_args(p)
    p.add_argument("--out", required=True, metavar="FILE.csv",
                   help="the profile along the plate and the vehicle's traverse (pre-roll "
                        "included), header 'x [m],left [m],right [m]': a road_file for road = 2")
    p.add_argument("--step", type=float, default=TABLE_STEP, metavar="M",
                   help=f"spacing of x (m, default {TABLE_STEP:g})")
    p.add_argument("--plot", metavar="FILE.png",
                   help="the profile and its PSD against the ISO 8608 class band")

    p = sub.add_parser("sweep", help="one run per value of one parameter, in parallel")
    p.add_argument("--param", required=True, metavar="NAME", help="parameter to sweep, e.g. beta4")
    p.add_argument("--values", required=True, metavar="SPEC",
                   help="'0,0.5,1' or 'START:STOP:COUNT', SI units (write --values=-1:1:3 "
                        "for a spec starting with a minus sign)")
    p.add_argument("--solver", choices=SOLVERS, default="reference")
    p.add_argument("--algorithm", choices=list(ALGORITHMS), default="jacobi",
                   help="co-simulation algorithm (--solver cosim)")
    _add_config_args(p, set_help="override one parameter of the base configuration "
                                 "(repeatable)")
    _add_workers(p)
    p.add_argument("--out", default="sweep", metavar="DIR", help="output directory (sweep)")

    p = sub.add_parser("paper", help="reproduce the paper's parameter study (figs. 2-11) "
                                     "as an HTML and Markdown report")
    p.add_argument("--out", default="report", metavar="DIR", help="output directory (report)")
    p.add_argument("--quick", action="store_true",
                   help="fewer points and fewer modes: about two minutes instead of about seven")
    _add_workers(p)

    for name, default_out, what in (
            ("export-ssp", DEFAULT_SSP, "write an SSP archive of the coupled FMUs "
                                        "(fmpy, OSP libcosim)"),
            ("export-container", DEFAULT_CONTAINER, "pack the coupled FMUs into one FMU "
                                                    "(fmpy.container_fmu)")):
        p = sub.add_parser(name, help=what)
        p.add_argument("--out", default=str(default_out), metavar="FILE",
                       help=f"where to write it (default {default_out})")
        _add_config_args(p, duration_help="stop time of the default experiment (s)")
        _add_step(p)
        _add_fmu_dir(p)
    return parser


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.debug else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    from . import interrupts
    interrupts.install()
    try:
        return COMMANDS[args.command](args)
    except (ParameterError, ConfigError) as exc:
        if args.debug:
            raise
        print(f"vrcosim: error: {exc}", file=sys.stderr)
        return 2
    except MemoryError:
        if args.debug:
            raise
        print("vrcosim: error: out of memory: the configured problem (NM x NN modes, "
              "duration / dt rows) does not fit; lower NM, NN or the duration", file=sys.stderr)
        return 1
    except (SimulationError, VrcosimError, OSError) as exc:
        if args.debug:
            raise
        print(f"vrcosim: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as exc:
        from .interrupts import Interrupted
        if not isinstance(exc, Interrupted):
            print("vrcosim: interrupted", file=sys.stderr)
            return 130
        note = getattr(exc, "note", None)
        print(f"vrcosim: {exc.describe()}" + (f"; {note}" if note else ""), file=sys.stderr)
        return exc.exit_status


if __name__ == "__main__":
    sys.exit(main())
