"""Issue 15's figures: the baseline's strain, DLC and fatigue damage with and
without the contact patches, dynamic loads against static ones, and the
static strain's convergence with the mode count (docs/MODEL.md section 11).

    python benchmarks/strain_damage.py [--out DIR] [--set NAME=VALUE ...]

Writes DIR/strain_damage.json (the summaries), DIR/damage.npz (damage along
x) and prints the tables.
"""
import argparse
import json
from pathlib import Path

import numpy as np

from master.config import load_config, read_toml
from master.reference import run_reference
from pavement_fmu import Pavement, PavementParams

PATCHES = Path(__file__).parents[1] / "master" / "data" / "truck_patches.toml"


def run(overrides, patch):
    values = dict(read_toml(PATCHES)) if patch else {}
    config = load_config(overrides=dict(values, strain=True, **overrides))
    _, summary = run_reference(config, profile=True)
    x, damage = summary.pop("damage_profile")
    return summary, x, damage


def convergence(cutoffs=(1, 2, 3, 5, 7, 10, 14, 20, 30, 50, 100)):
    """Static strain under the front tire's patch (25.1 kN) at mid-plate of
    the paper's plate, the retained modes alone at cut-off c / l, against c = 200."""
    p = PavementParams()
    pav = Pavement(PavementParams(NM=1, NN=1, fast_kernel=False))
    s = pav.section
    D, K = s.bending_stiffness, p.K
    l = (D / K) ** 0.25
    a_p, b_p = 0.2283, 0.1572
    x, y, F = 300.0, 10.1, 25118.3
    zeta = p.h1 - s.z0

    def series(c):
        a = np.arange(1, int(c * p.L / (np.pi * l)) + 1) * np.pi / p.L
        b = np.arange(1, int(c * p.B / (np.pi * l)) + 1) * np.pi / p.B
        sx = np.sin(a * x) ** 2 * np.sinc(a * a_p / 2 / np.pi)
        sy = np.sin(b * y) ** 2 * np.sinc(b * b_p / 2 / np.pi)
        ex = ey = 0.0
        for start in range(0, a.size, 4096):
            ar, sr = a[start:start + 4096], sx[start:start + 4096]
            G = 4 * F / (p.L * p.B) / (D * (ar[:, None] ** 2 + b ** 2) ** 2 + K)
            ex += np.sum((ar ** 2 * sr)[:, None] * G * sy)
            ey += np.sum(sr[:, None] * G * (b ** 2 * sy))
        return zeta * ex, zeta * ey, a.size * b.size

    ref = series(200)
    rows = []
    for c in cutoffs:
        ex, ey, modes = series(c)
        rows.append((c, modes, ex * 1e6, ey * 1e6, ex / ref[0] - 1, ey / ref[1] - 1))
    return ref, rows


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=".")
    parser.add_argument("--set", action="append", default=[])
    parser.add_argument("--no-runs", action="store_true")
    args = parser.parse_args()
    out = Path(args.out)
    ref, rows = convergence()
    print(f"converged (c = 200): eps_x {ref[0] * 1e6:.3f}, eps_y {ref[1] * 1e6:.3f} microstrain")
    for c, modes, ex, ey, rx, ry in rows:
        print(f"| {c} | {modes:,} | {ex:.3f} | {ey:.3f} | {100 * rx:+.2f} % | {100 * ry:+.2f} % |")
    if args.no_runs:
        return
    extra = dict(s.split("=", 1) for s in args.set)
    cases = {"point, dynamic loads": ({}, False),
             "patch, dynamic loads": ({}, True),
             "point, static + dynamic loads": ({"static_loads": "true"}, False),
             "patch, static + dynamic loads": ({"static_loads": "true"}, True),
             "patch, static loads (smooth road)": ({"static_loads": "true", "A_r": "0"}, True)}
    results, profiles = {}, {}
    keys = ("MA1", "MZr", "DLC1", "DLC2", "DLC3", "DLC4", "peak_dynamic_load_N",
            "max_strain_ue", "tire_max_strain_ue", "line_max_strain_ue", "damage_per_pass",
            "passes_to_failure", "damage_x_m", "wall_s")
    for name, (over, patch) in cases.items():
        summary, x, damage = run(dict(extra, **over), patch)
        results[name] = {k: summary[k] for k in keys}
        profiles[name] = damage
        print(name, json.dumps(results[name]))
    (out / "strain_damage.json").write_text(json.dumps(results, indent=1))
    np.savez(out / "damage.npz", x=x, **{k.replace(" ", "_").replace(",", ""): v
                                          for k, v in profiles.items()})


if __name__ == "__main__":
    main()
