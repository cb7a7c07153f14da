"""Coupling algorithms driven by fake slaves with an exact coupled solution."""
import numpy as np
import pytest
from scipy.linalg import expm

from master.cosim.algorithms import (EXTRAPOLATION_WEIGHTS, Extrapolator,
                                     GaussSeidelAlgorithm, IterativeAlgorithm, JacobiAlgorithm)
from master.coupling import Connection
from vrcommon.errors import ParameterError, SimulationError


class LinearSlave:
    """x' = a x + b u with the project's input semantics: the input set before
    do_step(t, h) is u(t + h), linear in between from the previous value;
    integrated by fine RK4 (near exact). Output 'x'; input 'u'."""

    def __init__(self, name, a, b, x0):
        self.name, self.a, self.b = name, a, b
        self.x, self.u_prev, self.u = x0, None, 0.0
        self.steps = 0

    def set_inputs(self, names, values):
        self.u = values[list(names).index("u")]
        if self.u_prev is None:
            self.u_prev = self.u

    def get_outputs(self, names):
        return [self.x for _ in names]

    def do_step(self, t, h):
        k = 50
        dt = h / k
        u0, u1 = self.u_prev, self.u
        f = lambda s, x: self.a * x + self.b * (u0 + (u1 - u0) * s / h)
        x = self.x
        for j in range(k):
            s = j * dt
            k1 = f(s, x); k2 = f(s + dt / 2, x + dt / 2 * k1)
            k3 = f(s + dt / 2, x + dt / 2 * k2); k4 = f(s + dt, x + dt * k3)
            x += dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        self.x, self.u_prev = x, u1
        self.steps += 1

    def get_state(self):
        return (self.x, self.u_prev, self.u, self.steps)

    def set_state(self, state):
        self.x, self.u_prev, self.u, self.steps = state

    def free_state(self, state):
        pass


A_MATRIX = np.array([[-1.0, 1.0], [2.0, -3.0]])
X0 = np.array([1.0, 0.0])
T_END = 1.0


def system():
    slaves = {"A": LinearSlave("A", -1.0, 1.0, X0[0]), "B": LinearSlave("B", -3.0, 2.0, X0[1])}
    conns = [Connection("A", "x", "B", "u"), Connection("B", "x", "A", "u")]
    # the initial inputs: the other slave's output at t = 0
    slaves["A"].set_inputs(("u",), [X0[1]]); slaves["B"].set_inputs(("u",), [X0[0]])
    return slaves, conns


def run(cls, h, **kw):
    slaves, conns = system()
    alg = cls(slaves, conns, h, **kw)
    alg.initialize()
    for n in range(int(round(T_END / h))):
        alg.do_step(n)
    exact = expm(A_MATRIX * T_END) @ X0
    return max(abs(slaves["A"].x - exact[0]), abs(slaves["B"].x - exact[1])), alg


def observed_order(cls, **kw):
    e1, _ = run(cls, 0.02, **kw)
    e2, _ = run(cls, 0.01, **kw)
    return np.log2(e1 / e2)


@pytest.mark.parametrize("cls", [JacobiAlgorithm, GaussSeidelAlgorithm])
def test_zero_order_hold_is_first_order(cls):
    assert observed_order(cls, extrapolation=0) == pytest.approx(1.0, abs=0.15)


@pytest.mark.parametrize("cls", [JacobiAlgorithm, GaussSeidelAlgorithm])
def test_linear_extrapolation_is_second_order(cls):
    assert observed_order(cls, extrapolation=1) == pytest.approx(2.0, abs=0.2)


def test_quadratic_extrapolation_is_at_least_second_order():
    assert observed_order(JacobiAlgorithm, extrapolation=2) > 1.8


def test_iterative_reaches_the_implicit_coupling_with_rollback():
    err_iter, alg = run(IterativeAlgorithm, 0.02, tolerance=1e-13, max_iterations=60)
    err_jac, _ = run(JacobiAlgorithm, 0.02, extrapolation=0)
    # the strongly coupled step only carries the input interpolation error
    assert err_iter < err_jac / 20
    # rollback: every slave took exactly one accepted step per macro step
    assert alg.slaves["A"].steps == alg.slaves["B"].steps == 50


def test_gauss_seidel_order_is_respected():
    slaves, conns = system()
    calls = []
    for s in slaves.values():
        original = s.do_step
        s.do_step = (lambda orig, name: lambda t, h: (calls.append(name), orig(t, h)))(original, s.name)
    alg = GaussSeidelAlgorithm(slaves, conns, 0.1, order=["B", "A"])
    alg.initialize()
    alg.do_step(0)
    assert calls == ["B", "A"]
    with pytest.raises(ParameterError, match="order"):
        GaussSeidelAlgorithm(slaves, conns, 0.1, order=["A"])


def test_iteration_cap_is_reported():
    with pytest.raises(SimulationError, match=r"did not converge at t = 0 s after 2 iterations.*"
                                              r"mismatch .* in [AB]\.x"):
        run(IterativeAlgorithm, 0.1, tolerance=1e-15, max_iterations=2)


@pytest.mark.parametrize("order", sorted(EXTRAPOLATION_WEIGHTS))
def test_extrapolation_is_exact_for_polynomials_of_its_order(order):
    poly = np.polynomial.Polynomial(np.arange(1.0, order + 2))
    ex = Extrapolator(order)
    for t in range(order + 1):
        ex.push([poly(t)], t)
    assert ex.predict(order + 1)[0] == pytest.approx(poly(order + 1))


@pytest.mark.parametrize("order", sorted(EXTRAPOLATION_WEIGHTS))
def test_extrapolation_on_unequal_steps_is_exact_for_polynomials_of_its_order(order):
    # Lagrange on the actual communication times: exact for a polynomial of
    # the extrapolation's order whatever the spacing (times 0, 3, 4 and 6)
    poly = np.polynomial.Polynomial(np.arange(1.0, order + 2))
    times = [0.0, 3.0, 4.0][:order + 1]
    ex = Extrapolator(order)
    for t in times:
        ex.push([poly(t)], t)
    assert ex.predict(6.0)[0] == pytest.approx(poly(6.0), rel=1e-14)


def test_uniform_integer_abscissae_give_the_uniform_weights_exactly():
    from master.cosim.algorithms import lagrange_weights
    for order, weights in EXTRAPOLATION_WEIGHTS.items():
        # newest first, as the history is kept; any offset of the step index
        assert lagrange_weights([7 - k for k in range(order + 1)], 8) == list(weights)


def test_bad_algorithm_options():
    slaves, conns = system()
    with pytest.raises(ParameterError, match="extrapolation"):
        JacobiAlgorithm(slaves, conns, 0.1, extrapolation=3)
    with pytest.raises(ParameterError, match="step"):
        JacobiAlgorithm(slaves, conns, 0.0)
    with pytest.raises(ParameterError, match="unknown slave"):
        JacobiAlgorithm(slaves, [Connection("A", "x", "C", "u")], 0.1)


def test_a_prediction_is_the_callers_to_write_to():
    # Gauss-Seidel overwrites the prediction slave by slave: a zero-order
    # prediction is the newest point's values, but not its array
    ex = Extrapolator(0)
    ex.push(np.array([1.0, 2.0]), 0)
    ex.predict(1)[:] = 7.0
    assert ex.predict(1).tolist() == [1.0, 2.0] and ex.history[0].tolist() == [1.0, 2.0]


@pytest.mark.parametrize("cls, extrapolation", [(JacobiAlgorithm, 1), (JacobiAlgorithm, 2),
                                                (GaussSeidelAlgorithm, 0),
                                                (GaussSeidelAlgorithm, 1),
                                                (IterativeAlgorithm, 1)])
def test_what_a_step_published_and_a_saved_state_are_never_written_to_later(cls, extrapolation):
    """A communication point and a saved state hold the algorithm's
    latest, exchanged and applied as they are (no copies): later steps
    (start-up iterations, explicit steps, a restore) leave them, and the
    history saved, as they were, byte by byte."""
    slaves, conns = system()
    alg = cls(slaves, conns, 0.05, extrapolation=extrapolation)
    alg.initialize()

    def as_bytes(latest, exchanged, applied):
        return ([(n, v.values.tobytes()) for n, v in latest.items()],
                [(n, v.tobytes()) for n, v in exchanged.items()],
                [(n, v.tobytes()) for n, v in applied.items()])

    published, states = [], []
    for n in range(6):
        published.append(((alg.latest, alg.exchanged, alg.applied),
                          as_bytes(alg.latest, alg.exchanged, alg.applied)))
        state = alg.get_state()
        states.append((state, [h.tobytes() for h in state[0][0]]))
        alg.do_step(n)
    alg.set_state(states[2][0])
    alg.do_step(2)
    for dicts, saved in published:
        assert as_bytes(*dicts) == saved
    for state, history in states:
        assert [h.tobytes() for h in state[0][0]] == history


@pytest.mark.parametrize("cls", [JacobiAlgorithm, GaussSeidelAlgorithm])
@pytest.mark.parametrize("bad", [("A",), ("B",), ("A", "B")])
def test_a_non_finite_output_read_fails_the_step_naming_it(cls, bad):
    """Jacobi checks what it read from every slave at once, Gauss-Seidel
    each slave before the next is given its outputs: either way the error
    names the first non-finite output in slave order."""
    slaves, conns = system()
    alg = cls(slaves, conns, 0.05)
    alg.initialize()
    for name in bad:
        slaves[name].x = float("nan")
    slaves["A"].do_step = slaves["B"].do_step = lambda t, h: None
    with pytest.raises(SimulationError, match=rf"^{bad[0]}: output x is not finite"):
        alg.do_step(0)


def test_a_constant_signal_is_extrapolated_exactly_over_unequal_steps():
    """Found profiling an adaptive run: over unequal steps the Lagrange
    weights sum to 1 only to round-off, so a constant track or speed came
    back an ulp off in most steps (999 of 1600 values here before), and the
    pavement recomputed its sines and the tail its keys at every sub-step.
    A value the same at every point of the history is now predicted as it
    is; a varying one is still the polynomial (against the closed form)."""
    from master.cosim.algorithms import Extrapolator
    rng = np.random.default_rng(0)
    for _ in range(200):
        extrapolator = Extrapolator(2)
        constant = rng.uniform(1.0, 20.0, 8)
        points = sorted(int(p) for p in rng.choice(40, 3, replace=False))
        for at in points:
            extrapolator.push(np.concatenate([constant, [2.0 * at * at]]), at)
        at = points[-1] + int(rng.integers(1, 6))
        predicted = extrapolator.predict(at)
        assert predicted[:8].tobytes() == constant.tobytes()
        assert predicted[8] == pytest.approx(2.0 * at * at, rel=1e-12)
