"""FMI 2.0's call rules, enforced by the slaves (fmu_src/common.py) and
returned as fmi2Error through the FMU's loader (fmu_src/native/fmu_loader.c):
a refused call changes nothing, so the instance's next step is bitwise the
step of an untouched twin instance."""
import numpy as np
import pytest

pytestmark = pytest.mark.fmu

FMI2_ERROR = 3
SMALL_PLATE = {"NM": 8, "NN": 4}
STEP = 1.25e-4
FORCES = [2.0e4, 3.0e4, 2.0e4, 3.0e4]


def started_pavement(instance, name="pavement", stop_time=None):
    inst = instance(name)
    inst.fmu.setupExperiment(startTime=0.0, stopTime=stop_time)
    inst.set(**SMALL_PLATE)
    inst.fmu.enterInitializationMode()
    inst.set_inputs("Ft", FORCES)
    inst.fmu.exitInitializationMode()
    return inst


def step_outputs(inst, t=0.0, steps=3):
    rows = []
    for k in range(steps):
        inst.set_inputs("Ft", [f * (1.0 + 0.1 * k) for f in FORCES])
        inst.fmu.doStep(t + k * STEP, STEP)
        rows.append(inst.outputs())
    return np.array(rows)


@pytest.mark.parametrize("name,value,setter", [("E1", 5.0e9, "setReal"),
                                               ("NM", 9, "setInteger"),
                                               ("viscoelastic", False, "setBoolean")])
def test_a_fixed_parameter_cannot_change_after_initialization(instance, name, value, setter):
    inst, twin = started_pavement(instance), started_pavement(instance)
    before = inst.fmu.getReal(inst.refs([name]))[0] if setter == "setReal" else None
    status = inst.failing(setter, inst.refs([name]), [value])
    assert status == FMI2_ERROR
    assert f"{name} is a fixed parameter" in inst.log_text()
    if before is not None:
        assert inst.fmu.getReal(inst.refs([name]))[0] == before
    assert np.array_equal(step_outputs(inst), step_outputs(twin))


def test_a_refused_set_sets_none_of_its_values(instance):
    inst, twin = started_pavement(instance), started_pavement(instance)
    status = inst.failing("setReal", inst.refs(["Ft1", "E1"]), [9.9e5, 5.0e9])
    assert status == FMI2_ERROR
    assert inst.get("Ft1")[0] == twin.get("Ft1")[0] == FORCES[0]
    assert np.array_equal(step_outputs(inst), step_outputs(twin))


def test_parameters_may_be_set_in_initialization_mode(instance):
    inst = instance("pavement")
    inst.fmu.setupExperiment(startTime=0.0)
    inst.fmu.enterInitializationMode()
    inst.set(E1=5.0e9, NM=6)
    assert inst.fmu.getReal(inst.refs(["E1"]))[0] == 5.0e9
    inst.fmu.exitInitializationMode()


def test_do_step_after_terminate_is_refused(instance):
    inst = started_pavement(instance)
    inst.fmu.doStep(0.0, STEP)
    inst.fmu.terminate()
    status = inst.failing("doStep", STEP, STEP)
    assert status == FMI2_ERROR
    assert "terminated" in inst.log_text()


def test_a_step_beyond_the_sub_step_cap_is_refused_at_once(instance):
    """doStep(0, 1e6 s) at a 0.125 ms sub-step would be 8e9 sub-steps; it is
    refused before one is taken, and the instance goes on as its twin."""
    from fmu_src.common import MAX_SUBSTEPS
    inst, twin = started_pavement(instance), started_pavement(instance)
    status = inst.failing("doStep", 0.0, 1.0e6)
    assert status == FMI2_ERROR
    assert f"cap of {MAX_SUBSTEPS}" in inst.log_text()
    assert np.array_equal(step_outputs(inst), step_outputs(twin))


def test_a_step_past_the_declared_stop_time_is_refused(instance):
    inst = started_pavement(instance, stop_time=2 * STEP)
    inst.fmu.doStep(0.0, STEP)
    inst.fmu.doStep(STEP, STEP)            # ends at the stop time: allowed
    status = inst.failing("doStep", 2 * STEP, STEP)
    assert status == FMI2_ERROR
    assert "past the stop time" in inst.log_text()


def test_a_null_state_is_refused_by_the_loader(instance):
    """What a refused fmi2DeSerializeFMUstate leaves the host is NULL; passed
    on, it is refused, not handed to pythonfmu as a Python object."""
    inst, twin = started_pavement(instance), started_pavement(instance)
    assert inst.failing("setFMUstate", None) == FMI2_ERROR
    assert "the FMU state is NULL" in inst.log_text()
    assert np.array_equal(step_outputs(inst), step_outputs(twin))
