"""Vehicle.fmu and Pavement.fmu in other FMI tool chains (docs/TOOLCHAINS.md).

* :func:`export_ssp` writes an SSP 1.0 archive: ``SystemStructure.ssd`` with
  both components, their connections (master.coupling.CONNECTIONS) and a
  parameter binding each, ``resources/Vehicle.fmu``, ``resources/Pavement.fmu``
  and the parameter set as ``resources/Vehicle.ssv``, ``resources/Pavement.ssv``
  (libcosim binds a parameter set to a component only and ignores SSP's
  ``prefix``, so each component gets its own file).
* :func:`export_container` packs both FMUs into one FMU with fmpy's
  container_fmu (the coupled system as a single FMU any importer runs).
* :func:`simulate_ssp_fmpy`, :func:`run_libcosim` run them and return rows
  with the columns of master.results, to compare with master.cosim.run_cosim.
* :func:`register_commands` adds ``vrcosim export-ssp`` and
  ``vrcosim export-container``.

The parameter set is everything master.cosim.fmu_parameters gives (physical
parameters, internal step, the vehicle's pre-rolled start state) plus the
**start values of the inputs** that the start-up loop of master.cosim.initialize
would end with (master.cosim.start_inputs). With those the FMUs start
consistently under any master, including one that exchanges nothing in
initialization mode.
"""
import json
import tempfile
import uuid
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np

from vrcommon.errors import ParameterError, SimulationError, VrcosimError
from .coupling import CONNECTIONS
from .observers import COLUMN_SOURCE
from .results import COLUMNS, DTYPE

NAME = "Coupled"
COMPONENTS = {"vehicle": "Vehicle", "pavement": "Pavement"}     # instance -> FMU stem
DEFAULT_SSP = Path("build") / f"{NAME}.ssp"
DEFAULT_CONTAINER = Path("build") / f"{NAME}.fmu"
#: recorded columns (master.results.COLUMNS) by the component that outputs them
OBSERVED = {src: [c for c in COLUMNS[1:] if COLUMN_SOURCE[c] == src] for src in COMPONENTS}

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
}
for _prefix, _uri in NS.items():
    ET.register_namespace(_prefix, _uri)


def _q(tag):
    prefix, name = tag.split(":")
    return f"{{{NS[prefix]}}}{name}"


# -- what the exports carry ---------------------------------------------------------
def _config_and_step(config, step):
    from .config import load_config
    config = load_config() if config is None else config
    step = config.simulation.dt if step is None else float(step)
    if not step > 0:
        raise ParameterError(f"parameter step={step!r} is out of range: must be > 0 s")
    if int(round(config.simulation.duration / step)) < 1:
        raise ParameterError(f"parameter step={step!r} s is out of range: the duration "
                             f"{config.simulation.duration!r} s holds no step of it")
    return config, step


def fmu_values(config):
    """{"vehicle": {name: value}, "pavement": {...}}: every FMU parameter
    (master.cosim.fmu_parameters) and the start values of the inputs
    (master.cosim.start_inputs)."""
    from .cosim import fmu_parameters, start_inputs
    vehicle, pavement = fmu_parameters(config)
    try:
        inputs = start_inputs(config, vehicle)
    except MemoryError as exc:
        raise ParameterError(f"parameters NM={config.pavement.NM}, NN={config.pavement.NN}: "
                             f"the plate does not fit in memory ({exc})") from None
    return {"vehicle": {**vehicle, **inputs["vehicle"]},
            "pavement": {**pavement, **inputs["pavement"]}}


def _literal(value, kind):
    if kind == "Boolean":
        return "true" if value else "false"
    if kind == "Integer":
        return str(int(value))
    return repr(float(value))          # shortest text that reads back to the same double


def _fmus(fmu_dir):
    from fmpy import read_model_description
    from .build import ensure_fmus
    paths = dict(zip(COMPONENTS, ensure_fmus(fmu_dir)))
    return {name: (Path(path), read_model_description(str(path))) for name, path in paths.items()}


def _variables(md):
    return {v.name: v for v in md.modelVariables}


# -- SSP ---------------------------------------------------------------------------------
def _ssv(name, values, variables):
    root = ET.Element(_q("ssv:ParameterSet"), version="1.0", name=name)
    params = ET.SubElement(root, _q("ssv:Parameters"))
    for pname, value in values.items():
        kind = variables[pname].type
        p = ET.SubElement(params, _q("ssv:Parameter"), name=pname)
        ET.SubElement(p, _q(f"ssv:{kind}"), value=_literal(value, kind))
    return root


def _ssd(fmus, config, step):
    root = ET.Element(_q("ssd:SystemStructureDescription"), version="1.0", name=NAME)
    system = ET.SubElement(root, _q("ssd:System"), name=NAME,
                           description="7-DOF truck on a double-layer viscoelastic plate "
                                       "(Li, Lu & Li 2011), vehicle-road-cosim")
    elements = ET.SubElement(system, _q("ssd:Elements"))
    connected = {(c.source, c.output) for c in CONNECTIONS}
    units = {}
    for name, stem in COMPONENTS.items():
        path, md = fmus[name]
        unit_defs = {u.name: u for u in md.unitDefinitions}
        comp = ET.SubElement(elements, _q("ssd:Component"), name=name, source=f"resources/{stem}.fmu",
                             type="application/x-fmu-sharedlibrary")
        connectors = ET.SubElement(comp, _q("ssd:Connectors"))
        for v in md.modelVariables:
            # every input and parameter; the outputs that are connected or recorded
            wanted = (v.causality in ("input", "parameter") or v.causality == "output" and (
                (name, v.name) in connected or v.name in OBSERVED[name]))
            if not wanted:
                continue
            conn = ET.SubElement(connectors, _q("ssd:Connector"), name=v.name, kind=v.causality)
            typed = ET.SubElement(conn, _q(f"ssc:{v.type}"))
            unit = unit_defs.get(v.unit) if v.type == "Real" else None
            if unit is not None and unit.baseUnit is not None:
                typed.set("unit", unit.name)
                units[unit.name] = unit.baseUnit
        bindings = ET.SubElement(comp, _q("ssd:ParameterBindings"))
        ET.SubElement(bindings, _q("ssd:ParameterBinding"), source=f"resources/{stem}.ssv")
    connections = ET.SubElement(system, _q("ssd:Connections"))
    for c in CONNECTIONS:
        ET.SubElement(connections, _q("ssd:Connection"), startElement=c.source,
                      startConnector=c.output, endElement=c.target, endConnector=c.input)
    unit_list = ET.SubElement(root, _q("ssd:Units"))
    for uname, base in sorted(units.items()):
        unit = ET.SubElement(unit_list, _q("ssc:Unit"), name=uname)
        exponents = {k: str(getattr(base, k)) for k in ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
                     if getattr(base, k)}
        ET.SubElement(unit, _q("ssc:BaseUnit"), exponents)
    experiment = ET.SubElement(root, _q("ssd:DefaultExperiment"), startTime="0",
                               stopTime=repr(float(config.simulation.duration)))
    annotations = ET.SubElement(experiment, _q("ssd:Annotations"))
    osp = ET.SubElement(annotations, _q("ssc:Annotation"), type="com.opensimulationplatform")
    algorithm = ET.SubElement(osp, _q("osp:Algorithm"))
    ET.SubElement(algorithm, _q("osp:FixedStepAlgorithm"), baseStepSize=repr(step))
    return root


def _xml_bytes(root):
    ET.indent(root)
    # the namespaces on the root element only: libcosim reads every attribute
    # of an element below it as a child node
    return ET.tostring(root, encoding="utf-8", xml_declaration=True)


def export_ssp(out=DEFAULT_SSP, config=None, step=None, fmu_dir=None):
    """Write the SSP archive ``out`` for ``config`` (default: the paper's) with
    communication step ``step`` (default config.simulation.dt; stored in the
    OSP annotation of the DefaultExperiment, whose stopTime is the configured
    duration). Returns the path."""
    from fmpy.ssp.ssd import read_ssd
    config, step = _config_and_step(config, step)
    fmus = _fmus(fmu_dir)
    values = fmu_values(config)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("SystemStructure.ssd", _xml_bytes(_ssd(fmus, config, step)))
        for name, stem in COMPONENTS.items():
            path, md = fmus[name]
            zf.write(path, f"resources/{stem}.fmu")
            zf.writestr(f"resources/{stem}.ssv",
                        _xml_bytes(_ssv(name, values[name], _variables(md))))
    try:
        read_ssd(str(tmp), validate=True)       # SSP 1.0 schemas of the SSD and the SSVs
    except Exception as exc:
        tmp.unlink()
        raise VrcosimError(f"{out} is not a valid SSP: {exc}") from None
    tmp.replace(out)
    return out


def read_experiment(ssp):
    """(stop time, communication step) (s) from the SSD's DefaultExperiment."""
    with zipfile.ZipFile(ssp) as zf:
        root = ET.fromstring(zf.read("SystemStructure.ssd"))
    experiment = root.find("ssd:DefaultExperiment", NS)
    fixed = experiment.find("ssd:Annotations/ssc:Annotation/osp:Algorithm/osp:FixedStepAlgorithm",
                            NS)
    return float(experiment.get("stopTime")), float(fixed.get("baseStepSize"))


def fmpy_parameter_set(ssp):
    """The SSP's parameter bindings as the one ParameterSet that fmpy's
    simulate_ssp takes (it does not apply the bindings itself), with names
    ``component.variable``, and Booleans as 1.0/0.0: fmpy 0.3.32 sets a
    Boolean to ``value != 0.0``, which is true for every string."""
    from fmpy.ssp.ssd import Parameter, ParameterSet, read_ssd
    ssd = read_ssd(str(ssp))
    parameters = []
    for component in ssd.system.elements:
        for binding in component.parameterBindings:
            for parameter_set in binding.parameterValues:
                for p in parameter_set.parameters:
                    value = p.value
                    if p.type == "Boolean":
                        value = 1.0 if value.strip().lower() in ("true", "1") else 0.0
                    parameters.append(Parameter(name=f"{component.name}.{p.name}", type=p.type,
                                                value=value))
    return ParameterSet(name=NAME, parameters=parameters)


def _empty_rows(steps):
    return np.zeros(steps, dtype=DTYPE)


def simulate_ssp_fmpy(ssp, stop_time=None, step=None):
    """Run the SSP with fmpy.ssp.simulation.simulate_ssp (its own Jacobi loop,
    every FMU stepped with the inputs of the previous communication point).

    Returns rows t_1 = H .. t_n (master.results columns): fmpy labels each
    row with the time *before* the step whose results it holds, so its times
    are shifted by H here, and its loop (which adds H to a float time until
    it reaches stop_time) is given stop_time = (n - 1/2) H to take exactly n
    steps. fmpy starts every connector at 0, so the first step's inputs are
    0: compare with run_cosim(..., start="fmpy-ssp")."""
    from fmpy.ssp.simulation import simulate_ssp
    ssp_stop, ssp_step = read_experiment(ssp)
    stop_time = ssp_stop if stop_time is None else float(stop_time)
    step = ssp_step if step is None else float(step)
    steps = int(round(stop_time / step))
    result = simulate_ssp(str(ssp), start_time=0.0, stop_time=(steps - 0.5) * step,
                          step_size=step, parameter_set=fmpy_parameter_set(ssp))
    rows = _empty_rows(len(result))
    rows["time"] = step * np.arange(1, len(result) + 1)
    for name in COLUMNS[1:]:
        rows[name] = result[f"{COLUMN_SOURCE[name]}.{name}"]
    return rows


# -- OSP libcosim -------------------------------------------------------------------------
def _libcosim():
    try:
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimObserver import CosimObserver
        from libcosimpy.CosimSlave import CosimLocalSlave
        from libcosimpy._internal import get_last_error_message
    except ImportError as exc:
        raise VrcosimError(f"libcosimpy is not installed ({exc}): pip install libcosimpy") from None
    return CosimExecution, CosimObserver, CosimLocalSlave, get_last_error_message


def _nanoseconds(step):
    ns = int(round(step * 1e9))
    if ns < 1 or abs(ns * 1e-9 - step) > 1e-12 * step:
        raise ParameterError(f"parameter step={step!r} s: libcosim counts time in whole "
                             "nanoseconds")
    return ns


def _set_initial(execution, index, variables, values):
    for name, value in values.items():
        v = variables[name]
        ok = {"Real": lambda: execution.real_initial_value(index, v.valueReference, float(value)),
              "Integer": lambda: execution.integer_initial_value(index, v.valueReference,
                                                                 int(value)),
              "Boolean": lambda: execution.boolean_initial_value(index, v.valueReference,
                                                                 bool(value))}[v.type]()
        if not ok:
            raise SimulationError(f"libcosim refused the initial value {name}={value!r}")


def run_libcosim(ssp=None, config=None, step=None, duration=None, fmu_dir=None,
                 log_level="WARNING"):
    """Run the coupled FMUs under OSP libcosim (libcosimpy), its fixed-step
    algorithm: every FMU stepped with the inputs transferred after the
    previous step (a Jacobi scheme), after N = 2 propagation rounds in
    initialization mode.

    From the SSP archive ``ssp`` (step and duration from its
    DefaultExperiment unless given) or, without it, from ``config`` with
    explicit connections (CONNECTIONS) and every value of fmu_values(config)
    set as an initial value. Returns rows t_1 = H .. t_n. libcosim prints
    its log (FMU messages included) on the console from ``log_level`` up.
    """
    CosimExecution, CosimObserver, CosimLocalSlave, last_error = _libcosim()
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    log_output_level(CosimLogLevel[log_level])
    if ssp is not None:
        ssp_stop, ssp_step = read_experiment(ssp)
        step = ssp_step if step is None else float(step)
        duration = ssp_stop if duration is None else float(duration)
        try:
            execution = CosimExecution.from_ssp_file(str(ssp), _nanoseconds(step))
        except AssertionError:
            raise SimulationError(f"libcosim cannot load {ssp}: {last_error()}") from None
        fmus = None
    else:
        config, step = _config_and_step(config, step)
        duration = config.simulation.duration if duration is None else float(duration)
        execution = CosimExecution.from_step_size(_nanoseconds(step))
        fmus = _fmus(fmu_dir)
        slaves = [CosimLocalSlave(fmu_path=str(fmus[name][0]), instance_name=name)
                  for name in COMPONENTS]
        for slave in slaves:
            if execution.add_local_slave(slave) < 0:
                raise SimulationError(f"libcosim cannot add a slave: {last_error()}")
    index = {name: execution.slave_index_from_instance_name(name) for name in COMPONENTS}
    refs = {name: {v.name.decode(): v.reference for v in execution.slave_variables(i)}
            for name, i in index.items()}
    if fmus is not None:
        values = fmu_values(config)
        for name in COMPONENTS:
            _set_initial(execution, index[name], _variables(fmus[name][1]), values[name])
        for c in CONNECTIONS:
            # returns libcosimc's status (0: success), unlike the other calls
            if execution.connect_real_variables(index[c.source], refs[c.source][c.output],
                                                index[c.target], refs[c.target][c.input]) != 0:
                raise SimulationError(f"libcosim cannot connect {c}: {last_error()}")
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    steps = int(round(duration / step))
    rows = _empty_rows(steps)
    wanted = {name: [refs[name][c] for c in OBSERVED[name]] for name in COMPONENTS}
    for n in range(steps):
        if not execution.step(1):
            exc = SimulationError(f"libcosim failed at t = {n * step:.6g} s: {last_error()}",
                                  n * step)
            exc.rows = rows[:n]
            raise exc
        rows[n]["time"] = (n + 1) * step
        for name in COMPONENTS:
            for column, value in zip(OBSERVED[name],
                                     observer.last_real_values(index[name], wanted[name])):
                rows[n][column] = value
    return rows


# -- container FMU --------------------------------------------------------------------------
#: FMI 2 type -> container runtime type (fmpy 0.3.32 writes FMI 2 connection
#: types as "Real"/"Integer", which its runtime does not know)
_RUNTIME_TYPE = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}


def export_container(out=DEFAULT_CONTAINER, config=None, step=None, fmu_dir=None):
    """Pack both FMUs into the FMU ``out`` with fmpy.container_fmu: its
    runtime steps them at the fixed step ``step`` (default
    config.simulation.dt) with the outputs of the previous communication
    point (Jacobi) and transfers the connections once more when leaving
    initialization mode.

    The container exposes the recorded columns (master.results.COLUMNS) as
    outputs; every FMU parameter and input start value of fmu_values(config)
    is a start value in its configuration (resources/container.json), so it
    runs the configured system (re-export to change a parameter: the
    pre-roll and the consistent start depend on them). Works around fmpy
    0.3.32 (docs/TOOLCHAINS.md): connection types rewritten for the runtime,
    ModelStructure filled in, parallelDoStep off. Returns the path.
    """
    from fmpy.container_fmu.cli import create_container_fmu
    from fmpy.container_fmu.config import Component, Configuration, Connection
    from fmpy.model_description import (CoSimulation, DefaultExperiment, ModelDescription,
                                        ModelVariable, Unknown)
    from fmpy.validation import validate_fmu

    config, step = _config_and_step(config, step)
    fmus = _fmus(fmu_dir)
    values = fmu_values(config)
    components = {name: Component(name=name, filename=fmus[name][0], modelDescription=fmus[name][1])
                  for name in COMPONENTS}
    inner = {name: _variables(fmus[name][1]) for name in COMPONENTS}

    time = ModelVariable(type="Real", variability="continuous", causality="independent",
                         name="time", description="simulation time")
    outputs, mappings, units = [], {}, {}
    for column in COLUMNS[1:]:
        source = COLUMN_SOURCE[column]
        var = inner[source][column]
        output = ModelVariable(type="Real", variability="continuous", causality="output",
                               name=column, description=f"{source}: {var.description}",
                               unit=var.unit)
        outputs.append(output)
        mappings[output] = [(components[source], var)]
        units[var.unit] = next(u for u in fmus[source][1].unitDefinitions if u.name == var.unit)
    md = ModelDescription(
        fmiVersion="2.0", modelName=NAME, instantiationToken=f"{{{uuid.uuid4()}}}",
        description="Vehicle.fmu and Pavement.fmu coupled (Jacobi, fixed step), "
                    "vehicle-road-cosim",
        generationTool="vehicle-road-cosim master/toolchains.py with fmpy.container_fmu",
        coSimulation=CoSimulation(modelIdentifier="container_fmu", fixedInternalStepSize=step,
                                  canHandleVariableCommunicationStepSize=True),
        defaultExperiment=DefaultExperiment(startTime="0",
                                            stopTime=repr(float(config.simulation.duration)),
                                            stepSize=repr(step)),
        unitDefinitions=[units[u] for u in sorted(units)],
        modelVariables=[time, *outputs])
    md.outputs = [Unknown(variable=v, dependencies=[]) for v in outputs]
    md.initialUnknowns = [Unknown(variable=v) for v in outputs]
    connections = [Connection(components[c.source], [inner[c.source][c.output]],
                              components[c.target], [inner[c.target][c.input]])
                   for c in CONNECTIONS]
    configuration = Configuration(parallelDoStep=False, modelDescription=md,
                                  components=list(components.values()),
                                  connections=connections, variableMappings=mappings)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="vrcosim-container-") as tmp:
        unzipdir = Path(tmp) / "unzipped"
        unzipdir.mkdir()
        create_container_fmu(configuration, unzipdir, Path(tmp) / "container.fmu")
        json_path = unzipdir / "resources" / "container.json"
        data = json.loads(json_path.read_text(encoding="utf-8"))
        for c in data["connections"]:
            c["variableType"] = _RUNTIME_TYPE.get(c["variableType"], c["variableType"])
        order = list(COMPONENTS)
        for name in COMPONENTS:
            for vname, value in values[name].items():
                var = inner[name][vname]
                data["variables"].append({
                    "variableType": _RUNTIME_TYPE[var.type],
                    "mappings": [[order.index(name), var.valueReference]],
                    "start": [_literal(value, var.type)]})
        json_path.write_text(json.dumps(data, indent=1), encoding="utf-8")
        tmp_out = out.with_name(out.name + ".tmp")
        with zipfile.ZipFile(tmp_out, "w", zipfile.ZIP_DEFLATED) as zf:
            for f in sorted(unzipdir.rglob("*")):
                if f.is_file():
                    zf.write(f, f.relative_to(unzipdir).as_posix())
    problems = validate_fmu(str(tmp_out))
    if problems:
        tmp_out.unlink()
        raise VrcosimError(f"{out} is not a valid FMU: " + "; ".join(problems))
    tmp_out.replace(out)
    return out


def simulate_container(path, stop_time=None):
    """Run the container FMU with fmpy.simulate_fmu, sampled at every
    communication step (its DefaultExperiment stepSize); rows from t = 0."""
    from fmpy import read_model_description, simulate_fmu
    md = read_model_description(str(path))
    stop_time = float(md.defaultExperiment.stopTime) if stop_time is None else float(stop_time)
    result = simulate_fmu(str(path), stop_time=stop_time, output=list(COLUMNS[1:]),
                          output_interval=float(md.defaultExperiment.stepSize))
    rows = _empty_rows(len(result))
    for name in COLUMNS:
        rows[name] = result[name]
    return rows


# -- comparison --------------------------------------------------------------------------
#: columns measured on a shared scale: the roll angle is round-off on a road
#: and a vehicle symmetric about the centre line, so it is judged against the
#: body's angular motion as a whole
SHARED_SCALE = {"theta": ("theta", "phi"), "phi": ("theta", "phi")}


def max_relative_difference(rows, reference, floor=1e-12):
    """Largest |rows - reference| over the common times, per column, relative
    to the column's largest |reference| (the largest over SHARED_SCALE for
    the angles; floored): {column: value}."""
    common, i, j = np.intersect1d(np.round(rows["time"], 9), np.round(reference["time"], 9),
                                  return_indices=True)
    if common.size == 0:
        raise ValueError("no common times")
    out = {}
    for name in COLUMNS[1:]:
        a, b = rows[name][i], reference[name][j]
        scale = max(max(np.abs(reference[n][j]).max() for n in SHARED_SCALE.get(name, (name,))),
                    floor)
        out[name] = float(np.abs(a - b).max() / scale)
    return out


# -- command line ---------------------------------------------------------------------------
def _add_export_args(p, default_out):
    p.add_argument("--out", default=str(default_out), metavar="FILE",
                   help=f"where to write it (default {default_out})")
    p.add_argument("--config", metavar="FILE.toml", help="TOML overriding the paper's parameters")
    p.add_argument("--set", dest="overrides", metavar="NAME=VALUE", action="append", default=[],
                   help="override one parameter (repeatable)")
    p.add_argument("--duration", type=float, metavar="S",
                   help="stop time of the default experiment (s)")
    p.add_argument("--step", type=float, metavar="H",
                   help="communication step (s); default: the reference dt")
    p.add_argument("--fmu-dir", metavar="DIR", help="where the FMUs are (built if missing)")


def _export_config(args):
    from .config import load_config, parse_overrides
    overrides = parse_overrides(args.overrides)
    if args.duration is not None:
        overrides["duration"] = args.duration
    # the measurement window plays no part in an export (nothing is measured):
    # a short --duration must not clash with the paper's run_in
    overrides.setdefault("run_in", 0.0)
    return load_config(args.config, overrides)


def cmd_export_ssp(args):
    path = export_ssp(args.out, _export_config(args), args.step, fmu_dir=args.fmu_dir)
    print(path)
    return 0


def cmd_export_container(args):
    path = export_container(args.out, _export_config(args), args.step, fmu_dir=args.fmu_dir)
    print(path)
    return 0


def register_commands(subparsers):
    """Add ``export-ssp`` and ``export-container`` to the CLI's subparsers;
    returns {command: handler(args) -> exit status}."""
    p = subparsers.add_parser("export-ssp", help="write an SSP archive of the coupled FMUs "
                                                 "(fmpy, OSP libcosim)")
    _add_export_args(p, DEFAULT_SSP)
    p = subparsers.add_parser("export-container", help="pack the coupled FMUs into one FMU "
                                                       "(fmpy.container_fmu)")
    _add_export_args(p, DEFAULT_CONTAINER)
    return {"export-ssp": cmd_export_ssp, "export-container": cmd_export_container}
