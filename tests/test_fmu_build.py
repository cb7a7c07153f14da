"""Vehicle.fmu and Pavement.fmu: build, validation, standalone runs, FMU state,
error reporting, the step semantics against the plain models, and closed-form
checks through the FMI interface."""
import dataclasses
import gc
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.util import read_csv
from fmpy.validation import validate_fmu

from fmi_instance import drive
from fmu_src.common import StepParams
from master.config import SimulationParams, load_config
from pavement_fmu import Pavement as PavementModel, PavementParams, plate_section
from vehicle_fmu import Vehicle as VehicleModel, VehicleParams
from limits import HANG_TIMEOUT_S

pytestmark = pytest.mark.fmu

ROOT = Path(__file__).resolve().parent.parent
DATA = Path(__file__).resolve().parent / "data"
#: a small plate so pavement runs take milliseconds (default plate, few modes)
SMALL_MODES = dict(NM=40, NN=8)
STEP = StepParams().step


# -- build and model description ------------------------------------------------------
@pytest.mark.parametrize("name", ["vehicle", "pavement"])
def test_fmu_validates_without_problems(fmus, name):
    assert validate_fmu(str(fmus[name])) == []


def test_pavement_fmu_alone_starts_with_the_fast_kernel(fmus):
    """The README promises it (the exit abort that made the numpy path the
    standalone default is fixed in the loader, tests/test_exit.py)."""
    readme = (ROOT / "README.md").read_text()
    assert "Alone, Pavement.fmu starts with `fast_kernel = true`" in readme
    variables = {v.name: v for v in read_model_description(str(fmus["pavement"])).modelVariables}
    assert variables["fast_kernel"].start == "true"


@pytest.mark.parametrize("name, params",
                         [("vehicle", VehicleParams), ("pavement", PavementParams)])
def test_every_parameter_is_an_fmi_parameter_with_unit_and_description(fmus, name, params):
    md = read_model_description(str(fmus[name]))
    variables = {v.name: v for v in md.modelVariables}
    units = {u.name for u in md.unitDefinitions}
    for field in dataclasses.fields(params):
        v = variables[field.name]
        kind = field.metadata["kind"]
        assert v.causality == "parameter" and v.variability == "fixed"
        assert v.type == {float: "Real", int: "Integer", bool: "Boolean", str: "String"}[kind]
        assert field.metadata["description"] in v.description
        if kind is float:
            assert v.unit == field.metadata["unit"] and v.unit in units
        default = field.default
        assert str(v.start).lower() == str(default).lower() or \
            float(v.start) == pytest.approx(default, rel=1e-15)
    assert variables["step"].start == str(STEP) and variables["step"].unit == "s"


def test_default_step_is_the_papers_time_step():
    assert STEP == load_config().simulation.dt == SimulationParams().dt


def test_interface_names_and_direct_dependencies(fmus):
    veh = read_model_description(str(fmus["vehicle"]))
    pav = read_model_description(str(fmus["pavement"]))
    tires = lambda *names: {f"{n}{i}" for n in names for i in range(1, 5)}
    inputs = lambda md: {v.name for v in md.modelVariables if v.causality == "input"}
    assert inputs(veh) == tires("zc", "vzc")
    assert {u.variable.name for u in veh.outputs} == (tires("Ft", "xt", "yt", "vxt", "zt")
                                                      | {"ab", "zb", "theta", "phi"})
    assert inputs(pav) == tires("Ft", "xt", "yt", "vxt")
    assert {u.variable.name for u in pav.outputs} == (tires("zc", "vzc", "w", "epsx", "epsy",
                                                             "eps")
                                                       | {"damage_per_pass", "damage_x",
                                                          "line_max_strain_ue"})
    deps = {u.variable.name: {d.name for d in u.dependencies} for u in veh.outputs}
    assert deps["Ft2"] == {"zc2", "vzc2"} and deps["ab"] == set() and deps["xt1"] == set()
    deps = {u.variable.name: {d.name for d in u.dependencies} for u in pav.outputs}
    # the static tail: w and zc take every tire's force and position, and the
    # tire's own speed (the tail's memory); vzc does not take the forces
    assert deps["w1"] == tires("Ft", "xt", "yt") | {"vxt1"}
    assert deps["zc1"] == deps["w1"] and deps["vzc1"] == {"xt1", "yt1", "vxt1"}
    assert deps["eps3"] == tires("Ft", "xt", "yt") == deps["damage_per_pass"] == deps["damage_x"]
    assert {u.variable.name for u in veh.initialUnknowns} == {u.variable.name
                                                              for u in veh.outputs}


# -- standalone runs --------------------------------------------------------------------
@pytest.mark.parametrize("name", ["vehicle", "pavement"])
@pytest.mark.parametrize("with_input", [False, True])
def test_simulates_alone(fmus, name, with_input):
    start = SMALL_MODES if name == "pavement" else {}
    signals = read_csv(str(DATA / f"{name}_input.csv")) if with_input else None
    result = simulate_fmu(str(fmus[name]), stop_time=1.0, start_values=start, input=signals)
    values = np.array([result[n] for n in result.dtype.names[1:]])
    assert result["time"][-1] == pytest.approx(1.0) and np.isfinite(values).all()
    first = "Ft1" if name == "vehicle" else "w1"
    assert (np.abs(result[first]).max() > 0) == with_input


def test_fmus_run_from_their_own_resources(fmus, tmp_path):
    """Outside the repository, with the editable install switched off, the FMUs
    import vrcommon and their model from their resources folder; and fmpy's
    command line runs each with its shipped input file."""
    script = textwrap.dedent(f"""
        import importlib.util, json, sys
        sys.meta_path[:] = [f for f in sys.meta_path
                            if "__editable__" not in getattr(f, "__module__", "")]
        assert importlib.util.find_spec("vrcommon") is None
        from fmpy import simulate_fmu
        simulate_fmu({str(fmus["vehicle"])!r}, stop_time=0.1)
        simulate_fmu({str(fmus["pavement"])!r}, stop_time=0.1, start_values=dict(NM=4, NN=2))
        names = ["vrcommon", "vehicle_fmu", "pavement_fmu", "fmu_src.common"]
        print(json.dumps({{n: sys.modules[n].__file__ for n in names}}))
    """)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    run = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=HANG_TIMEOUT_S)
    assert run.returncode == 0, run.stderr
    files = json.loads(run.stdout.strip().splitlines()[-1])
    for module, file in files.items():
        assert not file.startswith(str(ROOT)) and "resources" in Path(file).parts, (module, file)

    fmpy_cli = Path(sys.executable).with_name("fmpy")
    for name, extra in (("vehicle", []), ("pavement", ["--start-values", "NM", "20", "NN", "4"])):
        out = tmp_path / f"{name}.csv"
        cli = subprocess.run([str(fmpy_cli), "simulate", str(fmus[name]), "--stop-time", "1",
                              "--input-file", str(DATA / f"{name}_input.csv"),
                              "--output-file", str(out), *extra],
                             cwd=tmp_path, env=env, capture_output=True, text=True,
                             timeout=HANG_TIMEOUT_S)
        assert cli.returncode == 0, cli.stderr
        assert np.isfinite(np.loadtxt(out, delimiter=",", skiprows=1)).all()


def test_input_files_ship_with_the_package():
    for name in ("vehicle", "pavement"):
        assert (DATA / f"{name}_input.csv").read_bytes() == \
            (ROOT / "master" / "data" / f"{name}_input.csv").read_bytes()


# -- FMU state --------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["vehicle", "pavement"])
def test_state_round_trip_is_bit_identical(instance, name):
    params = dict(SMALL_MODES) if name == "pavement" else dict(start_at_rest=True)
    inst = instance(name).start(params)
    H = 2 * STEP
    drive(inst, name, 0.0, 5, H)
    state = inst.fmu.getFMUstate()
    first = drive(inst, name, 5 * H, 8, H)
    inst.fmu.setFMUstate(state)
    again = drive(inst, name, 5 * H, 8, H)
    np.testing.assert_array_equal(again, first)

    serialized = inst.fmu.serializeFMUstate(state)
    inst.fmu.freeFMUstate(state)
    drive(inst, name, 13 * H, 3, H)
    restored = inst.fmu.deSerializeFMUstate(serialized)
    inst.fmu.setFMUstate(restored)
    np.testing.assert_array_equal(drive(inst, name, 5 * H, 8, H), first)
    inst.fmu.freeFMUstate(restored)

    # a second instance picks up the serialized state and goes on identically
    other = instance(name).start(params)
    other_state = other.fmu.deSerializeFMUstate(serialized)
    other.fmu.setFMUstate(other_state)
    np.testing.assert_array_equal(drive(other, name, 5 * H, 8, H), first)
    other.fmu.freeFMUstate(other_state)


def test_get_and_set_of_any_variable_set_agree_with_one_at_a_time(instance):
    """getReal/setReal of inputs and outputs go through one index array per
    set of value references (fmu_src/common.py); any order, repeats, and sets
    mixed with parameters must give what single-variable calls give."""
    inst = instance("pavement").start(dict(SMALL_MODES), inputs=dict(Ft=[3e4, 2e4, 3e4, 2e4]))
    inst.set_inputs("Ft", [1e4, 2e4, 3e4, 4e4])
    inst.fmu.doStep(0.0, STEP)
    names = ["w3", "Ft2", "zc1", "E1", "w3", "xt4", "vzc2", "h1"]
    single = [inst.get(n)[0] for n in names]
    np.testing.assert_array_equal(inst.get(*names), single)
    np.testing.assert_array_equal(inst.get(*names[::-1]), single[::-1])
    assert inst.get("Ft2", "Ft4").tolist() == [2e4, 4e4]
    inst.fmu.setReal(inst.refs(["Ft4", "xt1", "Ft1"]), [7.0, 283.0, 5.0])
    assert inst.tires("Ft").tolist() == [5.0, 2e4, 3e4, 7.0]
    assert inst.get("xt1")[0] == 283.0
    # an output cannot be set (FMI 2.0); the message names it
    status = inst.failing("setReal", inst.refs(["zc1", "Ft1"]), [1.0, 2.0])
    assert status >= 3
    assert "zc1 is an output" in inst.log_text()
    # so is a value reference the FMU does not have, and the host survives
    assert inst.failing("getReal", [99999]) >= 3
    assert inst.failing("setReal", [99999], [1.0]) >= 3
    assert "no variable has the value reference 99999" in inst.log_text()


# -- errors -----------------------------------------------------------------------------
@pytest.mark.parametrize("name, bad, culprit", [
    ("vehicle", dict(m1=-1.0), "m1"), ("pavement", dict(nu1=0.6), "nu1"),
    ("pavement", dict(NM=0), "NM"), ("pavement", dict(step=1.0, **SMALL_MODES), "step")])
def test_bad_parameter_fails_initialization_and_names_it(instance, name, bad, culprit):
    inst = instance(name).start(bad, exit=False)
    with pytest.raises(FMICallException):
        inst.fmu.exitInitializationMode()
    assert f"parameter {culprit}=" in inst.log_text()
    with pytest.raises(FMICallException):      # the instance refuses to step ...
        inst.fmu.doStep(0.0, STEP)
    assert "not initialised" in inst.log_text()
    inst.close()                               # ... and the host survives its end
    gc.collect()
    assert np.isfinite(instance(name).start(SMALL_MODES if name == "pavement" else {})
                       .outputs()).all()


def test_non_finite_input_fails_the_step_naming_the_time(instance):
    inst = instance("vehicle").start()
    inst.fmu.doStep(0.0, 0.01)
    inst.set_inputs("zc", [0.0, float("nan"), 0.0, 0.0])
    with pytest.raises(FMICallException):
        inst.fmu.doStep(0.01, 0.01)
    assert "t = 0.02 s" in inst.log_text() and "zc2 = nan" in inst.log_text()
    # nothing was stepped: with a finite input the run goes on
    inst.set_inputs("zc", [0.0, 0.0, 0.0, 0.0])
    inst.fmu.doStep(0.01, 0.01)
    assert np.isfinite(inst.outputs()).all()


def test_contact_point_off_the_plate_fails_with_the_models_message(instance):
    inst = instance("pavement").start(SMALL_MODES)
    inst.set_inputs("xt", [283.29, 278.52, 283.29, 700.0])
    with pytest.raises(FMICallException):
        inst.fmu.doStep(0.0, 0.01)
    assert "tire 4 at (x, y) = (700" in inst.log_text() and "off the plate" in inst.log_text()


def test_diverging_model_fails_the_step(instance):
    # an absurd road overflows the tire forces: a non-finite result, reported
    inst = instance("vehicle").start()
    inst.set_inputs("zc", [1e300] * 4)
    with pytest.raises(FMICallException):
        inst.fmu.doStep(0.0, 0.01)
    assert "not finite" in inst.log_text() and "t = 0.01 s" in inst.log_text()
    with pytest.raises(FMICallException):
        inst.fmu.doStep(0.01, 0.01)
    assert "an earlier step failed" in inst.log_text()


# -- step semantics against the plain models ---------------------------------------------
@pytest.mark.parametrize("fast_kernel", [False, True])
def test_vehicle_step_is_the_models_substeps(instance, fast_kernel):
    """doStep(t, 2 step) = two model sub-steps with the inputs interpolated to
    the sub-step ends; outputs also right before any doStep. With
    fast_kernel (the accelerations compiled) bit for bit the same."""
    params = VehicleParams()
    model = VehicleModel(params)
    inst = instance("vehicle").start(parameters={"fast_kernel": fast_kernel},
                                     inputs={"zc": [0.001, 0.002, 0.0, -0.001],
                                             "vzc": [0.01, 0.0, 0.0, 0.0]})
    zc0, vzc0 = np.array([0.001, 0.002, 0.0, -0.001]), np.array([0.01, 0.0, 0.0, 0.0])
    force = model.output_forces(model.start(zc0, vzc0))
    np.testing.assert_array_equal(inst.tires("Ft"), force)
    np.testing.assert_array_equal(inst.tires("zt"), model.state.z[3:])
    H, k = 2 * STEP, 2
    prev = np.array([zc0, vzc0])
    for n in range(20):
        t = (n + 1) * H
        phase = 5 * t + np.arange(4)
        new = np.array([0.003 * np.sin(phase), 0.015 * np.cos(phase)])
        inst.set_inputs("zc", new[0])
        inst.set_inputs("vzc", new[1])
        inst.fmu.doStep(n * H, H)
        for j in range(1, k + 1):
            u = (1 - j / k) * prev + (j / k) * new
            model.predict(H / k)
            force = model.output_forces(model.accept(*u))
        prev = new
    np.testing.assert_array_equal(inst.tires("Ft"), force)
    assert inst.get("ab")[0] == model.body_acceleration()
    x, y, vx = model.contact_positions(20 * k * (H / k))     # the slave's n * h
    np.testing.assert_array_equal(inst.tires("xt"), x)


def test_pavement_step_is_the_models_substeps(instance):
    # the plain model on the FMU's own start values (the dataclass defaults)
    params = PavementParams(**SMALL_MODES)
    model = PavementModel(params)
    x0 = np.array([283.29, 278.52, 283.29, 278.52])
    y = np.array([10.1, 10.2, 13.9, 13.8])
    F0 = np.array([3e4, 5e4, 3e4, 5e4])
    inst = instance("pavement").start(SMALL_MODES, inputs={"Ft": F0})
    model.start(F0, x0, y)
    zc, vzc, w = model.contact(x0, y, np.zeros(4), F0)
    np.testing.assert_array_equal(inst.tires("w"), w)
    H, k = 3 * STEP, 3
    prev = np.array([F0, x0, y, np.zeros(4)])
    for n in range(15):
        t = (n + 1) * H
        new = np.array([F0 * (1 + 0.3 * np.sin(8 * t)), x0 + 10 * t, y, np.full(4, 10.0)])
        inst.set_inputs("Ft", new[0])
        inst.set_inputs("xt", new[1])
        inst.set_inputs("vxt", new[3])
        inst.fmu.doStep(n * H, H)
        for j in range(1, k + 1):
            F, x, yy, vx = (1 - j / k) * prev + (j / k) * new
            model.predict(H / k)
            zc, vzc, w = model.contact(x, yy, vx, F)
            model.accept(F, x, yy)
        prev = new
    for name, expected in (("zc", zc), ("vzc", vzc), ("w", w)):
        np.testing.assert_array_equal(inst.tires(name), expected)


def test_outputs_follow_the_inputs_in_initialization_mode(instance):
    """A master's start-up loop sets inputs and reads outputs before leaving
    initialization mode."""
    inst = instance("vehicle").start(exit=False)
    inst.set_inputs("zc", [0.01] * 4)
    np.testing.assert_allclose(inst.tires("zt"), 0.01, rtol=1e-9)
    inst.set_inputs("zc", [0.02] * 4)
    np.testing.assert_allclose(inst.tires("zt"), 0.02, rtol=1e-9)
    inst.fmu.exitInitializationMode()
    np.testing.assert_allclose(inst.tires("zt"), 0.02, rtol=1e-9)


# -- closed forms through the FMI interface ------------------------------------------------
def _linear_vehicle_response(p, omega):
    """zb / zc of the linear vehicle, all four tires driven alike: the 7x7
    system (K - w^2 M + i w C) z = (Kt + i w Ct) zc, built from the paper's
    matrices; returns the complex response (7,)."""
    a = np.array([-p.l1, p.l2, -p.l1, p.l2])
    b = np.array([-p.df, -p.dr, p.df, p.dr])
    T = np.column_stack([np.ones(4), a, b])                  # corner = T @ (zb, theta, phi)
    M = np.diag([p.m1, p.m2, p.m3, p.mt1, p.mt2, p.mt3, p.mt4])

    def assemble(ks, kt):
        ks, kt = np.diag(ks), np.diag(kt)
        return np.block([[T.T @ ks @ T, -T.T @ ks], [-ks @ T, ks + kt]])

    kt = np.array([p.kt1, p.kt2, p.kt3, p.kt4])
    ct = np.array([p.ct1, p.ct2, p.ct3, p.ct4])
    K = assemble([p.ksl1, p.ksl2, p.ksl3, p.ksl4], kt)
    C = assemble([p.csl1, p.csl2, p.csl3, p.csl4], ct)
    rhs = np.concatenate([np.zeros(3), kt + 1j * omega * ct])
    return np.linalg.solve(K - omega ** 2 * M + 1j * omega * C, rhs)


@pytest.mark.parametrize("freq", [1.5, 8.0])
def test_linear_vehicle_matches_the_closed_form_frequency_response(instance, freq):
    linear = dict(beta1=0.0, beta2=0.0, beta3=0.0, beta4=0.0, damper_exponent=1.0)
    p = VehicleParams(**linear)
    omega, Z0 = 2 * np.pi * freq, 0.01
    Z = Z0 * _linear_vehicle_response(p, omega)
    names = ["zb", "theta", "phi", "zt1", "zt2", "zt3", "zt4"]
    start = {**linear, "start_at_rest": False,
             **{f"start_{n}": z for n, z in zip(names, Z.imag)},
             **{f"start_v{n}": v for n, v in zip(names, (1j * omega * Z).imag)}}
    inst = instance("vehicle").start(start, inputs={"zc": [0.0] * 4, "vzc": [Z0 * omega] * 4})
    H, steps = 4 * STEP, int(3.0 / (4 * STEP))
    t = H * np.arange(1, steps + 1)
    ab = np.empty(steps)
    for n, tn in enumerate(t):
        inst.set_inputs("zc", [Z0 * np.sin(omega * tn)] * 4)
        inst.set_inputs("vzc", [Z0 * omega * np.cos(omega * tn)] * 4)
        inst.fmu.doStep(tn - H, H)
        ab[n] = inst.get("ab")[0]
    window = t > 1.0
    basis = np.column_stack([np.sin(omega * t[window]), np.cos(omega * t[window]),
                             np.ones(window.sum())])
    (s, c, _), *_ = np.linalg.lstsq(basis, ab[window], rcond=None)
    expected = -omega ** 2 * Z[0]                  # ab = Im(expected e^{i w t})
    assert np.hypot(s, c) == pytest.approx(abs(expected), rel=1e-3)
    np.testing.assert_allclose([s, c], [expected.real, expected.imag], atol=2e-3 * abs(expected))


@pytest.mark.parametrize("tail", [False, True], ids=["modes", "with-tail"])
def test_elastic_plate_under_a_point_load_matches_the_double_sine_series(instance, tail):
    """Without the tail: the 8 x 8 double sine series (closed form). With it:
    the exact static deflection, Levy's single series summed to round-off
    (pavement_fmu.flexibility.static_flexibility), whatever the truncation."""
    L, B, N, P = 20.0, 8.0, 8, 5e4
    params = dict(L=L, B=B, NM=N, NN=N, viscoelastic=False, beta5=0.0, beta6=0.0, beta7=0.0,
                  A_r=0.0, static_tail=tail)
    x = np.array([7.3, 12.4, 3.3, 15.0])
    y = np.array([3.1, 5.7, 1.9, 6.6])
    force = np.array([P, 0.0, 0.0, 0.0])
    inst = instance("pavement").start(params, inputs={"Ft": force, "xt": x, "yt": y})

    defaults = PavementParams()
    D = plate_section(defaults.h1, defaults.h2, defaults.E1, defaults.E2, defaults.nu1,
                      defaults.nu2, defaults.rho1, defaults.rho2).bending_stiffness
    a = np.arange(1, N + 1) * np.pi / L
    b = np.arange(1, N + 1) * np.pi / B
    k4 = (a[:, None] ** 2 + b[None, :] ** 2) ** 2
    load = np.outer(np.sin(a * x[0]), np.sin(b * y[0]))
    shapes = np.sin(np.outer(x, a))[:, :, None] * np.sin(np.outer(y, b))[:, None, :]
    expected = (4 * P / (L * B) * load[None] * shapes / (D * k4 + defaults.K)).sum(axis=(1, 2))
    rtol, atol = 1e-9, 0.0
    if tail:
        from pavement_fmu.flexibility import static_flexibility
        expected = static_flexibility(D, defaults.K, L, B, x, y)[:, 0] * P
        # the tail's table: 3e-7 of its largest entry (pavement_fmu/tail.py)
        rtol, atol = 1e-6, 1e-6 * np.abs(expected).max()

    np.testing.assert_allclose(inst.tires("w"), expected, rtol=rtol, atol=atol)
    np.testing.assert_allclose(inst.tires("zc"), -expected, rtol=rtol, atol=atol)
    H = 0.01
    for n in range(20):                        # the load stays: the plate stays at rest
        inst.fmu.doStep(n * H, H)
    np.testing.assert_allclose(inst.tires("w"), expected, rtol=rtol, atol=atol)
    np.testing.assert_allclose(inst.tires("vzc"), 0.0, atol=1e-12 * abs(expected[0]))


def test_built_fmus_have_a_plain_new_files_mode(fmus):
    """The build renames a private temporary file (mkstemp: 0600) into place;
    the FMU must still be readable as any new file is (mode 0666 less the
    umask), or another user of the machine cannot run it."""
    import stat
    umask = os.umask(0)
    os.umask(umask)
    for path in fmus.values():
        assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~umask, path
