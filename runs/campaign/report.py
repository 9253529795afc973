#!/usr/bin/env python3
"""Rebuild docs/notes/campaign.md's tables and figures from the committed CSV summaries.

    .venv/bin/python runs/campaign/report.py

Reads docs/campaign/fig2.csv, fig2_annuli.csv, fig4.csv, fig4_annuli.csv; writes the
figures to docs/campaign/*.png and replaces every block
``<!-- report:NAME -->`` ... ``<!-- /report:NAME -->`` of docs/notes/campaign.md by the
table NAME.  No solve, no result file: everything comes from the CSVs.
"""
import argparse
import csv
import math
import os
import statistics
import sys
from collections import defaultdict

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import common as C  # noqa: E402
from petsheet import theory as T  # noqa: E402
import fig2  # noqa: E402
import fig4  # noqa: E402

DOC = os.path.join(C.ROOT, "docs", "notes", "campaign.md")
VALIDATION_DOC = os.path.join(C.ROOT, "docs", "notes", "validation.md")  # its block paper-point
# The guide's Validation page: it carries whichever of these blocks it names (results, no history).
GUIDE_DOC = os.path.join(C.ROOT, "docs", "validation.md")
FONT = 8  # legends and labels (the issue: no font size 6)
YMIN_LAMBDA_R, YMAX_LAMBDA_R = 0.5, 1.5  # fig2_lambda_r's frame in lambda/lambda_ITFT; rare annuli outside: marked at its edge


def read(name):
    path = os.path.join(C.DOCS, name)
    if not os.path.exists(path):
        return []
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def num(v):
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def f(x, spec="{:.3g}"):
    x = num(x) if not isinstance(x, (int, float)) else x
    return "—" if not math.isfinite(x) else spec.format(x)


def pct(a, b):
    a, b = num(a), num(b)
    return "—" if not (math.isfinite(a) and math.isfinite(b) and b) else f"{100 * (a / b - 1):+.1f} %"


def save(fig, name, layout=True):
    """Lay out (unless done already), write docs/campaign/NAME and close a figure; returns the path."""
    import matplotlib.pyplot as plt

    if layout:
        fig.tight_layout()
    path = os.path.join(C.DOCS, name)
    fig.savefig(path)
    plt.close(fig)
    return path


def table(head, rows):
    return ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] + ["| " + " | ".join(map(str, r)) + " |"
                                                                        for r in rows]


# ---------------------------------------------------------------------------------------------- Fig. 2
def fig2_points(rows):
    out = []
    for r in sorted(rows, key=lambda r: (r["study"], num(r["W"]), num(r["chi_inv"]), num(r["seed"]), r["gtol_rule"],
                                         -num(r["epsilon"]))):
        ub = num(r["U_bare"])
        out.append([r["study"], f(r["W"], "{:g}"), f(r["chi_inv"], "{:g}"), f(r["epsilon"]), f(r["eps_over_chi"]),
                    r["seed"], r["gtol_rule"],
                    f"{f(r['L_over_W'])} ± {f(num(r['L_err_over_W']) / 2)}" if math.isfinite(num(r["L_err_over_W"]))
                    else f(r["L_over_W"]), f(r["L_over_W_itft"]), pct(r["L_over_W"], r["L_over_W_itft"]),
                    f(r["lambda_over_a"]), f"{f(r['lambda_fit_over_a'])} ± {f(r['lambda_fit_err_over_a'], '{:.1g}')}",
                    f"{f(r['m0_fit'], '{:.0f}')} {f(r['m_slope_fit'], '{:+.2f}')} r/a",
                    f(num(r["lambda_itft_over_W"]) * num(r["W"])), pct(r["lambda_over_a"],
                                                                       num(r["lambda_itft_over_W"]) * num(r["W"])),
                    f(num(r["U_strain"]) / ub), f(num(r["U_strain_itft"]) / ub), f(num(r["U_strain_numeric"]) / ub),
                    f((num(r["U_bend"]) + num(r["U_sub"])) / ub), f(num(r["U_bend_sub_itft"]) / ub),
                    f(bend_sub_exact(r) / ub), r["iterations"], f(r["wall_s"], "{:.0f}"),
                    r["reason"].replace("CONVERGED_", "")])
    return table(["study", "W/a", "χ⁻¹", "ε", "ε/χ", "seed", "rule", "L/W ± ½FWHM", "L/W ITFT", "ΔL", "λ/a (edge)",
                  "λ_fit/a (m = s r)", "free fit m(r)", "λ/a ITFT", "Δλ", "U_s/U_bare", "ITFT 2-term", "ITFT numeric",
                  "(U_b+U_sub)/U_bare", "ITFT (Eq. UReg)", "ITFT exact", "iterations", "wall (s)", "stop"], out)


def bend_sub_exact(r):
    """A row's untruncated ITFT bending + substrate energy (``theory.U_bend_plus_sub_exact``), in the row's units.

    Computed here from the row's parameters (epsilon, chi, W, R; Y from its U_bare), not read
    from the CSV: the column came after most rows, whose result files are gone.
    """
    W, R, ci = num(r["W"]), num(r["R"]), num(r["chi_inv"])
    if not (math.isfinite(R) and math.isfinite(W) and ci > 0):  # no sphere or no substrate: no ITFT
        return math.nan
    Y = num(r["U_bare"]) / T.U_bare(1.0, W, R)
    return T.U_bend_plus_sub_exact(num(r["epsilon"]), 1.0 / ci, Y, W, R)


ENERGY_W, ENERGY_R = 300.0, 3000.0  # Fig. 2H's sheet and sphere: the rows drawn and the theory's curves


def _energy_rows(rows, W=ENERGY_W, R=ENERGY_R):
    """The wrinkled series and paper rows at W and R, deepest last per chain."""
    return sorted((r for r in rows if r["study"] in ("series", "paper") and num(r["W"]) == W and num(r["R"]) == R
                   and math.isfinite(num(r["U_bend_sub_itft"]))),
                  key=lambda r: (num(r["chi_inv"]), r["study"], -num(r["eps_over_chi"])))


def energies(rows):
    """Fig. 2H in numbers: each W = 300a wrinkled point's energies against ITFT's full expressions.

    Ends with the pooled fit of the bending + substrate shortfall, 1 - measured/ITFT (Eq.
    UReg), as a power of eps/chi: how fast the measured energy approaches the asymptote.
    """
    out, shortfall = [], []
    for r in _energy_rows(rows):
        ub = num(r["U_bare"])
        bs, ureg, exact = num(r["U_bend"]) + num(r["U_sub"]), num(r["U_bend_sub_itft"]), bend_sub_exact(r)
        out.append([r["study"], f(r["chi_inv"], "{:g}"), f(r["epsilon"]), f(r["eps_over_chi"]),
                    f(num(r["U_strain"]) / ub, "{:.4f}"), f(num(r["U_strain_itft"]) / ub, "{:.4f}"),
                    pct(r["U_strain"], r["U_strain_itft"]), pct(r["U_strain"], r["U_strain_numeric"]),
                    f(bs / ub, "{:.4f}"), f(ureg / ub, "{:.4f}"), f(exact / ub, "{:.4f}"),
                    f(bs / ureg, "{:.2f}"), f(bs / exact, "{:.2f}")])
        if r["study"] == "series" and bs < ureg:
            shortfall.append((num(r["eps_over_chi"]), 1 - bs / ureg))
    lines = table(["study", "χ⁻¹", "ε", "ε/χ", "U_s/U_bare", "ITFT 2-term", "Δ (2-term)", "Δ (numeric)",
                   "(U_b+U_sub)/U_bare", "ITFT (Eq. UReg)", "ITFT exact", "measured/UReg", "measured/exact"], out)
    fits = []
    for cut in (math.inf, 1e-4):  # all the points, and the deep ones alone: is it one power?
        xs, ys = [a for a, _ in shortfall if a < cut], [b for a, b in shortfall if a < cut]
        p, dp = loglog_slope(xs, ys)
        if math.isfinite(p):
            _, c, _ = loglog_fit(xs, ys)
            fits.append(f"{math.exp(c):.3g} (ε/χ)^{p:.2f} (± {dp:.1g}) over {'all ' if cut == math.inf else ''}"
                        f"{len(xs)} points" + ("" if cut == math.inf else f" at ε/χ < {cut:g}"))
    if fits:
        lines += ["", "Bending + substrate, the wrinkled series points below Eq. UReg: 1 − measured/UReg = "
                  + "; ".join(fits) + "."]
    return lines


def agreement(rows):
    """Points within 10 % of ITFT in L and in lambda, by series (W, chi^-1, study)."""
    g = defaultdict(list)
    for r in rows:
        g[(r["study"], num(r["W"]), num(r["chi_inv"]), r["gtol_rule"])].append(r)
    out = []
    for (study, W, ci, rule), rs in sorted(g.items()):
        wr = [r for r in rs if math.isfinite(num(r["L_over_W"])) and math.isfinite(num(r["L_over_W_itft"]))]
        okL = sum(abs(num(r["L_over_W"]) / num(r["L_over_W_itft"]) - 1) < 0.1 for r in wr)
        lw = [r for r in rs if math.isfinite(num(r["lambda_over_a"]))]
        okl = sum(abs(num(r["lambda_over_a"]) / (num(r["lambda_itft_over_W"]) * W) - 1) < 0.1 for r in lw)
        itft = [r for r in rs if math.isfinite(num(r["U_strain_itft"]))]
        okU = sum(abs(num(r["U_strain"]) / num(r["U_strain_itft"]) - 1) < 0.1 for r in itft)
        out.append([study, f"{W:g}", f"{ci:g}", rule, len(rs), f"{okL} of {len(wr)}", f"{okl} of {len(lw)}",
                    f"{okU} of {len(itft)}"])
    return table(["study", "W/a", "χ⁻¹", "rule", "points", "L within 10 %", "λ within 10 %",
                  "U_strain within 10 % (2-term)"], out)


def spread(rows):
    """Seeds, W-convergence and stopping rule, side by side at the same (chi^-1, epsilon)."""
    g = defaultdict(list)
    for r in rows:
        if num(r["chi_inv"]) == 78 and r["study"] in ("validation", "seeds", "wconv", "rule", "series"):
            g[f(r["epsilon"])].append(r)
    out = []
    for eps, rs in sorted(g.items(), key=lambda kv: -num(kv[0])):
        if len(rs) < 2:
            continue
        for r in sorted(rs, key=lambda r: (num(r["W"]), r["study"], r["seed"], r["gtol_rule"])):
            out.append([eps, f(r["W"], "{:g}"), r["study"], r["seed"], r["gtol_rule"], f(r["L_over_W"]),
                        f(r["lambda_over_a"]), f(num(r["lambda_over_a"]) / num(r["W"])), f(r["lambda_fit_over_a"]),
                        f(num(r["U_strain"]) / num(r["U_bare"])), f(r["grad_norm"], "{:.1e}"), r["iterations"],
                        f(r["wall_s"], "{:.0f}")])
    return table(["ε (χ⁻¹ = 78)", "W/a", "study", "seed", "rule", "L/W", "λ/a", "λ/W", "λ_fit/a", "U_s/U_bare",
                  "final |g|", "iterations", "wall (s)"], out)


def paper_point(rows):
    """The paper's own scene (study ``paper``: W = 300a, R = 3000a, chi^-1 = 78), against ITFT."""
    out = []
    for r in (r for r in rows if r["study"] == "paper" and r["gtol_rule"] == "paper"):
        ub, W = num(r["U_bare"]), num(r["W"])
        lam_itft = num(r["lambda_itft_over_W"]) * W
        out += [["L/W (± ½ FWHM)", f"{f(r['L_over_W'])} ± {f(num(r['L_err_over_W']) / 2)}", f(r["L_over_W_itft"]),
                 pct(r["L_over_W"], r["L_over_W_itft"])],
                ["λ/a at the edge", f(r["lambda_over_a"]), f(lam_itft), pct(r["lambda_over_a"], lam_itft)],
                ["λ_fit/a (m = s r)", f"{f(r['lambda_fit_over_a'])} ± {f(r['lambda_fit_err_over_a'], '{:.1g}')}",
                 f(lam_itft), pct(r["lambda_fit_over_a"], lam_itft)],
                ["U_strain/U_bare (ITFT: 2-term; numeric)", f(num(r["U_strain"]) / ub, "{:.4f}"),
                 f"{f(num(r['U_strain_itft']) / ub, '{:.4f}')}; {f(num(r['U_strain_numeric']) / ub, '{:.4f}')}",
                 f"{pct(r['U_strain'], r['U_strain_itft'])}; {pct(r['U_strain'], r['U_strain_numeric'])}"],
                ["(U_bend + U_sub)/U_bare", f((num(r["U_bend"]) + num(r["U_sub"])) / ub, "{:.4f}"),
                 f(num(r["U_bend_sub_itft"]) / ub, "{:.4f}"),
                 pct(num(r["U_bend"]) + num(r["U_sub"]), r["U_bend_sub_itft"])],
                ["stop", r["reason"].replace("CONVERGED_", ""), r"Σ_α\|∇_α E\| < 5e-7 k a", ""],
                ["iterations, elapsed (s), TAO (s), all pieces", f"{r['iterations']}, {f(r['wall_s'], '{:.0f}')}, "
                 f"{f(r['solve_s'], '{:.0f}')}", "", ""]]
    return table(["W = 300a, R = 3000a, χ⁻¹ = 78, ε = 4.17e-6", "measured", "ITFT", "Δ"], out)


def plot_fig2(rows, annuli):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    if not rows:
        return []
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(9, 5.0), dpi=130)
    groups = defaultdict(list)
    for r in rows:
        groups[(r["study"], num(r["W"]), num(r["chi_inv"]), r["gtol_rule"])].append(r)
    # one colour and marker per group in both figures: past ten groups the colours repeat, the markers do not
    style = {k: (f"C{i % 10}", "os^Dv"[i // 10 % 5]) for i, k in enumerate(sorted(groups))}
    e = np.geomspace(1e-6, T.WRINKLING_THRESHOLD, 100)
    ax.plot(e, [T.core_radius(x, 1.0, 1.0) for x in e], "k-", lw=1, label=r"ITFT $2^{4/3}(\epsilon/\chi)^{1/6}$")
    xs = []  # the eps/chi drawn, for the ticks of the lambda panel
    for (study, W, ci, rule), rs in sorted(groups.items()):
        rs = [r for r in rs if math.isfinite(num(r["L_over_W"]))]
        if not rs:
            continue
        xs += [num(r["eps_over_chi"]) for r in rs]
        lab = f"{study}, W = {W:g}a, χ⁻¹ = {ci:g}" + ("" if rule.startswith("gatol") else f", {rule}")
        err = [num(r["L_err_over_W"]) / 2 if math.isfinite(num(r["L_err_over_W"])) else 0.0 for r in rs]
        c, mk = style[(study, W, ci, rule)]
        ax.errorbar([num(r["eps_over_chi"]) for r in rs], [num(r["L_over_W"]) for r in rs], yerr=err, fmt=mk,
                    color=c, ms=4, capsize=2, label=lab)
        bx.plot([num(r["eps_over_chi"]) for r in rs],
                [num(r["lambda_over_a"]) / (num(r["lambda_itft_over_W"]) * W) for r in rs], mk, color=c, ms=4,
                label=lab)
    ax.set_xscale("log")
    ax.set_xlabel(r"$\epsilon/\chi$", fontsize=FONT)
    ax.set_ylabel(r"$L/W$ (error bar: half the FWHM)", fontsize=FONT)
    bx.axhline(1, color="k", lw=1)
    bx.axhspan(0.9, 1.1, color="0.9", label="within 10 %")
    bx.set_xscale("log")
    # ticks at 1, 2, 5 x 10^n over a short log range (its minor labels overlap); over more
    # than two decades those overlap too, and the decades alone are labelled, as on the left
    if xs and max(xs) < 100 * min(xs):
        bx.xaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
        bx.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x:g}"))
        bx.xaxis.set_minor_formatter(NullFormatter())
    bx.set_xlabel(r"$\epsilon/\chi$", fontsize=FONT)
    bx.set_ylabel(r"$\lambda_\mathrm{edge}/\lambda_\mathrm{ITFT}$ (Eq. 14)", fontsize=FONT)
    # one legend for both panels, below them: inside, it hid the points
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=FONT, loc="lower center", ncol=3, frameon=False)
    fig.tight_layout(rect=(0, 0.02 + 0.04 * math.ceil(len(labels) / 3), 1, 1))
    p1 = save(fig, "fig2_L_lambda.png", layout=False)
    # lambda(r) per annulus and the fitted m(r), for the deepest point of each group.
    fig, ax = plt.subplots(figsize=(9.5, 4), dpi=130)
    offscale = []
    for (study, W, ci, rule), rs in sorted(groups.items()):
        r = min(rs, key=lambda r: num(r["epsilon"]))
        k = tuple(C._norm(r[c]) for c in fig2.KEY)
        ann = [a for a in annuli if tuple(C._norm(a[c]) for c in fig2.KEY) == k and num(a["m"]) > 0]
        if not ann:
            continue
        x = np.array([num(a["r_over_W"]) for a in ann])
        lam = np.array([num(a["lambda"]) for a in ann])
        c, mk = style[(study, W, ci, rule)]
        y = lam / num(ann[0]["lambda_itft"])
        off = (y > YMAX_LAMBDA_R) | (y < YMIN_LAMBDA_R)  # a few core-side annuli with a low mode
        offscale += [(xi, yi) for xi, yi in zip(x[off], y[off])]
        hi = y > YMAX_LAMBDA_R  # drawn at the frame's edge they left by
        ax.plot(x[hi], np.full(hi.sum(), YMAX_LAMBDA_R * 0.985), "^", color=c, ms=4)
        ax.plot(x[off & ~hi], np.full((off & ~hi).sum(), YMIN_LAMBDA_R * 1.015), "v", color=c, ms=4)
        line, = ax.plot(x[~off], y[~off], mk, color=c, ms=3,
                        label=f"{study}, W = {W:g}a, χ⁻¹ = {ci:g}, ε = {f(r['epsilon'])}")
        if math.isfinite(num(r["lambda_fit_over_a"])):
            ax.axhline(num(r["lambda_fit_over_a"]) / num(ann[0]["lambda_itft"]), color=line.get_color(), lw=0.8,
                       ls="--")
    ax.axhline(1, color="k", lw=1)
    ax.set_ylim(YMIN_LAMBDA_R, YMAX_LAMBDA_R)
    if offscale:
        top = max(offscale, key=lambda p: p[1])
        ax.plot([], [], "^", color="0.4", ms=4, label=f"off scale, at the frame's edge ({len(offscale)} annuli; "
                                                      f"the largest {top[1]:.1f} at r/W = {top[0]:.2f})")
    ax.set_xlabel("r/W", fontsize=FONT)
    ax.set_ylabel(r"$\lambda(r)/\lambda_\mathrm{ITFT}$; dashed: $2\pi/s$ of the fit $m = s r$", fontsize=FONT)
    ax.legend(fontsize=FONT, loc="center left", bbox_to_anchor=(1.01, 0.5))  # outside: the points fill the frame
    p2 = save(fig, "fig2_lambda_r.png")
    return [p1, p2, plot_fig2h(rows, style)]


def plot_fig2h(rows, style):
    """Fig. 2H: the W = 300a energies (bending + substrate, strain) against ITFT's full expressions."""
    import matplotlib.pyplot as plt
    import numpy as np

    pts = _energy_rows(rows)
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(9, 4.2), dpi=130)
    e = np.geomspace(min([num(r["eps_over_chi"]) for r in pts] or [1e-6]) / 1.5, T.WRINKLING_THRESHOLD, 120)
    W, R = ENERGY_W, ENERGY_R
    ub = T.U_bare(1.0, W, R)
    for ci in sorted({num(r["chi_inv"]) for r in pts}):
        rs = [r for r in pts if num(r["chi_inv"]) == ci]
        ser = [r for r in rs if r["study"] == "series"]
        c, mk = style[("series", W, ci, ser[0]["gtol_rule"])] if ser else ("k", "*")
        chi = 1.0 / ci
        for r in rs:  # the paper's scene: a star in the chain's colour
            m = "*" if r["study"] == "paper" else mk
            u = num(r["U_bare"])
            kw = dict(ms=10, mec="k", mew=0.6, zorder=5) if m == "*" else dict(ms=4)  # on top: a chain point is beside it
            ax.plot(num(r["eps_over_chi"]), (num(r["U_bend"]) + num(r["U_sub"])) / u, m, color=c, **kw)
            bx.plot(num(r["eps_over_chi"]), num(r["U_strain"]) / u, m, color=c, **kw)
        ax.plot(e, [T.U_bend_plus_sub_exact(x * chi, chi, 1.0, W, R) / ub for x in e], ":", color=c, lw=1)
        bx.plot(e, [T.energies(x * chi, chi, 1.0, W, R)["U_strain"] / ub for x in e], "-", color=c, lw=1,
                label=f"χ⁻¹ = {ci:g}")
        bx.plot(e, [T.U_strain_numeric(x * chi, chi, 1.0, W, R) / ub for x in e], ":", color=c, lw=1)
    ax.plot(e, [T.energies(x, 1.0, 1.0, W, R)["U_bend_plus_sub"] / ub for x in e], "k-", lw=1,
            label=r"ITFT, Eq. UReg: $64\sqrt{e}\,[1-(L/W)^3]$")
    ax.plot([], [], "k:", lw=1, label="ITFT exact (per χ⁻¹)")
    ax.plot([], [], "*", color="0.6", mec="k", mew=0.6, ms=10, label="the paper's scene (to its rule)")
    bx.plot([], [], "k:", lw=1, label="ITFT numeric (per χ⁻¹)")
    for a, lab in ((ax, r"$(U_\mathrm{bend}+U_\mathrm{sub})/U_\mathrm{bare}$"),
                   (bx, r"$U_\mathrm{strain}/U_\mathrm{bare}$; lines: Eq. Ustrain-2, both terms")):
        a.set_xscale("log")
        a.set_yscale("log")
        a.set_xlabel(r"$e = \epsilon/\chi$  (W = 300a, R = 3000a)", fontsize=FONT)
        a.set_ylabel(lab, fontsize=FONT)
        a.legend(fontsize=FONT, loc="upper left" if a is ax else "lower right")  # where no point lies
    return save(fig, "fig2_energies.png")


# ---------------------------------------------------------------------------------------------- Fig. 4
def rule_label(r):
    """A point's stopping rule, short: "paper" (the paper's rule met) or TAO's gatol."""
    return r.get("gtol_rule") or "gatol1e-06"


def _series_key(r):
    """(W, t, start, rule family): a point capped short of the paper's rule stays in its series."""
    return (num(r["W"]), num(r["t"]), r["start"], C.rule_family(rule_label(r)))


def fig4_points(rows):
    out = []
    for r in sorted(rows, key=lambda r: (*_series_key(r), -num(r["delta"]))):
        out.append([f(r["W"], "{:g}"), f(r["t"], "{:g}"), r["start"], rule_label(r), f(r["delta"], "{:g}"), f(r["delta_over_t"], "{:.2g}"),
                    f(r["U_over_U_bare"]), f(num(r["U_over_U_bare"]) * num(r["delta_over_t"]) ** 2),
                    f(r["F_reaction"]), f(r["F_virtual"]), pct(r["F_virtual"], r["F_reaction"]),
                    f(num(r["F_reaction"]) * num(r["delta"]) ** 3 / (num(r["U_bare"]) * num(r["t"]) ** 2)),
                    f(r["top_fraction"], "{:.3f}"), f(r["bottom_fraction"], "{:.3f}"), r["zones"], r["regime"],
                    f(r["L1"], "{:.0f}"), f(r["L1_contact"], "{:.0f}"), f(r["L1_theory"], "{:.0f}"),
                    f(r["L2"], "{:.0f}"), f(r["L2_scaling"], "{:.0f}"), f(r["lambda_edge"], "{:.1f}"),
                    f(r["lambda_gap"], "{:.1f}"), f(r["lambda_curv"], "{:.1f}"), f(r["m0_fit"], "{:.1f}"),
                    f(r["half_height_edge_over_delta"], "{:.2f}"), r["iterations"], f(r["wall_s"], "{:.0f}"),
                    r["reason"].replace("CONVERGED_", "")])
    return table(["W/a", "t/a", "start", "rule", "δ/a", "δ/t", "U/U_bare", "(U/U_bare)(δ/t)²", "F (reaction)", "F = −½dU/dδ", "ΔF",
                  "Fδ³/(U_bare t²)", "top", "bottom",
                  "zones (edge → centre)", "regime", "L1/a", "L1/a (contact)", "√6δ√(R/t)", "L2/a", "W(t/δ)^{2/3}",
                  "λ_edge/a", "λ_gap(W)/a", "λ_curv/a", "m₀ of fit", "f_edge/δ", "iterations", "wall (s)", "stop"], out)


def paper_regime(delta, t, dbar, dc):
    if delta > dc:
        return "detached (δ > δ_c)"
    if delta > dbar:
        return "3-zone (δ̄ < δ < δ_c)"
    return "2-zone (t ≲ δ < δ̄)" if delta >= t else "below t"


def phase_points(rows):
    """One row per (W, t, delta) for the phase diagram: a cold start where there is one, the
    paper's rule before gatol (a gatol row where the same point also ran to the rule is a
    rule comparison, in the points table only)."""
    best = {}
    for r in rows:
        k = (C._norm(r["W"]), C._norm(r["t"]), C._norm(r["delta"]))
        rank = (r["start"] == "cold", C.rule_family(rule_label(r)) == "paper", r.get("status") in C.DONE,
                rule_label(r) == "paper")
        if k not in best or rank > best[k][0]:
            best[k] = (rank, r)
    return [r for _, r in best.values()]


def phase_table(rows):
    out = []
    for r in sorted(phase_points(rows), key=lambda r: (*_series_key(r), -num(r["delta"]))):
        d, t, db, dc = (num(r[k]) for k in ("delta", "t", "delta_bar", "delta_c"))
        out.append([f(r["W"], "{:g}"), f(t, "{:g}"), r["start"], rule_label(r), f(d, "{:g}"), f(db, "{:.2f}"),
                    f(dc, "{:.2f}"), paper_regime(d, t, db, dc), r["regime"], r["zones"]])
    return table(["W/a", "t/a", "start", "rule", "δ/a", "δ̄/a", "δ_c/a", "paper (scalings, prefactors 1)", "measured", "zones"], out)


def loglog_fit(x, y):
    """The least-squares line through (ln x, ln y): ``(slope, intercept, residual sum of squares)``."""
    import numpy as np

    lx, ly = np.log(np.asarray(x, float)), np.log(np.asarray(y, float))
    A = np.vstack([lx, np.ones_like(lx)]).T
    coef, res, *_ = np.linalg.lstsq(A, ly, rcond=None)
    return float(coef[0]), float(coef[1]), float(res[0]) if len(res) else 0.0


def loglog_slope(x, y):
    """The least-squares slope of ln y against ln x and its standard error (nan below 3 points)."""
    import numpy as np

    if len(x) < 3:
        return math.nan, math.nan
    slope, _, res = loglog_fit(x, y)
    lx = np.log(np.asarray(x, float))
    s2 = res / (len(lx) - 2)
    return slope, math.sqrt(s2 / float(np.sum((lx - lx.mean()) ** 2)))


def scaling_table(rows):
    """Per series, the power laws U ∝ δ^p and F ∝ δ^q over t ≤ δ ≤ δ_c (ITFT: p = −2, q = −3)."""
    series = defaultdict(list)
    for r in phase_points(rows):
        if num(r["t"]) * 0.999 <= num(r["delta"]) <= num(r["delta_c"]) and num(r["F_reaction"]) > 0:
            series[_series_key(r)].append(r)
    def slope(v, dv):
        return f"{v:.2f} ± {dv:.2f}" if math.isfinite(v) else "— (below 3 points)"

    out = []
    for (W, t, start, rule), rs in sorted(series.items()):
        rs.sort(key=lambda r: num(r["delta"]))
        d = [num(r["delta"]) for r in rs]
        p, dp = loglog_slope(d, [num(r["U"]) for r in rs])
        q, dq = loglog_slope(d, [num(r["F_reaction"]) for r in rs])
        out.append([f"{W:g}", f"{t:g}", start, rule, len(rs), f"{d[0]:g}–{d[-1]:g}", slope(p, dp), slope(q, dq),
                    f(num(rs[0]["U_over_U_bare"]), "{:.3g}"), f(num(rs[-1]["U_over_U_bare"]), "{:.3g}")])
    return table(["W/a", "t/a", "start", "rule", "points (t ≤ δ ≤ δ_c)", "δ/a", "U ∝ δ^p: p (ITFT −2)",
                  "F ∝ δ^q: q (ITFT −3)", "U/U_bare at δ = t", "at the widest"], out)


COLORS = {"no wrinkles": "tab:gray", "curvature-limited": "tab:cyan", "2-zone": "tab:orange", "3-zone": "gold"}


def plot_fig4(rows):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    if not rows:
        return []
    series = defaultdict(list)
    for r in rows:
        series[_series_key(r)].append(r)
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(9, 3.8), dpi=130)
    for (W, t, start, rule), rs in sorted(series.items()):
        rs.sort(key=lambda r: num(r["delta"]))
        x = [num(r["delta_over_t"]) for r in rs]
        line, = ax.plot(x, [num(r["U_over_U_bare"]) for r in rs], "o-", ms=4, label=f"W = {W:g}a, t = {t:g}a, {start}, {rule}")
        bx.plot(x, [num(r["F_reaction"]) for r in rs], "o-", ms=4, color=line.get_color(), label=f"t = {t:g}a: reaction")
        bx.plot(x, [num(r["F_virtual"]) for r in rs], "x", ms=6, color=line.get_color(), label=r"$-\frac{1}{2} dU/d\delta$")
        dc = num(rs[0]["delta_c"]) / t
        ax.axvline(dc, color=line.get_color(), ls=":", lw=1)
        bx.axvline(dc, color=line.get_color(), ls=":", lw=1)
        xs = np.geomspace(1, max(x), 30)
        ub = num(rs[0]["U_bare"])
        bx.plot(xs, ub / (t * xs**3), "--", lw=0.8, color=line.get_color())  # -1/2 d/d(delta) of U_bare (t/delta)^2
    xs = np.geomspace(1, 20, 50)
    ax.plot(xs, 0.5 * xs**-2.0, "k--", lw=1, label=r"$\propto (t/\delta)^2$ (ITFT $U_{bend}/U_{bare}$)")
    for a_ in (ax, bx):
        a_.set_xscale("log")
        a_.set_yscale("log")
        a_.set_xlabel(r"$\delta/t$ (dotted: $\delta_c/t$)", fontsize=FONT)
        a_.legend(fontsize=FONT)
    ax.set_ylabel(r"$(U_{strain}+U_{bend})/U_{bare}$", fontsize=FONT)
    bx.set_ylabel(r"force on one shell (k a); dashed: $U_{bare}t^2/\delta^3$", fontsize=FONT)
    p1 = save(fig, "fig4_U_F.png")
    fig, ax = plt.subplots(figsize=(8.6, 4.5), dpi=130)
    cold = phase_points(rows)
    Ws = sorted({num(r["W"]) for r in cold})
    marks = dict(zip(Ws, "osD^v"))
    for reg, c in COLORS.items():
        ax.scatter([], [], c=c, s=60, edgecolors="k", label=reg)
    for r in cold:
        ax.scatter(1 / num(r["t"]), num(r["delta"]), c=COLORS.get(r["regime"], "w"), s=60, edgecolors="k",
                   marker=marks[num(r["W"])], zorder=3)
    tall = [num(r["t"]) for r in cold]
    ti = np.geomspace(1 / max(tall) / 1.5, 1 / min(tall) * 1.5, 100)
    t = 1 / ti
    ax.plot(ti, t, "k-", lw=1, label=r"$\delta = t$")
    for W, ls, grey in zip(Ws, ("--", "-.", (0, (5, 1, 1, 1))), ("0.0", "0.35", "0.6")):
        R = 5 * W
        ax.plot(ti, W**0.6 * R**-0.3 * t**0.7, color=grey, ls=ls, lw=1,
                label=rf"$\bar\delta$ (W = {W:g}a, marker {marks[W]})")
        ax.plot(ti, W * np.sqrt(t / R), color=grey, ls=":", lw=1.5, label=rf"$\delta_c$ (W = {W:g}a)")
        # where the edge's gap-limited wavelength (linear in delta) equals the curvature-limited one
        # (kappa = t^2/8): above it no gap-limited rim can be told by its lambda
        per_delta = float(T.wavelength_gap(W, 1.0, R))  # lambda_gap(W) / delta
        lam_curv = [T.wavelength_curvature(m["B"], m["Y"], R) for m in (T.moduli(1.0, x * x / 8, 0.0) for x in t)]
        ax.plot(ti, np.array(lam_curv) / per_delta, color=grey, ls=(0, (1, 2)), lw=1,
                label=rf"$\lambda_{{gap}}(W) = \lambda_{{curv}}$ (W = {W:g}a)")
    # the lattice: lambda_gap(W) >= 10a, the same delta for every W at W/R = 0.2
    ax.axhline(10.0 / float(T.wavelength_gap(Ws[0], 1.0, 5 * Ws[0])), color="tab:red", lw=0.8, ls="--",
               label=r"$\lambda_{gap}(W) = 10a$")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(r"$a/t$", fontsize=FONT)
    ax.set_ylabel(r"$\delta/a$", fontsize=FONT)
    ax.set_title("stamping regimes (R = 5W), classified by contact and wavelength", fontsize=FONT + 1)
    ax.legend(fontsize=FONT, loc="center left", bbox_to_anchor=(1.01, 0.5))  # outside: the points fill the frame
    fig.tight_layout()
    p2 = save(fig, "fig4_phase.png")
    return [p1, p2]


# ---------------------------------------------------------------------------------------------- cost
def _nearest(d, W):
    return min(d, key=lambda x: abs(math.log(x / W))) if d else None


def cost_model(rows, probes=()):
    """Seconds per iteration and iterations per point, by W, from the measured rows (and probes).

    Rows solved to the paper's rule are left out (the hybrid's Newton steps are not
    quasi-Newton iterations); they have their own model, ``point_model``."""
    spi, its = defaultdict(list), defaultdict(list)
    for r in list(rows) + list(probes):
        if C.rule_family(r.get("gtol_rule", "")) == "paper":
            continue
        w, n = num(r.get("solve_s")), num(r.get("iterations"))
        if math.isfinite(w) and n > 0:
            spi[num(r["W"])].append(w / n)
        if r in rows and n > 0:
            its[num(r["W"])].append(n)
    med = lambda v: statistics.median(v)  # noqa: E731
    return {W: med(v) for W, v in spi.items()}, {W: med(v) for W, v in its.items()}


DEPTHS = {
    # The depth a series point's iteration count is modelled on: eps/chi (where ITFT's L sits), or
    # the ITFT wrinkle count at the edge N = 2 pi W/lambda (Eq. 14 in units Y = W = R = 1, where
    # B = eps and K_sub = chi^-1: N = ((1 + chi)/(eps chi))^(1/4)), at equal eps/chi sqrt(chi^-1) times larger.
    "eps/chi": lambda eps, chi_inv: eps * chi_inv,
    "N": lambda eps, chi_inv: 2.0 * math.pi / T.wavelength(eps, chi_inv, 1.0, 1.0),
}


def _depth_points(rows, W=300.0, by="eps/chi", skip_chi=None):
    """(depth, iterations) of the wrinkled series rows at W; a chain is its chi^-1 (one seed per chi^-1)."""
    out = []
    for r in rows:
        eps, ci = num(r.get("epsilon", "")), num(r.get("chi_inv", ""))
        if not (r.get("study") == "series" and C._norm(r.get("W", "")) == C._norm(W)
                and r.get("has_wrinkles") == "True" and C.rule_family(r.get("gtol_rule", "")) != "paper"
                and num(r.get("iterations", "")) > 0 and eps > 0 and ci > 0):  # nan compares False: dropped
            continue
        if skip_chi is None or C._norm(ci) != C._norm(skip_chi):
            out.append((DEPTHS[by](eps, ci), num(r["iterations"])))
    return out


def depth_model(rows, W=300.0, by="eps/chi", skip_chi=None):
    """Iterations of a series point as a power of its depth, n = n0 x^p: the least-squares line
    through log n against log x of the wrinkled ``series`` rows at W (all chains pooled, or all
    but the chain at ``skip_chi``), x = eps/chi or the ITFT wrinkle count N (``DEPTHS``).

    The iterations per point grow as the chain goes deeper (at W = 300a, chi^-1 = 78:
    9,530, 7,173 and 34,914 at eps/chi = 2.3e-3, 8.1e-4 and 2.9e-4), which a median hides.
    Returns ``(n0, p)``, or None with fewer than two distinct depths.
    """
    pts = _depth_points(rows, W, by, skip_chi)
    if len({x for x, _ in pts}) < 2:
        return None
    p, ln_n0, _ = loglog_fit([x for x, _ in pts], [n for _, n in pts])
    return math.exp(ln_n0), p


def held_out(rows, W=300.0):
    """Each wrinkled series point at W, sorted by chain and depth, with its iterations predicted by
    each depth model fitted to the *other* chains (leave one chain out): ``[(row, {by: predicted
    or None})]``."""
    pts = sorted((r for r in rows if _depth_points([r], W)), key=lambda r: (num(r["chi_inv"]), -num(r["epsilon"])))
    out = []
    for r in pts:
        pred = {}
        for by in DEPTHS:
            m = depth_model(rows, W, by, skip_chi=r["chi_inv"])
            pred[by] = m[0] * DEPTHS[by](num(r["epsilon"]), num(r["chi_inv"])) ** m[1] if m else None
        out.append((r, pred))
    return out


def depth_check(rows, W=300.0):
    """Each wrinkled series point's iterations against both depth models fitted to the *other*
    chains (:func:`held_out`), and the rms of ln(predicted/measured) per model: the measure of
    which depth to price the remaining points by.  Returns ``(table lines, {by: rms})``."""
    out, err = [], defaultdict(list)
    for r, pred in held_out(rows, W):
        n, cells = num(r["iterations"]), []
        for by in DEPTHS:
            if pred[by] is None:
                cells.append("—")
                continue
            err[by].append(math.log(pred[by] / n))
            cells.append(f"{pred[by]:,.0f} ({pct(pred[by], n)})")
        out.append([f"{num(r['chi_inv']):g}", f(r["epsilon"]), f(r["eps_over_chi"]),
                    f(DEPTHS["N"](num(r["epsilon"]), num(r["chi_inv"])), "{:.0f}"), f"{n:,.0f}"] + cells)
    rms = {by: math.sqrt(sum(e * e for e in v) / len(v)) for by, v in err.items() if v}
    fits = []
    for by in DEPTHS:
        m = depth_model(rows, W, by)
        fits.append(f"{by}: n = {m[0]:.3g} x^{m[1]:.2f}" if m else f"{by}: —")
    held = "; ".join(f"{by} {v:.2f} (a factor {math.exp(v):.2f})" for by, v in rms.items()) or "— (one chain)"
    foot = ["", f"Pooled fits (all chains): {'; '.join(fits)}.  Leave-one-chain-out rms of ln(predicted/measured): "
            f"{held}.  The remaining points are priced by the pooled fit in {best_depth(rms)}."]
    return table(["χ⁻¹", "ε", "ε/χ", "N = 2πW/λ_ITFT", "iterations", "predicted by ε/χ (other chains)",
                  "predicted by N (other chains)"], out) + foot, rms


#: eps/chi below which a series point counts as deep (extrapolation's bound by the deep points measured)
DEEP = 2e-4


def series_seconds(todo, chi_inv, spi, depth, by):
    """Seconds for the series points ``todo`` (epsilons) of the chain at ``chi_inv``: seconds per
    iteration ``spi`` times the iterations of the pooled depth model ``depth`` = (n0, p) in ``by``."""
    return sum(spi * depth[0] * DEPTHS[by](e, chi_inv) ** depth[1] for e in todo)


def extrapolation(f2, probes=(), by="eps/chi"):
    """The numbers that price the series left, or None with fewer than two chains at W = 300a.

    Returns a dict: the pooled fit in eps/chi (``n0``, ``p``, ``points``, ``chains``), the
    seconds per iteration at W = 300a, the measured deepest and middle eps/chi, the deepest
    point left to run at W = 300a (``chi_last``, ``x_last``: its chain and eps/chi, the fit's
    iterations and hours there, how far below the deepest measured, and the factor a slope 0.2
    steeper about the middle makes; ``x_last`` None when no point is left), a
    fit with a chi^-1 term, n = n0 (eps/chi)^p (chi^-1)^q (``q``, ``p_q``, ``hours_q``), the
    hours left as the *remaining* table prices them (the pooled fit in ``by``: ``hours``), and
    per chain the held-out measured over predicted ratios of the eps/chi model (``held``).
    """
    import numpy as np

    m = depth_model(f2, by="eps/chi")
    rows = [r for r in f2 if _depth_points([r])]
    pts = _depth_points(rows)
    chains = {C._norm(r["chi_inv"]) for r in rows}
    if m is None or len(chains) < 2:
        return None
    n0, p = m
    spi = cost_model(f2, [r for r in probes if r["study"] == "fig2"])[0][300.0]
    mid = math.exp(sum(math.log(x) for x, _ in pts) / len(pts))
    deep = min(x for x, _ in pts)
    todo300 = [(ci, todo) for W, _, ci, _, _, todo in todo_points(f2, "series") if C._norm(W) == C._norm(300.0)]
    left = [(DEPTHS["eps/chi"](e, ci), ci) for ci, todo in todo300 for e in todo]
    x_last, chi_last = min(left) if left else (None, None)
    n_last = n0 * x_last ** p if left else math.nan
    A = np.array([[1.0, math.log(num(r["epsilon"]) * num(r["chi_inv"])), math.log(num(r["chi_inv"]))]
                  for r in rows])
    c, *_ = np.linalg.lstsq(A, np.log([num(r["iterations"]) for r in rows]), rcond=None)
    depth = depth_model(f2, by=by)
    # The deep points so far have not grown as the power law: the most any point deeper than
    # DEEP took bounds a point there if that holds further down.
    cap = max((n for x, n in pts if x < DEEP), default=math.nan)
    hours = hours_q = hours_cap = 0.0
    for ci, todo in todo300:
        hours += series_seconds(todo, ci, spi, depth, by) / 3600
        hours_q += sum(spi * math.exp(c[0] + c[1] * math.log(e * ci) + c[2] * math.log(ci)) for e in todo) / 3600
        # the pooled eps/chi law, at most the cap where deep
        hours_cap += sum(spi * min(n0 * (e * ci) ** p, cap if e * ci < DEEP else math.inf) for e in todo) / 3600
    held = defaultdict(list)
    for r, pred in held_out(f2):
        if pred["eps/chi"]:
            held[num(r["chi_inv"])].append(num(r["iterations"]) / pred["eps/chi"])
    return {"n0": n0, "p": p, "points": len(pts), "chains": len(chains), "s_per_iteration": spi, "by": by,
            "deepest": deep, "middle": mid, "chi_last": chi_last, "x_last": x_last, "n_last": n_last,
            "h_last": n_last * spi / 3600, "below_deepest": deep / x_last if left else math.nan,
            "steeper": (mid / x_last) ** 0.2 if left else math.nan,
            "p_q": c[1], "q": c[2], "hours": hours, "hours_q": hours_q, "cap": cap, "hours_cap": hours_cap,
            "held": dict(held)}


def extrapolation_lines(x):
    """:func:`extrapolation` as the paragraph of docs/notes/campaign.md's block ``extrapolation``."""
    if x is None:
        return ["— (fewer than two wrinkled series chains at W = 300a: nothing to extrapolate or hold out)"]

    def ratios(v):
        return f"{v[0]:.2f}× (1 point)" if len(v) == 1 else f"{min(v):.2f}–{max(v):.2f}× ({len(v)} points)"

    per_chain = "; ".join(f"χ⁻¹ = {ci:g}: {ratios(v)}" for ci, v in sorted(x["held"].items()))
    by = {"eps/chi": "ε/χ", "N": "the wrinkle count N"}[x["by"]]
    where = (f"lies {x['below_deepest']:.0f}× below the deepest measured ({x['deepest']:.2g})"
             if x["below_deepest"] > 1.5 else f"is within the measured depths (deepest {x['deepest']:.2g})")
    last = ("" if x["x_last"] is None else
            f"  The deepest point left, χ⁻¹ = {x['chi_last']:g}'s at ε/χ = {x['x_last']:.3g}, {where}, "
            f"where the ε/χ fit puts {x['n_last']:,.0f} iterations ({x['h_last']:.1f} h); a slope steeper by 0.2, "
            f"pivoting about the middle of the measured points (ε/χ = {x['middle']:.2g}), makes it "
            f"{x['steeper']:.1f}× more.")
    head = (f"The pooled fit in ε/χ over {x['points']} wrinkled series points of {x['chains']} chains: "
            f"n = {x['n0']:.3g} (ε/χ)^{x['p']:.2f}.  ")
    held = (f"Each chain's points, measured over predicted by the ε/χ fit to the other chains: {per_chain}.  With a "
            f"χ⁻¹ term, n = n₀ (ε/χ)^p (χ⁻¹)^q: p = {x['p_q']:.2f}, q = {x['q']:.2f}")
    if x["x_last"] is None:  # every series point has its row: the model only describes, prices nothing
        return [head + "**The series are complete: no point left to price.**  " + held + "."]
    return [head + f"The *remaining* table prices the series' points left by "
            f"the pooled fit in {by}, at the median {x['s_per_iteration']:.3f} s per iteration: "
            f"**{x['hours']:.1f} h**.  " + held + f", and {x['hours_q']:.1f} h." + last
            + (f"  If no point deeper than ε/χ = {DEEP:g} takes more than the most a measured one did "
               f"({x['cap']:,.0f}), the series left takes {x['hours_cap']:.1f} h." if math.isfinite(x["cap"]) else "")]


def best_depth(rms):
    """The depth whose model predicts held-out chains best; eps/chi until two chains can be compared."""
    return min(rms, key=rms.get) if rms else "eps/chi"


def point_model(rows):
    """Median TAO seconds per point solved to the paper's rule, by W."""
    per = defaultdict(list)
    for r in rows:
        w = num(r.get("solve_s"))
        if C.rule_family(r.get("gtol_rule", "")) == "paper" and math.isfinite(w) and r.get("status") in C.DONE:
            per[num(r["W"])].append(w)
    return {W: sorted(v)[len(v) // 2] for W, v in per.items()}


def estimate_point(per, W):
    """Seconds for one point at W solved to the paper's rule: the median measured at the nearest W,
    scaled as W^3 (vertices x BQNLS iterations; W^2 x W), nan without a measurement."""
    W1 = _nearest(per, W)
    return per[W1] * (W / W1) ** 3 if W1 else math.nan


def estimate(model, W):
    """Seconds for one point at W: (seconds per iteration) x (iterations), each measured at W if it
    can be, else scaled from the nearest measured W, seconds per iteration as the vertex count
    (W^2) and iterations as W; nan without any measurement."""
    spi, its = model
    if not spi or not its:
        return math.nan
    W1, W2 = _nearest(spi, W), _nearest(its, W)
    return spi[W1] * (W / W1) ** 2 * its[W2] * (W / W2)


def cost(f2, f4):
    out = []
    for name, rows in (("Fig. 2 and spread", f2), ("Fig. 4", f4)):
        g = defaultdict(list)
        for r in rows:
            g[(r.get("study", "fig4"), num(r["W"]))].append(r)
        for (study, W), rs in sorted(g.items()):
            w = [num(r["wall_s"]) for r in rs if math.isfinite(num(r["wall_s"]))]
            it = sum(int(num(r["iterations"])) for r in rs)
            out.append([name, study, f"{W:g}", len(rs), it, f"{sum(w):.0f}", f"{sum(w) / 3600:.2f}",
                        f(sum(w) / max(it, 1) * 1e3, "{:.1f}")])
    tot = sum(num(r["wall_s"]) for r in f2 + f4 if math.isfinite(num(r["wall_s"])))
    out.append(["**all**", "", "", len(f2) + len(f4), "", f"{tot:.0f}", f"{tot / 3600:.2f}", ""])
    return table(["figure", "study", "W/a", "points", "iterations", "wall (s)", "wall (h)", "ms per iteration"], out)


def todo_points(f2, study):
    """(W, R, chi_inv, seed, rule, [epsilon...]) of each chain of ``study`` (fig2.py's own lists)
    with the points that have no row in ``f2`` (a capped point of the paper's rule counts as run)."""
    out = []
    for W, R, ci, seed, rule, epss, _ in fig2.chains(study):
        have = {C._norm(r["epsilon"]) for r in f2 if r["study"] == study and C._norm(r["W"]) == C._norm(W)
                and C._norm(r["chi_inv"]) == C._norm(ci) and str(r["seed"]) == str(seed)
                and C.rule_family(r["gtol_rule"]) == C.rule_family(rule)}
        todo = [e for e in epss if C._norm(e) not in have]
        if todo:
            out.append((W, R, ci, seed, rule, todo))
    return out


def remaining(f2, f4, probes=(), by=None):
    """Planned points (the scripts' own lists) without a row, with the cost model's estimate; the
    series priced by the depth ``by`` (default: the one ``depth_check`` finds best)."""
    m2 = cost_model(f2, [p for p in probes if p["study"] == "fig2"])
    m4 = point_model(f4)
    by = by or best_depth(depth_check(f2)[1])  # the depth that predicts held-out chains best, anew each rebuild
    depth = depth_model(f2, by=by)
    out, total = [], 0.0
    for study in ("series", "seeds", "wconv", "rule"):
        for W, R, ci, seed, rule, todo in todo_points(f2, study):
            # The paper's rule: at least the hybrid's 596 s to gatol 1e-8 at W = 100a (docs/notes/newton.md),
            # the rule being tighter; elsewhere the cost model.
            if rule == "paper":
                est = 596.0 * (W / 100.0) ** 3 * len(todo)
            elif study == "series" and depth and W in m2[0]:
                # seconds per iteration measured at W, iterations from the depth of each point
                est = series_seconds(todo, ci, m2[0][W], depth, by)
            else:
                est = estimate(m2, W) * len(todo)
            total += est if math.isfinite(est) else 0
            out.append([f"fig2 {study}", f"{W:g}", f"χ⁻¹ = {ci:g}, seed {seed}, {rule}", len(todo),
                        f(est / 3600, "{:.2f}")])
    for W in (100.0, 300.0):  # the plan (W = 50a was a check, to gatol 1e-6)
        R = 5 * W
        per_point = estimate_point(m4, W)
        for t in fig4.thicknesses(W):
            cold = [r for r in f4 if C._norm(r["W"]) == C._norm(W) and C._norm(r["t"]) == C._norm(t)
                    and r["start"] == "cold"]
            have = {C._norm(r["delta"]) for r in cold
                    if C.rule_family(rule_label(r)) == "paper" and r.get("status") in C.DONE}
            todo = [d for d in fig4.deltas(W, R, t, 8) if C._norm(d) not in have]
            if todo:
                # A point that has already run without finishing costs at least what it spent (its
                # provisional row's TAO seconds), whatever the median says.
                todo_n = {C._norm(d) for d in todo}
                spent = [num(r.get("solve_s")) for r in cold
                         if C._norm(r["delta"]) in todo_n and math.isfinite(num(r.get("solve_s")))]
                est = per_point * (len(todo) - len(spent)) + sum(max(sp, per_point) for sp in spent)
                total += est if math.isfinite(est) else 0
                note = f" (≥; {len(spent)} interrupted after {sum(spent):,.0f} s)" if spent else ""
                out.append(["fig4 (cold starts, the paper's rule)", f"{W:g}", f"t = {t:g}a", len(todo),
                            f(est / 3600, "{:.2f}") + note])
    out.append(["**all**", "", "", sum(int(r[3]) for r in out), f"{total / 3600:.1f}"])
    return table(["study", "W/a", "series", "points to run", "estimated wall (h)"], out)


def probe_table(probes):
    return table(["study", "W/a", "ranks", "vertices", "iterations", "TAO (s)", "s per iteration", "load", "date"],
                 [[p["study"], p["W"], p["nprocs"], p["n_vertices"], p["iterations"], f(p["solve_s"], "{:.0f}"),
                   f(p["s_per_iteration"]), f(p["load"], "{:.1f}"), p["date"]] for p in probes])


def main():
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args()  # no options: --help, or refuse
    f2, a2, f4, pr = read("fig2.csv"), read("fig2_annuli.csv"), read("fig4.csv"), read("probes.csv")
    figs = plot_fig2(f2, a2) + plot_fig4(f4)
    depth_lines, depth_rms = depth_check(f2)
    blocks = {"fig2-agreement": agreement(f2), "fig2-points": fig2_points(f2), "fig2-spread": spread(f2),
              "fig2-energies": energies(f2),
              "fig4-points": fig4_points(f4), "fig4-phase": phase_table(f4),
              "fig4-scaling": scaling_table(f4), "cost": cost(f2, f4),
              "remaining": remaining(f2, f4, pr, best_depth(depth_rms)), "depth": depth_lines, "probes": probe_table(pr),
              "extrapolation": extrapolation_lines(extrapolation(f2, pr, best_depth(depth_rms)))}
    if os.path.exists(DOC):
        with open(DOC) as fh:
            text = fh.read()
        with open(DOC, "w") as fh:
            fh.write(C.replace_blocks(text, blocks, DOC))
        print(f"rebuilt {DOC}")
    else:
        for name, lines in blocks.items():
            print(f"<!-- report:{name} -->\n" + "\n".join(lines) + f"\n<!-- /report:{name} -->\n")
    blocks["paper-point"] = paper_point(f2)
    for doc, names in ((VALIDATION_DOC, ["paper-point"]), (GUIDE_DOC, list(blocks))):
        if os.path.exists(doc):
            with open(doc) as fh:
                text = fh.read()
            chosen = {n: blocks[n] for n in names if f"<!-- report:{n} -->" in text}
            with open(doc, "w") as fh:
                fh.write(C.replace_blocks(text, chosen, doc))
            print(f"rebuilt {doc}")
    for p in figs:
        print("wrote", p)


if __name__ == "__main__":
    main()
