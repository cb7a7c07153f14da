"""Co-simulation algorithms over a set of slaves (after OSP libcosim's
``algorithm``: an algorithm steps slaves it sees only through set/get,
do_step and state; observers are apart).

Call order: ``initialize()`` once, after every slave has left initialization
mode; then ``do_step(n)`` advances the system from t_n = n H to t_{n+1}.
Every ``do_step`` returns a :class:`StepReport`. ``advance(t, h, at)`` is
the same macro step from any time t over any step h (s), ``at`` naming its
end on the extrapolation's abscissa: ``do_step(n)`` is ``advance(n H, H,
n + 1)``; master/cosim/adaptive.py drives ``advance`` with a step of its
choosing.

Input semantics of this project's FMUs (README, "Step semantics"): an input
set before ``doStep(t, H)`` is the value at the end of the step, t + H. So
each algorithm sets, per input, its best estimate of the source output at
t_{n+1}: extrapolated (Jacobi), freshly computed (Gauss-Seidel, for slaves
already stepped), or iterated to a fixed point (iterative).
"""
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from vrcommon.errors import ParameterError, SimulationError
from vrcommon.finite import all_finite

#: extrapolation to t_{n+1} from y_n, y_{n-1}, y_{n-2} on a uniform step:
#: the Lagrange polynomial of that order through the newest points (what
#: :func:`lagrange_weights` gives for equally spaced abscissae)
EXTRAPOLATION_WEIGHTS = {0: (1.0,), 1: (2.0, -1.0), 2: (3.0, -3.0, 1.0)}


def lagrange_weights(abscissae, at):
    """Weights w_j of the Lagrange polynomial through the points x_j
    (``abscissae``, distinct, any unit) evaluated at ``at``:
    p(at) = sum_j w_j y_j, w_j = prod_{k != j} (at - x_k) / (x_j - x_k).

    On integer abscissae (step indices, or times counted in internal steps)
    equally spaced points give EXTRAPOLATION_WEIGHTS exactly.
    """
    weights = []
    for j, xj in enumerate(abscissae):
        w = 1.0
        for k, xk in enumerate(abscissae):
            if k != j:
                w *= (at - xk) / (xj - xk)
        weights.append(w)
    return weights


class OutputValues(Mapping):
    """{output: value} of one slave as read at the last communication point:
    the names and the array as read, looked up by name without a dict being
    built at every step (``names``, ``values`` for array access)."""

    __slots__ = ("names", "values", "_index")

    def __init__(self, names, values, index):
        self.names, self.values, self._index = names, values, index

    def __getitem__(self, name):
        return float(self.values[self._index[name]])

    def __iter__(self):
        return iter(self.names)

    def __len__(self):
        return len(self.names)


class ReadValues(dict):
    """{slave: OutputValues} of one communication point, with ``joined``:
    every slave's values joined in slave order, as ``layout`` ({slave:
    names read}) lists them, for an observer that gathers its columns with
    one index."""

    __slots__ = ("joined", "layout")


@dataclass(frozen=True)
class StepReport:
    converged: bool = True
    iterations: int = 1
    mismatch: float = 0.0          #: largest scaled input/output disagreement left


#: the report of every explicit (not iterated) step
EXPLICIT_STEP = StepReport()


class Extrapolator:
    """History of a vector of exchanged values at communication points, each
    with its abscissa (the communication time in any unit: a step index, a
    count of internal steps; integers keep uniform weights exact).

    ``predict(at)`` is the Lagrange polynomial through the newest
    ``order + 1`` points, on the points' own (not necessarily equally
    spaced) abscissae, evaluated at ``at``.
    """

    def __init__(self, order):
        if order not in EXTRAPOLATION_WEIGHTS:
            raise ParameterError(f"extrapolation order {order!r} is out of range: must be 0, 1 or 2")
        self.order = order
        self.history = []
        self.abscissae = []
        #: lagrange_weights by the points' distances to ``at`` (integer
        #: abscissae: the weights depend on those alone, exactly)
        self._weights = {}
        #: whether every abscissa in the history is an int
        self._integer = True

    def push(self, values, at):
        """Add the point ``values`` at abscissa ``at``; a float array is
        kept as it is (not copied): the caller hands over a new one and
        never writes to it again."""
        self.history = [np.asarray(values, dtype=float)] + self.history[:self.order]
        self.abscissae = [at] + self.abscissae[:self.order]
        # once false it stays so until set_state: the weights are then
        # computed afresh, the same numbers the cache would give
        self._integer = self._integer and type(at) is int

    def predict(self, at):
        """Estimate at abscissa ``at`` (a new array, the caller's to write
        to); lower order while the history is short."""
        history = self.history
        order = self.order if len(history) > self.order else len(history) - 1
        if order == 0:
            return history[0].copy()
        abscissae = self.abscissae[:order + 1]
        if self._integer and type(at) is int:
            key = tuple([at - x for x in abscissae])
            weights = self._weights.get(key)
            if weights is None:
                weights = self._weights[key] = lagrange_weights(abscissae, at)
        else:
            weights = lagrange_weights(abscissae, at)
        estimate = weights[0] * history[0]
        estimate += weights[1] * history[1]
        constant = history[0] == history[1]
        if order == 2:
            estimate += weights[2] * history[2]
            constant &= history[1] == history[2]
        # a value the same at every point (a track, a speed) is its own
        # prediction: the weights of unequal steps sum to 1 only to round-off,
        # and a track that moves by an ulp makes the pavement recompute its
        # sines and the tail its keys at every sub-step
        np.copyto(estimate, history[0], where=constant)
        return estimate

    def get_state(self):
        return [h.copy() for h in self.history], list(self.abscissae)

    def set_state(self, state):
        history, abscissae = state
        self.history = [h.copy() for h in history]
        self.abscissae = list(abscissae)
        self._integer = all([type(x) is int for x in self.abscissae])


class Algorithm:
    """Shared plumbing: connections grouped by source and target slave.

    Parameters
    ----------
    slaves : dict name -> slave
    connections : iterable of master.coupling.Connection
    step : float, communication step H (s)
    extrapolation : 0, 1 or 2

    Extrapolation of order p needs p + 1 points of history; the start has
    one. The first p macro steps are therefore strongly coupled (iterated
    with rollback, as :class:`IterativeAlgorithm`), so that the history is
    exact and the order holds from the first step (a zero-order first step
    leaves an O(H) error in direct-feedthrough outputs, such as the tire
    force, that a max-error norm keeps).

    A step works on the *joined* vector: every slave's exchanged outputs
    in slave order (``joined``), the extrapolation's unit; each target's
    inputs are one index into it (``input_index``). What a step publishes,
    ``latest`` (a ReadValues), ``exchanged`` and ``applied``, are new dicts
    of new arrays at every step, never written to afterwards: a
    communication point (master.cosim.adaptive.Point) and a saved state
    hold them as they are.
    """

    name = "base"

    #: the start-up steps are iterated to this tolerance (see the class doc)
    startup_tolerance = 1e-12
    startup_max_iterations = 50

    def __init__(self, slaves, connections, step, extrapolation=0, floor=1e-12, observed=None):
        if not step > 0:
            raise ParameterError(f"parameter step={step!r} is out of range: must be > 0 s")
        self.slaves = dict(slaves)
        self.connections = tuple(connections)
        self.step = float(step)
        self.extrapolation = extrapolation
        self.outputs_of = {name: [] for name in self.slaves}     # source -> output names
        self.inputs_of = {name: [] for name in self.slaves}      # target -> connections
        for c in self.connections:
            for side in (c.source, c.target):
                if side not in self.slaves:
                    raise ParameterError(f"connection {c} names an unknown slave {side!r}")
            if c.output not in self.outputs_of[c.source]:
                self.outputs_of[c.source].append(c.output)
            self.inputs_of[c.target].append(c)
        #: {slave: its part (a slice) of the joined vector}
        self._parts, start = {}, 0
        for name in self.slaves:
            self._parts[name] = slice(start, start + len(self.outputs_of[name]))
            start += len(self.outputs_of[name])
        #: "slave.output" of each place of the joined vector
        self._joined_names = tuple(f"{name}.{o}" for name, outs in self.outputs_of.items()
                                   for o in outs)
        # a target's inputs are set in one call, grouped by source: their
        # names, and their places in the joined vector
        self.input_names = {}
        self.input_index = {}
        for target, conns in self.inputs_of.items():
            sources = list(dict.fromkeys(c.source for c in conns))
            grouped = [c for source in sources for c in conns if c.source == source]
            self.input_names[target] = tuple(c.input for c in grouped)
            self.input_index[target] = np.array(
                [self._parts[c.source].start + self.outputs_of[c.source].index(c.output)
                 for c in grouped], dtype=np.intp)
        #: (name, slave, input names, input index) of each slave with inputs
        self._targets = tuple((name, self.slaves[name], self.input_names[name], index)
                              for name, index in self.input_index.items() if len(index))
        #: {slave: its entry of _targets, or none}, for one slave at a time
        self._target_of = {name: tuple(t for t in self._targets if t[0] == name)
                           for name in self.slaves}
        # what is read after each step: the exchanged outputs, then what an
        # observer asked for (one get call per slave and step)
        self.read_of = {name: tuple(outs) for name, outs in self.outputs_of.items()}
        for name, outs in (observed or {}).items():
            self.read_of[name] += tuple(o for o in outs if o not in self.read_of[name])
        #: {slave: (slave, names read, {name: place}, exchanged count)}
        self._reading = {name: (self.slaves[name], outs, {o: i for i, o in enumerate(outs)},
                                len(self.outputs_of[name]))
                         for name, outs in self.read_of.items()}
        #: the joined vector's places in the joined read (ReadValues.joined)
        self._exchanged_in_read, start = [], 0
        for name, outs in self.read_of.items():
            self._exchanged_in_read += range(start, start + len(self.outputs_of[name]))
            start += len(outs)
        self._exchanged_in_read = np.array(self._exchanged_in_read, dtype=np.intp)
        #: one history of the joined vector: one extrapolation a step for all
        self.extrapolator = Extrapolator(extrapolation)
        #: {slave: OutputValues} of everything read at the last step
        self.latest = {}
        #: {slave: array of the exchanged outputs (outputs_of order)} at the last step
        self.exchanged = {}
        #: {slave: array of the inputs (input_names order)} last set on it
        self.applied = {}
        self.floor = floor
        self.scale = {name: np.full(len(outs), floor) for name, outs in self.outputs_of.items()}

    def time(self, n):
        return n * self.step

    def _read(self, name):
        """Read slave ``name``: (OutputValues of all it read, its exchanged
        outputs)."""
        slave, names, index, count = self._reading[name]
        values = np.asarray(slave.get_outputs(names), dtype=float)
        if not all_finite(values):
            bad = names[int(np.flatnonzero(~np.isfinite(values))[0])]
            raise SimulationError(f"{name}: output {bad} is not finite", None)
        return OutputValues(names, values, index), values[:count]

    def _read_all(self):
        """Read every slave and publish it (_published); returns the joined
        vector read (a new array)."""
        latest, exchanged = ReadValues(), {}
        for name in self.slaves:
            latest[name], exchanged[name] = self._read(name)
        return self._published(latest, exchanged)[self._exchanged_in_read]

    def _published(self, latest, exchanged):
        """Make ``latest`` (a ReadValues of every slave's OutputValues) and
        ``exchanged`` the last step's (class docstring); returns the joined
        read."""
        latest.joined = np.concatenate([latest[name].values for name in self.slaves])
        latest.layout = self.read_of
        self.latest, self.exchanged = latest, exchanged
        return latest.joined

    def _apply(self, joined, applied, targets):
        """Set the inputs of ``targets`` (entries of ``_targets``) from the
        joined vector ``joined``, each noted in ``applied`` (a new array)."""
        for name, slave, names, index in targets:
            inputs = applied[name] = joined[index]
            slave.set_inputs(names, inputs)

    @property
    def history_length(self):
        """Communication points in the extrapolation's history."""
        return len(self.extrapolator.history)

    def joined(self, values):
        """The joined vector of {slave: exchanged array} (class docstring)."""
        return np.concatenate([values[name] for name in self.slaves])

    def gathered(self, target, source_values):
        """The inputs of ``target`` (input_names order; empty when it has
        none) from {source: exchanged array}."""
        return self.joined(source_values)[self.input_index[target]]

    def initialize(self):
        joined = self._read_all()
        self.extrapolator.push(joined, 0)
        # the start is consistent: each input holds the output it is connected to
        self.applied = {name: joined[index] for name, _, _, index in self._targets}
        self._update_scale()

    def _update_scale(self):
        for name, values in self.exchanged.items():
            np.maximum(self.scale[name], np.abs(values), out=self.scale[name])

    def _finish(self, at, joined, coupled=False):
        """End a step at abscissa ``at`` with the joined vector read,
        ``joined`` (a new array, kept by the history)."""
        if coupled:
            # the scales only serve the convergence test of coupled steps
            self._update_scale()
        self.extrapolator.push(joined, at)

    def do_step(self, n):
        """Advance from t_n to t_{n+1}; returns a StepReport."""
        return self.advance(self.time(n), self.step, n + 1)

    def advance(self, t, h, at):
        """One macro step from t over h (s), its end at abscissa ``at`` of the
        extrapolation (module docstring); returns a StepReport. While the
        history is shorter than the extrapolation needs, the step is coupled
        (class docstring)."""
        if self.history_length <= self.extrapolation:
            return self._coupled_step(t, h, at, self.startup_tolerance,
                                      self.startup_max_iterations)
        return self._explicit_step(t, h, at)

    def get_state(self):
        """The master's own state (extrapolation history, last values read and
        set, scales): with the slaves' states, what a rollback restores.
        ``latest``, ``exchanged`` and ``applied`` are held as they are
        (never written to, class docstring)."""
        return (self.extrapolator.get_state(), self.latest, self.exchanged, self.applied,
                {name: s.copy() for name, s in self.scale.items()})

    def set_state(self, state):
        extrapolator, self.latest, self.exchanged, self.applied, scale = state
        self.extrapolator.set_state(extrapolator)
        self.scale = {name: s.copy() for name, s in scale.items()}

    def _explicit_step(self, t, h, at):
        raise NotImplementedError

    def _coupled_step(self, t, h, at, tolerance, max_iterations):
        """Repeat the step, rolling every slave back with its state, until
        every exchanged value agrees with its input: |y - u| <= tolerance * s,
        s the largest |y| of that value so far (floored); else SimulationError
        naming the time, the iteration count and the worst variable."""
        states = {name: slave.get_state() for name, slave in self.slaves.items()}
        try:
            guess = self.extrapolator.predict(at)
            for iteration in range(1, max_iterations + 1):
                self.applied = applied = {}
                self._apply(guess, applied, self._targets)
                for slave in self.slaves.values():
                    slave.do_step(t, h)
                joined = self._read_all()
                worst, where = 0.0, None
                if len(joined):
                    err = np.abs(joined - guess) / np.maximum(self.joined(self.scale),
                                                              np.abs(joined))
                    i = int(np.argmax(err))
                    worst, where = float(err[i]), self._joined_names[i]
                if worst <= tolerance:
                    self._finish(at, joined, coupled=True)
                    return StepReport(True, iteration, worst)
                guess = joined
                if iteration < max_iterations:
                    for name, slave in self.slaves.items():
                        slave.set_state(states[name])
            raise SimulationError(
                f"iterative coupling did not converge at t = {t:.6g} s after "
                f"{max_iterations} iterations: largest relative mismatch {worst:.3g} in "
                f"{where} (tolerance {tolerance:g})", t)
        finally:
            for name, slave in self.slaves.items():
                slave.free_state(states[name])


class JacobiAlgorithm(Algorithm):
    """Every slave gets extrapolated inputs and all step in parallel."""

    name = "jacobi"

    def _explicit_step(self, t, h, at):
        self.applied = applied = {}
        self._apply(self.extrapolator.predict(at), applied, self._targets)
        for slave in self.slaves.values():
            slave.do_step(t, h)
        self._finish(at, self._read_all())
        return EXPLICIT_STEP


class GaussSeidelAlgorithm(Algorithm):
    """Slaves step one after the other; a slave stepped later in the macro
    step gets the new outputs of those stepped before it."""

    name = "gauss-seidel"

    def __init__(self, slaves, connections, step, extrapolation=0, order=None, observed=None):
        super().__init__(slaves, connections, step, extrapolation, observed=observed)
        self.order = list(order) if order is not None else list(self.slaves)
        if sorted(self.order) != sorted(self.slaves):
            raise ParameterError(f"Gauss-Seidel order {self.order} must name each slave once "
                                 f"({', '.join(self.slaves)})")

    def _explicit_step(self, t, h, at):
        # the prediction (a new array), each slave's part overwritten with
        # what it read once stepped: at the end, the joined vector read
        values, latest, exchanged, applied = self.extrapolator.predict(at), ReadValues(), {}, {}
        for name in self.order:
            self._apply(values, applied, self._target_of[name])
            self.slaves[name].do_step(t, h)
            latest[name], exchanged[name] = self._read(name)
            values[self._parts[name]] = exchanged[name]
        self._published(latest, exchanged)
        self.applied = applied
        self._finish(at, values)
        return EXPLICIT_STEP


class IterativeAlgorithm(Algorithm):
    """Strong coupling: every step is iterated with rollback (see
    Algorithm._coupled_step) until the exchanged values agree to
    ``tolerance``; ``extrapolation`` only sets the first guess."""

    name = "iterative"

    def __init__(self, slaves, connections, step, extrapolation=1, tolerance=1e-10,
                 max_iterations=20, observed=None):
        super().__init__(slaves, connections, step, extrapolation, observed=observed)
        if not tolerance > 0:
            raise ParameterError(f"parameter tolerance={tolerance!r}: must be > 0")
        if int(max_iterations) < 1:
            raise ParameterError(f"parameter max_iterations={max_iterations!r}: must be >= 1")
        self.tolerance = float(tolerance)
        self.max_iterations = int(max_iterations)

    def advance(self, t, h, at):
        return self._coupled_step(t, h, at, self.tolerance, self.max_iterations)


ALGORITHMS = {cls.name: cls for cls in (JacobiAlgorithm, GaussSeidelAlgorithm, IterativeAlgorithm)}


def make_algorithm(name, slaves, connections, step, extrapolation=None, **options):
    """Construct an algorithm by name ('jacobi', 'gauss-seidel', 'iterative')."""
    if name not in ALGORITHMS:
        raise ParameterError(f"unknown algorithm {name!r} (known: {', '.join(ALGORITHMS)})")
    kwargs = dict(options)
    if extrapolation is not None:
        kwargs["extrapolation"] = extrapolation
    return ALGORITHMS[name](slaves, connections, step, **kwargs)
