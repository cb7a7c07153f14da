"""The monolithic reference solver: invariants, equilibrium, step checks."""
import numpy as np
import pytest

from master.config import load_config
from master.reference import ReferenceSolver, run_reference
from vrcommon.errors import ParameterError

SMALL = ["NM=60", "NN=6", "duration=0.6", "run_in=0.1", "preroll=1.0", "dt=5e-4"]


def test_small_run_gives_finite_positive_responses():
    rows, s = run_reference(load_config(overrides=SMALL))
    assert np.isfinite(rows.view((float, len(rows.dtype.names)))).all()
    assert s["MA1"] > 0 and s["MZr"] > 0
    assert rows["time"][-1] == pytest.approx(0.6)
    assert np.all(np.diff(rows["time"]) > 0)


def test_smooth_road_without_static_loads_stays_exactly_at_rest():
    rows, s = run_reference(load_config(overrides=SMALL + ["A_r=0"]))
    assert s["MA1"] == 0.0 and s["MZr"] == 0.0


def test_vehicle_with_gravity_on_elastic_pavement_stays_in_equilibrium():
    """Smooth road, static wheel loads on an elastic plate: the start is the
    coupled static equilibrium, so nothing moves; the deflection under tire 2
    is the static series (the solver's own static start, checked against the
    independent series in test_pavement)."""
    cfg = load_config(overrides=SMALL + ["A_r=0", "static_loads=true", "viscoelastic=false",
                                         "preroll=0", "v=0"])
    solver = ReferenceSolver(cfg)
    w0 = solver.w.copy()
    assert np.all(w0 > 0)
    for _ in range(400):
        solver.step()
    np.testing.assert_allclose(solver.w, w0, rtol=1e-6)
    assert abs(solver.vehicle.body_acceleration()) < 1e-6
    np.testing.assert_allclose(solver.force, solver.vehicle.static_wheel_load, rtol=1e-6)


def test_step_above_stability_limit_is_refused_with_the_largest_stable_step():
    with pytest.raises(ParameterError, match=r"dt=.*largest stable step"):
        ReferenceSolver(load_config(overrides=["NM=200", "NN=20", "dt=0.01"]))


def test_symmetric_vehicle_and_road_give_no_roll():
    rows, _ = run_reference(load_config(overrides=SMALL))
    assert np.abs(rows["phi"]).max() < 1e-12 * np.abs(rows["theta"]).max() + 1e-18


def test_preroll_removes_the_start_transient():
    """With the pre-roll, the body acceleration over the first second already
    has the amplitude a long run from rest settles to (the reference value:
    seconds 14-15 of a run started at rest); from rest it is far off."""
    base = ["NM=20", "NN=4", "dt=5e-4", "run_in=0"]
    long_rows, _ = run_reference(load_config(overrides=base + ["duration=15", "preroll=0"]))
    t = long_rows["time"]
    settled = np.abs(long_rows["ab"][t >= 14.0]).max()
    from_rest = np.abs(long_rows["ab"][t <= 1.0]).max()
    rows, _ = run_reference(load_config(overrides=base + ["duration=1", "preroll=12"]))
    assert np.abs(rows["ab"]).max() == pytest.approx(settled, rel=2e-3)
    assert from_rest > 1.2 * settled
