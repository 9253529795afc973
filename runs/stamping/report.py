#!/usr/bin/env python3
"""The tables and the figure of docs/notes/stamping.md from the committed summaries (runs/stamping/study.py).

    .venv/bin/python runs/stamping/report.py

Reads docs/stamping/{sweep,phase,penalty}.csv, replaces the blocks
``<!-- report:NAME -->`` ... ``<!-- /report:NAME -->`` of docs/notes/stamping.md (sweep, phase,
penalty) and redraws docs/stamping_U_F.png (petsheet.post.plots.stamp_sweep_plots).
"""
import csv
import math
import os
import shutil
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, os.path.join(ROOT, "runs", "campaign"))
sys.path.insert(0, ROOT)
import common as C  # noqa: E402

CSV = os.path.join(ROOT, "docs", "stamping")
DOC = os.path.join(ROOT, "docs", "notes", "stamping.md")


def read(part):
    path = os.path.join(CSV, part + ".csv")
    if not os.path.exists(path):
        return []
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def f(x, fmt="{:.3g}"):
    try:
        x = float(x)
    except (TypeError, ValueError):
        return str(x)
    return "—" if not math.isfinite(x) else fmt.format(x)


def rel(a, b):
    """|a/b - 1| in per cent."""
    try:
        x = 100 * abs(float(a) / float(b) - 1)
    except (TypeError, ValueError, ZeroDivisionError):
        return "—"
    return f"{x:.0f} %" if math.isfinite(x) else "—"


def sweep(rows):
    solve = sum(float(r["wall_time"]) for r in rows)
    out = [f"W = {rows[0]['W']}a, R = {rows[0]['R']}a, κ = {rows[0]['kappa']}; {solve:.0f} s in TaoSolve "
           f"on {rows[0]['nprocs']} rank(s), load {rows[0]['load']} at the last (re-)analysis; {rows[0]['date']}", "",
           "| δ/a | δ/t | iterations | (U_strain+U_bend)/U_bare | U_strain/U_bare | F top shell | F = −½dU/dδ "
           "| difference | top contact | bottom contact | L1/a (contact) | L2/a (contact) | √6 δ√(R/t) | W(t/δ)^{2/3} "
           "| zones by contact and λ | regime | L1/a | L2/a |", "|" + "---|" * 18]
    for r in sorted(rows, key=lambda r: -float(r["delta"])):
        out.append("| " + " | ".join([f(r["delta"], "{:g}"), f(r["delta_over_t"], "{:.1f}"), str(r["iterations"]),
                                      f(r["U_elastic_over_U_bare"]), f(r["U_strain_over_U_bare"]),
                                      f(r["reaction_top"]), f(r.get("force_virtual_work")),
                                      rel(r.get("force_virtual_work"), r["reaction_top"]),
                                      f(r["contact_fraction_top"], "{:.3f}"), f(r["contact_fraction_bottom"], "{:.3f}"),
                                      f(r["L1"], "{:.1f}"), f(r["L2"], "{:.1f}"), f(r["L1_theory"], "{:.1f}"),
                                      f(r["L2_scaling"], "{:.1f}"), r.get("zones", "—"), r.get("regime", "—"),
                                      f(r.get("L1_zones"), "{:.1f}"), f(r.get("L2_zones"), "{:.1f}")]) + " |")
    return out


def phase(rows):
    out = [f"W = {rows[0]['W']}a, R = {rows[0]['R']}a; {rows[0]['date']}", "",
           "| κ | t/a | δ/a | zones by contact | zones by contact and λ | regime | m at edge | m₀ of fit | λ_edge/a "
           "| λ_curv/a | λ_gap(W)/a | f_edge/δ | top contact | δ̄ | δ_c |", "|" + "---|" * 15]
    for g in rows:
        out.append("| " + " | ".join([f(g["kappa"], "{:g}"), f(g["t"], "{:.2g}"), f(g["delta"], "{:g}"),
                                      g["zones_contact"], g["zones"], g["regime"], str(g["m_edge"]),
                                      f(g["m0_fit"], "{:.1f}"), f(g["lambda_edge"], "{:.1f}"),
                                      f(g["lambda_curv"], "{:.1f}"), f(g["lambda_gap_edge"], "{:.1f}"),
                                      f(g["half_height_edge_over_delta"], "{:.2f}"), f(g["contact_top"], "{:.3f}"),
                                      f(g["delta_bar"], "{:.2f}"), f(g["delta_c"], "{:.2f}")]) + " |")
    return out


def penalty(rows):
    out = [f"W = {rows[0]['W']}a, δ = {rows[0]['delta']}a, gatol 1e-7; {rows[0]['nprocs']} rank(s), load "
           f"{rows[0]['load']}; {rows[0]['date']}", "",
           "| walls | K_w | U/U_bare error | F error | max penetration (a) | L1/a | L2/a | iterations | evaluations "
           "| solve (s) |", "|" + "---|" * 10]
    for r in rows:
        ex = r["mode"] == "exact"
        out.append("| " + " | ".join(["exact bounds" if ex else "penalty", "—" if ex else f(r["K_w"], "{:g}"),
                                      "—" if ex else f(100 * float(r["err_U"]), "{:.2g} %"),
                                      "—" if ex else f(100 * float(r["err_F"]), "{:.2g} %"),
                                      "0" if ex else f(r["penetration"], "{:.1e}"), f(r["L1"], "{:.1f}"),
                                      f(r["L2"], "{:.1f}"), str(r["iterations"]), str(r["evals"]),
                                      f(r["solve_s"], "{:.1f}")]) + " |")
    return out


def figure(rows):
    """docs/stamping_U_F.png from the sweep rows (the sweep's own plotting function)."""
    from petsheet.post.plots import stamp_sweep_plots

    def num(v):
        try:
            return float(v)
        except (TypeError, ValueError):
            return math.nan

    rs = [{k: num(v) for k, v in r.items()} for r in rows]
    with tempfile.TemporaryDirectory() as tmp:
        for p in stamp_sweep_plots(rs, tmp):
            shutil.copy(p, os.path.join(ROOT, "docs", "stamping_U_F.png"))
    return os.path.join(ROOT, "docs", "stamping_U_F.png")


def main():
    blocks = {}
    for part, fn in (("sweep", sweep), ("phase", phase), ("penalty", penalty)):
        rows = read(part)
        if rows:
            blocks[part] = fn(rows)
    with open(DOC) as fh:
        text = fh.read()
    with open(DOC, "w") as fh:
        fh.write(C.replace_blocks(text, blocks, DOC))
    print(f"rebuilt {DOC}")
    if read("sweep"):
        print("wrote", figure(read("sweep")))


if __name__ == "__main__":
    main()
