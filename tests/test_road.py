"""ISO 8608 random road profiles (pavement_fmu/road.py, docs/MODEL.md section 2)."""
import numpy as np
import pytest
from scipy.signal import welch

from pavement_fmu import IsoRoad, Pavement, PavementParams
from pavement_fmu.road import ISO_CLASS_GD0, ISO_N0, iso_psd
from vrcommon.errors import ParameterError

CLASS_C = ISO_CLASS_GD0[3]


def road(seed=1, level=CLASS_C, **kw):
    return IsoRoad(level, kw.pop("waviness", 2.0), kw.pop("n_min", 0.01), kw.pop("n_max", 3.0),
                   seed, kw.pop("period", 1200.0), **kw)


def test_class_levels_are_iso_8608s():
    """ISO 8608, Table 1: geometric means of Gd(n0) from 16e-6 m^3 (A) to
    262144e-6 m^3 (H), a factor 4 per class."""
    assert ISO_CLASS_GD0[1] == 16e-6 and ISO_CLASS_GD0[8] == pytest.approx(262144e-6)
    assert ISO_CLASS_GD0[3] == pytest.approx(256e-6)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_welch_psd_matches_the_class_level_to_its_statistical_error(seed):
    """Welch's estimate over one period (1200 m, 2048-point segments of
    102.4 m, 50 % overlap: 22 segments) has a relative standard error of
    about 1/sqrt(15) a bin; averaged over the m bins of an octave,
    0.26 / sqrt(m). Each octave's mean must lie within three of those of
    Gd(n) averaged the same way, and at n0 inside the class band
    [Gd0 / 2, 2 Gd0]."""
    profile = road(seed)
    dx = 0.05
    z = profile.track_elevation(np.arange(0.0, 1200.0, dx), 0)
    f, P = welch(z, fs=1.0 / dx, nperseg=2048)
    for low in (0.05, 0.1, 0.2, 0.4, 0.8):
        band = (f >= low) & (f < 2 * low)
        ratio = np.mean(P[band]) / np.mean(iso_psd(f[band], CLASS_C, 2.0))
        assert ratio == pytest.approx(1.0, abs=3 * 0.26 / np.sqrt(band.sum())), low
    near_n0 = (f >= ISO_N0 / np.sqrt(2)) & (f < ISO_N0 * np.sqrt(2))
    assert CLASS_C / 2 < np.mean(P[near_n0] * (f[near_n0] / ISO_N0) ** 2) < 2 * CLASS_C


def test_variance_is_the_psds_integral_over_the_band():
    """Closed form: int Gd0 (n/n0)^-2 dn over the harmonics' bins
    [n_first - dn/2, n_last + dn/2] = Gd0 n0^2 (1/a - 1/b). The harmonic sum
    is its midpoint rule, short of it by (dn^2 / 24) (f'(b) - f'(a)) to
    leading order, 5.8e-4 of it here (dn = 1/1200, a = 0.01 cycles/m); and
    the sampled profile's mean square over the period equals the sum
    (discrete orthogonality)."""
    profile = road()
    dn = 1.0 / profile.period
    a, b = profile.frequencies[0] - dn / 2, profile.frequencies[-1] + dn / 2
    integral = CLASS_C * ISO_N0 ** 2 * (1 / a - 1 / b)
    midpoint_error = dn ** 2 / 12 * (a ** -3 - b ** -3) / (1 / a - 1 / b)
    assert 1 - profile.variance() / integral == pytest.approx(midpoint_error, rel=0.02)
    x = np.arange(0.0, 1200.0, 0.05)
    assert np.mean(profile.exact_elevation(x, 1) ** 2) == pytest.approx(profile.variance(),
                                                                         rel=1e-10)


def test_the_seed_fixes_the_profile_and_the_tracks_are_as_chosen():
    x = np.linspace(-300.0, 900.0, 501)
    one, again, other = road(5), road(5), road(6)
    assert np.array_equal(one.track_elevation(x, 0), again.track_elevation(x, 0))
    assert not np.allclose(one.track_elevation(x, 0), other.track_elevation(x, 0))
    # independent tracks: uncorrelated over a period; identical: equal
    grid = np.arange(0.0, 1200.0, 0.05)
    left, right = one.exact_elevation(grid, 0), one.exact_elevation(grid, 1)
    assert abs(np.corrcoef(left, right)[0, 1]) < 0.1
    same = road(5, independent_tracks=False)
    assert np.array_equal(same.track_elevation(x, 0), same.track_elevation(x, 1))


def test_interpolated_profile_and_slope_match_the_direct_sum():
    """The FFT grid and Hermite interpolation against the harmonics summed
    directly, at random points: elevation within 1e-5 of the rms, slope
    within 2e-3 of the slope's rms (IsoRoad.GRID_STEP)."""
    profile = road(3)
    x = np.random.default_rng(0).uniform(-500.0, 1500.0, 3000)
    exact = profile.exact_elevation(x, 0)
    ours = profile.track_elevation(x, 0)
    assert np.max(np.abs(ours - exact)) < 1e-5 * np.sqrt(profile.variance())
    h = 1e-5
    slope = (profile.exact_elevation(x + h, 0) - profile.exact_elevation(x - h, 0)) / (2 * h)
    _, interpolated = profile._interpolate(x, np.zeros(x.size, dtype=int))
    assert np.max(np.abs(interpolated - slope)) < 2e-3 * np.std(slope)


def test_the_pavement_takes_its_road_from_the_parameters():
    params = PavementParams(NM=4, NN=2, road=1, road_class=2, road_seed=9)
    x, y, vx = np.array([283.3, 278.5, 283.3, 278.5]), np.array([10.1, 10.2, 13.9, 13.8]), \
        np.full(4, 30.0)
    zc, vzc, w = Pavement(params).contact(x, y, vx)
    profile = IsoRoad(ISO_CLASS_GD0[2], 2.0, 0.01, 3.0, 9, 1200.0)
    r, rate = profile.rigid_surface(x, vx)
    np.testing.assert_array_equal(zc, r - w)
    np.testing.assert_array_equal(vzc, rate)          # at rest: dw/dt = 0


@pytest.mark.parametrize("settings, said", [
    (dict(road_class=9), "road_class=9 is out of range"),
    (dict(road_n_min=2.0, road_n_max=1.0), "road_n_min < road_n_max"),
    (dict(road_period=1e6), "more than 100000"),
    (dict(road_Gd0=-1.0), "road_Gd0=-1.0 is out of range"),
])
def test_bad_road_settings_are_one_clear_error(settings, said):
    with pytest.raises(ParameterError, match=said):
        PavementParams(road=1, **settings)


def test_road_command_writes_the_profile_a_run_uses(tmp_path):
    """`vrcosim road` writes x and one column per wheel track, the same
    numbers the pavement model samples, and the PSD figure."""
    import subprocess
    import sys
    from pathlib import Path
    vrcosim = str(Path(sys.executable).parent / "vrcosim")
    done = subprocess.run([vrcosim, "road", "--set", "road=1", "--set", "road_class=2",
                           "--set", "road_seed=4", "--out", "road.csv", "--plot", "road.png"],
                          cwd=tmp_path, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    header = (tmp_path / "road.csv").read_text().splitlines()[0]
    assert header == "x [m],left [m],right [m]"        # a road_file (road = 2) as it is
    table = np.loadtxt(tmp_path / "road.csv", delimiter=",", skiprows=1)
    # the default run's traverse (x = 158.5 to 323.3 m) lies on the plate
    assert table[0, 0] == 0.0 and table[-1, 0] == pytest.approx(PavementParams().L)
    profile = IsoRoad(ISO_CLASS_GD0[2], 2.0, 0.01, 3.0, 4, 1200.0)
    np.testing.assert_array_equal(table[:, 2], profile.track_elevation(table[:, 0], 1))
    assert (tmp_path / "road.png").read_bytes().startswith(b"\x89PNG")
    bad = subprocess.run([vrcosim, "road", "--set", "road=1", "--set", "road_n_max=0.005",
                          "--out", "bad.csv"], cwd=tmp_path, capture_output=True, text=True)
    assert bad.returncode == 2 and "road_n_min < road_n_max" in bad.stderr
    assert "Traceback" not in bad.stderr and not (tmp_path / "bad.csv").exists()


@pytest.mark.fmu
def test_cosimulation_on_an_iso_road_reproduces_the_reference(fmu_dir):
    """Pavement.fmu builds the same profile from its parameters: the
    iterative scheme at H = dt reproduces the reference solver (measured:
    1e-15 on ab, 2e-14 on w1, of their largest values; the scheme's own
    tolerance is 1e-10, README "Command line")."""
    from master.config import load_config
    from master.cosim import run_cosim
    from master.reference import run_reference
    config = load_config(overrides=dict(NM=40, NN=8, duration=0.3, preroll=1.0, run_in=0.0,
                                        road=1, road_class=3, dt=2.5e-4))
    reference, _ = run_reference(config)
    cosim, _ = run_cosim(config, "iterative", fmu_dir=fmu_dir)
    for column in ("ab", "w1", "Ft3"):
        scale = np.max(np.abs(reference[column]))
        assert np.max(np.abs(cosim[column] - reference[column])) < 1e-9 * scale, column
