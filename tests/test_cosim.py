"""Coupling verification: the fmpy co-simulation of the two FMUs against the
monolithic reference solver (the FMUs integrate with the reference's dt, so
what differs is the coupling alone)."""
import json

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
    config = load_config(overrides=SHORT)
    # the orders below hold with the static tail, whose forces feed through
    # to the pavement's outputs (docs/MODEL.md section 10.3)
    assert config.pavement.static_tail
    return verify(config, multiples=(8, 4, 2), schemes=schemes, fmu_dir=fmu_dir)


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


#: at the step of the measurements quoted below (0.25 ms; at the baseline's
#: 0.5 ms the tolerance 1e-4 keeps H at dt on this pavement)
ADAPTIVE = ["NM=20", "NN=3", "preroll=1", "dt=2.5e-4", "duration=0.2", "run_in=0"]


@pytest.fixture(scope="module")
def small_reference():
    return run_reference(load_config(overrides=ADAPTIVE))


@pytest.mark.parametrize("estimator,extrapolation", [("richardson", 1), ("energy", 1),
                                                     ("defect", 2)])
def test_adaptive_run_meets_its_tolerance_against_the_reference(fmu_dir, small_reference,
                                                                estimator, extrapolation):
    """Jacobi, linear extrapolation (defect: quadratic; linear keeps H at dt
    here, its defect at dt 2.2e-4), TOL 1e-4 (measured on this pavement: the
    worst of ab, w1, Ft1 1.7e-4 (Richardson), 1.8e-3 (energy, no rollback)
    and 1.9e-4 (defect, force weighting; 2.3e-4 by input); MA1 and MZr
    3e-5..4e-4) against the monolithic reference."""
    from master.cosim.verify import coupling_errors
    cfg = load_config(overrides=ADAPTIVE)
    ref_rows, ref = small_reference
    rows, summary = run_cosim(cfg, "jacobi", extrapolation=extrapolation, fmu_dir=fmu_dir,
                              adaptive=1e-4, estimator=estimator)
    dt = cfg.simulation.dt
    widths = np.diff(rows["time"]) / dt
    assert np.allclose(widths, np.round(widths), rtol=0, atol=1e-9) and widths.min() >= 1 - 1e-9
    assert summary["steps"] == len(rows) - 1 < round(0.2 / dt)       # it did take longer steps
    assert summary["H_max"] > dt and summary["H_max"] <= 16 * dt + 1e-15
    assert summary["defect_weighting"] == ("force" if estimator == "defect" else None)
    errors = coupling_errors(rows, ref_rows)
    assert max(errors.values()) < (1e-2 if estimator == "energy" else 1e-3), errors
    for name in ("MA1", "MZr"):
        assert abs(summary[name] - ref[name]) / ref[name] < 1e-3, name
    assert 0 < summary["energy_residual_J"] < 1e-3 * summary["energy_exchanged_J"]


def test_interface_energy_of_an_iterated_run_agrees_to_round_off(fmu_dir):
    """Iterated to 1e-13 at H = dt, each FMU's inputs equal the other's
    outputs at every communication point: the two sides' energies agree to
    round-off; at H = 4 dt by Jacobi they do not (the test can fail)."""
    cfg = load_config(overrides=ADAPTIVE[:-2] + ["duration=0.05", "run_in=0"])
    _, iterated = run_cosim(cfg, "iterative", fmu_dir=fmu_dir, tolerance=1e-13)
    _, jacobi = run_cosim(cfg, "jacobi", step=4 * cfg.simulation.dt, fmu_dir=fmu_dir)
    assert iterated["energy_exchanged_J"] > 0
    assert iterated["energy_residual_ratio"] < 1e-10, iterated["energy_residual_ratio"]
    assert jacobi["energy_residual_ratio"] > 1e-6, jacobi["energy_residual_ratio"]
    assert len(iterated["energy_vehicle_J"]) == len(iterated["energy_pavement_J"]) == 4


def test_adaptive_run_from_the_command_line(fmu_dir, capsys):
    from master.cli import main
    small = [f"--set={s}" for s in ADAPTIVE[:-2]] + ["--duration", "0.05", "--set", "run_in=0",
                                                      "--fmu-dir", str(fmu_dir)]
    assert main(["run", *small, "--adaptive", "1e-3", "--extrapolation", "1",
                 "--estimator", "energy", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    for key in ("MA1", "MZr", "wall_s", "steps", "rejected_steps", "H_min", "H_max",
                "error_estimate", "energy_residual_J", "energy_residual_ratio"):
        assert key in summary, key
    assert summary["estimator"] == "energy" and summary["rejected_steps"] == 0
    for args, name in ((["--adaptive", "0"], "tolerance"), (["--adaptive", "1e-3",
                       "--step-min", "3e-4"], "step_min"), (["--step-max", "1e-3"], "--adaptive"),
                       (["--adaptive", "1e-3", "--step-min", "1e-3", "--step-max", "5e-4"],
                        "step_min"), (["--adaptive", "1e-3", "--estimator", "defect",
                                       "--algorithm", "iterative"], "explicit scheme")):
        assert main(["run", *small, *args]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and name in err[0], err


def test_work_precision_table_and_figure(fmu_dir, tmp_path):
    from master.cosim.verify import work_precision, write_work_precision
    from master.results import read_csv
    cfg = load_config(overrides=ADAPTIVE[:-2] + ["duration=0.05", "run_in=0"])
    result = work_precision(cfg, multiples=(1, 4), schemes=(("jacobi", 1),),
                            tolerances=(1e-3,), estimators=("energy",), fmu_dir=fmu_dir)
    paths = write_work_precision(result, tmp_path / "wp")
    assert [p.name for p in paths] == ["work_precision.csv", "work_precision.md",
                                       "work_precision.png"]
    rows = result["rows"]
    assert [r["method"] for r in rows] == ["jacobi", "jacobi", "adaptive-energy"]
    # the coupling error grows with H (second order: about 16 times for 4 dt)
    assert rows[1]["error"] > 4 * rows[0]["error"] > 0
    assert paths[2].stat().st_size > 10_000
    assert "adaptive-energy" in paths[1].read_text()


@pytest.mark.parametrize("args,name", [
    (["--adaptive", "--work-precision"], "give one"),
    (["--out", "x"], "--out"),
    (["--adaptive", "--tolerances", "1e-3,x"], "--tolerances"),
    (["--adaptive", "--tolerances", "0"], "--tolerances"),
    (["--multiples", "0"], "--multiples"),
    (["--extrapolation", "2"], "--extrapolation"),
])
def test_verify_bad_options_are_one_line(args, name, capsys):
    from master.cli import main
    assert main(["verify", *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and name in err[0], err


def test_co_simulation_reports_the_references_fatigue_and_where_it_is(fmu_dir):
    """With strain and a line of output points, Pavement.fmu's damage_per_pass,
    damage_x and line_max_strain_ue give the reference solver's fatigue result
    (iterated at H = dt the two runs are the same computation up to the
    fixed-point tolerance), and the worst point is one of the line's."""
    line = ["strain=true", "static_loads=true", "strain_points=9", "strain_x0=282",
            "strain_x1=286", "strain_y=10.1", "patch_a1=0.23", "patch_b1=0.16"]
    cfg = load_config(overrides=SHORT + line)
    _, ref = run_reference(cfg)
    _, summary = run_cosim(cfg, "iterative", fmu_dir=fmu_dir)
    assert ref["damage_per_pass"] > 0
    assert summary["damage_per_pass"] == pytest.approx(ref["damage_per_pass"], rel=1e-6)
    assert summary["line_max_strain_ue"] == pytest.approx(ref["line_max_strain_ue"], rel=1e-6)
    # the tires' strains (Pavement.fmu's eps outputs, with the tail's memory)
    assert summary["max_strain_ue"] == pytest.approx(ref["max_strain_ue"], rel=1e-6)
    assert summary["damage_x_m"] == ref["damage_x_m"]
    assert summary["damage_x_m"] in np.linspace(282, 286, 9)


def test_an_interrupted_adaptive_run_frees_its_checkpoint_before_the_slaves(fmu_dir,
                                                                           monkeypatch):
    """The defect estimator holds the states of its last checkpoint across
    steps: a run interrupted between two steps (Ctrl-C, master.interrupts)
    frees every state it took, and before the FMU instances are freed (a
    state freed after its instance is a call on a freed FMU)."""
    from master import interrupts
    from master.cosim.slaves import FMUSlave
    events, checks = [], [0]
    get_state, free_state, close = FMUSlave.get_state, FMUSlave.free_state, FMUSlave.close

    def taken(self):
        state = get_state(self)
        events.append(("get", self.name, id(state[0])))
        return state

    def freed(self, state):
        events.append(("free", self.name, id(state[0])))
        free_state(self, state)

    def closed(self):
        events.append(("close", self.name, None))
        close(self)

    def check():
        checks[0] += 1
        if checks[0] == 30:                   # mid-run, between two checkpoints
            raise interrupts.Interrupted(2)

    monkeypatch.setattr(FMUSlave, "get_state", taken)
    monkeypatch.setattr(FMUSlave, "free_state", freed)
    monkeypatch.setattr(FMUSlave, "close", closed)
    monkeypatch.setattr(interrupts, "check", check)
    with pytest.raises(interrupts.Interrupted) as info:
        run_cosim(load_config(overrides=ADAPTIVE), "jacobi", extrapolation=2, fmu_dir=fmu_dir,
                  adaptive=1e-4, estimator="defect")
    assert len(info.value.rows) == 30
    first_close = next(i for i, e in enumerate(events) if e[0] == "close")
    taken_ids = [e[1:] for e in events if e[0] == "get"]
    freed_before = [e[1:] for e in events[:first_close] if e[0] == "free"]
    assert len(taken_ids) > 4 and sorted(taken_ids) == sorted(freed_before)
