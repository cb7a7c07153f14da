"""The 7-DOF vehicle against closed forms: the paper's printed Mv, Kv, Cv."""
import numpy as np
import pytest
from scipy import linalg

from vehicle_fmu import Vehicle, VehicleParams, damper_force, tire_force


def paper_matrices(p):
    """Mv, Kv, Cv of the paper's eq. (7), typed from the printed matrices,
    with the tire stiffness/damping added on the wheel diagonal (the paper
    keeps the tire forces on the right-hand side)."""
    def suspension_matrix(k1, k2, k3, k4):
        l1, l2, df, dr = p.l1, p.l2, p.df, p.dr
        K = np.zeros((7, 7))
        K[0, :] = [k1 + k2 + k3 + k4, -k1 * l1 + k2 * l2 - k3 * l1 + k4 * l2,
                   -k1 * df - k2 * dr + k3 * df + k4 * dr, -k1, -k2, -k3, -k4]
        K[1, 1:] = [k1 * l1 ** 2 + k2 * l2 ** 2 + k3 * l1 ** 2 + k4 * l2 ** 2,
                    k1 * l1 * df - k2 * l2 * dr - k3 * l1 * df + k4 * l2 * dr,
                    k1 * l1, -k2 * l2, k3 * l1, -k4 * l2]
        K[2, 2:] = [k1 * df ** 2 + k2 * dr ** 2 + k3 * df ** 2 + k4 * dr ** 2,
                    k1 * df, k2 * dr, -k3 * df, -k4 * dr]
        K[3, 3], K[4, 4], K[5, 5], K[6, 6] = k1, k2, k3, k4
        return np.triu(K) + np.triu(K, 1).T
    M = np.diag([p.m1, p.m2, p.m3, p.mt1, p.mt2, p.mt3, p.mt4])
    K = suspension_matrix(p.ksl1, p.ksl2, p.ksl3, p.ksl4)
    C = suspension_matrix(p.csl1, p.csl2, p.csl3, p.csl4)
    Kt = np.diag([0, 0, 0, p.kt1, p.kt2, p.kt3, p.kt4])
    Ct = np.diag([0, 0, 0, p.ct1, p.ct2, p.ct3, p.ct4])
    return M, K + Kt, C + Ct, Kt[:, 3:], Ct[:, 3:]


def model_jacobians(vehicle):
    """d(forces)/dz and d(forces)/dv of the model at rest on a flat rigid road,
    by central differences."""
    z0 = np.zeros(7)
    def forces(z, v):
        return vehicle.generalized_forces(z, v, vehicle.tire_forces(np.zeros(4), np.zeros(4), z, v))
    h = 1e-7
    K = np.zeros((7, 7)); C = np.zeros((7, 7))
    for j in range(7):
        e = np.zeros(7); e[j] = h
        K[:, j] = -(forces(e, z0) - forces(-e, z0)) / (2 * h)
        C[:, j] = -(forces(z0, e) - forces(z0, -e)) / (2 * h)
    return K, C


def test_linearisation_is_the_papers_kv_and_cv(linear_vehicle_params):
    veh = Vehicle(linear_vehicle_params)
    M, K, C, _, _ = paper_matrices(linear_vehicle_params)
    K_model, C_model = model_jacobians(veh)
    np.testing.assert_allclose(K_model, K, rtol=1e-6, atol=1e-3)
    np.testing.assert_allclose(C_model, C, rtol=1e-6, atol=1e-3)
    np.testing.assert_array_equal(np.diag(M), veh.mass)


def test_natural_frequencies_match_generalized_eigenproblem(linear_vehicle_params):
    p = linear_vehicle_params
    M, K, _, _, _ = paper_matrices(p)
    f_paper = np.sqrt(linalg.eigh(K, M, eigvals_only=True)) / (2 * np.pi)
    K_model, _ = model_jacobians(Vehicle(p))
    f_model = np.sort(np.sqrt(np.real(linalg.eigvals(K_model, M))) / (2 * np.pi))
    np.testing.assert_allclose(f_model, f_paper, rtol=1e-6)
    # docs/MODEL.md, section 1 ("Linear vehicle, natural frequencies"): pitch,
    # roll, bounce, wheel hop
    np.testing.assert_allclose(f_paper[:3], [0.81, 1.51, 1.63], atol=0.01)
    assert 12.0 < f_paper[3] and f_paper[6] < 12.7


@pytest.mark.parametrize("freq_hz", [1.0, 4.35, 12.3])
def test_body_acceleration_matches_frequency_response(linear_vehicle_params, freq_hz):
    """Start on the closed-form steady state and stay on it."""
    p = linear_vehicle_params
    M, K, C, Kt, Ct = paper_matrices(p)
    w = 2 * np.pi * freq_hz
    delay = np.array([0.0, 1.0, 0.0, 1.0]) * (p.l1 + p.l2) / p.v   # rear tires lag
    road = 0.003 * np.exp(-1j * w * delay)                            # zc = Im(road e^{iwt})
    Z = linalg.solve(K - w ** 2 * M + 1j * w * C, (Kt + 1j * w * Ct) @ road)
    veh = Vehicle(p)
    dt, n = 1e-4, 10000
    zc = lambda t: np.imag(road * np.exp(1j * w * t))
    vzc = lambda t: np.imag(1j * w * road * np.exp(1j * w * t))
    veh.start(zc(0.0), vzc(0.0), z=np.imag(Z), v=np.imag(1j * w * Z))
    err = 0.0
    for k in range(1, n + 1):
        veh.predict(dt)
        veh.accept(zc(k * dt), vzc(k * dt))
        exact = np.imag(-w ** 2 * Z[0] * np.exp(1j * w * k * dt))
        err = max(err, abs(veh.body_acceleration() - exact))
    amplitude = abs(w ** 2 * Z[0])
    assert err / amplitude < 1e-3


def test_static_wheel_loads_balance_gravity():
    p = VehicleParams()
    veh = Vehicle(p)
    loads = veh.static_wheel_load
    total = (p.m1 + p.mt1 + p.mt2 + p.mt3 + p.mt4) * p.g
    assert loads.sum() == pytest.approx(total, rel=1e-12)
    # lever rule for a vehicle symmetric about its centre line
    front_body = p.m1 * p.g * p.l2 / (p.l1 + p.l2)
    assert loads[0] + loads[2] == pytest.approx(front_body + (p.mt1 + p.mt3) * p.g, rel=1e-12)
    assert loads[0] == pytest.approx(loads[2], rel=1e-12)


@pytest.mark.parametrize("zc", [[0.01, -0.005, 0.02, 0.0],
                                # a warped road on which a rigid-lift first guess
                                # once sent the solver astray
                                [0.001, 0.002, 0.0, -0.001]])
def test_vehicle_at_rest_on_a_smooth_uneven_road_stays_in_equilibrium(zc):
    """Nonlinear vehicle, gravity on: the static equilibrium is an equilibrium."""
    veh = Vehicle(VehicleParams(static_loads=True))
    zc = np.array(zc)
    veh.start(zc, np.zeros(4))
    z_start = veh.state.z.copy()
    assert np.abs(veh.state.a).max() < 1e-9
    for _ in range(2000):
        veh.predict(1e-3)
        force = veh.output_forces(veh.accept(zc, np.zeros(4)))
    np.testing.assert_allclose(veh.state.z, z_start, atol=1e-10)
    # what the tires press on the road: the static wheel loads, to the spring
    # forces needed to hold a warped road
    assert force.sum() == pytest.approx(veh.static_wheel_load.sum(), rel=1e-9)


def test_damper_asymmetry_stiffens_rebound():
    # beta4 = 1/3: rebound (extension) force twice the compression force
    up = damper_force(0.2, 12000.0, 1 / 3, 1.25)
    down = damper_force(-0.2, 12000.0, 1 / 3, 1.25)
    assert up > 0 > down
    assert up / -down == pytest.approx(2.0)
    assert up == pytest.approx(12000 * 4 / 3 * 0.2 ** 1.25)


def test_tire_force_law():
    assert tire_force(0.01, 0.0, 1e6, 600.0, 0.0) == pytest.approx(1e4)
    assert tire_force(0.01, 0.1, 1e6, 600.0, 10.0) == pytest.approx(1e4 * 1.1 + 60.0)


def test_compiled_roll_is_the_python_loop_bit_for_bit():
    """vehicle_fmu.kernels.roll (the pre-roll's compiled loop) against the
    Vehicle's own predict/accept loop on the same road surface: every
    array of the state identical, from the integrator's first step (Taylor
    weights) and from a later one; nonlinear springs, an asymmetric damper
    and a non-default damper exponent, so every law is exercised."""
    from vehicle_fmu import kernels
    assert kernels.available(), (f"numba does not import ({kernels.import_error()}); it is a "
                                 "declared dependency")
    params = VehicleParams(beta2=30.0, beta4=0.4, damper_exponent=1.4, beta1=0.05)
    rng = np.random.default_rng(3)
    steps, dt = 400, 5e-4
    t = np.arange(1, 2 * steps + 1)[:, None] * dt
    surface = 0.01 * np.sin(40.0 * t + rng.uniform(0, 6, 4))
    rate = 0.4 * np.cos(40.0 * t + rng.uniform(0, 6, 4))
    python, compiled = Vehicle(params), Vehicle(params)
    for vehicle in (python, compiled):
        vehicle.start(surface[0] * 0.0, rate[0] * 0.0)
    for k in range(2 * steps):
        python.predict(dt)
        python.accept(surface[k], rate[k])
    kernels.roll(compiled, surface[:steps], rate[:steps], dt)     # the first step in it
    kernels.roll(compiled, surface[steps:], rate[steps:], dt)     # a later one
    for name in ("z", "v", "a", "a_prev"):
        assert getattr(compiled.state, name).tobytes() == getattr(python.state, name).tobytes(), name
    assert compiled.state.steps == python.state.steps == 2 * steps
    assert np.abs(python.state.z[3:]).max() > 1e-3          # the wheels did move


@pytest.mark.parametrize("compiled", [False, True])
def test_vehicle_roll_is_predict_and_accept_per_row(compiled):
    """Vehicle.roll (Vehicle.fmu's sub-steps of a doStep) against predict and
    accept row by row: the state and the returned tire forces (accept's, at
    the last row) bit for bit, compiled (one call) or not, from the first
    step and from a later one, with nonlinear laws."""
    params = VehicleParams(beta2=30.0, beta4=0.4, damper_exponent=1.4, beta1=0.05)
    t = np.arange(1, 13)[:, None] * 5e-4
    surface, rate = 0.01 * np.sin(40.0 * t + np.arange(4)), 0.4 * np.cos(40.0 * t + np.arange(4))
    stepped, rolled = Vehicle(params), Vehicle(params, compiled=compiled)
    for vehicle in (stepped, rolled):
        vehicle.start(np.zeros(4), np.zeros(4))
    for rows in (slice(0, 5), slice(5, 12)):
        for zc, vzc in zip(surface[rows], rate[rows]):
            stepped.predict(5e-4)
            force = stepped.accept(zc, vzc)
        assert rolled.roll(surface[rows], rate[rows], 5e-4).tobytes() == force.tobytes()
    for name in ("z", "v", "a", "a_prev"):
        assert getattr(rolled.state, name).tobytes() == getattr(stepped.state, name).tobytes()
    assert rolled.state.steps == stepped.state.steps == 12


def test_preroll_without_numba_is_the_compiled_preroll(monkeypatch):
    """master.reference.preroll_vehicle of a compiled vehicle takes the
    compiled loop when numba imports and the Python loop otherwise: the same
    state bit for bit, on the paper's road with its rear tires' phase."""
    from master.reference import preroll_vehicle
    from pavement_fmu.road import RoadProfile
    from vehicle_fmu import kernels
    road = RoadProfile(3.4e-3, 2.3, paper_phase=True)
    fast = Vehicle(compiled=True)
    assert fast._compiled_acceleration is not None
    compiled = preroll_vehicle(fast, road, 0.5, 5e-4)
    monkeypatch.setattr(kernels, "available", lambda: False)
    plain = Vehicle(compiled=True)
    assert plain._compiled_acceleration is None
    python = preroll_vehicle(plain, road, 0.5, 5e-4)
    for a, b in zip(compiled, python):
        assert a.tobytes() == b.tobytes()
    assert np.abs(compiled[0]).max() > 1e-4


def test_compiled_accelerations_are_numpys_bit_for_bit():
    """Vehicle(compiled=True), the reference solver's, against the numpy
    form of eq. (7) over a thousand random states and tire forces, with
    nonlinear springs and an asymmetric damper of exponent 1.4."""
    params = VehicleParams(beta2=30.0, beta4=0.4, damper_exponent=1.4)
    compiled, plain = Vehicle(params, compiled=True), Vehicle(params)
    assert compiled._compiled_acceleration is not None and plain._compiled_acceleration is None
    rng = np.random.default_rng(11)
    for _ in range(1000):
        z, v = rng.normal(0, 1e-2, 7), rng.normal(0, 0.3, 7)
        force = rng.normal(0, 2e3, 4)
        assert (compiled.acceleration(z, v, force).tobytes()
                == plain.acceleration(z, v, force).tobytes())
