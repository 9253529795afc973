"""The tables of docs/notes/scale.md from benchmarks/results/scale_*.jsonl and partition_table.jsonl.

    python benchmarks/scale_report.py memory|setup|partition
"""
import json
import os
import sys

HERE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "results")
MiB = 2**20


def rows(name):
    path = os.path.join(HERE, name)
    return [json.loads(ln) for ln in open(path)] if os.path.exists(path) else []


def memory():
    print("| tree | solver | p | iterations, evaluations | peak above base, largest rank (MiB) | ratio to 1 rank |")
    print("|---|---|---|---|---|---|")
    for name, tree, solver in (("scale_memory.jsonl", "this branch", "default (bqnls)"),
                               ("scale_memory_b6443d9.jsonl", "b6443d9", "default (bqnls)"),
                               ("scale_memory_lean.jsonl", "this branch", "blmvm, history 5, scalar"),
                               ("scale_memory_lean_b6443d9.jsonl", "b6443d9", "blmvm, history 5, scalar")):
        one = None
        for d in rows(name):
            above = max(p - b for p, b in zip(d["peak_rss_bytes"], d["rss_after_import_bytes"])) / MiB
            one = above if d["nprocs"] == 1 else one
            ratio = f"{above / one:.3f}" if one and d["nprocs"] > 1 else "1"
            print(f"| {tree} | {solver} | {d['nprocs']} | {d['iterations']}, {d['evals']} | {above:.0f} | {ratio} |")


def setup():
    print("| set-up | p | wall (s) | CPU before the first collective, largest rank (s) | CPU in all, largest rank (s) "
          "| peak above base, largest rank (MiB) | ghosts, largest rank |")
    print("|---|---|---|---|---|---|---|")
    for d in rows("scale_setup.jsonl"):
        print(f"| {'whole sheet per rank' if d['whole'] else 'own part only'} | {d['nprocs']} | "
              f"{d['setup_wall_s']:.1f} | {d.get('max_local_cpu_s', float('nan')):.2f} | {d['max_cpu_s']:.2f} | "
              f"{d['max_peak_above_base_bytes'] / MiB:.0f} | {max(r['n_ghost'] for r in d['ranks'])} |")


def partition():
    data = rows("partition_table.jsonl")
    for W in sorted({d["W"] for d in data}):
        sel = [d for d in data if d["W"] == W]
        print(f"\nW = {W:g}a ({sel[0]['n_vertices']:,} vertices): ghosts over owned vertices, largest rank (mean), "
              "and the balance of owned triangles (max/mean)\n")
        print("| p | owned per rank | rows: ghosts/owned | rows: triangle balance | curve: ghosts/owned "
              "| curve: triangle balance |")
        print("|---|---|---|---|---|---|")
        for p in sorted({d["p"] for d in sel}):
            r = next(d for d in sel if d["p"] == p and d["order"] == "rows")
            c = next(d for d in sel if d["p"] == p and d["order"] == "curve")
            print(f"| {p} | {r['owned_mean']:,.0f} | {r['ghost_over_owned_max']:.4f} ({r['ghost_over_owned_mean']:.4f}) "
                  f"| {r['triangle_balance']:.4f} | {c['ghost_over_owned_max']:.4f} ({c['ghost_over_owned_mean']:.4f}) "
                  f"| {c['triangle_balance']:.4f} |")


def bigrun(d):
    """The phase table of benchmarks/scale_bigrun.sh's directory ``d``: wall time and memory per phase."""
    def log(name):
        t0 = float(open(os.path.join(d, f"{name}.log.start")).read().split()[0])
        lines = [(float(ln.split(" ", 1)[0]), ln.split(" ", 1)[1].strip()) for ln in open(os.path.join(d, f"{name}.log"))
                 if ln[:1].isdigit()]
        return t0, lines

    def first(lines, needle):
        return next(t for t, ln in lines if needle in ln)

    def last(lines):
        return lines[-1][0]

    def rss(name):
        return [json.loads(ln) for ln in open(os.path.join(d, f"{name}_rss.jsonl"))]

    t0, run = log("run")
    phases = [("set-up (start to the sheet's log line: imports, generation, distribution)", t0, first(run, "petsheet: sheet:")),
              ("problem (kernel, initial state)", first(run, "petsheet: sheet:"), first(run, "petsheet: kernel:")),
              ("solve (TAO set-up and 100 iterations)", first(run, "petsheet: kernel:"), first(run, "petsheet: TAO ")),
              ("output (observables, write)", first(run, "petsheet: TAO "), first(run, "petsheet: wrote "))]
    a0, ana = log("analyze")
    phases.append(("analyze (2 ranks: read slabs, analyse, store /analysis)", a0, last(ana)))
    samples = {"run": rss("run"), "analyze": rss("analyze")}
    print("| phase | wall (s) | peak RSS, largest rank (MiB) | peak RSS, sum of ranks (MiB) |")
    print("|---|---|---|---|")
    for label, a, b in phases:
        pool = samples["analyze" if label.startswith("analyze") else "run"]
        sel = [s_ for s_ in pool if a - 1 <= s_["t"] <= b + 1 and s_["rss"]]
        big = max((max(s_["rss"].values()) for s_ in sel), default=0) / MiB
        tot = max((sum(s_["rss"].values()) for s_ in sel), default=0) / MiB
        print(f"| {label} | {b - a:.0f} | {big:.0f} | {tot:.0f} |")
    for t, ln in run:
        if ln.startswith(("petsheet: sheet:", "petsheet: TAO ", "petsheet: energies:")):
            print(f"    {ln}")


if __name__ == "__main__":
    if sys.argv[1] == "bigrun":
        bigrun(sys.argv[2])
    else:
        {"memory": memory, "setup": setup, "partition": partition}[sys.argv[1]]()
