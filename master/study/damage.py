"""Fatigue damage along the road, dynamic against static loads (issue 15,
item 4; docs/MODEL.md section 11.4).

The dynamic case is the configured truck with its static wheel loads on the
plate (static_loads = true, which fatigue needs: the asphalt's strain
cycles come from the whole load) on the configured contact patches
(master/data/truck_patches.toml unless the configuration gives patches);
the static case is the same truck on a smooth road (A_r = 0, the paper's
sinusoid), whose tire forces then stay near their static values (DLC
0.003 at 100 x 8 modes, from the basin the tires ride in, against 0.028 on
the rough road). Both give the Miner damage per pass at every point of the line of
strain output points.
"""
from pathlib import Path

import numpy as np

from ..config import read_toml
from ..reference import run_reference

TRUCK_PATCHES = Path(__file__).parents[1] / "data" / "truck_patches.toml"


def damage_cases(config):
    """{'dynamic': config, 'static': config}: the two runs of :func:`damage_study`."""
    changes = dict(static_loads=True, strain=True)
    p = config.pavement
    if not any(getattr(p, f"patch_{k}{i}") for k in "ab" for i in range(1, 5)):
        changes.update(read_toml(TRUCK_PATCHES))
    dynamic = config.replace(**changes)
    return dict(dynamic=dynamic, static=dynamic.replace(A_r=0.0, road=0))


def damage_study(config, out_png=None):
    """Run both cases; returns {case: summary} with each summary's
    ``damage_profile`` (x (m), damage per pass) and, with ``out_png``, draws
    damage along x for both into that file."""
    results = {name: run_reference(case, profile=True)[1]
               for name, case in damage_cases(config).items()}
    if out_png is not None:
        plot_damage(results, out_png)
    return results


def plot_damage(results, out_png):
    """Damage per pass against x, one line per case (log scale)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(8, 3.6))
    for (name, summary), style in zip(results.items(), ("-", "--")):
        x, damage = summary["damage_profile"]
        ax.semilogy(x, np.maximum(damage, 1e-30), style,
                    label=f"{name} loads (max {summary['damage_per_pass']:.3g})")
    ax.set_xlabel("x along tire 1's wheel path (m)")
    ax.set_ylabel("Miner damage per pass")
    ax.set_title("Fatigue damage at the bottom of the asphalt, Asphalt Institute")
    ax.legend()
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
