"""The fused numba kernel against the numpy path, the exponential integrator
against closed forms and against Zhai, the mode-count helper.

The guard of "the physics is written once" is the first group:
``test_fused_kernel_equals_the_numpy_path_*`` runs the same coupled problem
through the readable numpy path and through the fused kernel and asks for
1e-10 relative agreement of every recorded history.
"""
import logging

import numpy as np
import pytest

from master.config import load_config
from master.cosim import run_cosim
from master.reference import ReferenceSolver, run_reference
from pavement_fmu import Pavement, PavementParams, kernels
from vrcommon.errors import ParameterError, SimulationError
from vrcommon.integrators import (ExponentialState, oscillator_propagator,
                                  relaxation_coefficients, rk4_step)



@pytest.fixture
def numba_must_import():
    """numba is a declared dependency (pyproject.toml): a missing or broken
    install fails the kernel tests rather than skipping them unnoticed."""
    assert kernels.available(), (f"numba does not import ({kernels._IMPORT_ERROR}); it is a "
                                 "declared dependency: pip install -e '.[test]'")


needs_numba = pytest.mark.usefixtures("numba_must_import")

#: a small coupled case: a few hundred steps in well under a second
SMALL = ["NM=90", "NN=9", "duration=0.06", "preroll=0.2", "run_in=0.0"]
X0 = np.array([283.29, 278.52, 283.29, 278.52])
Y0 = np.array([10.1, 10.2, 13.9, 13.8])
F0 = np.array([3e4, 5e4, 3e4, 5e4])


def assert_histories_close(rows, ref, rtol):
    """Every column of two result arrays agrees to rtol of its largest value."""
    np.testing.assert_array_equal(rows["time"], ref["time"])
    for name in ref.dtype.names[1:]:
        scale = max(np.abs(ref[name]).max(), 1e-30)
        if name == "phi":
            # roll is round-off on this symmetric road (1e-20 rad, from the
            # order of the sums under left and right tires): against pitch
            scale = max(scale, np.abs(ref["theta"]).max())
        err = np.abs(rows[name] - ref[name]).max() / scale
        assert err <= rtol, (name, err)


# -- the fused kernel is the numpy path -------------------------------------------------
@needs_numba
@pytest.mark.parametrize("integrator, dt", [(0, 2e-4), (1, 1e-3)])
@pytest.mark.parametrize("extra", [[], ["viscoelastic=false", "static_loads=true"]])
def test_fused_kernel_equals_the_numpy_path_reference(integrator, dt, extra):
    """Coupled reference runs, a few hundred steps: fused kernel = numpy path."""
    overrides = SMALL + [f"integrator={integrator}", f"dt={dt}", "duration=0.3"] + extra
    if integrator == 0:
        overrides += ["duration=0.06"]          # 300 Zhai steps
    ref_rows, ref = run_reference(load_config(overrides=overrides + ["fast_kernel=false"]))
    rows, summary = run_reference(load_config(overrides=overrides + ["fast_kernel=true"]))
    assert summary["steps"] >= 300
    assert_histories_close(rows, ref_rows, 1e-10)
    assert summary["MZr"] == pytest.approx(ref["MZr"], rel=1e-10)
    assert summary["MA1"] == pytest.approx(ref["MA1"], rel=1e-10)


@needs_numba
@pytest.mark.fmu
@pytest.mark.parametrize("integrator, dt", [(0, 2e-4), (1, 1e-3)])
def test_fused_kernel_equals_the_numpy_path_through_the_fmu(fmu_dir, integrator, dt):
    """The co-simulation (Jacobi, H = dt) with the Pavement FMU's fast_kernel
    on and off: the same histories to 1e-10, and the same as the reference."""
    overrides = SMALL + [f"integrator={integrator}", f"dt={dt}",
                         "duration=0.06" if integrator == 0 else "duration=0.3"]
    fast_rows, _ = run_cosim(load_config(overrides=overrides + ["fast_kernel=true"]),
                             fmu_dir=fmu_dir)
    plain_rows, _ = run_cosim(load_config(overrides=overrides + ["fast_kernel=false"]),
                              fmu_dir=fmu_dir)
    assert len(fast_rows) >= 301
    assert_histories_close(fast_rows, plain_rows, 1e-10)


@needs_numba
@pytest.mark.parametrize("integrator", [0, 1])
def test_parallel_kernel_is_bit_identical_to_serial(monkeypatch, integrator):
    """Blocks of rows fixed by the mode count, partial sums added in block
    order: the parallel kernel's results do not depend on the threads."""
    if kernels.max_threads() < 2:
        pytest.skip("numba has one thread")
    monkeypatch.setattr(kernels, "BLOCK_MODES", 64)          # many blocks
    runs = []
    for threads in (1, 2):
        pav = Pavement(PavementParams(NM=75, NN=9, integrator=integrator, threads=threads))
        assert pav.fast.threads == threads and pav.fast.nblocks > 4
        runs.append(_drive(pav, 60, 2e-4 if integrator == 0 else 1e-3))
    np.testing.assert_array_equal(runs[0], runs[1])


def _drive(pav, steps, dt, start=True):
    """predict / contact / accept with moving tires and varying forces; returns
    the contact outputs, then the final state, flattened."""
    if start:
        pav.start(F0, X0, Y0)
    out = _steps(pav, steps, dt)
    st = pav.state
    third = st.f if pav.exponential else st.a
    return np.concatenate([out, st.z.ravel(), st.v.ravel(), third.ravel(),
                           pav.internal.ravel()])


@needs_numba
@pytest.mark.parametrize("integrator", [0, 1])
def test_state_round_trip_through_the_fused_kernel_is_bit_identical(integrator):
    dt = 2e-4 if integrator == 0 else 1e-3
    pav = Pavement(PavementParams(NM=30, NN=5, integrator=integrator))
    _drive(pav, 10, dt)
    saved = pav.get_state()
    first = _drive(pav, 10, dt, start=False)
    pav.set_state(saved)
    np.testing.assert_array_equal(_drive(pav, 10, dt, start=False), first)
    # and a numpy-path pavement picks the state up and goes on the same way
    plain = Pavement(PavementParams(NM=30, NN=5, integrator=integrator, fast_kernel=False))
    plain.set_state(saved)
    np.testing.assert_allclose(_drive(plain, 10, dt, start=False), first, rtol=1e-10,
                               atol=1e-10 * np.abs(first).max())


@needs_numba
def test_compiled_sines_are_bit_identical_to_numpy():
    """kernels.block_sines is pavement_fmu.model._mode_sines' angle addition
    operation for operation (no contraction into fused multiply-adds, the
    same libm sine and cosine): equal bit for bit at random positions, the
    baseline's NM and c = 5's, coincident positions included."""
    from pavement_fmu.model import _mode_sines
    rng = np.random.default_rng(7)
    for _ in range(200):
        x = rng.uniform(0.0, 600.0, 4)
        x[2] = x[0]
        for count in (729, 1823, 300):
            np.testing.assert_array_equal(
                _mode_sines(x, np.pi / 600.0, count, kernel=kernels.block_sines),
                _mode_sines(x, np.pi / 600.0, count))


@needs_numba
def test_compiled_tail_lookup_is_bit_identical_to_numpy():
    """kernels.table_lookup is StaticTail._lookup's interpolation operation for
    operation: equal bit for bit at random offsets, sums and differences of
    positions (the image and the direct terms), on the baseline's tables."""
    pav = Pavement(PavementParams())
    tail = pav.tail
    assert tail.lookup_kernel is kernels.table_lookup
    tail._ensure(np.array([10.1, 10.2, 13.9, 13.8]))
    rng = np.random.default_rng(11)
    for _ in range(200):
        x = rng.uniform(0.0, 600.0, 4)
        for d in (x[:, None] + x[None, :], x[:, None] - x[None, :]):
            compiled = tail._lookup(tail._row, d)
            tail.lookup_kernel = None
            plain = tail._lookup(tail._row, d)
            tail.lookup_kernel = kernels.table_lookup
            np.testing.assert_array_equal(compiled, plain)


@needs_numba
def test_fused_kernel_state_mid_step_and_accept_without_predict():
    fast = Pavement(PavementParams(NM=30, NN=5))
    plain = Pavement(PavementParams(NM=30, NN=5, fast_kernel=False))
    for pav in (fast, plain):
        _drive(pav, 5, 2e-4)
        pav.predict(2e-4)
        pav.contact(X0 + 0.1, Y0, np.full(4, 10.0))
    # mid-step: the predicted state and U''_n; U''_{n-1} is not kept
    for name in ("z", "v", "a"):
        np.testing.assert_allclose(getattr(fast.state, name), getattr(plain.state, name),
                                   rtol=1e-12, atol=1e-12 * np.abs(getattr(plain.state, name)).max())
    assert np.isnan(fast.state.a_prev).all()
    for pav in (fast, plain):
        pav.accept(F0, X0 + 0.1, Y0)
        pav.accept(1.5 * F0, X0 + 0.1, Y0)          # again, without a predict
    for name in ("z", "v", "a", "a_prev"):
        np.testing.assert_allclose(getattr(fast.state, name), getattr(plain.state, name),
                                   rtol=1e-12, atol=1e-12 * np.abs(getattr(plain.state, name)).max())
    with pytest.raises(SimulationError, match="twice"):
        fast.predict(2e-4)
        fast.predict(2e-4)


def test_without_numba_the_fast_kernel_falls_back_to_numpy_with_a_warning(monkeypatch, caplog):
    monkeypatch.setattr(kernels, "numba", None)
    monkeypatch.setattr(kernels, "_warned", False)
    with caplog.at_level(logging.WARNING, logger="pavement_fmu.kernels"):
        pav = Pavement(PavementParams(NM=4, NN=2))
    assert pav.fast is None
    assert "numba does not import" in caplog.text
    # the fallback is the readable numpy path itself, not a degraded copy:
    # the same steps give bit-identical histories
    plain = Pavement(PavementParams(NM=4, NN=2, fast_kernel=False))
    fallback_run, plain_run = _drive(pav, 5, 2e-4), _drive(plain, 5, 2e-4)
    assert pav.fast is None and pav.state.steps == 5
    np.testing.assert_array_equal(fallback_run, plain_run)
    _, _, deflection = pav.contact(X0, Y0, np.zeros(4))
    assert np.all(np.isfinite(deflection)) and np.all(deflection > 0)   # loaded: down


def test_automatic_threads():
    n = kernels.max_threads()
    assert kernels.resolve_threads(1, 10 ** 6) == 1
    assert kernels.resolve_threads(0, 100) == 1
    assert kernels.resolve_threads(0, 10 ** 6) == n
    assert kernels.resolve_threads(64, 10) == n


# -- the exponential integrator -----------------------------------------------------------
def forced_oscillator(m, c, k, z0, v0, f0, f1, t):
    """Closed form of m z'' + c z' + k z = f0 + f1 t from z0, v0: particular
    (f0 + f1 t)/k - c f1/k^2 plus the free response (under-, critically or
    over-damped). Returns z(t), v(t)."""
    zp = (f0 + f1 * t) / k - c * f1 / k ** 2
    e0 = z0 - (f0 / k - c * f1 / k ** 2)
    e1 = v0 - f1 / k
    sigma = c / (2 * m)
    disc = sigma ** 2 - k / m
    if abs(disc) < 1e-12 * k / m:                               # critical
        A, B = e0, e1 + sigma * e0
        e = (A + B * t) * np.exp(-sigma * t)
        de = (B - sigma * (A + B * t)) * np.exp(-sigma * t)
    elif disc < 0:                                              # under-damped
        wd = np.sqrt(-disc)
        A, B = e0, (e1 + sigma * e0) / wd
        e = np.exp(-sigma * t) * (A * np.cos(wd * t) + B * np.sin(wd * t))
        de = (-sigma * e + np.exp(-sigma * t) * wd * (-A * np.sin(wd * t) + B * np.cos(wd * t)))
    else:                                                       # over-damped
        r1, r2 = -sigma + np.sqrt(disc), -sigma - np.sqrt(disc)
        A = (e1 - r2 * e0) / (r1 - r2)
        B = e0 - A
        e = A * np.exp(r1 * t) + B * np.exp(r2 * t)
        de = A * r1 * np.exp(r1 * t) + B * r2 * np.exp(r2 * t)
    return zp + e, f1 / k + de


@pytest.mark.parametrize("zeta", [0.0, 0.0085, 0.3, 1.0, 4.0])
@pytest.mark.parametrize("omega_dt", [1e-3, 0.3, 2.0, 30.0, 400.0])
def test_modal_propagator_is_the_closed_form_of_the_forced_oscillator(zeta, omega_dt):
    """One step of oscillator_propagator = the exact solution with the force
    linear over the step, for any damping and any omega dt."""
    m, k, dt = 2.3e3, 5.1e11, 1e-3
    omega = np.sqrt(k / m)
    dt = omega_dt / omega
    c = 2 * zeta * np.sqrt(k * m)
    z0, v0, f, df = 1.3e-6, -4.0e-4 * omega * 1e-3, 2.2e5, -3.1e4
    P = oscillator_propagator(m, c, np.array([k]), dt)[:, 0]
    z1 = P[0] * z0 + P[1] * v0 + P[2] * f + P[3] * df
    v1 = P[4] * z0 + P[5] * v0 + P[6] * f + P[7] * df
    z_ref, v_ref = forced_oscillator(m, c, k, z0, v0, f, df / dt, dt)
    z_scale = abs(z0) + abs(v0) / omega + (abs(f) + abs(df)) / k
    assert abs(z1 - z_ref) <= 1e-12 * z_scale
    assert abs(v1 - v_ref) <= 1e-12 * z_scale * omega


def test_exponential_state_is_exact_for_a_linear_force_at_any_step():
    """ETD2 extrapolates the force linearly: a force linear in time is
    integrated without error, whatever omega dt (here up to 300)."""
    m, c = 651.8, 2.0e3
    k = np.array([4.8e7, 1e9, 5e10, 6e13])                    # omega dt 0.27 ... 300
    dt, steps = 1e-3, 400
    f0, f1 = np.array([1e3, 2e4, -3e5, 7e6]), np.array([5e3, -1e5, 2e6, 3e7])
    z0, v0 = np.array([1e-5, -2e-5, 3e-6, 1e-7]), np.array([1e-3, 0.0, -2e-3, 1e-4])
    st = ExponentialState(z0, v0, f0, m, c, k)
    st.f_prev = f0 - f1 * dt                                  # as if a step had been taken
    st.steps = 1
    for n in range(1, steps + 1):
        st.predict(dt)
        st.accept(f0 + f1 * n * dt)
    for i in range(4):
        z, v = forced_oscillator(m, c, k[i], z0[i], v0[i], f0[i], f1[i], steps * dt)
        scale = abs(z0[i]) + abs(v0[i]) * np.sqrt(m / k[i]) + abs(f0[i] + f1[i] * steps * dt) / k[i]
        assert abs(st.z[i] - z) <= 1e-10 * scale, i
        assert abs(st.v[i] - v) <= 1e-10 * scale * np.sqrt(k[i] / m), i


@pytest.mark.parametrize("rate", [1e-3, 0.36454, 9.8141, 500.0])
def test_relaxation_coefficients_are_exact_for_a_linear_forcing(rate):
    dt, x0, g0, g1 = 2e-3, 0.7, -3.0, 5.0
    E, W0, W1 = relaxation_coefficients(np.array([rate]), dt)
    slope = (g1 - g0) / dt
    x, h = x0, dt / 2000                        # x' = -r x + g0 + slope t, fine RK4
    for k in range(2000):
        x = rk4_step(lambda t, x: -rate * x + g0 + slope * t, k * h, x, h)
    assert E[0] * x0 + W0[0] * g0 + W1[0] * g1 == pytest.approx(x, rel=1e-12)


def test_exponential_integrator_lifts_the_plate_step_limit_not_the_vehicles():
    zhai = load_config(overrides=["NM=1458", "NN=58", "dt=5e-3", "preroll=0"])
    with pytest.raises(ParameterError, match="pavement"):
        ReferenceSolver(zhai)
    exp = zhai.replace(integrator=1)
    assert Pavement(exp.pavement).max_stable_step() == np.inf
    ReferenceSolver(exp)                                       # 5 ms: accepted
    with pytest.raises(ParameterError, match="vehicle"):
        ReferenceSolver(exp.replace(dt=2e-2))


@pytest.mark.parametrize("fast", [False, True])
def test_exponential_is_stable_for_a_mode_at_the_nyquist_frequency_of_the_step(fast, request):
    """A mode with omega dt = pi: with the hereditary variables stepped with
    U held at U_n (eq. 20) the one-step lag of their explicit force undoes the
    mode's small damping and it grows ~1 % a step; with the strain taken
    linear over the step (relaxation_coefficients) the oscillation decays."""
    L = 0.974                                  # mode (1, 1): omega = 1573 rad/s
    if fast:
        request.getfixturevalue("numba_must_import")
    pav = Pavement(PavementParams(NM=1, NN=1, L=L, B=L, integrator=1, fast_kernel=fast))
    assert (pav.fast is not None) == fast         # a silent numpy fallback tests nothing new
    dt = np.pi / pav.natural_frequencies()[0, 0]
    x = y = np.full(4, L / 2)
    force = np.array([1e4, 0.0, 0.0, 0.0])
    pav.start(force, x, y)
    U = []
    for k in range(3000):
        pav.predict(dt)
        pav.contact(x, y, np.zeros(4))
        pav.accept(force * (2.0 if k == 0 else 1.0), x, y)      # a kick, then the load
        U.append(pav.state.z[0, 0])
    swing = np.abs(np.diff(U))
    assert np.isfinite(U).all() and swing[-100:].max() < 0.1 * swing[:100].max()


#: the comparison case of the exponential integrator with Zhai: the baseline
#: with few modes (c = 0.3), 0.6 s after a 0.5 s pre-roll
AGREE = ["NM=110", "NN=4", "duration=0.6", "preroll=0.5", "run_in=0.1"]


@pytest.fixture(scope="module")
def zhai_fine():
    """Zhai at 5e-5 s: converged to about 1e-6 (docs/MODEL.md section 7)."""
    return run_reference(load_config(overrides=AGREE + ["dt=5e-5"]))


def _errors(run, fine):
    rows, s = run
    fine_rows, f = fine
    idx = np.searchsorted(fine_rows["time"], rows["time"] - 1e-12)
    hist = {c: np.abs(rows[c] - fine_rows[c][idx]).max() / np.abs(fine_rows[c]).max()
            for c in ("ab", "w1")}
    return dict(MA1=abs(s["MA1"] / f["MA1"] - 1), MZr=abs(s["MZr"] / f["MZr"] - 1), **hist)


def test_exponential_agrees_with_zhai_at_converged_steps(zhai_fine):
    """Documented in docs/PERFORMANCE.md: at the same small step the two
    integrators agree to 2e-5 (measured 8e-6); at 1 ms the exponential run is
    within 1e-3 of converged Zhai in MA1, MZr and the body acceleration."""
    small = _errors(run_reference(load_config(overrides=AGREE + ["dt=5e-5", "integrator=1"])),
                    zhai_fine)
    assert max(small.values()) <= 2e-5, small
    large = _errors(run_reference(load_config(overrides=AGREE + ["dt=1e-3", "integrator=1"])),
                    zhai_fine)
    assert large["MA1"] <= 1e-3 and large["MZr"] <= 1e-3 and large["ab"] <= 1e-3, large
    assert large["w1"] <= 5e-3, large


def test_exponential_converges_at_second_order_in_dt(zhai_fine):
    steps = [4e-3, 2e-3, 1e-3, 5e-4]
    errs = [_errors(run_reference(load_config(overrides=AGREE + [f"dt={dt}", "integrator=1"])),
                    zhai_fine) for dt in steps]
    # MA1 is a maximum over the history and can cancel by chance (with the static
    # tail, measured 1.2e-5 at 4 ms against 2.5e-4 at 2 ms): it is held to the
    # finest step's fall from 2 ms; the histories carry the order
    assert errs[-1]["MA1"] <= errs[1]["MA1"] / 8, [e["MA1"] for e in errs]
    for key in ("MZr", "ab", "w1"):
        assert errs[-1][key] <= errs[0][key] / 8, (key, [e[key] for e in errs])
    for key in ("ab", "w1"):                 # the histories halve by about four
        orders = [np.log2(a[key] / b[key]) for a, b in zip(errs, errs[1:])]
        assert min(orders) >= 1.5, (key, orders)


def test_exponential_converges_at_second_order_without_the_tail():
    """The integrator's own order, on the retained modes alone."""
    plain = AGREE + ["static_tail=false"]
    fine = run_reference(load_config(overrides=plain + ["dt=5e-5"]))
    steps = [4e-3, 2e-3, 1e-3, 5e-4]
    errs = [_errors(run_reference(load_config(overrides=plain + [f"dt={dt}", "integrator=1"])),
                    fine) for dt in steps]
    for key in ("MA1", "MZr", "ab", "w1"):
        assert errs[-1][key] <= errs[0][key] / 8, (key, [e[key] for e in errs])
    for key in ("ab", "w1"):
        orders = [np.log2(a[key] / b[key]) for a, b in zip(errs, errs[1:])]
        assert min(orders) >= 1.5, (key, orders)


# -- mode count ----------------------------------------------------------------------------
def test_richardson_recovers_a_power_law_limit():
    from master.study.modes import richardson
    c = np.array([2.0, 3.0, 4.0])
    for p in (1.0, 2.0, 2.7):
        limit, order = richardson(list(c), list(0.0223 - 0.013 * c ** -p))
        assert limit == pytest.approx(0.0223, rel=1e-9)
        assert order == pytest.approx(p, rel=1e-6)
    # increments that do not shrink: order 2 assumed
    limit, order = richardson([1, 2, 3], [1.0, 2.0, 4.0])
    assert order == 2.0


def test_modes_for_cutoff_is_the_ladder_of_the_baseline():
    from master.study.modes import characteristic_length, modes_for_cutoff
    cfg = load_config()
    assert characteristic_length(cfg.pavement) == pytest.approx(0.524, abs=1e-3)
    assert modes_for_cutoff(cfg, 4) == (1458, 58)
    assert modes_for_cutoff(cfg, 1) == (365, 15)


def test_modes_finds_the_cutoff_on_a_small_plate(capsys):
    """A 30 m x 6 m plate (c = 1 is 18 x 4 modes): the ladder runs, the
    answer is within target of the estimate, and the command line reports it.

    The exit status follows from cmd_modes's contract (0 when the stopping
    rule was met, 1 when --max-cutoff came first) and the rule itself: it
    needs two Richardson estimates, so at least four cut-offs. Up to eight
    were allowed and the run stopped on its own, so the command must exit 0;
    capped at three, no run can meet the rule, so it must exit 1."""
    import json
    from master import cli
    from master.study.modes import modes
    small = ["L=30", "B=6", "x0=15", "y0=3", "preroll=0.3", "run_in=0.1"]
    cfg = load_config(overrides=small)
    result = modes(0.05, cfg, duration=0.3, max_cutoff=8)
    assert result["error"] <= 0.05
    assert [r["cutoff"] for r in result["ladder"]][:3] == [1, 2, 3]
    assert all(r["modes"] == r["NM"] * r["NN"] for r in result["ladder"])
    assert 4 <= len(result["ladder"]) < 8 and result["converged_ok"]
    parser = cli.build_parser()
    handlers = cli.COMMANDS

    def command(max_cutoff):
        capsys.readouterr()
        args = parser.parse_args(["modes", "--target", "0.05", "--duration", "0.3", "--json",
                                  "--max-cutoff", str(max_cutoff),
                                  *sum((["--set", s] for s in small), [])])
        status = handlers["modes"](args)
        return status, json.loads(capsys.readouterr().out.strip().splitlines()[-1])

    status, printed = command(8)
    assert status == 0
    assert (printed["NM"], printed["NN"], printed["cutoff"]) == \
        (result["NM"], result["NN"], result["cutoff"])
    status, printed = command(3)
    assert status == 1 and printed["converged_ok"] is False and len(printed["ladder"]) == 3


@needs_numba
def test_exponential_acceleration_of_the_fused_state_is_the_numpy_formula():
    fast = Pavement(PavementParams(NM=30, NN=5, integrator=1))
    plain = Pavement(PavementParams(NM=30, NN=5, integrator=1, fast_kernel=False))
    for pav in (fast, plain):
        _drive(pav, 5, 1e-3)
    np.testing.assert_allclose(fast.state.a, plain.state.a, rtol=1e-12,
                               atol=1e-12 * np.abs(plain.state.a).max())
    st = fast.state
    np.testing.assert_array_equal(st.a, (st.f - st.damping * st.v - st.stiffness * st.z) / st.mass)


@pytest.mark.fmu
def test_the_pavement_fmu_takes_steps_above_zhais_limit_with_the_exponential_integrator(fmu_dir):
    """400 x 20 modes: Zhai's limit is 2.3 ms; at 4 ms the Pavement FMU
    refuses Zhai and runs the exponential integrator (the vehicle's 7.2 ms
    limit still holds)."""
    overrides = ["NM=400", "NN=20", "dt=4e-3", "duration=0.2", "preroll=0.2", "run_in=0.0"]
    rows, summary = run_cosim(load_config(overrides=overrides + ["integrator=1"]),
                              fmu_dir=fmu_dir)
    assert len(rows) == 51 and np.isfinite(summary["MZr"]) and summary["MZr"] > 0
    with pytest.raises(SimulationError, match="stability limit of Zhai's method for the fastest "
                                              "mode of the pavement"):
        run_cosim(load_config(overrides=overrides + ["integrator=0"]), fmu_dir=fmu_dir)


def _steps(pav, steps, dt, exact_states=False):
    """_drive's steps, from where the pavement is, with an exact state taken
    before each when asked; returns the contact outputs only (reading the
    state at the end would complete a pending accept)."""
    out = []
    # the steps taken: the fused stepper's count (pav.state would complete its
    # pending accept), the numpy path's state (nothing pending there)
    n = getattr(pav._modes, "steps", None)
    n = pav.state.steps if n is None else n
    for k in range(steps):
        if exact_states:
            pav.get_state(exact=True)
        t = (n + k + 1) * dt
        x = X0 + 10.0 * t
        force = F0 * (1.0 + 0.3 * np.sin(40.0 * t + np.arange(4)))
        pav.predict(dt)
        out.append(np.concatenate(pav.contact(x, Y0, np.full(4, 10.0))))
        pav.accept(force, x, Y0)
    return np.ravel(out)


@needs_numba
@pytest.mark.parametrize("integrator", [0, 1])
def test_an_exact_state_runs_no_pass_and_restores_to_the_bit(integrator, monkeypatch):
    """get_state(exact=True), what Pavement.fmu's states are: the fused
    stepper's own state, taken without the pass over the modes that
    completing the pending accept costs (get_state() runs one: counted), a
    pavement that takes one before every step steps bitwise as a twin that
    takes none, and set back after ten more steps it gives those ten steps
    again, to the bit."""
    dt = 2e-4 if integrator == 0 else 1e-3
    params = PavementParams(NM=30, NN=5, integrator=integrator)
    pav, twin = Pavement(params), Pavement(params)
    for p in (pav, twin):
        p.start(F0, X0, Y0)
        _steps(p, 5, dt)
    passes = []
    # the passes are shared by the steppers of one integrator: counted, and
    # put back after the test
    for kind, run in list(pav._modes.passes.items()):
        def counted(*args, _run=run):
            passes.append(1)
            return _run(*args)
        monkeypatch.setitem(pav._modes.passes, kind, counted)
    saved = pav.get_state(exact=True)
    assert "fused" in saved and len(passes) == 0
    first = _steps(pav, 10, dt, exact_states=True)
    assert len(passes) == 10            # one pass a step, none for the states
    assert first.tobytes() == _steps(twin, 10, dt).tobytes()
    pav.set_state(saved)
    assert _steps(pav, 10, dt).tobytes() == first.tobytes()
    before = len(passes)
    pav.get_state()
    assert len(passes) == before + 1    # the plain state completes the accept
    plain = Pavement(PavementParams(NM=30, NN=5, integrator=integrator, fast_kernel=False))
    with pytest.raises(ParameterError, match="fused kernel"):
        plain.set_state(saved)
