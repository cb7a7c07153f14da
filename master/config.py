"""Configuration: the paper's TOML, a user's TOML, and ``--set`` overrides.

One flat name space: every parameter name is unique across the sections
[vehicle], [pavement] and [simulation], so ``--set E1=3e9`` needs no section.

Several vehicles on one pavement (a convoy): a ``[[vehicle]]`` array of
tables instead of the ``[vehicle]`` table, one entry per vehicle, each
overriding the paper's truck (and the [vehicle] values of the files read
before it); a ``--set`` of a vehicle parameter then sets it for every
vehicle.
"""
import dataclasses
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vrcommon.errors import ConfigError, ParameterError
from vrcommon.params import build, field_specs, spec, validate
from vehicle_fmu.params import VehicleParams
from pavement_fmu.params import PavementParams
from pavement_fmu.road import FILE, read_profile

PAPER_CONFIG = Path(__file__).parent / "data" / "paper.toml"


@dataclass(frozen=True)
class SimulationParams:
    dt: float = spec(5e-4, "s", "time step of the reference solver (the default "
                     "communication step of the co-simulation)", low=0.0, low_open=True)
    duration: float = spec(4.0, "s", "simulated time", low=0.0, low_open=True)
    run_in: float = spec(0.5, "s", "MA1 and MZr are taken over [run_in, duration]", low=0.0)
    preroll: float = spec(12.0, "s", "the vehicle first runs alone on the rigid rough road "
                          "for this long, ending where the coupled run starts (0: start at "
                          "rest in static equilibrium on the road)", low=0.0)

    strain_line: bool = spec(True, "", "with strain_points = 0, place the line of strain output "
                             "points for the fatigue damage on tire 1's wheel path, every "
                             "0.1 m over the stretch that both axles cross whole between run_in "
                             "and duration (master.config.with_strain_line)", kind=bool)

    def __post_init__(self):
        validate(self)
        if self.run_in >= self.duration:
            raise ParameterError(f"parameter run_in={self.run_in!r} is out of range: must be "
                                 f"< duration={self.duration!r} s")


#: a duration within this fraction of a step of a whole number of steps is
#: taken as that number (decimal durations and steps are not exact binary)
STEP_ROUNDING = 1e-6


def step_count(duration, step, name="dt"):
    """The number of steps of ``step`` (s) in ``duration`` (s). A duration
    that is not a whole number of steps is refused rather than run to another
    end time: the run would end at n*step, not where the user asked."""
    count = round(duration / step)
    if count < 1 or abs(count * step - duration) > STEP_ROUNDING * step:
        whole = max(1, count) * step
        raise ParameterError(f"parameter {name}={step!r} s does not divide duration="
                             f"{duration!r} s ({duration / step:.6g} steps): choose a duration "
                             f"that is a whole number of steps, e.g. {whole:.9g} s")
    return int(count)


#: the automatic line of strain points: its spacing (m) and how far (m) it
#: stays from where the front tire is at run_in and the rear tire at the end
#: (about seven characteristic lengths (D/K)^(1/4) of the paper's plate: at 2 m
#: the static-load damage still fell over the line's last metre)
STRAIN_LINE_SPACING = 0.1
STRAIN_LINE_MARGIN = 3.5


def with_strain_line(config):
    """``config`` with the automatic line of strain output points
    (``strain_line``, when ``strain`` is on and ``strain_points`` is 0): tire 1's track y0 - df,
    from the front axle's position at run_in to the rear axle's at the end,
    STRAIN_LINE_MARGIN inside both, every STRAIN_LINE_SPACING; unchanged
    when that stretch is shorter than the spacing or off the plate."""
    veh, pav, sim = config.vehicle, config.pavement, config.simulation
    if pav.strain_points or not sim.strain_line or not pav.strain:
        return config
    start = veh.x0 + veh.l1 + veh.v * sim.run_in + STRAIN_LINE_MARGIN
    end = veh.x0 - veh.l2 + veh.v * sim.duration - STRAIN_LINE_MARGIN
    y = veh.y0 - veh.df
    if end - start < STRAIN_LINE_SPACING or start < 0 or end > pav.L or not 0 <= y <= pav.B:
        return config
    count = int(np.floor((end - start) / STRAIN_LINE_SPACING + 1e-9)) + 1
    return dataclasses.replace(config, pavement=dataclasses.replace(
        pav, strain_points=count, strain_x0=start,
        strain_x1=start + (count - 1) * STRAIN_LINE_SPACING, strain_y=y))


SECTIONS = {"vehicle": VehicleParams, "pavement": PavementParams, "simulation": SimulationParams}
#: parameter name -> section
SECTION_OF = {name: section for section, cls in SECTIONS.items() for name in field_specs(cls)}


def traverse(vehicle, simulation):
    """(first, last) x (m) a tire reaches: from the rear tire at the start
    of the pre-roll to the front tire at the end of the run,
    x0 - l2 - v preroll to x0 + l1 + v duration."""
    return (vehicle.x0 - vehicle.l2 - vehicle.v * simulation.preroll,
            vehicle.x0 + vehicle.l1 + vehicle.v * simulation.duration)


def check_traverse(config):
    """Raise ParameterError when a measured profile (road = 2) does not
    cover the vehicles' traverse (:func:`traverse`)."""
    pavement = config.pavement
    if pavement.road != FILE:
        return
    x, _ = read_profile(pavement.road_file, pavement.road_file_max_spacing)
    ends = [traverse(vehicle, config.simulation) for vehicle in config.vehicles]
    first, last = min(e[0] for e in ends), max(e[1] for e in ends)
    if first < x[0] or last > x[-1]:
        raise ParameterError(
            f"parameter road_file={pavement.road_file!r}: the profile covers x = {x[0]:.6g} "
            f"to {x[-1]:.6g} m, the run needs {first:.6g} to {last:.6g} m (x0 - l2 - v "
            "preroll to x0 + l1 + v duration)")


def footprint(vehicle, t):
    """(x, y) ranges (m) of the vehicle's tires at t (s): ((rear, front), (right
    edge, left edge)), x0 - l2 + v t to x0 + l1 + v t and y0 -+ the wider
    half track."""
    half = max(vehicle.df, vehicle.dr)
    return ((vehicle.x0 - vehicle.l2 + vehicle.v * t, vehicle.x0 + vehicle.l1 + vehicle.v * t),
            (vehicle.y0 - half, vehicle.y0 + half))


def check_convoy(vehicles, pavement, simulation):
    """Raise ParameterError when a vehicle of a convoy has a tire off the
    plate at the start or the end of the run, or two vehicles' footprints
    (:func:`footprint`) overlap at some time of the run (the gaps between
    them are linear in t, so the closest approach is at an end of the run
    or where the two gaps are equal), or strain is asked for."""
    duration = simulation.duration
    for k, vehicle in enumerate(vehicles, 1):
        for t in (0.0, duration):
            (rear, front), (right, left) = footprint(vehicle, t)
            if rear < 0 or front > pavement.L or right < 0 or left > pavement.B:
                raise ParameterError(
                    f"vehicle {k} is off the plate at t = {t:g} s: its tires span x = "
                    f"{rear:.6g} to {front:.6g} m, y = {right:.6g} to {left:.6g} m, the plate "
                    f"[0, {pavement.L:g}] x [0, {pavement.B:g}] m")
    for i, a in enumerate(vehicles):
        for j in range(i + 1, len(vehicles)):
            b = vehicles[j]
            (_, (ra, la)), (_, (rb, lb)) = footprint(a, 0.0), footprint(b, 0.0)
            if la <= rb or lb <= ra:
                continue                          # side by side in two lanes
            # gap_ab(t) = front of b - rear of a, gap_ba likewise: overlap
            # while both are positive
            (a0, a1), (b0, b1) = footprint(a, 0.0)[0], footprint(b, 0.0)[0]
            times = [0.0, duration]
            if a.v != b.v:
                # gap_ab = (b1 - a0) + (b.v - a.v) t equals gap_ba = (a1 - b0) + (a.v - b.v) t
                meet = ((a1 - b0) - (b1 - a0)) / (2.0 * (b.v - a.v))
                if 0.0 < meet < duration:
                    times.append(meet)
            for t in times:
                dv = (b.v - a.v) * t
                if min(b1 - a0 + dv, a1 - b0 - dv) > 0.0:
                    raise ParameterError(f"vehicles {i + 1} and {j + 1} overlap at t = {t:.6g} s "
                                         "(their tires' rectangles on the plate meet)")
    if pavement.strain:
        raise ParameterError("strain = true is for one vehicle only (the strain gauge is "
                             "not yet made for several)")


#: the key of read_toml's values that holds a [[vehicle]] array (a list of
#: {name: value}, one per vehicle)
VEHICLE_LIST = "[[vehicle]]"


@dataclass(frozen=True)
class Config:
    """The parameters of a run. ``vehicle`` is the vehicle, the first one of a
    convoy; ``convoy`` holds every vehicle of a configuration with a
    [[vehicle]] array (empty for the [vehicle] table); ``vehicles`` is
    the vehicles of either."""
    vehicle: VehicleParams
    pavement: PavementParams
    simulation: SimulationParams
    convoy: tuple = ()

    def __post_init__(self):
        if self.convoy:
            check_convoy(self.convoy, self.pavement, self.simulation)
        check_traverse(self)

    @property
    def vehicles(self):
        """The VehicleParams of every vehicle (one for the [vehicle] table)."""
        return self.convoy or (self.vehicle,)

    def flat(self):
        """{name: value} of every parameter (a convoy's vehicles under
        VEHICLE_LIST, each a {name: value})."""
        out = {}
        for section in SECTIONS:
            out.update(dataclasses.asdict(getattr(self, section)))
        if self.convoy:
            out[VEHICLE_LIST] = [dataclasses.asdict(v) for v in self.convoy]
        return out

    def replace(self, **overrides):
        """A new Config with some parameters changed (flat names)."""
        return config_from_values(self.flat(), overrides)


def read_toml(path):
    """Parse a TOML file into {name: value}, checking sections and names."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"configuration file {str(path)!r} not found") from None
    except tomllib.TOMLDecodeError as exc:
        if _both_vehicle_forms(path):
            raise ConfigError(f"{path.name}: a [[vehicle]] array and a [vehicle] table "
                              "together: use one (each [[vehicle]] entry is a whole "
                              "vehicle)") from None
        raise ConfigError(f"configuration file {str(path)!r} is not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        # tomllib decodes the whole file before parsing: a binary file ends here
        raise ConfigError(f"configuration file {str(path)!r} is not valid TOML: not UTF-8 "
                          f"text (byte {exc.object[exc.start]:#04x} at offset {exc.start})") from None
    except OSError as exc:
        raise ConfigError(f"configuration file {str(path)!r} cannot be read: "
                          f"{exc.strerror or exc}") from None
    values = {}
    if isinstance(data.get("vehicle"), list):
        values[VEHICLE_LIST] = [_section_values(path, "vehicle", entry, f"[[vehicle]] {k}")
                                for k, entry in enumerate(data.pop("vehicle"), 1)]
        if not values[VEHICLE_LIST]:
            raise ConfigError(f"{path.name}: [[vehicle]] has no entries")
    for section, table in data.items():
        if section in SECTION_OF and section not in SECTIONS:
            raise ConfigError(f"{path.name}: parameter {section!r} must be in the section "
                              f"[{SECTION_OF[section]}]")
        if section not in SECTIONS:
            raise ConfigError(f"{path.name}: unknown section [{section}] (known: "
                              f"{', '.join(SECTIONS)})")
        values.update(_section_values(path, section, table, f"[{section}]"))
    return values


def _both_vehicle_forms(path):
    """True when the file's lines open both a [vehicle] table and a
    [[vehicle]] array (which TOML refuses as a redefinition)."""
    lines = {line.split("#")[0].replace(" ", "") for line in
             path.read_text(errors="replace").splitlines()}
    return "[vehicle]" in lines and "[[vehicle]]" in lines


def _section_values(path, section, table, label):
    """{name: value} of one table of a TOML file, its names checked against
    ``section``; ``label`` names it in messages ([vehicle], [[vehicle]] 2)."""
    if not isinstance(table, dict):
        raise ConfigError(f"{path.name}: {label} must be a table of parameters, not {table!r}")
    for name, value in table.items():
        if SECTION_OF.get(name) != section:
            where = f" (it belongs in [{SECTION_OF[name]}])" if name in SECTION_OF else ""
            raise ConfigError(f"{path.name}: unknown parameter {name!r} in {label}{where}")
        if isinstance(value, (dict, list)):
            raise ConfigError(f"{path.name}: parameter {name!r} must be a single value")
    return dict(table)


def parse_overrides(pairs):
    """['NAME=VALUE', ...] -> {name: value}; values are checked later."""
    out = {}
    for pair in pairs or ():
        name, sep, value = pair.partition("=")
        name = name.strip()
        if not sep or not name:
            raise ParameterError(f"--set {pair!r}: expected NAME=VALUE")
        if name not in SECTION_OF:
            raise ParameterError(f"unknown parameter {name!r}")
        out[name] = value.strip()
    return out


def config_from_values(base, overrides=None):
    """Build a validated Config from flat {name: value} maps (later wins).
    ``base`` may hold a convoy under VEHICLE_LIST: each vehicle is the
    [vehicle] values, then its entry's, then the overrides'."""
    values = dict(base)
    entries = values.pop(VEHICLE_LIST, None)
    for name, value in (overrides or {}).items():
        if name not in SECTION_OF:
            raise ParameterError(f"unknown parameter {name!r}")
        values[name] = value
    grouped = {section: {} for section in SECTIONS}
    for name, value in values.items():
        # each dataclass checks and coerces its own fields on construction
        grouped[SECTION_OF[name]][name] = value
    sections = {section: build(SECTIONS[section], grouped[section]) for section in SECTIONS}
    if entries is None:
        return Config(**sections)
    overridden = {n: v for n, v in (overrides or {}).items() if SECTION_OF[n] == "vehicle"}
    convoy = []
    for k, entry in enumerate(entries, 1):
        try:
            convoy.append(build(VehicleParams, {**grouped["vehicle"], **entry, **overridden}))
        except ParameterError as exc:
            raise ParameterError(f"vehicle {k}: {exc}") from None
    return Config(**dict(sections, vehicle=convoy[0]), convoy=tuple(convoy))


def load_config(path=None, overrides=None):
    """The paper's configuration, updated by a user's TOML file and overrides.

    overrides: {name: value} or a list of 'NAME=VALUE' strings.
    """
    values = read_toml(PAPER_CONFIG)
    if path is not None:
        user = read_toml(path)
        if VEHICLE_LIST in user and any(SECTION_OF.get(n) == "vehicle" for n in user):
            raise ConfigError(f"{Path(path).name}: a [[vehicle]] array and a [vehicle] table "
                              "together: use one (each [[vehicle]] entry is a whole vehicle)")
        values.update(_files_from(user, Path(path).parent))
    if not isinstance(overrides, dict):
        overrides = parse_overrides(overrides)
    return config_from_values(values, _files_from(overrides, Path.cwd()))


#: parameters that name a file
FILE_PARAMETERS = ("road_file",)


def _files_from(values, folder):
    """``values`` with each relative file name made absolute from ``folder``
    (a TOML file's own folder, the working folder for --set), so that the
    FMUs, started elsewhere, find the same file."""
    out = dict(values)
    for name in FILE_PARAMETERS:
        if isinstance(out.get(name), str) and out[name] and not Path(out[name]).is_absolute():
            out[name] = str((folder / out[name]).absolute())
    return out
