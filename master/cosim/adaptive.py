"""Error-controlled co-simulation: the communication step H chosen at every
macro step from a local error estimate (docs/COSIM.md).

:class:`AdaptiveAlgorithm` drives a fixed-step algorithm of
master/cosim/algorithms.py (Jacobi, Gauss-Seidel or iterative, any
extrapolation order) through its ``advance(t, h, at)``, with H an integer
multiple m of the FMUs' internal step (the tick, config.simulation.dt) and
times counted in ticks (t = k * tick, never t += H). Two estimators:

``richardson``
    step doubling: from the state at t, one step of 2H, then (the slaves
    and the master rolled back with their exact states) two steps of H.
    The scheme's error in an exchanged output at the end of a step goes as
    H^q, q = p + 1 for extrapolation order p (the extrapolated input's
    error; the iterative scheme's, q = 2, is the inputs' linear
    interpolation inside the FMUs), so the error of the two H steps is
    |y_2H - y_H,H| / (2^q - 1), scaled by the largest |y| of that signal so
    far, the largest over the estimated signals. The two H steps are kept;
    a rejected pair is rolled back and retried with a smaller H. Cost: two
    macro steps' work per step of H.
``energy``
    the power-bond energy residual (ECCO, Sadjina et al. 2017; see
    master/cosim/energy.py): the indicator of EnergyLedger, the mean power
    mismatch over the step relative to the bond's power scale, which goes
    as H^q too. No rollback, no extra step: the step is always accepted and
    the estimate only sets the next H.
``defect``
    the input defect (:class:`InputDefect`): after a step to t_n+1 each
    input the master set for that instant (extrapolated, u_pred(t_n+1)) is
    compared with the source output it stands for, read at t_n+1:
    |y - u_pred| / s, s the largest |y| of that signal so far, the largest
    over the inputs. It is the extrapolation's error at the step's end, the
    local coupling error of that input, and goes as H^(p+1). No extra step;
    a step above TOL is rolled back and retried with a smaller H: the
    states are saved before every ``checkpoint``-th step (a checkpoint), and
    a rollback restores the last one and takes again the steps accepted
    since (the same numbers to the bit, the slaves' states being exact), so
    the states a run saves are a ``checkpoint``-th of its steps at the cost
    of those steps taken twice at a rejection. With ``rollback=False`` the
    estimate only sets the next H (``rollback="growing"``: the state is
    saved, and a step can be retried, only before a step longer than the
    last one accepted). The
    base's first p steps are iterated (its start-up): their defect is the
    iteration's residual, so they are taken at the H they come with and do
    not set the next one.
    ``weighting="force"``: a vehicle's surface inputs zc (m) and vzc (m/s)
    of one tire count as the tire force they make, |kt dzc + ct dvzc| (N)
    over the largest |Ft| of that tire so far, the error the vehicle feels
    (:class:`InputDefect`); ``"input"`` weighs every input by its own
    scale. A run of the vehicle-road system (run_cosim) uses "force"
    unless told otherwise (RUN_WEIGHTING); AdaptiveAlgorithm itself
    defaults to "input".

The controller (:class:`PIController`) is the PI step-size controller of
Gustafsson (1988) in the form of Hairer & Wanner II, section IV.2: with
r_n = err_n / TOL, H_{n+1} = H_n * clip(s * r_n^-(kI + kP) * r_{n-1}^kP,
shrink, grow), kI = 0.3 / q, kP = 0.4 / q, safety s = 0.9; after a
rejection H = H * clip(s * r^(-1/q), shrink, s) and the next step does not
grow. The wanted H is kept as a real number; the step taken is
floor(H / tick) ticks within [step_min, step_max] (the last step may be
shorter, to end on the stop time). At step_min a step above the tolerance
is accepted and counted (``violations``).

Call order as the fixed-step algorithms: ``initialize()`` once, then
``do_step()`` until ``finished``; each returns an :class:`AdaptiveReport`
whose ``points`` are the accepted communication points, for the observers.
:class:`FixedSteps` gives a fixed-step algorithm the same interface.
"""
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from vrcommon.errors import ParameterError
from .energy import BondPowers, EnergyLedger

ESTIMATORS = ("richardson", "energy", "defect")

#: default bounds of H, in internal steps
DEFAULT_MIN_TICKS = 1
DEFAULT_MAX_TICKS = 16
#: the defect estimator's rollback saves the states before every this many
#: steps (AdaptiveAlgorithm ``checkpoint``): a state of the baseline's
#: Pavement.fmu is its 1 MB of modal arrays, some 0.1 ms a save
CHECKPOINT_STEPS = 4


class Point(NamedTuple):
    """One accepted communication point: time (s), what was read
    ({slave: OutputValues}), the exchanged outputs and the inputs set on
    each slave for the step that ended there ({slave: array}). A named
    tuple: one is made per macro step, at a fraction of a frozen
    dataclass's cost."""
    time: float
    latest: dict
    exchanged: dict
    applied: dict


class AdaptiveReport(NamedTuple):
    points: tuple
    rejected: int = 0
    estimate: float | None = None     #: normalized error estimate of the accepted step
    iterations: int = 1


@dataclass(frozen=True)
class PIController:
    """PI step-size controller (module docstring); ``order`` is q, the power
    of H the error estimate goes with."""
    order: float
    safety: float = 0.9
    grow: float = 2.0
    shrink: float = 0.2

    #: r below this counts as this (an exact step: grow at the cap)
    TINY = 1e-10

    def accepted(self, h, r, r_previous=None):
        """The next H (s) after an accepted step of h (s) with r = err / TOL."""
        k_i, k_p = 0.3 / self.order, 0.4 / self.order
        r = max(r, self.TINY)
        r_previous = r if r_previous is None else max(r_previous, self.TINY)
        factor = self.safety * r ** -(k_i + k_p) * r_previous ** k_p
        return h * min(self.grow, max(self.shrink, factor))

    def rejected(self, h, r):
        """The H (s) to retry a rejected step of h (s) with, r = err / TOL > 1."""
        return h * min(self.safety, max(self.shrink, self.safety * r ** (-1.0 / self.order)))


#: how the input defect weighs the inputs (InputDefect)
WEIGHTINGS = ("input", "force")
#: the defect estimator's weighting in a run of the vehicle-road system
#: (master.cosim.run.run_cosim) when none is asked for: within a factor 3 of
#: the largest true error at every tolerance measured (docs/COSIM.md
#: section 5). AdaptiveAlgorithm's own default stays "input": it knows no tires.
RUN_WEIGHTING = "force"


def check_weighting(weighting):
    """ParameterError unless ``weighting`` is one of WEIGHTINGS."""
    if weighting not in WEIGHTINGS:
        raise ParameterError(f"unknown defect weighting {weighting!r} (known: "
                             f"{', '.join(WEIGHTINGS)})")


def run_weighting(estimator, weighting=None):
    """The defect weighting of a run with ``estimator``: ``weighting`` when
    given, else RUN_WEIGHTING for the defect estimator and "input" (no
    weighting: not theirs) for the others."""
    if weighting is not None:
        return weighting
    return RUN_WEIGHTING if estimator == "defect" else "input"


@dataclass(frozen=True)
class TireWeight:
    """One tire of a vehicle slave as the force-weighted defect sees it:
    its surface inputs ``zc`` (m) and ``vzc`` (m/s), its tire force output
    ``force`` (N), the linear tire stiffness ``kt`` (N/m) and damping ``ct``
    (N s/m)."""
    zc: str
    vzc: str
    force: str
    kt: float
    ct: float


def tire_weights(vehicles, tires=(1, 2, 3, 4)):
    """{slave: (TireWeight, ...)} of the vehicle slaves of ``vehicles``
    ({slave: VehicleParams}): the inputs zc<i>, vzc<i>, the output Ft<i> and
    the parameters kt<i> (N/m), ct<i> (N s/m) of each tire i."""
    return {name: tuple(TireWeight(f"zc{i}", f"vzc{i}", f"Ft{i}", float(getattr(p, f"kt{i}")),
                                   float(getattr(p, f"ct{i}"))) for i in tires)
            for name, p in vehicles.items()}


class InputDefect:
    """The input defect of an explicit macro step (module docstring): per
    target slave, what the master set on it for the step's end against the
    source outputs read there.

    ``error(base)`` is max_i |y_i - u_i| / s_i over every input i of every
    slave, y_i the source output (what was read, at ``base.input_index``), u_i
    the value set (``base.applied``), s_i the largest |y_i| so far (at
    least ``floor``, in the signal's unit); the scales grow only through
    ``accept``, so a rejected step leaves them as they were.

    ``weighting="force"`` (with ``tires``, {slave: (TireWeight, ...)}, see
    :func:`tire_weights`): a vehicle's surface inputs of one tire count as
    the tire force they make, |kt d_zc + ct d_vzc| (N, d the defects of zc
    (m) and vzc (m/s)), over s_F, the largest |Ft| of that tire's force
    output so far (N, at least ``floor``), in place of their two terms;
    every other input (the pavement's Ft, already a force, its positions
    and speeds) as with ``"input"``. The vehicle feels zc and vzc only
    through the tire force Ft = kt (zt - zc) + ct (vzt - vzc) (+ the
    quadratic term, vehicle_fmu.model.tire_force, left out: the linear kt
    and ct weigh the defect), so this is the error it sees."""

    def __init__(self, base, floor, weighting="input", tires=None):
        check_weighting(weighting)
        self.weighting = weighting
        self.targets = tuple(name for name in base.slaves if base.input_names[name])
        self.scale = {name: np.full(len(base.input_names[name]), floor)
                      for name in self.targets}
        self._candidate = {}
        #: force weighting: {slave: (kept input indices, zc indices, vzc
        #: indices, kt (N/m), ct (N s/m), force output indices)}
        self._tires = {}
        self._force_scale = {}
        if weighting == "force":
            if not tires:
                raise ParameterError("the force-weighted defect needs the tires' stiffness "
                                     "and damping (tires={slave: (TireWeight, ...)})")
            for name, weights in tires.items():
                if name not in self.targets:
                    raise ParameterError(f"defect weighting: {name!r} is not a slave with "
                                         "inputs")
                inputs, outputs = base.input_names[name], base.outputs_of[name]
                for w in weights:
                    for signal, names, what in ((w.zc, inputs, "an input"),
                                                (w.vzc, inputs, "an input"),
                                                (w.force, outputs, "an exchanged output")):
                        if signal not in names:
                            raise ParameterError(f"defect weighting: {name}.{signal} is not "
                                                 f"{what} of the slave")
                iz = np.array([inputs.index(w.zc) for w in weights], dtype=np.intp)
                iv = np.array([inputs.index(w.vzc) for w in weights], dtype=np.intp)
                kept = np.setdiff1d(np.arange(len(inputs)), np.concatenate([iz, iv]))
                self._tires[name] = (kept, iz, iv,
                                     np.array([w.kt for w in weights], dtype=float),
                                     np.array([w.ct for w in weights], dtype=float),
                                     np.array([outputs.index(w.force) for w in weights],
                                              dtype=np.intp))
                self._force_scale[name] = np.full(len(weights), floor)
        self._force_candidate = {}

    def start(self, base):
        self.error(base)
        self.accept()

    def error(self, base):
        worst, read = 0.0, base.joined(base.exchanged)
        for name in self.targets:
            y = read[base.input_index[name]]
            scale = self._candidate[name] = np.maximum(self.scale[name], np.abs(y))
            defect = y - base.applied[name]
            if name in self._tires:
                worst = max(worst, self._force_error(base, name, defect, scale))
            else:
                worst = max(worst, float((np.abs(defect) / scale).max()))
        return worst

    def _force_error(self, base, name, defect, scale):
        """The force-weighted defect of slave ``name`` (class docstring) from
        its inputs' ``defect`` (their units) and their ``scale``."""
        kept, iz, iv, kt, ct, force = self._tires[name]
        force_scale = self._force_candidate[name] = np.maximum(
            self._force_scale[name], np.abs(base.exchanged[name][force]))
        # N: the change of the tire force the surface defects make
        worst = float((np.abs(kt * defect[iz] + ct * defect[iv]) / force_scale).max())
        if len(kept):
            worst = max(worst, float((np.abs(defect[kept]) / scale[kept]).max()))
        return worst

    def accept(self):
        """Keep the scales of the last ``error``."""
        self.scale.update(self._candidate)
        self._force_scale.update(self._force_candidate)


def ticks_of(value, tick, name):
    """``value`` (s) as a whole number of ticks (s), or ParameterError."""
    m = round(value / tick)
    if not (math.isfinite(value) and m >= 1 and abs(m * tick - value) <= 1e-6 * tick):
        raise ParameterError(f"parameter {name}={value!r} s is not a whole multiple of the "
                             f"FMUs' internal step dt={tick!r} s (>= 1 of them)")
    return int(m)


def step_bounds(tick, tolerance, estimator="richardson", step_min=None, step_max=None,
                step=None, algorithm=None, weighting="input"):
    """Check the options of an AdaptiveAlgorithm over the base scheme named
    ``algorithm`` (one ParameterError naming the bad one); returns the
    smallest, the largest and the first H in ticks of ``tick`` (s)."""
    if not tick > 0:
        raise ParameterError(f"parameter dt={tick!r} is out of range: must be > 0 s")
    if not (isinstance(tolerance, (int, float)) and math.isfinite(tolerance) and tolerance > 0):
        raise ParameterError(f"--adaptive tolerance {tolerance!r} is out of range: must be "
                             "a finite number > 0")
    if estimator not in ESTIMATORS:
        raise ParameterError(f"unknown estimator {estimator!r} (known: {', '.join(ESTIMATORS)})")
    if estimator == "defect" and algorithm == "iterative":
        raise ParameterError("the defect estimator needs an explicit scheme (jacobi, "
                             "gauss-seidel): an iterated step has no input defect")
    check_weighting(weighting)
    if weighting != "input" and estimator != "defect":
        raise ParameterError(f"defect weighting {weighting!r} is an option of the defect "
                             f"estimator, not of {estimator!r}")
    m_min = DEFAULT_MIN_TICKS if step_min is None else ticks_of(step_min, tick, "step_min")
    m_max = (max(DEFAULT_MAX_TICKS, m_min) if step_max is None
             else ticks_of(step_max, tick, "step_max"))
    if m_min > m_max:
        raise ParameterError(f"parameter step_min={m_min * tick:g} s is above "
                             f"step_max={m_max * tick:g} s")
    m0 = m_min if step is None else ticks_of(step, tick, "step")
    if not m_min <= m0 <= m_max:
        raise ParameterError(f"parameter step={m0 * tick:g} s is outside [step_min, "
                             f"step_max] = [{m_min * tick:g}, {m_max * tick:g}] s")
    return m_min, m_max, m0


def _point(alg, t):
    # no copies: an algorithm publishes new dicts at every step (master.
    # cosim.algorithms.Algorithm)
    return Point(t, alg.latest, alg.exchanged, alg.applied)


class Driver:
    """What the run loop sees of an algorithm: ``initialize()`` (the first
    communication point), ``do_step()`` (an AdaptiveReport) until
    ``finished``, ``latest``; ``ticks`` counts the driver's clock up to
    ``stop``, ``base`` is the fixed-step algorithm it steps."""

    @property
    def finished(self):
        return self.ticks >= self.stop

    @property
    def latest(self):
        return self.base.latest

    def close(self):
        """Free what the driver holds of the slaves (their saved states):
        before the slaves are freed. Nothing here."""


class FixedSteps(Driver):
    """A fixed-step algorithm (Algorithm.do_step(n)) driven as an
    AdaptiveAlgorithm is: ``steps`` steps of its own H (its tick)."""

    def __init__(self, algorithm, steps):
        self.base = algorithm
        self.stop = int(steps)
        self.ticks = 0
        self.rejected = self.violations = 0
        self.h_used = (algorithm.step, algorithm.step)
        self.error_estimate = None

    def initialize(self):
        self.base.initialize()
        return _point(self.base, 0.0)

    def do_step(self):
        report = self.base.do_step(self.ticks)
        self.ticks += 1
        return AdaptiveReport((_point(self.base, self.base.time(self.ticks)),),
                              iterations=report.iterations)


class AdaptiveAlgorithm(Driver):
    """Error-controlled communication step over a fixed-step algorithm
    (module docstring).

    Parameters
    ----------
    base : master.cosim.algorithms.Algorithm (its own ``step`` is not used)
    tick : float, the FMUs' internal step (s); H is a multiple of it
    stop_ticks : int, the stop time in ticks
    tolerance : float, TOL for the normalized error estimate (> 0)
    estimator : 'richardson' or 'energy'
    step_min, step_max : bounds of H (s), whole multiples of tick
        (default 1 and 16 ticks)
    step : the first H (s), a multiple of tick (default step_min)
    signals : {slave: (output, ...)} the Richardson estimate looks at, each
        read by the base (its exchanged and observed outputs); default the
        exchanged outputs
    bonds : master.coupling.PowerBond sequence (the energy estimator)
    floor : smallest scale of a signal (its unit) or of a bond's power (W)
    rollback : the defect estimator rolls back and retries a step above TOL
        (True, default; the states saved at checkpoints, see ``checkpoint``),
        only sets the next H from it (False), or
        "growing": the states are saved, and a step can be retried, only
        when it is longer than the last one accepted (a step no longer than
        one that met TOL is taken as it comes, and counted in
        ``violations`` when above TOL)
    checkpoint : with rollback=True, the states are saved before every
        ``checkpoint``-th step (default CHECKPOINT_STEPS; 1: before every
        step): a rollback restores them and takes again the steps accepted
        since, bit for bit as they were
    weighting : the defect estimator's weighting of the inputs (InputDefect):
        "input" (default, each input over its own scale) or "force" (a
        vehicle's zc, vzc of a tire as the tire force they make, with
        ``tires``, {slave: (TireWeight, ...)}: :func:`tire_weights`)
    """

    name = "adaptive"

    def __init__(self, base, tick, stop_ticks, tolerance, estimator="richardson",
                 step_min=None, step_max=None, step=None, signals=None, bonds=(),
                 floor=1e-12, rollback=True, weighting="input", tires=None,
                 checkpoint=CHECKPOINT_STEPS):
        self.m_min, self.m_max, m0 = step_bounds(tick, tolerance, estimator, step_min,
                                                 step_max, step, base.name, weighting)
        self.base, self.tick, self.stop = base, float(tick), int(stop_ticks)
        self.tolerance, self.estimator = float(tolerance), estimator
        self.h_wanted = m0 * self.tick
        order = 2 if base.name == "iterative" else base.extrapolation + 1
        self.controller = PIController(order)
        signals = signals if signals is not None else base.outputs_of
        self._signal_index = {}
        for name, outs in signals.items():
            missing = [o for o in outs if o not in base.read_of.get(name, ())]
            if missing:
                raise ParameterError(f"estimated signal {name}.{missing[0]} is not read from "
                                     f"the slave {name!r}")
            self._signal_index[name] = np.array([base.read_of[name].index(o) for o in outs],
                                                dtype=np.intp)
        self.signals = {name: tuple(outs) for name, outs in signals.items()}
        self.floor = floor
        if estimator == "energy":
            if not bonds:
                raise ParameterError("the energy estimator needs power bonds (force, velocity "
                                     "pairs) between the slaves")
            self.ledger = EnergyLedger(BondPowers(bonds, base.outputs_of, base.input_names),
                                       floor)
        if estimator == "defect":
            self.defect = InputDefect(base, floor, weighting, tires)
        if rollback not in (True, False, "growing"):
            raise ParameterError(f"parameter rollback={rollback!r}: must be True, False or "
                                 "'growing'")
        self.rollback = rollback
        if not (isinstance(checkpoint, int) and checkpoint >= 1):
            raise ParameterError(f"parameter checkpoint={checkpoint!r}: must be a whole number "
                                 ">= 1 of steps")
        self.checkpoint = checkpoint
        #: (slaves' states, master's state, ticks, [ticks of each step
        #: accepted since]) of the last checkpoint, or None
        self._saved = None
        self._m_last = None                 # ticks of the last accepted step
        self.ticks = 0
        self.rejected = self.violations = 0
        self.h_used = None                      # (smallest, largest) H taken (s)
        self.error_estimate = 0.0               # largest accepted normalized estimate
        self._scale = {name: np.full(len(ix), floor) for name, ix in self._signal_index.items()}
        self._r_previous = None
        #: (end time (s), H (s), normalized estimate, accepted) of every attempt
        self.log = []

    def initialize(self):
        self.base.initialize()
        self._track(self.base.latest)
        point = _point(self.base, 0.0)
        if self.estimator == "energy":
            self.ledger.start(0.0, point.exchanged, point.applied)
        elif self.estimator == "defect":
            self.defect.start(self.base)
        return point

    def do_step(self):
        """One accepted step (after any rejected ones); returns an AdaptiveReport."""
        if self.estimator == "energy":
            return self._energy_step()
        if self.estimator == "defect":
            return self._defect_step()
        return self._richardson_step()

    # -- pieces ---------------------------------------------------------------------------
    def _ticks(self, remaining):
        m = int(math.floor(self.h_wanted / self.tick + 1e-9))
        return min(max(m, self.m_min), self.m_max, remaining)

    def _track(self, latest):
        for name, ix in self._signal_index.items():
            np.maximum(self._scale[name], np.abs(latest[name].values[ix]), out=self._scale[name])

    def _selected(self, latest):
        return {name: latest[name].values[ix].copy() for name, ix in self._signal_index.items()}

    def _advance(self, m):
        """Advance the base m ticks from self.ticks; returns (point, StepReport)."""
        t = self.ticks * self.tick
        report = self.base.advance(t, m * self.tick, self.ticks + m)
        self.ticks += m
        return _point(self.base, self.ticks * self.tick), report

    def _accept(self, m, r, steer=True):
        """Record an accepted step of m ticks with r = estimate / TOL (None:
        no estimate); the next H from r unless ``steer`` is false."""
        h = m * self.tick
        self.h_used = (h, h) if self.h_used is None else (min(self.h_used[0], h),
                                                          max(self.h_used[1], h))
        if r is not None:
            self.error_estimate = max(self.error_estimate, r * self.tolerance)
        if r is not None and steer:
            # a step that was the wanted H rounded down to whole ticks grows
            # from the wanted H: from the step taken, a factor below
            # (m + 1) / m would never reach the next tick
            rounded = m == int(math.floor(self.h_wanted / self.tick + 1e-9))
            wanted = self.controller.accepted(self.h_wanted if rounded else h, r,
                                              self._r_previous)
            self.h_wanted = min(max(wanted, self.m_min * self.tick), self.m_max * self.tick)
            self._r_previous = r

    def _energy_step(self):
        m = self._ticks(self.stop - self.ticks)
        point, report = self._advance(m)
        estimate = self.ledger.add(point.time, point.exchanged, point.applied)
        r = estimate / self.tolerance
        if r > 1.0 and m <= self.m_min:
            self.violations += 1
        self.log.append((point.time, m * self.tick, estimate, True))
        self._accept(m, r)
        return AdaptiveReport((point,), 0, estimate, report.iterations)

    def _start_up(self):
        """The base's next step is one of its first p, iterated (Algorithm.
        advance: its history is shorter than the extrapolation needs)."""
        return self.base.history_length <= self.base.extrapolation

    def _defect_step(self):
        remaining = self.stop - self.ticks
        m = self._ticks(remaining)
        # an iterated start-up step has no input defect: what error() finds
        # is the iteration's residual (below the start-up tolerance), not
        # the explicit scheme's coupling error; it is taken as it comes and
        # leaves H as it was (grown from it, the first extrapolated step was
        # tried at 2^p times the first H and from unequal spacings)
        start_up = self._start_up()
        self._checkpoint(m, start_up)
        rejected = 0
        try:
            while True:
                point, report = self._advance(m)
                r = self.defect.error(self.base) / self.tolerance
                # at step_min (or a last step shorter than it) there is no
                # smaller step to retry with
                accepted = r <= 1.0 or self._saved is None or m <= self.m_min
                self.log.append((point.time, m * self.tick, r * self.tolerance, accepted))
                if accepted:
                    break
                rejected += 1
                self._roll_back()
                self.h_wanted = self.controller.rejected(m * self.tick, r)
                m = self._ticks(remaining)
        except BaseException:
            self.close()
            raise
        retryable = self._saved is not None
        if retryable:
            self._saved[3].append(m)
        if self.rollback == "growing" or self.finished:
            self.close()
        if r > 1.0 and (m <= self.m_min or not retryable):
            self.violations += 1
        self.rejected += rejected
        self._m_last = m
        self.defect.accept()
        self._accept(m, r, steer=not start_up)
        if rejected:
            self.h_wanted = min(self.h_wanted, m * self.tick)
        return AdaptiveReport((point,), rejected, r * self.tolerance, report.iterations)

    def _checkpoint(self, m, start_up):
        """Save the states before a step of m ticks when it is a checkpoint's
        turn (rollback, ``checkpoint``); none across a start-up step."""
        if start_up or not self.rollback:
            self.close()
        elif self.rollback == "growing":
            if m > self.m_min and (self._m_last is None or m > self._m_last):
                self._saved = self._save() + (self.ticks, [])
        elif self._saved is None or len(self._saved[3]) >= self.checkpoint:
            self.close()
            self._saved = self._save() + (self.ticks, [])

    def _roll_back(self):
        """Put every state back to what it was before the step just taken:
        the last checkpoint, then the steps accepted since taken again."""
        states, master, ticks, accepted = self._saved
        self._restore(states, master, ticks)
        for m in accepted:
            self._advance(m)

    def close(self):
        """Free the states of the last checkpoint, if any (the run's end, a
        failure: before the slaves are freed)."""
        if self._saved is not None:
            saved, self._saved = self._saved, None
            self._free(saved[0])

    def _save(self):
        """(slaves' states, master's state) for _restore."""
        return ({name: slave.get_state() for name, slave in self.base.slaves.items()},
                self.base.get_state())

    def _free(self, states):
        for name, slave in self.base.slaves.items():
            slave.free_state(states[name])

    def _richardson_step(self):
        remaining = self.stop - self.ticks
        if remaining < 2:               # a last single tick cannot be halved
            point, report = self._advance(remaining)
            self._track(point.latest)
            self._accept(remaining, None)
            return AdaptiveReport((point,), 0, None, report.iterations)
        states, master = self._save()
        start, rejected, iterations = self.ticks, 0, 1
        try:
            while True:
                m = min(self._ticks(remaining), remaining // 2)
                _, report = self._advance(2 * m)
                iterations = max(iterations, report.iterations)
                coarse = self._selected(self.base.latest)
                self._restore(states, master, start)
                half, report = self._advance(m)
                iterations = max(iterations, report.iterations)
                end, report = self._advance(m)
                iterations = max(iterations, report.iterations)
                r = self._richardson_error(coarse, end.latest)
                # at step_min (or a last step shorter than it) there is no
                # smaller step to retry with
                accepted = r <= 1.0 or m <= self.m_min
                self.log.append((end.time, m * self.tick, r * self.tolerance, accepted))
                if accepted:
                    break
                rejected += 1
                self._restore(states, master, start)
                self.h_wanted = self.controller.rejected(m * self.tick, r)
        finally:
            self._free(states)
        if r > 1.0:
            self.violations += 1
        self.rejected += rejected
        self._track(half.latest)
        self._track(end.latest)
        self._accept(m, r)
        self._accept(m, None)               # the pair's second step
        if rejected:
            self.h_wanted = min(self.h_wanted, m * self.tick)
        return AdaptiveReport((half, end), rejected, r * self.tolerance, iterations)

    def _richardson_error(self, coarse, latest):
        """r = the largest scaled error / TOL of two steps against one of
        twice the size."""
        worst = 0.0
        for name, ix in self._signal_index.items():
            fine = latest[name].values[ix]
            if len(ix):
                worst = max(worst, float(np.max(np.abs(fine - coarse[name])
                                                / np.maximum(self._scale[name], np.abs(fine)))))
        return worst / (2.0 ** self.controller.order - 1.0) / self.tolerance

    def _restore(self, states, master, ticks):
        for name, slave in self.base.slaves.items():
            slave.set_state(states[name])
        self.base.set_state(master)
        self.ticks = ticks
