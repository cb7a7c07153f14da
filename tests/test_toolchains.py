"""The same FMUs in other FMI tool chains (docs/TOOLCHAINS.md): the SSP
archive under fmpy's SSP simulation and under OSP libcosim, libcosim with
explicit connections, and the container FMU under fmpy's command line, each
against our master's Jacobi scheme at the same communication step."""
import json
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.ssp.ssd import read_ssd
from fmpy.validation import validate_fmu

from master import toolchains
from master.config import load_config
from master.coupling import CONNECTIONS
from master.cosim import run_cosim
from master.results import COLUMNS, read_csv
from vrcommon.errors import SimulationError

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
        expected = {v.name: v.type for v in md.modelVariables
                    if v.causality in ("parameter", "input")}
        assert {n: p.type for n, p in params.items()} == expected
        assert set(values[name]) == set(expected)
        for pname, p in params.items():
            if p.type == "Real":
                assert float(p.value) == values[name][pname]        # exact round trip
    assert toolchains.read_experiment(ssp) == (0.2, config.simulation.dt)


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


# -- container FMU -----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def container(config, fmu_dir, tmp_path_factory):
    return toolchains.export_container(tmp_path_factory.mktemp("container") / "Coupled.fmu",
                                       config, fmu_dir=fmu_dir)


def fmpy_cli(*args, cwd):
    return subprocess.run([str(Path(sys.executable).with_name("fmpy")), *args], cwd=cwd,
                          capture_output=True, text=True, timeout=120)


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
#: ``vrcosim`` with the two commands registered as master/cli.py will
#: (a no-op once it does)
CLI = textwrap.dedent("""
    import argparse, sys
    from master import cli, toolchains
    build = cli.build_parser

    def build_parser():
        parser = build()
        if "export-ssp" not in cli.COMMANDS:
            sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
            cli.COMMANDS.update(toolchains.register_commands(sub))
        return parser

    cli.build_parser = build_parser
    sys.exit(cli.main(sys.argv[1:]))
""")


def vrcosim(*args, cwd):
    return subprocess.run([sys.executable, "-c", CLI, *args], capture_output=True, text=True,
                          cwd=cwd, timeout=120)


def test_register_commands_returns_both_handlers():
    import argparse
    parser = argparse.ArgumentParser()
    handlers = toolchains.register_commands(parser.add_subparsers(dest="command"))
    assert set(handlers) == {"export-ssp", "export-container"}
    args = parser.parse_args(["export-ssp", "--set", "NM=4", "--step", "1e-3"])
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
