"""Writes tests/data/before_tail.npz: the reference solver's rows before the
static tail existed, for tests/test_static_tail.py's bit-identity check.

Run it with the package of commit db800cc first on the path, e.g.

    git worktree add --detach /tmp/before db800cc
    PYTHONPATH=/tmp/before .venv/bin/python tests/data/make_before_tail.py tests/data/before_tail.npz
"""
import sys

import numpy as np

from master.config import load_config
from master.reference import run_reference

COMMON = ["NM=40", "NN=5", "duration=0.12", "preroll=0.5", "run_in=0.05", "dt=1.25e-4"]
CASES = {"zhai_fused": COMMON,
         "exponential_numpy": COMMON + ["integrator=1", "dt=1e-3", "fast_kernel=false"]}


def main(path):
    out = {}
    for name, overrides in CASES.items():
        rows, _ = run_reference(load_config(overrides=overrides))
        for column in rows.dtype.names:
            out[f"{name}/{column}"] = rows[column]
    np.savez_compressed(path, **out)


if __name__ == "__main__":
    main(sys.argv[1])
