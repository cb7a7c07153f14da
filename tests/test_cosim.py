"""Coupling verification: the fmpy co-simulation of the two FMUs against the
monolithic reference solver (the FMUs integrate with the reference's dt, so
what differs is the coupling alone)."""
import numpy as np
import pytest

from master.config import load_config
from master.cosim import run_cosim
from master.reference import run_reference
from master.cosim.verify import verify
from vrcommon.errors import SimulationError

pytestmark = pytest.mark.fmu

SHORT = ["NM=40", "NN=8", "preroll=2", "duration=0.3", "run_in=0"]


@pytest.fixture(scope="module")
def result(fmu_dir):
    schemes = (("jacobi", 0), ("jacobi", 1), ("gauss-seidel", 0), ("gauss-seidel", 1))
    return verify(load_config(overrides=SHORT), multiples=(8, 4, 2), schemes=schemes,
                  fmu_dir=fmu_dir)


def orders(result, algorithm, extrapolation):
    rows = [e for e in result["table"]
            if e["algorithm"] == algorithm and e["extrapolation"] == extrapolation]
    errors = [e["ab"] for e in rows]
    assert all(a > b for a, b in zip(errors, errors[1:])), errors  # falls as H shrinks
    return [o for e in rows if e["order"] for o in e["order"].values()]


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_zero_order_hold_converges_at_first_order(result, algorithm):
    assert np.all(np.abs(np.array(orders(result, algorithm, 0)) - 1.0) < 0.15)


@pytest.mark.parametrize("algorithm", ["jacobi", "gauss-seidel"])
def test_linear_extrapolation_converges_at_second_order(result, algorithm):
    assert np.all(np.abs(np.array(orders(result, algorithm, 1)) - 2.0) < 0.2)


def test_iterative_at_the_reference_step_reproduces_the_reference(fmu_dir):
    cfg = load_config(overrides=SHORT)
    ref_rows, ref = run_reference(cfg)
    rows, summary = run_cosim(cfg, "iterative", fmu_dir=fmu_dir)
    assert summary["step"] == cfg.simulation.dt
    np.testing.assert_array_equal(rows["time"], ref_rows["time"])
    for name in rows.dtype.names[1:]:
        # roll is round-off (1e-20 rad) on this symmetric road: floor the scale
        scale = max(np.abs(ref_rows[name]).max(), 1e-12)
        assert np.abs(rows[name] - ref_rows[name]).max() <= 1e-6 * scale, name
    assert summary["MA1"] == pytest.approx(ref["MA1"], rel=1e-9)
    assert summary["MZr"] == pytest.approx(ref["MZr"], rel=1e-9)


def test_iteration_cap_reports_and_keeps_the_rows(fmu_dir):
    cfg = load_config(overrides=SHORT)
    with pytest.raises(SimulationError, match="did not converge at t = 0 s after 1 iterations") as info:
        run_cosim(cfg, "iterative", step=4 * cfg.simulation.dt, fmu_dir=fmu_dir,
                  max_iterations=1, tolerance=1e-14)
    assert len(info.value.rows) == 1          # the initial point was recorded
