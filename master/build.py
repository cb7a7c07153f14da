"""Build Vehicle.fmu and Pavement.fmu with pythonfmu.

Each FMU carries, in its resources folder, the slave script, the shared
adapter (fmu_src/common.py), vrcommon and its own model package, so it runs
without this repository. The modelDescription extras pythonfmu 0.7.0 does not
write (units and UnitDefinitions, output dependencies, InitialUnknowns) come
from the slaves' to_xml (fmu_src/common.py); every build is checked with
fmpy's validator.
"""
import shutil
import sys
import tempfile
from pathlib import Path

from vrcommon.errors import VrcosimError

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_DIR = "build/fmus"
#: FMU name -> (slave script in fmu_src, model package)
FMUS = {"Vehicle": ("vehicle_slave.py", "vehicle_fmu"),
        "Pavement": ("pavement_slave.py", "pavement_fmu")}
#: the part of fmu_src an FMU needs besides its script
ADAPTER_FILES = ("__init__.py", "common.py")
_IGNORE = shutil.ignore_patterns("__pycache__", "*.pyc")


def _stage(stage, script, package):
    """Copy what one FMU carries into ``stage``; returns (script, project dirs)."""
    (stage / "script").mkdir()
    lib = stage / "lib"
    (lib / "fmu_src").mkdir(parents=True)
    for name in ADAPTER_FILES:
        shutil.copy2(ROOT / "fmu_src" / name, lib / "fmu_src" / name)
    for name in ("vrcommon", package):
        shutil.copytree(ROOT / name, lib / name, ignore=_IGNORE)
    shutil.copy2(ROOT / "fmu_src" / script, stage / "script" / script)
    return stage / "script" / script, [lib / "fmu_src", lib / "vrcommon", lib / package]


def build_fmu(name, out_dir=DEFAULT_DIR):
    """Build one FMU (``name`` in FMUS) into out_dir; returns its path."""
    from fmpy.validation import validate_fmu
    from pythonfmu.builder import FmuBuilder

    script, package = FMUS[name]
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    dest = out_dir / f"{name}.fmu"
    saved_path = list(sys.path)
    with tempfile.TemporaryDirectory(prefix=f"vrcosim_{name}_") as tmp:
        script_file, project = _stage(Path(tmp), script, package)
        try:
            path = FmuBuilder.build_FMU(script_file, dest=dest, project_files=project,
                                        canGetAndSetFMUstate=True, canSerializeFMUstate=True)
        finally:
            # the builder puts the staging folder on sys.path and imports the
            # script from it; an FMU loaded later in this process must import
            # its own copy from its resources folder
            sys.path[:] = saved_path
            sys.modules.pop(script_file.stem, None)
    problems = validate_fmu(str(path))
    if problems:
        raise VrcosimError(f"{path} is not a valid FMU: " + "; ".join(problems))
    return Path(path)


def build_fmus(out_dir=DEFAULT_DIR):
    """Build Vehicle.fmu and Pavement.fmu into out_dir; returns (vehicle, pavement)."""
    return tuple(build_fmu(name, out_dir) for name in FMUS)


def _sources(name):
    script, package = FMUS[name]
    files = [ROOT / "fmu_src" / script] + [ROOT / "fmu_src" / f for f in ADAPTER_FILES]
    for folder in ("vrcommon", package):
        files += (ROOT / folder).rglob("*.py")
    return files


def ensure_fmus(out_dir=None):
    """(vehicle, pavement) paths in out_dir (default build/fmus), each built
    when missing or older than any of the files it carries."""
    out_dir = Path(DEFAULT_DIR if out_dir is None else out_dir)
    paths = []
    for name in FMUS:
        path = out_dir / f"{name}.fmu"
        if not path.exists() or path.stat().st_mtime < max(f.stat().st_mtime
                                                            for f in _sources(name)):
            path = build_fmu(name, out_dir)
        paths.append(path)
    return tuple(paths)
