"""ensure_fmus under concurrency and on a folder holding damaged or foreign
files named like our FMUs (the issue's report: two ``vrcosim run`` on one
empty --fmu-dir, one of them failing with BadZipFile in 4 of 8 rounds)."""
import multiprocessing
import os
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest

from master.export import build
from limits import HANG_TIMEOUT_S

pytestmark = pytest.mark.fmu

ROOT = Path(__file__).resolve().parent.parent
#: far enough above the sources' mtimes that only ensure_fmus's validity check,
#: never its staleness check, can make it rebuild a planted file
FUTURE = time.time() + 10 * 365 * 86400
#: safety limits for a hung child only; no assertion depends on them
BARRIER_TIMEOUT_S = JOIN_TIMEOUT_S = HANG_TIMEOUT_S


def _ensure_after_barrier(barrier, fmu_dir, build_log):
    """Child: count every build_fmu it makes, wait for its sibling, then ensure."""
    original = build.build_fmu

    def counted(name, out_dir):
        with open(build_log, "a") as log:       # O_APPEND: one short write is atomic
            log.write(f"{os.getpid()} {name}\n")
        return original(name, out_dir)

    build.build_fmu = counted
    barrier.wait(timeout=BARRIER_TIMEOUT_S)
    for path in build.ensure_fmus(fmu_dir):
        # what fmpy reads first: a half-written or foreign file fails here
        with zipfile.ZipFile(path) as archive:
            archive.read("modelDescription.xml")


def _assert_our_fmus(folder):
    for name in build.FMUS:
        path = folder / f"{name}.fmu"
        assert zipfile.is_zipfile(path), path
        with zipfile.ZipFile(path) as archive:
            assert "modelDescription.xml" in archive.namelist()
            assert archive.testzip() is None
        assert build.fmu_problem(path, name) is None


@pytest.mark.parametrize("round_", range(3))
def test_two_processes_ensuring_one_empty_folder_both_succeed_and_build_once(
        tmp_path, round_):
    fmu_dir = tmp_path / "fmus"
    build_log = tmp_path / "builds.log"
    build_log.touch()
    context = multiprocessing.get_context("spawn")
    # both children are started and must both reach the barrier before either
    # can look at the folder, so their ensure_fmus calls are concurrent
    barrier = context.Barrier(2)
    children = [context.Process(target=_ensure_after_barrier,
                                args=(barrier, str(fmu_dir), str(build_log)))
                for _ in range(2)]
    for child in children:
        child.start()
    for child in children:
        child.join(JOIN_TIMEOUT_S)
    assert [child.exitcode for child in children] == [0, 0]
    _assert_our_fmus(fmu_dir)
    # the lock makes the second caller find the first one's FMUs fresh
    built = [line.split()[1] for line in build_log.read_text().splitlines()]
    assert sorted(built) == sorted(build.FMUS), built
    leftovers = sorted(p.name for p in fmu_dir.iterdir()
                       if p.name not in {f"{n}.fmu" for n in build.FMUS} | {build.LOCK_FILE})
    assert leftovers == []


def _foreign_fmu(path, model_name):
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("modelDescription.xml",
                         f'<fmiModelDescription fmiVersion="2.0" modelName="{model_name}"/>')


PLANTED = {
    "not a zip": lambda path, name: path.write_bytes(b"this is not an FMU\n"),
    "empty": lambda path, name: path.write_bytes(b""),
    "zip without modelDescription": lambda path, name: zipfile.ZipFile(path, "w").close(),
    "another model": lambda path, name: _foreign_fmu(path, "SomethingElse"),
    "same name, not ours": lambda path, name: _foreign_fmu(path, name),
}


@pytest.mark.parametrize("kind", PLANTED)
def test_a_damaged_or_foreign_fmu_in_the_folder_is_rebuilt(tmp_path, kind):
    for name in build.FMUS:
        path = tmp_path / f"{name}.fmu"
        PLANTED[kind](path, name)
        os.utime(path, (FUTURE, FUTURE))
        assert build.fmu_problem(path, name) is not None
    paths = build.ensure_fmus(tmp_path)
    assert paths == tuple(tmp_path / f"{name}.fmu" for name in build.FMUS)
    _assert_our_fmus(tmp_path)


def test_a_truncated_fmu_is_rebuilt(fmu_dir, tmp_path):
    for name in build.FMUS:
        data = (fmu_dir / f"{name}.fmu").read_bytes()
        path = tmp_path / f"{name}.fmu"
        path.write_bytes(data[: len(data) // 2])
        os.utime(path, (FUTURE, FUTURE))
    build.ensure_fmus(tmp_path)
    _assert_our_fmus(tmp_path)


def test_valid_fresh_fmus_are_used_as_they_are(fmu_dir, tmp_path):
    for name in build.FMUS:
        (tmp_path / f"{name}.fmu").write_bytes((fmu_dir / f"{name}.fmu").read_bytes())
    before = {p.name: p.stat().st_mtime_ns for p in tmp_path.glob("*.fmu")}
    build.ensure_fmus(tmp_path)
    assert {p.name: p.stat().st_mtime_ns for p in tmp_path.glob("*.fmu")} == before


def test_cli_run_on_a_folder_of_garbage_fmus_rebuilds_them_and_runs(tmp_path):
    fmu_dir = tmp_path / "fmus"
    fmu_dir.mkdir()
    for name in build.FMUS:
        (fmu_dir / f"{name}.fmu").write_text("garbage")
        os.utime(fmu_dir / f"{name}.fmu", (FUTURE, FUTURE))
    proc = subprocess.run([sys.executable, "-m", "master.cli", "run", "--set", "dt=2e-4",
                           "--set", "NM=20", "--set", "NN=4", "--set", "preroll=0",
                           "--duration", "0.02", "--set", "run_in=0", "--fmu-dir", str(fmu_dir)],
                          capture_output=True, text=True, cwd=tmp_path, timeout=HANG_TIMEOUT_S)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    assert "rebuilding" in proc.stderr and "not a readable FMU" in proc.stderr
    _assert_our_fmus(fmu_dir)


def test_the_default_fmu_folder_does_not_depend_on_the_working_directory(tmp_path):
    """Runs from two folders of one checkout share one FMU folder, the
    checkout's build/fmus, so ensure_fmus's lock covers them both."""
    code = "from master.export.build import DEFAULT_DIR; print(DEFAULT_DIR)"
    seen = {subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           cwd=cwd, check=True).stdout.strip() for cwd in (ROOT, tmp_path)}
    assert seen == {str(ROOT / "build" / "fmus")}


def _without_pythonfmu_binary(source, path, name):
    """``source`` copied to ``path`` without binaries/linux64/<name>.pythonfmu.so."""
    with zipfile.ZipFile(source) as src, zipfile.ZipFile(path, "w") as dst:
        for item in src.infolist():
            if item.filename != f"binaries/linux64/{name}{build.PYTHONFMU_BINARY}":
                dst.writestr(item, src.read(item))


def test_an_fmu_without_pythonfmus_binary_is_rebuilt(fmu_dir, tmp_path):
    """Found when a convoy's FMUs were rebuilt in a process that had run
    FMUs: they had the loader and no pythonfmu binary, passed the checks and
    failed to instantiate. Such an FMU is now named and replaced."""
    for name in build.FMUS:
        path = tmp_path / f"{name}.fmu"
        _without_pythonfmu_binary(fmu_dir / f"{name}.fmu", path, name)
        os.utime(path, (FUTURE, FUTURE))
        assert "lacks pythonfmu's binary" in build.fmu_problem(path, name)
    build.ensure_fmus(tmp_path)
    _assert_our_fmus(tmp_path)


def test_a_build_after_fmus_ran_uses_the_installed_pythonfmu(fmu_dir, tmp_path):
    """The cause: an FMU run in this process carries pythonfmu's Python files
    and imports them as pythonfmu (its folder deleted afterwards), and a
    build through that copy found no binaries. master.export.build imports
    the installed pythonfmu first, so an FMU run after that import shares
    it and a later build is whole; a process that ran an FMU before
    importing it gets a VrcosimError naming the copy, not a broken FMU."""
    script = f"""
import sys
from fmpy import simulate_fmu
first = sys.argv[1] == "fmu-first"
if not first:
    from master.export import build
simulate_fmu({str(fmu_dir / "Vehicle.fmu")!r}, stop_time=0.01)
import pythonfmu
print("pythonfmu", pythonfmu.__file__)
from master.export import build
from vrcommon.errors import VrcosimError
try:
    build.build_fmu("Vehicle", sys.argv[2])
    print("built", build.fmu_problem(sys.argv[2] + "/Vehicle.fmu", "Vehicle"))
except VrcosimError as exc:
    print("refused", exc)
"""
    for order in ("build-first", "fmu-first"):
        out = tmp_path / order
        run = subprocess.run([sys.executable, "-c", script, order, str(out)], cwd=ROOT,
                             capture_output=True, text=True, timeout=HANG_TIMEOUT_S)
        assert run.returncode == 0, run.stderr
        lines = run.stdout.strip().splitlines()
        if order == "build-first":
            assert "resources" not in Path(lines[0].split()[1]).parts
            assert lines[-1] == "built None"
        else:
            assert "resources" in Path(lines[0].split()[1]).parts
            assert lines[-1].startswith("refused pythonfmu in this process is imported from ")
            assert "an FMU's copy" in lines[-1] and not (out / "Vehicle.fmu").exists()
