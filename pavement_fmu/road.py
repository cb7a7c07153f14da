"""Road roughness: a property of the road surface, sampled at each tire.

Three kinds (pavement parameter ``road``): the paper's sinusoid
(:class:`RoadProfile`), a random profile of ISO 8608's displacement
spectrum (:class:`IsoRoad`) and a measured profile read from a CSV file
(:class:`FileRoad`). Each gives the elevation r (m, up positive) and slope
dr/dx at the four tires; the rate a tire sees is the slope times its speed.
docs/MODEL.md section 2 has the choices.
"""
import csv
import functools
import math
import os

import numpy as np

from vrcommon.errors import ParameterError, SimulationError

#: values of the pavement parameter ``road``
SINE, ISO8608, FILE = 0, 1, 2
#: the words ``road`` may also be given as (TOML, --set)
ROAD_NAMES = {"sine": SINE, "iso8608": ISO8608, "file": FILE}
#: ISO 8608 classes A..H: geometric mean of the displacement PSD Gd(n0) at
#: n0 = 0.1 cycles/m (m^3); the class band is a factor 2 either side
ISO_CLASS_GD0 = {k + 1: 16e-6 * 4.0 ** k for k in range(8)}
ISO_CLASS_NAMES = "ABCDEFGH"
#: reference spatial frequency of ISO 8608 (cycles/m)
ISO_N0 = 0.1
#: wheel track of each tire (1, 2 on one side, 3, 4 on the other)
TRACK_OF_TIRE = np.array([0, 0, 1, 1])


def tracks_of(x):
    """The wheel track (0, 1) of each tire at the positions x: TRACK_OF_TIRE
    per vehicle of four tires (tire 4 k + i is tire i of vehicle k)."""
    count = len(x)
    return TRACK_OF_TIRE if count == 4 else np.tile(TRACK_OF_TIRE, count // 4)


class RoadProfile:
    """Sinusoidal profile r(x) = A_r sin(2 pi x / L0) (m, up positive).

    Parameters
    ----------
    A_r : amplitude (m); L0 : wavelength (m)
    paper_phase : rear tires (2 and 4) sample the profile l1 + l2 *ahead* of
        their front tire (1 and 3), as the paper's r2 = A sin(2 pi (v t + l1 +
        l2) / L0) does; False samples each tire's own position.
    """

    def __init__(self, A_r, L0, paper_phase=False):
        self.amplitude = A_r
        self.wavenumber = 2.0 * np.pi / L0
        self.paper_phase = paper_phase

    @classmethod
    def from_params(cls, params):
        return cls(params.A_r, params.L0, params.paper_phase)

    def sample_positions(self, x):
        """Where each tire samples the profile (m), four per vehicle."""
        x = np.asarray(x, dtype=float)
        if not self.paper_phase:
            return x
        per_vehicle = x.reshape(-1, 4)
        xs = per_vehicle.copy()
        xs[:, [1, 3]] = 2.0 * per_vehicle[:, [0, 2]] - per_vehicle[:, [1, 3]]
        return xs.ravel()

    def elevation(self, x):
        """r at the tires (m)."""
        return self.amplitude * np.sin(self.wavenumber * self.sample_positions(x))

    def track_elevation(self, x, track):
        """r (m) at positions x (m) along a wheel track (the same on both)."""
        return self.amplitude * np.sin(self.wavenumber * np.atleast_1d(np.asarray(x, float)))

    def slope(self, x):
        """dr/dx at the tires (1)."""
        return self.amplitude * self.wavenumber * np.cos(self.wavenumber * self.sample_positions(x))

    def rigid_surface(self, x, vx):
        """Surface of the undeformed road at the tires: r (m) and dr/dt (m/s)
        for tires moving at vx (m/s)."""
        return self.elevation(x), self.slope(x) * np.asarray(vx, dtype=float)


def hermite(t, h, r0, r1, s0, s1):
    """The cubic Hermite interpolant on a cell of length h (m) with values
    r0, r1 (m) and slopes s0, s1 (1) at its ends, at the fractions t in
    [0, 1] of the cell: (r in m, dr/dx). Arrays broadcast."""
    d0, d1 = s0 * h, s1 * h
    t2, t3 = t * t, t * t * t
    r = ((2 * t3 - 3 * t2 + 1) * r0 + (t3 - 2 * t2 + t) * d0 + (-2 * t3 + 3 * t2) * r1
         + (t3 - t2) * d1)
    slope = ((6 * t2 - 6 * t) * (r0 - r1) + (3 * t2 - 4 * t + 1) * d0
             + (3 * t2 - 2 * t) * d1) / h
    return r, slope


def iso_level(params):
    """Gd(n0) (m^3) of the configured ISO road: ``road_Gd0`` when set (> 0),
    else the geometric mean of class ``road_class``."""
    return params.road_Gd0 if params.road_Gd0 > 0 else ISO_CLASS_GD0[params.road_class]


def iso_psd(n, level, waviness):
    """ISO 8608 displacement PSD Gd(n) = Gd(n0) (n / n0)^-w (m^3), n in cycles/m."""
    return level * (np.asarray(n, dtype=float) / ISO_N0) ** (-waviness)


class InterpolatedRoad:
    """What a profile held as samples gives the pavement; a subclass
    provides ``_interpolate(x, tracks) -> (r in m, dr/dx)`` at positions x
    (m) on the wheel tracks ``tracks`` (0 or 1 each)."""

    def track_elevation(self, x, track):
        """r (m) along one wheel track (0 or 1) at the positions x (m)."""
        x = np.atleast_1d(np.asarray(x, dtype=float))
        return self._interpolate(x, np.full(x.size, track))[0]

    def elevation(self, x):
        """r at the tires (m), four per vehicle."""
        return self._interpolate(x, tracks_of(x))[0]

    def slope(self, x):
        """dr/dx at the tires (1), four per vehicle."""
        return self._interpolate(x, tracks_of(x))[1]

    def rigid_surface(self, x, vx):
        """r (m) and dr/dt (m/s) at the tires moving at vx (m/s)."""
        r, slope = self._interpolate(x, tracks_of(x))
        return r, slope * np.asarray(vx, dtype=float)


class IsoRoad(InterpolatedRoad):
    """Random profile of ISO 8608's displacement spectrum by harmonic
    superposition (docs/MODEL.md section 2):

        r(x) = sum_k A_k cos(2 pi n_k x + phase_k),  A_k = sqrt(2 Gd(n_k) dn),

    at the frequencies n_k = k / period inside [n_min, n_max] (cycles/m),
    dn = 1 / period, so the profile repeats after ``period`` m; the phases
    are uniform on [0, 2 pi) from numpy's PCG64 generator seeded with
    ``seed`` (the same numbers on every platform). Each wheel track has its
    own phases when ``independent_tracks``, else both are one profile.

    Because the frequencies are multiples of 1 / period, r and dr/dx on a
    grid of 2^p points over the period are one inverse FFT each; between
    the grid points (at most GRID_STEP apart) r is the cubic Hermite
    interpolant of r and dr/dx there, so a step costs the same whatever the
    number of harmonics. ``exact_elevation`` sums the harmonics directly.

    Parameters
    ----------
    level : float
        Gd(n0) at n0 = 0.1 cycles/m (m^3).
    waviness : float
        Exponent w of Gd(n) = Gd(n0) (n / n0)^-w.
    n_min, n_max : float
        Band of spatial frequencies (cycles/m).
    seed : int
    period : float
        Length after which the profile repeats (m).
    independent_tracks : bool
    """

    #: largest spacing of the interpolation grid (m): the shortest wave of
    #: the default band (0.33 m) then has 16 points, and the interpolant is
    #: within about 1e-4 of that wave's amplitude (2e-6 of the profile's rms)
    GRID_STEP = 0.02

    def __init__(self, level, waviness, n_min, n_max, seed, period, independent_tracks=True):
        first, last = max(1, int(np.ceil(n_min * period))), int(np.floor(n_max * period))
        if last < first:
            raise ParameterError(f"the ISO band {n_min}..{n_max} cycles/m holds no multiple "
                                 f"of 1 / road_period = {1 / period:.3g} cycles/m")
        self.period = float(period)
        self.harmonics = np.arange(first, last + 1)
        self.frequencies = self.harmonics / self.period                    # cycles/m
        self.amplitudes = np.sqrt(2.0 * iso_psd(self.frequencies, level, waviness) / period)
        rng = np.random.Generator(np.random.PCG64(seed))
        phases = rng.uniform(0.0, 2.0 * np.pi, size=(2, self.harmonics.size))
        #: phases per track (2, K); identical tracks share the first row
        self.phases = phases if independent_tracks else phases[[0, 0]]
        self._omega = 2.0 * np.pi * self.frequencies                        # rad/m
        points = 1 << int(np.ceil(np.log2(max(self.period / self.GRID_STEP, 2 * last + 2))))
        self.grid_step = self.period / points
        spectrum = np.zeros((2, points), dtype=complex)
        spectrum[:, self.harmonics] = self.amplitudes * np.exp(1j * self.phases)
        # r_j = Re sum_k A_k exp(i (2 pi k j / N + phase_k)) = Re(N ifft(c))_j
        self._r = (np.fft.ifft(spectrum, axis=1) * points).real                # (2, N) m
        self._slope = (np.fft.ifft(spectrum * (1j * 2.0 * np.pi / self.period)
                                   * np.arange(points), axis=1) * points).real  # (2, N)

    @classmethod
    def from_params(cls, params):
        return cls(iso_level(params), params.road_waviness, params.road_n_min,
                   params.road_n_max, params.road_seed, params.road_period,
                   params.road_independent_tracks)

    def _interpolate(self, x, tracks):
        """(r, dr/dx) at positions x (m) on the given tracks, cubic Hermite."""
        u = np.asarray(x, dtype=float) / self.grid_step
        cell = np.floor(u)
        i = cell.astype(np.int64) % self._r.shape[1]
        j = (i + 1) % self._r.shape[1]
        return hermite(u - cell, self.grid_step, self._r[tracks, i], self._r[tracks, j],
                       self._slope[tracks, i], self._slope[tracks, j])

    def exact_elevation(self, x, track):
        """r (m) along one track by the direct sum of the harmonics."""
        x = np.atleast_1d(np.asarray(x, dtype=float))
        return np.cos(np.outer(x, self._omega) + self.phases[track]) @ self.amplitudes

    def variance(self):
        """sum A_k^2 / 2 (m^2): the profile's mean square over a period."""
        return 0.5 * float(np.sum(self.amplitudes ** 2))


#: units a profile file's header may give a column in, and their size (m)
FILE_UNITS = {"m": 1.0, "mm": 1e-3}


def _file_error(path, message):
    return ParameterError(f"parameter road_file={str(path)!r}: {message}")


def _header_column(field, path):
    """('name', metres per unit) of a header field ``name [unit]``."""
    name, bracket, rest = field.strip().partition("[")
    unit, closing, tail = rest.partition("]")
    if not bracket or not closing or tail.strip() or not name.strip():
        raise _file_error(path, f"header field {field.strip()!r} is not 'name [unit]' (the "
                                f"header is e.g. 'x [m],left [m],right [m]')")
    if unit.strip() not in FILE_UNITS:
        raise _file_error(path, f"header field {field.strip()!r}: unit {unit.strip()!r} is "
                                f"not one of {', '.join(FILE_UNITS)}")
    return name.strip(), FILE_UNITS[unit.strip()]


@functools.lru_cache(maxsize=8)
def _read_profile(path, _mtime_ns, _size, max_spacing):
    """read_profile's work, cached by the file's absolute path, time and size."""
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            lines = list(enumerate(csv.reader(fh), start=1))
    except FileNotFoundError:
        raise _file_error(path, "no such file") from None
    except UnicodeDecodeError:
        raise _file_error(path, "not a UTF-8 text file") from None
    except (OSError, csv.Error) as exc:
        raise _file_error(path, f"cannot be read ({getattr(exc, 'strerror', None) or exc})") \
            from None
    rows = [(n, fields) for n, fields in lines
            if fields and any(f.strip() for f in fields) and not fields[0].lstrip().startswith("#")]
    if not rows:
        raise _file_error(path, "the file holds no header (e.g. 'x [m],left [m],right [m]')")
    (_, header), data = rows[0], rows[1:]
    columns = [_header_column(field, path) for field in header]
    if columns[0][0] != "x" or len(columns) not in (2, 3):
        raise _file_error(path, f"the header names {len(columns)} columns "
                                f"{[name for name, _ in columns]}: it must be x, then one "
                                "elevation column (both wheel tracks) or two (left: tires "
                                "1-2, right: tires 3-4)")
    if len(data) < 2:
        raise _file_error(path, f"{len(data)} data row(s); a profile needs at least two")
    values = np.empty((len(data), len(columns)))
    for k, (n, fields) in enumerate(data):
        if len(fields) != len(columns):
            raise _file_error(path, f"line {n} has {len(fields)} fields, the header "
                                    f"{len(columns)}")
        for c, field in enumerate(fields):
            try:
                value = float(field)
            except ValueError:
                raise _file_error(path, f"line {n}: {field.strip()!r} is not a number") from None
            if not math.isfinite(value):
                raise _file_error(path, f"line {n}: {columns[c][0]} = {field.strip()} is not "
                                        "finite")
            values[k, c] = value
    values *= [scale for _, scale in columns]
    x = values[:, 0]
    step = np.diff(x)
    if not (step > 0).all():
        k = int(np.flatnonzero(step <= 0)[0])
        raise _file_error(path, f"line {data[k + 1][0]}: x = {x[k + 1]:.9g} m does not come "
                                f"after {x[k]:.9g} m (x must increase strictly)")
    if (step > max_spacing).any():
        k = int(np.argmax(step > max_spacing))
        raise _file_error(path, f"a gap between lines {data[k][0]} and {data[k + 1][0]}: x "
                                f"from {x[k]:.9g} to {x[k + 1]:.9g} m, more than "
                                f"road_file_max_spacing = {max_spacing:g} m")
    tracks = values[:, [1, 1]] if len(columns) == 2 else values[:, 1:]
    x.setflags(write=False)
    tracks = np.ascontiguousarray(tracks.T)
    tracks.setflags(write=False)
    return x, tracks


def read_profile(path, max_spacing):
    """A measured profile from the CSV file ``path`` (docs/MODEL.md section
    2.2): x (m, increasing, spaced at most ``max_spacing`` m) and the
    elevation of each wheel track, shape (2, n) (m; one column in the file
    gives both tracks). Read once per (path, modification time, size).
    Raises ParameterError naming the file and what is wrong with it."""
    path = os.fspath(path)
    if not path:
        raise _file_error(path, "road = 2 (file) needs a file name")
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise _file_error(path, "no such file") from None
    except OSError as exc:
        raise _file_error(path, f"cannot be read ({exc.strerror or exc})") from None
    return _read_profile(os.path.abspath(path), st.st_mtime_ns, st.st_size, float(max_spacing))


class FileRoad(InterpolatedRoad):
    """A measured profile (docs/MODEL.md section 2.2): the not-a-knot cubic
    spline through the samples of each wheel track, evaluated as the cubic
    Hermite interpolant of the samples and the spline's slopes there (which
    is the spline itself), so elevation and slope are continuous (C2 and C1)
    and the rate a tire sees has no jumps at the samples.

    Parameters
    ----------
    x : array (n,)
        Sample positions (m), increasing.
    tracks : array (2, n)
        Elevation (m, up positive) of track 1 (tires 1, 2) and 2 (tires 3, 4).
    name : str
        What the profile is called in errors (the file).
    """

    def __init__(self, x, tracks, name="the road profile"):
        from scipy.interpolate import CubicSpline
        self.x = np.asarray(x, dtype=float)
        self._r = np.asarray(tracks, dtype=float)
        self._slope = CubicSpline(self.x, self._r, axis=1)(self.x, 1)
        self.start, self.stop = float(self.x[0]), float(self.x[-1])
        self.name = name

    @classmethod
    def from_params(cls, params):
        x, tracks = read_profile(params.road_file, params.road_file_max_spacing)
        return cls(x, tracks, f"road_file {params.road_file!r}")

    def _interpolate(self, x, tracks):
        x = np.asarray(x, dtype=float)
        # NaN fails both comparisons
        if not (x.min() >= self.start and x.max() <= self.stop):
            bad = np.flatnonzero(~((x >= self.start) & (x <= self.stop)))[0]
            raise SimulationError(f"tire {bad + 1} at x = {x[bad]:.6g} m is off {self.name}, "
                                  f"which covers x = {self.start:.6g} to {self.stop:.6g} m")
        i = np.minimum(np.searchsorted(self.x, x, side="right") - 1, self.x.size - 2)
        h = self.x[i + 1] - self.x[i]
        return hermite((x - self.x[i]) / h, h, self._r[tracks, i], self._r[tracks, i + 1],
                       self._slope[tracks, i], self._slope[tracks, i + 1])



#: spacing of the table ``road_table`` writes (m)
TABLE_STEP = 0.05


def road_table(params, start=0.0, stop=None, step=TABLE_STEP):
    """The profile a run would use: (x, r_track1, r_track2) in m, x from
    ``start`` to ``stop`` (default: the plate, 0 to L) every ``step`` m,
    within a measured profile's own extent; track 1 carries tires 1-2
    (left), track 2 tires 3-4 (right)."""
    road = make_road(params)
    stop = params.L if stop is None else stop
    if isinstance(road, FileRoad):
        start, stop = max(start, road.start), min(stop, road.stop)
    x = start + step * np.arange(int(np.floor((stop - start) / step * (1 + 1e-12))) + 1)
    return x, road.track_elevation(x, 0), road.track_elevation(x, 1)


def make_road(params):
    """The road of a PavementParams (its ``road`` kind)."""
    if params.road == ISO8608:
        return IsoRoad.from_params(params)
    if params.road == FILE:
        return FileRoad.from_params(params)
    return RoadProfile.from_params(params)


#: most harmonics an ISO profile may have (each costs two sines a tire a step)
MAX_HARMONICS = 100_000


def check_road(params):
    """Raise ParameterError for road settings that do not fit together, or
    a profile file that cannot be used (read here, and kept)."""
    if params.road == FILE:
        read_profile(params.road_file, params.road_file_max_spacing)
    if params.road != ISO8608:
        return
    if not params.road_n_min < params.road_n_max:
        raise ParameterError(f"parameters road_n_min={params.road_n_min!r} and road_n_max="
                             f"{params.road_n_max!r}: the band needs road_n_min < road_n_max "
                             f"(cycles/m)")
    count = (params.road_n_max - params.road_n_min) * params.road_period
    if count > MAX_HARMONICS:
        raise ParameterError(f"parameters road_period={params.road_period!r} m over the band "
                             f"{params.road_n_min!r}..{params.road_n_max!r} cycles/m give "
                             f"{count:.0f} harmonics, more than {MAX_HARMONICS}: shorten the "
                             f"period or the band")
