"""Slaves as the algorithms see them, and the fmpy-backed FMU slave.

An algorithm touches a slave only through this interface (after OSP
libcosim's ``slave``): ``set_inputs``, ``get_outputs``, ``do_step``,
``get_state``/``set_state``/``free_state``, and ``name``. :class:`FMUSlave`
implements it over fmpy's ``FMU2Slave`` and turns every failed FMI call into a
:class:`SimulationError` that names the FMU, the function and the time, in
one line; every FMU log message goes to Python logging under
``vrcosim.fmu.<name>`` as ``[category] message``, at the level of its status
(fmi2OK: INFO, fmi2Warning/fmi2Discard: WARNING, fmi2Error: ERROR, fmi2Fatal:
CRITICAL).
"""
import ast
import logging
import re
import shutil
import tempfile

import numpy as np

from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2Real, fmi2True,
                       fmi2ValueReference, fmi2Warning)
from fmpy import calloc, free

from vrcommon.errors import ParameterError, SimulationError

_STATUS_LEVEL = {0: logging.INFO, 1: logging.WARNING, 2: logging.WARNING, 3: logging.ERROR,
                 4: logging.CRITICAL, 5: logging.INFO}

#: pythonfmu 0.7.0 reports an exception raised by the slave (fmi2Fatal) as
#: "Fatal py exception encountered: [call] PyObject_CallMethod\nType('message')"
_PYTHONFMU_FATAL = re.compile(r"Fatal py exception encountered: \[(?P<call>[^\]]*)\][^\n]*\n"
                              r"(?P<type>[\w.]+)\((?P<args>.*)\)\s*$", re.S)


def fmu_message(text):
    """An FMU log message as one line: pythonfmu's wrapper around an
    exception is reduced to the exception's own message."""
    match = _PYTHONFMU_FATAL.match(text)
    if match:
        try:
            args = ast.literal_eval(match["args"])
        except (ValueError, SyntaxError):
            args = match["args"]
        message = args[0] if isinstance(args, tuple) and args else args
        if not isinstance(message, str) or not message:
            message = f"{match['type']}: {message!r}"
        elif match["type"] not in ("SimulationError", "ParameterError", "VrcosimError"):
            message = f"{match['type']}: {message}"
        text = message
    return " ".join(text.split())


class FMUSlave:
    """One instance of an FMI 2.0 co-simulation FMU.

    Parameters
    ----------
    path : str or Path, the .fmu file
    name : str, instance name used in messages and logging
    """

    def __init__(self, path, name):
        self.name = name
        self.path = str(path)
        self.time = 0.0
        self.messages = []            # (category, status, text) of every log call
        self.model_description = read_model_description(self.path)
        self.variables = {v.name: v for v in self.model_description.modelVariables}
        self._unzipdir = tempfile.mkdtemp(prefix=f"vrcosim-{name}-")
        try:
            extract(self.path, self._unzipdir)
            md = self.model_description
            self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=self._unzipdir,
                                 modelIdentifier=md.coSimulation.modelIdentifier,
                                 instanceName=name)
            self._log = logging.getLogger(f"vrcosim.fmu.{name}")
            self._callbacks = fmi2CallbackFunctions()
            self._callbacks.logger = fmi2CallbackLoggerTYPE(self._on_log)
            self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
            self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
            self._call("instantiate", callbacks=self._callbacks, loggingOn=True)
        except BaseException:
            # no close() will come for a slave that was never made: its
            # unpacked copy (about 0.9 MB) would stay in the temp folder
            shutil.rmtree(self._unzipdir, ignore_errors=True)
            raise
        self._vr_cache = {}
        self._buffers = {}
        # a step's calls go to the FMU's functions directly (the argument
        # types fmpy declared on them), the status checked here as fmpy's
        # wrapper would: a few us less per call than through the wrapper
        self._component = self.fmu.component
        dll = self.fmu.dll
        self._get_real, self._set_real, self._step = (dll.fmi2GetReal, dll.fmi2SetReal,
                                                      dll.fmi2DoStep)

    # -- errors and logging ------------------------------------------------------
    def _on_log(self, _env, _instance, status, category, message):
        text = fmu_message(message.decode("utf-8", "replace") if message else "")
        cat = category.decode("utf-8", "replace") if category else ""
        self.messages.append((cat, status, text))
        level = _STATUS_LEVEL.get(status, logging.INFO)
        if cat:
            self._log.log(level, "[%s] %s", cat, text)
        else:
            self._log.log(level, "%s", text)

    def last_error(self):
        """Text of the FMU's last error-level log message, or ''."""
        for _cat, status, text in reversed(self.messages):
            if status >= 3:
                return text
        return ""

    def _call(self, function, *args, **kwargs):
        try:
            return getattr(self.fmu, function)(*args, **kwargs)
        except FMICallException as exc:
            self._failed(function, exc)

    def _failed(self, function, exc):
        """Raise the SimulationError of a failed call: ``function`` the fmpy
        method's name, ``exc`` fmpy's exception (or what stands for it)."""
        detail = self.last_error()
        if function.startswith("fmi2"):         # the fmpy method's name
            function = function[4].lower() + function[5:]
        raise SimulationError(f"{self.name}: {function} failed at t = {self.time:.6g} s"
                              + (f": {detail}" if detail else f" ({exc})"), self.time) from None

    def _checked(self, status, function):
        """A direct call's status, checked as fmpy's wrapper does (above
        fmi2Warning fails)."""
        if status > fmi2Warning:
            self._failed(function, FMICallException(function=function, status=status))

    # -- set-up ---------------------------------------------------------------------
    def _refs(self, names):
        key = tuple(names)
        if key not in self._vr_cache:
            try:
                self._vr_cache[key] = [self.variables[n].valueReference for n in names]
            except KeyError as exc:
                raise ParameterError(f"{self.name} has no variable {exc.args[0]!r}") from None
        return self._vr_cache[key]

    def set_values(self, values):
        """Set parameters or inputs by name, each with its FMI type."""
        by_type = {"Real": ({}, "setReal"), "Integer": ({}, "setInteger"),
                   "Boolean": ({}, "setBoolean"), "String": ({}, "setString")}
        for name, value in values.items():
            if name not in self.variables:
                raise ParameterError(f"{self.name} has no variable {name!r}")
            by_type[self.variables[name].type][0][name] = value
        for group, setter in by_type.values():
            if group:
                kind = {"setReal": float, "setInteger": int, "setBoolean": bool,
                        "setString": str}[setter]
                self._call(setter, self._refs(list(group)), [kind(v) for v in group.values()])

    def enter_initialization(self, parameters, start_time=0.0, stop_time=None):
        self.time = start_time
        self._call("setupExperiment", startTime=start_time, stopTime=stop_time)
        self.set_values(parameters)
        self._call("enterInitializationMode")

    def exit_initialization(self):
        self._call("exitInitializationMode")

    # -- the slave interface ----------------------------------------------------------
    def _buffer(self, names):
        """(value references, values) as ctypes arrays for ``names`` and a
        numpy view of the values: built once per set of names, so a step's
        getReal and setReal convert nothing."""
        key = tuple(names)
        try:
            return self._buffers[key]
        except KeyError:
            refs = self._refs(key)
            values = (fmi2Real * len(refs))()
            buffer = ((fmi2ValueReference * len(refs))(*refs), values,
                      np.ctypeslib.as_array(values))
            self._buffers[key] = buffer
            return buffer

    def set_inputs(self, names, values):
        """Set the Real inputs ``names`` (a tuple) to ``values``."""
        refs, buffer, view = self._buffer(names)
        view[:] = values
        self._checked(self._set_real(self._component, refs, len(view), buffer), "fmi2SetReal")

    def get_outputs(self, names):
        """The Real variables ``names`` (a tuple) as a new float array."""
        refs, buffer, view = self._buffer(names)
        self._checked(self._get_real(self._component, refs, len(view), buffer), "fmi2GetReal")
        return view.copy()

    def do_step(self, t, h):
        self.time = t
        self._checked(self._step(self._component, t, h, fmi2True), "fmi2DoStep")
        self.time = t + h

    def get_state(self):
        return self._call("getFMUstate"), self.time

    def set_state(self, state):
        fmu_state, self.time = state
        self._call("setFMUstate", fmu_state)

    def free_state(self, state):
        self._call("freeFMUstate", state[0])

    def close(self):
        try:
            self.fmu.terminate()
        except Exception:       # already failed; freeing still matters
            pass
        try:
            self.fmu.freeInstance()
        finally:
            shutil.rmtree(self._unzipdir, ignore_errors=True)
