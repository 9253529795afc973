"""The speed-accuracy trade: the knobs a user turns, against a fine, tight reference.

Each variant is one solve (2 ranks) of the same physics -- fixed epsilon, chi and
W/R -- and its analysis; errors of L/W, lambda/W and the energies (in units of
U_bare) are taken against the reference run (the finest lattice, the tightest
tolerance).  Quick mode uses a smaller sheet than full mode.
"""
import math
import os

import common
from common import HERE, PY, ROOT, run_json

from petsheet.solve.lbfgs import DEFAULT_HISTORY

BASE = """
name = "tradeoff"
[sheet]
W = {W}
perturbation = 0.01
seed = 1
[physics]
W_over_R = 0.1
epsilon = {eps}
chi_inv = {chi_inv}
[solver]
gatol = 1e-6
monitor_seconds = 1e9
"""


def plan(mode):
    """The reference is finer than every resolution point (none is its own reference) and is
    solved by the hybrid to gatol 1e-9 (BQNLS's end phase is the slow part there)."""
    return dict(_plan(mode), history_default=DEFAULT_HISTORY)  # the default solver here is the L-BFGS


def _plan(mode):
    if mode == "full":
        return dict(W_base=60, W_list=[30, 40, 60, 80], W_ref=100, eps=2e-5, chi_inv=20,
                    tols=[1e-3, 1e-4, 1e-5, 1e-6, 1e-7], hist=[3, 5, 7, 10, 20, 40],
                    solvers=["lbfgs", "lbfgs-scalar", "bqnls", "blmvm", "lmvm", "bncg", "bqnls-scalar",
                             "bqnls-diagonal", "newton"],
                    hybrid_tols=[1e-7, 1e-8, 1e-9])
    return dict(W_base=30, W_list=[20, 30, 40], W_ref=50, eps=5e-5, chi_inv=10,
                tols=[1e-3, 1e-4, 1e-5, 1e-6], hist=[3, 7, 10, 30],
                solvers=["lbfgs", "lbfgs-scalar", "bqnls", "blmvm", "lmvm", "bncg", "bqnls-scalar",
                             "bqnls-diagonal", "newton"],
                hybrid_tols=[1e-7, 1e-8, 1e-9])


def solve(scene_path, out, sets, petsc=()):
    args = [PY, os.path.join(HERE, "probe.py"), "solve", scene_path, "-o", out]
    for s in sets:
        args += ["--set", s]
    if petsc:
        args += ["--"] + list(petsc)
    d = run_json(args, np_=common.RANKS)
    from petsheet.post.analysis import analyze, load

    a = analyze(load(out))
    e = a.energies
    d.update(L_over_W=a.L_over_W, L_method=a.core_radius_method,
             lambda_over_W=a.lambda_over_W, U_over_U_bare=e.total_over_U_bare,
             U_strain_over_U_bare=e.strain_over_U_bare,
             U_bs_over_U_bare=e.bend_plus_sub_over_U_bare)
    return d


def run_tradeoffs(mode, outdir):
    p = plan(mode)
    os.makedirs(outdir, exist_ok=True)
    scene_path = os.path.join(outdir, "tradeoff.toml")
    with open(scene_path, "w") as fh:
        fh.write(BASE.format(W=p["W_base"], eps=p["eps"], chi_inv=p["chi_inv"]))
    rows = []

    def variant(knob, value, sets, petsc=()):
        tag = "".join(c if c.isalnum() or c in "-." else "_" for c in f"{knob}_{value}")
        out = os.path.join(outdir, f"tradeoff_{tag}.h5")
        d = solve(scene_path, out, sets, petsc)
        d.update(knob=knob, value=value)
        rows.append(d)
        print(f"tradeoff {knob}={value}: {d['iterations']} it, {d['evals']} evals, {d['solve_s']:.1f} s, "
              f"L/W {d['L_over_W']:.4f}, lambda/W {d['lambda_over_W']:.4f}, U/Ub {d['U_over_U_bare']:.5f}",
              flush=True)
        return d

    ref = variant("reference", f"W{p['W_ref']}-gatol1e-9", [f"sheet.W={p['W_ref']}", "solver.gatol=1e-9",
                                                             "solver.type=hybrid"])
    for W in p["W_list"]:
        variant("resolution W/a", W, [f"sheet.W={W}"])
    for t in p["tols"]:
        variant("gatol", t, [f"solver.gatol={t}"])
    for h in p["hist"]:
        variant("history", h, [f"solver.history={h}"])
    for s in p["solvers"]:
        if "-" in s:  # a quasi-Newton type with its J0 scaling fixed
            kind, scale = s.split("-")
            variant("solver", s, [f"solver.type={kind}", f"solver.scale_type={scale}", "solver.max_funcs=200000"])
        else:
            variant("solver", s, [f"solver.type={s}"])
    for t in p.get("hybrid_tols", []):
        variant("hybrid, gatol", t, ["solver.type=hybrid", f"solver.gatol={t}"])
    for r in rows:
        for k in ("L_over_W", "lambda_over_W", "U_over_U_bare"):
            rv, v = ref[k], r[k]
            r[f"err_{k}"] = abs(v - rv) / abs(rv) if (math.isfinite(v) and math.isfinite(rv) and rv) else math.nan
    return {"plan": p, "rows": rows}
