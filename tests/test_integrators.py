"""Zhai's method and RK4 against closed forms."""
import numpy as np
import pytest

from vrcommon.integrators import (ZhaiState, rk4_affine_coefficients, rk4_step,
                                  zhai_amplification, zhai_stability_limit)


def zhai_oscillator(omega, zeta, dt, t_end, z0=1.0):
    """Integrate z'' + 2 zeta w z' + w^2 z = 0 from (z0, 0) with ZhaiState."""
    def acc(z, v):
        return -omega ** 2 * z - 2 * zeta * omega * v
    s = ZhaiState([z0], [0.0], [acc(z0, 0.0)])
    n = int(round(t_end / dt))
    for _ in range(n):
        s.predict(dt)
        s.accept(acc(s.z, s.v))
    return s.z[0], s.v[0]


def exact_oscillator(omega, zeta, t, z0=1.0):
    wd = omega * np.sqrt(1 - zeta ** 2)
    return z0 * np.exp(-zeta * omega * t) * (np.cos(wd * t) + zeta * omega / wd * np.sin(wd * t))


@pytest.mark.parametrize("zeta", [0.0, 0.05])
def test_zhai_second_order_convergence(zeta):
    # t_end off the extremum of cos, where the phase error would enter squared
    omega, t_end = 2 * np.pi, 2.1
    errors = []
    for dt in [1e-2, 5e-3, 2.5e-3]:
        z, _ = zhai_oscillator(omega, zeta, dt, t_end)
        errors.append(abs(z - exact_oscillator(omega, zeta, t_end)))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(np.abs(orders - 2.0) < 0.15), orders


def test_zhai_undamped_stability_limit_is_two():
    # closed form for psi = phi = 1/2: stable for w dt <= 2
    assert zhai_stability_limit(0.0) == pytest.approx(2.0, abs=1e-9)
    rho = lambda x: np.max(np.abs(np.linalg.eigvals(zhai_amplification(x))))
    assert rho(1.99) <= 1 + 1e-12 < rho(2.01)


def test_zhai_diverges_just_above_limit_and_not_below():
    omega = 100.0
    limit = zhai_stability_limit(0.0) / omega
    z_ok, _ = zhai_oscillator(omega, 0.0, 0.98 * limit, 200 * limit)
    z_bad, _ = zhai_oscillator(omega, 0.0, 1.05 * limit, 200 * limit)
    assert abs(z_ok) < 2.0
    assert abs(z_bad) > 1e3


def test_damping_lowers_the_stability_limit():
    assert zhai_stability_limit(0.05) < zhai_stability_limit(0.01) < 2.0


def test_rk4_fourth_order():
    f = lambda t, x: np.array([-2.0 * x[0] + np.sin(t)])
    exact = lambda t: (np.exp(-2 * t) * 6 / 5 + (2 * np.sin(t) - np.cos(t)) / 5)
    errs = []
    for n in [10, 20, 40]:
        x, dt = np.array([1.0]), 1.0 / n
        for k in range(n):
            x = rk4_step(f, k * dt, x, dt)
        errs.append(abs(x[0] - exact(1.0)))
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(np.abs(orders - 4.0) < 0.2), orders


def test_rk4_affine_closed_form_equals_rk4_step():
    rate, dt = np.array([0.36, 9.8, 300.0]), 2.5e-3
    x = np.array([0.3, -1.2, 2.0])
    c = np.array([1.5, 0.7, -4.0])
    P, Q = rk4_affine_coefficients(rate, dt)
    direct = rk4_step(lambda t, x: -rate * x + c, 0.0, x, dt)
    np.testing.assert_allclose(P * x + Q * c, direct, rtol=1e-14, atol=1e-16)
