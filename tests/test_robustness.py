"""Bad input and faults, through the FMI interface, the master and the command
line; and property-based checks of the models over valid parameter sets.

* A non-physical parameter fails exitInitializationMode (fmi2Error, refused
  through the FMU's loader, see fmu_src/common.py) with a message naming the
  parameter and the allowed range; the host goes on.
* A non-finite input, a bad step or a diverging state fails doStep
  (fmi2Discard) with a message naming the time and the cause; no output is
  ever a silent NaN, and a state saved before the failure goes on.
* The master routes every FMU message to logging with its category, stops
  cleanly, keeps the rows recorded so far; ``vrcosim`` writes them and exits
  non-zero with one line (a traceback only with --debug).
"""
import gc
import logging
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from hypothesis import HealthCheck, given, settings, strategies as st

from master.config import load_config
from master.cosim import run_cosim
from master.reference import run_reference
from master.results import read_csv
from pavement_fmu import Pavement as PavementModel, PavementParams
from vehicle_fmu import Vehicle as VehicleModel, VehicleParams
from vrcommon.errors import SimulationError
from vrcommon.integrators import ZhaiState
from vrcommon.params import describe_range, field_specs
from limits import HANG_TIMEOUT_S

ROOT = Path(__file__).resolve().parent.parent
SMALL_MODES = dict(NM=40, NN=8)
FMI_DISCARD, FMI_ERROR, FMI_FATAL = 2, 3, 4
#: a small coupled run for the command line (about 1 s)
CLI_SMALL = ["--set", "dt=2e-4", "--set", "NM=40", "--set", "NN=8", "--set", "preroll=0.5", "--duration", "0.2",
             "--set", "run_in=0.1"]


# -- an FMU instance over fmpy, statuses and log messages kept ---------------------------
def _small(name):
    return dict(SMALL_MODES) if name == "pavement" else {}


# -- non-physical parameters ----------------------------------------------------------------
SPECS = {"vehicle": field_specs(VehicleParams), "pavement": field_specs(PavementParams)}
BAD_PARAMETERS = [
    ("vehicle", "m1", -1.0), ("vehicle", "mt3", 0.0), ("vehicle", "m2", math.nan),
    ("vehicle", "ksl2", -5.0), ("vehicle", "kt1", 0.0), ("vehicle", "csl4", -1.0),
    ("vehicle", "ct2", math.inf), ("vehicle", "beta4", 1.0), ("vehicle", "damper_exponent", 0.0),
    ("vehicle", "l1", -3.29), ("pavement", "nu1", 0.5), ("pavement", "nu2", 0.7),
    ("pavement", "NM", 0), ("pavement", "NN", -3), ("pavement", "L", 0.0),
    ("pavement", "B", -24.0), ("pavement", "E1", math.nan), ("pavement", "K", -1.0),
    ("pavement", "h1", math.inf), ("pavement", "eta2", 0.0), ("pavement", "L0", 0.0),
]


@pytest.mark.fmu
@pytest.mark.parametrize("name, parameter, value", BAD_PARAMETERS)
def test_non_physical_parameter_fails_initialization_naming_it_and_its_range(
        instance, name, parameter, value):
    meta = SPECS[name][parameter]
    inst = instance(name).start({**_small(name), parameter: value}, exit=False)
    assert inst.failing("exitInitializationMode") == FMI_ERROR
    log = inst.log_text()
    assert f"parameter {parameter}={value!r}" in log
    assert describe_range(meta) in log            # e.g. "> 0.0", "in (-1.0, 0.5)", ">= 1"
    assert "exitInitializationMode at t = 0 s failed" in log
    # the instance refuses to step, and the host goes on with a new one
    assert inst.failing("doStep", 0.0, 0.01) == FMI_DISCARD
    assert "not initialised" in inst.log_text()
    inst.close()
    gc.collect()
    good = instance(name).start(_small(name), exit=False)
    good.fmu.exitInitializationMode()
    assert np.isfinite(good.outputs()).all()


@pytest.mark.fmu
@pytest.mark.parametrize("name, model", [("pavement", lambda: PavementModel(
    PavementParams(**SMALL_MODES))), ("vehicle", lambda: VehicleModel(VehicleParams()))])
def test_step_above_the_stability_limit_is_refused_with_the_largest_stable_step(
        instance, name, model):
    limit = model().max_stable_step()
    inst = instance(name).start({**_small(name), "step": 1.01 * limit}, exit=False)
    assert inst.failing("exitInitializationMode") == FMI_ERROR
    assert "parameter step=" in inst.log_text()
    assert f"largest stable step {limit:.6g} s" in inst.log_text()
    ok = instance(name).start({**_small(name), "step": 0.99 * limit}, exit=False)
    ok.fmu.exitInitializationMode()
    assert f"largest stable step {limit:.6g} s" in ok.log_text()     # the start's info message
    for n in range(10):
        ok.fmu.doStep(n * 0.05, 0.05)
    assert np.isfinite(ok.outputs()).all()


def _free_vibration_growth(state, dt, steps, accelerate):
    """Largest |z| over the last tenth of a free vibration, over its start
    (inf once it overflows)."""
    z0 = np.abs(state.z).max()
    peak = 0.0
    with np.errstate(all="ignore"):
        for n in range(steps):
            state.predict(dt)
            state.accept(accelerate(state.z, state.v))
            size = np.abs(state.z).max()
            if not np.isfinite(size):
                return math.inf
            if n >= steps - steps // 10:
                peak = max(peak, size)
    return peak / z0


@pytest.mark.parametrize("factor, grows", [(0.98, False), (1.02, True)])
def test_the_stability_limit_is_where_the_plate_integration_turns_unstable(factor, grows):
    """The computed limit is the real one: the plate started in its fastest
    mode, integrated by the model past the FMU's check, decays below it and
    blows up above it."""
    pav = PavementModel(PavementParams(**SMALL_MODES, viscoelastic=False))
    limit = pav.max_stable_step()
    U = np.zeros((40, 8))
    U[-1, -1] = 1e-9
    load = np.zeros_like(U)
    state = ZhaiState(U, np.zeros_like(U), pav.acceleration(U, 0 * U, pav.internal, load))
    growth = _free_vibration_growth(state, factor * limit, 3000,
                                    lambda z, v: pav.acceleration(z, v, pav.internal, load))
    assert (growth > 1e3) == grows, growth


@pytest.mark.parametrize("factor, grows", [(0.98, False), (1.02, True)])
def test_the_stability_limit_is_where_the_vehicle_integration_turns_unstable(factor, grows):
    veh = VehicleModel(VehicleParams(beta1=0, beta2=0, beta3=0, beta4=0, damper_exponent=1.0))
    limit = veh.max_stable_step()
    K, _ = veh.linear_matrices()
    from scipy import linalg
    _, modes = linalg.eigh(K, np.diag(veh.mass))
    z = 1e-6 * modes[:, -1] / np.abs(modes[:, -1]).max()
    flat = np.zeros(4)
    state = ZhaiState(z, np.zeros(7), veh.acceleration(z, np.zeros(7),
                                                       veh.tire_forces(flat, flat, z, 0 * z)))
    growth = _free_vibration_growth(
        state, factor * limit, 3000,
        lambda zz, vv: veh.acceleration(zz, vv, veh.tire_forces(flat, flat, zz, vv)))
    assert (growth > 1e3) == grows, growth


# -- non-finite inputs, bad steps ---------------------------------------------------------------
@pytest.mark.fmu
@pytest.mark.parametrize("name, variable, value", [
    ("vehicle", "zc2", math.nan), ("vehicle", "vzc4", math.inf), ("pavement", "Ft3", math.nan),
    ("pavement", "Ft1", -math.inf), ("pavement", "xt2", math.nan),
    ("pavement", "vxt1", math.inf)])
def test_non_finite_input_fails_the_step_naming_the_time_and_the_input(
        instance, name, variable, value):
    inst = instance(name).start(_small(name), exit=False)
    inst.fmu.exitInitializationMode()
    inst.fmu.doStep(0.0, 0.01)
    before = inst.outputs()
    good = inst.fmu.getReal([inst.vars[variable].valueReference])[0]
    inst.set(**{variable: value})
    assert inst.failing("doStep", 0.01, 0.01) == FMI_DISCARD
    status, category, text = inst.messages[-1]
    assert status == 3 and category == "logStatusError"
    assert "doStep(t = 0.01 s" in text and "at t = 0.02 s (end of the step)" in text
    assert f"input {variable} = {value!r} is not finite" in text
    # nothing was stepped: the outputs are the last good ones, and with a
    # finite input the run goes on
    np.testing.assert_array_equal(inst.outputs(), before)
    inst.set(**{variable: good})
    inst.fmu.doStep(0.01, 0.01)
    assert np.isfinite(inst.outputs()).all()


@pytest.mark.fmu
def test_non_finite_input_in_initialization_mode_fails_the_read(instance):
    inst = instance("vehicle").start(exit=False)
    inst.set(zc1=math.nan)
    vr = [inst.vars["Ft1"].valueReference]
    assert inst.failing("getReal", vr) == FMI_FATAL
    assert "getReal in initialization mode at t = 0 s failed: " in inst.log_text()
    assert "input zc1 = nan is not finite" in inst.log_text()


@pytest.mark.fmu
@pytest.mark.parametrize("t, H, cause", [
    (0.0, 0.0, "communication step H = 0.0 s must be > 0"),
    (0.0, -0.01, "communication step H = -0.01 s must be > 0"),
    (0.0, math.nan, "communication step H = nan s must be > 0"),
    (0.5, 0.01, "currentCommunicationPoint 0.5 s differs from the FMU's time 0.0 s")])
def test_bad_communication_step_fails_the_step_naming_it(instance, t, H, cause):
    inst = instance("vehicle").start(exit=False)
    inst.fmu.exitInitializationMode()
    assert inst.failing("doStep", t, H) == FMI_DISCARD
    assert cause in inst.log_text()


@pytest.mark.fmu
@pytest.mark.parametrize("name, variables, value", [
    # a 1e17 N load: the cubic plate and foundation stiffen until the
    # fastest loaded mode is past the integrator's stability limit
    ("pavement", [f"Ft{i}" for i in range(1, 5)], 1e17),
    # a road 10 km high: the tire and suspension laws do the same to the vehicle
    ("vehicle", [f"zc{i}" for i in range(1, 5)], 1e4)])
def test_diverging_state_fails_the_step_never_a_silent_nan(instance, name, variables, value):
    inst = instance(name).start(_small(name), exit=False)
    inst.fmu.exitInitializationMode()
    H = 2e-4
    inst.fmu.doStep(0.0, H)
    saved = inst.fmu.getFMUstate()
    inst.set(**dict.fromkeys(variables, value))
    for n in range(1, 200):
        try:
            inst.fmu.doStep(n * H, H)
        except FMICallException as exc:
            assert exc.status == FMI_DISCARD
            break
        assert np.isfinite(inst.outputs()).all()      # every completed step is finite
    else:
        pytest.fail("the state did not diverge")
    text = inst.messages[-1][2]
    assert f"doStep(t = {n * H:.9g} s" in text and f"at t = {(n + 1) * H:.9g} s" in text
    assert "not finite (the model diverged)" in text
    assert inst.failing("doStep", (n + 1) * H, H) == FMI_DISCARD
    assert "an earlier step failed" in inst.log_text()
    # a state saved before the failure goes on
    inst.fmu.setFMUstate(saved)
    inst.fmu.freeFMUstate(saved)
    inst.set(**dict.fromkeys(variables, 0.0))
    inst.fmu.doStep(H, H)
    assert np.isfinite(inst.outputs()).all()


# -- the master -------------------------------------------------------------------------------
# dt pinned: the expected failure times below are worked out for it
SHORT = ["NM=40", "NN=8", "preroll=0.5", "duration=0.2", "run_in=0", "dt=2e-4"]


@pytest.mark.fmu
def test_master_logs_every_fmu_message_with_its_category_and_keeps_the_rows(fmu_dir, caplog):
    caplog.set_level(logging.INFO, logger="vrcosim.fmu")
    cfg = load_config(overrides=SHORT + ["v=2000"])      # the tires leave the plate at 0.158 s
    with pytest.raises(SimulationError) as info:
        run_cosim(cfg, "jacobi", fmu_dir=fmu_dir)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith("pavement: doStep failed at t = 0.1584 s")
    assert "off the plate" in message and info.value.time == pytest.approx(0.1584)
    rows = info.value.rows
    assert rows["time"][-1] == pytest.approx(0.1584) and len(rows) == 793
    assert np.isfinite(rows.view((float, len(rows.dtype.names)))).all()
    records = [(r.name, r.levelno, r.getMessage()) for r in caplog.records]
    errors = [r for r in records if r[1] == logging.ERROR]
    assert errors == [("vrcosim.fmu.pavement", logging.ERROR,
                       errors[0][2])] and errors[0][2].startswith("[logStatusError] doStep(")
    infos = {name for name, level, text in records
             if level == logging.INFO and text.startswith("[logAll] ") and "started" in text}
    assert infos == {"vrcosim.fmu.vehicle", "vrcosim.fmu.pavement"}


@pytest.mark.fmu
def test_master_reports_a_fatal_start_in_one_line(fmu_dir, caplog):
    cfg = load_config(overrides=SHORT + ["x0=598"])       # front tires off the plate at t = 0
    with pytest.raises(SimulationError) as info:
        run_cosim(cfg, "jacobi", fmu_dir=fmu_dir)
    assert str(info.value) == (
        "pavement: getReal failed at t = 0 s: getReal in initialization mode at t = 0 s "
        "failed: tire 1 at (x, y) = (601.29, 10.1) m is off the plate [0, 600] x [0, 24] m")
    assert len(info.value.rows) == 0
    fatal = [r for r in caplog.records if r.levelno == logging.CRITICAL]
    assert fatal and fatal[0].name == "vrcosim.fmu.pavement"
    assert "\n" not in fatal[0].getMessage()


# -- the command line -----------------------------------------------------------------------
def vrcosim(*args, cwd, tmpdir=None):
    env = dict(os.environ)
    if tmpdir is not None:
        env["TMPDIR"] = str(tmpdir)
    return subprocess.run([sys.executable, "-m", "master.cli", *args], capture_output=True,
                          text=True, cwd=cwd, env=env, timeout=HANG_TIMEOUT_S)


def _error_line(proc):
    lines = proc.stderr.strip().splitlines()
    assert "Traceback" not in proc.stderr
    assert lines and lines[-1].startswith("vrcosim: error: ")
    assert sum(line.startswith("vrcosim: error:") for line in lines) == 1
    return lines


@pytest.mark.fmu
def test_cli_failed_run_writes_the_rows_and_exits_with_one_line(fmu_dir, tmp_path):
    out = tmp_path / "run.csv"
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    proc = vrcosim("run", *CLI_SMALL, "--set", "v=2000", "--out", str(out),
                   "--fmu-dir", str(fmu_dir), cwd=tmp_path, tmpdir=scratch)
    assert proc.returncode == 1
    lines = _error_line(proc)
    assert "t = 0.1584 s" in lines[-1] and "off the plate" in lines[-1]
    assert f"793 rows recorded up to t = 0.1584 s written to {out}" in lines[-1]
    # the FMU's own message, with its category, before the error line
    assert lines[:-1] == [lines[-2]] and lines[-2].startswith(
        "ERROR vrcosim.fmu.pavement: [logStatusError] doStep(t = 0.1584 s")
    rows = read_csv(out)
    assert len(rows) == 793 and rows["time"][-1] == pytest.approx(0.1584)
    assert np.isfinite(rows.view((float, len(rows.dtype.names)))).all()
    assert list(scratch.iterdir()) == []           # the FMUs' unpacked copies are gone


@pytest.mark.fmu
def test_cli_diverging_run_writes_cosim_partial_csv(fmu_dir, tmp_path):
    proc = vrcosim("run", *CLI_SMALL, "--set", "A_r=200", "--set", "preroll=0",
                   "--fmu-dir", str(fmu_dir), cwd=tmp_path)
    assert proc.returncode == 1
    line = _error_line(proc)[-1]
    assert "vehicle: doStep failed at t = " in line and "the model diverged" in line
    assert "written to cosim-partial.csv" in line
    rows = read_csv(tmp_path / "cosim-partial.csv")
    assert 0.1 < rows["time"][-1] < 0.2
    assert np.isfinite(rows.view((float, len(rows.dtype.names)))).all()


@pytest.mark.fmu
def test_cli_fatal_start_is_one_line_and_debug_shows_the_traceback(fmu_dir, tmp_path):
    args = ["run", *CLI_SMALL, "--set", "x0=598", "--fmu-dir", str(fmu_dir)]
    proc = vrcosim(*args, cwd=tmp_path)
    assert proc.returncode == 1
    lines = _error_line(proc)
    assert lines[-1] == ("vrcosim: error: pavement: getReal failed at t = 0 s: getReal in "
                         "initialization mode at t = 0 s failed: tire 1 at (x, y) = (601.29, "
                         "10.1) m is off the plate [0, 600] x [0, 24] m")
    assert len(lines) == 2 and lines[0].startswith("CRITICAL vrcosim.fmu.pavement: ")
    assert not (tmp_path / "cosim-partial.csv").exists()        # nothing was recorded
    debug = vrcosim("--debug", *args, cwd=tmp_path)
    assert debug.returncode != 0 and "Traceback" in debug.stderr
    assert "SimulationError" in debug.stderr


CONFIG_FILES = {
    "unknown.toml": "[vehicle]\nstiffness = 1\n",
    "wrongtype.toml": "[vehicle]\nm1 = 'heavy'\n",
    "notinteger.toml": "[pavement]\nNM = 4.5\n",
    "notbool.toml": "[pavement]\nviscoelastic = 'maybe'\n",
    "array.toml": "[pavement]\nE1 = [1, 2]\n",
    "wrongsection.toml": "[vehicle]\nE1 = 3e9\n",
    "nosection.toml": "NM = 40\n",
    "notatable.toml": "vehicle = 3\n",
    "badsection.toml": "[truck]\nm1 = 1\n",
    "broken.toml": "[vehicle\n",
}
#: written as bytes: not UTF-8, as a binary file or a Latin-1 editor's file is
BINARY_CONFIG_FILES = {
    "binary.toml": bytes(range(128, 256)) * 4,
    "latin1.toml": "[vehicle]\n# r\u00e9glage\nm1 = 1\n".encode("latin-1"),
}


@pytest.mark.parametrize("args, culprit", [
    (["--config", "missing.toml"], "'missing.toml' not found"),
    (["--config", "unknown.toml"], "unknown parameter 'stiffness' in [vehicle]"),
    (["--config", "wrongtype.toml"], "parameter m1='heavy': must be a number"),
    (["--config", "notinteger.toml"], "parameter NM=4.5: must be an integer"),
    (["--config", "notbool.toml"], "parameter viscoelastic='maybe': must be true or false"),
    (["--config", "array.toml"], "parameter 'E1' must be a single value"),
    (["--config", "wrongsection.toml"], "'E1' in [vehicle] (it belongs in [pavement])"),
    (["--config", "nosection.toml"], "parameter 'NM' must be in the section [pavement]"),
    (["--config", "notatable.toml"], "[vehicle] must be a table of parameters"),
    (["--config", "badsection.toml"], "unknown section [truck]"),
    (["--config", "broken.toml"], "'broken.toml' is not valid TOML"),
    (["--config", "."], "cannot be read"),
    (["--config", "binary.toml"], "'binary.toml' is not valid TOML: not UTF-8 text (byte 0x80 "
                                  "at offset 0)"),
    (["--config", "latin1.toml"], "'latin1.toml' is not valid TOML: not UTF-8 text (byte 0xe9 "
                                  "at offset 13)"),
    # one more than the largest fmi2Integer, and one far past int64 (numpy's limit)
    (["--set", "NM=2147483648"], "parameter NM=2147483648 is out of range: must fit an FMI "
                                 "Integer (32-bit, [-2147483648, 2147483647])"),
    (["--set", "NM=99999999999999999999"], "parameter NM=99999999999999999999 is out of range"),
    (["--set", "NN=-99999999999999999999"], "parameter NN=-99999999999999999999 is out of range"),
    (["--set", "NM=forty"], "parameter NM='forty': must be an integer"),
    (["--set", "nu1=0.5"], "parameter nu1=0.5 is out of range: must be in (-1.0, 0.5)"),
    (["--set", "weight=3"], "unknown parameter 'weight'"),
    (["--step", "10"], "parameter step=10.0 s does not divide"),
    (["--step", "nan"], "parameter step=nan is out of range"),
])
def test_cli_bad_configuration_is_one_line_naming_it(tmp_path, args, culprit):
    for name, text in CONFIG_FILES.items():
        (tmp_path / name).write_text(text)
    for name, data in BINARY_CONFIG_FILES.items():
        (tmp_path / name).write_bytes(data)
    # no --set NM/NN here: the bad value in a file must reach the check
    proc = vrcosim("run", "--set", "preroll=0", "--duration", "0.2", "--set", "run_in=0.1",
                   *args, cwd=tmp_path)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vrcosim: error: ") and culprit in lines[0], \
        proc.stderr


@pytest.mark.parametrize("multiples, culprit", [("2,x", "give whole numbers"),
                                                ("4,0", "must be >= 1")])
def test_verify_bad_multiples_is_one_line(tmp_path, multiples, culprit):
    proc = vrcosim("verify", "--multiples", multiples, "--set", "preroll=0", "--duration", "0.2",
                   cwd=tmp_path)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vrcosim: error: --multiples") and \
        culprit in lines[0], proc.stderr


def test_work_precision_out_that_is_a_file_stops_before_any_run(tmp_path):
    """The study takes dozens of runs: a --out that cannot be its folder is
    refused first, in one line, not after the runs."""
    (tmp_path / "file").write_text("")
    proc = vrcosim("verify", "--work-precision", "--out", "file", "--set", "preroll=0",
                   "--duration", "0.2", cwd=tmp_path)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vrcosim: error: --out file: not a folder"), \
        proc.stderr
    assert not proc.stdout


# -- properties of the models (reference solver, few modes) --------------------------------------
def _scaled(default, low=0.5, high=2.0):
    return st.floats(low * default, high * default)


VEHICLE = VehicleParams()
#: a valid parameter set: every physical parameter within a factor 2 of the
#: paper's, the nonlinear coefficients over a range of either sign
valid_overrides = st.fixed_dictionaries({
    **{n: _scaled(getattr(VEHICLE, n)) for n in ("m1", "m2", "m3", "mt1", "mt2", "ksl1", "ksl2",
                                                  "csl1", "csl4", "kt1", "kt4", "ct1", "l1", "df")},
    "beta1": st.floats(-0.05, 0.05), "beta2": st.floats(-0.5, 0.5), "beta3": st.floats(0, 2),
    "beta4": st.floats(-0.9, 0.9), "damper_exponent": st.floats(0.3, 2.0),
    "v": st.floats(0.0, 30.0), "static_loads": st.booleans(),
    "E1": _scaled(2400e6), "E2": _scaled(1100e6), "K": _scaled(48e6), "C": _scaled(3e3),
    "beta5": st.floats(-0.5, 0.5), "beta6": st.floats(0, 0.5), "beta7": st.floats(0, 0.1),
    "A_r": st.floats(0.0, 0.01), "viscoelastic": st.booleans(), "paper_phase": st.booleans(),
})
BASE = dict(NM=8, NN=4, duration=0.1, run_in=0.0, dt=2.5e-4)
PROPERTY = settings(max_examples=25, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])


def _values(rows):
    return rows.view((float, len(rows.dtype.names)))


@PROPERTY
@given(valid_overrides, st.sampled_from([0.0, 0.2]))
def test_results_are_finite_over_valid_parameter_sets(overrides, preroll):
    rows, summary = run_reference(load_config(overrides={**BASE, **overrides,
                                                         "preroll": preroll}))
    assert np.isfinite(_values(rows)).all()
    assert math.isfinite(summary["MA1"]) and math.isfinite(summary["MZr"])


def test_damper_exponent_below_one_has_a_static_equilibrium():
    """Found by the property test: |v|**(p - 1) * v was 0 * inf = nan at rest."""
    vehicle = VehicleModel(VehicleParams(damper_exponent=0.5))
    assert np.isfinite(vehicle.static_equilibrium(np.zeros(4))).all()


symmetric = st.fixed_dictionaries({
    "mt_front": _scaled(190.0), "mt_rear": _scaled(380.0), "ksl_front": _scaled(370e3),
    "ksl_rear": _scaled(920e3), "csl_front": _scaled(12e3), "csl_rear": _scaled(30e3),
    "kt_front": _scaled(0.73e6), "kt_rear": _scaled(1.46e6), "ct_front": _scaled(600.0),
    "ct_rear": _scaled(900.0), "df": _scaled(1.9), "dr": _scaled(1.8), "B": st.floats(16.0, 30.0),
    "beta2": st.floats(-0.5, 0.5), "beta4": st.floats(-0.9, 0.9),
    "paper_phase": st.booleans(), "static_loads": st.booleans(),
})


@PROPERTY
@given(symmetric)
def test_a_vehicle_and_road_symmetric_about_the_centre_line_do_not_roll(draw):
    overrides = {"df": draw["df"], "dr": draw["dr"], "B": draw["B"], "y0": draw["B"] / 2,
                 "beta2": draw["beta2"], "beta4": draw["beta4"],
                 "paper_phase": draw["paper_phase"], "static_loads": draw["static_loads"]}
    for name in ("mt", "ksl", "csl", "kt", "ct"):
        overrides.update({f"{name}1": draw[f"{name}_front"], f"{name}3": draw[f"{name}_front"],
                          f"{name}2": draw[f"{name}_rear"], f"{name}4": draw[f"{name}_rear"]})
    rows, _ = run_reference(load_config(overrides={**BASE, **overrides, "preroll": 0.2,
                                                   "A_r": 5e-3}))
    assert np.abs(rows["theta"]).max() > 1e-6                    # it does pitch
    assert np.abs(rows["phi"]).max() <= 1e-9 * np.abs(rows["theta"]).max()
    for left, right in ((1, 3), (2, 4)):
        np.testing.assert_allclose(rows[f"Ft{right}"], rows[f"Ft{left}"], rtol=0,
                                   atol=1e-9 * np.abs(rows[f"Ft{left}"]).max())


LINEAR = dict(beta1=0.0, beta2=0.0, beta3=0.0, beta4=0.0, damper_exponent=1.0, beta5=0.0,
              beta6=0.0, beta7=0.0, static_loads=False)


@PROPERTY
@given(A_r=st.floats(1e-3, 1e-2), viscoelastic=st.booleans(), preroll=st.sampled_from([0.0, 0.2]),
       v=st.floats(5.0, 25.0), E1=_scaled(2400e6), m1=_scaled(15280.0))
def test_in_the_linear_limit_twice_the_roughness_gives_twice_the_response(
        A_r, viscoelastic, preroll, v, E1, m1):
    common = {**BASE, **LINEAR, "viscoelastic": viscoelastic, "preroll": preroll, "v": v,
              "E1": E1, "m1": m1}
    once, _ = run_reference(load_config(overrides={**common, "A_r": A_r}))
    twice, _ = run_reference(load_config(overrides={**common, "A_r": 2 * A_r}))
    for name in once.dtype.names[1:]:
        scale = max(np.abs(once[name]).max(), 1e-30)
        err = np.abs(twice[name] - 2 * once[name]).max() / (2 * scale)
        # roll is round-off on this symmetric vehicle: judged on the pitch scale
        if name == "phi":
            err = np.abs(twice[name] - 2 * once[name]).max() / (2 * np.abs(once["theta"]).max())
        assert err <= 1e-9, (name, err)
