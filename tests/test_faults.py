"""Faults a user meets with ``vrcosim reference`` and ``vrcosim run``, each
reproduced through the installed command and its outcome checked: what
it exits with, the one line it prints, and what is left on disk.

* A diverging run exits 1 with one line; ``--out`` holds a valid CSV of the
  rows up to the divergence.
* Ctrl-C (SIGINT) and SIGTERM exit 130 and 143 with one line; the rows so
  far are a valid CSV under ``--out``, bitwise equal to an uninterrupted
  run's, and no unpacked FMU is left in the temp folder.
* An ``--out`` that cannot be written is refused before the run (status 2);
  one that fails on write (/dev/full) is reported beside the run's outcome.
"""
import csv
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from master.results import COLUMNS
from limits import HANG_TIMEOUT_S

VRCOSIM = str(Path(sys.executable).parent / "vrcosim")
DT = 2e-4
#: a small plate, no pre-roll: a run starts within a second or two
SMALL = ["--set", "NM=40", "--set", "NN=8", "--set", "preroll=0", "--set", "run_in=0",
         "--set", f"dt={DT}"]
#: far more simulated time than the tests wait for: an interrupted run is
#: still going whenever the signal comes
LONG = ["--duration", "20"]
DIVERGING = ["--set", "A_r=200", "--duration", "0.3"]      # diverges at t = 0.186 s
TIMEOUT = HANG_TIMEOUT_S


def command(name, fmu_dir):
    return [VRCOSIM, name, *SMALL, *(["--fmu-dir", str(fmu_dir)] if name == "run" else [])]


def environment(tmpdir):
    return {**os.environ, "TMPDIR": str(tmpdir)}


def vrcosim(args, cwd, tmpdir=None):
    return subprocess.run(args, capture_output=True, text=True, cwd=cwd, timeout=TIMEOUT,
                          env=environment(tmpdir or cwd))


def own_lines(stderr):
    """vrcosim's own lines (FMU log messages go to stderr too, via logging)."""
    assert "Traceback" not in stderr and "Warning" not in stderr, stderr
    return [line for line in stderr.splitlines() if line.startswith("vrcosim:")]


def read_rows(path):
    """The CSV as a float table, checked: our header, whole rows, time increasing."""
    with open(path, newline="") as f:
        header, *rows = list(csv.reader(f))
    assert header == COLUMNS
    assert all(len(row) == len(COLUMNS) for row in rows)
    table = np.array(rows, dtype=float).reshape(len(rows), len(COLUMNS))
    assert (np.diff(table[:, 0]) > 0).all()
    return table


@pytest.fixture
def scratch(tmp_path):
    """A temp folder of the run's own: what it leaves there is ours."""
    folder = tmp_path / "tmp"
    folder.mkdir()
    return folder


# -- divergence ------------------------------------------------------------------------------------
@pytest.mark.fmu
@pytest.mark.parametrize("name", ["reference", "run"])
def test_diverging_run_keeps_the_rows_up_to_the_divergence(name, fmu_dir, tmp_path, scratch):
    out = tmp_path / "rows.csv"
    proc = vrcosim([*command(name, fmu_dir), *DIVERGING, "--out", str(out)], tmp_path, scratch)
    assert proc.returncode == 1
    [line] = own_lines(proc.stderr)
    match = re.search(r"diverged.*\((\d+) rows recorded up to t = (\S+) s written to (.*)\)$",
                      line)
    assert line.startswith("vrcosim: error: ") and match, line
    assert match[3] == str(out)
    rows = read_rows(out)
    assert len(rows) == int(match[1]) and rows[-1, 0] == pytest.approx(float(match[2]))
    assert 0 < rows[-1, 0] < 0.3 and np.isfinite(rows).all()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rows.csv", "tmp"]
    assert list(scratch.iterdir()) == []


@pytest.mark.fmu
@pytest.mark.parametrize("name, partial", [("reference", "reference-partial.csv"),
                                           ("run", "cosim-partial.csv")])
def test_diverging_run_without_out_keeps_the_rows_in_a_partial_file(name, partial, fmu_dir,
                                                                    tmp_path):
    proc = vrcosim([*command(name, fmu_dir), *DIVERGING], tmp_path)
    assert proc.returncode == 1
    [line] = own_lines(proc.stderr)
    assert line.endswith(f"written to {partial})"), line
    assert 0 < read_rows(tmp_path / partial)[-1, 0] < 0.3


# -- Ctrl-C and SIGTERM ----------------------------------------------------------------------------
def wait_for_rows(path, proc):
    """Until ``path`` holds the header and a whole row (or the run ended)."""
    deadline = time.monotonic() + TIMEOUT
    while time.monotonic() < deadline and proc.poll() is None:
        if path.exists() and path.read_text().count("\n") >= 2:
            return
        time.sleep(0.02)
    raise AssertionError(f"no rows in {path} (run ended: {proc.poll()})")


@pytest.mark.fmu
@pytest.mark.parametrize("signum, status, said", [(signal.SIGINT, 130, "interrupted"),
                                                  (signal.SIGTERM, 143, "stopped by SIGTERM")])
@pytest.mark.parametrize("name", ["reference", "run"])
def test_signal_keeps_the_rows_so_far_and_no_temp_files(name, signum, status, said, fmu_dir,
                                                        tmp_path, scratch):
    out = tmp_path / "rows.csv"
    proc = subprocess.Popen([*command(name, fmu_dir), *LONG, "--out", str(out)], cwd=tmp_path,
                            env=environment(scratch), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        wait_for_rows(tmp_path / "rows.csv.partial", proc)
        proc.send_signal(signum)
        _, stderr = proc.communicate(timeout=TIMEOUT)
    finally:
        proc.kill()
    assert proc.returncode == status, stderr
    [line] = own_lines(stderr)
    match = re.fullmatch(rf"vrcosim: {said} at t = (\S+) s; (\d+) rows written to (.*)", line)
    assert match and match[3] == str(out), line
    kept = read_rows(out)
    assert len(kept) == int(match[2]) and kept[-1, 0] == pytest.approx(float(match[1]))
    assert not (tmp_path / "rows.csv.partial").exists()
    assert list(scratch.iterdir()) == []
    # the same configuration run to just past the last kept row, uninterrupted
    full = tmp_path / "full.csv"
    whole = vrcosim([*command(name, fmu_dir), "--duration", f"{len(kept) * DT:.12g}",
                     "--out", str(full)], tmp_path)
    assert whole.returncode == 0, whole.stderr
    reference = read_rows(full)
    assert len(reference) == len(kept) + 1
    assert np.array_equal(kept.view(np.int64), reference[:len(kept)].view(np.int64))


# -- an --out that cannot be written -----------------------------------------------------------------
@pytest.mark.parametrize("name", ["reference", "run"])
@pytest.mark.parametrize("out, said", [
    ("missing/rows.csv", "the folder missing does not exist"),
    (".", "is a directory"),
    ("/proc/vrcosim-faults.csv", "cannot create /proc/vrcosim-faults.csv.partial"),
])
def test_unwritable_out_is_refused_before_the_run(name, out, said, tmp_path, scratch):
    # no --fmu-dir: were the path checked after the start, run would build
    # the FMUs into build/fmus and print the result
    proc = vrcosim([VRCOSIM, name, *SMALL, "--duration", "0.1", "--out", out], tmp_path, scratch)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"vrcosim: error: --out {out}"), lines
    assert said in lines[0]
    assert proc.stdout == ""
    assert [p.name for p in tmp_path.iterdir()] == ["tmp"] and list(scratch.iterdir()) == []


DEV_FULL = Path("/dev/full")
needs_dev_full = pytest.mark.skipif(not DEV_FULL.exists(), reason="no /dev/full")


@needs_dev_full
@pytest.mark.fmu
@pytest.mark.parametrize("name", ["reference", "run"])
def test_full_disk_is_reported_beside_the_divergence(name, fmu_dir, tmp_path):
    proc = vrcosim([*command(name, fmu_dir), *DIVERGING, "--out", str(DEV_FULL)], tmp_path)
    assert proc.returncode == 1
    [line] = own_lines(proc.stderr)
    assert "diverged" in line and "but not written: /dev/full: No space left on device" in line


@needs_dev_full
def test_full_disk_is_reported_beside_the_result(tmp_path):
    proc = vrcosim([VRCOSIM, "reference", *SMALL, "--duration", "0.05", "--out",
                    str(DEV_FULL)], tmp_path)
    assert proc.returncode == 1
    assert proc.stdout.startswith("reference: MA1 = ")
    [line] = own_lines(proc.stderr)
    assert line == ("vrcosim: error: the run finished but its rows were not written: "
                    "/dev/full: No space left on device")
