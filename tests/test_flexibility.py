"""The static flexibility of the plate on its foundation
(pavement_fmu/flexibility.py), the first piece of the static tail (docs/MODEL.md
section 10), against independent sums and a closed form."""
import numpy as np
import pytest

from pavement_fmu import Pavement, PavementParams
from pavement_fmu.flexibility import retained_flexibility, static_flexibility

PARAMS = PavementParams()
SECTION = Pavement(PavementParams(NM=2, NN=2)).section
D, K = SECTION.bending_stiffness, PARAMS.K
#: characteristic length of the plate on its foundation (m), about 0.52 m
ELL = (D / K) ** 0.25


def test_a_load_far_from_the_edges_deflects_as_on_an_infinite_plate():
    """Closed form: w = P / (8 sqrt(D K)) under a point load on an infinite
    plate on a Winkler foundation. At the middle of the 600 m x 24 m plate
    the nearest edge is 12 m = 23 characteristic lengths away; the edges'
    share decays like exp(-r / (sqrt(2) ELL)), below 1e-7 there."""
    R = static_flexibility(D, K, PARAMS.L, PARAMS.B, [300.0], [12.0])
    assert R[0, 0] == pytest.approx(1.0 / (8.0 * np.sqrt(D * K)), rel=1e-7)


def test_levy_sum_equals_navier_double_series_on_a_small_plate():
    """Independent sum: Navier's double series, directly. Off the load point
    it converges fast (to round-off at 2000 x 2000 modes); at the load point
    like 1/N^2 (measured: -2.0e-4, -1.24e-5, -7.7e-7 at N = 500, 2000,
    8000), so there Richardson's extrapolation of N = 2000 and 8000 is the
    reference."""
    L, B = 20.0, 8.0
    x, y = np.array([9.0, 11.3, 4.0]), np.array([3.0, 4.6, 1.0])
    exact = static_flexibility(D, K, L, B, x, y)
    coarse = retained_flexibility(D, K, L, B, 2000, 2000, x, y)
    fine = retained_flexibility(D, K, L, B, 8000, 8000, x, y)
    off = ~np.eye(3, dtype=bool)
    np.testing.assert_allclose(fine[off], exact[off], rtol=1e-12, atol=1e-12 * exact.max())
    extrapolated = (16.0 * np.diag(fine) - np.diag(coarse)) / 15.0
    np.testing.assert_allclose(extrapolated, np.diag(exact), rtol=1e-7)
    # and the truncation error of the double series is what the tail must add
    assert np.all(np.diag(exact) - np.diag(fine) > 0)


def test_flexibility_is_symmetric_and_reciprocal():
    """Maxwell-Betti: R_ij = R_ji, also for point sets given separately."""
    x, y = np.array([283.3, 278.5, 283.3, 278.5]), np.array([10.1, 10.2, 13.9, 13.8])
    R = static_flexibility(D, K, PARAMS.L, PARAMS.B, x, y)
    np.testing.assert_allclose(R, R.T, rtol=1e-12)
    across = static_flexibility(D, K, PARAMS.L, PARAMS.B, x[:1], y[:1], x[1:], y[1:])
    np.testing.assert_allclose(across[0], R[0, 1:], rtol=1e-12)


def test_retained_part_is_the_models_own_static_deflection():
    """The retained flexibility is the static part of pavement_fmu.model's
    modes: unit forces through the model's modal load, U = R / K1 (its
    linear modal stiffness) and its deflection give the same matrix."""
    model = Pavement(PavementParams(NM=60, NN=12))
    x, y = np.array([283.3, 278.5, 283.3, 278.5]), np.array([10.1, 10.2, 13.9, 13.8])
    by_model = np.empty((4, 4))
    for j in range(4):
        force = np.eye(4)[j]
        U = model.modal_load(force, x, y) / model.modal_stiffness
        by_model[:, j] = model.deflection(x, y, U, np.zeros_like(U))[0]
    mine = retained_flexibility(model.section.bending_stiffness, model.params.K, model.params.L,
                                model.params.B, 60, 12, x, y)
    np.testing.assert_allclose(mine, by_model, rtol=1e-12)


def test_the_retained_share_at_the_cut_offs_of_docs_model():
    """The retained modes' share of the exact static deflection under a tire
    at the cut-off c (modes up to wavenumber c / l, master.study.modes):
    docs/MODEL.md section 7 and the issue give 59 %, 87 % and 98 % at c = 1,
    2 and 5; what the tail adds is the rest."""
    from master.config import load_config
    from master.study.modes import modes_for_cutoff
    config = load_config()
    x, y = np.array([300.0]), np.array([12.0])
    exact = static_flexibility(D, K, PARAMS.L, PARAMS.B, x, y)[0, 0]
    shares = [retained_flexibility(D, K, PARAMS.L, PARAMS.B, *modes_for_cutoff(config, c),
                                   x, y)[0, 0] / exact for c in (1.0, 2.0, 5.0)]
    # the figures are whole percents (59.6 % is quoted as 59 %): their resolution
    assert shares == pytest.approx([0.59, 0.87, 0.98], abs=0.01)
