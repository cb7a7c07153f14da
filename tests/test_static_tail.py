"""The static tail (pavement_fmu/tail.py, docs/MODEL.md section 10): the
truncated modes' quasi-static share of the deflection at the tires, against
independent sums, the converged static deflection, brute force and the
solver as it was before the tail."""
from pathlib import Path

import numpy as np
import pytest

from master.config import load_config
from master.reference import run_reference
from master.study.modes import modes_for_cutoff, richardson
from pavement_fmu import Pavement, PavementParams
from pavement_fmu.flexibility import retained_flexibility, static_flexibility
from pavement_fmu.tail import burgers_mode_memory
from vrcommon.errors import SimulationError

DATA = Path(__file__).resolve().parent / "data"

#: the paper's vehicle at t = 0 on the paper's plate, and near an edge
X = np.array([283.29, 278.52, 283.29, 278.52])
Y = np.array([10.1, 10.2, 13.9, 13.8])
X_EDGE = X - 277.6
#: Levy's m series to a_M = 200 k, the rest added from its asymptotic term:
#: measured within 2e-8 of the default reach 2000 at these points
REACH = 200.0


def _pavement(**kw):
    return Pavement(PavementParams(**{"fast_kernel": False, **kw}))


@pytest.mark.parametrize("x", [X, X_EDGE], ids=["mid-plate", "near-edge"])
def test_tail_flexibility_is_levy_less_navier(x):
    """Independent method: Levy's single series summed point pair by point
    pair (static_flexibility) less the retained double series, against the
    tail's FFT table of T(d) looked up at x_i - x_j and x_i + x_j."""
    pav = _pavement(NM=365, NN=15)
    s = pav.section
    exact = static_flexibility(s.bending_stiffness, pav.params.K, pav.params.L, pav.params.B, x, Y,
                               reach=REACH)
    kept = retained_flexibility(s.bending_stiffness, pav.params.K, pav.params.L, pav.params.B,
                                365, 15, x, Y)
    tail = pav.tail.flexibility(x, Y)
    np.testing.assert_allclose(tail, exact - kept, rtol=0, atol=1e-6 * np.abs(exact).max())
    np.testing.assert_allclose(tail, tail.T, rtol=1e-12)
    # the tail is what the truncation leaves out: 40 % under the tire at c = 1
    assert np.all(np.diag(tail) / np.diag(exact) > 0.3)


def test_retained_modes_plus_tail_give_the_exact_static_deflection():
    """A linear elastic plate at rest under constant forces: the retained
    modes' static deflection plus R F equals the converged static deflection
    (Levy's series, exact), whatever the truncation; without the tail it
    falls short by the truncated share."""
    forces = np.array([31e3, 63e3, 38e3, 51e3])
    linear = dict(beta5=0.0, beta6=0.0, beta7=0.0, viscoelastic=False)
    s, p = _pavement(NM=1, NN=1).section, PavementParams()
    exact = static_flexibility(s.bending_stiffness, p.K, p.L, p.B, X, Y, reach=REACH) @ forces
    for nm, nn in [(60, 4), (365, 15)]:
        pav = _pavement(NM=nm, NN=nn, **linear)
        pav.start(forces, X, Y)
        w = pav.contact(X, Y, np.zeros(4), forces)[2]
        np.testing.assert_allclose(w, exact, rtol=1e-6)
        bare = _pavement(NM=nm, NN=nn, static_tail=False, **linear)
        bare.start(forces, X, Y)
        assert np.all(bare.contact(X, Y, np.zeros(4))[2] < 0.9 * exact)


def test_burgers_mode_memory_has_the_modes_creep_limits():
    """Closed form of one quasi-static Burgers mode: the relaxation part of
    its compliance starts at 0 and ends at q / (1 - q) (the asphalt's share
    q gone), its rate at the start is q (A alpha + B beta) / E1."""
    pav = _pavement(NM=10, NN=2)
    b, E1 = pav.burgers, pav.params.E1
    for q in (0.1, 0.4, 0.41):
        rates, residues = burgers_mode_memory(q, E1, b["A"], b["alpha"], b["B"], b["beta"])
        assert np.all(rates > 0)
        assert np.sum(residues / rates) == pytest.approx(q / (1 - q), rel=1e-12)
        assert np.sum(residues) == pytest.approx(q * (b["A"] * b["alpha"] + b["B"] * b["beta"])
                                                 / E1, rel=1e-12)


def _standing_creep(tail, x, y, force):
    """(R F (m), shape (4,), and tire 1's w after 40 s (m), 15 times the slow
    time 1 / lambda1): the tail under a constant force standing at x, y."""
    tail.start(force, y)
    instant = tail.flexibility(x, y) @ force
    tail.memory(x, y, np.zeros(4))
    for _ in range(400):
        tail.predict(0.1)
        tail.accept(force)
    return instant, instant[0] + tail.memory(x, y, np.zeros(4))[0]


def test_standing_load_creeps_to_the_relaxed_tail():
    """At v = 0 under a constant force the tail creeps from R(E1) to the
    flexibility with the asphalt relaxed (D = D_base, the Burgers asphalt has
    no long-time modulus): Levy less Navier at D_base, an independent sum.
    The tail's one asphalt share q stands for the modes' spread of it, which
    leaves the relaxed value short by 4.8 %, 0.68 % and 0.14 % at c = 1, 2, 3
    (measured); at c = 2 the check is to 1 %."""
    pav = _pavement(NM=729, NN=29, beta5=0.0, beta6=0.0, beta7=0.0)
    tail, s, p = pav.tail, pav.section, pav.params
    force = np.array([1e4, 0.0, 0.0, 0.0])
    x = np.array([300.0, 295.0, 300.0, 295.0])
    instant, w = _standing_creep(tail, x, Y, force)
    relaxed = (static_flexibility(s.d_base, p.K, p.L, p.B, x[:1], Y[:1], reach=REACH)
               - retained_flexibility(s.d_base, p.K, p.L, p.B, 729, 29, x[:1], Y[:1]))[0, 0]
    assert w == pytest.approx(relaxed * force[0], rel=1e-2)
    assert instant[0] < 0.8 * w                 # the creep is real: the asphalt is 41 % of D


#: a 60 m x 8 m plate under the paper's truck, short run: the brute-force
#: ladder to c = 14 costs 35,000 modes, not a million
SMALL = ["L=60", "B=8", "x0=30", "y0=4", "duration=1.0", "run_in=0.3", "integrator=1",
         "dt=1e-3", "preroll=3"]


def test_tail_at_c2_is_within_half_a_percent_of_brute_force():
    """Brute force: the ladder without the tail at c = 8, 10, 12, 14,
    extrapolated by the ladder's own Richardson fit (master.study.modes);
    the tail at c = 2 is within 0.5 % of it (without the tail c = 2 is about
    12 % low)."""
    base = load_config(overrides=SMALL)
    ladder = []
    for c in (8, 10, 12, 14):
        nm, nn = modes_for_cutoff(base, c)
        ladder.append(run_reference(base.replace(NM=nm, NN=nn, static_tail=False))[1]["MZr"])
    converged, _ = richardson([8, 10, 12, 14], ladder)
    nm, nn = modes_for_cutoff(base, 2)
    with_tail = run_reference(base.replace(NM=nm, NN=nn))[1]["MZr"]
    without = run_reference(base.replace(NM=nm, NN=nn, static_tail=False))[1]["MZr"]
    assert with_tail == pytest.approx(converged, rel=5e-3)
    assert without < 0.95 * converged


@pytest.mark.parametrize("case", ["zhai_fused", "exponential_numpy"])
def test_without_the_tail_the_solver_is_bit_identical_to_before(case):
    """tests/data/before_tail.npz: the reference solver's rows at commit
    db800cc, before the tail existed (tests/data/make_before_tail.py wrote
    them); static_tail = false reproduces every bit of every column stored
    there (the strain columns came later, issue 15)."""
    overrides = {"zhai_fused": [], "exponential_numpy": ["integrator=1", "dt=1e-3",
                                                         "fast_kernel=false"]}[case]
    rows, _ = run_reference(load_config(overrides=["NM=40", "NN=5", "duration=0.12",
                                                   "preroll=0.5", "run_in=0.05", "dt=1.25e-4",
                                                   "static_tail=false"] + overrides))
    before = np.load(DATA / "before_tail.npz")
    stored = [c for c in rows.dtype.names if f"{case}/{c}" in before.files]
    assert len(stored) == len(rows.dtype.names) - 12
    for column in stored:
        np.testing.assert_array_equal(rows[column], before[f"{case}/{column}"], err_msg=column)


def test_tail_adds_a_loop_gain_of_about_a_thousandth():
    """docs/MODEL.md section 10: kt R_ii, the gain of the tire <-> surface
    loop that the tail closes, at the baseline's c = 2 (closed form: the
    tail's share of P / (8 sqrt(D K)) times kt)."""
    pav = _pavement(NM=729, NN=29)
    cfg = load_config()
    kt = np.array([cfg.vehicle.kt1, cfg.vehicle.kt2, cfg.vehicle.kt3, cfg.vehicle.kt4])
    gain = kt * np.diag(pav.tail.flexibility(X, Y))
    s = pav.section
    point = 1.0 / (8.0 * np.sqrt(s.bending_stiffness * pav.params.K))
    assert np.all((gain > 0.1 * kt * point) & (gain < 0.2 * kt * point))
    assert 5e-4 < gain.max() < 5e-3


@pytest.mark.fmu
def test_pavement_fmu_declares_that_the_forces_feed_through_to_the_surface(fmus):
    """With the tail, zc_i and w_i depend on every Ft_j at the same instant:
    the model structure says so (an FMI master that orders its calls by the
    declared dependencies must see the loop); vzc_i does not."""
    from fmpy import read_model_description
    md = read_model_description(str(fmus["pavement"]))
    name_of = {i + 1: v.name for i, v in enumerate(md.modelVariables)}
    deps = {u.variable.name: {name_of[d] if isinstance(d, int) else d.name
                              for d in (u.dependencies or [])} for u in md.outputs}
    forces = {f"Ft{j}" for j in (1, 2, 3, 4)}
    for i in (1, 2, 3, 4):
        assert forces <= deps[f"zc{i}"] and forces <= deps[f"w{i}"]
        assert not forces & deps[f"vzc{i}"]


def test_yielding_tires_reach_the_fixed_point_in_two_tire_law_evaluations():
    """master.coupling.YieldingTires: F = f(zc - R F) to the start-up loop's
    tolerance, checked by evaluating the vehicle's own tire law at the
    returned surface; from the last step's forces one Newton step with the
    tangent stiffness reaches round-off, so the tire law runs twice (a
    Jacobian of the linear tires alone would need three), at the
    baseline's c = 2 with the paper's tire nonlinearity and a hundred times
    it (measured second residual 5e-12 and 5e-10 N against a tolerance of
    1.3e-9 N; at c = 0.16, loop gain 0.013, the hundredfold one takes three)."""
    from master.coupling import INIT_ATOL_N, INIT_RTOL
    from master.reference import ReferenceSolver
    for beta1 in (0.01, 1.0):
        solver = ReferenceSolver(load_config(overrides=[
            "NM=729", "NN=29", "duration=0.05", "run_in=0", "preroll=0.2",
            f"beta1={beta1}"]))
        for _ in range(20):
            solver.step()
        veh, pav, tires = solver.vehicle, solver.pavement, solver.tires
        law = veh.tire_forces
        pav.predict(solver.dt)
        veh.predict(solver.dt)
        x, y, vx = veh.contact_positions(solver.t + solver.dt)
        zc, vzc, _ = pav.contact(x, y, vx)
        R = pav.contact_flexibility(x, y)
        surface, dynamic = tires.solve(zc, vzc, R, solver.force)
        assert tires.evaluations == 2
        # the solve compiled is the function as written, bit for bit
        from master.coupling import CONVERGED, yielding_tire_newton
        status, plain_surface, plain_dynamic, _, _, _, evaluations = yielding_tire_newton(
            zc, vzc, R, solver.force, *veh.tire_law())
        assert (status, evaluations) == (CONVERGED, 2)
        assert plain_surface.tobytes() == surface.tobytes()
        assert plain_dynamic.tobytes() == dynamic.tobytes()
        force = np.linalg.solve(R, zc - surface)          # the forces the surface yielded to
        again = law(surface, vzc)
        # the last Newton step is applied to the law linearised: the rest,
        # beta1 kt (R step)^2, is below round-off
        np.testing.assert_allclose(again, dynamic, rtol=0, atol=1e-12 * np.abs(again).max())
        assert np.abs(again - force).max() <= INIT_RTOL * np.abs(again).max() + INIT_ATOL_N


def test_tracks_mirrored_about_the_centre_line_keep_a_mirrored_tail():
    """Found by the symmetric-vehicle property test (tests/test_robustness.py):
    the tail's tracks were rounded to the micrometre as y, which moves two
    tracks mirrored about y = B/2 by up to half a micrometre in opposite
    senses (here 7.16015625 m -> 7.160156 m, 9.58203125 m -> 9.582031 m), so
    R lost the mirror symmetry at 7e-10 and the vehicle rolled at 1e-9 of its
    pitch. Rounded as distances from the centre line, mirrored tires see the
    same flexibility to round-off."""
    B, d = 16.7421875, 1.2109375
    pav = _pavement(NM=8, NN=4, B=B)
    x = np.array([283.29, 278.52, 283.29, 278.52])
    y = np.array([B / 2 - d, B / 2 - 2.0, B / 2 + d, B / 2 + 2.0])
    R = pav.tail.flexibility(x, y)
    np.testing.assert_allclose(np.diag(R)[[2, 3]], np.diag(R)[[0, 1]], rtol=1e-13)
    np.testing.assert_allclose(R[2, 3], R[0, 1], rtol=1e-13)


def test_neumann_series_meets_its_remainder_bound():
    """master.coupling's (I + G)^-1 r by the series, with the terms chosen for
    a remainder below the target: against a direct solve (an independent
    method), for loop gains from the baseline's 2e-3 to the series' limit."""
    from master.coupling import NEUMANN_MAX_GAIN, _neumann_solve, _neumann_terms
    rng = np.random.default_rng(5)
    for norm in (2e-3, 1.3e-2, 0.99 * NEUMANN_MAX_GAIN):
        G = rng.uniform(-1.0, 1.0, (4, 4))
        G *= norm / np.abs(G).sum(axis=1).max()
        for size, target in ((17.0, 1e-12), (1e-10, 1e-12), (1e-13, 1e-12)):
            r = rng.uniform(-1.0, 1.0, 4)
            r *= size / np.abs(r).max()
            terms = _neumann_terms(norm, size, target)
            exact = np.linalg.solve(np.eye(4) + G, r)
            assert np.abs(_neumann_solve(G, r, terms) - exact).max() <= target + 1e-15 * size
            if terms > 1:        # one term fewer would not do in the bound
                assert norm ** (terms - 1) * size / (1 - norm) > target


# -- contact patches (issue 15): the tail's strip sums with the patch factors ------------
#: a 60 m x 8 m plate under the paper's truck with Huang's truck-tire patches
#: (master/data/truck_patches.toml): the far double series stays cheap
PATCH_X = np.array([33.29, 28.52, 33.29, 28.52])
PATCH_Y = np.array([2.1, 2.2, 5.9, 5.8])
PATCH_A = np.array([0.2283, 0.3391, 0.2283, 0.3391])
PATCH_B = np.array([0.1572, 0.2335, 0.1572, 0.2335])


def _patched(**kw):
    sizes = {f"patch_{side}{i + 1}": float(v) for side, values in (("a", PATCH_A),
             ("b", PATCH_B)) for i, v in enumerate(values)}
    return _pavement(L=60.0, B=8.0, **sizes, **kw)


def _navier_patch_flexibility(D, K, L, B, keep=(0, 0), reach=300.0):
    """Independent sum: the patch-mean deflection at each tire under a unit
    uniform load on each tire's patch, Navier's double series
    (4 / (L B)) sum sin sin sinc sinc ... / (D (a^2 + b^2)^2 + K) over the
    modes m > keep[0] or n > keep[1], to a_m, b_n <= reach k (measured: 300
    and 400 agree to 1e-10; the patch factors make the terms fall fast)."""
    from pavement_fmu.patch import patch_factors
    k = (K / D) ** 0.25
    a = np.arange(1, int(reach * k * L / np.pi) + 1) * np.pi / L
    b = np.arange(1, int(reach * k * B / np.pi) + 1) * np.pi / B
    px = np.sin(np.outer(PATCH_X, a)) * patch_factors(a, PATCH_A)
    py = np.sin(np.outer(PATCH_Y, b)) * patch_factors(b, PATCH_B)
    R = np.zeros((4, 4))
    for start in range(0, len(a), 2000):
        G = 1.0 / (D * (a[start:start + 2000, None] ** 2 + b[None, :] ** 2) ** 2 + K)
        kept = max(0, min(keep[0] - start, G.shape[0]))
        G[:kept, :keep[1]] = 0.0
        rows = px[:, start:start + 2000]
        R += np.einsum("im,jm,mn,in,jn->ij", rows, rows, G, py, py, optimize=True)
    return R * 4.0 / (L * B)


def test_patch_tail_plus_retained_modes_give_the_exact_patch_deflection():
    """A linear elastic plate at rest under four patch loads: the retained
    modes plus the patch-aware tail give the patch-mean deflection of the far
    Navier series (an independent sum), at two truncations (measured 2.8e-6
    and 3.2e-7, the table's linear interpolation at TAIL_REACH; the
    point-load tail it replaces was off by 4 % of MZr here)."""
    forces = np.array([31e3, 63e3, 38e3, 51e3])
    linear = dict(beta5=0.0, beta6=0.0, beta7=0.0, viscoelastic=False)
    probe = _patched(NM=1, NN=1)
    exact = _navier_patch_flexibility(probe.section.bending_stiffness, probe.params.K,
                                      60.0, 8.0) @ forces
    for nm, nn in [(40, 3), (150, 8)]:
        pav = _patched(NM=nm, NN=nn, **linear)
        pav.start(forces, PATCH_X, PATCH_Y)
        w = pav.contact(PATCH_X, PATCH_Y, np.zeros(4), forces)[2]
        np.testing.assert_allclose(w, exact, rtol=1e-5)
        assert np.abs(w / exact - 1).max() < 0.1 * np.abs(
            _point_tail_deflection(nm, nn, forces, linear) / exact - 1).max()


def _point_tail_deflection(nm, nn, forces, linear):
    """The retained patch modes with the point load's tail (the tail before
    it had the patch factors): the patch sizes are seen by the modes only."""
    pav = _patched(NM=nm, NN=nn, **linear)
    point = _pavement(L=60.0, B=8.0, NM=nm, NN=nn, **linear).tail
    pav.start(forces, PATCH_X, PATCH_Y)
    bare = pav.contact(PATCH_X, PATCH_Y, np.zeros(4), np.zeros(4))[2] \
        - pav.tail.flexibility(PATCH_X, PATCH_Y) @ np.zeros(4)
    return bare + point.flexibility(PATCH_X, PATCH_Y) @ forces


def test_patch_tail_creeps_to_the_relaxed_patch_tail():
    """At v = 0 under a constant patch load the tail creeps from its E1 value
    to the truncated modes' flexibility with the asphalt relaxed (D = D_base):
    the far Navier series over the truncated modes alone at D_base, an
    independent sum. The tail's one asphalt share q leaves it short by
    0.51 % at c = 2 for the point load on this plate, 0.39 % for the patch
    (measured); the check is to 1 %."""
    pav = _patched(NM=73, NN=10, beta5=0.0, beta6=0.0, beta7=0.0)    # c = 2
    tail, s, p = pav.tail, pav.section, pav.params
    force = np.array([1e4, 0.0, 0.0, 0.0])
    instant, w = _standing_creep(tail, PATCH_X, PATCH_Y, force)
    relaxed = _navier_patch_flexibility(s.d_base, p.K, 60.0, 8.0, keep=(73, 10))[0, 0]
    assert w == pytest.approx(relaxed * force[0], rel=1e-2)
    assert instant[0] < 0.8 * w


def test_yielding_tires_name_a_divergence():
    """The compiled solve hands its failures back as a status, and
    YieldingTires raises them named: forces that are not finite (a NaN
    surface), and a Newton that stalls (a loop gain far above one with the
    tires' stiffness changing: R of kilometres per newton)."""
    from master.coupling import YieldingTires
    from vehicle_fmu import Vehicle
    vehicle = Vehicle()
    vehicle.start(np.zeros(4), np.zeros(4))
    tires = YieldingTires(vehicle)
    R = np.diag(np.full(4, 1e-9))
    with pytest.raises(SimulationError, match=r"t = 1\.5 s: tire forces \[nan.*yielding surface"):
        tires.solve(np.full(4, np.nan), np.zeros(4), R, np.full(4, 1e3), t=1.5)
    with pytest.raises(SimulationError, match=r"t = 2 s: the tire forces on the yielding surface "
                                              r"did not converge \(forces up to .* N, last change"):
        tires.solve(np.full(4, -1.0), np.zeros(4), np.diag(np.full(4, 1e3)), np.full(4, 1e3),
                    t=2.0)
    surface, dynamic = tires.solve(np.full(4, 1e-3), np.zeros(4), R, np.zeros(4))
    np.testing.assert_allclose(vehicle.tire_forces(surface, np.zeros(4)), dynamic, rtol=1e-12)
