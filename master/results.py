"""Result records: one structured array with a ``time`` column, the paper's
two responses, and CSV output. Shared by the reference solver and the
co-simulation observer, so both write the same columns.
"""
import contextlib
import dataclasses
import fcntl
import os
import time as _time
from pathlib import Path

import numpy as np

from vrcommon.errors import ConfigError, SimulationError
from . import interrupts

TIRES = range(1, 5)
#: a vehicle's own columns (its coordinates and body acceleration), in order
VEHICLE_COLUMNS = ["zb", "theta", "phi"] + [f"zt{i}" for i in TIRES] + ["ab"]


def vehicle_columns(vehicle=None):
    """Vehicle ``vehicle``'s columns (1-based): zb_2, ..., ab_2; without an
    index (one vehicle) the names alone: zb, ..., ab."""
    return [name if vehicle is None else f"{name}_{vehicle}" for name in VEHICLE_COLUMNS]


def result_columns(vehicles=1):
    """The recorded columns of a run with ``vehicles`` vehicles, in order: time,
    each vehicle's columns (with its index when there are several), then
    per tire of the pavement (4 per vehicle, numbered as Pavement.fmu's
    ports: tire 4 (k - 1) + i is tire i of vehicle k) Ft, w, zc and the
    strains."""
    tires = range(1, 4 * vehicles + 1)
    own = (vehicle_columns() if vehicles == 1
           else [c for k in range(1, vehicles + 1) for c in vehicle_columns(k)])
    return (["time"] + own + [f"Ft{i}" for i in tires] + [f"w{i}" for i in tires]
            + [f"zc{i}" for i in tires] + [f"epsx{i}" for i in tires]
            + [f"epsy{i}" for i in tires] + [f"eps{i}" for i in tires])


#: recorded columns of one vehicle, in order; units in COLUMN_UNITS
COLUMNS = result_columns()
#: the strain columns (microstrain, tension positive) at depth strain_depth under
#: the tires: longitudinal epsx, transverse epsy and eps = the larger of the two
STRAIN_COLUMNS = tuple(c for c in COLUMNS if c.startswith("eps"))
COLUMN_UNITS = dict(time="s", zb="m", theta="rad", phi="rad", ab="m/s2",
                    **{f"zt{i}": "m" for i in TIRES}, **{f"Ft{i}": "N" for i in TIRES},
                    **{f"w{i}": "m" for i in TIRES}, **{f"zc{i}": "m" for i in TIRES},
                    **{c: "1e-6" for c in STRAIN_COLUMNS})
DTYPE = np.dtype([(name, float) for name in COLUMNS])


def result_dtype(vehicles=1):
    """The structured dtype of :func:`result_columns`."""
    return DTYPE if vehicles == 1 else np.dtype([(n, float) for n in result_columns(vehicles)])


class Recorder:
    """Preallocated rows of COLUMNS; ``rows()`` returns what is filled so far.

    ``sink`` (a :class:`CsvStream`, optional) gets the rows in blocks as they
    are recorded: once ``sink.due()`` says so, and at every ``drain()``.
    ``progress`` (a master.progress.RunProgress, optional) is told the time
    of every row.
    """

    def __init__(self, capacity, sink=None, progress=None, vehicles=1):
        self.data = np.zeros(capacity, dtype=result_dtype(vehicles))
        self.progress = progress
        #: the same memory as a (capacity, columns) float table
        self._table = self.data.view(float).reshape(capacity, len(self.data.dtype.names))
        # its time column and the columns after it: a row is two assignments
        # without a row view made each time (append_at)
        self._times, self._after_time = self._table[:, 0], self._table[:, 1:]
        self.count = 0
        self.sink = sink
        self._drained = 0

    def append(self, **values):
        row = self.data[self.count]
        for name, value in values.items():
            row[name] = value
        self.count += 1

    def append_row(self, row):
        """Append a full row given as a float sequence in COLUMNS order."""
        self._table[self.count] = row
        self._appended(row[0])

    def append_at(self, t, values):
        """Append the row of time ``t`` (s) and ``values``, the columns after
        time (a float array in COLUMNS order)."""
        self._times[self.count] = t
        self._after_time[self.count] = values
        self._appended(t)

    def _appended(self, t):
        self.count += 1
        if self.progress is not None:
            self.progress.update(t)
        if self.sink is not None and self.sink.due(self.count - self._drained):
            self.drain()

    def drain(self):
        """Hand the rows recorded since the last drain to the sink."""
        if self.sink is not None and self.count > self._drained:
            self.sink.write(self._table[self._drained:self.count])
            self._drained = self.count

    def rows(self):
        return self.data[:self.count]


@contextlib.contextmanager
def recorded_run(recorder, progress=None):
    """The frame of a run loop (reference solver and co-simulation) that
    records into ``recorder`` (a Recorder, or anything with rows() and
    drain()) and shows ``progress`` (closed on the way out, before any
    outcome is printed): signals wait for the loop's interrupts.check(); numpy's
    overflow warnings are silenced, since the run's own finiteness check
    reports a diverging state once, naming it; a SimulationError or
    Interrupted leaves with ``.rows``, the rows recorded so far; and every
    recorded row reaches the recorder's sink on the way out."""
    with interrupts.deferred(), np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        try:
            yield
        except (SimulationError, interrupts.Interrupted) as exc:
            exc.rows = recorder.rows()
            raise
        finally:
            if progress is not None:
                progress.close()
            recorder.drain()


def load_coefficients(result, static_wheel_load, static_loads=False, run_in=0.0):
    """The tire forces' dynamic load coefficients over the window t >= run_in (s).

    DLC_i = standard deviation of tire i's dynamic force / its static wheel
    load (Cebon, Handbook of Vehicle-Road Interaction); ``static_wheel_load``
    (N, shape (4,)) is the vehicle's (vehicle_fmu.Vehicle.static_wheel_load),
    ``static_loads`` whether the recorded Ft include it. Returns a dict:
    DLC1..DLC4 (1) and peak_dynamic_load_N, the largest |dynamic force| of
    any tire (N).
    """
    window = result[result["time"] >= run_in - 1e-12]
    if window.size == 0:
        raise ValueError("no recorded rows in the measurement window")
    dynamic = np.column_stack([window[f"Ft{i}"] for i in TIRES])
    if static_loads:
        dynamic = dynamic - np.asarray(static_wheel_load, dtype=float)
    coefficients = dynamic.std(axis=0) / np.asarray(static_wheel_load, dtype=float)
    return dict(**{f"DLC{i}": float(c) for i, c in zip(TIRES, coefficients)},
                peak_dynamic_load_N=float(np.max(np.abs(dynamic))))


def fatigue_summary(damage=None, line_peak=0.0, damage_x=None):
    """The line's fatigue result: damage_per_pass (1), the largest Miner
    damage of a pass over the output points (``damage``; None without a
    line), passes_to_failure (its inverse; None for no damage), damage_x_m
    (``damage_x``, m, where it is; None when not known), line_max_strain_ue
    (``line_peak`` (m/m), the largest tensile strain on the line, in
    microstrain)."""
    if damage is None:
        return dict(damage_per_pass=None, passes_to_failure=None, damage_x_m=None,
                    line_max_strain_ue=None)
    damage = float(damage)
    return dict(damage_per_pass=damage, passes_to_failure=1.0 / damage if damage > 0 else None,
                damage_x_m=None if damage_x is None else float(damage_x),
                line_max_strain_ue=float(line_peak) * 1e6)


def run_summary(result, config, static_wheel_load, fatigue=None):
    """MA1, MZr (responses), the load coefficients and max_strain_ue (the
    largest tensile strain under the tires, microstrain, or on the line of
    output points if larger there) of a run's rows, over the configured
    measurement window, and ``fatigue`` (a :func:`fatigue_summary`): the
    summary both solvers start from."""
    sim = config.simulation
    window = result[result["time"] >= sim.run_in - 1e-12]
    tires = (max(float(np.max(window[f"eps{i}"])) for i in TIRES)
             if window.size and config.pavement.strain else None)
    fatigue = dict(fatigue or fatigue_summary())
    line = fatigue.get("line_max_strain_ue")
    return dict(responses(result, sim.run_in),
                **load_coefficients(result, static_wheel_load, config.vehicle.static_loads,
                                    sim.run_in),
                max_strain_ue=tires if line is None or tires is None else max(tires, line),
                tire_max_strain_ue=tires, **fatigue)


def vehicle_rows(result, vehicle):
    """Vehicle ``vehicle``'s (1-based) part of a convoy's rows, as the rows
    of a run with that vehicle alone (COLUMNS: its columns without the
    index, its tires numbered 1..4)."""
    out = np.zeros(len(result), dtype=DTYPE)
    out["time"] = result["time"]
    for name, column in zip(vehicle_columns(), vehicle_columns(vehicle)):
        out[name] = result[column]
    first = 4 * (vehicle - 1)
    for name in ("Ft", "w", "zc", "epsx", "epsy", "eps"):
        for i in TIRES:
            out[f"{name}{i}"] = result[f"{name}{first + i}"]
    return out


def convoy_summary(result, config, static_wheel_loads, fatigue=None):
    """:func:`run_summary` of a run's rows for one vehicle or several: for
    several, MA1 (m/s^2) the largest over the vehicles, MZr (mm) over every
    tire, peak_dynamic_load_N over every tire, DLC1..DLC4N per tire of the
    pavement, and ``vehicles``, each vehicle's own run_summary (its MA1, MZr
    under its tires, DLC1..DLC4). ``static_wheel_loads``: each vehicle's
    (N, shape (4,))."""
    vehicles = config.vehicles
    if len(vehicles) == 1:
        return run_summary(result, config, static_wheel_loads[0], fatigue)
    each = []
    for k, (vehicle, load) in enumerate(zip(vehicles, static_wheel_loads), 1):
        alone = dataclasses.replace(config, vehicle=vehicle, convoy=())
        each.append(run_summary(vehicle_rows(result, k), alone, load, fatigue))
    summary = dict(each[0])
    summary.update(MA1=max(e["MA1"] for e in each), MZr=max(e["MZr"] for e in each),
                   peak_dynamic_load_N=max(e["peak_dynamic_load_N"] for e in each))
    for k, e in enumerate(each):
        summary.update({f"DLC{4 * k + i}": e[f"DLC{i}"] for i in TIRES})
    summary["vehicles"] = each
    return summary


def responses(result, run_in=0.0):
    """The paper's responses over the window t >= run_in (s).

    MA1 (m/s^2): max |ab|, the body's vertical acceleration at its centre of
    mass. MZr (mm): max |w_i| over the four tires, the pavement deflection
    under the wheels. Returns a dict.
    """
    window = result[result["time"] >= run_in - 1e-12]
    if window.size == 0:
        raise ValueError("no recorded rows in the measurement window")
    w = np.column_stack([window[f"w{i}"] for i in TIRES])
    return dict(MA1=float(np.max(np.abs(window["ab"]))), MZr=float(np.max(np.abs(w)) * 1e3))


class CsvStream:
    """CSV of COLUMNS written block by block while a run goes on.

    The rows go to ``<path>.partial`` in the same folder, which ``close()``
    renames to ``path``: a reader never finds a half-written file under the
    final name, and a run that stops early still leaves every row it
    handed over (whole rows only, "%.17g" so they read back bitwise equal).
    A ``path`` that exists and is not a regular file (/dev/null, a pipe) is
    written directly, since renaming onto it would replace the device.

    Opening checks the path (ConfigError naming it: the run has not started
    yet). A failed write later (disk full) does not stop the run: it is kept
    in ``error`` for the caller to report beside the run's own outcome, and
    nothing more is written.
    """

    #: hand rows to the file at least this often (s of wall time) ...
    FLUSH_INTERVAL = 0.1
    #: ... or once this many are waiting, whichever comes first
    FLUSH_ROWS = 4096

    def __init__(self, path, columns=COLUMNS):
        self.path = Path(path)
        self.rows = 0
        self.last_time = None
        self.error = None
        self._check_path()
        self._direct = self.path.exists() and not self.path.is_file()
        self.partial = self.path if self._direct else self.path.with_name(
            self.path.name + ".partial")
        try:
            if self._direct:
                self._file = open(self.partial, "w")
            else:
                self._file = self._create_partial()
        except OSError as exc:
            raise ConfigError(f"--out {self.path}: cannot create {self.partial}: "
                              f"{exc.strerror or exc}") from None
        self._last_flush = _time.monotonic()
        self._write(lambda: self._file.write(",".join(columns) + "\n"))

    def _create_partial(self):
        """Open ``<path>.partial`` and lock it; if another run holds that lock
        (two runs given one --out), use ``<path>.<pid>.partial``, so the two
        never write into one file (the last to finish owns ``path``). A
        partial file left by a killed run holds no lock and is taken over."""
        fd = os.open(self.partial, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            self.partial = self.path.with_name(f"{self.path.name}.{os.getpid()}.partial")
            fd = os.open(self.partial, os.O_RDWR | os.O_CREAT, 0o666)
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        os.ftruncate(fd, 0)
        return os.fdopen(fd, "w")

    def _check_path(self):
        folder = self.path.parent
        if not folder.is_dir():
            raise ConfigError(f"--out {self.path}: the folder {folder} does not exist")
        if self.path.is_dir():
            raise ConfigError(f"--out {self.path} is a directory")
        if self.path.is_file() and not os.access(self.path, os.W_OK):
            raise ConfigError(f"--out {self.path} is read-only")

    def _write(self, action):
        if self.error is not None:
            return False
        try:
            action()
            self._file.flush()
        except OSError as exc:
            self.error = exc
            return False
        return True

    def due(self, waiting):
        """Whether ``waiting`` rows should be written now."""
        return (waiting >= self.FLUSH_ROWS
                or _time.monotonic() - self._last_flush >= self.FLUSH_INTERVAL)

    def write(self, table):
        """Append rows given as a 2-D float table in COLUMNS order."""
        self._last_flush = _time.monotonic()
        if len(table) and not self._file.closed and self._write(lambda: np.savetxt(self._file, table, delimiter=",",
                                                         fmt="%.17g")):
            self.rows += len(table)
            self.last_time = float(table[-1, 0])

    def close(self):
        """Close the file and give it its final name; returns that name, or
        None when the rows could not be written (``error``). Closing again
        returns the same."""
        if self._file.closed:
            return self._final
        try:
            self._file.close()
        except OSError as exc:
            self.error = self.error or exc
        self._final = self.path
        if self.error is not None:
            self._final = None
            if not self._direct:
                # a file cut short by a full disk may end in half a row: not
                # a CSV to leave behind, and removing it frees the disk
                self.partial.unlink(missing_ok=True)
        elif not self._direct:
            try:
                os.replace(self.partial, self.path)
            except OSError as exc:
                self.error, self._final = exc, self.partial
        return self._final

    def discard(self):
        """Close and remove the file (nothing to keep)."""
        try:
            self._file.close()
        except OSError:
            pass
        if not self._direct:
            self.partial.unlink(missing_ok=True)

    def describe_error(self):
        """The write failure in words, e.g. "/dev/full: No space left on device"."""
        return f"{self.path}: {self.error.strerror or self.error}"


def write_csv(path, result):
    """Write the structured array as CSV with a header of column names."""
    stream = CsvStream(path, result.dtype.names)
    stream.write(result.view((float, len(result.dtype.names))).reshape(
        len(result), len(result.dtype.names)))
    stream.close()
    if stream.error is not None:
        raise stream.error


def read_csv(path):
    """Read a CSV written by write_csv back into a structured array."""
    # a file of one row would come back as a 0-d array otherwise
    return np.atleast_1d(np.genfromtxt(path, delimiter=",", names=True, dtype=float))
