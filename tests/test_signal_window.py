"""The signal window (fmu_src/native/fmu_loader.c, fmu_src/common.py
SignalWindow): the loader serves getReal and setReal of the slaves' inputs
and outputs from the slave's own array and calls its do_step without
pythonfmu's bridge. Every test compares with the same FMU run through
pythonfmu alone (VRCOSIM_FMU_WINDOW=off, read when an instance is made):
the same numbers to the bit, the same statuses, the same messages."""
import gc
import sys

import numpy as np
import pytest
from fmpy.fmi2 import fmi2Boolean, fmi2Real

from fmi_instance import Instance
from test_fmi_rules import FORCES, SMALL_PLATE, STEP, step_outputs

pytestmark = pytest.mark.fmu

FMI2_DISCARD, FMI2_FATAL = 2, 4
LAST_SUCCESSFUL_TIME, TERMINATED = 2, 3         # fmi2StatusKind


@pytest.fixture(params=["window", "pythonfmu"])
def path(request, monkeypatch):
    """Each test twice: through the window, and through pythonfmu alone."""
    if request.param == "pythonfmu":
        monkeypatch.setenv("VRCOSIM_FMU_WINDOW", "off")
    return request.param


@pytest.fixture
def pavement(fmus, unzipped):
    """pavement(instance_name) -> a Pavement.fmu Instance, closed afterwards."""
    opened = []

    def open_pavement(name):
        opened.append(Instance(fmus["pavement"], unzipped["pavement"], name))
        return opened[-1]
    yield open_pavement
    for inst in opened:
        inst.close()
    gc.collect()


def start(inst):
    inst.fmu.setupExperiment(startTime=0.0)
    inst.set(**SMALL_PLATE)
    inst.fmu.enterInitializationMode()
    inst.set_inputs("Ft", FORCES)
    inst.fmu.exitInitializationMode()
    return inst


def slave_objects(kind):
    """The Python slave objects of class ``kind`` alive in this process (the
    FMUs run in this interpreter)."""
    gc.collect()
    return [o for o in gc.get_objects() if type(o).__name__ == kind
            and hasattr(o, "_window_step")]


class Calls:
    """Counts the calls of the slaves' get_real and set_real (pythonfmu's
    way in) while installed."""

    def __init__(self, monkeypatch):
        common = sys.modules["fmu_src.common"]      # the module the FMUs run
        self.count = 0
        for name in ("get_real", "set_real"):
            original = getattr(common.ModelSlave, name)

            def counted(slave, *args, _original=original):
                self.count += 1
                return _original(slave, *args)
            monkeypatch.setattr(common.ModelSlave, name, counted)


def test_steps_are_bitwise_those_through_pythonfmu(pavement, monkeypatch):
    """The reference is the same instance's steps with the window off."""
    inst = start(pavement("through-window"))
    monkeypatch.setenv("VRCOSIM_FMU_WINDOW", "off")
    twin = start(pavement("through-pythonfmu"))
    calls = Calls(monkeypatch)
    rows = step_outputs(inst, steps=4)
    assert calls.count == 0             # no Python for a signal's get or set
    twin_rows = step_outputs(twin, steps=4)
    assert calls.count == 2 * 4         # a setReal and a getReal in each of 4 steps
    assert rows.tobytes() == twin_rows.tobytes()
    assert not np.allclose(rows[0], rows[-1])       # the steps did something


def test_an_output_read_in_initialization_mode_starts_the_model(pavement, path):
    """The window serves no getReal in initialization mode: there an output
    read starts the model (the start-up loop's way): the deflection under a
    load is not the start value 0."""
    inst = pavement("initializing")
    inst.fmu.setupExperiment(startTime=0.0)
    inst.set(**SMALL_PLATE)
    inst.fmu.enterInitializationMode()
    inst.set_inputs("Ft", FORCES)
    w_init = inst.tires("w")
    inst.fmu.exitInitializationMode()
    assert np.all(w_init > 0.0)
    assert inst.tires("w").tobytes() == w_init.tobytes()


def status(inst, kind):
    if kind == LAST_SUCCESSFUL_TIME:
        value = fmi2Real()
        assert inst.fmu.fmi2GetRealStatus(inst.fmu.component, kind, value) == 0
    else:
        value = fmi2Boolean()
        assert inst.fmu.fmi2GetBooleanStatus(inst.fmu.component, kind, value) == 0
    return value.value


def test_a_discarded_step_and_the_status_inquiries(pavement, path):
    """fmi2Discard with the cause in the log, as pythonfmu reports it: the
    last successful time is the failed step's start and the FMU asks to be
    terminated."""
    inst = start(pavement("discarded"))
    step_outputs(inst, steps=2)
    assert status(inst, LAST_SUCCESSFUL_TIME) == pytest.approx(2 * STEP, abs=0.0)
    assert status(inst, TERMINATED) == 0
    inst.set_inputs("Ft", [float("nan")] + FORCES[1:])
    assert inst.failing("doStep", 2 * STEP, STEP) == FMI2_DISCARD
    assert "input Ft1 = nan is not finite" in inst.log_text()
    assert status(inst, LAST_SUCCESSFUL_TIME) == 2 * STEP
    assert status(inst, TERMINATED) == 1


def test_reset_gives_a_new_slave_whose_steps_are_a_fresh_instances(pavement, path):
    """fmi2Reset makes pythonfmu build a new slave object; the loader takes
    its window (the old one belongs to a slave that is gone): after the
    reset, the steps are bitwise those of a freshly made instance."""
    inst = start(pavement("reset"))
    step_outputs(inst, steps=3)
    assert inst.fmu.fmi2Reset(inst.fmu.component) == 0
    assert status(inst, TERMINATED) == 0
    start(inst)
    fresh = start(pavement("fresh"))
    assert step_outputs(inst).tobytes() == step_outputs(fresh).tobytes()


INTERRUPTED_STEP = """
import gc, sys
sys.path.insert(0, {tests!r})
from fmi_instance import Instance
from test_signal_window import SMALL_PLATE, STEP, slave_objects, start
inst = start(Instance({fmu!r}, {unzipped!r}, "interrupted"))
slave, = slave_objects("Pavement")
def interrupted(*_args):
    raise KeyboardInterrupt("stopped inside the step")
slave.substep = interrupted
del slave
print("status", inst.failing("doStep", 0.0, STEP))
print(inst.log_text())
inst.close()
gc.collect()
print("closed")
"""


def test_an_interrupt_inside_a_step_is_fatal_named_and_the_host_lives(fmus, unzipped, path):
    """A KeyboardInterrupt inside the model (a host that lets SIGINT raise;
    the slave catches Exception only) is fmi2Fatal with its name in the log,
    and the host process frees the FMU and ends normally. Before, the
    exception left the slave bare: the log named no step, and through
    pythonfmu the instance's references were released without the balance
    _raise_to_host adds (a segmentation fault at a later garbage collection,
    seen once in a pytest run; not reproduced in this subprocess)."""
    import os
    import subprocess
    from pathlib import Path
    script = INTERRUPTED_STEP.format(tests=str(Path(__file__).parent), fmu=str(fmus["pavement"]),
                                     unzipped=str(unzipped["pavement"]))
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          env=dict(os.environ), timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert f"status {FMI2_FATAL}" in done.stdout
    assert "interrupted: KeyboardInterrupt: stopped inside the step" in done.stdout
    assert done.stdout.rstrip().endswith("closed")
