"""Set-up cost of the distributed sheet, per rank: ``mpirun -n P python benchmarks/scale_setup.py W [--whole]``.

Times the set-up as ``petsheet run`` does it (the sheet distributed, the Problem
built), on every rank: wall time and process CPU time (on an oversubscribed machine
the wall time cannot fall below cores/P of the work, the CPU time can), the resident
memory before any data and the peak.  ``local_cpu_s`` is the CPU time of the part
before the first collective (generation and local tables): Open MPI's waits spin, so
CPU time taken across a collective also counts the waiting.  ``--whole`` builds the whole lattice on every
rank first (the old set-up) for comparison.  Prints one JSON line on rank 0.
"""
import json
import resource
import sys
import time


def _rss():
    with open("/proc/self/status") as fh:
        return next(int(ln.split()[1]) * 1024 for ln in fh if ln.startswith("VmRSS:"))


def main(W, whole):
    from mpi4py import MPI
    from petsc4py import PETSc

    from petsheet.discretize.dmesh import DistributedSheet
    from petsheet.model.scene import parse_scene
    from petsheet.model.sheet import build_lattice
    from petsheet.solve.problem import Problem

    comm = MPI.COMM_WORLD
    mark = {}
    build_petsc = DistributedSheet._build_petsc

    def noting(self):  # the first collective of the set-up
        mark["local_cpu_s"] = time.process_time() - c0
        mark["local_wall_s"] = time.perf_counter() - w0
        return build_petsc(self)

    DistributedSheet._build_petsc = noting
    s = parse_scene(f"[sheet]\nW = {W}\n[physics]\nW_over_R = 0.1\nepsilon = 2e-6\nchi_inv = 78\n")
    base = _rss()
    comm.Barrier()
    w0, c0 = time.perf_counter(), time.process_time()
    if whole:
        ds = DistributedSheet(build_lattice(s.W, s.a), PETSc.COMM_WORLD)
    else:
        ds = DistributedSheet.from_lattice(s.W, s.a, PETSc.COMM_WORLD)
    P = Problem(s, ds, backend="c")
    q = P.initial_state()
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    comm.Barrier()
    wall_all = time.perf_counter() - w0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    rows = comm.gather({"wall_s": wall, "cpu_s": cpu, **mark, "base_bytes": base, "peak_bytes": peak,
                        "n_owned": ds.n_owned, "n_ghost": len(ds.ghosts)}, root=0)
    del q
    if comm.rank == 0:
        print(json.dumps({"W": W, "n_vertices": ds.n_global, "nprocs": comm.size, "whole": whole,
                          "setup_wall_s": wall_all, "max_cpu_s": max(r["cpu_s"] for r in rows),
                          "max_local_cpu_s": max(r.get("local_cpu_s", 0) for r in rows),
                          "max_peak_above_base_bytes": max(r["peak_bytes"] - r["base_bytes"] for r in rows),
                          "ranks": rows}))


if __name__ == "__main__":
    main(float(sys.argv[1]), "--whole" in sys.argv)
