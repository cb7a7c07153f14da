"""What the Vehicle and Pavement slaves share: parameters registered from the
dataclass metadata, four-tire signal groups, the communication step, the FMU
state, error reporting and the modelDescription details pythonfmu 0.7.0 does
not write (units, UnitDefinitions, output dependencies, InitialUnknowns).

Step semantics (both slaves): an input set before ``doStep(t, H)`` is the
input's value at the END of the step, t + H. The slave takes
k = ceil(H/step - 1e-9) equal sub-steps h = H/k and feeds sub-step j the input
interpolated linearly between its value at the previous communication point
(remembered, part of the FMU state) and the new one; with H = step this is
exactly one step of master/reference.py's ReferenceSolver. Time inside the slave
is t_base + n*h from integer counters.

The model starts (Vehicle.start / Pavement.start with the inputs at the start
time) at exitInitializationMode, and also when an output is read in
initialization mode, so a master can run a coupled start-up loop there
(set inputs, read outputs) before leaving it; a start is redone only when a
parameter or an input changed.

Errors: doStep never raises (pythonfmu 0.7.0 turns any Python exception into
fmi2Fatal): it logs the time and the cause at fmi2Error and returns
fmi2Discard. A call that FMI does not allow (a fixed parameter set after
initialization, doStep after terminate, past the declared stop time or
beyond MAX_SUBSTEPS sub-steps, a state that is not this instance's) is
refused with ``refuse``: nothing changes and the FMU's loader
(fmu_src/native/fmu_loader.c) returns fmi2Error with the message.
exitInitializationMode (and an output read in initialization mode) ignore a
return value in pythonfmu 0.7.0: a parameter the model refuses (ParameterError:
out of range, a road file that cannot be used) is refused there as above
(fmi2Error with the message); any other failure is an exception, returned as
fmi2Fatal with the exception's message in the log; see
ModelSlave._raise_to_host for what keeps the host alive after it. The loader
forwards errors and warnings to the host whether or not logging is on, the
rest only with loggingOn = true. A successful start logs, at fmi2OK, the
sub-step and the largest stable step.
"""
import contextvars
import ctypes
import functools
import dataclasses
import math
import os
from dataclasses import dataclass
from xml.etree.ElementTree import Element, SubElement

import numpy as np
from pythonfmu import (Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real,
                       String)
from pythonfmu.enums import Fmi2Status

from fmu_src import state_codec
from vrcommon.errors import ParameterError, SimulationError, VrcosimError
from vrcommon.finite import all_finite
from vrcommon.params import describe_range, field_specs, spec, validate

TIRES = 4
#: relative slack in H/step so a step size a rounding error above a multiple
#: of ``step`` does not cost an extra sub-step
SUBSTEP_SLACK = 1e-9
#: doStep's currentCommunicationPoint may differ from the slave's own time by
#: this much, relative to max(|t|, H): masters that accumulate t += H drift
TIME_SLACK = 1e-9
#: the most sub-steps one doStep may take: a communication step longer than
#: MAX_SUBSTEPS * step is refused (fmi2Error) instead of running for hours
MAX_SUBSTEPS = 100_000

#: SI base-unit exponents of every unit the slaves use (FMI 2.0 <BaseUnit>).
#: None: the damper law's exponent p is a parameter, so there is no fixed base
#: unit; the unit is declared without <BaseUnit>.
BASE_UNITS = {
    "1": {}, "s": dict(s=1), "m": dict(m=1), "rad": dict(rad=1), "kg": dict(kg=1),
    "m/s": dict(m=1, s=-1), "m/s2": dict(m=1, s=-2), "rad/s": dict(rad=1, s=-1),
    "kg.m2": dict(kg=1, m=2), "kg/m3": dict(kg=1, m=-3), "1/m": dict(m=-1),
    "1/m2": dict(m=-2), "m3": dict(m=3), "N": dict(kg=1, m=1, s=-2), "N/m": dict(kg=1, s=-2),
    "N.s/m": dict(kg=1, s=-1), "N/m3": dict(kg=1, m=-2, s=-2),
    "N.s/m3": dict(kg=1, m=-2, s=-1), "Pa": dict(kg=1, m=-1, s=-2),
    "Pa.s": dict(kg=1, m=-1, s=-1), "N.(s/m)^p": None,
}


@dataclass(frozen=True)
class StepParams:
    #: default: master/data/paper.toml's simulation.dt (tests/test_fmu_build.py
    #: keeps the two equal; the FMUs do not carry master)
    step: float = spec(5e-4, "s", "internal integration step; a communication step H is "
                       "taken in ceil(H/step) equal sub-steps", low=0.0, low_open=True)

    def __post_init__(self):
        validate(self)


TIRE_NAMES = ("front-left", "rear-left", "front-right", "rear-right")


def tire_names(name, count=TIRES):
    """name1..name<count>, one per tire (four per vehicle)."""
    return tuple(f"{name}{i}" for i in range(1, count + 1))


@dataclass(frozen=True)
class Signal:
    """An input or output: name1..name4, one per tire (name1..name<4 N> for
    the tires of N vehicles: one start value each), or ``name`` alone when
    ``start`` has one value. ``description`` may hold {i} and {tire}."""
    name: str
    unit: str
    description: str
    start: tuple = (0.0,) * TIRES

    @property
    def names(self):
        return (self.name,) if len(self.start) == 1 else tire_names(self.name, len(self.start))

    def describe(self, index):
        tire = TIRE_NAMES[index % TIRES]
        if len(self.start) > TIRES:
            tire = f"vehicle {index // TIRES + 1}, {tire}"
        return self.description.format(i=index + 1, tire=tire)


def _when(when, message):
    """``message`` opened by ``when``: None, a string or a callable giving one."""
    if callable(when):
        when = when()
    return message if when is None else f"{when}: {message}"


class _RefusalChannel(ctypes.Structure):
    """The FMU loader's refusal channel (fmu_src/native/fmu_loader.c); the
    fields after ``take`` only where ``magic`` is CHANNEL_MAGIC."""
    _fields_ = [("refuse", ctypes.CFUNCTYPE(None, ctypes.c_char_p)),
                ("take", ctypes.c_void_p),
                ("magic", ctypes.c_ulonglong),
                ("offer", ctypes.CFUNCTYPE(None, ctypes.c_void_p)),
                ("take_offer", ctypes.c_void_p)]


#: the loader's CHANNEL_MAGIC: its channel takes signal windows
CHANNEL_MAGIC = 0x76726373696d3032
#: the loader's WINDOW_VERSION
WINDOW_VERSION = 1


class SignalWindow(ctypes.Structure):
    """What the slave offers the FMU loader (fmu_loader.c, "the signal
    window"; the same layout): its signal array (inputs first, at consecutive
    value references), whether a getReal may be served from it, and the
    method that runs a doStep with the arguments the loader writes into
    ``time`` and ``step``."""
    _fields_ = [("version", ctypes.c_int), ("ready", ctypes.c_int),
                ("signals", ctypes.c_void_p), ("first", ctypes.c_uint),
                ("inputs", ctypes.c_uint), ("count", ctypes.c_uint),
                ("time", ctypes.c_double), ("step", ctypes.c_double),
                ("do_step", ctypes.py_object)]


#: the process's refusal channel, agreed on by the first FMU loader to start
_channel = None


def refusal_channel(address):
    """Called by each FMU loader as it starts, with the address of its own
    channel; returns the address every loader of the process uses (the first
    one offered), so that a refusal reaches whichever loader made the call."""
    global _channel
    if _channel is None:
        _channel = ctypes.cast(address, ctypes.POINTER(_RefusalChannel)).contents
        _channel.address = address
    return _channel.address


#: set to "off" in the environment, no slave offers its signal window: every
#: call goes through pythonfmu (the same results, slower)
WINDOW_SWITCH = "VRCOSIM_FMU_WINDOW"


def offer_window(window):
    """Offer the loader that is making this slave its signal window
    (nothing without a loader, with one of an older build, or with
    WINDOW_SWITCH off)."""
    if (_channel is not None and _channel.magic == CHANNEL_MAGIC
            and os.environ.get(WINDOW_SWITCH, "").lower() != "off"):
        _channel.offer(ctypes.addressof(window))


def refuse(message):
    """Refuse the FMI call in progress: it returns fmi2Error and ``message``
    is logged at fmi2Error. The caller returns normally afterwards, having
    changed nothing (the instance stays exactly as it was).

    Without the loader (the slave run by pythonfmu's binary alone) there is
    no fmi2Error to be had: the refusal raises, which pythonfmu returns as
    fmi2Fatal with the message in the log.
    """
    if _channel is None:
        raise SimulationError(message)
    _channel.refuse(message.encode("utf-8", "replace"))


def quiet_context():
    """A context (contextvars) in which numpy's floating-point warnings are
    off, for the model's sub-steps: a non-finite result is reported through
    the FMU's log, with the time, and numpy's warnings would only add noise.
    numpy >= 2 keeps its error state in a context variable, so it is set
    once here and a step only enters the context (a fraction of a
    microsecond, against a few for np.errstate), leaving the host's own
    numpy settings alone. With an older numpy: None (a step then uses
    np.errstate)."""
    if int(np.__version__.split(".")[0]) < 2:
        return None
    context = contextvars.copy_context()
    context.run(np.seterr, all="ignore")
    return context


def describe_error(exc):
    """The project's errors carry a complete message; others get their type too."""
    return str(exc) if isinstance(exc, VrcosimError) else f"{type(exc).__name__}: {exc}"


class ModelSlave(Fmi2Slave):
    """Base of the FMI adapters: subclasses declare the interface and the model calls.

    Class attributes
    ----------------
    parameter_classes : frozen dataclasses whose fields become FMI parameters
        (StepParams is appended); built in this order when the model starts.
    inputs, outputs : tuples of Signal; inputs are read as an array of shape
        (len(inputs), 4) in this order.
    feedthrough : {output name: input names it depends on directly}.

    Hooks: make_model(*params) -> model; start_model(u) -> result at t0;
    substep(h, t, u) -> result at t + h; run_substeps(h, t_base, n, inputs):
    a step's sub-steps, substep per row (a model that can skip what is not
    published, all of a step's sub-steps but the last, or take them in one
    call overrides it); publish(t, result) writes outputs;
    check_inputs(u) may raise before the step touches the model;
    get_model_state() / set_model_state(state).
    """

    parameter_classes = ()
    inputs = ()
    outputs = ()
    feedthrough = {}

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.model = None
        self.params = None
        self._built_from = None
        self._prev = None
        #: {k: (1 - j/k, j/k), j = 1..k}: a step's input interpolation weights
        self._interpolation = {}
        self._clock = (0.0, 0, None)          # (t_base, n, h): time = t_base + n*h
        self._failure = None
        self._start_time = 0.0
        self._start_key = None
        self._window = None                 # SignalWindow, set below
        self._quiet = quiet_context()
        self._initializing = False
        # fixed parameters are locked once exitInitializationMode was called
        self._parameters_locked = False
        self._locked_parameters = None      # _parameters() once they are fixed
        self._terminated = False
        self._stop_time = None
        self._units = {}
        self._parameter_names = []
        for cls in self.all_parameter_classes():
            for name, meta in field_specs(cls).items():
                self._register_parameter(cls, name, meta)
        # the inputs and outputs live in one array, inputs first, so that
        # getReal and setReal of many of them are one indexing operation
        # (pythonfmu's own loop calls a getter per variable: tens of
        # microseconds a step that a master pays twice per FMU)
        signals = [(Fmi2Causality.input, sig) for sig in self.inputs] + \
                  [(Fmi2Causality.output, sig) for sig in self.outputs]
        self._signals = np.array([v for _, sig in signals for v in sig.start], dtype=float)
        self._input_count = sum(len(sig.start) for sig in self.inputs)
        self._input_values = self._signals[:self._input_count]
        self._output_values = self._signals[self._input_count:]
        self._signal_position = {}          # value reference -> index in _signals
        position = 0
        for causality, sig in signals:
            for index, name in enumerate(sig.names):
                # outputs have no setter: set_real refuses them by name
                setter = (functools.partial(self._signals.__setitem__, position)
                          if causality == Fmi2Causality.input else None)
                var = Real(name, causality=causality, description=sig.describe(index),
                           getter=functools.partial(self._signals.item, position),
                           setter=setter)
                self._add(name, None, var, sig.unit)
                self._signal_position[var.value_reference] = position
                position += 1
        self._output_refs = {var.value_reference for var in self.vars.values()
                             if var.causality == Fmi2Causality.output}
        self._input_position = {vr: i for vr, i in self._signal_position.items()
                                if i < self._input_count}
        self._get_index = {}                # tuple of value references -> index array
        self._set_index = {}
        # the window needs the signals at consecutive value references, in
        # the array's order (pythonfmu numbers variables as registered)
        first = min(self._signal_position, default=0)
        if all(i == vr - first for vr, i in self._signal_position.items()):
            self._window = SignalWindow(WINDOW_VERSION, 1, self._signals.ctypes.data, first,
                                        self._input_count, len(self._signals), 0.0, 0.0,
                                        self._window_step)
            offer_window(self._window)

    @property
    def _initializing(self):
        return self._initializing_flag

    @_initializing.setter
    def _initializing(self, flag):
        # in initialization mode an output read may start the model: the
        # loader then hands getReal to get_real
        self._initializing_flag = flag
        if self._window is not None:
            self._window.ready = 0 if flag else 1

    def _window_step(self):
        """doStep as the loader calls it (SignalWindow): 1 when the step was
        not taken (fmi2Discard, or fmi2Error when refused), plus 2 when
        messages wait to be forwarded."""
        window = self._window
        code = 0 if self.do_step(window.time, window.step) else 1
        return code | 2 if self.log_queue else code

    # -- interface -----------------------------------------------------------------
    @classmethod
    def all_parameter_classes(cls):
        return tuple(cls.parameter_classes) + (StepParams,)

    def _add(self, name, start, var, unit):
        """Register ``var``; a parameter is the attribute ``name`` (start
        value ``start``), a signal (start None) has its own getter."""
        if hasattr(self, name):
            raise AttributeError(f"FMI variable {name!r} clashes with an attribute of the slave")
        if start is not None:
            setattr(self, name, start)
        self.register_variable(var, nested=False)
        if unit not in ("", None):
            self._units[name] = unit

    def _register_parameter(self, cls, name, meta):
        kind = {float: Real, int: Integer, bool: Boolean, str: String}[meta["kind"]]
        desc = f"{meta['description']}; allowed: {describe_range(meta)}"
        default = next(f.default for f in dataclasses.fields(cls) if f.name == name)
        var = kind(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed,
                   description=desc)
        self._add(name, default, var, meta["unit"] if kind is Real else "")
        self._parameter_names.append(name)

    def write_outputs(self, *parts):
        """Set every output: ``parts`` are 1-D sequences that join to the
        outputs in the order of ``outputs``."""
        self._output_values[:] = np.concatenate(parts)

    def _read_inputs(self, when=None):
        """The inputs, shape (len(inputs), tires); a non-finite one raises,
        ``when`` (if given) opening the message."""
        u = self._input_values.copy().reshape(len(self.inputs), -1)
        if not all_finite(self._input_values):
            i, j = np.argwhere(~np.isfinite(u))[0]
            name = self.inputs[i].names[j]
            raise SimulationError(_when(when, f"input {name} = {float(u[i, j])!r} is not finite"))
        return u

    def _check_finite(self, when=None):
        values = self._output_values
        if not all_finite(values):
            i = int(np.flatnonzero(~np.isfinite(values))[0])
            name = [n for sig in self.outputs for n in sig.names][i]
            raise SimulationError(_when(when, f"output {name} = {float(values[i])!r} is not "
                                              "finite (the model diverged)"))
        if not self.state_is_finite():
            raise SimulationError(_when(when, "the model state is not finite (the model "
                                              "diverged)"))

    def state_is_finite(self):
        """Whether the model's state is finite beyond what the outputs show;
        a slave whose outputs already cover its whole state overrides it."""
        return all_finite(self.model.state.a)

    @property
    def time(self):
        t_base, n, h = self._clock
        return t_base if h is None else t_base + n * h

    # -- FMI calls -----------------------------------------------------------------------
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._start_time = float(start_time)
        self._stop_time = None if stop_time is None else float(stop_time)

    def _build(self):
        values = tuple(getattr(self, name) for name in self._parameter_names)
        if self.model is not None and values == self._built_from:
            return
        self.model = None
        self.params = [cls(**self.parameter_values(cls)) for cls in self.all_parameter_classes()]
        self._step = self.params[-1].step
        self.model = self.make_model(*self.params[:-1])
        self._stable_step = self.model.max_stable_step()
        self._built_from = values

    def parameter_values(self, cls):
        """{name: value} of the FMI parameters of dataclass ``cls``, as the
        model is built from them (a slave may resolve them, e.g. a file's
        name in the FMU's resources)."""
        return {name: getattr(self, name) for name in field_specs(cls)}

    @property
    def step_size(self):
        """The internal step (s), ``step``, as the model was built with it."""
        return self._step

    def enter_initialization_mode(self):
        self._initializing = True

    def exit_initialization_mode(self):
        self._start("exitInitializationMode")
        self._initializing = False
        self._parameters_locked = True

    def terminate(self):
        self._terminated = True

    def get_real(self, vrs):
        # the master may read outputs in initialization mode (the coupled
        # start-up loop sets inputs and reads outputs until they agree)
        if self._initializing and not self._output_refs.isdisjoint(vrs):
            self._start("getReal in initialization mode")
        index = self._signal_index(self._get_index, vrs, self._signal_position)
        if index is None:
            self._check_references("getReal", vrs)
            return super().get_real(vrs)
        return self._signals[index].tolist()

    def set_real(self, vrs, values):
        index = self._signal_index(self._set_index, vrs, self._input_position)
        if index is not None:
            self._signals[index] = values
            return
        self._check_references("setReal", vrs)
        outputs = [self.vars[vr].name for vr in vrs if vr in self._output_refs]
        if outputs:
            message = f"setReal: {outputs[0]} is an output; FMI 2.0 does not let it be set"
            self._raise_to_host(SimulationError(message), message)
        if self._refused_parameter_change("setReal", vrs):
            return
        return super().set_real(vrs, values)

    def set_integer(self, vrs, values):
        self._check_references("setInteger", vrs)
        if not self._refused_parameter_change("setInteger", vrs):
            super().set_integer(vrs, values)

    def set_boolean(self, vrs, values):
        self._check_references("setBoolean", vrs)
        if not self._refused_parameter_change("setBoolean", vrs):
            super().set_boolean(vrs, values)

    def set_string(self, vrs, values):
        self._check_references("setString", vrs)
        if not self._refused_parameter_change("setString", vrs):
            super().set_string(vrs, values)

    def _refused_parameter_change(self, call, vrs):
        """Whether the call sets a fixed parameter after initialization (then
        it is refused, and none of its values is set)."""
        if not self._parameters_locked:
            return False
        fixed = [self.vars[vr].name for vr in vrs
                 if self.vars[vr].variability == Fmi2Variability.fixed]
        if fixed:
            refuse(f"{call}: {fixed[0]} is a fixed parameter; it cannot change after "
                   "exitInitializationMode (FMI 2.0); nothing was set")
        return bool(fixed)

    def _check_references(self, call, vrs):
        unknown = [vr for vr in vrs if vr not in self.vars]
        if unknown:
            message = f"{call}: no variable has the value reference {unknown[0]}"
            self._raise_to_host(SimulationError(message), message)

    @staticmethod
    def _signal_index(cache, vrs, positions):
        """Index array into _signals for value references that are all in
        ``positions``, else None (cached per tuple of references)."""
        key = tuple(vrs)
        try:
            return cache[key]
        except KeyError:
            pass
        index = None
        if key and all(vr in positions for vr in key):
            index = np.array([positions[vr] for vr in key], dtype=np.intp)
        if len(cache) < 64:         # a master asks for a few fixed sets
            cache[key] = index
        return index

    def _start(self, when):
        """Start the model from the parameters and the inputs at the start
        time and set the outputs, unless neither changed since the last start."""
        key = (tuple(getattr(self, n) for n in self._parameter_names)
               + tuple(self._input_values.tolist()))
        if self.model is not None and key == self._start_key:
            return
        when = f"{when} at t = {self._start_time:.9g} s"
        try:
            self._build()
            u = self._read_inputs()
            self.publish(self._start_time, self.start_model(u))
            self._prev = u
            self._clock = (self._start_time, 0, None)
            self._failure = None
            self._check_finite()
            self._start_key = key
        except ParameterError as exc:
            # a parameter (or a file it names) that cannot be used: the call
            # is refused, fmi2Error with the message; the instance is kept
            self.model = self._start_key = None
            self._failure = f"{when} failed: {describe_error(exc)}"
            refuse(self._failure)
            return
        except Exception as exc:
            self.model = self._start_key = None
            self._failure = f"{when} failed: {describe_error(exc)}"
            self._raise_to_host(exc, self._failure)
        self.log(f"{when}: started (sub-steps of at most {self.step_size:g} s; largest "
                 f"stable step {self._stable_step:.6g} s)")

    def _raise_to_host(self, exc, message):
        """Fail the current FMI call the only way pythonfmu 0.7.0 allows: an
        exception, returned as fmi2Fatal, whose repr pythonfmu logs (nothing
        else may be logged in the same call, or it logs "unknown error").

        pythonfmu 0.7.0's error path releases its references to the instance,
        its class and its log list (cleanPyObject) without dropping the
        pointers, and its destructor releases them again: without one extra
        reference each, they are freed while still in use and the host
        crashes later. Should pythonfmu fix that, the extra references only
        leak three objects per failure.
        """
        for obj in (self, type(self), self.log_queue):
            ctypes.pythonapi.Py_IncRef(ctypes.py_object(obj))
        raise (type(exc) if isinstance(exc, VrcosimError) else SimulationError)(message) from exc

    def do_step(self, current_time, step_size):
        refusal = self._step_refusal(current_time, step_size)
        if refusal is not None:
            refuse(f"doStep(t = {current_time:.9g} s, H = {step_size:.6g} s) refused: {refusal}")
            return False
        try:
            self._do_step(current_time, step_size)
            return True
        except Exception as exc:
            self.log(f"doStep(t = {current_time:.9g} s, H = {step_size:.6g} s) failed: "
                     f"{describe_error(exc)}", Fmi2Status.error)
            return False
        except BaseException as exc:
            # KeyboardInterrupt (a host that lets SIGINT raise), SystemExit:
            # the step is lost half way; fmi2Fatal with the cause, through
            # _raise_to_host (a bare exception through pythonfmu 0.7.0 frees
            # the instance twice: the host crashes later)
            self._failure = (f"doStep(t = {current_time:.9g} s, H = {step_size:.6g} s) "
                             f"interrupted: {type(exc).__name__}: {exc}")
            self._raise_to_host(exc, self._failure)

    def _step_refusal(self, current_time, H):
        """Why doStep may not run at all (FMI's call order, the sub-step cap,
        the declared stop time), or None; checked before anything changes."""
        if self._terminated:
            return "the FMU was terminated (fmi2Terminate); only fmi2Reset or fmi2FreeInstance may follow"
        if self.model is None or not (math.isfinite(H) and H > 0.0):
            return None                 # _do_step says what is wrong
        substeps = math.ceil(H / self._step - SUBSTEP_SLACK)
        if substeps > MAX_SUBSTEPS:
            return (f"it would take {substeps} sub-steps of {self._step:g} s, more than the cap "
                    f"of {MAX_SUBSTEPS} per doStep; take shorter communication steps")
        stop = self._stop_time
        if stop is not None and current_time + H > stop + TIME_SLACK * max(abs(stop), H):
            return (f"it ends at {current_time + H:.9g} s, past the stop time {stop:.9g} s "
                    "declared in fmi2SetupExperiment")
        return None

    def _do_step(self, current_time, H):
        if self.model is None:
            raise SimulationError("the FMU is not initialised: "
                                  + (self._failure or "exitInitializationMode was not called"))
        if self._failure is not None:
            raise SimulationError(f"an earlier step failed ({self._failure}); restore a state "
                                  "with fmi2SetFMUstate to go on")
        t_base, n, h_old = self._clock
        now = t_base if h_old is None else t_base + n * h_old
        if not (math.isfinite(H) and H > 0.0):
            raise SimulationError(f"communication step H = {H!r} s must be > 0")
        if abs(current_time - now) > TIME_SLACK * max(abs(now), H):
            raise SimulationError(f"currentCommunicationPoint {current_time!r} s differs from "
                                  f"the FMU's time {now!r} s")
        t_end = current_time + H
        # messages are formatted only on failure (a step is a few microseconds)
        new = self._read_inputs(lambda: f"at t = {t_end:.9g} s (end of the step)")
        self.check_inputs(new)
        k = max(1, math.ceil(H / self._step - SUBSTEP_SLACK))
        h = H / k
        if h != h_old:
            # a new sub-step size restarts the counter where the old one ended
            t_base, n = now, 0
        try:
            # a non-finite result is reported below through the FMU's log,
            # with the time (quiet_context)
            if self._quiet is not None:
                result = self._quiet.run(self._substeps, k, h, t_base, n, new)
            else:
                with np.errstate(all="ignore"):
                    result = self._substeps(k, h, t_base, n, new)
            self._clock = (t_base, n + k, h)
            self._prev = new
            t = t_base + (n + k) * h
            self.publish(t, result)
            self._check_finite(lambda: f"at t = {t:.9g} s")
        except Exception as exc:
            message = describe_error(exc)
            self._failure = message if message.startswith("at t = ") else \
                f"at t = {t_end:.9g} s: {message}"
            raise

    def _substeps(self, k, h, t_base, n, new):
        """The k sub-steps of h (s) of a step whose inputs end at ``new``;
        the sub-steps before the last get the inputs interpolated from the
        last communication point's."""
        if k == 1:
            return self.substep(h, t_base + n * h, new)
        # the inputs at each sub-step's end, (k, ...): the last is ``new``
        weights = self._interpolation.get(k)
        if weights is None:
            frac = (np.arange(1, k + 1) / k).reshape((k,) + (1,) * new.ndim)
            weights = self._interpolation[k] = (1.0 - frac, frac)
        inputs = weights[0] * self._prev + weights[1] * new
        inputs[-1] = new
        return self.run_substeps(h, t_base, n, inputs)

    def run_substeps(self, h, t_base, n, inputs):
        """Sub-steps of h (s), the j-th from t_base + (n + j) h (s), one per
        row of ``inputs`` (the inputs at each sub-step's end; the last row
        the step's); returns the last sub-step's result. A model that can
        take them in one call overrides this."""
        for j, u in enumerate(inputs):
            result = self.substep(h, t_base + (n + j) * h, u)
        return result

    # -- FMU state -----------------------------------------------------------------
    def _parameters(self):
        """{name: value} of the FMI parameters, as a state carries them: after
        exitInitializationMode they are fixed (a change is refused), so the
        dictionary is built once then and shared by every state taken (a
        master takes one per macro step to roll back; some 10 us each)."""
        if self._locked_parameters is not None:
            return self._locked_parameters
        values = {name: getattr(self, name) for name in self._parameter_names}
        if self._parameters_locked:
            self._locked_parameters = values
        return values

    def _get_fmu_state(self):
        # no encoding here: a master takes a state per macro step for rollback
        return state_codec.State(
            type(self).__name__,
            self._parameters(),
            dict(signals=self._signals.copy(),
                 model=None if self.model is None else self.get_model_state(),
                 prev=None if self._prev is None else self._prev.copy(),
                 clock=self._clock, failure=self._failure, start_time=self._start_time,
                 start_key=self._start_key, initializing=self._initializing))

    def _set_fmu_state(self, state):
        try:
            self._restore(state)
        except state_codec.StateError as exc:
            refuse(f"setFMUstate: {exc}")
        except Exception as exc:
            self._raise_to_host(exc, f"setFMUstate failed: {describe_error(exc)}")

    def _restore(self, state):
        """Check ``state`` whole against this instance, then apply it; one that
        does not fit raises StateError and leaves the instance as it was."""
        if state is None:
            raise state_codec.StateError("there is no state (its deserialization was refused)")
        # any 3-tuple: with two FMUs in a process, the other's State class may
        # come from its own copy of state_codec
        if not (isinstance(state, tuple) and len(state) == 3):
            raise state_codec.StateError("not an FMU state of vrcosim")
        fmu, parameters, tree = state
        state_codec.check_fmu(fmu, type(self).__name__)
        if not isinstance(parameters, dict):
            raise state_codec.StateError("the state's parameters are not a dictionary")
        here = self._parameters()
        # fixed parameters cannot change after initialization: they are checked,
        # never set
        state_codec.check_parameters(parameters, here)
        # what may be built below (the model, the layout cache) is undone with
        # the rest of the instance's attributes if the state is refused
        saved = dict(vars(self))
        try:
            model_layout = type(None)
            if isinstance(tree, dict) and tree.get("model") is not None:
                try:
                    self._build()
                except Exception as exc:
                    raise state_codec.StateError(
                        "the model cannot be built from this instance's parameters: "
                        f"{describe_error(exc)}") from exc
                # the layout of the built model's state, kept per model: taking
                # a model state copies every modal array
                built, model_layout = getattr(self, "_model_state_layout", (None, None))
                if built is not self.model:
                    model_layout = state_codec.layout(self.get_model_state())
                    self._model_state_layout = (self.model, model_layout)
            Array, Maybe = state_codec.Array, state_codec.Maybe
            state_codec.check_layout(tree, dict(
                signals=Array("float64", self._signals.shape), model=model_layout,
                prev=Maybe(Array("float64", (len(self.inputs),
                                             self._input_count // len(self.inputs)))),
                clock=(float, int, Maybe(float)), failure=Maybe(str), start_time=float,
                start_key=Maybe(tuple), initializing=bool), "state")
            t_base, n, h = tree["clock"]
            if not (math.isfinite(t_base) and n >= 0 and
                    (n == 0 if h is None else math.isfinite(h) and h > 0.0)):
                raise state_codec.StateError(
                    f"state.clock {tree['clock']!r} is not (t_base, n, h): t_base finite, "
                    "n >= 0, h > 0 (or None with n = 0)")
            state_codec.check_finite(tree["start_time"], "state.start_time")
            if tree["model"] is not None and tree["prev"] is None:
                raise state_codec.StateError("state.prev is None, but the model has started")
            # inputs as read by a step (or the start), which refuses non-finite ones
            state_codec.check_finite(tree["prev"], "state.prev")
            if tree["failure"] is None:
                # every step checks its outputs and model state; only a failed one
                # may leave them non-finite (the inputs are the host's to set)
                state_codec.check_finite(tree["signals"][self._input_count:], "state.outputs")
                state_codec.check_finite(tree["model"], "state.model")
        except BaseException:
            vars(self).clear()
            vars(self).update(saved)
            raise
        self._signals[:] = tree["signals"]
        if tree["model"] is None:
            self.model = None
        else:
            self.set_model_state(tree["model"])
        self._prev = None if tree["prev"] is None else tree["prev"].copy()
        self._clock = tree["clock"]
        self._failure = tree["failure"]
        self._start_time = tree["start_time"]
        self._start_key = tree["start_key"]
        self._initializing = tree["initializing"]

    @staticmethod
    def _fmu_state_to_bytes(state):
        if state is None:
            refuse("serializeFMUstate: there is no state (its deserialization was refused)")
            return b""
        return state_codec.encode(*state)

    @classmethod
    def _fmu_state_from_bytes(cls, data):
        # pythonfmu calls this on the class, so the instance's parameters are
        # compared when the state is set (_restore)
        try:
            return state_codec.decode(data, cls.__name__)
        except state_codec.StateError as exc:
            refuse(f"deSerializeFMUstate: {exc}")
            return None

    # -- hooks ---------------------------------------------------------------------
    def check_inputs(self, u):
        pass

    # -- modelDescription.xml ------------------------------------------------------------
    def to_xml(self, model_options=dict()):
        root = super().to_xml(model_options)
        index = {}
        for i, sv in enumerate(root.find("ModelVariables"), start=1):
            name = sv.get("name")
            index[name] = i
            if name in self._units:
                sv[0].set("unit", self._units[name])
        units = Element("UnitDefinitions")
        for unit in sorted(set(self._units.values())):
            node = SubElement(units, "Unit", name=unit)
            base = BASE_UNITS[unit]
            if base is not None:
                SubElement(node, "BaseUnit", {k: str(v) for k, v in base.items()})
        position = list(root).index(root.find("CoSimulation")) + 1
        root.insert(position, units)

        structure = root.find("ModelStructure")
        structure.clear()
        outputs = SubElement(structure, "Outputs")
        initial = SubElement(structure, "InitialUnknowns")
        for name in (n for sig in self.outputs for n in sig.names):
            deps = sorted(index[d] for d in self.feedthrough.get(name, ()))
            SubElement(outputs, "Unknown", index=str(index[name]),
                       dependencies=" ".join(map(str, deps)))
            # computed from the parameters and the inputs at the start
            SubElement(initial, "Unknown", index=str(index[name]))
        return root
