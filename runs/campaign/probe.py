#!/usr/bin/env python3
"""Seconds per iteration of a campaign scene, from a short capped solve (the cost model's input).

    nice -n 5 .venv/bin/python runs/campaign/probe.py fig2 --W 300 [--iterations 100]
    nice -n 5 .venv/bin/python runs/campaign/probe.py fig4 --W 100

Solves the scene of the study at W (fig2: chi^-1 = 78, epsilon = 1e-5, R = 10W; fig4:
t = t_min, delta = delta_c, R = 5W) for a fixed number of BQNLS iterations from the flat
sheet and appends W, ranks, iterations, TAO seconds, load and date to
docs/campaign/probes.csv.  Iteration counts are not estimated here: docs/notes/campaign.md
states how the report scales them.
"""
import argparse
import math
import os
import time

import common as C
import fig2
import fig4

COLUMNS = ["study", "W", "nprocs", "n_vertices", "iterations", "solve_s", "s_per_iteration", "load", "date",
           "commit"]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("study", choices=["fig2", "fig4"])
    ap.add_argument("--W", type=C.positive(), required=True)
    ap.add_argument("--iterations", type=C.positive(int), default=100)
    a = ap.parse_args()
    W = a.W
    if a.study == "fig2":
        text = fig2.winkler_scene(W, 10 * W, 78.0, 1e-5, 1, 1e-6)
    else:
        R = 5 * W
        ts = fig4.thicknesses(W)
        if not ts:
            raise C.BadInput(f"fig4 --W {W:g}: no thickness of fig4.thicknesses() at this W")
        t = ts[0]
        text = fig4.stamp_scene(W, R, t, t * t / 8, W * math.sqrt(t / R), 1e-6)
    path = os.path.join(C.OUT, "probe", f"{a.study}_W{W:g}_np{C.nprocs()}.h5")
    if os.path.exists(path):
        os.remove(path)  # a probe always starts from the flat sheet
    load, date = C.load_average(), time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    C.solve(text, path, sets=[f"solver.max_it={a.iterations}"])
    import h5py

    with h5py.File(path, "r") as f:
        n = int(f.attrs["n_vertices"])
    c = C.file_counts(path)
    row = {"study": a.study, "W": W, "nprocs": c["nprocs"], "n_vertices": n, "iterations": c["iterations"],
           "solve_s": c["solve_s"], "s_per_iteration": c["solve_s"] / max(c["iterations"], 1), "load": load,
           "date": date, "commit": C.commit()}
    C.Table(os.path.join(C.DOCS, "probes.csv"), COLUMNS, ["study", "W", "nprocs", "date"]).put(row)
    print(row)


if __name__ == "__main__":
    C.main_guarded(main, "probe.py")
