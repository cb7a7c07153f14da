"""The same FMUs in other FMI tool chains (docs/TOOLCHAINS.md): the SSP
archive under fmpy's SSP simulation, under OSP libcosim and under the ecos
command line, libcosim with explicit connections, and the container FMU
under fmpy's command line, each against our master's Jacobi scheme at the
same communication step; OMSimulator's annotation in the SSD."""
import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.ssp.ssd import read_ssd
from fmpy.validation import validate_fmu

from master.config import load_config
from master.cosim import run_cosim
from master.coupling import CONNECTIONS
from master.export import toolchains
from master.results import COLUMNS, read_csv
from vrcommon.errors import SimulationError, VrcosimError
from limits import HANG_TIMEOUT_S
from system_packages import install_debian_package, skip_loudly

pytestmark = pytest.mark.fmu

# dt pinned: the expected times and row counts below are worked out for it
SHORT = ["NM=40", "NN=8", "preroll=0.5", "duration=0.2", "run_in=0", "dt=2e-4"]
#: agreement required with our Jacobi master (relative to each column's
#: largest value; the roll on the pitch scale, see toolchains.SHARED_SCALE)
RTOL = 1e-9


@pytest.fixture(scope="module")
def config():
    return load_config(overrides=SHORT)


@pytest.fixture(scope="module")
def jacobi(config, fmu_dir):
    """Our master's Jacobi scheme, zero-order hold, started by its start-up loop."""
    rows, _ = run_cosim(config, "jacobi", None, 0, fmu_dir=fmu_dir)
    return rows


@pytest.fixture(scope="module")
def ssp(config, fmu_dir, tmp_path_factory):
    return toolchains.export_ssp(tmp_path_factory.mktemp("ssp") / "Coupled.ssp", config,
                                 fmu_dir=fmu_dir)


def assert_agrees(rows, reference, rtol=RTOL):
    diff = toolchains.max_relative_difference(rows, reference)
    worst = max(diff, key=diff.get)
    assert diff[worst] <= rtol, (worst, diff[worst])
    return diff[worst]


# -- our own start -----------------------------------------------------------------------
def test_fmus_started_from_the_exported_inputs_need_no_start_up_loop(config, fmu_dir, jacobi):
    """The FMUs' own start agrees: with the inputs' start values of the
    export and no exchange in initialization mode, the run is the loop's,
    bit for bit."""
    rows, _ = run_cosim(config, "jacobi", None, 0, fmu_dir=fmu_dir, start="generic")
    for name in COLUMNS:
        np.testing.assert_array_equal(rows[name], jacobi[name], err_msg=name)


# -- SSP -------------------------------------------------------------------------------------
def test_ssp_archive_holds_both_fmus_the_connections_and_every_parameter(ssp, config, fmus):
    with zipfile.ZipFile(ssp) as zf:
        assert set(zf.namelist()) == {"SystemStructure.ssd", "resources/Vehicle.fmu",
                                      "resources/Pavement.fmu", "resources/Vehicle.ssv",
                                      "resources/Pavement.ssv"}
        assert zf.read("resources/Vehicle.fmu") == fmus["vehicle"].read_bytes()
    ssd = read_ssd(str(ssp), validate=True)             # SSP 1.0 schemas
    components = {c.name: c for c in ssd.system.elements}
    assert {(c.startElement, c.startConnector, c.endElement, c.endConnector)
            for c in ssd.system.connections} == {(c.source, c.output, c.target, c.input)
                                                 for c in CONNECTIONS}
    values = toolchains.fmu_values(config)
    for name, path in fmus.items():
        md = read_model_description(str(path))
        params = {p.name: p for p in components[name].parameterBindings[0].parameterValues[0]
                  .parameters}
        # a measured road's two parameters only with road = 2 (file); else
        # the FMU's defaults stand (master.cosim.run.fmu_parameters)
        unused = () if config.pavement.road == 2 else ("road_file", "road_file_max_spacing")
        expected = {v.name: v.type for v in md.modelVariables
                    if v.causality in ("parameter", "input") and v.name not in unused}
        assert {n: p.type for n, p in params.items()} == expected
        assert set(values[name]) == set(expected)
        for pname, p in params.items():
            if p.type == "Real":
                assert float(p.value) == values[name][pname]        # exact round trip
    assert toolchains.read_experiment(ssp) == (0.2, config.simulation.dt)
    # one name for both parameter sets: ecos applies a set by its name
    assert {c.parameterBindings[0].parameterValues[0].name
            for c in components.values()} == {toolchains.PARAMETER_SET}


def omsimulator_master(ssp):
    """The SSD's raw text and the System's first annotation, the only one
    OMSimulator reads there."""
    with zipfile.ZipFile(ssp) as zf:
        raw = zf.read("SystemStructure.ssd")
    first = ET.fromstring(raw).find("ssd:System/ssd:Annotations/ssc:Annotation", toolchains.NS)
    return raw, first


def test_ssd_carries_omsimulators_fixed_step_master_with_the_step(ssp, config):
    """Checked against OMSimulator's source only: OMSimulator is not run here
    (docs/TOOLCHAINS.md, section 8)."""
    raw, first = omsimulator_master(ssp)
    assert first.get("type") == "org.openmodelica"
    master = first.find("oms:Annotations/oms:SimulationInformation/oms:FixedStepMaster",
                        toolchains.NS)
    assert master.get("description") == "oms-ma"
    assert float(master.get("stepSize")) == config.simulation.dt
    # OMSimulator (pugixml) matches the qualified names as written, prefixes included
    assert b'<ssc:Annotation type="org.openmodelica">' in raw
    assert b"<oms:Annotations>" in raw and b"<oms:FixedStepMaster " in raw


def test_fmpy_parameter_set_works_around_fmpys_boolean_parsing(ssp):
    params = {p.name: p for p in toolchains.fmpy_parameter_set(ssp).parameters}
    assert params["vehicle.start_at_rest"].value == 0.0           # "false" in the SSV
    assert params["pavement.viscoelastic"].value == 1.0
    assert params["pavement.NM"].value == "40" and params["vehicle.zc1"].type == "Real"


def test_fmpy_ssp_simulation_is_our_jacobi_started_as_fmpy_starts(ssp, config, fmu_dir, jacobi):
    """fmpy 0.3.32's SSP loop starts every connector at 0, so its first step
    gets 0 inputs; our master started the same way (start="fmpy-ssp") gives
    the same rows. From the consistent start the first steps differ."""
    rows = toolchains.simulate_ssp_fmpy(ssp)
    steps = round(config.simulation.duration / config.simulation.dt)
    assert len(rows) == steps and rows["time"][0] == config.simulation.dt
    assert rows["time"][-1] == pytest.approx(0.2)
    same_start, _ = run_cosim(config, "jacobi", None, 0, fmu_dir=fmu_dir, start="fmpy-ssp")
    assert_agrees(rows, same_start)
    diff = toolchains.max_relative_difference(rows, jacobi)
    assert max(diff.values()) > 1e-3


def test_libcosim_runs_the_ssp_as_our_jacobi(ssp, jacobi):
    assert_agrees(toolchains.run_libcosim(ssp), jacobi)


def test_libcosim_with_explicit_connections_is_our_jacobi(config, fmu_dir, jacobi):
    rows = toolchains.run_libcosim(config=config, fmu_dir=fmu_dir)
    assert len(rows) == round(config.simulation.duration / config.simulation.dt)
    assert rows["time"][-1] == pytest.approx(0.2)
    assert_agrees(rows, jacobi)


def test_a_larger_communication_step_agrees_as_well(config, fmu_dir, tmp_path):
    H = 4 * config.simulation.dt
    path = toolchains.export_ssp(tmp_path / "H4.ssp", config, H, fmu_dir=fmu_dir)
    _, first = omsimulator_master(path)
    assert float(first.find("oms:Annotations/oms:SimulationInformation/oms:FixedStepMaster",
                            toolchains.NS).get("stepSize")) == H
    reference, _ = run_cosim(config, "jacobi", H, 0, fmu_dir=fmu_dir)
    rows = toolchains.run_libcosim(path)
    assert len(rows) == 250
    assert_agrees(rows, reference)
    fmpy_start, _ = run_cosim(config, "jacobi", H, 0, fmu_dir=fmu_dir, start="fmpy-ssp")
    assert_agrees(toolchains.simulate_ssp_fmpy(path), fmpy_start)


def test_libcosim_failure_names_the_time_and_keeps_the_rows(config, fmu_dir):
    with pytest.raises(SimulationError, match=r"libcosim failed at t = 0\.1584 s") as info:
        toolchains.run_libcosim(config=config.replace(v=2000.0), fmu_dir=fmu_dir)
    assert len(info.value.rows) == 792 and info.value.rows["time"][-1] == pytest.approx(0.1584)


# -- the ecos command line (ecospy) ---------------------------------------------------------
#: ecos writes a Real with std::to_string, six decimals: what it recorded is
#: within half a unit of the sixth decimal of the value it had
ECOS_CSV_ATOL = 0.5e-6
#: on top of that the schemes may differ by what libcosim and the container
#: reach (3.5e-13 of the column's largest value), with a margin
ECOS_RTOL = 1e-12
#: ecos's whole environment: no LD_PRELOAD, no virtualenv on PATH (the FMUs
#: start the Python they were built with themselves); run_ecos adds TMPDIR
ECOS_ENV = {"PATH": "/usr/bin:/bin"}


def _skip_loudly(reason):
    skip_loudly("ecos tests", reason)


@pytest.fixture(scope="module")
def ecos():
    """ecospy's ecos binary, made executable (its wheel installs it without
    the execute bit), with TBB (Debian's libtbb12) installed when missing."""
    path = toolchains.ecos_executable()
    if not os.access(path, os.X_OK):
        try:
            path.chmod(path.stat().st_mode | 0o111)
        except OSError as exc:
            _skip_loudly(f"cannot make {path} executable: {exc}")
    try:
        toolchains.ecos_version(path)
    except VrcosimError as exc:
        if "libtbb12" not in str(exc):
            raise
        if not install_debian_package("libtbb12"):
            _skip_loudly(f"{exc}, and apt-get install libtbb12 is not possible here "
                         "(it needs root and apt-get)")
        toolchains.ecos_version(path)
    return path


@pytest.fixture(scope="module")
def ecos_run(ecos, ssp, tmp_path_factory):
    """The SSP under ``ecos simulate`` in a clean environment: (rows, CSV)."""
    out = tmp_path_factory.mktemp("ecos")
    rows = toolchains.run_ecos(ssp, env=ECOS_ENV, executable=ecos, timeout=HANG_TIMEOUT_S,
                               csv_dir=out)
    return rows, out / f"{Path(ssp).stem}.csv"


def test_ecos_command_line_runs_the_ssp_as_our_jacobi(ecos_run, config, jacobi):
    """Exit status 0 (run_ecos raises otherwise), every step recorded, and the
    tire force and the body's acceleration our Jacobi's to the CSV's six
    decimals."""
    rows, _ = ecos_run
    steps = round(config.simulation.duration / config.simulation.dt)
    assert len(rows) == steps + 1 == len(jacobi)
    np.testing.assert_allclose(rows["time"], jacobi["time"], rtol=0, atol=1e-12)
    for name in ("ab", "Ft1"):
        scale = np.abs(jacobi[name]).max()
        assert scale > 1e3 * ECOS_CSV_ATOL              # a comparison, not round-off
        np.testing.assert_allclose(rows[name], jacobi[name], rtol=0,
                                   atol=ECOS_CSV_ATOL + ECOS_RTOL * scale, err_msg=name)


def test_ecos_applies_the_parameter_set_to_both_components(ecos_run, ssp, fmus, config):
    """Every parameter of both FMUs, as ecos read it back after
    initialization, is the SSP's value (the plate's size included)."""
    _, csv_path = ecos_run
    columns = toolchains.read_ecos_columns(csv_path)
    assert columns["pavement.NM"][0] == config.pavement.NM
    assert columns["pavement.NN"][0] == config.pavement.NN
    values = {p.name: float(p.value) for p in toolchains.fmpy_parameter_set(ssp).parameters}
    checked = 0
    for name, path in fmus.items():
        for v in read_model_description(str(path)).modelVariables:
            # a measured road's parameters are bound only with road = 2 (file)
            if v.causality == "parameter" and v.name not in ("road_file",
                                                             "road_file_max_spacing"):
                key = f"{name}.{v.name}"
                assert np.isclose(columns[key][0], values[key], rtol=1e-15,
                                  atol=ECOS_CSV_ATOL), (key, columns[key][0], values[key])
                checked += 1
    assert checked > 40


def test_run_ecos_says_in_one_line_why_ecos_cannot_start(ssp, tmp_path):
    not_executable = tmp_path / "ecos"
    not_executable.write_text("")
    no_tbb = tmp_path / "no_tbb"                  # what the dynamic loader says
    no_tbb.write_text("#!/bin/sh\necho \"$0: error while loading shared libraries: "
                      "libtbb.so.12: cannot open shared object file: No such file or "
                      "directory\" >&2\nexit 127\n")
    no_tbb.chmod(0o755)
    for executable, expected in [(not_executable, r"chmod \+x"),
                                 (no_tbb, "apt-get install libtbb12"),
                                 (tmp_path / "missing", "pip install ecospy")]:
        with pytest.raises(VrcosimError, match=expected) as info:
            toolchains.run_ecos(ssp, executable=executable)
        assert "\n" not in str(info.value)
        assert not isinstance(info.value, SimulationError)


# -- container FMU -----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def container(config, fmu_dir, tmp_path_factory):
    return toolchains.export_container(tmp_path_factory.mktemp("container") / "Coupled.fmu",
                                       config, fmu_dir=fmu_dir)


def fmpy_cli(*args, cwd):
    return subprocess.run([str(Path(sys.executable).with_name("fmpy")), *args], cwd=cwd,
                          capture_output=True, text=True, timeout=HANG_TIMEOUT_S)


def test_container_fmu_validates(container, tmp_path):
    assert validate_fmu(str(container)) == []
    proc = fmpy_cli("validate", str(container), cwd=tmp_path)
    assert proc.returncode == 0 and "No problems found" in proc.stdout
    md = read_model_description(str(container))
    assert [u.variable.name for u in md.outputs] == list(COLUMNS[1:])
    with zipfile.ZipFile(container) as zf:
        data = json.loads(zf.read("resources/container.json"))
    assert data["parallelDoStep"] is False
    assert {c["variableType"] for c in data["connections"]} == {"Float64"}


def test_fmpy_command_line_runs_the_container_as_our_jacobi(container, jacobi, tmp_path):
    out = tmp_path / "out.csv"
    proc = fmpy_cli("simulate", str(container), "--stop-time", "0.2", "--output-file", str(out),
                    cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    rows = read_csv(out)
    assert rows["time"][0] == 0 and rows["time"][-1] == pytest.approx(0.2)
    assert len(rows) == 1001                       # every communication step recorded
    assert_agrees(rows, jacobi)
    assert_agrees(toolchains.simulate_container(container), jacobi)     # the same in-process


# -- command line -------------------------------------------------------------------------
def vrcosim(*args, cwd):
    return subprocess.run([sys.executable, "-m", "master.cli", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=HANG_TIMEOUT_S)


def test_register_commands_returns_both_handlers():
    """The CLI (master/cli.py) has a handler for both export commands."""
    from master import cli
    parser = cli.build_parser()
    assert {"export-ssp", "export-container"} <= set(cli.COMMANDS)
    assert cli.COMMANDS["export-ssp"] is cli.cmd_export_ssp
    assert cli.COMMANDS["export-container"] is cli.cmd_export_container
    args = parser.parse_args(["export-ssp", "--set", "NM=4", "--step", "1e-3"])
    assert args.command == "export-ssp"
    assert args.out == str(toolchains.DEFAULT_SSP) and args.overrides == ["NM=4"]
    assert args.step == 1e-3


@pytest.mark.parametrize("command, name", [("export-ssp", "system.ssp"),
                                           ("export-container", "system.fmu")])
def test_export_commands(tmp_path, fmu_dir, command, name):
    out = tmp_path / name
    proc = vrcosim(command, "--out", str(out), "--set", "NM=20", "--set", "NN=4",
                   "--set", "preroll=0", "--duration", "0.1", "--step", "4e-4",
                   "--fmu-dir", str(fmu_dir), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == str(out) and out.exists()
    if command == "export-ssp":
        assert toolchains.read_experiment(out) == (0.1, 4e-4)
    else:
        assert read_model_description(str(out)).defaultExperiment.stepSize == "0.0004"


@pytest.mark.parametrize("args, culprit", [(["--set", "nu1=0.5"], "nu1"),
                                           (["--step", "0"], "step"),
                                           (["--config", "missing.toml"], "missing.toml")])
def test_export_commands_refuse_bad_input_in_one_line(tmp_path, args, culprit):
    proc = vrcosim("export-ssp", "--out", str(tmp_path / "x.ssp"), *args, cwd=tmp_path)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vrcosim: error: ") and culprit in lines[0]
    assert not (tmp_path / "x.ssp").exists()


def test_ecos_runs_a_convoy_as_our_jacobi(ecos, tmp_path_factory):
    """A convoy's SSP (two Vehicle.fmu instances, an eight-port Pavement.fmu)
    under ecos: its CSV's columns are each vehicle's and each tire port's
    (read by the convoy's column sources, not the single vehicle's), and
    they are our Jacobi's to the CSV's six decimals."""
    from master.config import VEHICLE_LIST, config_from_values
    from master.export.build import build_fmus
    fmu_dir = tmp_path_factory.mktemp("convoy-fmus")
    build_fmus(fmu_dir, tires=8)
    values = load_config(overrides=SHORT).flat()
    values[VEHICLE_LIST] = [dict(x0=280.0), dict(x0=260.0)]
    config = config_from_values(values)
    ssp = toolchains.export_ssp(tmp_path_factory.mktemp("ssp") / "Convoy.ssp", config,
                                fmu_dir=fmu_dir)
    rows = toolchains.run_ecos(ssp, env=ECOS_ENV, executable=ecos, timeout=HANG_TIMEOUT_S)
    ours, _ = run_cosim(config, "jacobi", None, 0, fmu_dir=fmu_dir)
    assert rows.dtype.names == ours.dtype.names and len(rows) == len(ours)
    for name in ("ab_1", "ab_2", "Ft1", "Ft5", "w8"):
        scale = np.abs(ours[name]).max()
        np.testing.assert_allclose(rows[name], ours[name], rtol=0,
                                   atol=ECOS_CSV_ATOL + ECOS_RTOL * scale, err_msg=name)
    assert np.abs(ours["Ft1"] - ours["Ft5"]).max() > 1e3 * ECOS_CSV_ATOL   # two vehicles
