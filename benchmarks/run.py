#!/usr/bin/env python3
"""petsheet's benchmark suite (``make bench``; ``make bench-full`` for the W = 300 figures).

Sections, each measured side by side in one run so that ratios are meaningful:

1. kernel     energy+gradient per vertex: numpy reference vs compiled kernel, and how
              the cost grows with the vertex count (W = 100, 200, 300[, 600]);
2. memory     peak resident memory summed over ranks for a W = 300 solve;
3. scaling    one evaluation on 1 and 2 ranks (W = 300, ghost exchange included) and a
              whole solve on 1 and 2 ranks, with the split of time per iteration;
4. scipy      scipy's L-BFGS-B on the numpy energy and on the compiled kernel against
              petsheet (TAO BQNLS) on 1 and 2 ranks: same start, same stopping rule;
5. hessian    one Hessian assembly (W = 100a, 1 rank; W = 300a in full mode): the values written
              in place against MatSetValuesBlockedLocal, and the stored entries per vertex of the
              Hessian and of its ICC(0) (the preconditioner's memory);
6. solvers    BQNLS, BLMVM, the Newton variants and the hybrid on the reference scene and a
              stamp, each run once to the paper's rule (or a wall cap): evaluations, Hessians,
              Krylov iterations per Newton step, the trust-region radius, and the times at which
              the run crossed gatol 1e-6, 1e-8 and the paper's rule;
7. tradeoffs  the speed-accuracy trade (resolution, tolerance, history, solver),
              reduced in quick mode; full tables in docs/tradeoffs.md;
8. floor      the cost of one quasi-Newton iteration against one evaluation, in the same run,
              split by PETSc event, for each quasi-Newton configuration on a Winkler scene
              and a stamp (W = 100a; W = 300a in full mode), 2 ranks; and, in full mode,
              runs/winkler_w100.toml to gatol 1e-6 with BQNLS as it was (active-set
              estimate on) against the default, and stamps (W = 40a seeds 1-3, 60a, 100a) to
              gatol 1e-6 with and without the estimate (`--only to_gatol`: these alone).

Results go to benchmarks/results/<mode>.json and the tables to docs/notes/performance.md
and docs/tradeoffs.md, with the machine, the date and the commit.
"""
import argparse
import json
import os
import platform
import subprocess
import sys
import time

import numpy as np

import common
from common import HERE, PY, ROOT, run_json

RESULTS = os.path.join(HERE, "results")
OUT = os.path.join(ROOT, "out", "bench")


def machine():
    cpu = ""
    try:
        with open("/proc/cpuinfo") as fh:
            cpu = next(ln.split(":", 1)[1].strip() for ln in fh if ln.startswith("model name"))
    except (OSError, StopIteration):
        pass
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                            cwd=ROOT).stdout.strip()
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                           text=True, cwd=ROOT).stdout.strip()
    from petsc4py import PETSc

    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            "petsc": ".".join(map(str, PETSc.Sys.getVersion())), "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
            "commit": commit + ("+dirty" if dirty else "")}


# ----------------------------------------------------------------------------------------
def bench_kernel(sizes, reps_c=10, reps_np=2, rounds=3):
    """ns/vertex of the terms alone and of a whole evaluation, numpy and C, in-process.

    The sizes are timed in ``rounds`` alternating rounds and the best of each kept, so
    that a slow spell of the (shared) machine does not land on one size only.
    """
    from petsc4py import PETSc

    from petsheet.discretize.dmesh import DistributedSheet
    from petsheet.solve.problem import Problem
    from petsheet.model.scene import parse_scene
    from petsheet.model.sheet import build_lattice

    cases = []
    for W in sizes:
        s = parse_scene(f"[sheet]\nW = {W}\nperturbation = 0.1\n[physics]\nW_over_R = 0.1\n"
                        "epsilon = 2e-6\nchi_inv = 78\n")
        ds = DistributedSheet(build_lattice(s.W), PETSc.COMM_SELF)
        for backend, reps in (("c", reps_c), ("numpy", reps_np)):
            if backend == "numpy" and W > 300:
                continue
            P = Problem(s, ds, backend=backend)
            q = P.initial_state()
            g = q.duplicate()
            qa = q.getArray().reshape(-1, 3)
            x = P.chart.to_cartesian(qa.copy())
            gl = np.zeros_like(x)

            def terms(P=P, x=x, gl=gl, qa=qa):  # strain, bending and the Winkler term
                for t in P.cart_terms:
                    t.energy_gradient(x, gl)
                for t in P.terms:
                    if t.space == "chart":
                        t.energy_gradient(qa, gl)

            cases.append((W, ds.n_global, backend, reps, terms, lambda P=P, q=q, g=g: P.evaluate(q, g)))
    best = {}
    for _ in range(rounds):
        for W, N, backend, reps, terms, whole in cases:
            for key, f in ((f"{backend}_terms_ns", terms), (f"{backend}_eval_ns", whole)):
                t = best_of(f, reps) / N * 1e9
                best[(W, key)] = min(best.get((W, key), float("inf")), t)
    rows = []
    for W in sizes:
        N = next(c[1] for c in cases if c[0] == W)
        row = {"W": W, "n_vertices": N}
        row.update({key: v for (w, key), v in best.items() if w == W})
        rows.append(row)
        print(f"kernel W={W}: {row}", flush=True)
    return rows


def best_of(f, reps):
    f()
    best = float("inf")
    for _ in range(reps):
        t = time.perf_counter()
        f()
        best = min(best, time.perf_counter() - t)
    return best


def bench_scaling(W_eval, scene, solve_sets, reps=20, rounds=3):
    """One evaluation on 1 and 2 ranks, alternated ``rounds`` times (best of each kept:
    the VM's cores are shared, so one slow round must not decide a ratio), then a whole
    solve on 1 and 2 ranks."""
    out = {"eval": [], "solve": []}
    best = {}
    for _ in range(rounds):
        for n in (1, 2):
            d = run_json([PY, os.path.join(HERE, "probe.py"), "eval", str(W_eval), str(reps)], np_=n)
            print(f"scaling eval np={n}: {d['ns_per_vertex']:.1f} ns/vertex", flush=True)
            if n not in best or d["eval_s"] < best[n]["eval_s"]:
                best[n] = d
    out["eval"] = [best[1], best[2]]
    for n in (1, 2):
        args = [PY, os.path.join(HERE, "probe.py"), "solve", scene]
        for s in solve_sets:
            args += ["--set", s]
        d = run_json(args, np_=n)
        out["solve"].append(d)
        print(f"scaling solve np={n}: {d['iterations']} it, {d['solve_s']:.1f} s", flush=True)
    return out


# Solver configurations for the memory table: TAO's work vectors dominate at W = 300.
MEMORY_CONFIGS = [
    ("default: petsheet's lbfgs, history 7, auto (diagonal) scaling", []),
    ("lbfgs, history 10, auto (diagonal) scaling", ["solver.history=10"]),
    ("lbfgs, single-precision pairs", ["solver.options.tao_lbfgs_pairs=single"]),
    ("bqnls, history 10, auto (diagonal) scaling", ["solver.type=bqnls"]),
    ("blmvm, history 10, diagonal scaling", ["solver.type=blmvm"]),
    ("blmvm, history 5, scalar scaling", ["solver.type=blmvm", "solver.history=5", "solver.scale_type=scalar"]),
    ("bncg", ["solver.type=bncg"]),
    # The Newton configurations: two iterations are enough to allocate the Hessian, its
    # preconditioner and TAO's BNK vectors; the default at two iterations is their baseline.
    ("default, 2 iterations (baseline of the Newton rows)", ["solver.max_it=2"]),
    ("newton: bntr + stcg + MUMPS Cholesky of H + sigma I (H and P kept), 2 iterations",
     ["solver.type=newton", "solver.max_it=2"]),
    ("newton with block Jacobi/ICC(0) of H, 2 iterations",
     ["solver.type=newton", "solver.pc_matrix=hessian", "solver.options.tao_bnk_pc_type=bjacobi",
      "solver.options.tao_bnk_sub_pc_type=icc", "solver.max_it=2"]),
]


def bench_memory(scene, sets):
    """Peak resident memory, summed over 2 ranks, of a W = 300 solve per solver configuration."""
    rows = []
    for label, extra in MEMORY_CONFIGS:
        args = [PY, os.path.join(HERE, "probe.py"), "solve", scene]
        for s in list(sets) + extra:
            args += ["--set", s]
        d = run_json(args, np_=2)
        d["config"] = label
        d["bytes_per_vertex"] = sum(d["peak_rss_bytes"]) / d["n_vertices"]
        rows.append(d)
        print(f"memory [{label}]: {d['bytes_per_vertex'] / 1e3:.2f} kB/vertex summed over 2 ranks, "
              f"{d['solve_s']:.1f} s for {d['iterations']} iterations", flush=True)
    return rows


def bench_scipy(scene, sets, gatol, with_numpy=True):
    rows = []
    # BQNLS with history 10, as this comparison was measured (the label says so)
    common = [f"solver.gatol={gatol}", "solver.type=bqnls", "solver.history=10"] + list(sets)
    for n in (1, 2):
        args = [PY, os.path.join(HERE, "probe.py"), "solve", scene]
        for s in common:
            args += ["--set", s]
        d = run_json(args, np_=n)
        rows.append({"solver": f"petsheet TAO bqnls, {n} rank{'s' if n > 1 else ''}", "evals": d["evals"],
                     "wall_s": d["solve_s"], "energy": d["energy"], "gnorm": d["gnorm"], "status": d["status"],
                     "iterations": d["iterations"]})
        print(f"scipy-comparison petsheet np={n}: {rows[-1]}", flush=True)
    for backend in (("c", "numpy") if with_numpy else ("c",)):
        args = [PY, os.path.join(HERE, "scipy_baseline.py"), scene, str(gatol), backend]
        for s in sets:
            args += ["--set", s]
        d = run_json(args)
        rows.append(d)
        print(f"scipy-comparison {d['solver']}: {d}", flush=True)
    return rows


# The solver configurations of the solvers section: label, --set items, PETSc options.
SOLVERS = [
    ("bqnls (default)", ["solver.type=bqnls"], []),
    ("blmvm", ["solver.type=blmvm"], []),
    ("newton: bntr, stcg, mumps(H + sigma I)", ["solver.type=newton"], []),
    ("newton, icc(H)", ["solver.type=newton", "solver.pc_matrix=hessian"],
     ["-tao_bnk_pc_type", "bjacobi", "-tao_bnk_sub_pc_type", "icc"]),
    ("newton, icc(Gauss-Newton)", ["solver.type=newton", "solver.pc_matrix=gauss_newton"],
     ["-tao_bnk_pc_type", "bjacobi", "-tao_bnk_sub_pc_type", "icc"]),
    ("newton as bnls, mumps(H + sigma I)", ["solver.type=newton"], ["-tao_type", "bnls"]),
    ("hybrid (lbfgs to 1e-6, then newton)", ["solver.type=hybrid"], []),
    ("hybrid, switch at 1e-5", ["solver.type=hybrid", "solver.switch_gatol=1e-5"], []),
]


def bench_solvers(mode):
    """Each solver once per scene, to the paper's rule (gatol off) or the wall cap; the times
    to gatol 1e-6 and 1e-8 are read from the run's history (so BQNLS keeps the scaling
    ``auto`` picks for the scene's gatol 1e-6, diagonal, all the way)."""
    if mode == "full":
        scenes = [("reference W = 100a", os.path.join(ROOT, "runs", "winkler_w100.toml"), [], 900),
                  ("stamp W = 40a", os.path.join(ROOT, "runs", "stamp.toml"), [], 300)]
    else:
        scenes = [("reference at W = 30a", os.path.join(ROOT, "runs", "winkler_w100.toml"), ["sheet.W=30"], 60),
                  ("stamp at W = 25a", os.path.join(ROOT, "runs", "stamp.toml"), ["sheet.W=25"], 60)]
    rows = []
    for scene_label, path, sets, cap in scenes:
        for label, extra, petsc in SOLVERS:
            args = [PY, os.path.join(HERE, "probe.py"), "solve", path, "--cap", str(cap)]
            for x in sets + extra + ["solver.paper_gtol=5e-7"]:
                args += ["--set", x]
            if petsc:
                args += ["--"] + petsc
            d = run_json(args, np_=common.RANKS, timeout=cap + 600)
            d.update(solver=label, scene_label=scene_label)
            rows.append(d)
            print(f"solvers [{scene_label}] {label}: {d['reason']}, {d['iterations']} it, {d['evals']} evals, "
                  f"{d['hessians']} Hessians, {d['krylov']} Krylov, {d['solve_s']:.1f} s; t(1e-6) {d['t_gatol_1e-6']}, "
                  f"t(1e-8) {d['t_gatol_1e-8']}, t(paper) {d['t_paper']}", flush=True)
    return rows


# The quasi-Newton configurations of the floor section: label, --set items, PETSc options.
# "as it was": BQNLS with the Bertsekas active-set estimate (PETSc's default) and history 10,
# petsheet's default before its own L-BFGS, the estimate off and history 7.
AS_IT_WAS = ("bqnls, active-set estimate, history 10 (as it was)", ["solver.type=bqnls", "solver.history=10"],
             ["-tao_bnk_as_type", "bertsekas"])
FLOOR_WINKLER = [
    AS_IT_WAS,
    ("bqnls, no estimate", ["solver.type=bqnls"], []),
    ("blmvm", ["solver.type=blmvm"], []),
    ("lbfgs, history 10", ["solver.type=lbfgs", "solver.history=10"], []),
    ("lbfgs, TAO's line search (no fused trial)", ["solver.type=lbfgs"], ["-tao_lbfgs_line_search", "tao"]),
    ("lbfgs, single-precision pairs", ["solver.type=lbfgs"], ["-tao_lbfgs_pairs", "single"]),
    ("lbfgs (petsheet's, the default)", ["solver.type=lbfgs"], []),
]
FLOOR_STAMP = [
    ("bqnls, active-set estimate", ["solver.type=bqnls"], ["-tao_bnk_as_type", "bertsekas"]),
    ("bqnls, no estimate (the default)", ["solver.type=bqnls"], ["-tao_bnk_as_type", "none"]),
    ("blmvm", ["solver.type=blmvm"], []),
]


def floor_row(d, label, scene_label):
    """Per iteration: the solve's time against one evaluation's, and each PETSc event's share."""
    pe = d["petsc_events"]
    its = max(d["iterations"], 1)
    ev = pe["psEnergyGrad"]
    t_eval = ev["time"] / max(ev["count"], 1)
    t_it = pe["TaoSolve"]["time"] / its
    return {"scene_label": scene_label, "solver": label, "iterations": d["iterations"], "evals": d["evals"],
            "energy": d["energy"], "gnorm": d["gnorm"], "n_vertices": d["n_vertices"], "nprocs": d["nprocs"],
            "sets": d["sets"], "petsc": d["petsc"], "per_iteration_s": t_it, "per_eval_s": t_eval,
            "evals_per_iteration_cost": t_it / t_eval, "monitor_per_iteration_s": d["monitor_s"] / its,
            "events_per_iteration": {k: {"calls": v["count"] / its, "s": v["time"] / its}
                                     for k, v in pe.items() if v["count"] and k != "TaoSolve"},
            "status": d["status"], "reason": d["reason"], "solve_s": d["solve_s"]}


def floor_probe(path, sets, petsc, label, scene_label):
    """One probe.py solve on 2 ranks with --set items and PETSc options, as a floor row."""
    args = [PY, os.path.join(HERE, "probe.py"), "solve", path]
    for x in sets:
        args += ["--set", x]
    args += ["--"] + petsc if petsc else []
    return floor_row(run_json(args, np_=2), label, scene_label)


def bench_floor(mode):
    """Each quasi-Newton configuration for a fixed number of iterations from the flat start
    (gatol off), 2 ranks; the iteration's cost in evaluations is measured within each run."""
    its = 300
    W_list = [100, 300] if mode == "full" else [100]
    scenes = []
    for W in W_list:
        win = os.path.join(ROOT, "runs", "winkler_w100.toml" if W == 100 else "winkler_paper.toml")
        scenes.append((f"Winkler W = {W}a", win, [], FLOOR_WINKLER))
        scenes.append((f"stamp W = {W}a", os.path.join(ROOT, "runs", "stamp.toml"),
                       [f"sheet.W={W}", f"physics.R={10 * W}"], FLOOR_STAMP))
    rows = []
    for scene_label, path, sets, configs in scenes:
        for label, extra, petsc in configs:
            # gatol 1e-12 would pick the scalar J0 ("auto"): the diagonal is the default at 1e-6.
            fixed = [f"solver.max_it={its}", "solver.gatol=1e-12", "solver.scale_type=diagonal"]
            row = floor_probe(path, sets + extra + fixed, petsc, label, scene_label)
            rows.append(row)
            print(f"floor [{scene_label}] {label}: {row['iterations']} it, {row['evals']} evals, "
                  f"{row['per_iteration_s'] * 1e3:.2f} ms/it = {row['evals_per_iteration_cost']:.2f} evaluations "
                  f"({row['per_eval_s'] * 1e3:.2f} ms each)", flush=True)
    out = {"iterations": its, "rows": rows}
    if mode == "full":
        out["to_gatol"] = bench_to_gatol()
    return out


def bench_to_gatol():
    """runs/winkler_w100.toml to its gatol 1e-6 (as it was against now) and stamps to 1e-6 with and
    without the active-set estimate."""
    # As it was and the default alternate, twice: the target is their ratio, and this machine's
    # speed drifts by tens of per cent over minutes, so one run of each can land in different
    # weather; the report takes the ratio of their sums.
    default = ("default: lbfgs (petsheet's)", [], [])
    cases = [("Winkler W = 100a", os.path.join(ROOT, "runs", "winkler_w100.toml"),
              [AS_IT_WAS, default, AS_IT_WAS, default,
               ("bqnls, no estimate", ["solver.type=bqnls"], []),
               ("lbfgs, history 10", ["solver.history=10"], []),
               ("lbfgs, single-precision pairs", [], ["-tao_lbfgs_pairs", "single"])]),
             ]
    # A stamp's bounds are active: whether BQNLS's active-set estimate pays for its second
    # LMVM application per iteration in iterations, over sizes and seeds.
    stamp = os.path.join(ROOT, "runs", "stamp.toml")
    for W, seed in ((40, 1), (40, 2), (40, 3), (60, 1), (100, 1)):
        sets = [f"sheet.W={W}", f"physics.R={10 * W}", f"sheet.seed={seed}"]
        cases.append((f"stamp W = {W}a, seed {seed}", stamp,
                      [("bqnls, active-set estimate", sets, ["-tao_bnk_as_type", "bertsekas"]),
                       ("bqnls, no estimate", sets, ["-tao_bnk_as_type", "none"])]))
    rows = []
    for scene_label, path, configs in cases:
        for label, extra, petsc in configs:
            row = floor_probe(path, extra, petsc, label, scene_label)
            row["run"] = 1 + sum(r["scene_label"] == scene_label and r["solver"] == label for r in rows)
            rows.append(row)
            print(f"to-gatol [{scene_label}] {label} (run {row['run']}): {row['reason']}, {row['iterations']} it, "
                  f"{row['evals']} evals, "
                  f"{row['solve_s']:.1f} s, E = {row['energy']:.12e}", flush=True)
    return rows


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--full", action="store_true")
    ap.add_argument("--only", nargs="*", default=None)
    ap.add_argument("--ranks", type=int, default=2, help="ranks of the solvers and tradeoffs sections")
    a = ap.parse_args()
    common.RANKS = a.ranks
    mode = "full" if a.full else "quick"
    os.makedirs(RESULTS, exist_ok=True)
    os.makedirs(OUT, exist_ok=True)
    res = {"mode": mode, "machine": machine()}
    path = os.path.join(RESULTS, f"{mode}.json")
    if a.only is not None and os.path.exists(path):
        with open(path) as fh:
            res.update({k: v for k, v in json.load(fh).items() if k not in ("mode", "machine")})
    res.setdefault("measured", {})
    want = (lambda k: a.only is None or k in a.only)

    stamp = {k: res["machine"][k] for k in ("date", "commit")}

    def save():  # after every section: a crash later loses nothing
        for k in ("kernel", "memory", "scaling", "scipy", "hessian", "solvers", "tradeoffs", "floor"):
            if k in res and want(k):
                res.setdefault("measured", {})[k] = stamp  # when and at which commit each section ran
        with open(path, "w") as fh:
            json.dump(res, fh, indent=1)

    ref = os.path.join(ROOT, "runs", "winkler_w100.toml")
    t0 = time.time()
    if want("kernel"):
        res["kernel"] = bench_kernel([100, 200, 300, 600] if mode == "full" else [100, 200, 300])
        save()
    if want("memory"):
        res["memory"] = bench_memory(os.path.join(ROOT, "runs", "winkler_paper.toml"),
                                     ["solver.max_it=300" if mode == "full" else "solver.max_it=100"])
        save()
    if want("scaling"):
        sets = [] if mode == "full" else ["sheet.W=50", "physics.R=500"]
        res["scaling"] = bench_scaling(300, ref, sets)
        save()
    if want("scipy"):
        sets = [] if mode == "full" else ["sheet.W=40", "physics.R=400"]
        res["scipy"] = bench_scipy(ref, sets, 1e-6 if mode == "full" else 1e-5)
        save()
    if want("hessian"):
        res["hessian"] = [run_json([PY, os.path.join(HERE, "probe.py"), "assembly", str(W), "5"], np_=1)
                          for W in ([100, 300] if mode == "full" else [100])]
        print(f"hessian: {res['hessian']}", flush=True)
        save()
    if want("solvers"):
        res["solvers"] = bench_solvers(mode)
        save()
    if want("floor"):
        res["floor"] = bench_floor(mode)
        save()
    elif a.only is not None and "to_gatol" in a.only:  # the floor's runs to gatol alone, kept with its rows
        res.setdefault("floor", {"iterations": 0, "rows": []})["to_gatol"] = bench_to_gatol()
        save()
    if want("tradeoffs"):
        from tradeoffs import run_tradeoffs

        res["tradeoffs"] = run_tradeoffs(mode, OUT)
        save()
    res["elapsed_s"] = time.time() - t0
    with open(path, "w") as fh:
        json.dump(res, fh, indent=1)
    from report import write_reports

    write_reports(RESULTS)
    print(f"wrote {path} ({res['elapsed_s']:.0f} s)")


if __name__ == "__main__":
    sys.path.insert(0, HERE)
    main()
