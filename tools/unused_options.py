#!/usr/bin/env python3
"""List the PETSc options that no solver reads, for the repository's scenes and the
solver variants of the benchmarks (the options manager's warning, collected).

Each scene runs a few iterations in this one process (the manager removes each
solve's options, so the runs do not see each other's), on one rank, without
writing.  Usage: ``python tools/unused_options.py [SCENE.toml ...]``; by default
``runs/*.toml`` and ``runs/validation/*.toml``, each with the default solver and the
benchmarks' variants.  Prints one line per run: the scene, the variant, the
options nobody read ("none" when all were read).
"""
from __future__ import annotations

import glob
import logging
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

# The solver variants benchmarks/run.py compares (solver.* overrides).
VARIANTS = {
    "default (bqnls)": [],
    "blmvm": ["solver.type=blmvm"],
    "blmvm, history 5, scalar": ["solver.type=blmvm", "solver.history=5", "solver.scale_type=scalar"],
    "bncg": ["solver.type=bncg"],
    "bqnktr": ["solver.type=bqnktr"],
    "newton": ["solver.type=newton"],
    "hybrid": ["solver.type=hybrid", "solver.switch_gatol=1e3"],  # switches at once: both stages run
}


def main(argv):
    import petsc4py

    petsc4py.init([sys.argv[0]])
    from petsc4py import PETSc

    from petsheet.app import solve_scene
    from petsheet.model.scene import load_scene

    logging.getLogger("petsheet").setLevel(logging.ERROR)
    paths = argv or sorted(glob.glob(os.path.join(ROOT, "runs", "*.toml"))
                           + glob.glob(os.path.join(ROOT, "runs", "validation", "*.toml")))
    worst = 0
    for path in paths:
        for label, sets in VARIANTS.items():
            scene = load_scene(path, sets + ["solver.max_it=3"])
            res, *_ = solve_scene(scene, comm=PETSc.COMM_SELF, write=False, force=True)
            unused = res.unused_options
            worst = max(worst, len(unused))
            print(f"{os.path.relpath(path, ROOT)}  [{label}]  unused: "
                  f"{', '.join('-' + k for k in unused) if unused else 'none'}", flush=True)
    return 1 if worst else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
