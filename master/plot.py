"""``vrcosim plot``: the time histories a user looks at first, from the CSV
files that ``reference``, ``run`` and ``compare`` write (master.results
COLUMNS).

Three panels over time: the body's vertical acceleration ab (m/s^2), the
four tire forces Ft1-Ft4 on the pavement (kN, down positive; the dynamic
part unless the run added the static wheel loads) and the pavement
deflection under each tire w1-w4 (mm, down positive). Several files are overlaid (the reference and a
co-simulation, say), each in its own line style, labelled by file name.

    vrcosim plot reference.csv cosim.csv --out both.png
"""
import warnings
from pathlib import Path

import numpy as np

from vrcommon.errors import ConfigError
from .results import COLUMNS, TIRES

#: (column names, scale to the plotted unit, y label) per panel
PANELS = ((["ab"], 1.0, "body acceleration ab (m/s$^2$)"),
          ([f"Ft{i}" for i in TIRES], 1e-3, "tire force Ft (kN)"),
          ([f"w{i}" for i in TIRES], 1e3, "deflection under the tire w (mm)"))
STYLES = ("-", "--", ":", "-.")
REQUIRED = sorted({"time", *(name for names, _, _ in PANELS for name in names)},
                  key=COLUMNS.index)


def read_histories(path):
    """The columns of a result CSV as {name: float array}, checked.

    Raises ConfigError naming the file when it is missing, unreadable, not
    a CSV of vrcosim's columns, or has no rows.
    """
    path = Path(path)
    try:
        with open(path, newline="") as fh:
            header = fh.readline().strip().split(",")
            # a convoy's file (master.results.result_columns): ab_1, ab_2, ...
            required = [("ab_1" if name == "ab" and "ab_1" in header else name)
                        for name in REQUIRED]
            missing = [name for name in required if name not in header]
            if missing:
                raise ConfigError(f"{path}: not a vrcosim result CSV (no column "
                                  f"{', '.join(missing)}; expected the header of "
                                  f"master.results.COLUMNS)")
            with warnings.catch_warnings():
                # an empty table is reported below, in one line
                warnings.simplefilter("ignore", UserWarning)
                table = np.loadtxt(fh, delimiter=",", ndmin=2)
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read it ({exc})") from None
    except ValueError as exc:
        raise ConfigError(f"{path}: a row is not numbers ({exc})") from None
    if table.shape[0] == 0:
        raise ConfigError(f"{path}: no rows")
    if table.shape[1] != len(header):
        raise ConfigError(f"{path}: {table.shape[1]} values a row under a header of "
                          f"{len(header)} columns")
    return {name: table[:, k] for k, name in enumerate(header)}


def plot_histories(paths, out):
    """Draw the panels of PANELS for every file in ``paths`` into ``out`` (PNG).

    Returns the path written.
    """
    from matplotlib.figure import Figure       # Agg, without pyplot's global state
    histories = [(Path(p), read_histories(p)) for p in paths]
    fig = Figure(figsize=(10, 8), layout="constrained")
    axes = fig.subplots(len(PANELS), 1, sharex=True)
    for ax, (names, scale, label) in zip(axes, PANELS):
        for (path, data), style in zip(histories, STYLES * len(histories)):
            colours = [f"C{k}" for k in range(len(data))]
            for name, colour in zip(panel_columns(names, data), colours):
                what = f"{name}, {path.name}" if len(histories) > 1 else name
                ax.plot(data["time"], data[name] * scale, style, color=colour, lw=1.0,
                        label=what)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize="small", ncol=len(histories), loc="upper right")
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(" vs ".join(path.name for path, _ in histories))
    return _save(fig, out)


def panel_columns(names, data):
    """The columns of a panel in a file's ``data``: ``names`` (one vehicle's),
    or for a convoy's file every vehicle's (ab_1, ab_2, ...) and every tire's
    (Ft1 .. Ft<4 N>)."""
    if names[0] in data and f"{names[0].rstrip('1234')}5" not in data:
        return names
    stem = names[0].rstrip("1234")
    if stem == "ab":
        return [c for c in data if c.startswith("ab_")]
    return [c for c in data if c.startswith(stem) and c[len(stem):].isdigit()]


def plot_road(params, x, tracks, out):
    """The profile along the plate and its PSD (Welch, per track) against
    the ISO 8608 band of the configured level (Gd0 / 2 .. 2 Gd0, for an ISO
    road) into ``out`` (PNG). Returns the path."""
    from matplotlib.figure import Figure
    from scipy.signal import welch
    from pavement_fmu.road import ISO8608, ISO_CLASS_GD0, ISO_CLASS_NAMES, iso_level, iso_psd
    fig = Figure(figsize=(10, 7), layout="constrained")
    top, bottom = fig.subplots(2, 1)
    step = x[1] - x[0]
    for k, r in enumerate(tracks):
        side = ("left", "right")[k]
        top.plot(x, r * 1e3, lw=0.7, label=f"track {k + 1} ({side})")
        f, P = welch(r, fs=1.0 / step, nperseg=min(len(r), 4096))
        bottom.loglog(f[1:], P[1:], lw=0.8, label=f"track {k + 1} (Welch)")
    if params.road != ISO8608:
        # the classes' limits (w = 2), to classify a measured profile by eye
        n = np.geomspace(max(f[1], 1e-3), f[-1], 50)
        for k, name in enumerate(ISO_CLASS_NAMES):
            upper = 2.0 * ISO_CLASS_GD0[k + 1]
            bottom.loglog(n, iso_psd(n, upper, 2.0), color="0.6", lw=0.6,
                          label="ISO 8608 class limits A..H" if k == 0 else None)
            bottom.annotate(name, (n[-1], iso_psd(n[-1], upper / 2, 2.0)), fontsize="x-small",
                            color="0.4")
    else:
        n = np.geomspace(params.road_n_min, params.road_n_max, 50)
        level = iso_level(params)
        for factor, style in ((1.0, "k-"), (0.5, "k:"), (2.0, "k:")):
            bottom.loglog(n, factor * iso_psd(n, level, params.road_waviness), style, lw=1.0,
                          label="Gd(n) and its class band" if factor == 1.0 else None)
    top.set_xlabel("x (m)")
    top.set_ylabel("elevation r (mm)")
    bottom.set_xlabel("spatial frequency n (cycles/m)")
    bottom.set_ylabel("displacement PSD (m$^3$)")
    for ax in (top, bottom):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize="small")
    return _save(fig, out)


def plot_work_precision(result, out):
    """Work-precision diagram of master.cosim.verify.work_precision's result
    into ``out`` (PNG): the largest relative error of ab, w1, Ft1 against
    the reference, over wall time (s), log-log; a line per fixed-step
    scheme through its H (labelled in multiples of the smallest), a line
    per adaptive estimator through its tolerances, and the reference
    solver's wall time. Returns the path."""
    from matplotlib.figure import Figure
    fig = Figure(figsize=(9, 6.5), layout="constrained")
    ax = fig.subplots()
    groups = {}
    for row in result["rows"]:
        groups.setdefault((row["method"], row["extrapolation"]), []).append(row)
    for k, ((method, order), rows) in enumerate(groups.items()):
        adaptive = method.startswith("adaptive")
        label = f"{method}, extrap. {order}"
        ax.loglog([r["wall_s"] for r in rows], [max(r["error"], 1e-17) for r in rows],
                  "s-" if adaptive else "o--", color=f"C{k % 10}", lw=2.0 if adaptive else 1.0,
                  ms=6 if adaptive else 4, label=label)
        for r in rows:
            what = f"{r['tolerance']:.0e}" if adaptive else f"{r['H_s'] * 1e3:.3g} ms"
            if adaptive or r is rows[0] or r is rows[-1]:
                ax.annotate(what, (r["wall_s"], max(r["error"], 1e-17)), fontsize=6,
                            xytext=(3, 3), textcoords="offset points")
    ax.axvline(result["reference"]["wall_s"], color="k", ls=":", lw=1.0,
               label="reference solver (wall)")
    ax.set_xlabel("wall time (s)")
    ax.set_ylabel("largest relative error of ab, w1, Ft1 against the reference")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize="small")
    return _save(fig, out)


def _save(fig, out):
    """Write ``fig`` to ``out`` (PNG); a path that cannot be written is a
    ConfigError naming it."""
    out = Path(out)
    if not out.parent.is_dir():
        raise ConfigError(f"--out {out}: the folder {out.parent} does not exist")
    try:
        fig.savefig(out, dpi=110)
    except OSError as exc:
        raise ConfigError(f"--out {out}: cannot write it ({exc.strerror or exc})") from None
    return out
