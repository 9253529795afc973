"""Tables for docs/notes/performance.md and docs/tradeoffs.md from benchmarks/results/*.json."""
import json
import math
import os

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def fmt(v, f="{:.3g}"):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    return f.format(v)


def section_kernel(r):
    lines = ["| W/a | vertices | numpy terms (ns/vertex) | C terms (ns/vertex) | numpy/C | C whole evaluation (ns/vertex) |",
             "|---|---|---|---|---|---|"]
    for k in r["kernel"]:
        npt, ct = k.get("numpy_terms_ns"), k["c_terms_ns"]
        lines.append(f"| {k['W']:g} | {k['n_vertices']:,} | {fmt(npt, '{:.0f}')} | {ct:.1f} | "
                     f"{fmt(npt / ct if npt else None, '{:.0f}×')} | {k['c_eval_ns']:.1f} |")
    return lines


def section_scaling(r):
    s = r["scaling"]
    e1, e2 = s["eval"]
    # The split: from petsheet's log events (compute = psEnergyGrad without the exchange,
    # psGhostFwd + psGhostRev), or, in older results, the steps timed one by one.
    events = "compute" in e1["split_s"]
    cols = [("compute", "compute")] if events else [("terms", "kernel"), ("chart", "chart")]
    cols.insert(1, ("exchange", "ghost exchange"))
    how = ("the mean per call of petsheet's log events on the slowest rank (the exchange, psGhostFwd + psGhostRev, "
           "includes waiting for the other rank; compute is psEnergyGrad without it)" if events else
           "the mean of the steps timed one by one on the slowest rank (the exchange includes waiting for the other rank)")
    lines = [f"One evaluation at W = {e1['W']:g}a ({e1['n_vertices']:,} vertices), ghost exchange included: the time is "
             f"the best of 20 (in the best of three alternated 1-/2-rank rounds); the split is {how}:",
             "", "| ranks | time (ms) | ns/vertex | " + " | ".join(f"{lab} (ms)" for _, lab in cols) + " | speed-up |",
             "|---|---|---|" + "---|" * len(cols) + "---|"]
    for e in (e1, e2):
        sp = e["split_s"]
        lines.append(f"| {e['nprocs']} | {e['eval_s'] * 1e3:.2f} | {e['ns_per_vertex']:.1f} | "
                     + " | ".join(f"{sp[k] * 1e3:.2f}" for k, _ in cols) + f" | {e1['eval_s'] / e['eval_s']:.2f}× |")
    s1, s2 = s["solve"]
    lines += ["", f"Whole solve ({s1['n_vertices']:,} vertices, `{os.path.basename(s1['scene'])}` {' '.join(s1['sets'])}):", "",
              "| ranks | iterations | evaluations | solve (s) | per iteration (ms) | in the energy (ms/it) | "
              "petsheet's monitor (ms/it) | TAO internals (ms/it) | speed-up |",
              "|---|---|---|---|---|---|---|---|---|"]
    for d in (s1, s2):
        it = max(d["iterations"], 1)
        mon = d.get("monitor_s")
        tao = d["solve_s"] - d["objective_s"] - (mon or 0.0)
        lines.append(f"| {d['nprocs']} | {d['iterations']} | {d['evals']} | {d['solve_s']:.1f} | {d['solve_s'] / it * 1e3:.2f} | "
                     f"{d['objective_s'] / it * 1e3:.2f} | {fmt(mon / it * 1e3 if mon is not None else None, '{:.2f}')} | "
                     f"{tao / it * 1e3:.2f} | {s1['solve_s'] / d['solve_s']:.2f}× |")
    return lines


def section_scipy(r):
    rows = r["scipy"]
    base = next((x for x in rows if x.get("backend") == "numpy"), None)
    lines = ["| solver | evaluations | wall (s) | final energy | final gradient norm | speed-up over L-BFGS-B (numpy) |",
             "|---|---|---|---|---|---|"]
    for x in rows:
        sp = base["wall_s"] / x["wall_s"] if base else None
        lines.append(f"| {x['solver']} | {x['evals']} | {x['wall_s']:.2f} | {x['energy']:.10e} | {x['gnorm']:.2e} | "
                     f"{fmt(sp, '{:.1f}×')} |")
    return lines


def section_solvers(r):
    """One table per scene: counts first, then the times at which each run crossed the tolerances."""
    lines = []
    for scene in dict.fromkeys(x["scene_label"] for x in r["solvers"]):
        rows = [x for x in r["solvers"] if x["scene_label"] == scene]
        x0 = rows[0]
        lines += [f"**{scene}** ({x0['n_vertices']:,} vertices, `{os.path.basename(x0['scene'])}` "
                  f"{' '.join(s for s in x0['sets'] if not s.startswith('solver.'))}; {x0['nprocs']} rank{'s' if x0['nprocs'] > 1 else ''}; each run to the paper's "
                  f"rule Σ_α \|∇_α E\| < 5e-7 k a or the {x0['cap_s']:g} s cap):", "",
                  "| solver | stop | iterations | evaluations | Hessians | Krylov its per Newton step (mean / max) | "
                  "trust-region radius (first → last; min–max) | energy evals (s) | Hessians (s) | to gatol 1e-6 (s) | "
                  "to gatol 1e-8 (s) | to the paper's rule (s) | wall (s) | E | \|g\| | Σ\|∇E\| (k a) |",
                  "|" + "---|" * 16]
        for x in rows:
            kp = x.get("krylov_per_solve") or []
            rad = [v for _, v in x.get("radius_history") or [] if v == v and v > 0]
            kry = f"{sum(kp) / len(kp):.0f} / {max(kp)}" if kp else "—"
            trr = f"{rad[0]:.2g} → {rad[-1]:.2g}; {min(rad):.2g}–{max(rad):.2g}" if rad else "—"
            stop = "cap" if x.get("capped") else x["reason"].replace("CONVERGED_", "").lower()
            lines.append(f"| {x['solver']} | {stop} | {x['iterations']} | {x['evals']} | {x.get('hessians', 0)} | {kry} | "
                         f"{trr} | {x['objective_s']:.1f} | {fmt(x.get('hessian_s') or None, '{:.1f}')} | "
                         f"{fmt(x.get('t_gatol_1e-6'), '{:.1f}')} | {fmt(x.get('t_gatol_1e-8'), '{:.1f}')} | "
                         f"{fmt(x.get('t_paper'), '{:.1f}')} | {x['solve_s']:.1f} | {x['energy']:.10e} | {x['gnorm']:.1e} | "
                         f"{x['paper_gsum']:.2e} |")
        lines.append("")
    return lines


FLOOR_EVENTS = ("psQNStep", "psQNLineSearch", "MatSolve", "VecCopy", "VecDot", "VecAXPY", "VecPointwiseMult", "VecNorm")


def section_floor(r):
    f = r["floor"]
    lines = [f"Each configuration {f['iterations']} iterations from the flat start on 2 ranks (gatol off, "
             "diagonal J0: the default at gatol 1e-6).  *cost* is the time of one iteration (TaoSolve over the "
             "iterations) in evaluations of the same run (psEnergyGrad over its calls); the event columns are "
             "calls per iteration (ms per iteration).  petsheet's L-BFGS does its vector work in the fused "
             "passes of psQNStep (the whole direction, history update and first trial step included) and, "
             "with its line search fused (the default), in psQNLineSearch (the trial's g.d and |g| in one pass, "
             "and the rare restore of a rejected trial).", "",
             "| scene | solver | vertices | evaluations | ms/iteration | ms/evaluation | **cost (evaluations)** | "
             + " | ".join(FLOOR_EVENTS) + " | E after these iterations |",
             "|---|---|---|---|---|---|---|" + "---|" * len(FLOOR_EVENTS) + "---|"]
    for x in f["rows"]:
        ev = x["events_per_iteration"]
        cells = [f"{ev[k]['calls']:.1f} ({ev[k]['s'] * 1e3:.2f})" if k in ev else "—" for k in FLOOR_EVENTS]
        lines.append(f"| {x['scene_label']} | {x['solver']} | {x['n_vertices']:,} | {x['evals']} | "
                     f"{x['per_iteration_s'] * 1e3:.2f} | {x['per_eval_s'] * 1e3:.2f} | "
                     f"**{x['evals_per_iteration_cost']:.2f}** | " + " | ".join(cells) + f" | {x['energy']:.12e} |")
    if f.get("to_gatol"):
        lines += ["", "To each scene's gatol 1e-6 (2 ranks):", "",
                  "| scene | solver | reason | iterations | evaluations | solve (s) | cost per iteration (evaluations) | "
                  "speed-up | E |", "|---|---|---|---|---|---|---|---|---|"]
        rows = f["to_gatol"]
        # Each scene's first solver is the baseline: speed-ups are against the mean of its
        # runs (it may run more than once, alternated with the default).
        base = {}
        for x in rows:
            base.setdefault(x["scene_label"], x["solver"])
        t0 = {sc: _mean(x["solve_s"] for x in rows if x["scene_label"] == sc and x["solver"] == lab)
              for sc, lab in base.items()}
        for x in rows:
            again = f" (run {x['run']})" if x.get("run", 1) > 1 else ""
            lines.append(f"| {x['scene_label']} | {x['solver']}{again} | {x['reason']} | {x['iterations']} | "
                         f"{x['evals']} | {x['solve_s']:.1f} | {x['evals_per_iteration_cost']:.2f} | "
                         f"{t0[x['scene_label']] / x['solve_s']:.2f}× | {x['energy']:.12e} |")
        for sc, lab in base.items():
            for other in dict.fromkeys(x["solver"] for x in rows if x["scene_label"] == sc and x.get("run", 1) > 1):
                if other == lab:
                    continue
                a = [x["solve_s"] for x in rows if x["scene_label"] == sc and x["solver"] == lab]
                b = [x["solve_s"] for x in rows if x["scene_label"] == sc and x["solver"] == other]
                if len(a) != len(b):  # not run in pairs: no ratio of sums
                    continue
                lines += ["", f"{sc}, {lab} against {other}, run alternately: "
                          f"{' + '.join(f'{t:.1f}' for t in a)} s against {' + '.join(f'{t:.1f}' for t in b)} s, "
                          f"**{sum(a) / sum(b):.2f}×** (the runs' ratios "
                          f"{', '.join(f'{p / q:.2f}' for p, q in zip(a, b))})."]
    return lines


def _mean(values):
    values = list(values)
    return sum(values) / len(values)


def write_reports(results_dir):
    blocks = ["# Performance", "",
              "Every number here was produced by `make bench` (quick) or `make bench-full`",
              "(`benchmarks/run.py`); the raw results are in `benchmarks/results/*.json`.",
              "Ratios are taken between runs of the same invocation, on the same machine.",
              "Elsewhere: memory and set-up time at scale, the partition table and the 5.2M-vertex",
              "run in [scale.md](scale.md); the time and memory of a 10-mode stability solve at",
              "W = 100a and 300a in [stability.md](stability.md); Newton's counts in [newton.md](newton.md).", ""]
    for mode in ("quick", "full"):
        p = os.path.join(results_dir, f"{mode}.json")
        if not os.path.exists(p):
            continue
        with open(p) as fh:
            r = json.load(fh)
        m = r["machine"]
        blocks += [f"## `{mode}` mode", "",
                   f"Machine: {m['cpu']}, {m['cores']} cores; Python {m['python']}, PETSc {m['petsc']}; "
                   f"last run {m['date']}, commit {m['commit']}.", ""]
        meas = r.get("measured", {})
        if meas:
            blocks += ["Sections measured: " + "; ".join(
                f"{k} {v['date']} at {v['commit']}" for k, v in meas.items()) + ".", ""]
        if "kernel" in r:
            blocks += ["### Energy and gradient per vertex (one core)", ""] + section_kernel(r) + [""]
            blocks += ["*terms*: strain + bending + substrate on the rank's arrays; *whole evaluation*: "
                       "`Problem.evaluate`, with the chart map, its pull-back and the PETSc vectors.", ""]
        if "memory" in r:
            mem = r["memory"] if isinstance(r["memory"], list) else [dict(r["memory"], config="default")]
            m0 = mem[0]
            blocks += ["### Memory", "",
                       f"Peak resident memory of a W = 300a solve on 2 ranks ({m0['n_vertices']:,} vertices, "
                       f"{m0['iterations']} iterations each), summed over the ranks; Python, PETSc and MPI "
                       + (f"included ({max(m0['rss_after_import_bytes']) / 2**20:.0f} MiB per process before any data):"
                          if m0.get("rss_after_import_bytes") else "included:"), "",
                       "| solver configuration | MiB when the solve starts | peak MiB (sum of 2 ranks) | peak kB per vertex | "
                       "solve (s) | energy after these iterations |",
                       "|---|---|---|---|---|---|"]
            for d in mem:
                start = sum(d.get("rss_before_solve_bytes", [])) / 2**20
                blocks.append(f"| {d['config']} | {fmt(start or None, '{:.0f}')} | {sum(d['peak_rss_bytes']) / 2**20:.0f} | "
                              f"**{d['bytes_per_vertex'] / 1e3:.2f}** | {d['solve_s']:.1f} | {d['energy']:.6g} |")
            blocks.append("")
        if "scaling" in r:
            blocks += ["### Parallel scaling", ""] + section_scaling(r) + [""]
        if "scipy" in r:
            blocks += ["### Against scipy's L-BFGS-B", "",
                       "Same energy, same start, same stopping rule (gradient 2-norm below the tolerance), history 10."
                       , ""] + section_scipy(r) + [""]
        if "hessian" in r:
            blocks += ["### Hessian assembly and the preconditioner's memory (1 rank)", "",
                       "Best of 5 in 3 alternated rounds.  Memory: AIJ stores 8 bytes of value and 4 of column "
                       "index per entry (plus a row pointer per row), so kB/vertex ≈ 12 × entries/vertex / 1000.", "",
                       "| W/a | vertices | assembly, values in place (s) | assembly, MatSetValuesBlockedLocal (s) | "
                       "the blocks alone (s) | Hessian entries/vertex (kB) | ICC(0) entries/vertex (kB) |",
                       "|---|---|---|---|---|---|---|"]
            for h in r["hessian"]:
                blocks.append(f"| {h['W']:g} | {h['n_vertices']:,} | {h['in_place_s']:.3f} | {h['matsetvalues_s']:.3f} | "
                              f"{h['blocks_s']:.3f} | {h['hessian_nnz_per_vertex']:.1f} ({h['hessian_nnz_per_vertex'] * 12e-3:.2f}) | "
                              f"{h['icc0_nnz_per_vertex']:.1f} ({h['icc0_nnz_per_vertex'] * 12e-3:.2f}) |")
            blocks.append("")
        if "solvers" in r:
            blocks += ["### Solvers: quasi-Newton, Newton-Krylov and the hybrid", "",
                       "Counts do not depend on the machine's load; the times are from the run's own history "
                       "(when it first crossed each tolerance) and petsheet's log events (psEnergyGrad, psHessian).", ""]
            blocks += section_solvers(r)
        if "floor" in r:
            blocks += ["", "### One quasi-Newton iteration against one evaluation", ""] + section_floor(r) + [""]
    write_doc(os.path.join("notes", "performance.md"), blocks, "performance.md")
    write_tradeoffs(results_dir)


def write_doc(name, lines, notes):
    """docs/NAME from generated lines, followed by the hand-written benchmarks/notes/NOTES if present
    (the notes live beside the benchmarks, so docs/ holds each text once)."""
    path = os.path.join(HERE, "notes", notes)
    if os.path.exists(path):
        with open(path) as fh:
            lines = lines + [fh.read()]
    with open(os.path.join(ROOT, "docs", name), "w") as fh:
        fh.write("\n".join(lines) + "\n")


def write_tradeoffs(results_dir):
    for mode in ("full", "quick"):
        p = os.path.join(results_dir, f"{mode}.json")
        if os.path.exists(p):
            with open(p) as fh:
                r = json.load(fh)
            if "tradeoffs" in r:
                break
    else:
        return
    t = r["tradeoffs"]
    rows, plan = t["rows"], t["plan"]
    m = r["machine"]
    lines = ["# The speed–accuracy trade", "",
             f"Measured by `benchmarks/run.py --{mode}` (`make bench{'-full' if mode == 'full' else ''}`) on {m['cpu']} "
             f"(the run's date and commit are in the JSON); every solve on {rows[0].get('nprocs', 2)} rank"
             f"{'s' if rows[0].get('nprocs', 2) > 1 else ''}; the table and the figure are drawn by `benchmarks/report.py` "
             f"(run at the end of `benchmarks/run.py`) from `benchmarks/results/{mode}.json`.", "",
             f"Physics fixed: W/R = 0.1, ε = {plan['eps']:g}, χ⁻¹ = {plan['chi_inv']:g}; base W = {plan['W_base']}a, "
             f"gatol 1e-6, the default solver (`auto`: petsheet's L-BFGS without bounds), history {plan.get('history_default', 10)}, `auto` scaling (diagonal at this tolerance).  Errors are relative to the reference run "
             f"(W = {plan['W_ref']}a, gatol 1e-9), in L/W, λ/W (edge) and U/U_bare.", "",
             "| knob | value | iterations | evaluations | wall (s) | L/W | λ/W | U/U_bare | err L | err λ | err U |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for x in rows:
        lines.append(f"| {x['knob']} | {x['value']} | {x['iterations']} | {x['evals']} | {x['solve_s']:.1f} | "
                     f"{fmt(x['L_over_W'], '{:.4f}')} | {fmt(x['lambda_over_W'], '{:.4f}')} | {fmt(x['U_over_U_bare'], '{:.5f}')} | "
                     f"{fmt(x.get('err_L_over_W'), '{:.1%}')} | {fmt(x.get('err_lambda_over_W'), '{:.1%}')} | "
                     f"{fmt(x.get('err_U_over_U_bare'), '{:.2%}')} |")
    lines += ["", "![Pareto plot](tradeoffs.png)", ""]
    write_doc("tradeoffs.md", lines, "tradeoffs.md")
    pareto(rows, os.path.join(ROOT, "docs", "tradeoffs.png"))


def place_labels(ax, points, fontsize=8):
    """Annotate ``points`` [(x, y, text)], each label at the nearest of rings of offsets whose box
    overlaps no label or marker placed before and stays in the frame (greedy, in display space);
    a label placed away from its point gets a thin leader line.  Where no place is free, the
    candidate with the least overlap."""
    from matplotlib.transforms import Bbox

    fig = ax.figure
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    frame = ax.get_window_extent(renderer)
    # the markers themselves are obstacles (about 8 points across)
    px = fig.dpi / 72.0
    placed = []
    for x, y, _ in points:
        if x == x and y == y:
            X, Y = ax.transData.transform((x, y))
            placed.append(Bbox.from_extents(X - 4 * px, Y - 4 * px, X + 4 * px, Y + 4 * px))
    offsets = [(r * math.cos(t), r * math.sin(t)) for r in (5, 12, 20, 30, 42, 56)
               for t in [k * math.pi / 6 for k in (0, 6, 1, 11, 5, 7, 2, 10, 4, 8, 3, 9)]]

    def overlap(box):
        return sum(max(0.0, min(box.x1, b.x1) - max(box.x0, b.x0)) * max(0.0, min(box.y1, b.y1) - max(box.y0, b.y0))
                   for b in placed)

    for x, y, text in points:
        if not (x == x and y == y):
            continue
        best = None
        for dx, dy in offsets:
            a = ax.annotate(text, (x, y), fontsize=fontsize, xytext=(dx, dy), textcoords="offset points",
                            ha="left" if dx >= 0 else "right", va="bottom" if dy >= 0 else "top")
            box = a.get_window_extent(renderer).expanded(1.1, 1.2)
            inside = frame.x0 <= box.x0 and box.x1 <= frame.x1 and frame.y0 <= box.y0 and box.y1 <= frame.y1
            score = overlap(box) + (0.0 if inside else 1e9)
            a.remove()
            if best is None or score < best[0]:
                best = (score, dx, dy, box)
            if score == 0.0:
                break
        _, dx, dy, box = best
        far = math.hypot(dx, dy) > 8
        ax.annotate(text, (x, y), fontsize=fontsize, xytext=(dx, dy), textcoords="offset points",
                    ha="left" if dx >= 0 else "right", va="bottom" if dy >= 0 else "top",
                    arrowprops=dict(arrowstyle="-", lw=0.4, color="0.4") if far else None)
        placed.append(box)


def pareto(rows, path):
    """The trade, one column per knob (small multiples: in one frame the knobs' points sat on
    one another at the error floor and their labels overlapped); the reference in each."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    markers = {"resolution W/a": "o", "gatol": "s", "history": "^", "solver": "D", "hybrid, gatol": "P"}
    knobs = [k for k in markers if any(x["knob"] == k for x in rows)]
    if not knobs:  # nothing measured against the reference: no figure
        return
    ref = [x for x in rows if x["knob"] == "reference"]
    fig, ax = plt.subplots(2, len(knobs), figsize=(3.0 * len(knobs), 6.4), dpi=120, sharex=True, sharey="row",
                           squeeze=False)
    n = rows[0].get("nprocs", 2)
    labels = {}
    for j, knob in enumerate(knobs):
        sel = [x for x in rows if x["knob"] == knob]
        for i, key in enumerate(("err_L_over_W", "err_U_over_U_bare")):
            a = ax[i][j]
            for group, mk, c in ((sel, markers[knob], f"C{j}"), (ref, "*", "C5")):
                xs = [x["solve_s"] for x in group]
                ys = [max(x.get(key) or 0.0, 1e-5) if x.get(key) == x.get(key) else float("nan") for x in group]
                a.plot(xs, ys, mk, color=c, ms=7, alpha=0.8)
                labels.setdefault((i, j), []).extend((x, y, str(s["value"])) for x, y, s in zip(xs, ys, group))
            a.set_xscale("log")
            a.set_yscale("log")
            if i == 0:
                a.set_title(knob, fontsize=9)
            if i == 1:
                a.set_xlabel(f"wall time, {n} rank{'s' if n > 1 else ''} (s)", fontsize=8)
            if j == 0:
                a.set_ylabel(("relative error of L/W", "relative error of U/U_bare")[i] + " (floor 1e-5)", fontsize=8)
            a.tick_params(labelsize=8)
    fig.tight_layout()
    for (i, j), pts in labels.items():
        place_labels(ax[i][j], pts)
    fig.savefig(path)
    plt.close(fig)
