"""Pavement.fmu alone, with its numba kernel, exits cleanly from fmpy's
command line (a Python host that finalizes its interpreter at exit).

Before the loader emptied pythonfmu 0.7.0's PyState pointer after each
instantiation (fmu_src/native/fmu_loader.c, docs/PERFORMANCE.md "pythonfmu
0.7.0 at exit"), this command aborted after writing its results with
"corrupted double-linked list" in 5 of 20 runs (7 of 16 in a control build
of the same source): pythonfmu's library destructor decremented a counter
inside a shared_ptr control block that its atexit destructor had already
freed. At that rate, 20 clean runs by chance have a probability of about
0.7^20 = 8e-4.

Each run unpacks the FMU afresh (fmpy's command line does), so the numba
cache inside it is cold and the kernels are compiled in the run, as the
issue asks. Two runs go at a time (two cores).
"""
import concurrent.futures
import os
import subprocess
import sys
from pathlib import Path

import pytest
from limits import HANG_TIMEOUT_S

pytestmark = pytest.mark.fmu

FMPY = str(Path(sys.executable).parent / "fmpy")
RUNS = 20


def simulate(fmu, out, cache):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    return subprocess.run([FMPY, "simulate", str(fmu), "--stop-time", "0.2",
                           "--output-file", str(out)],
                          capture_output=True, text=True, env=env, timeout=HANG_TIMEOUT_S)


def test_twenty_standalone_runs_with_the_fast_kernel_exit_cleanly(fmus, tmp_path):
    with concurrent.futures.ThreadPoolExecutor(max_workers=2) as pool:
        runs = list(pool.map(lambda k: simulate(fmus["pavement"], tmp_path / f"run{k}.csv",
                                                tmp_path / f"cache{k}"), range(RUNS)))
    failed = [(k, run.returncode, run.stderr.strip().splitlines()[-1:])
              for k, run in enumerate(runs) if run.returncode != 0]
    assert failed == [], f"{len(failed)} of {RUNS} runs failed: {failed}"
    for k, run in enumerate(runs):
        assert "numba does not import" not in run.stderr, run.stderr
        rows = (tmp_path / f"run{k}.csv").read_text().splitlines()
        assert len(rows) > 100       # 0.2 s at the FMU's default step
