"""Configuration: the paper's TOML, a user's TOML, and ``--set`` overrides.

One flat name space: every parameter name is unique across the sections
[vehicle], [pavement] and [simulation], so ``--set E1=3e9`` needs no section.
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
    cover the vehicle's traverse (:func:`traverse`)."""
    pavement = config.pavement
    if pavement.road != FILE:
        return
    x, _ = read_profile(pavement.road_file, pavement.road_file_max_spacing)
    first, last = traverse(config.vehicle, config.simulation)
    if first < x[0] or last > x[-1]:
        raise ParameterError(
            f"parameter road_file={pavement.road_file!r}: the profile covers x = {x[0]:.6g} "
            f"to {x[-1]:.6g} m, the run needs {first:.6g} to {last:.6g} m (x0 - l2 - v "
            "preroll to x0 + l1 + v duration)")


@dataclass(frozen=True)
class Config:
    vehicle: VehicleParams
    pavement: PavementParams
    simulation: SimulationParams

    def __post_init__(self):
        check_traverse(self)

    def flat(self):
        """{name: value} of every parameter."""
        out = {}
        for section in SECTIONS:
            out.update(dataclasses.asdict(getattr(self, section)))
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
        raise ConfigError(f"configuration file {str(path)!r} is not valid TOML: {exc}") from None
    except UnicodeDecodeError as exc:
        # tomllib decodes the whole file before parsing: a binary file ends here
        raise ConfigError(f"configuration file {str(path)!r} is not valid TOML: not UTF-8 "
                          f"text (byte {exc.object[exc.start]:#04x} at offset {exc.start})") from None
    except OSError as exc:
        raise ConfigError(f"configuration file {str(path)!r} cannot be read: "
                          f"{exc.strerror or exc}") from None
    values = {}
    for section, table in data.items():
        if section in SECTION_OF and section not in SECTIONS:
            raise ConfigError(f"{path.name}: parameter {section!r} must be in the section "
                              f"[{SECTION_OF[section]}]")
        if section not in SECTIONS:
            raise ConfigError(f"{path.name}: unknown section [{section}] (known: "
                              f"{', '.join(SECTIONS)})")
        if not isinstance(table, dict):
            raise ConfigError(f"{path.name}: [{section}] must be a table of parameters, "
                              f"not {table!r}")
        for name, value in table.items():
            if SECTION_OF.get(name) != section:
                where = f" (it belongs in [{SECTION_OF[name]}])" if name in SECTION_OF else ""
                raise ConfigError(f"{path.name}: unknown parameter {name!r} in [{section}]{where}")
            if isinstance(value, (dict, list)):
                raise ConfigError(f"{path.name}: parameter {name!r} must be a single value")
            values[name] = value
    return values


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
    """Build a validated Config from flat {name: value} maps (later wins)."""
    values = dict(base)
    for name, value in (overrides or {}).items():
        if name not in SECTION_OF:
            raise ParameterError(f"unknown parameter {name!r}")
        values[name] = value
    grouped = {section: {} for section in SECTIONS}
    for name, value in values.items():
        # each dataclass checks and coerces its own fields on construction
        grouped[SECTION_OF[name]][name] = value
    return Config(**{section: build(SECTIONS[section], grouped[section]) for section in SECTIONS})


def load_config(path=None, overrides=None):
    """The paper's configuration, updated by a user's TOML file and overrides.

    overrides: {name: value} or a list of 'NAME=VALUE' strings.
    """
    values = read_toml(PAPER_CONFIG)
    if path is not None:
        values.update(_files_from(read_toml(path), Path(path).parent))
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
