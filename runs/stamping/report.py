#!/usr/bin/env python3
"""The tables of docs/stamping.md from the study's results (runs/stamping/study.py).

    .venv/bin/python runs/stamping/report.py [out/stamping/study.json]

Prints the three Markdown tables (the δ sweep, the phase grid, exact bounds against
penalty walls), the date and the wall time of each part.
"""
import json
import math
import sys


def f(x, fmt="{:.3g}"):
    try:
        x = float(x)
    except (TypeError, ValueError):
        return str(x)
    return "—" if not math.isfinite(x) else fmt.format(x)


def sweep(d):
    out = [f"δ sweep: W = {d['W']}a, R = {d['R']}a, κ = {d['kappa']}; {d['wall_s']:.0f} s; {d.get('date', '')}", "",
           "| δ/a | δ/t | iterations | (U_strain+U_bend)/U_bare | U_strain/U_bare | F top shell | F = −½dU/dδ "
           "| top contact | bottom contact | L1/a | L2/a | √6 δ√(R/t) |", "|" + "---|" * 12]
    for r in sorted(d["rows"], key=lambda r: -float(r["delta"])):
        out.append("| " + " | ".join([f(r["delta"], "{:g}"), f(r["delta_over_t"], "{:.1f}"), str(r["iterations"]),
                                      f(r["U_elastic_over_U_bare"]), f(r["U_strain_over_U_bare"]),
                                      f(r["reaction_top"]), f(r.get("force_virtual_work")),
                                      f(r["contact_fraction_top"], "{:.3f}"), f(r["contact_fraction_bottom"], "{:.3f}"),
                                      f(r["L1"], "{:.1f}"), f(r["L2"], "{:.1f}"), f(r["L1_theory"], "{:.1f}")]) + " |")
    return out


def phase(d):
    out = [f"phase grid: W = {d['W']}a, R = {d['R']}a; {d.get('date', '')}", "",
           "| κ | t/a | δ/a | regime | m at edge | L1/a | L2/a | top contact | δ̄ = W^{3/5}R^{-3/10}t^{7/10} "
           "| δ_c = W√(t/R) |", "|" + "---|" * 10]
    for g in d["grid"]:
        out.append("| " + " | ".join([f(g["kappa"], "{:g}"), f(g["t"], "{:.2g}"), f(g["delta"], "{:g}"), g["regime"],
                                      str(g["m_edge"]), f(g["L1"], "{:.1f}"), f(g["L2"], "{:.1f}"),
                                      f(g["contact_top"], "{:.3f}"), f(g["delta_bar"], "{:.2f}"),
                                      f(g["delta_c"], "{:.2f}")]) + " |")
    return out


def penalty(d):
    out = [f"exact bounds against penalty walls: W = {d['W']}a, δ = {d['delta']}a; {d.get('date', '')}", "",
           "| walls | K_w | U/U_bare error | F error | max penetration (a) | L1/a | L2/a | iterations | evaluations "
           "| wall (s) |", "|" + "---|" * 10]
    for r in d["rows"]:
        ex = r["mode"] == "exact"
        out.append("| " + " | ".join(["exact bounds" if ex else "penalty", "—" if ex else f(r["K_w"], "{:g}"),
                                      "—" if ex else f(100 * r["err_U"], "{:.2g} %"),
                                      "—" if ex else f(100 * r["err_F"], "{:.2g} %"),
                                      "0" if ex else f(r["penetration"], "{:.1e}"), f(r["L1"], "{:.1f}"),
                                      f(r["L2"], "{:.1f}"), str(r["iterations"]), str(r["evals"]),
                                      f(r["solve_s"], "{:.1f}")]) + " |")
    return out


def main():
    path = sys.argv[1] if len(sys.argv) > 1 else "out/stamping/study.json"
    d = json.load(open(path))
    for part, fn in (("sweep", sweep), ("phase", phase), ("penalty", penalty)):
        if part in d:
            print("\n".join(fn(d[part])) + "\n")


if __name__ == "__main__":
    main()
