"""Build Vehicle.fmu and Pavement.fmu with pythonfmu.

Each FMU carries, in its resources folder, the slave script, the shared
adapter (fmu_src/common.py), vrcommon and its own model package, so it runs
without this repository. The modelDescription extras pythonfmu 0.7.0 does not
write (units and UnitDefinitions, output dependencies, InitialUnknowns) come
from the slaves' to_xml (fmu_src/common.py); every build is checked with
fmpy's validator.

The FMU's linux64 binary is the project's loader (fmu_src/native/fmu_loader.c,
compiled here with the system's C compiler against this Python's headers);
pythonfmu's binary goes beside it as <model>.pythonfmu.so. The loader starts
the Python recorded in resources/vrcosim-python.cfg (this interpreter, which
is what "the environment the FMU was built with" means) unless
VRCOSIM_FMU_PYTHON names another, so the FMU loads in a C/C++ host with
nothing preloaded (docs/TOOLCHAINS.md, section "C and C++ hosts").
"""
import fcntl
import functools
import logging
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import time
import xml.etree.ElementTree as ElementTree
import zipfile
from pathlib import Path

# pythonfmu from the installed package, before any FMU of this process can
# import the copy of it that travels in the FMU's resources (_installed_builder)
import pythonfmu.builder  # noqa: F401

from vrcommon.errors import ConfigError, VrcosimError

log = logging.getLogger(__name__)

#: the checkout (or site-packages): master/export/build.py is three levels down
ROOT = Path(__file__).resolve().parents[2]


def _default_dir():
    """The FMU folder when none is given: the checkout's build/fmus, found from
    this file rather than from the working directory, so every run from one
    checkout shares (and, under ensure_fmus's lock, builds once) one pair of
    FMUs wherever it is started. An installed copy (no pyproject.toml beside
    the packages) must not write into site-packages: it uses the user's cache."""
    if (ROOT / "pyproject.toml").is_file():
        return ROOT / "build" / "fmus"
    cache = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(cache) / "vrcosim" / "fmus"


DEFAULT_DIR = _default_dir()
#: in the FMU folder; held (flock) around ensure_fmus's check-and-build
LOCK_FILE = ".vrcosim-build.lock"
#: FMU name -> (slave script in fmu_src, model package)
FMUS = {"Vehicle": ("vehicle_slave.py", "vehicle_fmu"),
        "Pavement": ("pavement_slave.py", "pavement_fmu")}
#: the part of fmu_src an FMU needs besides its script
ADAPTER_FILES = ("__init__.py", "common.py", "state_codec.py")
_IGNORE = shutil.ignore_patterns("__pycache__", "*.pyc")
NATIVE = ROOT / "fmu_src" / "native"
LOADER_SOURCE = NATIVE / "fmu_loader.c"
#: run by the build and, for VRCOSIM_FMU_PYTHON, by the loader
QUERY_SCRIPT = NATIVE / "python_query.py"
ENVIRONMENT_FILE = "vrcosim-python.cfg"
#: what an FMU's Python must import (pythonfmu's own Python files travel in
#: the FMU's resources; numba is optional: the pavement falls back to numpy)
REQUIRED_MODULES = ("numpy", "scipy")
#: environment variable naming the Python executable an FMU runs instead
PYTHON_OVERRIDE = "VRCOSIM_FMU_PYTHON"


#: Pavement.fmu's tire ports unless a configuration asks for more (one vehicle)
DEFAULT_TIRES = 4
#: the line of fmu_src/pavement_slave.py that fixes its tire ports
TIRE_COUNT_LINE = f"TIRE_COUNT = {DEFAULT_TIRES}\n"


def stage_tire_count(script, tires):
    """Write ``tires`` into the staged copy of pavement_slave.py (its
    TIRE_COUNT line): the ports of the FMU built from it."""
    text = script.read_text()
    if text.count(TIRE_COUNT_LINE) != 1:
        raise VrcosimError(f"{script.name} has no line {TIRE_COUNT_LINE.strip()!r} to set the "
                           "tire count in")
    script.write_text(text.replace(TIRE_COUNT_LINE, f"TIRE_COUNT = {int(tires)}\n"))


def tire_ports(path):
    """The tire ports of the Pavement.fmu at ``path``: its inputs Ft1, Ft2, ..."""
    from fmpy import read_model_description
    names = {v.name for v in read_model_description(str(path)).modelVariables
             if v.causality == "input"}
    count = 0
    while f"Ft{count + 1}" in names:
        count += 1
    return count


def fmu_folder(tires=DEFAULT_TIRES):
    """Where the FMUs of a run with ``tires`` tires live when no folder is
    given: DEFAULT_DIR for one vehicle, DEFAULT_DIR/tires<N> for a convoy's
    4 N (its own Pavement.fmu, so that runs of one vehicle and of a convoy do
    not rebuild each other's)."""
    return DEFAULT_DIR if tires == DEFAULT_TIRES else DEFAULT_DIR / f"tires{tires}"


def _stage(stage, script, package, tires=DEFAULT_TIRES):
    """Copy what one FMU carries into ``stage``; returns (script, project dirs).
    ``tires``: Pavement.fmu's tire ports (:func:`stage_tire_count`)."""
    (stage / "script").mkdir()
    lib = stage / "lib"
    (lib / "fmu_src").mkdir(parents=True)
    for name in ADAPTER_FILES:
        shutil.copy2(ROOT / "fmu_src" / name, lib / "fmu_src" / name)
    for name in ("vrcommon", package):
        shutil.copytree(ROOT / name, lib / name, ignore=_IGNORE)
    staged = stage / "script" / script
    if tires != DEFAULT_TIRES:
        # a module name of its own (pavement_slave_tires8): the FMU's Python
        # imports the script by its name, and a process that has loaded one
        # Pavement.fmu would otherwise give the next, of other ports, that
        # one's class from sys.modules
        staged = staged.with_name(f"{staged.stem}_tires{tires}.py")
    shutil.copy2(ROOT / "fmu_src" / script, staged)
    if tires != DEFAULT_TIRES:
        stage_tire_count(staged, tires)
    return staged, [lib / "fmu_src", lib / "vrcommon", lib / package]


def python_environment(executable=None):
    """(major.minor, shared libpython or "", full version) of ``executable``
    (default: this interpreter), as the FMU's loader asks it."""
    executable = executable or sys.executable
    try:
        out = subprocess.run([executable, "-I", str(QUERY_SCRIPT)], capture_output=True,
                             text=True, check=True, timeout=60).stdout.splitlines()
        version, libpython, full = (out + ["", "", ""])[:3]
    except (OSError, subprocess.SubprocessError) as exc:
        raise VrcosimError(f"cannot ask the Python {executable} for its version: {exc}") from None
    return version, libpython, full


def environment_record(executable=None):
    """The text of resources/vrcosim-python.cfg: the Python the FMU runs in."""
    executable = executable or sys.executable
    version, libpython, full = python_environment(executable)
    if not libpython:
        raise VrcosimError(f"the Python {executable} ({full}) has no shared libpython, so an "
                           "FMU built with it cannot run in a C/C++ host; build with a Python "
                           "configured with --enable-shared")
    return (f"# The Python this FMU runs in, recorded by vrcosim build ({full}).\n"
            f"# {PYTHON_OVERRIDE}=/path/to/python overrides the executable; it must be\n"
            f"# Python {version} and import: {' '.join(REQUIRED_MODULES)}.\n"
            f"executable={executable}\nversion={version}\n"
            f"requires={' '.join(REQUIRED_MODULES)}\n")


def compile_loader(out):
    """Compile fmu_src/native/fmu_loader.c into the shared library ``out``."""
    compiler = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not compiler:
        raise VrcosimError("vrcosim build needs a C compiler (cc) for the FMU's loader; "
                           "install gcc")
    include = sysconfig.get_paths()["include"]
    if not (Path(include) / "Python.h").exists():
        raise VrcosimError(f"vrcosim build needs the Python headers ({include}/Python.h is "
                           "missing; install python3-dev or the interpreter's dev files)")
    command = [compiler, "-shared", "-fPIC", "-O2", "-fvisibility=hidden", "-Wall",
               f"-I{include}", "-o", str(out), str(LOADER_SOURCE), "-ldl", "-lpthread",
               # never unmapped: the interpreter holds the refusal channel
               "-Wl,-z,nodelete"]
    result = subprocess.run(command, capture_output=True, text=True)
    if result.returncode != 0:
        raise VrcosimError(f"compiling the FMU's loader failed: {' '.join(command)}\n"
                           + result.stderr.strip())
    return Path(out)


@functools.lru_cache(maxsize=4)
def _native_parts(loader_source_mtime_ns, executable):
    """(environment record, compiled loader bytes), the same for every FMU
    of a build: made once per process for a given loader source (its mtime
    is the cache key) and interpreter."""
    with tempfile.TemporaryDirectory(prefix="vrcosim_loader_") as tmp:
        loader = compile_loader(Path(tmp) / "loader.so")
        return environment_record(executable), loader.read_bytes()


def _install_loader(fmu, name, loader, record, resources=()):
    """Rewrite the FMU archive ``fmu``: pythonfmu's linux64 binary moves to
    <name>.pythonfmu.so, the loader (the compiled library's bytes) takes its
    place, the environment record and the query script go into resources,
    and so does each (file, name in resources) of ``resources``."""
    binary = f"binaries/linux64/{name}.so"
    rewritten = fmu.with_name(fmu.name + ".loader")
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(rewritten, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == binary:
                item.filename = binary.replace(".so", PYTHONFMU_BINARY)
            item.compress_type = zipfile.ZIP_DEFLATED   # pythonfmu stores them uncompressed
            dst.writestr(item, data)        # its entry as it was: permissions, date
        info = zipfile.ZipInfo(binary, date_time=time.localtime()[:6])
        info.compress_type = zipfile.ZIP_DEFLATED
        info.external_attr = 0o100755 << 16     # a regular file, rwxr-xr-x, as cc leaves it
        dst.writestr(info, loader)
        dst.writestr(f"resources/{ENVIRONMENT_FILE}", record)
        dst.write(QUERY_SCRIPT, f"resources/{QUERY_SCRIPT.name}")
        for path, inside in resources:
            dst.write(path, f"resources/{inside}")
    rewritten.replace(fmu)


def build_fmu(name, out_dir=DEFAULT_DIR, resources=(), tires=DEFAULT_TIRES):
    """Build one FMU (``name`` in FMUS) into out_dir; returns its path.
    ``resources``: (file, name inside the FMU's resources folder) pairs it
    carries besides its code; ``tires``: Pavement.fmu's tire ports (4 per
    vehicle).

    The archive is made in a private temporary file and renamed into place,
    so a reader never sees a half-written FMU."""
    from fmpy.validation import validate_fmu
    FmuBuilder = _installed_builder()

    script, package = FMUS[name]
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    dest = out_dir / f"{name}.fmu"
    record, loader = _native_parts(LOADER_SOURCE.stat().st_mtime_ns, sys.executable)
    saved_path = list(sys.path)
    with tempfile.TemporaryDirectory(prefix=f"vrcosim_{name}_") as tmp:
        tmp = Path(tmp)
        stage = tmp / "stage"
        stage.mkdir()
        script_file, project = _stage(stage, script, package,
                                      tires if name == "Pavement" else DEFAULT_TIRES)
        try:
            built = Path(FmuBuilder.build_FMU(script_file, dest=tmp / f"{name}.fmu",
                                              project_files=project,
                                              canGetAndSetFMUstate=True,
                                              canSerializeFMUstate=True))
        finally:
            # the builder puts the staging folder on sys.path and imports the
            # script from it; an FMU loaded later in this process must import
            # its own copy from its resources folder
            sys.path[:] = saved_path
            sys.modules.pop(script_file.stem, None)
        _install_loader(built, name, loader, record, resources)
        problems = validate_fmu(str(built))
        if problems:
            raise VrcosimError(f"{dest} is not a valid FMU: " + "; ".join(problems))
        # a unique name in out_dir, then an atomic rename over the old FMU
        fd, partial = tempfile.mkstemp(prefix=f".{name}.", suffix=".fmu.partial", dir=out_dir)
        os.close(fd)
        try:
            shutil.copyfile(built, partial)
            # mkstemp makes the file private (0600); an FMU is read by whoever
            # runs it, so it gets the mode a plain new file would have
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(partial, 0o666 & ~umask)
            os.replace(partial, dest)
        except BaseException:
            Path(partial).unlink(missing_ok=True)
            raise
    return dest


def road_resources(pavement):
    """What Pavement.fmu carries for PavementParams ``pavement``: its
    measured profile (road = 2) as resources/roads/<file name>, where the
    FMU finds a relative road_file (fmu_src/pavement_slave.py); else nothing."""
    from pavement_fmu.road import FILE
    if pavement is None or pavement.road != FILE:
        return ()
    path = Path(pavement.road_file)
    return ((path, f"roads/{path.name}"),)


def build_fmus(out_dir=DEFAULT_DIR, pavement=None, tires=DEFAULT_TIRES):
    """Build Vehicle.fmu and Pavement.fmu into out_dir; returns (vehicle,
    pavement). ``pavement`` (PavementParams, optional): its road file goes
    into Pavement.fmu's resources (:func:`road_resources`); ``tires``: its
    tire ports (4 per vehicle of the configuration)."""
    return tuple(build_fmu(name, out_dir, road_resources(pavement) if name == "Pavement"
                           else (), tires) for name in FMUS)


def _sources(name):
    script, package = FMUS[name]
    files = [ROOT / "fmu_src" / script, LOADER_SOURCE, QUERY_SCRIPT] + \
        [ROOT / "fmu_src" / f for f in ADAPTER_FILES]
    for folder in ("vrcommon", package):
        files += (ROOT / folder).rglob("*.py")
    return files


def fmu_problem(path, name):
    """Why ``path`` is not an FMU this project built as ``name`` (None if it is).

    Catches what a crashed copy, a foreign file or another project's FMU of
    the same name leaves behind, before fmpy meets it and fails with a
    traceback. The CRC check reads the whole archive: a few hundred kB."""
    try:
        with zipfile.ZipFile(path) as archive:
            damaged = archive.testzip()
            if damaged is not None:
                return f"{damaged} in it is damaged"
            names = set(archive.namelist())
            if "modelDescription.xml" not in names:
                return "it has no modelDescription.xml"
            model = ElementTree.fromstring(archive.read("modelDescription.xml"))
    except (OSError, zipfile.BadZipFile, ElementTree.ParseError) as exc:
        return f"it is not a readable FMU ({exc})"
    if model.get("modelName") != name:
        return f"its modelName is {model.get('modelName')!r}, not {name!r}"
    for needed in (f"binaries/linux64/{name}.so", f"resources/{ENVIRONMENT_FILE}"):
        if needed not in names:
            return f"it lacks {needed} (not built by vrcosim build)"
    if f"binaries/linux64/{name}{PYTHONFMU_BINARY}" not in names:
        return f"it lacks pythonfmu's binary binaries/linux64/{name}{PYTHONFMU_BINARY}"
    return None


#: the name pythonfmu's binary takes beside the loader (binaries/linux64/<name>.so)
PYTHONFMU_BINARY = ".pythonfmu.so"


def _installed_builder():
    """pythonfmu's FmuBuilder from the installed package. An FMU that this
    process ran carries pythonfmu's Python files in its resources and may
    have imported them as ``pythonfmu`` (its folder deleted since): a build
    through that copy finds none of pythonfmu's binaries and makes an FMU
    without them. Such a copy is refused, naming it."""
    import pythonfmu
    from pythonfmu.builder import FmuBuilder
    binaries = Path(pythonfmu.__file__).parent / "resources" / "binaries"
    if not binaries.is_dir():
        raise VrcosimError(f"pythonfmu in this process is imported from {pythonfmu.__file__}, "
                           "an FMU's copy without pythonfmu's binaries (an FMU ran before "
                           "the build): build in a fresh process (vrcosim build)")
    return FmuBuilder


def _needs_build(path, name):
    if not path.exists():
        return True
    if path.stat().st_mtime < max(f.stat().st_mtime for f in _sources(name)):
        return True
    problem = fmu_problem(path, name)
    if problem:
        log.warning("rebuilding %s: %s", path, problem)
        return True
    return False


def ensure_fmus(out_dir=None, tires=DEFAULT_TIRES):
    """(vehicle, pavement) paths in out_dir (default :func:`fmu_folder` of
    ``tires``), each built when missing, older than any of the files it
    carries, or not a valid FMU of ours (it is then replaced); Pavement.fmu
    with ``tires`` tire ports. A Pavement.fmu that is up to date but has
    another number of ports is not replaced (it may be a user's build): a
    ConfigError says how to build the right one.

    Concurrent callers on one folder take turns on an exclusive lock on
    out_dir/.vrcosim-build.lock: the first builds, the others then find the
    fresh FMUs and use them. A caller that cannot create the lock file (a
    read-only folder of prebuilt FMUs) checks without it; it only needs the
    lock if it has to build, and then the build fails on the folder anyway."""
    out_dir = Path(fmu_folder(tires) if out_dir is None else out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        lock = open(out_dir / LOCK_FILE, "a")
    except OSError:
        lock = None
    try:
        if lock is not None:
            # released when the file is closed, also if this process dies
            fcntl.flock(lock, fcntl.LOCK_EX)
        paths = []
        for name in FMUS:
            path = out_dir / f"{name}.fmu"
            if _needs_build(path, name):
                # one vehicle: the call as it always was
                path = (build_fmu(name, out_dir) if tires == DEFAULT_TIRES
                        else build_fmu(name, out_dir, tires=tires))
            elif name == "Pavement" and tire_ports(path) != tires:
                raise ConfigError(
                    f"{path} has {tire_ports(path)} tire ports, the configuration's "
                    f"{tires // 4} vehicle(s) need {tires}: build it with `vrcosim build "
                    f"--config FILE --out DIR` and run with --fmu-dir DIR")
            paths.append(path)
        return tuple(paths)
    finally:
        if lock is not None:
            lock.close()
