"""``vrcosim reference`` from the command line: JSON output and bad input."""
import json
import subprocess
import sys

import pytest

from master.cli import main

SMALL = ["--set", "NM=40", "--set", "NN=4", "--set", "preroll=0.5", "--duration", "0.3",
         "--set", "run_in=0.1", "--dt", "5e-4"]


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "master.cli", *args], capture_output=True,
                          text=True)


def test_reference_json_last_line(tmp_path):
    out = tmp_path / "ref.csv"
    proc = run_cli("reference", *SMALL, "--json", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["MA1"] > 0 and summary["MZr"] > 0 and summary["wall_s"] > 0
    header = out.read_text().splitlines()[0].split(",")
    assert header[0] == "time" and "ab" in header and "w1" in header


@pytest.mark.parametrize("args,name", [
    (["--set", "m1=-1"], "m1"),
    (["--set", "mt3=0"], "mt3"),
    (["--set", "kt2=-5"], "kt2"),
    (["--set", "nu1=0.5"], "nu1"),
    (["--set", "nu2=0.7"], "nu2"),
    (["--set", "NM=0"], "NM"),
    (["--set", "NN=2.5"], "NN"),
    (["--set", "L=0"], "L"),
    (["--set", "E1=nan"], "E1"),
    (["--set", "h1=abc"], "h1"),
    (["--dt", "0"], "dt"),
    (["--dt=-1e-4"], "dt"),
    (["--duration", "0"], "duration"),
    (["--set", "beta4=1.5"], "beta4"),
    (["--set", "viscoelastic=maybe"], "viscoelastic"),
    (["--set", "nonsense=1"], "nonsense"),
    (["--set", "novalue"], "novalue"),
])
def test_bad_parameter_is_one_clear_line_and_status_2(args, name, capsys):
    assert main(["reference", *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("vrcosim: error:") and name in err[0]


def test_bad_config_files(tmp_path, capsys):
    missing = tmp_path / "missing.toml"
    assert main(["reference", "--config", str(missing)]) == 2
    assert "missing.toml" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text("[vehicle]\nm1 = 'heavy'\n")
    assert main(["reference", "--config", str(bad)]) == 2
    assert "m1" in capsys.readouterr().err
    wrong = tmp_path / "wrong.toml"
    wrong.write_text("[vehicle]\nE1 = 3e9\n")
    assert main(["reference", "--config", str(wrong)]) == 2
    err = capsys.readouterr().err
    assert "E1" in err and "[pavement]" in err
    broken = tmp_path / "broken.toml"
    broken.write_text("[vehicle\n")
    assert main(["reference", "--config", str(broken)]) == 2
    assert "not valid TOML" in capsys.readouterr().err


def test_user_toml_overrides_the_paper(tmp_path):
    from master.config import load_config
    user = tmp_path / "truck.toml"
    user.write_text("[vehicle]\nm1 = 20000.0\n[pavement]\nNM = 10\n")
    cfg = load_config(user, ["NN=3"])
    assert (cfg.vehicle.m1, cfg.pavement.NM, cfg.pavement.NN) == (20000.0, 10, 3)
    assert cfg.pavement.E1 == 2400e6


def test_dataclass_defaults_are_the_shipped_paper_config():
    """An FMU used alone gets the dataclass defaults, the CLI the TOML: one set."""
    import dataclasses
    from master.config import SECTIONS, load_config
    cfg = load_config()
    for section, cls in SECTIONS.items():
        assert dataclasses.asdict(getattr(cfg, section)) == dataclasses.asdict(cls()), section
