#!/usr/bin/env -S .venv/bin/python
"""The stamping study of docs/stamping.md: F(delta) and U(delta), zones, phase diagram, penalty walls.

    .venv/bin/python runs/stamping/study.py [OUTDIR] [--part sweep|phase|penalty ...]
    (PETSHEET_NP=1 for one rank per solve)

Every solve runs on 2 ranks through the petsheet command line; results (JSON) and
figures (PNG) go to OUTDIR (default out/stamping) and the figures also to docs/.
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
PS = [os.path.join(ROOT, ".venv", "bin", "petsheet")]

BASE = """
terms = ["strain", "bend"]
confinement = "stamp"
[sheet]
W = {W}
perturbation = 0.01
seed = 1
[physics]
R = {R}
kappa = {kappa}
delta = {delta}
[solver]
gatol = {gatol}
monitor_seconds = 1e9
"""


def env():
    e = {k: v for k, v in os.environ.items() if not k.startswith(("OMPI_COMM", "PMIX_"))}
    e.update(OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1", OMP_NUM_THREADS="1")
    return e


def petsheet(*args, np_=int(os.environ.get("PETSHEET_NP", "2"))):
    cmd = ["mpirun", "-n", str(np_)] + PS + list(args)
    t = time.time()
    r = subprocess.run(cmd, capture_output=True, text=True, env=env(), cwd=ROOT)
    if r.returncode != 0:
        raise RuntimeError(r.stderr[-2000:])
    return time.time() - t


def analyze(path):
    sys.path.insert(0, ROOT)
    from petsheet.post.analysis import analyze as an, load

    return an(load(path))


def part_sweep(out, W=40, R=200, kappa=0.00125):
    """Close the gap from wide to narrow with continuation (Fig. 4A)."""
    scene = os.path.join(out, "sweep.toml")
    with open(scene, "w") as fh:
        fh.write(BASE.format(W=W, R=R, kappa=kappa, delta=0.5, gatol=1e-7))
    deltas = [1.2, 0.8, 0.55, 0.4, 0.3, 0.25, 0.2, 0.17, 0.15]
    wall = petsheet("sweep", scene, "--param", "delta", "--values", *map(str, deltas), "--continuation",
                    "-o", os.path.join(out, "sweep"), "-q")
    with open(os.path.join(out, "sweep", "summary.csv")) as fh:
        rows = list(csv.DictReader(fh))
    return {"W": W, "R": R, "kappa": kappa, "wall_s": wall, "rows": rows}


def part_phase(out, W=40, R=200):
    """A small grid over delta and t: which regime each run lands in (Fig. 4B)."""
    grid = []
    for kappa in (0.02, 0.005, 0.00125):
        for delta in (0.1, 0.25, 0.6, 1.5):
            name = f"phase_k{kappa}_d{delta}"
            scene = os.path.join(out, name + ".toml")
            with open(scene, "w") as fh:
                fh.write(BASE.format(W=W, R=R, kappa=kappa, delta=delta, gatol=1e-6))
            path = os.path.join(out, name + ".h5")
            if not os.path.exists(path):
                petsheet("run", scene, "-o", path, "-q")
            a = analyze(path)
            st = a["stamp"]
            zones = st["zones"]
            top = st["contact_fraction_top"]
            regime = classify(a["has_wrinkles"], top, zones)
            t = st["theory"]["thickness"]
            grid.append({"kappa": kappa, "delta": delta, "t": t, "regime": regime, "L1": st["L1"], "L2": st["L2"],
                         "contact_top": top, "has_wrinkles": a["has_wrinkles"], "m_edge": a["m_edge"],
                         "delta_bar": st["theory"]["delta_bar"], "delta_c": st["theory"]["delta_c"]})
            print(grid[-1], flush=True)
    plot_phase(grid, W, R, os.path.join(ROOT, "docs", "stamping_phase.png"))
    return {"W": W, "R": R, "grid": grid}


def classify(has_wrinkles, top, zones):
    """The regime of one stamped sheet, from its analysis."""
    if not has_wrinkles:
        return "near-bare"
    if top == 0:
        return "no top contact"
    if "gap" in zones and "curvature" in zones:
        return "3-zone"
    if "gap" in zones:
        return "2-zone"
    return "curvature-limited"


def plot_phase(grid, W, R, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    colors = {"no top contact": "tab:purple", "2-zone": "tab:orange", "3-zone": "gold", "near-bare": "tab:gray",
              "curvature-limited": "tab:cyan"}
    fig, ax = plt.subplots(figsize=(6, 4.5), dpi=130)
    for reg, c in colors.items():
        sel = [g for g in grid if g["regime"] == reg]
        ax.scatter([1 / g["t"] for g in sel], [g["delta"] for g in sel], c=c, s=80, label=reg, edgecolors="k")
    tinv = np.geomspace(min(1 / g["t"] for g in grid) / 1.5, max(1 / g["t"] for g in grid) * 1.5, 100)
    t = 1 / tinv
    ax.plot(tinv, t, "k-", lw=1, label=r"$\delta = t$")
    ax.plot(tinv, W ** 0.6 * R ** -0.3 * t ** 0.7, "k--", lw=1, label=r"$\bar\delta = W^{3/5}R^{-3/10}t^{7/10}$")
    ax.plot(tinv, W * np.sqrt(t / R), "k:", lw=1.5, label=r"$\delta_c = W\sqrt{t/R}$")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(r"$a/t$ (inverse thickness)")
    ax.set_ylabel(r"$\delta/a$ (half gap)")
    ax.set_title(f"stamping regimes, W = {W:g}a, R = {R:g}a")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def part_penalty(out, W=40, R=200, kappa=0.00125, delta=0.3):
    """Exact bounds against penalty walls of growing stiffness."""
    rows = []
    for mode, K_w in [("exact", None), ("penalty", 1e-2), ("penalty", 1e-1), ("penalty", 1.0),
                      ("penalty", 10.0), ("penalty", 100.0)]:
        name = f"pen_{mode}_{K_w}"
        scene = os.path.join(out, name + ".toml")
        text = BASE.format(W=W, R=R, kappa=kappa, delta=delta, gatol=1e-7)
        if mode == "penalty":
            text = text.replace('"stamp"', '"penalty"').replace(f"delta = {delta}", f"delta = {delta}\nK_w = {K_w}")
        with open(scene, "w") as fh:
            fh.write(text)
        path = os.path.join(out, name + ".h5")
        wall = petsheet("run", scene, "-o", path, "-q")
        import h5py
        import numpy as np

        with h5py.File(path) as f:
            e = dict(f["energy"].attrs)
            h = f["state/deflection"][...]
            it, nf, ws = int(f.attrs["iterations"]), int(f.attrs["function_evaluations"]), float(f.attrs["wall_time"])
        a = analyze(path)
        rows.append({"mode": mode, "K_w": K_w, "U": e["strain"] + e["bend"], "F_top": e["reaction_top"],
                     "penetration": float(max(h.max() - delta, -delta - h.min(), 0.0)),
                     "L1": a["stamp"]["L1"], "L2": a["stamp"]["L2"], "iterations": it, "evals": nf,
                     "solve_s": ws})
        print(rows[-1], flush=True)
    ex = rows[0]
    for r in rows[1:]:
        r["err_U"] = abs(r["U"] - ex["U"]) / ex["U"]
        r["err_F"] = abs(r["F_top"] - ex["F_top"]) / ex["F_top"] if ex["F_top"] else math.nan
    return {"W": W, "R": R, "kappa": kappa, "delta": delta, "rows": rows}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("out", nargs="?", default=os.path.join(ROOT, "out", "stamping"))
    ap.add_argument("--part", nargs="*", default=["sweep", "phase", "penalty"])
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    res_path = os.path.join(a.out, "study.json")
    res = json.load(open(res_path)) if os.path.exists(res_path) else {}
    for part in a.part:
        res[part] = {"sweep": part_sweep, "phase": part_phase, "penalty": part_penalty}[part](a.out)
        res[part]["date"] = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
        with open(res_path, "w") as fh:
            json.dump(res, fh, indent=1)
    print(f"wrote {res_path}")


if __name__ == "__main__":
    main()
