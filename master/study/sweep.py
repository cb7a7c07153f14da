"""Parameter sweeps: one run per value of one parameter, run in parallel.

``sweep`` runs the reference solver (or the co-simulation) once per value on
a local process pool, or on an existing Dask distributed cluster, and writes
``DIR/sweep.csv`` (one row per value) and ``DIR/sweep.png`` (MA1 and MZr
against the parameter, side by side, like the paper's figures 2-11).

A run that fails keeps its row with status ``failed`` and the error text; the
other runs go on. Rows are appended to the CSV as runs finish, so an
interrupted sweep leaves the finished rows on disk.

    vrcosim sweep --param beta4 --values 0:0.9:4 --set NM=365 --set NN=15
"""
import csv
import math
import multiprocessing
import multiprocessing.connection
import os
import signal
import sys
import time
from pathlib import Path

import numpy as np

from vrcommon.errors import ParameterError, VrcosimError
from vrcommon.params import field_specs
from .. import interrupts
from ..config import SECTION_OF, SECTIONS, load_config, parse_overrides
from ..cosim.algorithms import ALGORITHMS

SOLVERS = ("reference", "cosim")
#: CSV columns after the parameter's own column; MA1 in m/s^2, MZr in mm, wall_s in s
CSV_COLUMNS = ("MA1", "MZr", "wall_s", "status", "error")
#: smallest y span of a plot panel, relative to the mean response
MIN_SPAN = 1e-3


# -- values -------------------------------------------------------------------
def _number(token, spec):
    token = token.strip()
    if not token:
        raise ParameterError(f"--values {spec!r}: empty value")
    try:
        value = int(token)
    except ValueError:
        try:
            value = float(token)
        except ValueError:
            raise ParameterError(f"--values {spec!r}: {token!r} is not a number") from None
    if not math.isfinite(value):
        raise ParameterError(f"--values {spec!r}: {token!r} is not finite")
    return value


def parse_values(spec):
    """Parse a value list ``"0,0.5,1"`` or a range ``"start:stop:count"``.

    Parameters
    ----------
    spec : str
        Comma-separated numbers, or ``START:STOP:COUNT`` for COUNT >= 2 evenly
        spaced values from START to STOP inclusive. Values are in the
        parameter's SI unit (E in Pa, eta in Pa s).

    Returns
    -------
    list of int or float
        Integers stay integers in a list (``"60,120"``); a range gives floats.

    Raises
    ------
    ParameterError
        On an empty spec, a token that is not a finite number, or a malformed range.
    """
    text = str(spec).strip()
    if not text:
        raise ParameterError("--values: no values given (expected '0,0.5,1' or 'START:STOP:COUNT')")
    if ":" in text:
        parts = text.split(":")
        if len(parts) != 3:
            raise ParameterError(f"--values {spec!r}: a range is START:STOP:COUNT")
        start, stop = _number(parts[0], spec), _number(parts[1], spec)
        count = _number(parts[2], spec)
        if not isinstance(count, int) or count < 2:
            raise ParameterError(f"--values {spec!r}: COUNT must be an integer >= 2 "
                                 f"(give a single value as a list)")
        return [float(x) for x in np.linspace(start, stop, count)]
    return [_number(token, spec) for token in text.split(",")]


# -- one run (executed in a worker) -------------------------------------------
def run_point(config, param, value, solver="reference", algorithm="jacobi"):
    """One run of the sweep; a failure is returned, not raised.

    Parameters
    ----------
    config : master.config.Config
        The base configuration; ``param`` is set to ``value`` on top of it
        (``param=None`` runs the base configuration).
    solver : 'reference' or 'cosim'
    algorithm : str
        Co-simulation algorithm (``solver='cosim'`` only).

    Returns
    -------
    dict
        value, MA1 (m/s^2), MZr (mm), wall_s (s, including set-up), status
        ('ok' or 'failed') and error (one line, empty when ok).
    """
    wall0 = time.perf_counter()
    row = dict(value=value, MA1=math.nan, MZr=math.nan, status="ok", error="")
    try:
        cfg = config if param is None else config.replace(**{param: value})
        # A diverging run floods stderr with overflow warnings from every
        # worker; the solvers check every step for non-finite values and
        # raise, so the warnings add nothing to the failed row.
        with np.errstate(over="ignore", invalid="ignore"):
            # Imported here: a worker loads only the solver it runs, and a
            # broken co-simulation module cannot break reference sweeps.
            if solver == "cosim":
                from ..cosim.run import run_cosim
                _, summary = run_cosim(cfg, algorithm=algorithm)
            else:
                from ..reference import run_reference
                _, summary = run_reference(cfg)
        row.update(MA1=float(summary["MA1"]), MZr=float(summary["MZr"]))
    except Exception as exc:
        # Any failure of one run, including a bug, belongs in its row: a long
        # sweep must not be lost to one bad point.
        text = " ".join(str(exc).split()) or "(no message)"
        row.update(status="failed", error=f"{type(exc).__name__}: {text}")
    row["wall_s"] = time.perf_counter() - wall0
    return row


def failed(rows):
    """The rows of a sweep whose run failed."""
    return [row for row in rows if row["status"] != "ok"]


# -- executors ----------------------------------------------------------------
#: seconds a worker gets to end after SIGTERM before it is killed
WORKER_GRACE_S = 2.0
#: seconds to reach a Dask scheduler before the sweep gives up
CONNECT_TIMEOUT_S = 3


def _worker(connection):
    """A local worker: runs the tasks it is sent, one at a time, until None.

    It inherits the parent's signal handlers (fork); Ctrl-C is the parent's
    to handle (it ends the workers), and SIGTERM must end a worker at once.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    while True:
        try:
            task = connection.recv()
        except EOFError:
            return
        if task is None:
            return
        connection.send(run_point(*task))


class _Worker:
    """One worker process and its end of the pipe; ``index`` is the task it
    runs (None when idle)."""

    def __init__(self, context):
        self.connection, child = context.Pipe()
        self.process = context.Process(target=_worker, args=(child,), daemon=True)
        self.process.start()
        child.close()
        self.index = None

    def death(self):
        """One line on how a worker that stopped answering ended."""
        self.process.join(WORKER_GRACE_S)
        code = self.process.exitcode
        if code is None:
            return "its worker process stopped answering"
        if code < 0:
            return f"its worker process was killed by {signal.Signals(-code).name}"
        return f"its worker process exited with status {code}"


def _stop_workers(workers):
    """End every worker within about WORKER_GRACE_S: SIGTERM, then SIGKILL."""
    for worker in workers:
        worker.connection.close()
        if worker.process.is_alive():
            worker.process.terminate()
    deadline = time.monotonic() + WORKER_GRACE_S
    for worker in workers:
        worker.process.join(max(0.0, deadline - time.monotonic()))
        if worker.process.is_alive():
            worker.process.kill()
            worker.process.join()


def _run_local(tasks, jobs):
    """Yield (index, row) as the runs on ``jobs`` local worker processes finish.

    Each worker is sent one task at a time, so the parent always knows which
    run a worker holds: a worker that dies (killed, out of memory) fails
    that run only, with a row saying how it ended, and a new worker takes
    the remaining runs. However the loop ends (Ctrl-C, SIGTERM, the caller
    closing the generator), the workers are ended before it returns.
    """
    context = multiprocessing.get_context()
    pending = list(range(len(tasks)))[::-1]
    workers = []

    def assign(worker):
        try:
            worker.connection.send(tasks[pending[-1]])
        except OSError:                     # an idle worker died: no run is lost
            workers.remove(worker)
            _stop_workers([worker])
            return False
        worker.index = pending.pop()
        return True

    try:
        while pending or any(worker.index is not None for worker in workers):
            for worker in [w for w in workers if w.index is None]:
                if pending:
                    assign(worker)
            while pending and len(workers) < jobs:
                workers.append(_Worker(context))
                if not assign(workers[-1]):
                    raise VrcosimError("a new sweep worker process ended before its first run")
            busy = [worker for worker in workers if worker.index is not None]
            ready = multiprocessing.connection.wait(
                [w.connection for w in busy] + [w.process.sentinel for w in busy])
            for worker in busy:
                if worker.connection not in ready and worker.process.sentinel not in ready:
                    continue
                index, worker.index = worker.index, None
                try:
                    row = worker.connection.recv()
                except (EOFError, OSError):
                    row = _lost(tasks[index], f"WorkerLost: {worker.death()}")
                    workers.remove(worker)
                    _stop_workers([worker])
                yield index, row
    finally:
        _stop_workers(workers)


def _lost(task, error):
    """The failed row of a run that never answered (its worker died, or the
    cluster lost it); ``error`` is the row's one-line error text."""
    return dict(value=task[2], MA1=math.nan, MZr=math.nan, wall_s=math.nan, status="failed",
                error=error)


def _connect(address):
    """A dask.distributed Client of the scheduler at ``address``."""
    try:
        from dask.distributed import Client
    except ImportError:
        raise ParameterError("--scheduler needs dask.distributed: pip install "
                             "'dask[distributed]'") from None
    try:
        return Client(address, timeout=f"{CONNECT_TIMEOUT_S}s")
    except (OSError, TimeoutError, ValueError) as exc:
        raise ParameterError(f"--scheduler {address!r}: cannot connect ({exc})") from None


def _run_dask(tasks, client):
    """Yield (index, row) as the runs on a Dask cluster finish; closes the client."""
    from dask.distributed import as_completed
    futures = []
    try:
        # pure=False: equal arguments must still run (and a rerun must not be
        # served from the cluster's memory of an earlier sweep).
        futures = [client.submit(run_point, *task, pure=False) for task in tasks]
        index_of = {future.key: index for index, future in enumerate(futures)}
        for future in as_completed(futures):
            index = index_of[future.key]
            yield index, _result(future, tasks[index])
    finally:
        client.cancel(futures)
        client.close()


def _result(future, task):
    """The row of a finished future; a lost worker becomes a failed row."""
    try:
        return future.result()
    except Exception as exc:
        return _lost(task, f"{type(exc).__name__}: {' '.join(str(exc).split())}")


# -- progress -----------------------------------------------------------------
def _progress(progress, param, total):
    """(update(row, done), close()) for the progress option of ``sweep``."""
    if callable(progress):
        return (lambda row, done: progress(row, done, total)), (lambda: None)
    if progress is False:
        return (lambda row, done: None), (lambda: None)
    if sys.stderr.isatty():
        try:
            from tqdm import tqdm
        except ImportError:
            tqdm = None
        if tqdm is not None:
            bar = tqdm(total=total, desc=f"sweep {param}", unit="run", file=sys.stderr)

            def update(row, done):
                bar.set_postfix_str(f"{param}={_text(row['value'])} {row['status']}")
                bar.update(1)
            return update, bar.close

    def line(row, done):
        what = (f"MA1 = {row['MA1']:.6g} m/s^2, MZr = {row['MZr']:.6g} mm"
                if row["status"] == "ok" else f"failed: {row['error']}")
        print(f"sweep {param}: {done}/{total} {param}={_text(row['value'])} {what} "
              f"({row['wall_s']:.1f} s)", file=sys.stderr, flush=True)
    return line, (lambda: None)


# -- output -------------------------------------------------------------------
def _text(value):
    return repr(value) if isinstance(value, float) else str(value)


def _csv_row(row):
    ok = row["status"] == "ok"
    return [_text(row["value"]), repr(row["MA1"]) if ok else "", repr(row["MZr"]) if ok else "",
            "" if math.isnan(row["wall_s"]) else f"{row['wall_s']:.3f}", row["status"], row["error"]]


def write_table(path, param, rows):
    """Write a sweep table as CSV (replacing ``path`` atomically).

    Columns: the parameter (its SI unit), MA1 (m/s^2), MZr (mm), wall_s (s),
    status, error; MA1 and MZr are empty for a failed run.
    """
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow([param, *CSV_COLUMNS])
        writer.writerows(_csv_row(row) for row in rows)
    os.replace(tmp, path)


def read_table(path):
    """Read a sweep CSV back: (param, rows) with rows as ``sweep`` returns them."""
    with open(path, newline="") as fh:
        reader = csv.reader(fh)
        header = next(reader)
        rows = []
        for record in reader:
            value, ma1, mzr, wall, status, error = record
            rows.append(dict(value=_number(value, value) if value not in ("True", "False")
                             else value == "True",
                             MA1=float(ma1) if ma1 else math.nan,
                             MZr=float(mzr) if mzr else math.nan,
                             wall_s=float(wall) if wall else math.nan, status=status, error=error))
    return header[0], rows


def parameter_unit(param):
    """The SI unit of a configuration parameter ('' when dimensionless)."""
    unit = field_specs(SECTIONS[SECTION_OF[param]])[param]["unit"]
    return "" if unit in ("", "1") else unit


def plot_sweep(rows, param, path, xscale=1.0, xlabel=None, title=None):
    """Plot MA1 and MZr against the parameter, two panels side by side.

    Parameters
    ----------
    rows : list of dict
        As returned by ``sweep``; failed runs are left out (and counted in
        the title).
    param : str
    path : str or Path
        PNG file to write.
    xscale : float
        Factor applied to the values for the x axis (1e-6 plots Pa as MPa).
    xlabel, title : str, optional
    """
    # The object-oriented Figure renders with Agg without touching pyplot's
    # global backend, so importing this module never changes a user's plots.
    from matplotlib.figure import Figure
    good = [row for row in rows if row["status"] == "ok"]
    x = np.array([float(row["value"]) * xscale for row in good])
    fig = Figure(figsize=(10, 4), layout="constrained")
    axes = fig.subplots(1, 2)
    unit = parameter_unit(param)
    label = xlabel or (f"{param} ({unit})" if unit else param)
    for ax, key, ylabel in ((axes[0], "MA1", "MA1 (m/s$^2$)"), (axes[1], "MZr", "MZr (mm)")):
        y = np.array([row[key] for row in good])
        ax.plot(x, y, "o-")
        if y.size and np.ptp(y) < MIN_SPAN * np.mean(np.abs(y)):
            # Autoscaling would blow round-off up to full height; a flat
            # response should look flat.
            centre, half = 0.5 * (y.max() + y.min()), 0.5 * MIN_SPAN * np.mean(np.abs(y))
            ax.set_ylim(centre - half, centre + half)
        ax.set_xlabel(label)
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        ax.ticklabel_format(axis="y", useOffset=False)
    bad = len(rows) - len(good)
    heading = title or f"sweep of {param}"
    fig.suptitle(heading + (f" ({bad} of {len(rows)} runs failed)" if bad else ""))
    fig.savefig(path, dpi=110)


# -- the sweep ----------------------------------------------------------------
def sweep(param, values, solver="reference", algorithm="jacobi", overrides=None, config_path=None,
          duration=None, jobs=None, out_dir="sweep", scheduler=None, progress=None):
    """Run one simulation per value of one parameter, in parallel.

    Parameters
    ----------
    param : str
        A configuration parameter (flat name, e.g. 'beta4', 'E1', 'NM').
    values : str or sequence
        The values, in the parameter's SI unit; a string is read by ``parse_values``.
    solver : 'reference' or 'cosim'
    algorithm : str
        Co-simulation algorithm: 'jacobi', 'gauss-seidel' or 'iterative'.
    overrides : dict or list of 'NAME=VALUE', optional
        Applied to the base configuration before ``param`` is set.
    config_path : str, optional
        A TOML file overriding the paper's parameters.
    duration : float, optional
        Simulated time (s).
    jobs : int, optional
        Worker processes (default ``os.cpu_count()``, never more than the
        number of values). Ignored with ``scheduler``.
    out_dir : str or Path
        Where sweep.csv and sweep.png are written.
    scheduler : str, optional
        Address of a running Dask distributed scheduler to run on instead of
        a local pool (same results).
    progress : None, False or callable
        None: a tqdm bar on a terminal, plain lines on stderr otherwise;
        False: silent; a callable is called as ``progress(row, done, total)``
        in this process after each run finishes.

    Returns
    -------
    list of dict
        One row per value in the order given: value, MA1 (m/s^2), MZr (mm),
        wall_s (s), status ('ok' or 'failed'), error. ``failed(rows)`` lists
        the failures.

    Raises
    ------
    ParameterError, ConfigError
        Before any run, for an unknown parameter, bad values, a bad base
        configuration or option. A bad value for ``param`` is not raised:
        its run fails and its row says why.
    KeyboardInterrupt
        Re-raised after cancelling the pending runs and writing the finished
        rows to sweep.csv and sweep.png.
    """
    if param not in SECTION_OF:
        raise ParameterError(f"unknown parameter {param!r}")
    values = parse_values(values) if isinstance(values, str) else list(values)
    if not values:
        raise ParameterError("no values to sweep")
    if solver not in SOLVERS:
        raise ParameterError(f"solver {solver!r}: must be one of {', '.join(SOLVERS)}")
    if solver == "cosim" and algorithm not in ALGORITHMS:
        raise ParameterError(f"algorithm {algorithm!r}: must be one of {', '.join(ALGORITHMS)}")
    if jobs is not None and (isinstance(jobs, bool) or int(jobs) != jobs or jobs < 1):
        raise ParameterError(f"jobs={jobs!r}: must be an integer >= 1")
    overrides = dict(overrides) if isinstance(overrides, dict) else parse_overrides(overrides)
    if duration is not None:
        overrides["duration"] = duration
    config = load_config(config_path, overrides)
    jobs = min(int(jobs or os.cpu_count() or 1), len(values))

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    csv_path = out / "sweep.csv"
    if solver == "cosim":
        # build the FMUs once here: workers building them at once would collide
        from ..export.build import ensure_fmus
        ensure_fmus()
    tasks = [(config, param, value, solver, algorithm) for value in values]
    rows = [None] * len(values)
    # Connect before the CSV is opened, so a wrong address leaves no empty table.
    runs = _run_dask(tasks, _connect(scheduler)) if scheduler else _run_local(tasks, jobs)
    update, close = _progress(progress, param, len(values))
    interrupted = None
    try:
        with open(csv_path, "w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow([param, *CSV_COLUMNS])
            fh.flush()
            for done, (index, row) in enumerate(runs, start=1):
                rows[index] = row
                writer.writerow(_csv_row(row))
                fh.flush()
                update(row, done)
    except KeyboardInterrupt as exc:
        interrupted = exc
    finally:
        # Ends the workers (or cancels the cluster's runs) when the loop did
        # not finish, and writes what finished; a second signal waits.
        with interrupts.deferred():
            runs.close()
            close()
            finished = [row for row in rows if row is not None]
            # in completion order on disk so far; rewritten in the order of the values
            write_table(csv_path, param, finished)
            plot_sweep(finished, param, out / "sweep.png")
    if interrupted is not None:
        note = (f"sweep of {param}: {len(finished)} of {len(values)} runs finished, "
                f"written to {csv_path}")
        if isinstance(interrupted, interrupts.Interrupted):
            interrupted.note = note
            raise interrupted
        raise KeyboardInterrupt(note) from None
    return finished


def format_rows(param, rows):
    """The rows of a sweep as a plain-text table, one line per value."""
    lines = [f"{param:>14s} {'MA1 (m/s^2)':>12s} {'MZr (mm)':>12s} {'wall (s)':>9s}  status"]
    for row in rows:
        ok = row["status"] == "ok"
        ma1, mzr = (f"{row['MA1']:12.6g}", f"{row['MZr']:12.6g}") if ok else (f"{'-':>12s}",) * 2
        lines.append(f"{_text(row['value']):>14s} {ma1} {mzr} {row['wall_s']:9.2f}  "
                     f"{row['status']}{'' if ok else ': ' + row['error']}")
    return "\n".join(lines)
