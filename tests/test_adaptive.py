"""The error-controlled communication step (master/cosim/adaptive.py) on a
linear two-mass oscillator split into two slaves, whose coupled solution is
known exactly (the matrix exponential of the whole system), and the
interface energy (master/cosim/energy.py).

Mass 1 (slave A) is held by a spring and a damper to the ground and takes
the coupling force F as input; slave B is mass 2 with the coupling spring
and damper between the masses: it takes x1, v1 as input and outputs
F = kc (x2 - x1) + cc (v2 - v1), the force on mass 1 (direct feedthrough).
Each slave integrates its own part exactly over each internal step, with
the project's input semantics (the input set before do_step(t, H) is its
value at t + H, linear in between from the previous one), so what differs
from the exact solution is the coupling alone.
"""
import math

import numpy as np
import pytest
from scipy.linalg import expm

from master.cosim.adaptive import (AdaptiveAlgorithm, FixedSteps, InputDefect, PIController,
                                  TireWeight, run_weighting, tire_weights)
from master.cosim.algorithms import GaussSeidelAlgorithm, IterativeAlgorithm, JacobiAlgorithm
from master.cosim.energy import BondPowers, EnergyLedger, integrate
from master.coupling import Connection, PowerBond
from vrcommon.errors import ParameterError

M1, K1, D1 = 1.0, 40.0, 0.4          # kg, N/m, N.s/m
M2, K2, D2 = 2.0, 10.0, 0.2
KC, CC = 60.0, 0.5                   # coupling spring (N/m) and damper (N.s/m)
TICK = 2.5e-4                        # internal step (s)
X0 = np.array([0.1, 0.0, -0.05, 0.3])   # x1 (m), v1 (m/s), x2 (m), v2 (m/s)
T_END = 1.0

#: the whole system, state (x1, v1, x2, v2)
A_FULL = np.array([[0, 1, 0, 0],
                   [-(K1 + KC) / M1, -(D1 + CC) / M1, KC / M1, CC / M1],
                   [0, 0, 0, 1],
                   [KC / M2, CC / M2, -(K2 + KC) / M2, -(D2 + CC) / M2]])


def coupling_force(state):
    """F on mass 1 (N) of a state (x1, v1, x2, v2)."""
    x1, v1, x2, v2 = state
    return KC * (x2 - x1) + CC * (v2 - v1)


class LinearSlave:
    """s' = M s + B u, y = C s + D u; u linear over each internal step from
    its value at the previous communication point (exact integration: the
    matrix exponential of the system augmented with u and u')."""

    def __init__(self, name, M, B, C, D, s0, inputs, outputs, u0):
        self.name, self.M, self.B, self.C, self.D = name, M, B, C, D
        self.s, self.u_prev, self.u = np.array(s0, float), np.array(u0, float), np.array(u0, float)
        self.inputs, self.outputs = tuple(inputs), tuple(outputs)
        self.clock = 0
        self._propagators = {}

    def set_inputs(self, names, values):
        for n, v in zip(names, values):
            self.u[self.inputs.index(n)] = v

    def get_outputs(self, names):
        y = self.C @ self.s + self.D @ self.u_prev
        return np.array([y[self.outputs.index(n)] for n in names])

    def _propagator(self, h):
        """The blocks (state, input, input rate) of the augmented propagator."""
        if h not in self._propagators:
            n, m = len(self.s), len(self.u)
            big = np.zeros((n + 2 * m, n + 2 * m))
            big[:n, :n], big[:n, n:n + m] = self.M, self.B
            big[n:n + m, n + m:] = np.eye(m)
            P = expm(big * h)
            self._propagators[h] = P[:n, :n], P[:n, n:n + m], P[:n, n + m:]
        return self._propagators[h]

    def do_step(self, t, h):
        k = max(1, math.ceil(h / TICK - 1e-9))
        sub = h / k
        rate = (self.u - self.u_prev) / h
        p_s, p_u, p_r = self._propagator(sub)
        s, u, du = self.s, self.u_prev, p_r @ rate
        for j in range(1, k + 1):
            s = p_s @ s + p_u @ u + du
            u = self.u_prev + rate * (sub * j)
        self.s = s
        self.u_prev = self.u.copy()
        self.clock += k

    def get_state(self):
        return self.s.copy(), self.u_prev.copy(), self.u.copy(), self.clock

    def set_state(self, state):
        s, u_prev, u, clock = state
        self.s, self.u_prev, self.u, self.clock = s.copy(), u_prev.copy(), u.copy(), clock

    def free_state(self, state):
        pass


def make_system(x0=X0):
    a = LinearSlave("A", np.array([[0, 1], [-K1 / M1, -D1 / M1]]), np.array([[0], [1 / M1]]),
                    np.eye(2), np.zeros((2, 1)), x0[:2], ["F"], ["x1", "v1"],
                    [coupling_force(x0)])
    # B's outputs: F (feedthrough of x1, v1) and x2
    b = LinearSlave("B", np.array([[0, 1], [-(K2 + KC) / M2, -(D2 + CC) / M2]]),
                    np.array([[0, 0], [KC / M2, CC / M2]]),
                    np.array([[KC, CC], [1, 0]]), np.array([[-KC, -CC], [0, 0]]),
                    x0[2:], ["x1", "v1"], ["F", "x2"], x0[:2])
    conns = [Connection("A", "x1", "B", "x1"), Connection("A", "v1", "B", "v1"),
             Connection("B", "F", "A", "F")]
    return {"A": a, "B": b}, conns


BONDS = (PowerBond("B", "F", "A", "v1"),)
#: every output is read (x2 is not exchanged) and estimated
OBSERVED = {"B": ["x2"]}
SIGNALS = {"A": ("x1", "v1"), "B": ("F", "x2")}
#: the coupled state read back from the slaves
state_of = lambda slaves: np.concatenate([slaves["A"].s, slaves["B"].s])


def exact(t):
    return expm(A_FULL * t) @ X0


def outputs_of_state(state):
    """(x1, v1, F, x2) of a coupled state."""
    return np.array([state[0], state[1], coupling_force(state), state[2]])


def adaptive(tolerance, cls=JacobiAlgorithm, estimator="richardson", extrapolation=1,
             step_min=TICK, step_max=64 * TICK, step=None, base_options=None, **kw):
    slaves, conns = make_system()
    base = cls(slaves, conns, TICK, extrapolation=extrapolation, observed=OBSERVED,
               **(base_options or {}))
    kw.setdefault("signals", SIGNALS)
    alg = AdaptiveAlgorithm(base, TICK, round(T_END / TICK), tolerance, estimator, step_min,
                            step_max, step, bonds=BONDS, **kw)
    return slaves, alg


def run_to_end(alg, on_step=None):
    alg.initialize()
    points = []
    while not alg.finished:
        report = alg.do_step()
        points.extend(report.points)
        if on_step:
            on_step(report)
    return points


def global_error(slaves, points):
    """Largest |y - y_exact| over the run's points, relative to the largest
    |y_exact| of each signal, the largest over x1, v1, F, x2 (reference: the
    matrix exponential of the whole system)."""
    rows, truth = [], []
    for p in points:
        rows.append(np.concatenate([p.latest["A"].values, p.latest["B"].values]))
        truth.append(outputs_of_state(exact(p.time)))
    rows, truth = np.array(rows), np.array(truth)
    return float(np.max(np.abs(rows - truth).max(axis=0) / np.abs(truth).max(axis=0)))


def test_exact_slaves_reproduce_the_exact_solution_when_iterated():
    # the yardstick first: strongly coupled at H = tick, the split system's
    # only error is the linear input interpolation inside each step, O(H^2)
    slaves, conns = make_system()
    base = IterativeAlgorithm(slaves, conns, TICK, tolerance=1e-14, max_iterations=50,
                              observed=OBSERVED)
    driver = FixedSteps(base, round(T_END / TICK))
    points = run_to_end(driver)
    assert global_error(slaves, points) < 1e-5


@pytest.mark.parametrize("estimator,cls,extrapolation,tolerances", [
    ("richardson", JacobiAlgorithm, 0, (1e-1, 1e-2)),
    ("richardson", JacobiAlgorithm, 1, (1e-2, 1e-3, 1e-4)),
    ("richardson", JacobiAlgorithm, 2, (1e-2, 1e-3, 1e-4)),
    ("richardson", GaussSeidelAlgorithm, 1, (1e-2, 1e-3, 1e-4)),
    ("energy", JacobiAlgorithm, 1, (1e-2, 1e-3, 1e-4)),
    ("energy", JacobiAlgorithm, 2, (1e-2, 1e-3, 1e-4)),
    ("energy", GaussSeidelAlgorithm, 1, (1e-2, 1e-3, 1e-4)),
    ("defect", JacobiAlgorithm, 1, (1e-2, 1e-3)),
    ("defect", JacobiAlgorithm, 2, (1e-2, 1e-3, 1e-4)),
    ("defect", GaussSeidelAlgorithm, 1, (1e-2, 1e-3)),
])
def test_global_error_falls_with_the_tolerance(estimator, cls, extrapolation, tolerances):
    """The achieved error against the exact solution, at each tolerance
    (zero-order hold: above 1e-2 the smallest step, one tick, is reached)."""
    errors, steps = [], []
    for tolerance in tolerances:
        slaves, alg = adaptive(tolerance, cls, estimator, extrapolation)
        errors.append(global_error(slaves, run_to_end(alg)))
        steps.append(len(alg.log))
    assert all(a > b for a, b in zip(errors, errors[1:])), errors
    assert all(a < b for a, b in zip(steps, steps[1:])), steps
    # by a good part of the tolerance's factor (measured: 8.6 to 37 for a
    # factor 100, 8.3 and 10.5 for 10); the error itself is 0.2 to 50 times
    # the tolerance on this lightly damped oscillator, whose errors build
    # up over many periods (docs/COSIM.md)
    ratio = tolerances[0] / tolerances[-1]
    assert errors[0] / errors[-1] > ratio / 15, errors


def test_richardson_estimate_tracks_the_true_local_error():
    """Per accepted step: the estimate against the true local error, the
    two steps' outputs against the exact flow of the whole system from the
    state the step started in (reference: the matrix exponential)."""
    slaves, alg = adaptive(1e-5, JacobiAlgorithm, "richardson", 1)
    ratios = []
    start = {}

    def before():
        start["state"], start["ticks"] = state_of(slaves), alg.ticks

    original = alg._richardson_step

    def step():
        before()
        report = original()
        h = (alg.ticks - start["ticks"]) * TICK
        truth = outputs_of_state(expm(A_FULL * h) @ start["state"])
        end = np.concatenate([report.points[-1].latest["A"].values,
                              report.points[-1].latest["B"].values])
        scale = np.concatenate([alg._scale["A"], alg._scale["B"]])
        true_local = float(np.max(np.abs(end - truth) / scale))
        if report.estimate is not None and alg.ticks > 10:
            ratios.append(true_local / report.estimate)
        return report

    alg._richardson_step = step
    run_to_end(alg)
    ratios = np.array(ratios)
    assert len(ratios) > 20
    # within a factor 3 at 90 % of the steps, and never off by 10
    assert np.mean((ratios > 1 / 3) & (ratios < 3)) >= 0.9, np.percentile(ratios, [5, 50, 95])
    assert ratios.min() > 0.1 and ratios.max() < 10, (ratios.min(), ratios.max())


def local_truth(slaves, alg, on_report):
    """Wrap alg.do_step: for every step, on_report(report, start state,
    exact outputs (x1, v1, F, x2) at the step's end from that state: the
    matrix exponential of the whole system)."""
    original = alg.do_step

    def step():
        state, ticks = state_of(slaves), alg.ticks
        report = original()
        on_report(report, outputs_of_state(expm(A_FULL * (alg.ticks - ticks) * TICK) @ state))
        return report

    alg.do_step = step


@pytest.mark.parametrize("extrapolation", [1, 2])
def test_input_defect_tracks_the_true_local_error(extrapolation):
    """Per accepted step: the defect estimate against the true local error
    of the inputs the master set for the step's end (u_pred against the
    exact flow of the whole system from the state the step started in) and
    against that of the outputs read there."""
    slaves, alg = adaptive(1e-3, JacobiAlgorithm, "defect", extrapolation)
    inputs, outputs = [], []
    # positions in (x1, v1, F, x2) of A's input F and B's inputs x1, v1
    source = {"A": [2], "B": [0, 1]}

    def check(report, truth):
        if alg.ticks <= 10:
            return
        scale = np.concatenate([alg.defect.scale[n] for n in ("A", "B")])
        applied = np.concatenate([alg.base.applied[n] for n in ("A", "B")])
        exact = np.concatenate([truth[source[n]] for n in ("A", "B")])
        inputs.append(float(np.max(np.abs(applied - exact) / scale)) / report.estimate)
        read = np.concatenate([report.points[-1].latest[n].values for n in ("A", "B")])
        outputs.append(float(np.max(np.abs(read - truth) / np.abs(truth).max()))
                       / report.estimate)

    local_truth(slaves, alg, check)
    run_to_end(alg)
    inputs, outputs = np.array(inputs), np.array(outputs)
    assert len(inputs) > 20
    # the inputs' error: within a factor 2 at every step (the defect is the
    # extrapolation's error less the step's own error in the output read;
    # measured 0.89-1.86), to 5 % at half of them (p = 1) or within 1.4
    assert inputs.min() > 0.5 and inputs.max() < 2, (inputs.min(), inputs.max())
    assert np.median(inputs) == pytest.approx(1.0, rel=0.05 if extrapolation == 1 else 0.4)
    if extrapolation == 1:
        # the outputs' error (F by feedthrough of x1, v1): within 3 at 90 %
        # of the steps (measured 91 %). With p = 2 only at half of them:
        # the inputs' linear interpolation inside the step is off by O(H^2)
        # y'' there, which the defect at the step's end, O(H^3), does not see
        assert np.mean((outputs > 1 / 3) & (outputs < 3)) >= 0.9, \
            np.percentile(outputs, [5, 50, 95])


@pytest.mark.parametrize("extrapolation", [1, 2])
def test_input_defect_goes_as_h_to_the_extrapolation_order_plus_one(extrapolation):
    """From the same history (points 4 ticks apart), one step of 4 ticks
    and one of 8: to the leading order the defects are the Lagrange
    remainder f^(p+1) / (p+1)! prod_j (t - t_j), so their ratio is that of
    the node polynomials, prod_j (8 + 4 j) / prod_j (4 + 4 j), j = 0..p:
    3 for p = 1, 4 for p = 2; here within 10 %."""
    estimates = {}
    for m in (4, 8):
        slaves, alg = adaptive(1.0, JacobiAlgorithm, "defect", extrapolation, step_min=4 * TICK,
                               step_max=4 * TICK)
        alg.initialize()
        while alg.ticks < 400:
            alg.do_step()
        alg.m_min = alg.m_max = m
        estimates[m] = alg.do_step().estimate
    ratio = estimates[8] / estimates[4]
    nodes = lambda m: math.prod(m + 4 * j for j in range(extrapolation + 1))
    assert ratio == pytest.approx(nodes(8) / nodes(4), rel=0.1), ratio


@pytest.mark.parametrize("extrapolation", [1, 2])
def test_the_start_up_steps_do_not_set_the_step(extrapolation):
    """The first p steps are iterated (Algorithm.advance): their inputs
    agree with the outputs to the start-up tolerance, so their defect is
    that residual, not the explicit scheme's coupling error, and must not
    grow H. They and the first extrapolated step are taken at the first H,
    so that step extrapolates from p + 1 equally spaced points; its defect
    is the Lagrange remainder on them: within 5 % (measured 0.992 and
    1.0006) of y(t) - p(t) of the exact coupled solution (the matrix
    exponential; the iterated history is off only by the inputs' linear
    interpolation inside the steps)."""
    h0 = 2 * TICK
    slaves, alg = adaptive(1e-2, JacobiAlgorithm, "defect", extrapolation, step=h0)
    alg.initialize()
    for _ in range(extrapolation + 1):
        alg.do_step()
    # (before: the residual, 8e-16 and 3e-13 here, grew H at the cap, to 2
    # then 4 times h0)
    assert [h for _, h, _, _ in alg.log] == [h0] * (extrapolation + 1)
    # the defect of the first extrapolated step against the closed form:
    # the exact outputs at 0, h0, .. (p + 1) h0, the polynomial through the
    # first p + 1 of them, at the last; scaled as InputDefect does
    times = [k * h0 for k in range(extrapolation + 2)]
    exact_out = np.array([outputs_of_state(exact(t)) for t in times])
    weights = {1: (-1.0, 2.0), 2: (1.0, -3.0, 3.0)}[extrapolation]
    predicted = sum(w * y for w, y in zip(weights, exact_out[:-1]))
    # (x1, v1, F, x2): A's input F, B's inputs x1, v1
    inputs = [2, 0, 1]
    scale = np.maximum(np.abs(exact_out[:, inputs]).max(axis=0), 1e-12)
    closed_form = float(np.max(np.abs(exact_out[-1, inputs] - predicted[inputs]) / scale))
    assert alg.log[-1][2] == pytest.approx(closed_form, rel=0.05), (alg.log[-1][2], closed_form)


#: slave B of the oscillator is a "tire": F = kc (x2 - x1) + cc (v2 - v1)
#: from its inputs x1 (m), v1 (m/s), as Ft from zc, vzc
B_AS_TIRE = {"B": (TireWeight("x1", "v1", "F", KC, CC),)}


class Silent:
    """A slave the closed-form defect tests never step."""


def two_tire_base():
    """A Jacobi base over a "vehicle" with tires 1, 2 (inputs zc<i> (m),
    vzc<i> (m/s), outputs Ft<i> (N)) and a "pavement" (inputs Ft<i>,
    outputs zc<i>, vzc<i>), never stepped: the tests set what was read
    (exchanged) and what was set (applied) themselves."""
    conns = ([Connection("vehicle", f"Ft{i}", "pavement", f"Ft{i}") for i in (1, 2)]
             + [Connection("pavement", n, "vehicle", n)
                for n in ("zc1", "zc2", "vzc1", "vzc2")])
    return JacobiAlgorithm({"vehicle": Silent(), "pavement": Silent()}, conns, TICK)


def set_step(base, ft, zc, vzc, ft_set, zc_set, vzc_set):
    """What was read after a step (ft (N), zc (m), vzc (m/s) per tire) and
    what the master had set for its end."""
    base.exchanged = {"vehicle": np.array(ft, float),
                      "pavement": np.concatenate([zc, vzc]).astype(float)}
    base.applied = {"vehicle": np.concatenate([zc_set, vzc_set]).astype(float),
                    "pavement": np.array(ft_set, float)}


def test_the_force_weighted_defect_is_the_tire_force_of_the_surface_defects():
    """Closed form: tire i's surface defects dzc_i (m), dvzc_i (m/s) count as
    |kt_i dzc_i + ct_i dvzc_i| / s_F,i (s_F,i the largest |Ft_i| read so
    far), the pavement's inputs Ft_i as |dFt_i| / s_Ft,i; with "input" the
    same step is the largest |d| / s over the six inputs."""
    kt, ct = (1.0e6, 2.0e6), (500.0, 1000.0)           # N/m, N s/m
    tires = {"vehicle": tuple(TireWeight(f"zc{i}", f"vzc{i}", f"Ft{i}", kt[i - 1], ct[i - 1])
                              for i in (1, 2))}
    base = two_tire_base()
    force = InputDefect(base, 1e-12, "force", tires)
    plain = InputDefect(base, 1e-12)
    # the start: forces 1000, 4000 N, surface 1e-3, 2e-3 m, rates 0.05, 0.1 m/s
    start = ([1000.0, 4000.0], [1e-3, 2e-3], [0.05, 0.1])
    set_step(base, *start, *start)
    for defect in (force, plain):
        defect.start(base)
        assert defect.error(base) == 0.0
    # a step: tire 1's zc and vzc defects add up in its force (same sign of
    # kt dzc and ct dvzc), tire 2's nearly cancel; the pavement's Ft2 is off
    # by 2 N
    dz, dv = (2e-6, 4e-6), (1e-3, -7.9e-3)              # m, m/s
    ft, zc, vzc = [1200.0, 3000.0], [1.5e-3, 2.5e-3], [0.06, 0.08]
    set_step(base, ft, zc, vzc, [1200.0, 3002.0],
             [zc[0] - dz[0], zc[1] - dz[1]], [vzc[0] - dv[0], vzc[1] - dv[1]])
    # force scales: max(1000, 1200) and max(4000, 3000) N
    tire = [abs(kt[0] * dz[0] + ct[0] * dv[0]) / 1200.0,      # (2 + 0.5) N / 1200 N
            abs(kt[1] * dz[1] + ct[1] * dv[1]) / 4000.0]      # (8 - 7.9) N / 4000 N
    # the pavement's input Ft2 (the vehicle's output, 3000 N read, 3002 N
    # set): 2 N over its scale, max(4000, 3000) N
    pavement = 2.0 / 4000.0
    assert force.error(base) == pytest.approx(max(max(tire), pavement), rel=1e-12)
    inputs = max(dz[0] / 1.5e-3, dz[1] / 2.5e-3, dv[0] / 0.06, abs(dv[1]) / 0.1, pavement)
    assert plain.error(base) == pytest.approx(inputs, rel=1e-12)
    # the input weighting's largest is vzc2's 7.9 % of its scale, whose
    # force (with zc2's) is 2.5e-5 of Ft2's
    assert plain.error(base) == pytest.approx(7.9e-3 / 0.1, rel=1e-12)


def test_the_force_scale_grows_only_with_an_accepted_step():
    tires = {"vehicle": tuple(TireWeight(f"zc{i}", f"vzc{i}", f"Ft{i}", 1.0e6, 1000.0)
                              for i in (1, 2))}
    base = two_tire_base()
    defect = InputDefect(base, 1e-12, "force", tires)
    set_step(base, [100.0, 100.0], [0.0, 0.0], [0.0, 0.0], [100.0, 100.0], [0.0, 0.0],
             [0.0, 0.0])
    defect.start(base)
    # a step read with Ft1 = 1000 N and a 1 N force defect (1e-6 m of zc1)
    set_step(base, [1000.0, 100.0], [1e-6, 0.0], [0.0, 0.0], [1000.0, 100.0], [0.0, 0.0],
             [0.0, 0.0])
    assert defect.error(base) == pytest.approx(1.0 / 1000.0, rel=1e-12)
    # rejected (no accept): retried with Ft1 = 200 N, the scale is back at 200 N
    set_step(base, [200.0, 100.0], [1e-6, 0.0], [0.0, 0.0], [200.0, 100.0], [0.0, 0.0],
             [0.0, 0.0])
    assert defect.error(base) == pytest.approx(1.0 / 200.0, rel=1e-12)
    defect.accept()
    # accepted: a later step of Ft1 = 100 N is measured against 200 N
    set_step(base, [100.0, 100.0], [1e-6, 0.0], [0.0, 0.0], [100.0, 100.0], [0.0, 0.0],
             [0.0, 0.0])
    assert defect.error(base) == pytest.approx(1.0 / 200.0, rel=1e-12)


def test_tire_weights_take_each_vehicles_own_tires():
    from vehicle_fmu.params import VehicleParams
    convoy = {"vehicle1": VehicleParams(), "vehicle2": VehicleParams(kt2=2.0e6, ct3=700.0)}
    weights = tire_weights(convoy)
    assert [w.zc for w in weights["vehicle2"]] == ["zc1", "zc2", "zc3", "zc4"]
    assert [w.force for w in weights["vehicle1"]] == ["Ft1", "Ft2", "Ft3", "Ft4"]
    assert [w.kt for w in weights["vehicle1"]] == [0.73e6, 1.46e6, 0.73e6, 1.46e6]
    assert [w.kt for w in weights["vehicle2"]] == [0.73e6, 2.0e6, 0.73e6, 1.46e6]
    assert [w.ct for w in weights["vehicle2"]] == [600.0, 900.0, 700.0, 900.0]


@pytest.mark.parametrize("extrapolation", [1, 2])
def test_the_force_weighted_first_extrapolated_step_against_the_exact_solution(extrapolation):
    """As test_the_start_up_steps_do_not_set_the_step, with B's inputs x1,
    v1 weighed as the force kc dx1 + cc dv1 they make (B_AS_TIRE): the
    first extrapolated step's defect within 1 % (measured 1.0002 for p = 1
    and 2) of the closed form from the Lagrange remainders d of the exact
    outputs: B's part |kc d_x1 + cc d_v1| over max |F|; A's input F is
    read from B after B was given x1, v1 off by -d_x1, -d_v1, so F read is
    off by kc d_x1 + cc d_v1 (feedthrough) and A's defect is d_F plus it."""
    h0 = 2 * TICK
    slaves, alg = adaptive(1e-2, JacobiAlgorithm, "defect", extrapolation, step=h0,
                           weighting="force", tires=B_AS_TIRE)
    alg.initialize()
    for _ in range(extrapolation + 1):
        alg.do_step()
    times = [k * h0 for k in range(extrapolation + 2)]
    exact_out = np.array([outputs_of_state(exact(t)) for t in times])   # x1, v1, F, x2
    weights = {1: (-1.0, 2.0), 2: (1.0, -3.0, 3.0)}[extrapolation]
    d = exact_out[-1] - sum(w * y for w, y in zip(weights, exact_out[:-1]))
    f_scale = np.abs(exact_out[:, 2]).max()
    force = KC * d[0] + CC * d[1]                       # N
    closed_form = max(abs(d[2] + force), abs(force)) / f_scale
    assert alg.log[-1][2] == pytest.approx(closed_form, rel=0.01), (alg.log[-1][2], closed_form)


def test_the_input_weighting_is_the_plain_defect_to_the_bit():
    """weighting "input" (the default; tires given or not) at every
    attempt: max |y - u| / s over the inputs, s the largest |y| of the
    accepted steps (floor 1e-12), computed here on its own, equal to the
    bit; and the runs with and without the option are the same run."""
    logs = []
    for kw in ({}, dict(weighting="input"), dict(weighting="input", tires=B_AS_TIRE)):
        slaves, alg = adaptive(1e-4, JacobiAlgorithm, "defect", 2, step=16 * TICK, **kw)
        scale, mine = {}, []
        error, accept = alg.defect.error, alg.defect.accept

        def recomputed(base):
            value, candidate = 0.0, {}
            for name in ("A", "B"):
                y = base.gathered(name, base.exchanged)
                s = candidate[name] = np.maximum(scale.get(name, 1e-12), np.abs(y))
                value = max(value, float(np.max(np.abs(y - base.applied[name]) / s)))
            got = error(base)
            mine.append((value, candidate, got))
            return got

        def accepted():
            scale.update(mine[-1][1])
            accept()

        alg.defect.error, alg.defect.accept = recomputed, accepted
        run_to_end(alg)
        assert alg.rejected > 0
        # the start's call, then one per attempt
        assert len(mine) == len(alg.log) + 1
        assert [got for _, _, got in mine] == [value for value, _, _ in mine]
        logs.append((alg.log, state_of(slaves).tobytes()))
    assert logs[0] == logs[1] == logs[2]


def test_a_run_weighs_the_defect_by_force_unless_told_otherwise():
    """run_cosim's default (docs/COSIM.md section 5): "force" for the defect
    estimator, an explicit choice kept, "input" (none) for the others;
    AdaptiveAlgorithm's own default is "input"."""
    assert run_weighting("defect") == "force"
    assert run_weighting("defect", "input") == "input"
    assert run_weighting("richardson") == run_weighting("energy") == "input"
    slaves, alg = adaptive(1e-3, JacobiAlgorithm, "defect", 1)
    assert alg.defect.weighting == "input"


def test_the_force_weighting_changes_the_run_on_the_oscillator():
    """B_AS_TIRE on the oscillator: a different estimate (kc dx1 and cc dv1
    partly cancel), so a different step sequence; both runs end at T_END."""
    runs = {}
    for weighting in ("input", "force"):
        slaves, alg = adaptive(1e-4, JacobiAlgorithm, "defect", 1, weighting=weighting,
                               tires=B_AS_TIRE)
        run_to_end(alg)
        runs[weighting] = alg
    assert runs["input"].log != runs["force"].log
    assert all(alg.ticks == alg.stop for alg in runs.values())


def test_a_defect_step_without_rollback_is_never_rejected():
    slaves, alg = adaptive(1e-7, JacobiAlgorithm, "defect", 1, step=64 * TICK, rollback=False)
    run_to_end(alg)
    assert alg.rejected == 0 and all(accepted for *_, accepted in alg.log)
    # the second step (the first is coupled, its defect round-off), far too
    # long, is taken above TOL, and the run's estimate is the largest
    assert alg.log[1][1] == 64 * TICK and alg.log[1][2] > 1e-5
    assert alg.error_estimate == max(e for _, _, e, _ in alg.log)


def test_rollback_when_growing_saves_only_before_a_longer_step():
    slaves, alg = adaptive(1e-3, JacobiAlgorithm, "defect", 2, step=64 * TICK,
                           rollback="growing")
    saves, expected = [0], [0]
    save, step = alg._save, alg.do_step

    def recording_save():
        saves[0] += 1
        return save()

    def recording_step():
        m, last = alg._ticks(alg.stop - alg.ticks), alg._m_last
        # (the first two steps, quadratic extrapolation's iterated start-up,
        # cannot be rejected: nothing saved)
        expected[0] += len(alg.log) >= 2 and m > alg.m_min and (last is None or m > last)
        return step()

    alg._save, alg.do_step = recording_save, recording_step
    run_to_end(alg)
    # one save per step longer than the last accepted one, at most one per
    # step (a retry keeps the saved state); rejections only after a save
    assert saves[0] == expected[0] < len(alg.log) / 2, (saves, expected, len(alg.log))
    assert 1 <= alg.rejected and alg.rejected <= sum(not a for *_, a in alg.log)
    with pytest.raises(ParameterError, match="rollback"):
        adaptive(1e-3, JacobiAlgorithm, "defect", 1, rollback="sometimes")


def snapshot(slaves, alg):
    """Every slave's state and the master's (extrapolation history, last
    values read and set), as bytes."""
    out = [(s.s.tobytes(), s.u_prev.tobytes(), s.u.tobytes(), s.clock) for s in slaves.values()]
    (values, abscissae), latest, exchanged, applied, scale = alg.base.get_state()
    out.append(([v.tobytes() for v in values], abscissae))
    for name in slaves:
        out.append((latest[name].values.tobytes(), exchanged[name].tobytes(),
                    applied[name].tobytes(), scale[name].tobytes()))
    return out


@pytest.mark.parametrize("estimator", ["richardson", "defect"])
def test_a_rejected_step_leaves_every_state_exactly_as_before_it(estimator):
    # the first H is the largest, far too long for the tolerance: rejected
    slaves, alg = adaptive(1e-7, JacobiAlgorithm, estimator, 2, step=64 * TICK)
    before, restored = {}, []
    step = alg.do_step

    def recording_step():
        before["state"] = snapshot(slaves, alg)
        if estimator == "defect":
            before["state"].append([s.tobytes() for s in alg.defect.scale.values()])
        return step()

    def recording_restore(*args):
        restore(*args)
        now = snapshot(slaves, alg)
        if estimator == "defect":
            now.append([s.tobytes() for s in alg.defect.scale.values()])
        restored.append(now == before["state"])

    # the defect estimator rolls back to its last checkpoint and takes the
    # steps accepted since again: the state is checked after both
    rolls_back = "_roll_back" if estimator == "defect" else "_restore"
    restore = getattr(alg, rolls_back)
    alg.do_step = recording_step
    setattr(alg, rolls_back, recording_restore)
    run_to_end(alg)
    assert alg.rejected >= 3
    # richardson: one restore after each coarse step, one after each
    # rejected pair; defect: one after each rejected step
    coarse = len(alg.log) if estimator == "richardson" else 0
    assert len(restored) == coarse + alg.rejected
    assert all(restored)


def test_checkpoints_save_fewer_states_and_change_nothing():
    """The defect estimator's rollback with a checkpoint every 4 steps (the
    default) against one before every step: the same steps, estimates,
    rejections and results to the bit (a rollback restores the checkpoint
    and takes the steps accepted since again: exact slaves, the same
    numbers), a quarter of the states saved, and some rollbacks that did
    take accepted steps again."""
    runs = {}
    for checkpoint in (1, 4):
        slaves, alg = adaptive(1e-5, JacobiAlgorithm, "defect", 1, checkpoint=checkpoint)
        saves, replayed = [0], [0]
        save, roll_back = alg._save, alg._roll_back

        def counting_save(save=save, saves=saves):
            saves[0] += 1
            return save()

        def counting_roll_back(alg=alg, roll_back=roll_back, replayed=replayed):
            replayed[0] += len(alg._saved[3])
            roll_back()

        alg._save, alg._roll_back = counting_save, counting_roll_back
        points = run_to_end(alg)
        values = [p.latest[name].values.tobytes() for p in points for name in slaves]
        runs[checkpoint] = (values, alg.log, alg.rejected, saves[0], replayed[0],
                            snapshot(slaves, alg), alg._saved)
    every, fourth = runs[1], runs[4]
    assert fourth[:3] == every[:3] and fourth[5] == every[5]
    assert every[2] >= 3                        # rejections, far into the run too
    assert max(t for t, _, _, accepted in every[1] if not accepted) > 0.2 * T_END
    assert every[4] == 0 < fourth[4]            # some steps taken again
    steps = len(every[1])
    assert every[3] > 0.9 * steps and fourth[3] < 0.3 * steps, (every[3], fourth[3], steps)
    assert fourth[6] is None                    # the last checkpoint freed at the end
    with pytest.raises(ParameterError, match="checkpoint"):
        adaptive(1e-3, JacobiAlgorithm, "defect", 1, checkpoint=0)


@pytest.mark.parametrize("estimator", ["richardson", "energy", "defect"])
def test_the_step_is_a_multiple_of_the_tick_within_its_bounds(estimator):
    step_min, step_max = 2 * TICK, 12 * TICK
    slaves, alg = adaptive(1e-4, JacobiAlgorithm, estimator, 1, step_min=step_min,
                           step_max=step_max)
    points = run_to_end(alg)
    ticks = np.round(np.array([p.time for p in points]) / TICK)
    # every communication time is k * tick for a whole k, computed so
    assert all(p.time == k * TICK for p, k in zip(points, ticks.astype(int).tolist()))
    widths = np.diff(np.concatenate([[0.0], ticks]))
    # the last step may be shorter, to end at T_END
    assert widths[:-1].min() >= 2 and widths.max() <= 12, (widths.min(), widths.max())
    assert points[-1].time == pytest.approx(T_END, abs=1e-12)
    assert len(set(widths)) > 2                          # it did adapt
    assert alg.h_used[0] >= step_min - 1e-15 or widths[-1] < 2
    assert all(slave.clock == round(T_END / TICK) for slave in slaves.values())


def test_the_energy_residual_is_zero_for_an_exactly_coupled_run():
    """Iterated to round-off, each side's inputs equal the other's outputs at
    every communication point, so the two sides' energies agree to
    round-off; the Jacobi run's residual shows the test can fail."""
    residual = {}
    for name, cls, options in (("iterative", IterativeAlgorithm,
                                dict(tolerance=1e-15, max_iterations=80)),
                               ("jacobi", JacobiAlgorithm, {})):
        slaves, conns = make_system()
        base = cls(slaves, conns, 4 * TICK, extrapolation=1, **options)
        ledger = EnergyLedger(BondPowers(BONDS, base.outputs_of, base.input_names))
        driver = FixedSteps(base, round(T_END / (4 * TICK)))
        first = driver.initialize()
        ledger.start(first.time, first.exchanged, first.applied)
        while not driver.finished:
            for p in driver.do_step().points:
                ledger.add(p.time, p.exchanged, p.applied)
        residual[name] = abs(ledger.residual[0]) / ledger.throughput[0]
    assert residual["iterative"] < 1e-13, residual
    assert residual["jacobi"] > 1e-6, residual


def test_energy_ledger_is_exact_for_a_power_linear_in_time():
    # F constant, v linear in t: the power is linear, the trapezoid exact
    bond = PowerBond("B", "F", "A", "v1", sign=-1.0)
    powers = BondPowers([bond], {"A": ["v1"], "B": ["F"]}, {"A": ("F",), "B": ("v1",)})
    ledger = EnergyLedger(powers)
    # (exchanged: A's v1, B's F; applied: A's input F, B's input v1)
    point = lambda v, v_in: ({"A": np.array([v]), "B": np.array([3.0])},
                             {"A": np.array([3.0]), "B": np.array([v_in])})
    ledger.start(0.0, *point(1.0, 1.0))
    for t in (0.5, 1.25, 2.0):
        # the force side was given v_in = v + 0.1 (a biased velocity)
        ledger.add(t, *point(1.0 + t, 1.1 + t))
    # force side: -3 * int_0^2 (1.1 + t) dt minus the t = 0 bias (v_in(0) = 1)
    assert ledger.energy["velocity"][0] == pytest.approx(-3.0 * (2.0 + 2.0), rel=1e-15)
    assert ledger.energy["force"][0] == pytest.approx(-3.0 * (4.0 + 0.2 - 0.025), rel=1e-15)
    assert ledger.residual[0] == pytest.approx(-3.0 * 0.175, rel=1e-13)


def test_a_whole_run_integrated_at_once_is_the_ledger_to_the_bit():
    """energy.integrate (the EnergyObserver's vectorized sums) against an
    EnergyLedger fed the same points one by one: every number equal."""
    rng = np.random.default_rng(7)
    bonds = tuple(PowerBond("B", f"F{i}", "A", f"v{i}") for i in range(3))
    powers = BondPowers(bonds, {"A": [f"v{i}" for i in range(3)], "B": [f"F{i}" for i in range(3)]},
                        {"A": tuple(f"F{i}" for i in range(3)), "B": tuple(f"v{i}" for i in range(3))})
    ledger = EnergyLedger(powers)
    times = np.cumsum(rng.integers(1, 5, 40)) * TICK
    stored, indicators = [], []
    for k, t in enumerate(times):
        exchanged = {"A": rng.normal(size=3), "B": rng.normal(size=3) * 1e3}
        applied = {"A": exchanged["B"] * (1 + 1e-3 * rng.normal(size=3)),
                   "B": exchanged["A"] * (1 + 1e-3 * rng.normal(size=3))}
        stored.append(powers.powers(exchanged, applied))
        if k == 0:
            ledger.start(t, exchanged, applied)
        else:
            indicators.append(ledger.add(t, exchanged, applied))
    energy, residual, throughput, indicator = integrate(times, np.array(stored))
    assert energy[-1, 0].tobytes() == ledger.energy["force"].tobytes()
    assert energy[-1, 1].tobytes() == ledger.energy["velocity"].tobytes()
    assert residual[-1].tobytes() == ledger.residual.tobytes()
    assert throughput[-1].tobytes() == ledger.throughput.tobytes()
    assert indicator.tolist() == indicators and ledger.indicator_max == indicator.max()


@pytest.mark.parametrize("vehicles", [1, 3])
def test_the_energy_observer_is_a_ledger_fed_point_by_point_to_the_bit(vehicles):
    """EnergyObserver keeps each point's exchanged outputs and applied inputs
    and computes the powers of the whole run at the end (BondPowers.powers on
    stacked points): its summary against an EnergyLedger fed the same points
    one by one, every number equal; three vehicles make the pavement's side
    an index array across the convoy's ports (one vehicle: whole rows)."""
    from types import SimpleNamespace
    from master.cosim.adaptive import Point
    from master.cosim.observers import EnergyObserver
    from master.coupling import convoy_bonds, convoy_connections
    rng = np.random.default_rng(11)
    conns = convoy_connections(vehicles)
    outputs_of, input_names = {}, {}
    for c in conns:
        outputs_of.setdefault(c.source, [])
        if c.output not in outputs_of[c.source]:
            outputs_of[c.source].append(c.output)
        input_names.setdefault(c.target, ())
        input_names[c.target] += (c.input,)
    algorithm = SimpleNamespace(outputs_of=outputs_of, input_names=input_names)
    bonds = convoy_bonds(vehicles)
    observer = EnergyObserver(bonds, algorithm, 30)
    ledger = EnergyLedger(BondPowers(bonds, outputs_of, input_names))
    times = np.cumsum(rng.integers(1, 4, 30)) * TICK
    for k, t in enumerate(times):
        exchanged = {n: rng.normal(size=len(o)) * 1e3 for n, o in outputs_of.items()}
        applied = {n: rng.normal(size=len(i)) for n, i in input_names.items()}
        (observer.start if k == 0 else observer.observe)(Point(t, {}, exchanged, applied))
        (ledger.start if k == 0 else ledger.add)(t, exchanged, applied)
    summary = observer.summary()
    force_side = observer.sides[0]
    assert summary[f"energy_{force_side}_J"] == ledger.energy["force"].tolist()
    assert summary["energy_residual_bonds_J"] == ledger.residual.tolist()
    assert summary["energy_exchanged_J"] == float(ledger.throughput.sum())
    assert summary["energy_indicator_max"] == ledger.indicator_max


def test_pi_controller():
    c = PIController(order=2)
    assert c.accepted(1.0, 1.0, 1.0) == pytest.approx(0.9)        # on target: the safety
    assert c.accepted(1.0, 1e-12) == 2.0                            # exact: grow at the cap
    assert c.accepted(1.0, 0.5, 0.5) == pytest.approx(0.9 * 0.5 ** -0.15)
    # a rising error (r_prev < r) holds back more than a steady one
    assert c.accepted(1.0, 0.5, 0.1) < c.accepted(1.0, 0.5, 0.5)
    assert c.rejected(1.0, 4.0) == pytest.approx(0.45)              # 0.9 * 4^(-1/2)
    assert c.rejected(1.0, 1.01) == pytest.approx(0.9 * 1.01 ** -0.5)
    assert c.rejected(1.0, 1e6) == 0.2


@pytest.mark.parametrize("kw,match", [
    (dict(tolerance=0.0), "tolerance"),
    (dict(tolerance=float("nan")), "tolerance"),
    (dict(estimator="guess"), "estimator"),
    (dict(step_min=1.5 * TICK), "step_min"),
    (dict(step_max=0.0), "step_max"),
    (dict(step_min=8 * TICK, step_max=4 * TICK), "step_min"),
    (dict(step=100 * TICK), "step"),
    (dict(estimator="energy", bonds=()), "bonds"),
    (dict(signals={"A": ("nothing",)}), "A.nothing"),
    (dict(estimator="defect", cls=IterativeAlgorithm), "explicit scheme"),
    (dict(estimator="defect", weighting="mass"), "weighting 'mass'"),
    (dict(weighting="force", tires=B_AS_TIRE), "option of the defect estimator"),
    (dict(estimator="defect", weighting="force"), "stiffness and damping"),
    (dict(estimator="defect", weighting="force",
          tires={"B": (TireWeight("x1", "nothing", "F", KC, CC),)}), "B.nothing"),
    (dict(estimator="defect", weighting="force",
          tires={"B": (TireWeight("x1", "v1", "x2", KC, CC),)}), "B.x2"),
])
def test_bad_adaptive_options_are_one_clear_error(kw, match):
    slaves, conns = make_system()
    base = kw.pop("cls", JacobiAlgorithm)(slaves, conns, TICK)
    options = dict(tolerance=1e-3, estimator="richardson", bonds=BONDS)
    options.update(kw)
    with pytest.raises(ParameterError, match=match):
        AdaptiveAlgorithm(base, TICK, 100, **options)


@pytest.mark.parametrize("vehicles", [1, 2])
def test_the_recording_observer_gathers_an_algorithms_read_as_column_by_column(vehicles):
    """RecordingObserver takes a row from the joined values an algorithm
    read (ReadValues.joined, one index) and from any mapping of mappings
    by name: the same rows, byte by byte, over Gauss-Seidel stepping the
    pavement first (a ReadValues filled in another order than the slaves')."""
    from master.cosim.observers import RecordingObserver
    from master.coupling import convoy_connections, vehicle_slaves

    class Reading:
        """A slave that steps nothing and reads new random values each step."""
        def __init__(self, seed):
            self.rng = np.random.default_rng(seed)

        def set_inputs(self, names, values):
            pass

        def get_outputs(self, names):
            return self.rng.normal(size=len(names))

        def do_step(self, t, h):
            pass

    names = vehicle_slaves(vehicles) + ["pavement"]
    slaves = {name: Reading(k) for k, name in enumerate(names)}
    joined = RecordingObserver(8, vehicles=vehicles)
    by_name = RecordingObserver(8, vehicles=vehicles)
    alg = GaussSeidelAlgorithm(slaves, convoy_connections(vehicles), TICK,
                               order=["pavement"] + names[:-1], observed=joined.outputs)
    alg.initialize()
    for n in range(6):
        if n:
            alg.do_step(n - 1)
        latest = alg.latest
        assert list(latest) != names or n == 0           # GS fills it pavement first
        joined.observe(n * TICK, latest)
        by_name.observe(n * TICK, {name: dict(v) for name, v in latest.items()})
    assert joined.rows().tobytes() == by_name.rows().tobytes()
    assert len(joined.rows()) == 6
