"""The pavement model against closed forms and independent computations."""
import numpy as np
import pytest
from scipy import integrate

from pavement_fmu import Pavement, PavementParams, burgers_relaxation, plate_section
from vrcommon.integrators import rk4_step

LINEAR = dict(viscoelastic=False, beta5=0.0, beta6=0.0, beta7=0.0)


def hand_bending_stiffness(h1, h2, E1, E2, nu1, nu2):
    """Bonded two-layer plate by the transformed-section (parallel-axis) rule."""
    q1, q2 = E1 / (1 - nu1 ** 2), E2 / (1 - nu2 ** 2)
    centroid1, centroid2 = h1 / 2, h1 + h2 / 2
    z0 = (q1 * h1 * centroid1 + q2 * h2 * centroid2) / (q1 * h1 + q2 * h2)
    return (q1 * (h1 ** 3 / 12 + h1 * (z0 - centroid1) ** 2)
            + q2 * (h2 ** 3 / 12 + h2 * (centroid2 - z0) ** 2)), z0


def test_composite_bending_stiffness_against_hand_calculation():
    p = PavementParams()
    s = plate_section(p.h1, p.h2, p.E1, p.E2, p.nu1, p.nu2, p.rho1, p.rho2)
    D, z0 = hand_bending_stiffness(p.h1, p.h2, p.E1, p.E2, p.nu1, p.nu2)
    assert s.bending_stiffness == pytest.approx(D, rel=1e-12)
    assert s.z0 == pytest.approx(z0, rel=1e-12)
    # docs/MODEL.md, section 3.1: z0, D and rho_h of the paper's layers
    assert s.z0 == pytest.approx(0.1182, abs=1e-4)
    assert s.bending_stiffness == pytest.approx(3.613e6, rel=1e-3)
    assert s.rho_h == pytest.approx(651.77)
    assert s.z0 > p.h1                      # the whole asphalt is above the neutral plane


def test_identical_layers_give_the_homogeneous_plate():
    s = plate_section(0.1, 0.2, 3e9, 3e9, 0.3, 0.3, 1.0, 1.0)
    assert s.z0 == pytest.approx(0.15)
    assert s.bending_stiffness == pytest.approx(3e9 * 0.3 ** 3 / (12 * (1 - 0.09)), rel=1e-12)


def burgers_relaxation_by_ode(E1, E3, eta2, eta3, t):
    """Stress under a unit step strain from the spring-dashpot network itself:
    Maxwell (E1, eta2) in series with Kelvin (E3, eta3). Unknown: the Kelvin
    element's strain e_k and the Maxwell dashpot's strain e_d; the spring
    carries sigma = E1 (1 - e_k - e_d)."""
    def rhs(_t, y):
        e_k, e_d = y
        sigma = E1 * (1.0 - e_k - e_d)
        return [(sigma - E3 * e_k) / eta3, sigma / eta2]
    sol = integrate.solve_ivp(rhs, (0, t[-1]), [0.0, 0.0], t_eval=t, rtol=1e-11, atol=1e-13,
                              method="LSODA")
    return E1 * (1.0 - sol.y[0] - sol.y[1])


def test_burgers_relaxation_matches_the_network():
    p = PavementParams()
    A, alpha, B, beta = burgers_relaxation(p.E1, p.E3, p.eta2, p.eta3)
    t = np.linspace(0, 10, 201)
    closed = A * np.exp(-alpha * t) + B * np.exp(-beta * t)
    np.testing.assert_allclose(closed, burgers_relaxation_by_ode(p.E1, p.E3, p.eta2, p.eta3, t),
                               rtol=1e-6, atol=1e-6 * p.E1)
    assert A + B == pytest.approx(p.E1)
    # docs/MODEL.md, section 3.4: alpha = 0.36454 1/s, A = 1103.5 MPa, beta = 9.8141 1/s
    assert (alpha, beta) == pytest.approx((0.36454, 9.8141), rel=1e-4)
    assert (A / 1e6, B / 1e6) == pytest.approx((1103.5, 1296.5), rel=1e-4)


def test_internal_variables_reproduce_the_hereditary_integral():
    """x1 + x2 from eq. (14) by RK4 equals int_0^t E'(t - tau) G(tau) dtau
    computed by direct quadrature, for a prescribed strain history G."""
    pav = Pavement(PavementParams(NM=1, NN=1))
    A, alpha, B, beta = (pav.burgers[k] for k in ("A", "alpha", "B", "beta"))
    G = lambda t: np.sin(3.0 * t) + 0.5 * t ** 2
    E_rate = lambda s: -A * alpha * np.exp(-alpha * s) - B * beta * np.exp(-beta * s)
    dt, t_end = 1e-3, 2.0
    x = np.zeros((2, 1, 1))
    for k in range(int(round(t_end / dt))):
        # RK4 with the strain following its history inside the step
        x = rk4_step(lambda t, x: pav.internal_rate(x, G(t)), k * dt, x, dt)
    direct, _ = integrate.quad(lambda tau: E_rate(t_end - tau) * G(tau), 0, t_end,
                               epsabs=0, epsrel=1e-12, limit=200)
    assert x.sum() == pytest.approx(direct, rel=1e-8)


def series_deflection(p, D, load, x0, y0, x, y, nm, nn):
    """Static deflection of the simply supported plate on a Winkler foundation
    under a point load, by the double sine series written out independently."""
    total = 0.0
    for m in range(1, nm + 1):
        for n in range(1, nn + 1):
            a, b = m * np.pi / p.L, n * np.pi / p.B
            phi0 = np.sin(a * x0) * np.sin(b * y0)
            total += 4 * load / (p.L * p.B) * phi0 * np.sin(a * x) * np.sin(b * y) / (
                D * (a * a + b * b) ** 2 + p.K)
    return total


def test_static_point_load_against_modal_series():
    """Settle the dynamic model under a constant load (heavy foundation damping)
    and compare with the series."""
    p = PavementParams(L=20.0, B=8.0, NM=12, NN=10, C=3e5, **LINEAR)
    pav = Pavement(p)
    x, y, load = np.array([7.0, 7, 7, 7]), np.array([3.0, 3, 3, 3]), np.array([2e4, 0, 0, 0])
    pav.start(np.zeros(4), x, y, static=False)
    dt = 0.5 * pav.max_stable_step()
    for _ in range(int(1.5 / dt)):
        pav.predict(dt)
        pav.accept(load, x, y)
    w, _ = pav.deflection(x, y)
    D = pav.section.bending_stiffness
    expected = series_deflection(p, D, 2e4, 7.0, 3.0, 7.0, 3.0, 12, 10)
    assert w[0] == pytest.approx(expected, rel=1e-6)
    # and the static start solves the same problem directly
    pav.start(load, x, y)
    assert pav.deflection(x, y)[0][0] == pytest.approx(expected, rel=1e-12)


def test_infinite_plate_limit():
    """Enough modes approach the infinite plate on a Winkler foundation,
    w = P / (8 sqrt(K D)) (Timoshenko & Woinowsky-Krieger)."""
    p = PavementParams(L=30.0, B=30.0, NM=300, NN=300, **LINEAR)
    pav = Pavement(p)
    x, y = np.full(4, 15.0), np.full(4, 15.0)
    pav.start(np.array([1e4, 0, 0, 0]), x, y)
    w = pav.deflection(x, y)[0][0]
    closed = 1e4 / (8 * np.sqrt(p.K * pav.section.bending_stiffness))
    assert 0.97 < w / closed < 1.0


def galerkin_force_by_quadrature(p, m, n, U, points=24):
    """-int (M_x phi_xx + 2 M_xy phi_xy + M_y phi_yy) dA for w = U phi, with
    the moments integrated numerically over the asphalt's depth from the
    Leaderman stress (eq. 4 and 8, instantaneous modulus) plus the base,
    and the Galerkin integral by Gauss quadrature over the plate."""
    s = plate_section(p.h1, p.h2, p.E1, p.E2, p.nu1, p.nu2, p.rho1, p.rho2)
    a, b = m * np.pi / p.L, n * np.pi / p.B
    gx, wx = np.polynomial.legendre.leggauss(points * m)
    gy, wy = np.polynomial.legendre.leggauss(points * n)
    gz, wz = np.polynomial.legendre.leggauss(12)
    X = (gx + 1) * p.L / 2; WX = wx * p.L / 2
    Y = (gy + 1) * p.B / 2; WY = wy * p.B / 2
    X, Y = np.meshgrid(X, Y, indexing="ij"); W = np.outer(WX, WY)
    phi = np.sin(a * X) * np.sin(b * Y)
    psi = np.cos(a * X) * np.cos(b * Y)
    wxx, wyy, wxy = -a * a * U * phi, -b * b * U * phi, a * b * U * psi
    g = lambda e: e + p.beta5 * e ** 2 + p.beta6 * e ** 3
    Mx = np.zeros_like(X); My = np.zeros_like(X); Mxy = np.zeros_like(X)
    layers = [(-s.z0, p.h1 - s.z0, p.E1, p.nu1, True), (p.h1 - s.z0, p.h1 + p.h2 - s.z0, p.E2, p.nu2, False)]
    for top, bottom, E, nu, nonlinear in layers:
        q, G = E / (1 - nu ** 2), E / (2 * (1 + nu))
        for zq, wq in zip((gz + 1) * (bottom - top) / 2 + top, wz * (bottom - top) / 2):
            ex, ey, gam = -zq * wxx, -zq * wyy, -2 * zq * wxy
            f = g if nonlinear else (lambda e: e)
            Mx += wq * zq * q * (f(ex) + nu * f(ey))
            My += wq * zq * q * (f(ey) + nu * f(ex))
            Mxy += wq * zq * G * f(gam)
    return -np.sum(W * (Mx * (-a * a * phi) + 2 * Mxy * (a * b * psi) + My * (-b * b * phi)))


@pytest.mark.parametrize("m,n", [(1, 1), (3, 1), (2, 3)])
def test_nonlinear_modal_stiffness_against_quadrature(m, n):
    """K1, K2, K3 (plate part) of the diagonal Galerkin projection, from the
    cubic fit of the generalized force computed by quadrature."""
    p = PavementParams(L=6.0, B=4.0, NM=3, NN=3, beta5=50.0, beta6=400.0, beta7=0.0, K=1e-9)  # no foundation: plate terms alone
    pav = Pavement(p)
    U = np.array([-2e-3, -1e-3, 1e-3, 2e-3])
    Q = [galerkin_force_by_quadrature(p, m, n, u) for u in U]
    k3, k2, k1, k0 = np.polyfit(U, Q, 3)
    i, j = m - 1, n - 1
    assert k1 == pytest.approx(pav.modal_stiffness[i, j], rel=1e-8)
    scale2 = abs(pav.modal_stiffness[i, j]) / 2e-3
    assert k2 == pytest.approx(pav.modal_stiffness2[i, j], rel=1e-6, abs=1e-9 * scale2)
    assert k3 == pytest.approx(pav.modal_stiffness3[i, j], rel=1e-6)


def test_contact_evaluation_matches_the_double_sum():
    p = PavementParams(L=30.0, B=10.0, NM=7, NN=5)
    pav = Pavement(p)
    rng = np.random.default_rng(1)
    U = rng.normal(size=(7, 5))
    x, y = rng.uniform(0, 30, 4), rng.uniform(0, 10, 4)
    w, _ = pav.deflection(x, y, U, U)
    for i in range(4):
        direct = sum(U[m, n] * np.sin((m + 1) * np.pi * x[i] / 30) * np.sin((n + 1) * np.pi * y[i] / 10)
                     for m in range(7) for n in range(5))
        assert w[i] == pytest.approx(direct, rel=1e-12)
    F = rng.normal(size=4)
    R = pav.modal_load(F, x, y)
    m, n = 3, 2
    assert R[m, n] == pytest.approx(sum(F[i] * np.sin((m + 1) * np.pi * x[i] / 30)
                                        * np.sin((n + 1) * np.pi * y[i] / 10) for i in range(4)))


def test_load_off_the_plate_is_an_error():
    from vrcommon.errors import SimulationError
    pav = Pavement(PavementParams(NM=4, NN=4))
    with pytest.raises(SimulationError, match="tire 2 .* off the plate"):
        pav.mode_shapes(np.array([10.0, 700.0, 10, 10]), np.full(4, 5.0))


def test_check_positions_names_the_tire_off_the_plate():
    from vrcommon.errors import SimulationError
    pav = Pavement(PavementParams(NM=4, NN=4))
    pav.check_positions(np.full(4, 10.0), np.full(4, 5.0))
    with pytest.raises(SimulationError, match=r"tire 3 at \(x, y\) = \(nan, 5\) m is off"):
        pav.check_positions(np.array([10.0, 10.0, np.nan, 10.0]), np.full(4, 5.0))


def _flat_state(state):
    """Every array of a Pavement.get_state() as bytes, by key."""
    out = {}
    for key, value in state.items():
        if isinstance(value, dict):
            out.update({f"{key}.{k}": np.asarray(v).tobytes() for k, v in value.items()})
        else:
            out[key] = np.asarray(value).tobytes()
    return out


@pytest.mark.parametrize("fast_kernel", [True, False])
@pytest.mark.parametrize("integrator", [0, 1])
def test_advance_leaves_the_state_of_a_step_with_its_contact_read(fast_kernel, integrator):
    # Pavement.advance (a co-simulation slave's sub-steps before the last)
    # skips the contact; the steps that follow, and the contacts read, must
    # be bitwise those of predict / contact / accept at every step. The run
    # changes the speed (the tail's memory is refitted) and the tracks (a
    # lane change: the tail's tables are rebuilt) at steps where the
    # contact is not read
    params = PavementParams(NM=9, NN=5, fast_kernel=fast_kernel, integrator=integrator)
    stepped, advanced = Pavement(params), Pavement(params)
    x0 = np.array([283.29, 278.52, 283.29, 278.52])
    y = np.array([10.1, 10.2, 13.9, 13.8])
    force = np.array([3.0e4, 6.0e4, 3.1e4, 5.9e4])
    for pav in (stepped, advanced):
        pav.start(force, x0, y)
    dt, x, speed = 5e-4, x0.copy(), np.full(4, 20.0)
    for n in range(1, 41):
        if n == 13:
            speed = np.full(4, 25.0)
        if n == 22:
            y = y + 0.5
        x = x + speed * dt
        force = force * (1.0 + 1e-3 * np.sin(n))
        stepped.predict(dt)
        read = stepped.contact(x, y, speed, force)
        stepped.accept(force, x, y)
        if n % 5 == 0:
            advanced.predict(dt)
            again = advanced.contact(x, y, speed, force)
            advanced.accept(force, x, y)
            for a, b in zip(read, again):
                assert a.tobytes() == b.tobytes()
        else:
            advanced.advance(dt, force, x, y, speed)
    assert _flat_state(stepped.get_state()) == _flat_state(advanced.get_state())


@pytest.mark.parametrize("fast_kernel", [True, False])
@pytest.mark.parametrize("integrator", [0, 1])
@pytest.mark.parametrize("vehicles, strain", [(1, False), (2, False), (1, True)])
def test_roll_is_advance_per_row(fast_kernel, integrator, vehicles, strain):
    # Pavement.roll takes the unread sub-steps of a doStep at once (the
    # fused kernel: their passes in one call, the loads stacked); state and
    # the contacts read between the runs of rows must be bitwise those of
    # advance per row, through a speed change and a lane change inside a
    # run of rows, from the first step (no accept pending: step by step),
    # with two vehicles' tires (step by step) and with the strain gauge
    # (which records every step: step by step)
    params = PavementParams(NM=9, NN=5, fast_kernel=fast_kernel, integrator=integrator,
                            strain=strain)
    tires = 4 * vehicles
    advanced, rolled = Pavement(params, tires=tires), Pavement(params, tires=tires)
    x = np.tile([283.29, 278.52, 283.29, 278.52], vehicles) - 9.0 * np.repeat(
        np.arange(vehicles), 4)
    y = np.tile([10.1, 10.2, 13.9, 13.8], vehicles)
    force = np.tile([3.0e4, 6.0e4, 3.1e4, 5.9e4], vehicles)
    for pav in (advanced, rolled):
        pav.start(force, x, y)
    calls = []
    if fast_kernel:
        rolled._modes.passes = {what: (lambda *a, _kernel=kernel: (calls.append(len(a[5])),
                                                                  _kernel(*a)))
                                for what, kernel in rolled._modes.passes.items()}
    dt, speed, rows = 5e-4, np.full(tires, 20.0), []
    for n in range(1, 31):
        if n == 13:
            speed = np.full(tires, 25.0)
        if n == 17:
            y = y + 0.5
        x = x + speed * dt
        force = force * (1.0 + 1e-3 * np.sin(n))
        if n % 6:
            advanced.advance(dt, force, x, y, speed)
            rows.append((force, x, y, speed))
            continue
        rolled.roll(dt, *(np.array(column) for column in zip(*rows)))
        rows = []
        for pav in (advanced, rolled):
            pav.predict(dt)
        read = [pav.contact(x, y, speed, force) for pav in (advanced, rolled)]
        for a, b in zip(*read):
            assert a.tobytes() == b.tobytes()
        for pav in (advanced, rolled):
            pav.accept(force, x, y)
        # exact: a state that completes the pending accept (get_state())
        # would leave the next run none to stack on
        assert (_flat_state(advanced.get_state(exact=True))
                == _flat_state(rolled.get_state(exact=True)))
    rolled.roll(dt, *(np.empty((0, tires)),) * 4)          # no rows: nothing
    passes = list(calls)
    assert _flat_state(advanced.get_state()) == _flat_state(rolled.get_state())
    if fast_kernel:
        # passes and the steps in each: the first run of five rows step by
        # step (no accept pending), the four after it one stacked pass each
        # (one vehicle, no gauge), and a contact step after each run
        stacked = vehicles == 1 and not strain
        assert passes == ([1] * 6 + [5, 1] * 4 if stacked else [1] * 30)


@pytest.mark.parametrize("fast_kernel", [True, False])
@pytest.mark.parametrize("patch", [0.0, 0.2])
@pytest.mark.parametrize("ahead", [None, 2 * 4 * 300])
def test_positions_expected_ahead_give_the_sines_mode_shapes_computes(fast_kernel, patch, ahead,
                                                                      monkeypatch):
    # Pavement.fmu announces a doStep's sub-step positions (expect_positions);
    # mode_shapes must then hand out the very numbers it computes itself,
    # with or without contact patches, and check what it was not told of;
    # ahead: a cap of two rows' sines (the rows after them computed as met)
    import pavement_fmu.model as model
    if ahead is not None:
        monkeypatch.setattr(model, "AHEAD_VALUES", ahead)
    params = PavementParams(NM=300, NN=5, fast_kernel=fast_kernel, patch_a1=patch,
                            patch_b1=patch, patch_a2=patch, patch_b2=patch)
    told, fresh = Pavement(params), Pavement(params)
    x = 280.0 + np.array([[0.0, -4.8, 0.0, -4.8]]) + 0.01 * np.arange(5)[:, None]
    y = np.tile([10.1, 10.2, 13.9, 13.8], (5, 1))
    told.expect_positions(x, y)
    assert len(told._shapes_ahead) == (5 if ahead is None else 2)
    for row in range(5):
        expected = fresh.mode_shapes(x[row], y[row])
        for a, b in zip(told.mode_shapes(x[row], y[row]), expected):
            assert a.tobytes() == b.tobytes()
        for a, b in zip(told.point_shapes(x[row], y[row]), fresh.point_shapes(x[row], y[row])):
            assert a.tobytes() == b.tobytes()
    from vrcommon.errors import SimulationError
    bad = x.copy()
    bad[3, 3] = 900.0                       # tire 4 at the fourth sub-step
    with pytest.raises(SimulationError, match=r"tire 4 at \(x, y\) = \(900, 13.8\) m is off"):
        told.expect_positions(bad, y)
        told.mode_shapes(bad[3], y[3])      # a row past the cap: checked when met
    with pytest.raises(SimulationError, match="tire 1 .* off the plate"):
        told.mode_shapes(np.array([-1.0, 10, 10, 10]), y[0])
