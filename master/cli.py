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


def _add_config_args(p, dt=True, out=("FILE.csv", "write the time histories as CSV")):
    p.add_argument("--config", metavar="FILE.toml", help="TOML overriding the paper's parameters")
    p.add_argument("--set", dest="overrides", metavar="NAME=VALUE", action="append", default=[],
                   help="override one parameter (repeatable)")
    p.add_argument("--duration", type=float, metavar="S", help="simulated time (s)")
    if dt:
        p.add_argument("--dt", type=float, metavar="S", help="time step (s)")
    p.add_argument("--out", metavar=out[0], help=out[1])
    p.add_argument("--json", action="store_true", help="print a JSON summary as the last line")


def _config(args):
    from .config import load_config, parse_overrides
    overrides = parse_overrides(args.overrides)
    if getattr(args, "duration", None) is not None:
        overrides["duration"] = args.duration
    if getattr(args, "dt", None) is not None:
        overrides["dt"] = args.dt
    return load_config(args.config, overrides)


def _progress(config, label):
    from .progress import RunProgress
    return RunProgress(config.simulation.duration, label)


def _report(args, summary, label):
    print(f"{label}: MA1 = {summary['MA1']:.6g} m/s^2, MZr = {summary['MZr']:.6g} mm "
          f"({summary.get('modes', '?')} modes, wall {summary['wall_s']:.2f} s)")
    if args.json:
        print(json.dumps(summary))


def _recorded_run(out, run, fallback):
    """``run(sink)`` -> (rows, summary) with its rows streamed to ``out`` (a
    path, or None).

    The path is checked before the run (one line, status 2). Whatever ends
    the run, the rows recorded so far are kept as a complete CSV under the
    final name (without ``--out``, a failed or interrupted run's rows go to
    ``fallback``), and the exception is re-raised with one line saying
    where they are. A write failure is reported beside the run's outcome,
    never instead of it. Returns (summary, write failure or None).
    """
    from . import interrupts
    from .results import CsvStream
    sink = CsvStream(out) if out else None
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
            sink = CsvStream(fallback)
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
        "reference-partial.csv")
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


def cmd_run(args):
    from .cosim import run_cosim
    config = _config(args)
    summary, write_failure = _recorded_run(
        args.out, lambda sink: run_cosim(config, args.algorithm, args.step, args.extrapolation,
                                     fmu_dir=args.fmu_dir, sink=sink,
                                     progress=_progress(config, "co-simulation"),
                                     **_cosim_options(args)),
        "cosim-partial.csv")
    _report(args, summary, f"co-simulation ({summary['algorithm']}, H = "
                           f"{summary['step']:g} s)")
    return _report_unwritten_rows(write_failure) if write_failure else 0


def cmd_compare(args):
    from .cosim import run_cosim
    from .reference import run_reference
    config = _config(args)
    paths = {}
    if args.out:
        from pathlib import Path
        folder = Path(args.out)
        if folder.exists() and not folder.is_dir():
            raise ConfigError(f"--out {folder}: not a folder (compare writes reference.csv, "
                              f"cosim.csv and compare.png into it)")
        folder.mkdir(parents=True, exist_ok=True)
        paths = {name: folder / f"{name}.csv" for name in ("reference", "cosim")}
    ref, failure = _recorded_run(
        paths.get("reference"),
        lambda sink: run_reference(config, sink=sink, progress=_progress(config, "reference")),
        "reference-partial.csv")
    if failure:
        return _report_unwritten_rows(failure)
    cos, failure = _recorded_run(
        paths.get("cosim"),
        lambda sink: run_cosim(config, args.algorithm, args.step, args.extrapolation,
                               fmu_dir=args.fmu_dir, sink=sink,
                               progress=_progress(config, "co-simulation")),
        "cosim-partial.csv")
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


def cmd_verify(args):
    from .verify import format_table, verify
    if not any(o.split("=")[0].strip() == "run_in" for o in args.overrides):
        # a short verification run compares whole histories: measure MA1 and
        # MZr over all of it unless asked otherwise
        args.overrides = [*args.overrides, "run_in=0"]
    config = _config(args)
    try:
        multiples = [int(m) for m in args.multiples.split(",")]
    except ValueError:
        raise ParameterError(f"--multiples {args.multiples!r}: give whole numbers separated "
                             "by commas, e.g. 8,4,2,1") from None
    if not multiples or min(multiples) < 1:
        raise ParameterError(f"--multiples {args.multiples!r}: each multiple of dt must be >= 1")
    result = verify(config, multiples, fmu_dir=args.fmu_dir,
                    progress=None if args.json else lambda e: print(
                        f"  {e['algorithm']} ext {e['extrapolation']} H={e['step']:g}: "
                        f"err ab {e['ab']:.2e}", file=sys.stderr, flush=True))
    print(format_table(result))
    if args.json:
        print(json.dumps(result))
    return 0


def cmd_build(args):
    from .build import DEFAULT_DIR, build_fmus
    for path in build_fmus(DEFAULT_DIR if args.out is None else args.out):
        print(path)
    return 0


COMMANDS = {"reference": cmd_reference, "run": cmd_run, "compare": cmd_compare,
            "verify": cmd_verify, "build": cmd_build}


def build_parser():
    parser = argparse.ArgumentParser(prog="vrcosim", description=__doc__.splitlines()[0])
    parser.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("reference", help="run the paper's monolithic coupled solver")
    _add_config_args(p)

    def cosim_args(p):
        p.add_argument("--algorithm", default="jacobi",
                       choices=["jacobi", "gauss-seidel", "iterative"])
        p.add_argument("--step", type=float, metavar="H",
                       help="communication step (s); default: the reference dt")
        p.add_argument("--extrapolation", type=int, choices=[0, 1, 2],
                       help="input extrapolation order (default 0; iterative: first guess, 1)")
        p.add_argument("--fmu-dir", metavar="DIR", help="where the FMUs are (built if missing)")

    p = sub.add_parser("run", help="co-simulate Vehicle.fmu and Pavement.fmu with fmpy")
    _add_config_args(p, dt=False)
    cosim_args(p)
    p.add_argument("--order", metavar="A,B", help="Gauss-Seidel order, e.g. pavement,vehicle")
    p.add_argument("--tolerance", type=float, help="iterative: relative tolerance (1e-10)")
    p.add_argument("--max-iterations", type=int, help="iterative: iteration cap (20)")

    p = sub.add_parser("compare", help="reference and co-simulation side by side")
    _add_config_args(p, dt=False, out=("DIR", "write reference.csv, cosim.csv and compare.png "
                                              "(the two overlaid) into DIR"))
    cosim_args(p)

    p = sub.add_parser("verify", help="coupling error of every scheme against the reference")
    p.add_argument("--config", metavar="FILE.toml")
    p.add_argument("--set", dest="overrides", metavar="NAME=VALUE", action="append", default=[])
    p.add_argument("--duration", type=float, default=0.5, metavar="S",
                   help="simulated time (s, default 0.5)")
    p.add_argument("--multiples", default="8,4,2,1", help="H as multiples of dt")
    p.add_argument("--fmu-dir", metavar="DIR")
    p.add_argument("--json", action="store_true")

    p = sub.add_parser("build", help="build Vehicle.fmu and Pavement.fmu")
    # the folder run and compare look in, wherever vrcosim is started
    p.add_argument("--out", default=None, metavar="DIR",
                   help="default: the checkout's build/fmus (master/build.py DEFAULT_DIR)")

    from . import modes, plot, sweep, toolchains
    COMMANDS.update(modes.register_commands(sub))
    COMMANDS.update(plot.register_commands(sub))
    COMMANDS.update(sweep.register_commands(sub))
    COMMANDS.update(toolchains.register_commands(sub))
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
