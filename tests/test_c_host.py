"""The FMUs in a C host of the project's own (tests/native/fmi_host.c): the
FMU's binary is dlopened by a C program with nothing of Python in its
process or its environment (``env -i PATH=/usr/bin:/bin``), as OMSimulator,
Ecos or libcosim load it. The loader (fmu_src/native/fmu_loader.c) must
find the recorded Python by itself, and the process must exit cleanly.

Reference values come from the same FMU run through fmpy in this Python
process (the Python host path), which must agree to the last bit: both run
the same Python code on the same inputs."""
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest
from fmpy import read_model_description

from limits import HANG_TIMEOUT_S
from system_packages import install_debian_package, skip_loudly
from master.export.build import PYTHON_OVERRIDE

pytestmark = pytest.mark.fmu

CLEAN_ENV = {"PATH": "/usr/bin:/bin"}
STEPS = 100
STEP = 1.25e-4
#: a small plate: the C host proves loading and exit, not convergence
SMALL_PLATE = {"NM": 12, "NN": 4}
OBSERVED = {"vehicle": ("Ft1", "ab", "xt1"), "pavement": ("zc1", "w1", "vzc1")}
FORCES = {"Ft1": 2.0e4, "Ft2": 3.0e4, "Ft3": 2.0e4, "Ft4": 3.0e4}


@pytest.fixture(scope="module")
def fmi_host(tmp_path_factory):
    """The C host, compiled with the system's cc."""
    compiler = shutil.which("cc") or shutil.which("gcc")
    assert compiler, "the C host test needs a C compiler (cc), which vrcosim build needs too"
    out = tmp_path_factory.mktemp("c_host") / "fmi_host"
    source = os.path.join(os.path.dirname(__file__), "native", "fmi_host.c")
    subprocess.run([compiler, "-O1", "-Wall", "-o", str(out), source, "-ldl"], check=True)
    return out


def host_arguments(fmu, name):
    """fmi_host's settings and outputs for ``name`` (value references from
    the model description)."""
    refs = {v.name: v.valueReference for v in read_model_description(str(fmu)).modelVariables}
    args = []
    if name == "pavement":
        args += [f"i:{refs[k]}={v}" for k, v in SMALL_PLATE.items()]
    return args + [f"o:{refs[k]}" for k in OBSERVED[name]]


def run_host(fmi_host, unzipped, model, args, env=None):
    return subprocess.run([str(fmi_host), str(unzipped), model, str(STEPS), repr(STEP), *args],
                          env=env or CLEAN_ENV, capture_output=True, text=True,
                          timeout=HANG_TIMEOUT_S)


def fmpy_rows(fmu, name):
    """The same run through fmpy in this process: (t, observed...) per step."""
    from fmpy import simulate_fmu
    start = dict(SMALL_PLATE) if name == "pavement" else {}
    result = simulate_fmu(str(fmu), start_time=0.0, stop_time=STEPS * STEP, step_size=STEP,
                          output_interval=STEP, start_values=start,
                          output=list(OBSERVED[name]), fmi_call_logger=None)
    return np.array([[row[k] for k in OBSERVED[name]] for row in result])


@pytest.mark.parametrize("name,model", [("vehicle", "Vehicle"), ("pavement", "Pavement")])
def test_fmu_runs_in_a_c_host_with_nothing_preloaded(fmi_host, fmus, unzipped, name, model):
    args = host_arguments(fmus[name], name)
    outputs = []
    for run in range(5):
        done = run_host(fmi_host, unzipped[name], model, args)
        # a crash at exit (a signal, status < 0) after the rows were written fails here
        assert done.returncode == 0, (f"run {run + 1} of 5: exit status {done.returncode}\n"
                                      + done.stderr[-2000:])
        rows = np.array([[float(x) for x in line.split(",")]
                         for line in done.stdout.splitlines()])
        assert rows.shape == (STEPS, 1 + len(OBSERVED[name]))
        assert np.all(np.isfinite(rows))
        outputs.append(rows)
    for rows in outputs[1:]:
        assert np.array_equal(rows, outputs[0])
    assert np.allclose(outputs[0][:, 0], STEP * np.arange(1, STEPS + 1), rtol=0, atol=1e-15)
    # fmpy's rows start at t = 0; the C host prints after each step
    expected = fmpy_rows(fmus[name], name)[1:STEPS + 1]
    assert np.array_equal(outputs[0][:, 1:], expected)


def test_pavement_in_a_c_host_is_loaded_with_forces_that_deflect_it(fmi_host, fmus, unzipped):
    """Not a trivially zero run: forces set through the C API deflect the plate."""
    refs = {v.name: v.valueReference for v in
            read_model_description(str(fmus["pavement"])).modelVariables}
    args = host_arguments(fmus["pavement"], "pavement") + \
        [f"r:{refs[k]}={v}" for k, v in FORCES.items()]
    done = run_host(fmi_host, unzipped["pavement"], "Pavement", args)
    assert done.returncode == 0, done.stderr[-2000:]
    w1 = np.array([float(line.split(",")[2]) for line in done.stdout.splitlines()])
    assert w1[-1] > 0.0         # down positive, under a downward force


def failed_start(fmi_host, unzipped, python):
    env = dict(CLEAN_ENV, **{PYTHON_OVERRIDE: str(python)})
    return run_host(fmi_host, unzipped["vehicle"], "Vehicle", [], env=env)


def test_a_python_without_numpy_is_named_and_instantiate_fails(fmi_host, unzipped, tmp_path):
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(tmp_path / "bare")],
                   check=True)
    done = failed_start(fmi_host, unzipped, tmp_path / "bare" / "bin" / "python")
    assert done.returncode == 4                    # fmi2Instantiate returned NULL
    assert "cannot import numpy" in done.stderr and "status 3" in done.stderr
    assert "basic_string" not in done.stderr


def test_a_missing_python_is_named(fmi_host, unzipped, tmp_path):
    done = failed_start(fmi_host, unzipped, tmp_path / "no" / "python")
    assert done.returncode == 4
    assert str(tmp_path / "no" / "python") in done.stderr and "cannot be run" in done.stderr


def test_a_python_of_another_version_is_refused(fmi_host, unzipped, tmp_path):
    """A stand-in interpreter that answers the loader's query as Python 3.99."""
    fake = tmp_path / "python3.99"
    fake.write_text("#!/bin/sh\necho 3.99\necho /nonexistent/libpython3.99.so\necho 3.99.0\n")
    fake.chmod(0o755)
    done = failed_start(fmi_host, unzipped, fake)
    assert done.returncode == 4
    built = "%d.%d" % sys.version_info[:2]
    assert f"built for Python {built}" in done.stderr and "3.99.0" in done.stderr


REFCOUNT_PROBE = r"""
import gc, sys
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave
folder, model, module = sys.argv[1:]
guid = read_model_description(folder + "/modelDescription.xml").guid
for _ in range(3):
    fmu = FMU2Slave(guid=guid, unzipDirectory=folder, modelIdentifier=model, instanceName="i")
    fmu.instantiate()
    namespace = sys.modules[module].__dict__
    gc.collect()
    held = sum(sum(1 for x in gc.get_referents(r) if x is namespace)
               for r in gc.get_referrers(namespace))
    print(sys.getrefcount(namespace) - 1, held)
    del namespace
    fmu.freeInstance()
"""


@pytest.mark.parametrize("name, model", [("vehicle", "Vehicle"), ("pavement", "Pavement")])
def test_slave_module_keeps_a_reference_count_equal_to_its_holders(name, model, unzipped):
    """pythonfmu 0.7.0's findClass() Py_DECREFs the slave module's __dict__,
    which it only borrowed: each instantiation left the count one lower than
    the number of references to it (measured: 29 against 30, 42 against 44,
    55 against 58 for three instantiations). The loader gives the reference
    back. Reference value: the references gc finds from the dict's
    referrers (equal to the count for any normally imported module)."""
    probe = subprocess.run([sys.executable, "-c", REFCOUNT_PROBE, unzipped[name], model,
                            f"{name}_slave"], capture_output=True, text=True,
                           timeout=HANG_TIMEOUT_S)
    assert probe.returncode == 0, probe.stderr
    counts = [tuple(map(int, line.split())) for line in probe.stdout.split("\n") if line]
    assert len(counts) == 3
    for count, held in counts:
        assert count == held


# -- memory errors at exit, seen by valgrind ------------------------------------------------------
@pytest.fixture(scope="module")
def valgrind():
    path = shutil.which("valgrind")
    if path is None and install_debian_package("valgrind"):
        path = shutil.which("valgrind")
    if path is None:
        skip_loudly("the valgrind test", "valgrind is not installed, and apt-get install "
                                         "valgrind is not possible here (it needs root)")
    return path


#: how valgrind's memory-error records begin
MEMORY_ERRORS = ("Invalid", "Conditional jump", "Use of uninitialised", "Mismatched free")


def memory_errors_in_fmu_code(log):
    """valgrind's memory-error records whose stack passes through the FMU's
    binaries (binaries/linux64: the loader <model>.so and pythonfmu's
    <model>.pythonfmu.so). Records of the interpreter alone (pymalloc reads
    past its arenas on purpose) and of the dynamic loader (its strncmp)
    are not the FMU's."""
    records, current = [], []
    for line in log.splitlines():
        body = line.split("== ", 1)[1] if line.startswith("==") and "== " in line else ""
        if body.strip():
            current.append(body)
        elif current:
            records.append("\n".join(current))
            current = []
    return [record for record in records
            if record.startswith(MEMORY_ERRORS) and "/binaries/linux64/" in record]


def test_no_memory_error_in_the_fmu_at_exit_under_valgrind(valgrind, fmi_host, fmus, unzipped,
                                                           tmp_path):
    """Deterministic check of the exit-time defect of pythonfmu 0.7.0
    (docs/PERFORMANCE.md, "pythonfmu 0.7.0 at exit"): without the loader's
    release of the PyState pointer, valgrind reports in every run, C host
    or Python host, "Invalid read of size 4 at finalizePythonInterpreter
    <- _dl_fini <- exit; 8 bytes inside a block of size 128 free'd". The
    abort it causes is a matter of heap layout (tests/test_exit.py counts
    it); this finds the write itself. Checked against a build without the
    release: one record, that one. The defect is in pythonfmu's binary,
    the same in both FMUs; the pavement is the FMU whose runs aborted, and
    one FMU is enough. The fused kernel and the static tail are off: the
    write is pythonfmu's, at exit, whatever the model does (the numba kernels
    only change the heap layout, hence the odds of the abort), and compiling
    the kernels under valgrind took most of the 2.5 minutes the test took
    with them."""
    name, model = "pavement", "Pavement"
    log = tmp_path / "valgrind.log"
    refs = {v.name: v.valueReference
            for v in read_model_description(str(fmus[name])).modelVariables}
    args = host_arguments(fmus[name], name) + [f"b:{refs['static_tail']}=0",
                                               f"b:{refs['fast_kernel']}=0"]
    done = subprocess.run([valgrind, "--num-callers=30", f"--log-file={log}", str(fmi_host),
                           str(unzipped[name]), model, "5", repr(STEP), *args],
                          env=CLEAN_ENV, capture_output=True, text=True, timeout=HANG_TIMEOUT_S)
    assert done.returncode == 0, done.stderr[-2000:]
    text = log.read_text()
    assert "ERROR SUMMARY" in text                      # valgrind ran to the end
    assert memory_errors_in_fmu_code(text) == []
