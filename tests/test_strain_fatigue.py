"""Contact patches, strain at the bottom of the asphalt and fatigue damage
(issue 15; docs/MODEL.md section 11). Small plates, few modes: the whole
file runs in a few seconds."""
import numpy as np
import pytest

from master.config import load_config, with_strain_line
from pavement_fmu import Pavement, PavementParams
from pavement_fmu.fatigue import (PSI, cycles_to_failure, damage_along_line, miner_damage,
                                  rainflow, reversals)
from pavement_fmu.patch import patch_factors, truck_tire_patch
from vrcommon.errors import ParameterError

LINEAR = dict(viscoelastic=False, beta5=0.0, beta6=0.0, beta7=0.0, fast_kernel=False)
L, B = 20.0, 8.0
PATCH_A, PATCH_B = truck_tire_patch(25e3)             # 0.228 m x 0.157 m at 0.7 MPa
X = np.array([10.0, 5.23, 10.0, 5.23])
Y = np.array([3.0, 3.1, 5.0, 5.1])


def far_series(force, xe, ye, c, depth=0.09):
    """The static strain (eps_x, eps_y) at (xe, ye) under tire 1's uniform
    patch load, Navier's double series summed to the cut-off c / l (c far
    beyond any run's), the patch's projection by trapezoidal quadrature of
    the sines over it (independent of the sinc formula)."""
    p = Pavement(PavementParams(L=L, B=B, NM=1, NN=1, **LINEAR))
    s = p.section
    D, K = s.bending_stiffness, p.params.K
    l = (D / K) ** 0.25
    a = np.arange(1, int(c * L / (np.pi * l)) + 1) * np.pi / L
    b = np.arange(1, int(c * B / (np.pi * l)) + 1) * np.pi / B
    g = np.linspace(-0.5, 0.5, 401)
    w = np.full(g.size, 1.0 / (g.size - 1))
    w[[0, -1]] /= 2
    px = (np.sin(np.outer(a, X[0] + g * PATCH_A)) * w).sum(axis=1)
    py = (np.sin(np.outer(b, Y[0] + g * PATCH_B)) * w).sum(axis=1)
    G = 4.0 * force / (L * B) / (D * (a[:, None] ** 2 + b[None, :] ** 2) ** 2 + K)
    zeta = depth - s.z0
    sx, sy = np.sin(a * xe) * px, np.sin(b * ye) * py
    return (zeta * np.sum((a ** 2 * sx)[:, None] * G * sy[None, :]),
            zeta * np.sum(sx[:, None] * G * (b ** 2 * sy)[None, :]))


def test_patch_factor_is_the_mean_of_the_sine_over_the_patch():
    k = np.array([0.5, 3.0, 17.0, 40.0])
    g = np.linspace(-0.5, 0.5, 2001)
    w = np.full(g.size, 1.0 / (g.size - 1))
    w[[0, -1]] /= 2
    x = 1.37
    for size in (0.0, 0.23, 0.6):
        mean = (np.sin(np.outer(k, x + g * size)) * w).sum(axis=1)
        np.testing.assert_allclose(patch_factors(k, [size])[0] * np.sin(k * x), mean,
                                   rtol=1e-4, atol=1e-6)
    assert np.all(patch_factors(k, [0.0]) == 1.0)       # the point load, exactly


def test_truck_tire_patch_carries_the_load_at_the_pressure():
    a, b = truck_tire_patch(np.array([25e3, 55e3]), 0.7e6)
    # 0.8712 x 0.6 = 0.52272, Huang's 0.5227 to its four digits
    np.testing.assert_allclose(a * b, np.array([25e3, 55e3]) / 0.7e6, rtol=1e-4)
    np.testing.assert_allclose(a / b, 0.8712 / 0.6, rtol=1e-12)


def test_no_patch_is_the_point_load_bit_for_bit():
    F = np.array([2e3, -1e3, 3e3, 0.5e3])
    point = Pavement(PavementParams(L=L, B=B, NM=20, NN=8, fast_kernel=False))
    zero = Pavement(PavementParams(L=L, B=B, NM=20, NN=8, fast_kernel=False, patch_a1=0.0))
    assert point.patch_factors is None and zero.patch_factors is None
    assert np.array_equal(point.modal_load(F, X, Y), zero.modal_load(F, X, Y))


@pytest.mark.parametrize("tail", [True, False])
def test_static_patch_strain_against_the_double_series_summed_far(tail):
    """The model's strain at rest under a static patch load (retained modes
    at c = 5 plus, with the tail, the strain tail) against Navier's series
    to c = 200 (converged: c = 400 differs by 1e-5). Measured: with the tail
    0.10 % (eps_x) and 0.19 % (eps_y); without it 21 % and 28 % low."""
    F = np.array([25e3, 0.0, 0.0, 0.0])
    pav = Pavement(PavementParams(L=L, B=B, NM=61, NN=24, static_tail=tail, strain=True,
                                  patch_a1=PATCH_A, patch_b1=PATCH_B, **LINEAR))
    pav.start(F, X, Y)
    ex, ey = pav.tire_strain(X, Y, F)
    fx, fy = far_series(F[0], X[0], Y[0], 200.0)
    assert fx < 0 and fy < 0          # the bottom of the asphalt is above the neutral plane
    if tail:
        assert abs(ex[0] / fx - 1) < 3e-3 and abs(ey[0] / fy - 1) < 3e-3
    else:
        assert 0.15 < 1 - ex[0] / fx < 0.3 and 0.2 < 1 - ey[0] / fy < 0.35


def test_line_strain_against_the_double_series_and_the_tension_beside_the_wheel():
    """The line of output points on tire 1's track: at every point the model
    (c = 5 with the tail) against the far series to 0.5 % of the peak; the
    fibre is in tension a little way ahead of and behind the wheel."""
    F = np.array([25e3, 0.0, 0.0, 0.0])
    pav = Pavement(PavementParams(L=L, B=B, NM=61, NN=24, patch_a1=PATCH_A, strain=True,
                                  patch_b1=PATCH_B, strain_points=9, strain_x0=8.5,
                                  strain_x1=11.5, strain_y=3.0, **LINEAR))
    pav.start(F, X, Y)
    history = pav.strain_history()
    assert history.shape == (2, 1, 9)
    far = np.array([far_series(F[0], x, 3.0, 200.0) for x in pav.strain.line_x]).T
    scale = np.abs(far).max()
    assert np.abs(history[:, 0, :] - far).max() < 5e-3 * scale
    assert far[0, 4] < 0 < far[0, 1]          # x = 10 under the wheel, 9.25 m in tension


def test_strain_converges_with_the_mode_count_at_a_fixed_patch():
    """Without the tail the retained modes' strain approaches the far series
    as the cut-off rises (the documented table's trend, docs/MODEL.md 11.3)."""
    errors = []
    fx, _ = far_series(25e3, X[0], Y[0], 200.0)
    for c in (2, 5, 10, 20):
        errors.append(abs(far_series(25e3, X[0], Y[0], c)[0] / fx - 1))
    assert errors == sorted(errors, reverse=True) and errors[-1] < 0.02


def test_rainflow_and_miner_against_a_hand_count():
    """ASTM E1049-85 figure 6's history, -2 1 -3 5 -1 3 -4 4 -2: by hand,
    half cycles of ranges 3, 4, 8, 9, 8, 6 and one full cycle of range 4
    (from -1 to 3)."""
    history = [-2, 1, -3, 5, -1, 3, -4, 4, -2]
    cycles = rainflow(history)
    full = cycles[cycles[:, 2] == 1.0]
    half = cycles[cycles[:, 2] == 0.5]
    assert full.tolist() == [[-1.0, 3.0, 1.0]]
    assert sorted((half[:, 1] - half[:, 0]).tolist()) == [3, 4, 6, 8, 8, 9]
    # Miner with a transfer function N = 1e6 eps^-3 in microstrain units, only
    # tension counts: by hand from the cycles' tensile parts
    scale = 1e-6
    life = lambda e: cycles_to_failure(e * scale, k1=1e6 * scale ** 3, k2=3.0, k3=0.0)
    by_hand = (1.0 / life(3.0) + 0.5 * (1.0 / life(1.0) + 1.0 / life(1.0) + 1.0 / life(5.0)
                                        + 1.0 / life(5.0) + 1.0 / life(4.0) + 1.0 / life(4.0)))
    damage = miner_damage(np.array(history) * scale, k1=1e6 * scale ** 3, k2=3.0, k3=0.0)
    assert damage == pytest.approx(by_hand, rel=1e-12)
    assert reversals([0, 1, 1, 2, 1, 1, 0]).tolist() == [0, 2, 0]


def test_static_load_damage_is_repetitions_over_the_transfer_function():
    """n identical strain pulses 0 -> eps -> 0: n cycles of eps, damage
    n / N_f(eps) with the Asphalt Institute's N_f = 0.0796 eps^-3.291 E^-0.854
    (E in psi)."""
    eps, n = 80e-6, 7
    history = np.tile([0.0, eps / 2, eps, eps / 2], n)
    history = np.r_[history, 0.0]
    E = 2400e6
    nf = 0.0796 * eps ** -3.291 * (E / PSI) ** -0.854
    assert miner_damage(history, modulus=E) == pytest.approx(n / nf, rel=1e-12)
    line = np.stack([history, -history])[:, :, None]          # (2, samples, 1)
    damage, peak = damage_along_line(line, PavementParams())
    assert damage[0] == pytest.approx(n / nf, rel=1e-12) and peak == eps
    assert miner_damage(-history) == 0.0                       # compression does no damage


def test_automatic_line_covers_the_stretch_both_axles_cross():
    config = with_strain_line(load_config(overrides=["strain=true"]))
    p, v = config.pavement, config.vehicle
    # front tire at 283.29 + 5 m at run_in, rear at 278.52 + 40 m at the end
    assert p.strain_points == 233 and p.strain_y == v.y0 - v.df
    assert p.strain_x0 == pytest.approx(v.x0 + v.l1 + v.v * 0.5 + 3.5)
    assert p.strain_x1 <= v.x0 - v.l2 + v.v * 4.0 - 3.5
    short = with_strain_line(load_config(overrides=["duration=1", "strain=true"]))
    assert with_strain_line(load_config()).pavement.strain_points == 0   # strain off
    assert short.pavement.strain_points == 0                   # no stretch in 1 s


@pytest.mark.parametrize("values, word", [
    (dict(strain=True, strain_points=3, strain_x0=5.0, strain_x1=4.0), "strain_x0"),
    (dict(strain=True, strain_points=3, strain_x0=5.0, strain_x1=700.0), "strain_x1"),
    (dict(strain=True, strain_points=3, strain_x0=5.0, strain_x1=6.0, strain_y=30.0),
     "strain_y"),
    (dict(strain_points=3, strain_x0=5.0, strain_x1=6.0), "needs strain = true"),
    (dict(strain_depth=1.0), "strain_depth"),
    (dict(patch_a1=-0.1), "patch_a1"),
])
def test_bad_strain_settings_are_one_error(values, word):
    with pytest.raises(ParameterError, match=word):
        PavementParams(**values)


def test_the_truck_patch_file_holds_the_documented_rule():
    """master/data/truck_patches.toml: truck_tire_patch of the paper's static
    wheel loads at 0.7 MPa, to the file's 0.1 mm."""
    from pathlib import Path

    from vehicle_fmu import Vehicle
    config = load_config(Path(__file__).parents[1] / "master" / "data" / "truck_patches.toml")
    a, b = truck_tire_patch(Vehicle(config.vehicle).static_wheel_load, 0.7e6)
    p = config.pavement
    np.testing.assert_allclose([p.patch_a1, p.patch_a2, p.patch_a3, p.patch_a4], a, atol=1e-4)
    np.testing.assert_allclose([p.patch_b1, p.patch_b2, p.patch_b3, p.patch_b4], b, atol=1e-4)


def _truncated_creep_series(pav, force, xe, ye, t, speed=0.0, reach=40.0):
    """Independent sum: the strain (eps_x, eps_y) (m/m) at points xe (m) of
    track ye at time t (s) after a constant patch load ``force`` (N) was put
    on tire 1 at X[0] and moved on at ``speed`` (m/s), from the modes the
    pavement does not retain, each a quasi-static Burgers mode with its own
    asphalt share q_mn (pavement_fmu.tail.burgers_mode_memory: compliance
    1 + sum_k r_k / (s + lambda_k)): U_mn = F_mn / K_mn [sin(a x(t)) + sum_k
    r_k Im(e^(i a x(t)) (1 - e^(-(lambda_k + i a v) t)) / (lambda_k + i a v))],
    Navier's series to a_m, b_n <= reach k."""
    from pavement_fmu.tail import burgers_mode_memory
    s, p, burgers = pav.section, pav.params, pav.burgers
    D, K = s.bending_stiffness, p.K
    k = (K / D) ** 0.25
    a = np.arange(1, int(reach * k * L / np.pi) + 1) * np.pi / L
    b = np.arange(1, int(reach * k * B / np.pi) + 1) * np.pi / B
    s4 = (a[:, None] ** 2 + b[None, :] ** 2) ** 2
    rates, residues = burgers_mode_memory(s.d_asphalt * s4 / (D * s4 + K), p.E1, burgers["A"],
                                          burgers["alpha"], burgers["B"], burgers["beta"])
    x = X[0] + speed * t
    z = rates + 1j * a[:, None] * speed
    creep = (residues * np.imag(np.exp(1j * a[:, None] * x) * -np.expm1(-z * t) / z)).sum(axis=0)
    G = (np.sin(a * x)[:, None] + creep) / (D * s4 + K)
    G[:p.NM, :p.NN] = 0.0                                             # the retained modes
    sx = np.sin(np.outer(a, xe)) * patch_factors(a, [PATCH_A])[0][:, None]
    sy = np.sin(b * ye) * np.sin(b * Y[0]) * patch_factors(b, [PATCH_B])[0]
    zeta = p.h1 - s.z0
    scale = 4.0 * force / (L * B) * zeta
    return scale * np.array([(a[:, None] ** 2 * sx).T @ (G @ sy), sx.T @ (G @ (b ** 2 * sy))])


def _patched_pavement(**kw):
    patches = {f"patch_{side}{i}": v for i in (1, 2, 3, 4)
               for side, v in (("a", PATCH_A), ("b", PATCH_B))}
    return Pavement(PavementParams(L=L, B=B, NM=24, NN=10, beta5=0.0, beta6=0.0, beta7=0.0,
                                   fast_kernel=False, strain=True, **patches, **kw))


def test_line_strain_creeps_as_each_truncated_mode_under_a_standing_load():
    """The line's strain tail with the asphalt's relaxation (docs/MODEL.md
    section 11.2): under a patch load standing from t = 0, the retained modes
    held at rest, the line's strains follow the truncated modes' exact creep
    with each mode's own q (an independent per-mode sum) at c = 2. Measured:
    0.37 % of the largest strain at t = 0 (the tail's table, elastic), 0.38-
    0.51 % later, and the creep itself (4-45 % of the elastic strain from
    0.02 to 2 s) to 0.69-0.82 % of its size; checked to 1 % and 2 %."""
    points = np.linspace(8.0, 12.0, 17)
    pav = _patched_pavement(strain_points=points.size, strain_x0=points[0],
                            strain_x1=points[-1], strain_y=Y[0])
    gauge, force, dt = pav.strain, np.array([1e4, 0.0, 0.0, 0.0]), 2e-3
    rest = np.zeros((24, 10))
    gauge.clear()
    gauge.record(rest, X, Y, force)
    for _ in range(1000):
        gauge.record(rest, X, Y, force, dt)
    history = gauge.history()
    start = _truncated_creep_series(pav, force[0], points, Y[0], 0.0)
    for t in (0.02, 0.1, 0.5, 2.0):
        exact = _truncated_creep_series(pav, force[0], points, Y[0], t)
        model = history[:, int(round(t / dt)), :]
        assert np.abs(model - exact).max() < 1e-2 * np.abs(exact).max(), t
        creep, exact_creep = model - history[:, 0, :], exact - start
        assert np.abs(creep - exact_creep).max() < 2e-2 * np.abs(exact_creep).max(), t
    assert np.abs(exact_creep).max() > 0.3 * np.abs(start).max()      # the creep is real


def test_a_restored_state_repeats_the_lines_strains_and_memory_bitwise():
    """Pavement.get_state / set_state carry the line's memory (a rollback of
    the co-simulation's iterative or adaptive schemes): steps taken again
    from a restored state give the same line history bit for bit."""
    pav = Pavement(PavementParams(L=L, B=B, NM=24, NN=10, fast_kernel=False, strain=True,
                                  strain_points=9, strain_x0=8.0, strain_x1=12.0,
                                  strain_y=Y[0]))
    force = np.array([2e4, 4e4, 2e4, 4e4])

    def steps(count):
        for n in range(count):
            pav.predict(1e-3)
            pav.accept(force * (1.0 + 0.1 * n), X + 0.01 * n, Y)
    pav.start(force, X, Y)
    steps(5)
    saved = pav.get_state()
    steps(5)
    first = pav.strain_history()
    pav.set_state(saved)
    assert pav.strain_history().shape[1] == 6
    steps(5)
    np.testing.assert_array_equal(pav.strain_history(), first)
    assert np.abs(pav.strain.line_memory).max() > 0


@pytest.mark.parametrize("speed", [0.0, 10.0])
def test_tire_strain_creeps_as_each_truncated_mode_under_its_load(speed):
    """The strain tail's memory under the tires (StrainTail.path_memory): tire
    1's patch load put on at t = 0 and standing or moving at 10 m/s, the
    retained modes at rest; the strain at the patch centre against the
    truncated modes' exact per-mode creep (each its own q; an independent
    sum). Measured at 0.1, 0.3, 0.5 s: within 0.22 % (standing) and 0.30 %
    (moving) of the largest strain; checked to 1 %. Without the memory the moving
    load's eps_y would be 5 % low (the check that it matters)."""
    pav = _patched_pavement()
    gauge, force, dt = pav.strain, np.array([1e4, 0.0, 0.0, 0.0]), 1e-3
    rest = np.zeros((24, 10))
    pav.tail.memory(X, Y, np.full(4, speed))            # the speeds the tails are given
    gauge.clear()
    gauge.record(rest, X, Y, force)
    elastic = np.array(gauge.at_tires(rest, X, Y, force))[:, 0]
    for n in range(1, 501):                              # to 5 m from the edge
        x = X + speed * n * dt
        gauge.record(rest, x, Y, force, dt)
        if n in (100, 300, 500):
            model = np.array(gauge.at_tires(rest, x, Y, force))[:, 0]
            exact = _truncated_creep_series(pav, force[0], x[:1], Y[0], n * dt, speed)[:, 0]
            assert np.abs(model - exact).max() < 1e-2 * np.abs(exact).max(), n
    assert abs(exact[1] / elastic[1] - 1) > 0.03
