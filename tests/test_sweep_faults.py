"""Faults of a sweep (master.study.sweep): signals to the command, a worker that
dies, a scheduler that is not there.

* SIGTERM and Ctrl-C to ``vrcosim sweep`` end it with 143 and 130 and one
  line, keep the finished rows in sweep.csv, and leave no worker process
  behind once the command has exited.
* A worker killed during a run fails that run only; the runs that had not
  started run on a new worker.
* An address where no scheduler listens is one line, status 2.
"""
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from master.study import sweep as sweep_module
from master.study.sweep import read_table, sweep
from vrcommon.errors import ParameterError
from limits import HANG_TIMEOUT_S

VRCOSIM = str(Path(sys.executable).parent / "vrcosim")
#: a small plate and a long simulated time: each run takes seconds, so runs
#: are still going whenever the signal comes
SLOW = ["--set", "NM=60", "--set", "NN=6", "--set", "preroll=0", "--duration", "4"]
CHEAP = dict(NM=60, NN=6, duration=0.6, run_in=0.1, preroll=2.0, dt=5e-4)
TIMEOUT = HANG_TIMEOUT_S


def processes_mentioning(text):
    """PIDs of the processes whose command line contains ``text``."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if text in (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode():
                    found.append(int(entry.name))
            except OSError:
                pass
    return found


def wait_for_a_finished_row(table, proc):
    deadline = time.monotonic() + TIMEOUT
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        if table.exists() and len(table.read_text().splitlines()) >= 2:
            return
        time.sleep(0.05)
    raise AssertionError("no run finished")


@pytest.mark.parametrize("signum, status, said", [(signal.SIGTERM, 143, "stopped by SIGTERM"),
                                                  (signal.SIGINT, 130, "interrupted")])
def test_signal_ends_the_workers_and_keeps_the_finished_rows(signum, status, said, tmp_path):
    out = tmp_path / "sweep-under-signal"
    proc = subprocess.Popen([VRCOSIM, "sweep", "--param", "beta4", "--values", "0:0.9:8",
                             *SLOW, "--jobs", "2", "--out", str(out)],
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        wait_for_a_finished_row(out / "sweep.csv", proc)
        assert len(processes_mentioning(str(out))) == 3     # the command and its two workers
        proc.send_signal(signum)
        _, stderr = proc.communicate(timeout=TIMEOUT)
    finally:
        proc.kill()
    assert proc.returncode == status, stderr
    # the workers were ended before the command exited
    assert processes_mentioning(str(out)) == []
    assert "Traceback" not in stderr
    [line] = [line for line in stderr.splitlines() if line.startswith("vrcosim:")]
    match = re.fullmatch(rf"vrcosim: {said}; sweep of beta4: (\d) of 8 runs finished, "
                         rf"written to (.*)", line)
    assert match and match[2] == str(out / "sweep.csv"), line
    _, rows = read_table(out / "sweep.csv")
    assert len(rows) == int(match[1]) >= 1
    assert all(row["status"] == "ok" and row["MA1"] > 0 for row in rows)
    assert (out / "sweep.png").exists()


def test_a_killed_worker_fails_its_run_only(tmp_path, monkeypatch):
    """The worker running beta4 = 0.5 kills itself (SIGKILL, as the kernel's
    out-of-memory killer would); the runs after it had not started and run
    on a new worker. The workers are forked, so they run the patched
    function."""
    real = sweep_module.run_point

    def run_point(config, param, value, *args):
        if value == 0.5:
            os.kill(os.getpid(), signal.SIGKILL)
        return real(config, param, value, *args)

    monkeypatch.setattr(sweep_module, "run_point", run_point)
    rows = sweep("beta4", [0.0, 0.5, 0.7, 0.9], overrides=CHEAP, jobs=1, out_dir=tmp_path,
                 progress=False)
    assert [row["status"] for row in rows] == ["ok", "failed", "ok", "ok"]
    assert rows[1]["error"] == "WorkerLost: its worker process was killed by SIGKILL"
    # the runs after the lost one are the same as on an untouched worker
    monkeypatch.setattr(sweep_module, "run_point", real)
    again = sweep("beta4", [0.7, 0.9], overrides=CHEAP, jobs=1, out_dir=tmp_path / "again",
                  progress=False)
    assert [r["MA1"] for r in rows[2:]] == [r["MA1"] for r in again]
    _, back = read_table(tmp_path / "sweep.csv")
    assert [row["status"] for row in back] == ["ok", "failed", "ok", "ok"]


def test_an_idle_worker_that_died_costs_no_run(tmp_path, monkeypatch):
    """Killed between runs (from the progress callback, while it waits for
    its next task): no run fails, a new worker takes the rest."""
    killed = []

    def kill_the_worker(row, done, total):
        if not killed:
            [child] = [p for p in sweep_module.multiprocessing.active_children()]
            child.kill()
            child.join()
            killed.append(child.pid)

    rows = sweep("beta4", [0.0, 0.5, 0.9], overrides=CHEAP, jobs=1, out_dir=tmp_path,
                 progress=kill_the_worker)
    assert killed and [row["status"] for row in rows] == ["ok"] * 3


def test_no_scheduler_at_the_address_is_one_line(tmp_path):
    """Nothing listens on port 9 (discard) of the loopback: the connection is
    given up after CONNECT_TIMEOUT_S (at most 5 s, the issue's bound), with
    the address in the message and no table written."""
    assert sweep_module.CONNECT_TIMEOUT_S <= 5
    with pytest.raises(ParameterError, match=r"--scheduler 'tcp://127.0.0.1:9': cannot connect"):
        sweep("beta4", [0.0], overrides=CHEAP, out_dir=tmp_path, scheduler="tcp://127.0.0.1:9",
              progress=False)
    assert not (tmp_path / "sweep.csv").exists()
