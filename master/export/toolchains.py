"""Vehicle.fmu and Pavement.fmu in other FMI tool chains (docs/TOOLCHAINS.md).

* :func:`export_ssp` writes an SSP 1.0 archive: ``SystemStructure.ssd`` with
  both components, their connections (master.coupling.CONNECTIONS) and a
  parameter binding each, ``resources/Vehicle.fmu``, ``resources/Pavement.fmu``
  and the parameter set as ``resources/Vehicle.ssv``, ``resources/Pavement.ssv``
  (libcosim binds a parameter set to a component only and ignores SSP's
  ``prefix``, so each component gets its own file; both files name the one
  set PARAMETER_SET, which is how ecos joins them). The SSD carries the
  fixed-step master and the step for OSP libcosim (DefaultExperiment) and
  for OMSimulator (the System's ``org.openmodelica`` annotation).
* :func:`export_container` packs both FMUs into one FMU with fmpy's
  container_fmu (the coupled system as a single FMU any importer runs).
* :func:`simulate_ssp_fmpy`, :func:`run_libcosim`, :func:`run_ecos` (the
  ``ecos`` command line of the PyPI package ecospy) run them and return rows
  with the columns of master.results, to compare with master.cosim.run_cosim.
* ``vrcosim export-ssp`` and ``vrcosim export-container`` (master/cli.py)
  call :func:`export_ssp` and :func:`export_container`.

The parameter set is everything master.cosim.run.fmu_parameters gives
(physical parameters, internal step, the vehicle's pre-rolled start state)
plus the **start values of the inputs** that the start-up loop of
master.cosim.run.initialize would end with (master.cosim.run.start_inputs).
With those the FMUs start consistently under any master, including one that
exchanges nothing in initialization mode.
"""
import csv
import importlib.util
import json
import os
import re
import shutil
import signal
import subprocess
import tempfile
import uuid
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np

from vrcommon.errors import ParameterError, SimulationError, VrcosimError
from ..coupling import CONNECTIONS, convoy_connections, vehicle_slaves
from ..cosim.observers import COLUMN_SOURCE, column_sources
from ..results import COLUMNS, DTYPE, result_columns, result_dtype

NAME = "Coupled"
COMPONENTS = {"vehicle": "Vehicle", "pavement": "Pavement"}     # instance -> FMU stem
DEFAULT_SSP = Path("build") / f"{NAME}.ssp"
DEFAULT_CONTAINER = Path("build") / f"{NAME}.fmu"
#: the name of the parameter set in every SSV: ecos joins the SSVs of all
#: components that carry the same name into one set and applies only the set
#: named on its command line (--parameterSet), so one name for both files
PARAMETER_SET = NAME
#: recorded columns (master.results.COLUMNS) by the component that outputs them
OBSERVED = {src: [c for c in COLUMNS[1:] if COLUMN_SOURCE[c] == src] for src in COMPONENTS}


def components(vehicles=1):
    """{instance: FMU stem} of a system of ``vehicles`` Vehicle.fmu instances
    (master.coupling.vehicle_slaves) and one Pavement.fmu (COMPONENTS for one)."""
    if vehicles == 1:
        return COMPONENTS
    return dict({name: "Vehicle" for name in vehicle_slaves(vehicles)}, pavement="Pavement")


def observed(vehicles=1):
    """{instance: [output, ...]} that the recorded columns come from
    (master.cosim.observers.column_sources; OBSERVED for one vehicle)."""
    if vehicles == 1:
        return OBSERVED
    out = {name: [] for name in components(vehicles)}
    for source, output in column_sources(vehicles):
        out[source].append(output)
    return out


def parameter_file(instance):
    """The SSV of a component in the archive's resources: Vehicle.ssv,
    Pavement.ssv; Vehicle1.ssv, Vehicle2.ssv, ... for a convoy."""
    return f"{instance[0].upper()}{instance[1:]}.ssv"


def ssp_vehicles(ssp):
    """The vehicles of the system in the SSP archive ``ssp`` (its components
    other than the pavement)."""
    with zipfile.ZipFile(ssp) as zf:
        root = ET.fromstring(zf.read("SystemStructure.ssd"))
    return sum(1 for c in root.iterfind("ssd:System/ssd:Elements/ssd:Component", NS)
               if c.get("name") != "pavement")

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
    # the URI that OMSimulator declares for its prefix (it matches the
    # prefix "oms:" itself, not the URI)
    "oms": "https://raw.githubusercontent.com/OpenModelica/OMSimulator/master/schema/oms.xsd",
}
for _prefix, _uri in NS.items():
    ET.register_namespace(_prefix, _uri)


def _q(tag):
    prefix, name = tag.split(":")
    return f"{{{NS[prefix]}}}{name}"


# -- what the exports carry ---------------------------------------------------------
def one_vehicle(config, what):
    """Refuse a convoy for ``what``, which couples one Vehicle.fmu: a
    ParameterError naming it (the SSP export and fmpy's SSP run carry a
    convoy)."""
    if len(config.vehicles) > 1:
        raise ParameterError(f"{what} is for one vehicle, the configuration has "
                             f"{len(config.vehicles)}: export a convoy with export-ssp")


def _config_and_step(config, step):
    from ..config import load_config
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
    (master.cosim.run.convoy_parameters) and the start values of the inputs
    (master.cosim.run.start_inputs); a convoy: one entry per vehicle
    instance (master.coupling.vehicle_slaves)."""
    from ..cosim.run import convoy_parameters, start_inputs
    vehicles, pavement = convoy_parameters(config)
    try:
        inputs = start_inputs(config, vehicles)
    except MemoryError as exc:
        raise ParameterError(f"parameters NM={config.pavement.NM}, NN={config.pavement.NN}: "
                             f"the plate does not fit in memory ({exc})") from None
    out = {name: {**values, **inputs[name]}
           for name, values in zip(vehicle_slaves(len(vehicles)), vehicles)}
    out["pavement"] = {**pavement, **inputs["pavement"]}
    return out


def _literal(value, kind):
    if kind == "Boolean":
        return "true" if value else "false"
    if kind == "Integer":
        return str(int(value))
    if kind == "String":
        return str(value)
    return repr(float(value))          # shortest text that reads back to the same double


def _fmus(fmu_dir, vehicles=1):
    """{instance: (path, model description)} of the FMUs of ``vehicles``
    vehicles (a convoy's instances share Vehicle.fmu)."""
    from fmpy import read_model_description
    from .build import ensure_fmus
    paths = dict(zip(("Vehicle", "Pavement"), ensure_fmus(fmu_dir, tires=4 * vehicles)))
    described = {stem: (Path(path), read_model_description(str(path)))
                 for stem, path in paths.items()}
    return {name: described[stem] for name, stem in components(vehicles).items()}


def _variables(md):
    return {v.name: v for v in md.modelVariables}


# -- SSP ---------------------------------------------------------------------------------
def _ssv(values, variables):
    root = ET.Element(_q("ssv:ParameterSet"), version="1.0", name=PARAMETER_SET)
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
    vehicles = len(config.vehicles)
    links = convoy_connections(vehicles)
    recorded = observed(vehicles)
    connected = {(c.source, c.output) for c in links}
    units = {}
    for name, stem in components(vehicles).items():
        path, md = fmus[name]
        unit_defs = {u.name: u for u in md.unitDefinitions}
        comp = ET.SubElement(elements, _q("ssd:Component"), name=name, source=f"resources/{stem}.fmu",
                             type="application/x-fmu-sharedlibrary")
        connectors = ET.SubElement(comp, _q("ssd:Connectors"))
        for v in md.modelVariables:
            # every input and parameter; the outputs that are connected or recorded
            wanted = (v.causality in ("input", "parameter") or v.causality == "output" and (
                (name, v.name) in connected or v.name in recorded[name]))
            if not wanted:
                continue
            conn = ET.SubElement(connectors, _q("ssd:Connector"), name=v.name, kind=v.causality)
            typed = ET.SubElement(conn, _q(f"ssc:{v.type}"))
            unit = unit_defs.get(v.unit) if v.type == "Real" else None
            if unit is not None and unit.baseUnit is not None:
                typed.set("unit", unit.name)
                units[unit.name] = unit.baseUnit
        bindings = ET.SubElement(comp, _q("ssd:ParameterBindings"))
        ET.SubElement(bindings, _q("ssd:ParameterBinding"),
                      source=f"resources/{parameter_file(name)}")
    connections = ET.SubElement(system, _q("ssd:Connections"))
    for c in links:
        ET.SubElement(connections, _q("ssd:Connection"), startElement=c.source,
                      startConnector=c.output, endElement=c.target, endConnector=c.input)
    _omsimulator_master(ET.SubElement(system, _q("ssd:Annotations")), step)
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


#: OMSimulator's fixed-step master for a system of co-simulation FMUs
#: (OMSimulatorLib SystemWC: solver "oms-ma") and its default tolerance,
#: which it passes to fmi2SetupExperiment
OMS_FIXED_STEP_MASTER = "oms-ma"
OMS_RELATIVE_TOLERANCE = 1e-4


def _omsimulator_master(annotations, step):
    """OMSimulator's annotation of a System: without it, its SSP import finds
    no system type and aborts ("[NewSystem] internal error"). It reads only
    the first ssc:Annotation of the System's Annotations and matches the
    qualified names ("oms:FixedStepMaster") literally: this one comes first,
    written as OMSimulator writes it."""
    oms = ET.SubElement(annotations, _q("ssc:Annotation"), type="org.openmodelica")
    information = ET.SubElement(ET.SubElement(oms, _q("oms:Annotations")),
                                _q("oms:SimulationInformation"))
    ET.SubElement(information, _q("oms:FixedStepMaster"), description=OMS_FIXED_STEP_MASTER,
                  stepSize=repr(step), relativeTolerance=repr(OMS_RELATIVE_TOLERANCE))


def _xml_bytes(root):
    ET.indent(root)
    # the namespaces on the root element only: libcosim reads every attribute
    # of an element below it as a child node
    return ET.tostring(root, encoding="utf-8", xml_declaration=True)


def export_ssp(out=DEFAULT_SSP, config=None, step=None, fmu_dir=None):
    """Write the SSP archive ``out`` for ``config`` (default: the paper's) with
    communication step ``step`` (default config.simulation.dt; stored in the
    OSP annotation of the DefaultExperiment, whose stopTime is the configured
    duration, and in OMSimulator's annotation of the System). Returns the
    path."""
    from fmpy.ssp.ssd import read_ssd
    config, step = _config_and_step(config, step)
    fmus = _fmus(fmu_dir, len(config.vehicles))
    values = fmu_values(config)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("SystemStructure.ssd", _xml_bytes(_ssd(fmus, config, step)))
        written = set()
        for name, stem in components(len(config.vehicles)).items():
            path, md = fmus[name]
            if stem not in written:          # a convoy's vehicles share one Vehicle.fmu
                zf.write(path, f"resources/{stem}.fmu")
                written.add(stem)
            zf.writestr(f"resources/{parameter_file(name)}",
                        _xml_bytes(_ssv(values[name], _variables(md))))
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
    vehicles = ssp_vehicles(ssp)
    rows = np.zeros(len(result), dtype=result_dtype(vehicles))
    rows["time"] = step * np.arange(1, len(result) + 1)
    for column, (source, output) in zip(result_columns(vehicles)[1:], column_sources(vehicles)):
        rows[column] = result[f"{source}.{output}"]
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
                                                                 bool(value)),
              "String": lambda: execution.string_initial_value(index, v.valueReference,
                                                               str(value))}[v.type]()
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
    if ssp is not None and ssp_vehicles(ssp) > 1:
        raise ParameterError(f"{ssp} holds a convoy: libcosim's run here couples one vehicle")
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
        one_vehicle(config, "libcosim from a configuration")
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


# -- Ecos (the ecos command line of ecospy) --------------------------------------------------
#: a shared library that ecos links and the Debian package that has it
_ECOS_LIBRARY_PACKAGES = {"libtbb.so.12": "libtbb12"}
#: how ecos names a column of its CSV: ``instance::variable[TYPE]``
_ECOS_COLUMN = re.compile(r"(?P<instance>.+?)::(?P<variable>.+)\[(?P<type>REAL|INT|BOOL|STR)\]$")


def ecos_executable():
    """Path of the ``ecos`` command line inside the installed PyPI package
    ecospy. Found without importing ecospy: the import loads ecos's library,
    which fails without TBB, and the binary is all that is used here. The
    wheel installs it without the execute bit (chmod +x it once)."""
    spec = importlib.util.find_spec("ecospy")
    if spec is None or not spec.submodule_search_locations:
        raise VrcosimError("ecos is not installed: pip install ecospy (its wheel ships the "
                           "ecos command line)")
    name = "ecos.exe" if os.name == "nt" else "ecos"
    path = Path(next(iter(spec.submodule_search_locations))) / "binaries" / name
    if not path.is_file():
        raise VrcosimError(f"ecos is not installed: ecospy has no {path}")
    return path


def _run_ecos_binary(executable, args, **kwargs):
    """Run ecos; a binary that cannot start is a VrcosimError in one line."""
    try:
        proc = subprocess.run([str(executable), *args], capture_output=True, text=True, **kwargs)
    except FileNotFoundError:
        raise VrcosimError(f"ecos is not installed: no {executable}: pip install ecospy") from None
    except PermissionError:
        raise VrcosimError(f"{executable} is not executable (ecospy's wheel installs it without "
                           f"the execute bit): chmod +x {executable}") from None
    # the dynamic loader's own message, exit status 127
    missing = re.search(r"error while loading shared libraries: ([^:]+):", proc.stderr)
    if proc.returncode == 127 and missing:
        library = missing.group(1).strip()
        package = _ECOS_LIBRARY_PACKAGES.get(library)
        remedy = f" (Debian's package {package}: apt-get install {package})" if package else ""
        raise VrcosimError(f"ecos cannot start: the shared library {library} is missing{remedy}")
    return proc


def ecos_version(executable=None):
    """``ecos --version`` ("v0.7.2"): whether ecos is installed and starts."""
    executable = ecos_executable() if executable is None else Path(executable)
    proc = _run_ecos_binary(executable, ["--version"], timeout=60)
    if proc.returncode != 0:
        raise VrcosimError(f"{executable} --version failed with status {proc.returncode}: "
                           f"{_last_line(proc)}")
    return proc.stdout.strip()


def ecos_arguments(ssp, step, steps):
    """The arguments of ``ecos`` that run ``steps`` communication steps of
    ``step`` s on the SSP with its parameter set.

    ecos's command line takes neither the step nor the stop time from the
    SSD, applies a parameter set only when it is named (--parameterSet), and
    steps while time + step <= stopTime, its time a float sum of the steps:
    at stopTime = n H that sum overshoots and it takes n - 1 steps, so the
    stop time is given half a step beyond the last. Its log goes to stdout;
    from warnings up only."""
    return ["simulate", "--path", str(Path(ssp).resolve()), "--stepSize", repr(step),
            "--stopTime", repr((steps + 0.5) * step), "--parameterSet", PARAMETER_SET,
            "--logLevel", "warn"]


def read_ecos_columns(path):
    """ecos's CSV as {"iterations": ..., "time": ..., "component.variable":
    float array} (String variables left out). ecos writes a Real with
    std::to_string, i.e. with six decimals, a Boolean as 0/1 and the time
    with six significant digits; a line cut short by a crash is dropped."""
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.reader(f, skipinitialspace=True)
        header = next(reader, [])
        lines = [line for line in reader if len(line) == len(header)]
    columns = {}
    for i, label in enumerate(header):
        match = _ECOS_COLUMN.match(label)
        if label in ("iterations", "time"):
            columns[label] = np.array([line[i] for line in lines], dtype=float)
        elif match and match["type"] != "STR":
            columns[f"{match['instance']}.{match['variable']}"] = np.array(
                [line[i] for line in lines], dtype=float)
    return columns


def read_ecos_csv(path, step, vehicles=1):
    """Rows (master.results columns of ``vehicles`` vehicles) from ecos's
    CSV: one per iteration from the one written after initialization
    (t = 0), the time iteration * step (ecos prints it with six significant
    digits only)."""
    columns = read_ecos_columns(path)
    rows = np.zeros(len(columns.get("iterations", ())), dtype=result_dtype(vehicles))
    if len(rows):
        rows["time"] = columns["iterations"] * step
        for column, (source, output) in zip(result_columns(vehicles)[1:],
                                            column_sources(vehicles)):
            rows[column] = columns[f"{source}.{output}"]
    return rows


def _last_line(proc):
    lines = (proc.stderr.strip() or proc.stdout.strip()).splitlines()
    return lines[-1] if lines else "no message"


def _exit_status(returncode):
    if returncode < 0:
        try:
            return f"was killed by {signal.Signals(-returncode).name}"
        except ValueError:
            return f"was killed by signal {-returncode}"
    return f"exited with status {returncode}"


def run_ecos(ssp, stop_time=None, step=None, env=None, executable=None, timeout=None,
             csv_dir=None):
    """Run the SSP archive under the ecos command line (the C++ host of the
    PyPI package ecospy, ``ecos simulate``; ecos_arguments) in a temporary
    working directory, and read the CSV it writes there (``<SSP stem>.csv``).

    ecos's fixed-step algorithm is a Jacobi scheme with zero-order hold that
    starts as libcosim does (N = 2 rounds of transfers in initialization
    mode); the SSP's parameter set (PARAMETER_SET) is applied to both
    components after entering initialization mode. Step and stop time from
    the SSD's DefaultExperiment unless given. ``env``: the environment of
    the process (default: this one's); TMPDIR is pointed into the working
    directory in any case, because ecos leaves the SSP it unzips there.
    ``csv_dir``: where to keep ecos's CSV (every variable of both FMUs);
    by default it goes with the working directory.

    Returns rows t_0 = 0 .. t_n (the CSV's first line is written after
    initialization), Reals to six decimals. A binary that cannot start
    raises VrcosimError; a run that ends with another status or short of
    t_n raises SimulationError with ``.rows`` holding the CSV's rows.
    """
    executable = ecos_executable() if executable is None else Path(executable)
    ssp = Path(ssp)
    ssp_stop, ssp_step = read_experiment(ssp)
    stop_time = ssp_stop if stop_time is None else float(stop_time)
    step = ssp_step if step is None else float(step)
    steps = int(round(stop_time / step))
    with tempfile.TemporaryDirectory(prefix="vrcosim-ecos-") as tmp:
        environment = {**(os.environ if env is None else env), "TMPDIR": tmp}
        proc = _run_ecos_binary(executable, ecos_arguments(ssp, step, steps), cwd=tmp,
                                env=environment, timeout=timeout)
        csv_path = Path(tmp) / f"{ssp.stem}.csv"
        rows = (read_ecos_csv(csv_path, step, ssp_vehicles(ssp)) if csv_path.exists()
                else np.zeros(0, dtype=result_dtype(ssp_vehicles(ssp))))
        if csv_dir is not None and csv_path.exists():
            shutil.copy(csv_path, Path(csv_dir) / csv_path.name)
    if proc.returncode != 0 or len(rows) != steps + 1:
        done = max(len(rows) - 1, 0)
        exc = SimulationError(f"ecos {_exit_status(proc.returncode)} after {done} of {steps} "
                              f"steps: {_last_line(proc)}", done * step)
        exc.rows = rows
        raise exc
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
    one_vehicle(config, "export-container")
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
        generationTool="vehicle-road-cosim master/export/toolchains.py with fmpy.container_fmu",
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
    for name in reference.dtype.names[1:]:
        a, b = rows[name][i], reference[name][j]
        # a convoy's vehicle k: theta_k and phi_k share theirs
        stem, _, index = name.partition("_")
        shared = [n + (f"_{index}" if index else "") for n in SHARED_SCALE.get(stem, (stem,))]
        scale = max(max(np.abs(reference[n][j]).max() for n in shared), floor)
        out[name] = float(np.abs(a - b).max() / scale)
    return out
