"""One FMU instance over fmpy's FMU2Slave for the FMU tests, log messages
collected as (status, category, text)."""
import numpy as np
import pytest
from fmpy import calloc, free, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)


class Instance:
    """An instantiated FMU with logging on; ``start`` sets parameters and
    inputs in initialization mode and, unless ``exit=False``, leaves it."""

    def __init__(self, fmu_path, unzipdir, name="test"):
        self.md = read_model_description(str(fmu_path))
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.messages = []
        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=unzipdir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier,
                             instanceName=name)
        self.fmu.instantiate(callbacks=self.callbacks, loggingOn=True)

    def _log(self, _env, _name, status, category, message):
        self.messages.append((status, (category or b"").decode(),
                              (message or b"").decode("utf-8", "replace")))

    def log_text(self):
        return "\n".join(text for _, _, text in self.messages)

    def refs(self, names):
        return [self.vars[n].valueReference for n in names]

    def set(self, **values):
        for name, value in values.items():
            setter, cast = {"Real": (self.fmu.setReal, float),
                            "Integer": (self.fmu.setInteger, int),
                            "Boolean": (self.fmu.setBoolean, bool)}[self.vars[name].type]
            setter(self.refs([name]), [cast(value)])

    def set_inputs(self, prefix, values):
        names = [f"{prefix}{i}" for i in range(1, len(values) + 1)]
        self.fmu.setReal(self.refs(names), [float(v) for v in values])

    def get(self, *names):
        return np.array(self.fmu.getReal(self.refs(names)))

    def tires(self, prefix):
        return self.get(*[f"{prefix}{i}" for i in range(1, 5)])

    def outputs(self):
        return self.get(*[u.variable.name for u in self.md.outputs])

    def start(self, parameters=None, inputs=None, exit=True):
        self.fmu.setupExperiment(startTime=0.0)
        self.set(**(parameters or {}))
        self.fmu.enterInitializationMode()
        for prefix, values in (inputs or {}).items():
            self.set_inputs(prefix, values)
        if exit:
            self.fmu.exitInitializationMode()
        return self

    def failing(self, call, *args):
        """Call an FMI function that must fail; returns its status."""
        with pytest.raises(FMICallException) as info:
            getattr(self.fmu, call)(*args)
        return info.value.status

    def close(self):
        if self.fmu is None:
            return
        try:
            self.fmu.terminate()
        except FMICallException:
            pass
        self.fmu.freeInstance()
        self.fmu = None


def drive(inst, name, t0, steps, H):
    """Step with smoothly varying inputs (values at the end of each step);
    returns the outputs after every step."""
    out = []
    for n in range(steps):
        t = t0 + (n + 1) * H
        if name == "vehicle":
            zc = 0.004 * np.sin(7.0 * t + np.arange(4))
            inst.set_inputs("zc", zc)
            inst.set_inputs("vzc", 0.028 * np.cos(7.0 * t + np.arange(4)))
        else:
            inst.set_inputs("Ft", 3e4 * (1.0 + np.sin(9.0 * t + np.arange(4))))
            inst.set_inputs("xt", np.array([283.29, 278.52, 283.29, 278.52]) + 10.0 * t)
            inst.set_inputs("vxt", np.full(4, 10.0))
        inst.fmu.doStep(t0 + n * H, H)
        out.append(inst.outputs())
    return np.array(out)
