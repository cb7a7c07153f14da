"""``vrcosim plot``, ``compare --out``, the progress of a long run
(master.progress) and two runs given one ``--out`` (master.results)."""
import io
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from master import progress as progress_module
from master.plot import plot_histories, read_histories
from master.progress import RunProgress
from master.results import COLUMNS, CsvStream, read_csv
from vrcommon.errors import ConfigError
from limits import HANG_TIMEOUT_S

VRCOSIM = str(Path(sys.executable).parent / "vrcosim")
SMALL = ["--set", "NM=40", "--set", "NN=4", "--set", "preroll=0", "--set", "run_in=0",
         "--duration", "0.1"]


def vrcosim(*args, cwd):
    return subprocess.run([VRCOSIM, *args], capture_output=True, text=True, cwd=cwd,
                          timeout=HANG_TIMEOUT_S)


# -- plot ---------------------------------------------------------------------------------------
def test_plot_draws_a_reference_run(tmp_path):
    run = vrcosim("reference", *SMALL, "--dt", "5e-4", "--out", "ref.csv", cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    done = vrcosim("plot", "ref.csv", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "ref.png"
    png = (tmp_path / "ref.png").read_bytes()
    assert png.startswith(b"\x89PNG") and len(png) > 20_000


def test_read_histories_gives_the_csvs_columns(tmp_path):
    rows = np.zeros(3, dtype=[(name, float) for name in COLUMNS])
    rows["time"] = [0.0, 0.5, 1.0]
    rows["ab"] = [0.1, -0.2, 0.3]
    rows["w3"] = [1e-5, 2e-5, 3e-5]
    stream = CsvStream(tmp_path / "r.csv")
    stream.write(rows.view(float).reshape(3, -1))
    stream.close()
    data = read_histories(tmp_path / "r.csv")
    assert list(data) == COLUMNS
    assert data["ab"].tolist() == [0.1, -0.2, 0.3] and data["w3"].tolist() == [1e-5, 2e-5, 3e-5]


@pytest.mark.parametrize("content, said", [
    (None, "no such file"),
    ("beta4,MA1,MZr\n0,1,2\n", "not a vrcosim result CSV (no column time, ab"),
    (",".join(COLUMNS) + "\n", "no rows"),
    (",".join(COLUMNS) + "\n" + ",".join(["1"] * len(COLUMNS)) + "\nx,y\n", "not numbers"),
    (b"\x89PNG\r\n\x1a\n\xff\xfe", "cannot read it"),
])
def test_plot_refuses_what_is_not_a_result_in_one_line(tmp_path, content, said):
    path = tmp_path / "bad.csv"
    if isinstance(content, bytes):
        path.write_bytes(content)
    elif content is not None:
        path.write_text(content)
    with pytest.raises(ConfigError, match=re.escape(said)):
        plot_histories([path], tmp_path / "bad.png")
    done = vrcosim("plot", str(path), cwd=tmp_path)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert done.stderr.strip().startswith(f"vrcosim: error: {path}")
    assert not (tmp_path / "bad.png").exists()


@pytest.mark.fmu
def test_compare_out_writes_both_histories_and_their_overlay(tmp_path, fmu_dir):
    # at the step the bound below was set at (a zero-order hold's coupling
    # error is first order in H = dt: 1.7e-2 of max |ab| at 0.25 ms)
    done = vrcosim("compare", *SMALL, "--set", "dt=1.25e-4", "--fmu-dir", str(fmu_dir),
                   "--out", "both", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    ref, cos = read_csv(tmp_path / "both/reference.csv"), read_csv(tmp_path / "both/cosim.csv")
    assert len(ref) == len(cos) and np.array_equal(ref["time"], cos["time"])
    # Jacobi at H = dt against the reference: close, not equal (docs/MODEL.md, coupling error)
    scale = np.max(np.abs(ref["ab"]))
    assert 0 < np.max(np.abs(ref["ab"] - cos["ab"])) < 1e-2 * scale
    assert (tmp_path / "both/compare.png").read_bytes().startswith(b"\x89PNG")
    assert "wrote both/reference.csv, both/cosim.csv and both/compare.png" in done.stdout
    file = tmp_path / "file"
    file.write_text("")
    refused = vrcosim("compare", *SMALL, "--fmu-dir", str(fmu_dir), "--out", "file", cwd=tmp_path)
    assert refused.returncode == 2 and "--out file: not a folder" in refused.stderr


# -- progress -----------------------------------------------------------------------------------
class Clock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


class Stream(io.StringIO):
    def __init__(self, tty):
        super().__init__()
        self.tty = tty

    def isatty(self):
        return self.tty


@pytest.fixture
def clock(monkeypatch):
    clock = Clock()
    monkeypatch.setattr(progress_module.time, "monotonic", clock)
    return clock


def drive(progress, steps, clock):
    """Steps of 0.01 s simulated time, one per 0.01 s of wall time; what
    the progress wrote."""
    for step in range(1, steps + 1):
        clock.now = step * 0.01
        progress.update(step * 0.01)
    progress.close()
    return progress.stream.getvalue()


def test_plain_lines_only_for_a_long_run_and_each_tenth(clock):
    """A run of 10 s simulated time at 1 s simulated per wall second: quiet
    for QUIET_S, then one line per further tenth of the duration."""
    lines = drive(RunProgress(10.0, "reference", Stream(tty=False)), 1000, clock).splitlines()
    assert [line.split(" (")[0] for line in lines] == [
        f"reference: t = {t:g} of 10 s" for t in range(5, 11)]
    assert not any(line.startswith("vrcosim:") for line in lines)


def test_a_short_run_prints_nothing_off_a_terminal(clock):
    assert drive(RunProgress(1.0, "reference", Stream(tty=False)), 100, clock) == ""


def test_a_terminal_gets_a_bar_of_simulated_time(clock):
    shown = drive(RunProgress(2.0, "co-simulation", Stream(tty=True)), 200,
                  clock).replace("\r", "\n").splitlines()
    assert shown[-1].startswith("co-simulation: 100%") and "t = 2 of 2 s" in shown[-1]
    # drawn every INTERVAL_S of wall time, not every step
    assert len([line for line in shown if "co-simulation:" in line]) < 20


# -- two runs, one --out ------------------------------------------------------------------------
def test_two_streams_on_one_path_never_share_a_file(tmp_path):
    path = tmp_path / "rows.csv"
    first, second = CsvStream(path), CsvStream(path)
    assert first.partial != second.partial
    first.write(np.full((2, len(COLUMNS)), 1.0))
    second.write(np.full((3, len(COLUMNS)), 2.0))
    assert first.close() == path
    assert read_csv(path)["time"].tolist() == [1.0, 1.0]
    assert second.close() == path
    assert read_csv(path)["time"].tolist() == [2.0, 2.0, 2.0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rows.csv"]


def test_a_partial_file_left_by_a_killed_run_is_taken_over(tmp_path):
    path = tmp_path / "rows.csv"
    (tmp_path / "rows.csv.partial").write_text("time,zb\n0,1\n0.1,")      # cut short
    stream = CsvStream(path)
    assert stream.partial == tmp_path / "rows.csv.partial"
    stream.write(np.zeros((1, len(COLUMNS))))
    stream.close()
    assert len(read_csv(path)) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rows.csv"]
