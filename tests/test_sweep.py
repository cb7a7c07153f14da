"""Parameter sweeps (master.study.sweep) and the verdict logic of the paper report."""
import math

import numpy as np
import pytest

from master import cli
from master.study import report
from master.study.sweep import failed, parse_values, read_table, sweep
from vrcommon.errors import ParameterError

#: a few hundred modes and 0.6 s: about half a second per run
CHEAP = dict(NM=60, NN=6, duration=0.6, run_in=0.1, preroll=2.0, dt=5e-4)
BETA4 = [0.0, 0.33, 0.9]


def _table(rows):
    return [(row["value"], row["status"], row["MA1"], row["MZr"]) for row in rows]


@pytest.fixture(scope="module")
def beta4_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("beta4")
    return out, sweep("beta4", BETA4, overrides=CHEAP, jobs=2, out_dir=out, progress=False)


# -- values ---------------------------------------------------------------------
def test_parse_values_list_and_range():
    assert parse_values("0,0.5,1") == [0, 0.5, 1]
    assert parse_values(" 60 , 120 ") == [60, 120]
    assert parse_values("2.4e9") == [2.4e9]
    assert parse_values("0:1:3") == [0.0, 0.5, 1.0]
    assert parse_values("-1:1:5") == pytest.approx([-1, -0.5, 0, 0.5, 1])


@pytest.mark.parametrize("spec, message", [
    ("", "no values"), ("0,,1", "empty value"), ("a,1", "'a' is not a number"),
    ("1,inf", "not finite"), ("0:1", "START:STOP:COUNT"), ("0:1:2:3", "START:STOP:COUNT"),
    ("0:1:1", "COUNT must be an integer >= 2"), ("0:1:2.5", "COUNT must be an integer"),
    ("0:x:3", "'x' is not a number"),
])
def test_parse_values_refuses_bad_specs(spec, message):
    with pytest.raises(ParameterError, match=message):
        parse_values(spec)


def test_bad_sweep_arguments_are_refused_before_any_run(tmp_path):
    with pytest.raises(ParameterError, match="unknown parameter 'beta9'"):
        sweep("beta9", [1], out_dir=tmp_path)
    with pytest.raises(ParameterError, match="solver"):
        sweep("beta4", [0.1], solver="euler", out_dir=tmp_path)
    with pytest.raises(ParameterError, match="jobs"):
        sweep("beta4", [0.1], jobs=0, out_dir=tmp_path)
    with pytest.raises(ParameterError, match="NN"):
        sweep("beta4", [0.1], overrides=["NN=-1"], out_dir=tmp_path)
    assert not (tmp_path / "sweep.csv").exists()


# -- the sweep ------------------------------------------------------------------
def test_beta4_sweep_reproduces_the_papers_direction(beta4_sweep):
    """Fig. 5: a smaller beta4 lowers both MA1 and MZr."""
    _, rows = beta4_sweep
    assert [row["value"] for row in rows] == BETA4
    assert not failed(rows)
    ma1 = np.array([row["MA1"] for row in rows])
    mzr = np.array([row["MZr"] for row in rows])
    assert np.all(np.diff(ma1) > 0) and np.all(np.diff(mzr) > 0)
    # clearly beyond round-off: the asymmetry moves both by percents
    assert ma1[-1] / ma1[0] > 1.02 and mzr[-1] / mzr[0] > 1.05


def test_sweep_writes_the_table_and_the_figure(beta4_sweep):
    out, rows = beta4_sweep
    param, back = read_table(out / "sweep.csv")
    assert param == "beta4"
    assert _table(back) == _table(rows)
    assert (out / "sweep.csv").read_text().splitlines()[0] == "beta4,MA1,MZr,wall_s,status,error"
    png = (out / "sweep.png").read_bytes()
    assert png.startswith(b"\x89PNG") and len(png) > 10_000


def test_a_failing_run_keeps_its_row_and_the_others_go_on(tmp_path):
    rows = sweep("beta4", [0.2, 1.5, 0.5], overrides=CHEAP, jobs=2, out_dir=tmp_path / "b",
                 progress=False)
    assert [row["status"] for row in rows] == ["ok", "failed", "ok"]
    assert "beta4=1.5 is out of range" in rows[1]["error"]
    assert math.isnan(rows[1]["MA1"]) and rows[0]["MA1"] > 0 and rows[2]["MA1"] > 0
    _, back = read_table(tmp_path / "b" / "sweep.csv")
    assert [row["status"] for row in back] == ["ok", "failed", "ok"]
    assert back[1]["error"] == rows[1]["error"]

    rows = sweep("NM", "0,20", overrides={**CHEAP, "NN": 2}, jobs=2, out_dir=tmp_path / "nm",
                 progress=False)
    assert [row["status"] for row in rows] == ["failed", "ok"]
    assert "NM=0 is out of range" in rows[0]["error"]


def test_ctrl_c_leaves_the_finished_rows_on_disk(tmp_path):
    """Ctrl-C arrives (here from the progress callback) after the first run
    finished: the pending runs are cancelled, the finished row is on disk
    and the interrupt reaches the caller."""
    seen = []

    def interrupt(row, done, total):
        seen.append(row)
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt, match="1 of 3 runs finished"):
        sweep("beta4", BETA4, overrides=CHEAP, jobs=1, out_dir=tmp_path, progress=interrupt)
    _, back = read_table(tmp_path / "sweep.csv")
    assert _table(back) == _table(seen)
    assert back[0]["status"] == "ok" and back[0]["MA1"] > 0
    assert (tmp_path / "sweep.png").exists()


def test_dask_cluster_gives_the_same_table(beta4_sweep, tmp_path):
    # dask[distributed] is a declared dependency: missing, this fails, not skips
    from dask import distributed
    _, local = beta4_sweep
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        rows = sweep("beta4", BETA4, overrides=CHEAP, out_dir=tmp_path,
                     scheduler=cluster.scheduler_address, progress=False)
    _, back = read_table(tmp_path / "sweep.csv")
    for table in (rows, back):
        assert [(r["value"], r["status"]) for r in table] == [(r["value"], r["status"])
                                                             for r in local]
        # the same code on the same machine: equal up to the BLAS's summation order
        for key in ("MA1", "MZr"):
            assert [r[key] for r in table] == pytest.approx([r[key] for r in local], rel=1e-12)


def test_sweep_command_exits_non_zero_when_a_run_failed(tmp_path, capsys):
    parser = cli.build_parser()
    handlers = cli.COMMANDS
    assert {"sweep", "paper"} <= set(handlers)
    argv = ["sweep", "--param", "beta4", "--values", "0.2,1.5", "--jobs", "2",
            "--out", str(tmp_path)] + [f"--set={k}={v}" for k, v in CHEAP.items()]
    args = parser.parse_args(argv)
    assert handlers[args.command](args) == 1
    captured = capsys.readouterr()
    assert "1 of 2 runs failed" in captured.err
    assert "out of range" in captured.out
    args = parser.parse_args(["sweep", "--param", "beta4", "--values", "0:1", "--out",
                              str(tmp_path)])
    with pytest.raises(ParameterError, match="START:STOP:COUNT"):
        handlers["sweep"](args)


# -- the report's verdicts ----------------------------------------------------------
def _rows(values, ma1, mzr):
    return [dict(value=v, MA1=a, MZr=z, wall_s=1.0, status="ok", error="")
            for v, a, z in zip(values, ma1, mzr)]


def test_verdicts_follow_the_numbers():
    """The same logic says 'reproduced' for data shaped like the paper's
    claims and 'not reproduced' for the reverse: nothing is forced."""
    x = [0.0, 1.0, 2.0]

    def stats(ma1_step, mzr_step):
        return report.sweep_stats(_rows(x, [0.5 + ma1_step * k for k in range(3)],
                                        [0.02 + mzr_step * k for k in range(3)]))

    paper_like = dict(beta4=stats(0.05, 0.001), beta1=stats(-0.02, -0.0005),
                      beta2=stats(0.01, 0.00005), beta3=stats(0.0001, 0.00001),
                      beta5=stats(0, 0), beta6=stats(0, 0), beta7=stats(1e-6, 0),
                      E1=stats(0, 0.001), E3=stats(0, -0.001), eta2=stats(0, -0.001),
                      eta3=stats(0, -0.0001))
    baseline = dict(viscoelastic=_rows([1], [0.5], [0.021])[0],
                    elastic=_rows([0], [0.5], [0.019])[0])
    verdicts = {c["conclusion"]: c["verdict"] for c in report.assess(paper_like, baseline)}
    assert set(verdicts.values()) == {"reproduced"}, verdicts

    reversed_ = {p: stats(-s["trend_MA1"] * 0.01, -s["trend_MZr"] * 0.001)
                 for p, s in paper_like.items()}
    reversed_["beta5"] = stats(0.1, 0.002)
    verdicts = {c["conclusion"]: c for c in report.assess(reversed_, baseline)}
    assert verdicts["smaller beta4 lowers both"]["verdict"] == "not reproduced"
    assert verdicts["larger beta1 lowers both"]["verdict"] == "not reproduced"
    assert verdicts["smaller E1 helps (lowers MZr)"]["verdict"] == "not reproduced"
    assert verdicts["larger eta3 helps (lowers MZr)"]["verdict"] == "not reproduced"
    assert verdicts["beta5, beta6 and beta7 barely matter"]["verdict"] == "partly"
    assert verdicts["smaller beta4 lowers both"]["reason"]

    # a response that rises and then falls is not "rising", whatever its slope
    hump = dict(paper_like, beta4=report.sweep_stats(
        _rows([0, 1, 2, 3], [0.49, 0.50, 0.51, 0.495], [0.013, 0.014, 0.015, 0.016])))
    item = {c["conclusion"]: c for c in report.assess(hump, baseline)}["smaller beta4 lowers both"]
    assert item["verdict"] == "partly" and "(mixed)" in item["evidence"]


def test_a_sweep_with_too_few_successful_runs_is_undecided():
    stats = {p: report.sweep_stats(_rows([0, 1], [0.5, 0.6], [0.02, 0.03]))
             for p in ("beta1", "beta3", "beta4")}
    stats["beta2"] = report.sweep_stats(
        _rows([0], [0.5], [0.02]) + [dict(value=1, MA1=math.nan, MZr=math.nan, wall_s=0.1,
                                          status="failed", error="SimulationError: diverged")])
    verdicts = {c["conclusion"]: c for c in report.assess(stats, {})}
    item = verdicts["beta1 and beta2 come next"]
    assert item["verdict"] == "undecided" and "beta2: 1 of 2 runs failed" in item["evidence"]


def test_paper_ranges_start_above_zero_for_moduli_and_stay_inside_beta4s_range():
    figures = {fig.param: fig for fig in report.FIGURES}
    assert len(report.FIGURES) == 11
    for param in ("E1", "E3", "eta2", "eta3"):
        values = figures[param].values(report.QUICK_POINTS)
        assert values[0] > 0 and values[-1] == figures[param].stop
    assert max(figures["beta4"].values(report.FULL_POINTS)) < 1.0
    assert figures["beta1"].values(report.FULL_POINTS) == [10.0 * k for k in range(11)]


def _failed_row(value, error):
    return dict(value=value, MA1=math.nan, MZr=math.nan, wall_s=0.1, status="failed",
                error=error)


def test_only_failures_the_figures_document_are_expected():
    """fig. 3 documents that beta2 above 150 1/m leaves the model's range: a
    simulation failure there is expected; below it, of another kind, or in
    a figure that documents nothing, it is not."""
    figures = {fig.param: fig for fig in report.FIGURES}
    rows = _rows([100.0], [0.5], [0.02]) + [
        _failed_row(200.0, "SimulationError: the coupled start did not converge"),
        _failed_row(120.0, "SimulationError: diverged"),
        _failed_row(400.0, "MemoryError: out of memory")]
    assert [r["value"] for r in report.expected_failures(figures["beta2"], rows)] == [200.0]
    assert report.expected_failures(figures["beta1"], rows) == []


@pytest.mark.parametrize("failed,expected,status", [(0, 0, 0), (10, 10, 0), (11, 10, 1)])
def test_paper_exit_status_counts_only_unexpected_failures(monkeypatch, capsys, failed,
                                                           expected, status):
    summary = dict(conclusions=[], html="index.html", markdown="report.md", runs=128,
                   wall_s=1.0, failed=failed, expected_failures=expected)
    monkeypatch.setattr(report, "paper", lambda **kw: summary)
    assert cli.main(["paper", "--out", "unused"]) == status
    err = capsys.readouterr().err
    if status:
        assert "1 of 128 runs failed unexpectedly" in err
    elif expected:
        assert "10 runs failed where the report documents" in err and "beta2 above 150" in err
