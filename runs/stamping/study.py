#!/usr/bin/env python3
"""The stamping study of docs/notes/stamping.md: F(delta) and U(delta), zones, a small phase grid, penalty walls.

    .venv/bin/python runs/stamping/study.py [OUTDIR] [--part sweep|phase|penalty ...]
    (PETSHEET_NP=1 for one rank per solve)

Every solve runs on PETSHEET_NP ranks (default 2) through the petsheet command line;
result files go to OUTDIR (default out/stamping, not committed) and each part's
summary to docs/stamping/<part>.csv (committed), from which runs/stamping/report.py
rebuilds the tables and the figure of docs/notes/stamping.md.  The sheet is small (W = 40a):
this study checks the machinery; the resolved sweeps are runs/campaign/fig4.py.
"""
import argparse
import csv
import json
import math
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
PS = [os.environ.get("PETSHEET_PYTHON", sys.executable), "-m", "petsheet"]
CSV = os.path.join(ROOT, "docs", "stamping")

sys.path.insert(0, os.path.join(ROOT, "runs", "campaign"))
from common import own_counts  # noqa: E402
from fig4 import stamp_scene  # noqa: E402


def BASE(W, R, kappa, delta, gatol, K_w=None):
    """The study's stamping scene (the campaign's, without checkpoints or progress lines)."""
    return stamp_scene(W, R, math.sqrt(8 * kappa), kappa, delta, gatol, name="stamping-study", K_w=K_w,
                       output=False, monitor_seconds=1e9)


def env():
    e = {k: v for k, v in os.environ.items() if not k.startswith(("OMPI_COMM", "PMIX_"))}
    e.update(OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1", OMP_NUM_THREADS="1", PYTHONPATH=ROOT)
    return e


def petsheet(*args, np_=int(os.environ.get("PETSHEET_NP", "2"))):
    cmd = ["mpirun", "--oversubscribe", "-n", str(np_)] + PS + list(args)
    t = time.time()
    r = subprocess.run(cmd, capture_output=True, text=True, env=env(), cwd=ROOT)
    if r.returncode != 0:
        raise RuntimeError(r.stderr[-2000:])
    return time.time() - t


sys.path.insert(0, ROOT)
from petsheet import theory  # noqa: E402
from petsheet.post import profile  # noqa: E402


def analyze(path):
    from petsheet.post.analysis import analyze as an, load

    return an(load(path))


def solve_record(path):
    """U = U_strain + U_bend, the top shell's reaction and the solve's counts, from a result file."""
    import h5py

    with h5py.File(path) as f:
        e, c = dict(f["energy"].attrs), own_counts(f.attrs)
    return {"U": e["strain"] + e["bend"], "F_top": e["reaction_top"], "iterations": c["iterations"],
            "evals": c["evaluations"], "solve_s": c["solve_s"]}


def part_sweep(out, W=40, R=200, kappa=0.00125):
    """Close the gap from wide to narrow with continuation (Fig. 4A)."""
    scene = os.path.join(out, "sweep.toml")
    with open(scene, "w") as fh:
        fh.write(BASE(W, R, kappa, 0.5, 1e-7))
    deltas = [1.2, 0.8, 0.55, 0.4, 0.3, 0.25, 0.2, 0.17, 0.15]
    wall = petsheet("sweep", scene, "--param", "delta", "--values", *map(str, deltas), "--continuation",
                    "-o", os.path.join(out, "sweep"), "-q")
    with open(os.path.join(out, "sweep", "summary.csv")) as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        r.update(W=W, R=R, kappa=kappa, sweep_wall_s=wall)
        sp = profile.stamp_profile(analyze(os.path.join(out, "sweep", r["file"])))
        r.update(zones=sp["sequence"], regime=sp["regime"], L1_zones=sp["L1"], L2_zones=sp["L2"])
    return {"W": W, "R": R, "kappa": kappa, "wall_s": wall, "rows": rows}


def part_phase(out, W=40, R=200):
    """A small grid over delta and t: which regime each run lands in (Fig. 4B)."""
    grid = []
    for kappa in (0.02, 0.005, 0.00125):
        for delta in (0.1, 0.25, 0.6, 1.5):
            name = f"phase_k{kappa}_d{delta}"
            scene = os.path.join(out, name + ".toml")
            with open(scene, "w") as fh:
                fh.write(BASE(W, R, kappa, delta, 1e-6))
            path = os.path.join(out, name + ".h5")
            wall = petsheet("run", scene, "-o", path, "-q") if not os.path.exists(path) else math.nan
            a = analyze(path)
            st = a.stamp
            sp = profile.stamp_profile(a)
            fit = profile.fit_m(a.wrinkle_profile.r, a.wrinkle_profile.m)
            t = st.theory["thickness"]
            grid.append({"W": W, "R": R, "kappa": kappa, "delta": delta, "t": t, "regime": sp["regime"],
                         "zones": sp["sequence"], "zones_contact": "|".join(z for z, _, _ in profile.runs([str(z) for z in st.zones])),
                         "L1": sp["L1"], "L2": sp["L2"], "L1_contact": st.L1, "L2_contact": st.L2,
                         "contact_top": st.contact_fraction_top, "has_wrinkles": a.has_wrinkles,
                         "m_edge": a.m_edge, "m0_fit": fit["m0"], "lambda_edge": a.lambda_edge,
                         "lambda_curv": sp["lambda_curv"], "lambda_gap_edge": float(theory.wavelength_gap(W, delta, R)),
                         "half_height_edge_over_delta": a.wrinkle_profile.half_height[-2] / delta,
                         "delta_bar": st.theory["delta_bar"], "delta_c": st.theory["delta_c"],
                         **solve_record(path), "wall_s": wall})
            print(grid[-1], flush=True)
    return {"W": W, "R": R, "grid": grid}


def part_penalty(out, W=40, R=200, kappa=0.00125, delta=0.3):
    """Exact bounds against penalty walls of growing stiffness."""
    rows = []
    for mode, K_w in [("exact", None), ("penalty", 1e-2), ("penalty", 1e-1), ("penalty", 1.0),
                      ("penalty", 10.0), ("penalty", 100.0)]:
        name = f"pen_{mode}_{K_w}"
        scene = os.path.join(out, name + ".toml")
        text = BASE(W, R, kappa, delta, 1e-7, K_w=K_w if mode == "penalty" else None)
        with open(scene, "w") as fh:
            fh.write(text)
        path = os.path.join(out, name + ".h5")
        wall = petsheet("run", scene, "-o", path, "-q")
        import h5py

        with h5py.File(path) as f:
            h = f["state/deflection"][...]
        a = analyze(path)
        rec = solve_record(path)
        rows.append({"W": W, "R": R, "kappa": kappa, "delta": delta, "mode": mode, "K_w": K_w,
                     "U": rec["U"], "F_top": rec["F_top"],
                     "penetration": float(max(h.max() - delta, -delta - h.min(), 0.0)),
                     "L1": a.stamp.L1, "L2": a.stamp.L2, "iterations": rec["iterations"],
                     "evals": rec["evals"], "solve_s": rec["solve_s"], "wall_s": wall})
        print(rows[-1], flush=True)
    ex = rows[0]
    for r in rows:
        r["err_U"] = abs(r["U"] - ex["U"]) / ex["U"]
        r["err_F"] = abs(r["F_top"] - ex["F_top"]) / ex["F_top"] if ex["F_top"] else math.nan
    return {"W": W, "R": R, "kappa": kappa, "delta": delta, "rows": rows}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("out", nargs="?", default=os.path.join(ROOT, "out", "stamping"))
    ap.add_argument("--part", nargs="*", default=["sweep", "phase", "penalty"])
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    os.makedirs(CSV, exist_ok=True)
    res_path = os.path.join(a.out, "study.json")
    res = json.load(open(res_path)) if os.path.exists(res_path) else {}
    for part in a.part:
        load = os.getloadavg()[0]
        res[part] = {"sweep": part_sweep, "phase": part_phase, "penalty": part_penalty}[part](a.out)
        res[part]["date"] = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
        with open(res_path, "w") as fh:
            json.dump(res, fh, indent=1)
        rows = res[part].get("rows", res[part].get("grid"))
        for r in rows:
            r.update(date=res[part]["date"], load=f"{load:.2f}", nprocs=os.environ.get("PETSHEET_NP", "2"))
        cols = list(dict.fromkeys(k for r in rows for k in r))
        with open(os.path.join(CSV, part + ".csv"), "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=cols)
            w.writeheader()
            w.writerows(rows)
        print(f"wrote {os.path.join(CSV, part + '.csv')}", flush=True)


if __name__ == "__main__":
    main()
