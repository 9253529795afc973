"""MPI probes for the benchmarks; run under mpirun by benchmarks/run.py.

    probe.py eval  W REPS          time one energy+gradient evaluation, split in parts
    probe.py assembly W REPS       one Hessian assembly: in place against MatSetValues, and the blocks
    probe.py solve SCENE [--set k=v ...] [--cap S] [-o OUT] [-- PETSc options]   one solve, timed, with
                                   peak memory, petsheet's log events and the Newton records

Prints one JSON line on rank 0.
"""
import json
import resource
import sys
import time


EVENTS = ("psEnergyGrad", "psGhostFwd", "psGhostRev", "psHessian")
# PETSc's own events of a quasi-Newton iteration (section "floor" of run.py): the solve, the
# LMVM application, the line search and every vector pass TAO makes.
PETSC_EVENTS = ("psEnergyGrad", "psQNStep", "psQNLineSearch", "TaoSolve", "TaoObjGradEval", "TaoLineSearchApply", "MatSolve", "MatMult", "VecCopy", "VecSet",
                "VecDot", "VecMDot", "VecNorm", "VecScale", "VecAXPY", "VecAYPX", "VecAXPBY", "VecAXPBYPCZ",
                "VecWAXPY", "VecMAXPY", "VecPointwiseMult", "VecMedian", "VecReduceArith", "VecReduceComm")


def event_totals() -> dict:
    """Seconds in each of petsheet's log events so far, summed over its log stages
    (PETSc's logging must be on: ``PETSc.Log.begin()``)."""
    from petsheet import profiling

    return {name: profiling.event_totals(name)[1] for name in EVENTS}


def petsc_event_totals() -> dict:
    """``{event: {"count", "time"}}`` of :data:`PETSC_EVENTS` so far, summed over log stages, on
    this rank (PETSc's logging must be on)."""
    from petsheet import profiling

    return {name: dict(zip(("count", "time"), profiling.event_totals(name))) for name in PETSC_EVENTS}


def reference_problem(W):
    """The reference physics (W/R = 0.1, epsilon = 2e-6, chi^-1 = 78) at W on COMM_WORLD, perturbed:
    ``(comm, ds, problem, q)``."""
    from mpi4py import MPI
    from petsc4py import PETSc

    from petsheet.discretize.dmesh import DistributedSheet
    from petsheet.model.scene import parse_scene
    from petsheet.model.sheet import build_lattice
    from petsheet.solve.problem import Problem

    s = parse_scene(f"[sheet]\nW = {W}\nperturbation = 0.1\n[physics]\nW_over_R = 0.1\n"
                    "epsilon = 2e-6\nchi_inv = 78\n")
    ds = DistributedSheet(build_lattice(s.W), PETSc.COMM_WORLD)
    P = Problem(s, ds, backend="c")
    return MPI.COMM_WORLD, ds, P, P.initial_state()


def eval_probe(W, reps):
    from mpi4py import MPI
    from petsc4py import PETSc

    PETSc.Log.begin()
    comm, ds, P, q = reference_problem(W)
    g = q.duplicate()
    P.evaluate(q, g)
    best = float("inf")
    before = event_totals()
    for _ in range(reps):
        comm.Barrier()
        t0 = time.perf_counter()
        P.evaluate(q, g)
        comm.Barrier()
        best = min(best, time.perf_counter() - t0)
    # The split from petsheet's own log events (psEnergyGrad holds the ghost exchange).
    ev = {k: v - before.get(k, 0.0) for k, v in event_totals().items()}
    exchange = (ev["psGhostFwd"] + ev["psGhostRev"]) / reps
    parts = {"exchange": exchange, "compute": ev["psEnergyGrad"] / reps - exchange}
    parts = {k: comm.allreduce(v, op=MPI.MAX) for k, v in parts.items()}
    if comm.rank == 0:
        print(json.dumps({"W": W, "n_vertices": ds.n_global, "nprocs": comm.size, "eval_s": best,
                          "ns_per_vertex": best / ds.n_global * 1e9, "split_s": parts}))


def assembly_probe(W, reps, rounds=3):
    """One Hessian assembly of the reference physics at W: values written in place against
    MatSetValuesBlockedLocal, alternated ``rounds`` times (best of ``reps`` kept), and the
    blocks alone; also the matrices' and ICC(0)'s stored entries per vertex."""
    from petsc4py import PETSc

    from petsheet.energy.hessian import Hessian

    comm, ds, P, q = reference_problem(W)
    H = Hessian(P)
    direct = H.mat
    slow = H.mat.duplicate(copy=False)
    H._writers[slow.handle] = None  # this one through MatSetValuesBlockedLocal
    best = {"in_place_s": float("inf"), "matsetvalues_s": float("inf"), "blocks_s": float("inf")}
    qv = P._ghosted(q, "q")
    ds.update_ghosts(qv)
    with qv.localForm() as ql:
        qloc = ql.getArray(readonly=True).reshape(-1, 3).copy()
    for _ in range(rounds):
        for key, f in (("in_place_s", lambda: H.assemble(q, direct)), ("matsetvalues_s", lambda: H.assemble(q, slow)),
                       ("blocks_s", lambda: H.pair_blocks(qloc))):
            for _ in range(reps):
                comm.Barrier()
                t0 = time.perf_counter()
                f()
                comm.Barrier()
                best[key] = min(best[key], time.perf_counter() - t0)
    # Stored entries (values + column indices, AIJ) of the Hessian and of ICC(0) of it, as
    # block Jacobi makes it: one factor of each rank's diagonal block.
    local = direct.getDiagonalBlock() if comm.size > 1 else direct
    pc = PETSc.PC().create(comm=PETSc.COMM_SELF)
    pc.setOperators(local)
    pc.setType("icc")
    pc.setUp()
    nnz_icc = comm.allreduce(pc.getFactorMatrix().getInfo()["nz_used"])
    nnz_h = direct.getInfo(PETSc.Mat.InfoType.GLOBAL_SUM)["nz_used"]
    if comm.rank == 0:
        print(json.dumps({"W": W, "n_vertices": ds.n_global, "nprocs": comm.size, **best,
                          "hessian_nnz_per_vertex": nnz_h / ds.n_global, "icc0_nnz_per_vertex": nnz_icc / ds.n_global}))


def _rss() -> int:
    """Resident memory of this process now (bytes), from /proc (0 where there is none)."""
    try:
        with open("/proc/self/status") as fh:
            return next(int(ln.split()[1]) * 1024 for ln in fh if ln.startswith("VmRSS:"))
    except (OSError, StopIteration):
        return 0


def first_time(rows, col, tol):
    """The time column of the first row whose column ``col`` is below ``tol`` (None: never)."""
    return next((float(r[-1]) for r in rows if r[col] <= tol), None)


def solve_probe(argv):
    """One solve of a scene through ``petsheet.app.solve_scene``; ``--cap S`` stops it after
    S seconds (rank 0's clock, as a signal would: every rank stops at the same iteration)."""
    import petsc4py

    petsc = argv[argv.index("--") + 1:] if "--" in argv else []
    argv = argv[:argv.index("--")] if "--" in argv else argv
    petsc4py.init([sys.argv[0]] + petsc)
    import signal
    import threading

    from mpi4py import MPI
    from petsc4py import PETSc

    from petsheet.app import solve_scene
    from petsheet.log import setup_logging
    from petsheet.model.scene import load_scene

    PETSc.Log.begin()  # petsheet's log events: where the time went
    comm = MPI.COMM_WORLD
    rss_imported = _rss()  # the process with Python, numpy, MPI and PETSc, before any data
    setup_logging(30, rank=comm.rank)
    sets = [argv[i + 1] for i, a in enumerate(argv) if a == "--set"]
    cap = float(argv[argv.index("--cap") + 1]) if "--cap" in argv else None
    scene = load_scene(argv[0], sets)
    import petsheet.solve.minimizer as mm

    timer = {"monitor": 0.0}
    orig_monitor = mm.Minimizer._monitor

    def timed_monitor(self, *args):  # petsheet's Python per iteration
        t = time.perf_counter()
        try:
            return orig_monitor(self, *args)
        finally:
            timer["monitor"] += time.perf_counter() - t

    mm.Minimizer._monitor = timed_monitor
    rss_at, seen = {}, {}
    orig_solve = mm.Minimizer.solve

    def solve_noting_rss(self, x0):  # resident memory once the sheet and problem are set up
        rss_at["before_solve"] = _rss()
        seen["minimizer"] = self
        timer_thread = None
        if cap and comm.rank == 0:  # the minimizer's per-iteration flag reduction spreads it
            timer_thread = threading.Timer(cap, lambda: setattr(self, "_signal", int(signal.SIGALRM)))
            timer_thread.daemon = True
            timer_thread.start()
        try:
            return orig_solve(self, x0)
        finally:
            if timer_thread is not None:
                timer_thread.cancel()

    mm.Minimizer.solve = solve_noting_rss
    out = next((argv[i + 1] for i, a in enumerate(argv) if a == "-o"), None)
    t0 = time.perf_counter()
    res, totals, prob, q = solve_scene(scene, comm=PETSc.COMM_WORLD, output=out, write=out is not None)
    total = time.perf_counter() - t0
    ev = {k: comm.allreduce(v, op=MPI.MAX) for k, v in event_totals().items()}
    pev = {k: {"count": d["count"], "time": comm.allreduce(d["time"], op=MPI.MAX)}
           for k, d in petsc_event_totals().items()}
    rss = comm.allgather(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024)
    mon = comm.allreduce(timer["monitor"], op=MPI.MAX)
    before = comm.allgather(rss_at.get("before_solve", 0))
    imported = comm.allgather(rss_imported)
    owned = comm.allgather(prob.ds.n_owned)
    parts = prob.energy_parts(q)
    m = seen["minimizer"]
    ka = scene.k * scene.a
    hist = res.history
    newton = {}
    if m.krylov_solves:
        reasons = {}
        for its, why, *_ in m.krylov_solves:
            reasons[why] = reasons.get(why, 0) + 1
        newton = {"krylov_per_solve": [int(r[0]) for r in m.krylov_solves],
                  "krylov_reasons": reasons,
                  "step_norms": [float(r[2]) for r in m.krylov_solves],
                  "radius_history": [[int(i), float(r)] for i, r in m.radius_history]}
    if comm.rank == 0:
        print(json.dumps({"scene": argv[0], "sets": sets, "petsc": petsc, "nprocs": comm.size, "status": res.status,
                          "reason": res.reason, "capped": res.reason == "INTERRUPTED_SIGALRM", "cap_s": cap,
                          "iterations": res.iterations, "evals": res.n_evals,
                          "hessians": res.n_hessians, "krylov": res.n_krylov,
                          "solve_s": res.wall, "total_s": total, "objective_s": ev["psEnergyGrad"],
                          "hessian_s": ev["psHessian"], "monitor_s": mon, "events_s": ev,
                          "petsc_events": pev, "energy_calls": m.problem.n_evals,
                          "energy": res.energy, "gnorm": res.gnorm, "paper_gsum": res.paper_gsum,
                          "t_gatol_1e-6": first_time(hist[:, [2, 3]], 0, 1e-6 * ka),
                          "t_gatol_1e-8": first_time(hist[:, [2, 3]], 0, 1e-8 * ka),
                          "t_paper": first_time([(sg, t) for _, sg, t in m.paper_history], 0, 5e-7 * ka),
                          "parts": parts, "n_vertices": prob.ds.n_global, "peak_rss_bytes": rss,
                          "rss_before_solve_bytes": before, "rss_after_import_bytes": imported,
                          "n_owned": owned, **newton}))


if __name__ == "__main__":
    if sys.argv[1] == "eval":
        eval_probe(float(sys.argv[2]), int(sys.argv[3]))
    elif sys.argv[1] == "assembly":
        assembly_probe(float(sys.argv[2]), int(sys.argv[3]))
    else:
        solve_probe(sys.argv[2:])
