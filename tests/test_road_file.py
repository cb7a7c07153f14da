"""Measured road profiles from a file (road = 2, pavement_fmu/road.py
FileRoad, docs/MODEL.md section 2.2): the header and its units, the
interpolation, the refused files, the traverse, and a file written by
`vrcosim road` from an ISO road reproducing that road."""
import numpy as np
import pytest

from master.cli import main
from master.config import load_config
from pavement_fmu import IsoRoad, PavementParams, make_road
from pavement_fmu.road import ISO_CLASS_GD0, FileRoad, read_profile
from vrcommon.errors import ParameterError, SimulationError

SMALL = dict(NM=40, NN=8)
#: a short coupled run on a small plate (its traverse: x = 268.5 to 286.3 m)
SHORT = dict(SMALL, duration=0.3, preroll=1.0, run_in=0.0)


def write(path, text):
    path.write_text(text)
    return str(path)


def test_the_header_gives_columns_and_units(tmp_path):
    """mm and m are read to m; one elevation column is both tracks, two are
    left (tires 1, 2) and right (tires 3, 4); '#' lines before the header
    are comments. At the samples the profile is the file's numbers."""
    one = write(tmp_path / "one.csv", "# profiler A\nx [mm],z [mm]\n0,1.5\n100,-2\n250,3\n")
    x, tracks = read_profile(one, 0.25)
    np.testing.assert_array_equal(x, [0.0, 0.1, 0.25])
    np.testing.assert_array_equal(tracks, [[1.5e-3, -2e-3, 3e-3]] * 2)
    two = write(tmp_path / "two.csv", "x [m], left [m], right [mm]\n0,0.001,2\n0.2,0.002,-1\n"
                                      "0.3,0,0\n")
    road = make_road(PavementParams(**SMALL, road="file", road_file=two))
    np.testing.assert_array_equal(road.elevation([0.2, 0.0, 0.2, 0.3]), [0.002, 0.001, -1e-3, 0])


def test_the_spline_is_exact_for_a_cubic_with_its_slope():
    """Closed form: the not-a-knot cubic spline reproduces any cubic
    polynomial, so elevation and slope (the rate a tire sees over its speed)
    between unevenly spaced samples equal the polynomial's to round-off."""
    rng = np.random.default_rng(2)
    x = np.cumsum(rng.uniform(0.02, 0.2, 60))
    poly = np.polynomial.Polynomial([1e-3, 2e-3, -3e-4, 5e-5], domain=[0, 1], window=[0, 1])
    road = FileRoad(x, np.vstack([poly(x), -poly(x)]))
    at = rng.uniform(x[0], x[-1], (50, 4))
    for points in at:
        r, rate = road.rigid_surface(points, np.full(4, 10.0))
        sign = np.array([1, 1, -1, -1])
        np.testing.assert_allclose(r, sign * poly(points), rtol=0, atol=1e-15)
        np.testing.assert_allclose(rate, 10.0 * sign * poly.deriv()(points), rtol=0, atol=1e-13)


GOOD = "x [m],left [m],right [m]\n0,0,0\n0.1,0.001,0\n0.2,0,0.001\n"


@pytest.mark.parametrize("text, said", [
    (None, "no such file"),
    ("", "holds no header"),
    ("x,left,right\n0,0,0\n0.1,0,0\n", "is not 'name [unit]'"),
    ("x [m],left [in]\n0,0\n0.1,0\n", "unit 'in' is not one of m, mm"),
    ("y [m],left [m]\n0,0\n0.1,0\n", "it must be x, then one elevation column"),
    ("x [m],left [m]\n0,0\n", "1 data row(s)"),
    ("x [m],left [m]\n0,0\n0.1,nan\n0.2,0\n", "line 3: left = nan is not finite"),
    ("x [m],left [m]\n0,0\n0.1,\n", "line 3: '' is not a number"),
    ("x [m],left [m]\n0,0\n0.1,0,0\n", "line 3 has 3 fields"),
    ("x [m],left [m]\n0,0\n0.2,0\n0.1,0\n", "line 4: x = 0.1 m does not come after 0.2 m"),
    ("x [m],left [m]\n0,0\n0.2,0\n0.2,0\n", "x must increase strictly"),
    ("x [m],left [m]\n0,0\n0.1,0\n0.5,0\n0.6,0\n", "a gap between lines 3 and 4: x from 0.1 "
                                                   "to 0.5 m, more than road_file_max_spacing"),
])
def test_a_file_that_cannot_be_used_is_one_clear_error(tmp_path, text, said):
    path = str(tmp_path / "road.csv") if text is None else write(tmp_path / "road.csv", text)
    with pytest.raises(ParameterError) as info:
        PavementParams(road="file", road_file=path)
    assert said in str(info.value) and "\n" not in str(info.value)
    assert str(info.value).startswith(f"parameter road_file={path!r}: ")


def test_the_profile_must_cover_the_traverse(tmp_path):
    """The traverse is x0 - l2 - v preroll to x0 + l1 + v duration (the
    rear tire at the pre-roll's start, the front one at the end): 268.52 to
    286.29 m for the short run. A profile ending 0.01 m short is refused;
    a tire leaving the profile in a run is a SimulationError."""
    def profile(last):
        x = np.arange(268.5, last + 1e-9, 0.05)
        return write(tmp_path / f"p{last}.csv", "x [m],z [m]\n" + "".join(
            f"{v:.17g},0\n" for v in x))
    config = load_config(overrides=dict(SHORT, road="file", road_file=profile(286.3)))
    with pytest.raises(ParameterError, match=r"the run needs 268.52 to 286.39 m"):
        config.replace(duration=0.31)
    with pytest.raises(ParameterError, match="covers x = 268.5 to 286.25 m"):
        load_config(overrides=dict(SHORT, road="file", road_file=profile(286.25)))
    road = make_road(config.pavement)
    with pytest.raises(SimulationError, match="tire 3 at x = 286.4 m is off road_file"):
        road.rigid_surface([280.0, 280.0, 286.4, 280.0], np.zeros(4))


def test_relative_names_are_taken_from_the_toml_files_folder(tmp_path, monkeypatch):
    (tmp_path / "roads").mkdir()
    write(tmp_path / "roads" / "p.csv", "x [m],z [m]\n" + "".join(
        f"{v:.17g},0\n" for v in np.arange(260.0, 300.0, 0.1)))
    toml = tmp_path / "run.toml"
    toml.write_text('[pavement]\nroad = "file"\nroad_file = "roads/p.csv"\n')
    monkeypatch.chdir(tmp_path / "roads")
    from_toml = load_config(toml, dict(SHORT))
    from_set = load_config(overrides=dict(SHORT, road="file", road_file="p.csv"))
    assert from_toml.pavement.road_file == from_set.pavement.road_file == \
        str(tmp_path / "roads" / "p.csv")


def test_bad_road_input_on_the_command_line_is_one_line_and_status_2(tmp_path, capsys):
    nan = write(tmp_path / "nan.csv", "x [m],z [m]\n0,0\n0.1,nan\n")
    for settings, said in [(["road=iso8608", "road_class=9"], "road_class=9 is out of range"),
                           (["road=1", "road_Gd0=-1e-6"], "road_Gd0=-1e-06 is out of range"),
                           (["road=file", f"road_file={nan}"], "line 3: z = nan is not finite"),
                           (["road=file", f"road_file={tmp_path / 'none.csv'}"], "no such file")]:
        args = ["reference"] + [a for s in settings for a in ("--set", s)]
        assert main(args) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("vrcosim: error: ") and said in err[0]


@pytest.fixture(scope="module")
def iso_file(tmp_path_factory):
    """`vrcosim road` of a class C road at 0.01 m, the file a measured run reads."""
    out = tmp_path_factory.mktemp("road") / "iso.csv"
    assert main(["road", "--set", "road=iso8608", "--set", "road_class=3", "--set",
                 "road_seed=7", "--step", "0.01", "--out", str(out)]) == 0
    return str(out)


def test_a_file_written_by_vrcosim_road_reproduces_its_iso_road(iso_file):
    """Independent check of the file path: the cubic spline through the
    ISO profile's samples every 0.01 m against the ISO road's own
    interpolation (harmonics to 3 cycles/m: k h = 0.19 at the shortest
    wave, spline error O((k h)^4) on r and O((k h)^3) on the slope).
    Measured: r within 1.9e-6, slope within 5.9e-4 of their rms."""
    iso = IsoRoad(ISO_CLASS_GD0[3], 2.0, 0.01, 3.0, 7, 1200.0)
    road = make_road(PavementParams(road="file", road_file=iso_file))
    x = np.random.default_rng(1).uniform(0.0, 600.0, (2000, 4))
    r_iso, s_iso = np.array([iso._interpolate(p, [0, 0, 1, 1]) for p in x]).transpose(1, 0, 2)
    r_file, s_file = np.array([road._interpolate(p, [0, 0, 1, 1]) for p in x]).transpose(1, 0, 2)
    assert np.max(np.abs(r_file - r_iso)) < 4e-6 * np.std(r_iso)
    assert np.max(np.abs(s_file - s_iso)) < 1.5e-3 * np.std(s_iso)


def test_a_run_on_the_file_reproduces_the_run_on_the_iso_road(iso_file):
    """The reference solver on the ISO road and on the file written from it
    (short run, small plate): MA1 and MZr agree to the interpolation's
    error (measured: 2.6e-8 and 7.9e-7 relative)."""
    from master.reference import run_reference
    iso = load_config(overrides=dict(SHORT, road="iso8608", road_class=3, road_seed=7))
    measured = iso.replace(road="file", road_file=iso_file)
    (_, a), (_, b) = run_reference(iso), run_reference(measured)
    assert b["MA1"] == pytest.approx(a["MA1"], rel=1e-5)
    assert b["MZr"] == pytest.approx(a["MZr"], rel=1e-5)
    assert b["MA1"] != a["MA1"]          # the two runs did take different roads


# -- through Pavement.fmu ---------------------------------------------------------------------
FMI2_ERROR, FMI2_FATAL = 3, 4
#: contact points of the default vehicle at t = 0 (fmu_src/pavement_slave.py)
START_X = [283.29, 278.52, 283.29, 278.52]


def _started(inst, road_file, **parameters):
    inst.fmu.setupExperiment(startTime=0.0)
    inst.set(**SMALL, road=2, **parameters)
    inst.fmu.setString(inst.refs(["road_file"]), [road_file])
    inst.fmu.enterInitializationMode()
    return inst


@pytest.mark.fmu
def test_pavement_fmu_reads_its_profile_from_its_resources(tmp_path, iso_file):
    """`vrcosim build --set road=file --set road_file=F` puts F into
    resources/roads/; the FMU given the bare name starts on that profile
    (zc = r - w, against the model), and its state, String parameter
    included, serializes and comes back bitwise; a state of an instance
    with another road_file is refused."""
    from fmpy import extract
    from fmi_instance import Instance
    from pavement_fmu import Pavement
    out = tmp_path / "fmus"
    assert main(["build", "--out", str(out), "--set", "road=file",
                 "--set", f"road_file={iso_file}"]) == 0
    unzipped = extract(str(out / "Pavement.fmu"), str(tmp_path / "unzipped"))
    inst = _started(Instance(out / "Pavement.fmu", unzipped), "iso.csv")
    inst.fmu.exitInitializationMode()
    model = Pavement(PavementParams(**SMALL, road=2, road_file=iso_file))
    model.start(np.zeros(4), START_X, [10.1, 10.2, 13.9, 13.8])
    zc, _, _ = model.contact(START_X, [10.1, 10.2, 13.9, 13.8], np.zeros(4))
    np.testing.assert_array_equal(inst.tires("zc"), zc)
    inst.fmu.doStep(0.0, 2.5e-4)
    data = inst.fmu.serializeFMUstate(inst.fmu.getFMUstate())
    before = inst.outputs()
    inst.fmu.doStep(2.5e-4, 2.5e-4)
    inst.fmu.setFMUstate(inst.fmu.deSerializeFMUstate(data))
    np.testing.assert_array_equal(inst.outputs(), before)
    other = _started(Instance(out / "Pavement.fmu", unzipped, "other"), iso_file)
    other.fmu.exitInitializationMode()
    state = other.fmu.deSerializeFMUstate(data)
    assert other.failing("setFMUstate", state) == FMI2_ERROR
    assert "road_file = 'iso.csv' in the state" in other.log_text()
    for each in (inst, other):
        each.close()


@pytest.mark.fmu
def test_a_bad_profile_fails_pavement_fmu_with_fmi2error_and_the_message(instance, tmp_path):
    nan = write(tmp_path / "nan.csv", "x [m],z [m]\n0,0\n0.1,nan\n")
    inst = _started(instance("pavement"), nan)
    assert inst.failing("exitInitializationMode") == FMI2_ERROR
    assert f"parameter road_file={nan!r}: line 3: z = nan is not finite" in inst.log_text()
    for setting, said in [(dict(road_class=9), "parameter road_class=9 is out of range"),
                          (dict(road_Gd0=-1.0), "parameter road_Gd0=-1.0 is out of range")]:
        inst = instance("pavement").start(dict(SMALL, road=1, **setting), exit=False)
        assert inst.failing("exitInitializationMode") == FMI2_ERROR
        assert said in inst.log_text()
    # the FMU does not know the traverse: tires off the profile at the start
    # fail as tires off the plate do (fmi2Fatal, the message in the log)
    short = write(tmp_path / "short.csv", "x [m],z [m]\n0,0\n0.1,0\n")
    inst = _started(instance("pavement"), short)
    assert inst.failing("exitInitializationMode") == FMI2_FATAL
    assert "tire 1 at x = 283.29 m is off road_file" in inst.log_text()


@pytest.mark.fmu
def test_cosimulation_on_a_measured_road_reproduces_the_reference(fmu_dir, iso_file):
    """The master hands road_file to Pavement.fmu (an FMI String): the
    iterative scheme at H = dt reproduces the reference solver on the same
    file, as on the ISO road (tests/test_road.py)."""
    from master.cosim import run_cosim
    from master.reference import run_reference
    config = load_config(overrides=dict(SHORT, road="file", road_file=iso_file))
    reference, _ = run_reference(config)
    cosim, _ = run_cosim(config, "iterative", fmu_dir=fmu_dir)
    for column in ("ab", "w1", "Ft3"):
        scale = np.max(np.abs(reference[column]))
        assert np.max(np.abs(cosim[column] - reference[column])) < 1e-9 * scale, column
