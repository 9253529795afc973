#!/usr/bin/env python3
"""Tables and Fig. 2G/H-style plots for docs/notes/validation.md from the validation sweeps.

    .venv/bin/python runs/validation/report.py            # from the committed summaries
    .venv/bin/python runs/validation/report.py OUTDIR     # copy OUTDIR/*/summary.csv first

The sweeps (runs/validation/run.sh) write OUTDIR/<series>/summary.csv; with OUTDIR
given they are copied into docs/validation/data/<series>.csv (committed, so the tables
and figures rebuild from the repository alone) and the deepest points' top views and
stress profiles are drawn from the result files.  Prints the Markdown table and writes
docs/validation_fig2g.png and docs/validation_fig2h.png.  Theory curves come from
:mod:`petsheet.theory` (the appendix's full energy expressions).
"""
import csv
import glob
import math
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, ROOT)

from petsheet import theory as T  # noqa: E402


def num(x):
    try:
        return float(x)
    except (TypeError, ValueError):
        return math.nan


DATA = os.path.join(ROOT, "docs", "validation", "data")


def collect(outdir):
    """Copy each sweep's summary.csv into docs/validation/data/<series>.csv."""
    import shutil

    os.makedirs(DATA, exist_ok=True)
    for p in sorted(glob.glob(os.path.join(outdir, "*", "summary.csv"))):
        shutil.copyfile(p, os.path.join(DATA, os.path.basename(os.path.dirname(p)) + ".csv"))


def load(data=DATA):
    series = {}
    for p in sorted(glob.glob(os.path.join(data, "*.csv"))):
        with open(p) as fh:
            series[os.path.splitext(os.path.basename(p))[0]] = list(csv.DictReader(fh))
    return series


def lattice_lambda(r):
    """λ/a of the edge annulus (W from L and L/W, else from the series name)."""
    L, LW = num(r.get("L")), num(r.get("L_over_W"))
    W = L / LW if math.isfinite(L) and LW > 0 else math.nan
    return num(r["lambda_over_W"]) * W


def table(series):
    lines = ["| series | ε | χ⁻¹ | ε/χ | iterations | wall (s) | L/W | ± | L/W ITFT | ΔL | method | λ/W | λ/a | λ/W ITFT | Δλ | U_strain/U_bare | (U_bend+U_sub)/U_bare | U_strain/(U_bend+U_sub) |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, rows in series.items():
        for r in rows:
            L, Lt, lam, lamt = num(r["L_over_W"]), num(r["L_itft_over_W"]), num(r["lambda_over_W"]), num(r["lambda_itft_over_W"])
            dL = (L - Lt) / Lt if math.isfinite(L) else math.nan
            dl = (lam - lamt) / lamt if math.isfinite(lam) else math.nan
            f = lambda v, s="{:.3f}": "—" if not math.isfinite(v) else s.format(v)  # noqa: E731
            lines.append(f"| {name} | {num(r['epsilon']):.3g} | {1 / num(r['chi']):.0f} | {num(r['epsilon_over_chi']):.3g} | "
                         f"{r['iterations']} | {num(r['wall_time']):.0f} | {f(L)} | {f(num(r['L_error_over_W']) / 2)} | "
                         f"{f(Lt)} | {f(dL, '{:+.1%}')} | "
                         f"{r['L_method']} | {f(lam, '{:.4f}')} | {f(lattice_lambda(r), '{:.1f}')} | {f(lamt, '{:.4f}')} | "
                         f"{f(dl, '{:+.1%}')} | "
                         f"{num(r['U_strain_over_U_bare']):.3f} | {num(r['U_bend_plus_sub_over_U_bare']):.3f} | "
                         f"{num(r['strain_over_bend_plus_sub']):.3f} |")
    return "\n".join(lines)


def plots(series):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    marks = {"w100_chi78": ("o", "tab:blue"), "w100_chi156": ("s", "tab:green"), "w200_chi78": ("D", "tab:red")}
    fig, ax = plt.subplots(1, 2, figsize=(10, 4), dpi=130)
    ec_all = [num(r["epsilon_over_chi"]) for rows in series.values() for r in rows]
    g = np.geomspace(min(ec_all) / 2, max(ec_all) * 1.5, 200)
    for name, rows in series.items():
        mk, c = marks.get(name, ("x", "k"))
        ec = [num(r["epsilon_over_chi"]) for r in rows]
        ax[0].errorbar(ec, [num(r["L_over_W"]) for r in rows], yerr=[num(r["L_error_over_W"]) / 2 for r in rows],
                       fmt=mk, color=c, capsize=2, label=f"L/W {name}")
        ax[1].plot(ec, [num(r["lambda_over_W"]) for r in rows], mk, color=c, label=f"λ/W {name}")
        ax[1].plot(ec, [num(r["lambda_itft_over_W"]) for r in rows], "-", color=c, lw=1, label=f"ITFT {name}")
    ax[0].plot(g, np.minimum(2 ** (4 / 3) * g ** (1 / 6), 1), "k-", lw=1, label=r"ITFT $2^{4/3}(\epsilon/\chi)^{1/6}$")
    for a in ax:
        a.axvline(2 ** -8, ls="--", color="gray", lw=1)
        a.set_xscale("log")
        a.set_xlabel(r"$\epsilon/\chi$")
        a.legend(fontsize=8)
    ax[0].set_ylabel("L / W")
    ax[1].set_ylabel(r"$\lambda$ / W (edge annulus)")
    fig.tight_layout()
    fig.savefig(os.path.join(ROOT, "docs", "validation_fig2g.png"))
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(6, 4.2), dpi=130)
    for name, rows in series.items():
        mk, c = marks.get(name, ("x", "k"))
        ec = [num(r["epsilon_over_chi"]) for r in rows]
        ax.plot(ec, [num(r["U_bend_plus_sub_over_U_bare"]) for r in rows], mk, color="tab:red", mfc="none" if "156" in name else "tab:red", label=f"(U_bend+U_sub)/U_bare {name}")
        ax.plot(ec, [num(r["U_strain_over_U_bare"]) for r in rows], mk, color="tab:blue", mfc="none" if "156" in name else "tab:blue", label=f"U_strain/U_bare {name}")
    # The appendix's full expressions (petsheet.theory.energies), per chi of a series.
    for chi_inv, ls in sorted({(round(1 / num(r["chi"])), "-" if round(1 / num(r["chi"])) == 78 else ":")
                               for rows in series.values() for r in rows}):
        th = [T.energies(e / chi_inv, 1.0 / chi_inv, 1.0, 1.0, 1.0) for e in g]
        ub = T.U_bare(1.0, 1.0, 1.0)
        ax.plot(g, [t["U_bend_plus_sub"] / ub for t in th], ls, color="tab:red", lw=1,
                label=f"ITFT (U_bend+U_sub)/U_bare, χ⁻¹ = {chi_inv}")
        ax.plot(g, [t["U_strain"] / ub for t in th], ls, color="tab:blue", lw=1,
                label=f"ITFT U_strain/U_bare (two terms), χ⁻¹ = {chi_inv}")
    ax.axvline(2 ** -8, ls="--", color="gray", lw=1)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(r"$\epsilon/\chi$")
    ax.set_ylabel(r"energy / $U_{bare}$")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(os.path.join(ROOT, "docs", "validation_fig2h.png"))
    plt.close(fig)


def figures_of(outdir, series):
    from petsheet.post.analysis import analyze, load
    from petsheet.post.plots import analysis_plots

    made = []
    for name, rows in series.items():
        if name.endswith("_more"):  # points between a chain's own: its deepest is not the chain's
            continue
        wr = [r for r in rows if r["has_wrinkles"] == "True"]
        if wr:
            r = wr[-1]
            res = load(os.path.join(outdir, name, r["file"]))
            made += analysis_plots(res, analyze(res), os.path.join(ROOT, "docs", "validation"),
                                   stem=f"{name}_eps{num(r['epsilon']):.3g}")
    return made


if __name__ == "__main__":
    outdir = sys.argv[1] if len(sys.argv) > 1 else None
    if outdir:
        collect(outdir)
    s = load()
    print(table(s))
    plots(s)
    if outdir:
        for p in figures_of(outdir, s):
            print("wrote", p)
