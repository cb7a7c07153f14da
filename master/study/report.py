"""The paper's parameter study (figs. 2-11) as one report.

``paper`` runs the eleven sweeps of Li, Lu & Li (2011), figs. 2-11 (fig. 8 holds
two: beta7 and E1) over the paper's ranges, plus the baseline with and
without the asphalt's viscoelasticity, and writes ``DIR/index.html`` and
``DIR/report.md``: one two-panel figure per sweep, the paper's axis ranges
beside ours, and a table that says, for each conclusion the paper draws,
whether this model reproduces it. The verdicts are computed from the
numbers (relative spread of MA1 and MZr per sweep, sign of the trend) with
the thresholds below; nothing is set by hand.

    vrcosim paper --quick          # minutes: 4 points per sweep, 365 x 15 modes
    vrcosim paper                  # the baseline setting, 11 points per sweep
"""
import datetime
import html
import math
import os
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vrcommon.errors import ParameterError
from ..config import SECTION_OF, load_config
from .damage import damage_study
from .sweep import failed, plot_sweep, sweep

#: the paper's baseline responses, MA1 (m/s^2) and MZr (mm)
PAPER_BASELINE = dict(MA1=0.50, MZr=0.0186)
#: the cheap setting of ``quick=True``: the measuring window [0.5, 1.5] s
#: holds 4.35 periods of the road excitation (v/L0 = 4.35 Hz)
QUICK_OVERRIDES = dict(NM=365, NN=15, duration=1.5, run_in=0.5)
QUICK_POINTS = 4
FULL_POINTS = 11
#: a parameter "barely matters" when the relative spread (max - min) / mean
#: of a response over its sweep is below this
BARELY = 0.01
#: a trend (least-squares slope times the swept range, over the mean) smaller
#: than this in magnitude is "flat"
FLAT = 1e-4
VEHICLE_BETAS = ("beta1", "beta2", "beta3", "beta4")


@dataclass(frozen=True)
class PaperFigure:
    """One of the paper's sweeps: the parameter, its range (0..stop, SI
    units), the paper's plotted axis ranges and the direction it states.

    ``first``/``last`` replace the paper's end points where the model cannot
    take them (a zero modulus or viscosity; beta4 = 1), ``extra`` adds values
    (SI) where the paper's grid is too coarse for the model; ``why`` says why.
    ``diverges_above`` (SI): where ``why`` documents that the model leaves
    its range; a run above it that fails as a simulation (SimulationError)
    is an expected failure (:func:`expected_failures`), not an error.
    ``scale`` and ``unit`` are for display (1e-6, 'MPa': Pa shown as MPa).
    """
    fig: str
    slug: str
    param: str
    stop: float
    paper_ma1: tuple
    paper_mzr: tuple
    stated: str
    first: float = None
    last: float = None
    extra: tuple = ()
    why: str = ""
    scale: float = 1.0
    unit: str = ""
    diverges_above: float = None

    def values(self, points):
        """The swept values (SI): the paper's 0..stop in ``points`` even steps."""
        grid = [float(v) for v in np.linspace(0.0, self.stop, points)]
        if self.first is not None:
            grid[0] = self.first
        if self.last is not None:
            grid[-1] = self.last
        return sorted(set(grid) | {float(v) for v in self.extra})


_ZERO_MODULUS = ("a zero modulus or viscosity is non-physical (the Burgers relaxation "
                 "function is undefined); the sweep starts at 1 % of the paper's range")
FIGURES = (
    PaperFigure("2", "fig02_beta1", "beta1", 100.0, (0.48, 0.52), (0.0185, 0.0187),
                "larger beta1 lowers both", unit="1/m"),
    PaperFigure("3", "fig03_beta2", "beta2", 2000.0, (0.5000, 0.5015), (0.0186, 0.0186),
                "smaller beta2 lowers MA1, MZr barely moves", extra=(25.0, 50.0, 100.0),
                why="the quadratic spring's restoring force in compression peaks at "
                    "ds = -1/(2 beta2) and falls beyond it; the suspension travels about "
                    "+-3 mm at A_r = 3.4 mm, so above about 150 1/m the spring gives way and "
                    "the run diverges; extra points at 25, 50, 100 1/m show the trend where "
                    "the model runs", unit="1/m", diverges_above=150.0),
    PaperFigure("4", "fig04_beta3", "beta3", 2000.0, (0.5004, 0.5004), (0.0186, 0.0186),
                "very small effect", unit="1/m^2"),
    PaperFigure("5", "fig05_beta4", "beta4", 1.0, (0.4, 0.8), (0.0184, 0.019),
                "smaller beta4 lowers both; largest effect", last=0.95,
                why="the model accepts |beta4| < 1 (at 1 the damper has no compression "
                    "force at all); the sweep ends at 0.95"),
    PaperFigure("6", "fig06_beta5", "beta5", 1e5, (0.5003, 0.5003), (0.0161, 0.0161),
                "very small effect"),
    PaperFigure("7", "fig07_beta6", "beta6", 1e5, (0.5003, 0.5003), (0.0161, 0.0161),
                "very small effect"),
    PaperFigure("8", "fig08_beta7", "beta7", 2000.0, (0.5004, 0.5004), (0.0186, 0.0186),
                "very small effect", unit="1/m^2"),
    PaperFigure("8 (second)", "fig08b_E1", "E1", 4000e6, (0.5002, 0.5003), (0.015, 0.03),
                "smaller E1 helps", first=40e6, why=_ZERO_MODULUS, scale=1e-6, unit="MPa"),
    PaperFigure("9", "fig09_E3", "E3", 4000e6, (0.5003, 0.5003), (0.019, 0.021),
                "larger E3 helps", first=40e6, why=_ZERO_MODULUS, scale=1e-6, unit="MPa"),
    PaperFigure("10", "fig10_eta2", "eta2", 1e10, (0.5003, 0.5004), (0.018, 0.022),
                "larger eta2 helps", first=1e8, why=_ZERO_MODULUS, scale=1e-6, unit="MPa s"),
    PaperFigure("11", "fig11_eta3", "eta3", 1e10, (0.5002, 0.5003), (0.0193, 0.0195),
                "larger eta3 helps", first=1e8, why=_ZERO_MODULUS, scale=1e-6, unit="MPa s"),
)

#: a short, generic likely reason per conclusion, shown where it is not reproduced
REASONS = dict(
    ranking="The ranking compares relative spreads over the paper's ranges, so it depends on "
            "the operating point: the roughness amplitude A_r (not in the paper, calibrated "
            "to MA1 = 0.50 m/s^2) and the reading of the nonlinear laws (on the dynamic "
            "deflection, corner deflection in the spring; docs/MODEL.md section 1). The "
            "paper's baselines differ between its figures, so its own ranking mixes settings.",
    barely="The asphalt and foundation nonlinearities scale with the strain and deflection "
           "levels, which follow from our derived plate coefficients and the dynamic-only "
           "plate load (static_loads = false); the paper's coefficients come from an "
           "unavailable thesis.",
    vehicle="A flat or opposite trend points at a modelling choice the paper leaves open: "
            "the sign convention of the tire's square term, which stroke beta4 stiffens "
            "(rebound here), or the operating point set by A_r (docs/MODEL.md sections 1-2).",
    pavement="Our plate coefficients are derived (docs/MODEL.md section 3), not those of the "
             "unavailable thesis; under a load of given size a stiffer or less relaxing "
             "asphalt deflects less. A flat or opposite trend may come from the paper's "
             "coefficients, its mode truncation, or the Burgers mapping (section 3.4).",
    viscoelastic="The hereditary term's share depends on the Burgers mapping and on the "
                 "time the asphalt has to relax within the measuring window.",
)
QUICK_CAVEAT = ("Quick setting: 365 x 15 modes (c = 1) with the static tail put MZr about "
                "1 % below the baseline's, and the window [0.5, 1.5] s holds only 4.35 "
                "road periods; rerun the full report before relying on a verdict that sits "
                "near a threshold.")


# -- numbers -------------------------------------------------------------------
def relative_spread(y):
    """(max - min) / |mean| of a response over a sweep (nan below two points)."""
    y = np.asarray(y, dtype=float)
    if y.size < 2 or not np.mean(np.abs(y)) > 0:
        return math.nan
    return float((y.max() - y.min()) / abs(y.mean()))


def relative_trend(x, y):
    """Least-squares slope of y(x) times the swept range, over |mean y|:
    the relative change of the response across the sweep, with its sign."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if y.size < 2 or not np.mean(np.abs(y)) > 0 or np.ptp(x) == 0:
        return math.nan
    slope = np.polyfit(x, y, 1)[0]
    return float(slope * np.ptp(x) / abs(y.mean()))


def shape(x, y):
    """'rising', 'falling', 'flat' (|relative_trend| < FLAT), 'mixed' (a
    trend, but not monotonic), or None below two points."""
    trend = relative_trend(x, y)
    if math.isnan(trend):
        return None
    if abs(trend) < FLAT:
        return "flat"
    order = np.argsort(np.asarray(x, dtype=float))
    steps = np.diff(np.asarray(y, dtype=float)[order]) / np.mean(np.abs(y))
    # steps below the flat threshold do not break monotonicity
    if np.all(steps > -FLAT):
        return "rising"
    if np.all(steps < FLAT):
        return "falling"
    return "mixed"


def sweep_stats(rows):
    """Spread and trend of MA1 and MZr over one sweep's successful runs."""
    good = [row for row in rows if row["status"] == "ok"]
    x = [float(row["value"]) for row in good]
    stats = dict(points=len(rows), ok=len(good), judged=(min(x), max(x)) if x else None,
                 failed=[row["value"] for row in rows if row["status"] != "ok"])
    for key in ("MA1", "MZr"):
        y = [row[key] for row in good]
        stats[key] = (min(y), max(y)) if y else (math.nan, math.nan)
        stats[f"spread_{key}"] = relative_spread(y)
        stats[f"trend_{key}"] = relative_trend(x, y)
        stats[f"shape_{key}"] = shape(x, y)
    return stats


# -- verdicts --------------------------------------------------------------------
def _pct(value):
    return "n/a" if value is None or math.isnan(value) else f"{100 * value:+.3g} %"


def _spr(value):
    return "n/a" if value is None or math.isnan(value) else f"{100 * value:.3g} %"


def _verdict(hits):
    """'reproduced' when every check holds, 'partly' when some do."""
    if any(h is None for h in hits):
        return "undecided"
    return "reproduced" if all(hits) else ("partly" if any(hits) else "not reproduced")


def _known(stats, params, keys=("MA1", "MZr")):
    return all(p in stats and not math.isnan(stats[p][f"spread_{k}"]) for p in params for k in keys)


def _rank(stats, key):
    return sorted(VEHICLE_BETAS, key=lambda p: -stats[p][f"spread_{key}"])


def _spread_list(stats, params, key):
    return ", ".join(f"{p} {_spr(stats[p][f'spread_{key}'])}" for p in params)


def assess(stats, baseline):
    """The paper's conclusions, each judged from the numbers.

    Parameters
    ----------
    stats : dict
        {param: sweep_stats(rows)} for the swept parameters.
    baseline : dict
        {'viscoelastic': row, 'elastic': row} of the two baseline runs.

    Returns
    -------
    list of dict
        conclusion, verdict ('reproduced', 'partly', 'not reproduced',
        'undecided'), evidence (the numbers), reason (empty when reproduced).
    """
    out = []

    def add(conclusion, hits, evidence, reason, params=()):
        verdict = _verdict(hits)
        for p in params:
            s = stats.get(p)
            if s and s["failed"]:
                evidence += (f" ({p}: {len(s['failed'])} of {s['points']} runs failed"
                             + (f"; judged over {p} = {s['judged'][0]:g}..{s['judged'][1]:g}"
                                if s["judged"] else "") + ")")
        out.append(dict(conclusion=conclusion, verdict=verdict, evidence=evidence,
                        reason="" if verdict == "reproduced" else reason))

    if _known(stats, VEHICLE_BETAS):
        ranks = {key: _rank(stats, key) for key in ("MA1", "MZr")}
        spreads = "; ".join(f"spread of {key}: {_spread_list(stats, ranks[key], key)}"
                            for key in ranks)
        add("beta4 has the largest effect on both responses (of beta1-beta4)",
            [ranks[k][0] == "beta4" for k in ranks], spreads, REASONS["ranking"], VEHICLE_BETAS)
        add("beta1 and beta2 come next",
            [set(ranks[k][1:3]) == {"beta1", "beta2"} for k in ranks], spreads,
            REASONS["ranking"], VEHICLE_BETAS)
        add("beta3 has the least effect", [ranks[k][-1] == "beta3" for k in ranks], spreads,
            REASONS["ranking"], VEHICLE_BETAS)
    else:
        for text in ("beta4 has the largest effect on both responses (of beta1-beta4)",
                     "beta1 and beta2 come next", "beta3 has the least effect"):
            add(text, [None], "fewer than two successful runs in a sweep", REASONS["ranking"],
                VEHICLE_BETAS)

    small = ("beta5", "beta6", "beta7")
    if _known(stats, small):
        add("beta5, beta6 and beta7 barely matter",
            [stats[p][f"spread_{k}"] < BARELY for p in small for k in ("MA1", "MZr")],
            "; ".join(f"spread of {k}: {_spread_list(stats, small, k)}" for k in ("MA1", "MZr"))
            + f" (barely: < {_spr(BARELY)})", REASONS["barely"], small)
    else:
        add("beta5, beta6 and beta7 barely matter", [None],
            "fewer than two successful runs in a sweep", REASONS["barely"], small)

    def trends(param):
        return f"{param}: " + ", ".join(
            f"{k} {_pct(stats[param][f'trend_{k}'])} ({stats[param][f'shape_{k}']})"
            for k in ("MA1", "MZr")) + " over the sweep"

    def directed(conclusion, param, wanted, reason):
        """wanted: {'MA1': 'rising' or 'falling', 'MZr': ...}; a response
        must be monotonic that way ('mixed' fails)."""
        if param not in stats:
            add(conclusion, [None], "not run", reason)
            return
        hits = [None if stats[param][f"shape_{k}"] is None
                else stats[param][f"shape_{k}"] == way for k, way in wanted.items()]
        add(conclusion, hits, trends(param), reason, [param])

    directed("larger beta1 lowers both", "beta1", dict(MA1="falling", MZr="falling"),
             REASONS["vehicle"])
    if "beta2" in stats:
        s = stats["beta2"]
        add("smaller beta2 lowers MA1; MZr barely moves",
            [None if s["shape_MA1"] is None else s["shape_MA1"] == "rising",
             None if math.isnan(s["spread_MZr"]) else s["spread_MZr"] < BARELY],
            trends("beta2") + f"; spread of MZr {_spr(s['spread_MZr'])}", REASONS["vehicle"],
            ["beta2"])
    else:
        add("smaller beta2 lowers MA1; MZr barely moves", [None], "not run", REASONS["vehicle"])
    directed("smaller beta4 lowers both", "beta4", dict(MA1="rising", MZr="rising"),
             REASONS["vehicle"])
    # The paper's MA1 axes for the pavement sweeps span 0.0001 m/s^2: its
    # "helps" is about the pavement displacement, so MZr decides.
    directed("smaller E1 helps (lowers MZr)", "E1", dict(MZr="rising"), REASONS["pavement"])
    directed("larger E3 helps (lowers MZr)", "E3", dict(MZr="falling"), REASONS["pavement"])
    directed("larger eta2 helps (lowers MZr)", "eta2", dict(MZr="falling"), REASONS["pavement"])
    directed("larger eta3 helps (lowers MZr)", "eta3", dict(MZr="falling"), REASONS["pavement"])

    # Two readings of "must not be neglected": dropping the hereditary term
    # changes MZr at the baseline, and the parameters that exist only through
    # it (E3, eta2, eta3) move MZr over their ranges.
    ve, el = baseline.get("viscoelastic"), baseline.get("elastic")
    hereditary = [p for p in ("E3", "eta2", "eta3") if p in stats]
    hits, evidence = [], []
    if ve and el and ve["status"] == el["status"] == "ok":
        change = (ve["MZr"] - el["MZr"]) / el["MZr"]
        hits.append(abs(change) >= BARELY)
        evidence.append(f"MZr {ve['MZr']:.5g} mm viscoelastic against {el['MZr']:.5g} mm "
                        f"elastic ({_pct(change)}); MA1 {ve['MA1']:.6g} against "
                        f"{el['MA1']:.6g} m/s^2")
    else:
        hits.append(None)
        evidence.append("baseline runs missing")
    if hereditary and _known(stats, hereditary, ("MZr",)):
        hits.append(max(stats[p]["spread_MZr"] for p in hereditary) >= BARELY)
        evidence.append("spread of MZr: " + _spread_list(stats, hereditary, "MZr"))
    else:
        hits.append(None)
        evidence.append("E3, eta2, eta3 sweeps missing")
    add("the pavement's viscoelasticity must not be neglected (it changes MZr)", hits,
        "; ".join(evidence) + f" (threshold {_spr(BARELY)})", REASONS["viscoelastic"],
        hereditary)
    return out


# -- the report's text ------------------------------------------------------------
def _axis(pair):
    lo, hi = pair
    return f"about {lo:g}" if lo == hi else f"{lo:g}..{hi:g}"


def _ours(pair, fmt):
    lo, hi = pair
    return "n/a" if math.isnan(lo) else f"{lo:{fmt}}..{hi:{fmt}}"


def _shown(fig, value):
    return f"{float(value) * fig.scale:g}"


def _damage_blocks(damage):
    """The pavement engineer's section: strain, DLC and fatigue damage of the
    dynamic and the static-load runs (master.study.damage), and its figure."""
    b = [("h2", "Beyond the paper: strain, dynamic load coefficient and fatigue damage")]
    b.append(("p", "The truck with its static wheel loads on the plate, on contact patches "
                   "(master/data/truck_patches.toml), against the same truck on a smooth road "
                   "(loads at their static values). Strain at the bottom of the asphalt, "
                   "tension positive; damage by rainflow and the Asphalt Institute's transfer "
                   "function (docs/MODEL.md section 11)."))
    rows = []
    for name, s in damage.items():
        rows.append([name, f"{s['MZr']:.4f}", f"{s['tire_max_strain_ue']:.2f}",
                     f"{s['max_strain_ue']:.2f}",
                     ", ".join(f"{s[f'DLC{i}']:.4f}" for i in range(1, 5)),
                     f"{s['damage_per_pass']:.3g}" if s["damage_per_pass"] else "none",
                     f"{s['passes_to_failure']:.3g}" if s["passes_to_failure"] else "none"])
    b.append(("table", ["loads", "MZr (mm)", "strain under the tires (ue, max)",
                        "max tensile strain (ue)", "DLC1..4", "damage per pass",
                        "passes to failure"], rows))
    b.append(("img", "damage/damage.png", "fatigue damage along x, dynamic and static loads"))
    return b


def _document(meta, baseline, conclusions, figures, damage=None):
    """The report as a list of blocks: ('h1'|'h2'|'h3'|'p', text),
    ('table', header, rows), ('img', src, alt), ('link', text, href)."""
    b = [("h1", "Parameter study of Li, Lu & Li (2011), figs. 2-11")]
    b.append(("p", meta["setting"]))
    b.append(("p", f"Built {meta['date']} on {meta['machine']} in {meta['wall_s']:.0f} s "
                   f"({meta['runs']} runs, {meta['failed']} failed), reference solver."))
    b.append(("p", f"Verdicts are computed from the numbers: a parameter barely matters when "
                   f"the relative spread (max - min) / mean of a response over its sweep is "
                   f"below {_spr(BARELY)}; a trend is the least-squares slope times the swept "
                   f"range over the mean, flat below {100 * FLAT:g} %."))
    b.append(("h2", "Baseline"))
    rows = [["paper", f"{PAPER_BASELINE['MA1']:.2f}", f"{PAPER_BASELINE['MZr']:.4f}"]]
    for label, key in (("ours, this setting", "viscoelastic"),
                       ("ours, elastic asphalt (viscoelastic = false)", "elastic")):
        row = baseline.get(key)
        if row and row["status"] == "ok":
            rows.append([label, f"{row['MA1']:.4f}", f"{row['MZr']:.4f}"])
        else:
            rows.append([label, "failed", row["error"] if row else "not run"])
    b.append(("table", ["", "MA1 (m/s^2)", "MZr (mm)"], rows))
    b.append(("p", "The roughness amplitude is not in the paper: A_r = 3.4 mm is chosen so "
                   "that the baseline MA1 is 0.50 m/s^2 (docs/MODEL.md). The plate carries the "
                   "dynamic tire forces only (static_loads = false), as the paper's equations."))
    b.append(("h2", "The paper's conclusions"))
    b.append(("table", ["paper's conclusion", "reproduced?", "numbers", "likely reason where not"],
              [[c["conclusion"], c["verdict"], c["evidence"], c["reason"]] for c in conclusions]))
    b.append(("h2", "Sweeps"))
    whys = {}
    for f in FIGURES:
        if f.why:
            whys.setdefault(f.why, []).append(f.param)
    b.append(("p", "Ranges as in the paper except: " + "; ".join(
        f"{', '.join(params)}: {why}" for why, params in whys.items()) + "."))
    for fig, rows, stats, note in figures:
        unit = f" ({fig.unit})" if fig.unit else ""
        b.append(("h3", f"Fig. {fig.fig}: {fig.param}"))
        b.append(("img", f"{fig.slug}/sweep.png", f"MA1 and MZr against {fig.param}"))
        values = [row["value"] for row in rows]
        b.append(("table", ["", f"swept{unit}", "MA1 (m/s^2)", "MZr (mm)", "direction"], [
            ["paper (axis ranges)", f"0..{fig.stop * fig.scale:g}", _axis(fig.paper_ma1),
             _axis(fig.paper_mzr), fig.stated],
            ["ours", f"{_shown(fig, values[0])}..{_shown(fig, values[-1])}",
             _ours(stats["MA1"], ".5g"), _ours(stats["MZr"], ".4g"),
             f"MA1 {_pct(stats['trend_MA1'])} ({stats['shape_MA1']}), MZr "
             f"{_pct(stats['trend_MZr'])} ({stats['shape_MZr']}); spread "
             f"{_spr(stats['spread_MA1'])}, {_spr(stats['spread_MZr'])}"]]))
        if note:
            b.append(("p", note))
        b.append(("table", [f"{fig.param}{unit}", "MA1 (m/s^2)", "MZr (mm)", "wall (s)", "status"],
                  [[_shown(fig, row["value"]),
                    f"{row['MA1']:.6g}" if row["status"] == "ok" else "",
                    f"{row['MZr']:.5g}" if row["status"] == "ok" else "",
                    f"{row['wall_s']:.1f}",
                    row["status"] + (f": {row['error']}" if row["error"] else "")]
                   for row in rows]))
        b.append(("link", "data (CSV)", f"{fig.slug}/sweep.csv"))
    if damage:
        b.extend(_damage_blocks(damage))
    return b


def _md_cell(text):
    return str(text).replace("|", "\\|").replace("\n", " ")


def render_markdown(blocks):
    out = []
    for block in blocks:
        kind = block[0]
        if kind in ("h1", "h2", "h3"):
            out.append("#" * int(kind[1]) + " " + block[1])
        elif kind == "p":
            out.append(block[1])
        elif kind == "table":
            header, rows = block[1], block[2]
            out.append("| " + " | ".join(map(_md_cell, header)) + " |")
            out.append("|" + "---|" * len(header))
            out.extend("| " + " | ".join(map(_md_cell, row)) + " |" for row in rows)
        elif kind == "img":
            out.append(f"![{block[2]}]({block[1]})")
        elif kind == "link":
            out.append(f"[{block[1]}]({block[2]})")
        out.append("")
    return "\n".join(out)


def render_html(blocks):
    e = html.escape
    out = ["<!DOCTYPE html>", "<html><head><meta charset='utf-8'>",
           f"<title>{e(blocks[0][1])}</title>",
           "<style>body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em}"
           "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;"
           "padding:3px 8px;vertical-align:top;text-align:left}th{background:#eee}"
           "img{max-width:100%}</style></head><body>"]
    for block in blocks:
        kind = block[0]
        if kind in ("h1", "h2", "h3", "p"):
            out.append(f"<{kind}>{e(block[1])}</{kind}>")
        elif kind == "table":
            out.append("<table><tr>" + "".join(f"<th>{e(str(h))}</th>" for h in block[1]) + "</tr>")
            out.extend("<tr>" + "".join(f"<td>{e(str(c))}</td>" for c in row) + "</tr>"
                       for row in block[2])
            out.append("</table>")
        elif kind == "img":
            out.append(f"<p><img src='{e(block[1])}' alt='{e(block[2])}'></p>")
        elif kind == "link":
            out.append(f"<p><a href='{e(block[2])}'>{e(block[1])}</a></p>")
    out.append("</body></html>")
    return "\n".join(out)


# -- the study -------------------------------------------------------------------------
def expected_failures(fig, rows):
    """The failed rows of figure ``fig``'s sweep that its documentation
    expects: above ``fig.diverges_above``, failed as a simulation."""
    if fig.diverges_above is None:
        return []
    return [row for row in failed(rows) if row["value"] > fig.diverges_above
            and row["error"].startswith("SimulationError")]


def _stable_overrides(base, fig, values, overrides):
    """Lower dt for a sweep whose values would make the highest plate mode
    unstable at the base step (a stiffer asphalt raises it); the same dt for
    every point keeps the sweep's points comparable. Returns (overrides, note)."""
    if SECTION_OF[fig.param] != "pavement":
        return overrides, ""
    from pavement_fmu import Pavement
    limits = []
    for value in values:
        try:
            limits.append(Pavement(base.replace(**{fig.param: value}).pavement).max_stable_step())
        except ParameterError:
            pass  # that run will fail and say why
    dt = base.simulation.dt
    if not limits or dt <= min(limits):
        return overrides, ""
    new = dt / math.ceil(dt / (0.95 * min(limits)))
    return ({**overrides, "dt": new},
            f"dt lowered from {dt:g} s to {new:.4g} s for this sweep: the largest value "
            f"raises the highest plate mode above the stability limit at {dt:g} s.")


def paper(out_dir="report", quick=False, jobs=None, scheduler=None):
    """Run the paper's parameter study and write the report.

    Parameters
    ----------
    out_dir : str or Path
        Where index.html, report.md and one sub-directory per sweep (its
        sweep.csv and sweep.png) are written.
    quick : bool
        QUICK_POINTS points per sweep and QUICK_OVERRIDES (365 x 15 modes,
        a 1 s window): a few minutes on two cores. Default: the baseline
        configuration with FULL_POINTS points per sweep.
    jobs : int, optional
        Worker processes per sweep (default: all cores).
    scheduler : str, optional
        Address of a Dask distributed scheduler to run on.

    Returns
    -------
    dict
        html, markdown (paths), quick, wall_s (s), runs, failed,
        expected_failures (of ``failed``, those the figures document), baseline,
        stats ({param: spread and trend}), conclusions (list of dicts with
        conclusion, verdict, evidence, reason).
    """
    wall0 = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    overrides = dict(QUICK_OVERRIDES) if quick else {}
    points = QUICK_POINTS if quick else FULL_POINTS
    base = load_config(None, overrides)

    def log(text):
        print(f"paper: {text}", file=sys.stderr, flush=True)

    log(f"baseline, viscoelastic and elastic asphalt -> {out / 'baseline'}")
    rows = sweep("viscoelastic", [True, False], overrides=overrides, jobs=jobs,
                 out_dir=out / "baseline", scheduler=scheduler)
    baseline = dict(viscoelastic=rows[0], elastic=rows[1])
    runs, bad = len(rows), len(failed(rows))
    expected = 0                            # failures the figures document (fig. 3)

    log(f"strain and fatigue damage, dynamic and static loads -> {out / 'damage'}")
    (out / "damage").mkdir(exist_ok=True)
    damage = damage_study(base, out / "damage" / "damage.png")
    runs += len(damage)

    figures, stats = [], {}
    for fig in FIGURES:
        values = fig.values(points)
        fig_overrides, note = _stable_overrides(base, fig, values, overrides)
        log(f"fig. {fig.fig}, {fig.param}: {len(values)} runs -> {out / fig.slug}")
        rows = sweep(fig.param, values, overrides=fig_overrides, jobs=jobs,
                     out_dir=out / fig.slug, scheduler=scheduler)
        plot_sweep(rows, fig.param, out / fig.slug / "sweep.png", xscale=fig.scale,
                   xlabel=f"{fig.param} ({fig.unit})" if fig.unit else fig.param,
                   title=f"Fig. {fig.fig}: {fig.param}" + (" (quick)" if quick else ""))
        stats[fig.param] = sweep_stats(rows)
        figures.append((fig, rows, stats[fig.param], note))
        runs, bad = runs + len(rows), bad + len(failed(rows))
        expected += len(expected_failures(fig, rows))

    conclusions = assess(stats, baseline)
    if quick:
        for item in conclusions:
            if item["reason"] and "MZr" in item["conclusion"] + item["evidence"]:
                item["reason"] += " " + QUICK_CAVEAT
    sim = base.simulation
    setting = (f"{'Quick' if quick else 'Full'} report: {points} points per sweep, "
               f"NM x NN = {base.pavement.NM} x {base.pavement.NN} modes, dt = {sim.dt:g} s, "
               f"pre-roll {sim.preroll:g} s, measured over [{sim.run_in:g}, {sim.duration:g}] s "
               f"({(sim.duration - sim.run_in) * base.vehicle.v / base.pavement.L0:.1f} road "
               f"periods at v/L0 = {base.vehicle.v / base.pavement.L0:.2f} Hz).")
    if quick:
        setting += (" Quick-report findings: a cheaper setting than the baseline "
                    f"({', '.join(f'{k}={v}' for k, v in QUICK_OVERRIDES.items())}).")
    wall = time.perf_counter() - wall0
    meta = dict(setting=setting, wall_s=wall, runs=runs, failed=bad,
                date=datetime.datetime.now().strftime("%Y-%m-%d %H:%M"),
                machine=f"{platform.machine()}, {os.cpu_count()} cores, "
                        f"{'Dask ' + scheduler if scheduler else f'{jobs or os.cpu_count()} jobs'}")
    blocks = _document(meta, baseline, conclusions, figures, damage)
    (out / "report.md").write_text(render_markdown(blocks))
    (out / "index.html").write_text(render_html(blocks))
    return dict(html=str(out / "index.html"), markdown=str(out / "report.md"), quick=quick,
                wall_s=wall, runs=runs, failed=bad, expected_failures=expected,
                baseline={k: dict(MA1=v["MA1"], MZr=v["MZr"], status=v["status"])
                          for k, v in baseline.items()},
                stats=stats, conclusions=conclusions,
                damage={k: {key: v for key, v in d.items() if key != "damage_profile"}
                        for k, d in damage.items()})
