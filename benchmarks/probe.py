"""MPI probes for the benchmarks; run under mpirun by benchmarks/run.py.

    probe.py eval  W REPS          time one energy+gradient evaluation, split in parts
    probe.py solve SCENE [--set k=v ...] [-o OUT] [-- PETSc options]   one solve, timed, with peak memory

Prints one JSON line on rank 0.
"""
import json
import resource
import sys
import time


def eval_probe(W, reps):
    from mpi4py import MPI
    from petsc4py import PETSc

    from petsheet.discretize.dmesh import DistributedSheet
    from petsheet.solve.problem import Problem
    from petsheet.model.scene import parse_scene
    from petsheet.model.sheet import build_lattice

    comm = MPI.COMM_WORLD
    s = parse_scene(f"[sheet]\nW = {W}\nperturbation = 0.1\n[physics]\nW_over_R = 0.1\n"
                    "epsilon = 2e-6\nchi_inv = 78\n")
    ds = DistributedSheet(build_lattice(s.W), PETSc.COMM_WORLD)
    P = Problem(s, ds, backend="c")
    q = P.initial_state()
    g = q.duplicate()
    P.evaluate(q, g)
    parts = {"exchange": 0.0, "chart": 0.0, "terms": 0.0}
    best = float("inf")
    for _ in range(reps):
        comm.Barrier()
        t0 = time.perf_counter()
        P.evaluate(q, g)
        comm.Barrier()
        best = min(best, time.perf_counter() - t0)
    # The split: the same steps as Problem.evaluate, timed one by one.
    x = P._x
    for _ in range(reps):
        t = time.perf_counter()
        ds.update_ghosts(q)
        t1 = time.perf_counter()
        with q.localForm() as ql, g.localForm() as gll:
            qloc = ql.getArray(readonly=True).reshape(-1, 3)
            gl = gll.getArray().reshape(-1, 3)
            P.chart.to_cartesian(qloc, out=x, zero=gl, keep=True)
            t2 = time.perf_counter()
            for term in P.cart_terms:
                term.energy_gradient(x, gl)
        t3 = time.perf_counter()
        ds.sum_ghosts(g)
        t4 = time.perf_counter()
        garr = g.getArray().reshape(-1, 3)
        qown = q.getArray(readonly=True).reshape(-1, 3)
        P.chart.pullback(qown, garr, K=P._sub.K if P._sub is not None else 0.0, cached=True)
        for term in P.chart_terms:
            term.energy_gradient(qown, garr)
        t5 = time.perf_counter()
        parts["exchange"] += (t1 - t) + (t4 - t3)
        parts["chart"] += (t2 - t1) + (t5 - t4)
        parts["terms"] += t3 - t2
    parts = {k: comm.allreduce(v / reps, op=MPI.MAX) for k, v in parts.items()}
    if comm.rank == 0:
        print(json.dumps({"W": W, "n_vertices": ds.n_global, "nprocs": comm.size, "eval_s": best,
                          "ns_per_vertex": best / ds.n_global * 1e9, "split_s": parts}))


def _rss() -> int:
    """Resident memory of this process now (bytes), from /proc (0 where there is none)."""
    try:
        with open("/proc/self/status") as fh:
            return next(int(ln.split()[1]) * 1024 for ln in fh if ln.startswith("VmRSS:"))
    except (OSError, StopIteration):
        return 0


def solve_probe(argv):
    import petsc4py

    petsc = argv[argv.index("--") + 1:] if "--" in argv else []
    argv = argv[:argv.index("--")] if "--" in argv else argv
    petsc4py.init([sys.argv[0]] + petsc)
    from mpi4py import MPI
    from petsc4py import PETSc

    from petsheet.app import solve_scene
    from petsheet.log import setup_logging
    from petsheet.model.scene import load_scene

    comm = MPI.COMM_WORLD
    rss_imported = _rss()  # the process with Python, numpy, MPI and PETSc, before any data
    setup_logging(30, rank=comm.rank)
    sets = [argv[i + 1] for i, a in enumerate(argv) if a == "--set"]
    scene = load_scene(argv[0], sets)
    import petsheet.solve.minimizer as mm
    import petsheet.solve.problem as pm

    timer = {"objective": 0.0, "monitor": 0.0}

    def time_calls(cls, name, key):
        orig_method = getattr(cls, name)

        def timed(self, *args):
            t = time.perf_counter()
            try:
                return orig_method(self, *args)
            finally:
                timer[key] += time.perf_counter() - t

        setattr(cls, name, timed)

    time_calls(pm.Problem, "evaluate", "objective")
    time_calls(mm.Minimizer, "_monitor", "monitor")  # petsheet's Python per iteration

    rss_at = {}
    orig_solve = mm.Minimizer.solve

    def solve_noting_rss(self, x0):  # resident memory once the sheet and problem are set up
        rss_at["before_solve"] = _rss()
        return orig_solve(self, x0)

    mm.Minimizer.solve = solve_noting_rss
    out = next((argv[i + 1] for i, a in enumerate(argv) if a == "-o"), None)
    t0 = time.perf_counter()
    res, totals, prob, q = solve_scene(scene, comm=PETSc.COMM_WORLD, output=out, write=out is not None)
    total = time.perf_counter() - t0
    rss = comm.allgather(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024)
    obj = comm.allreduce(timer["objective"], op=MPI.MAX)
    mon = comm.allreduce(timer["monitor"], op=MPI.MAX)
    before = comm.allgather(rss_at.get("before_solve", 0))
    imported = comm.allgather(rss_imported)
    owned = comm.allgather(prob.ds.n_owned)
    parts = prob.energy_parts(q)
    if comm.rank == 0:
        print(json.dumps({"scene": argv[0], "sets": sets, "nprocs": comm.size, "status": res.status,
                          "reason": res.reason, "iterations": res.iterations, "evals": res.n_evals,
                          "solve_s": res.wall, "total_s": total, "objective_s": obj, "monitor_s": mon,
                          "energy": res.energy, "gnorm": res.gnorm, "parts": parts,
                          "n_vertices": prob.ds.n_global, "peak_rss_bytes": rss,
                          "rss_before_solve_bytes": before, "rss_after_import_bytes": imported,
                          "n_owned": owned}))


if __name__ == "__main__":
    if sys.argv[1] == "eval":
        eval_probe(float(sys.argv[2]), int(sys.argv[3]))
    else:
        solve_probe(sys.argv[2:])
