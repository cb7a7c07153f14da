"""Dynamic load coefficients (master.results.load_coefficients, docs/MODEL.md
section 6): the linear vehicle on a rigid ISO road against the closed form
from its frequency response and the road's harmonics."""
import numpy as np
import pytest

from master.results import DTYPE, load_coefficients
from pavement_fmu import IsoRoad
from pavement_fmu.road import ISO_CLASS_GD0, TRACK_OF_TIRE
from vehicle_fmu import Vehicle, VehicleParams

LINEAR = VehicleParams(beta1=0.0, beta2=0.0, beta3=0.0, beta4=0.0, damper_exponent=1.0)
#: a 60 m period keeps the run short: the response repeats every 60 / v = 2 s
ROAD = dict(level=ISO_CLASS_GD0[3], waviness=2.0, n_min=0.05, n_max=3.0, seed=11, period=60.0)
DT = 1.25e-4


def harmonic_response(vehicle, road):
    """Steady state of the linear vehicle on the rigid road, harmonic by
    harmonic: M z'' + C z' + K z = W^T (kt zc + ct zc') with
    zc_i = Re(u_ik e^{i Omega_k t}), u_ik = A_k exp(i (omega_k x_i(0) +
    phase_k of tire i's track)), Omega_k = omega_k v. Returns the complex
    amplitudes of z (K, 7), of the dynamic tire forces (K, 4), and Omega (K,)."""
    K, C = vehicle.linear_matrices()
    M = np.diag(vehicle.mass)
    W = np.hstack([np.zeros((4, 3)), np.eye(4)])
    v = vehicle.params.v
    x = vehicle.params.x0 + vehicle.contact_dx
    Z, F = [], []
    omega = road._omega * v
    for k, (amplitude, wavenumber) in enumerate(zip(road.amplitudes, road._omega)):
        u = amplitude * np.exp(1j * (wavenumber * x + road.phases[TRACK_OF_TIRE, k]))
        tire = vehicle.kt + 1j * omega[k] * vehicle.ct
        z = np.linalg.solve(K - omega[k] ** 2 * M + 1j * omega[k] * C, W.T @ (tire * u))
        Z.append(z)
        F.append(tire * (u - W @ z))
    return np.array(Z), np.array(F), omega


def test_dlc_of_the_linear_vehicle_matches_its_frequency_response():
    """Closed form: over one period of the road (the harmonics are multiples
    of 1 / period) the variance of tire i's force is sum_k |F_ik|^2 / 2, so
    DLC_i = sqrt(that) / static wheel load. The simulation starts in the
    closed form's own steady state (no start-up transient, which decays
    over tens of seconds) and runs one period with Zhai's method; measured
    agreement 4e-7 to 8e-7 at dt = 0.125 ms (1.3e-7 to 3e-7 at half of it:
    the method's error), asserted to 5e-6."""
    vehicle = Vehicle(LINEAR)
    road = IsoRoad(**ROAD)
    Z, F, omega = harmonic_response(vehicle, road)
    closed = np.sqrt((np.abs(F) ** 2).sum(axis=0) / 2) / vehicle.static_wheel_load

    steps = int(round(road.period / LINEAR.v / DT))
    z0 = (Z * np.exp(1j * omega * 0.0)[:, None]).sum(axis=0).real
    v0 = (Z * (1j * omega)[:, None]).sum(axis=0).real
    x, _, vx = vehicle.contact_positions(0.0)
    forces = [vehicle.start(*road.rigid_surface(x, vx), z0, v0)]
    for n in range(1, steps):
        vehicle.predict(DT)
        x, _, vx = vehicle.contact_positions(n * DT)
        forces.append(vehicle.accept(*road.rigid_surface(x, vx)))
    rows = np.zeros(steps, dtype=DTYPE)
    rows["time"] = DT * np.arange(steps)
    for i, column in enumerate(np.array(forces).T, start=1):
        rows[f"Ft{i}"] = column
    result = load_coefficients(rows, vehicle.static_wheel_load)
    simulated = np.array([result[f"DLC{i}"] for i in range(1, 5)])
    np.testing.assert_allclose(simulated, closed, rtol=5e-6)
    # the peak dynamic load is the largest |force| of the history
    assert result["peak_dynamic_load_N"] == np.max(np.abs(
        np.column_stack([rows[f"Ft{i}"] for i in range(1, 5)])))


def test_dlc_is_the_same_with_the_static_loads_in_the_forces():
    rows = np.zeros(5, dtype=DTYPE)
    rows["time"] = np.arange(5.0)
    static = np.array([4.0e4, 5.0e4, 4.0e4, 5.0e4])
    for i in range(4):
        rows[f"Ft{i + 1}"] = np.array([1.0, -2.0, 3.0, 0.5, -1.5]) * 1e3 * (i + 1)
    dynamic = load_coefficients(rows, static)
    shifted = rows.copy()
    for i in range(4):
        shifted[f"Ft{i + 1}"] += static[i]
    assert load_coefficients(shifted, static, static_loads=True) == pytest.approx(dynamic,
                                                                                  rel=1e-12)
    # by hand: population std of [1, -2, 3, 0.5, -1.5] kN is 1.7720 kN; over 40 kN
    assert dynamic["DLC1"] == pytest.approx(np.std([1.0, -2.0, 3.0, 0.5, -1.5]) * 1e3 / 4.0e4)
    assert dynamic["peak_dynamic_load_N"] == 12e3


def test_the_reference_summary_reports_the_coefficients():
    from master.config import load_config
    from master.reference import run_reference
    rows, summary = run_reference(load_config(overrides=dict(NM=20, NN=4, duration=0.3,
                                                             preroll=0.5, run_in=0.1)))
    expected = load_coefficients(rows, Vehicle(VehicleParams()).static_wheel_load, run_in=0.1)
    for key, value in expected.items():
        assert summary[key] == value
