"""``vrcosim``: command-line front end. Each subcommand maps to a library
function of the same name and arguments; the library works without it.

A user error (bad parameter, bad file, failed run) prints one line
``vrcosim: error: ...`` and exits with status 2 (1 for a run that failed
part-way); ``--debug`` shows the traceback instead.
"""
import argparse
import json
import logging
import sys

from vrcommon.errors import ConfigError, ParameterError, SimulationError, VrcosimError

log = logging.getLogger("vrcosim")


def _add_config_args(p, dt=True):
    p.add_argument("--config", metavar="FILE.toml", help="TOML overriding the paper's parameters")
    p.add_argument("--set", dest="overrides", metavar="NAME=VALUE", action="append", default=[],
                   help="override one parameter (repeatable)")
    p.add_argument("--duration", type=float, metavar="S", help="simulated time (s)")
    if dt:
        p.add_argument("--dt", type=float, metavar="S", help="time step (s)")
    p.add_argument("--out", metavar="FILE.csv", help="write the time histories as CSV")
    p.add_argument("--json", action="store_true", help="print a JSON summary as the last line")


def _config(args):
    from .config import load_config, parse_overrides
    overrides = parse_overrides(args.overrides)
    if getattr(args, "duration", None) is not None:
        overrides["duration"] = args.duration
    if getattr(args, "dt", None) is not None:
        overrides["dt"] = args.dt
    return load_config(args.config, overrides)


def _report(args, rows, summary, label):
    from .results import write_csv
    if args.out:
        write_csv(args.out, rows)
    print(f"{label}: MA1 = {summary['MA1']:.6g} m/s^2, MZr = {summary['MZr']:.6g} mm "
          f"({summary.get('modes', '?')} modes, wall {summary['wall_s']:.2f} s)")
    if args.json:
        print(json.dumps(summary))


def cmd_reference(args):
    from .reference import run_reference
    config = _config(args)
    rows, summary = run_reference(config)
    _report(args, rows, summary, "reference")
    return 0


COMMANDS = {"reference": cmd_reference}


def build_parser():
    parser = argparse.ArgumentParser(prog="vrcosim", description=__doc__.splitlines()[0])
    parser.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("reference", help="run the paper's monolithic coupled solver")
    _add_config_args(p)
    return parser


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.debug else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        return COMMANDS[args.command](args)
    except (ParameterError, ConfigError) as exc:
        if args.debug:
            raise
        print(f"vrcosim: error: {exc}", file=sys.stderr)
        return 2
    except (SimulationError, VrcosimError, OSError) as exc:
        if args.debug:
            raise
        print(f"vrcosim: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("vrcosim: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
