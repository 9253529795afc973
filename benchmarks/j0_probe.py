"""A preconditioned quasi-Newton, measured (docs/notes/newton.md): BLMVM whose initial Hessian J0
is petsheet's Gauss-Newton matrix (or the Hessian), applied through ``TaoLMVMSetH0`` and
the J0 KSP (``TaoLMVMGetH0KSP``, options prefix ``j0_``), reassembled every N iterations.

    [mpirun -n 2] python benchmarks/j0_probe.py SCENE [key=value ...] [-j0 gn|hess|none]
        [-j0_every N] [-j0_ksp_type preonly -j0_pc_type icc ...] [PETSc options]

Prints one line ``RESULT ...`` on rank 0.  BQNLS refuses a user J0 in PETSc 3.18 (error
62 at set-up), so the type must be blmvm (or lmvm).
"""
import sys
import time

import petsc4py

petsc4py.init(sys.argv[:1] + [a for a in sys.argv[2:] if "=" not in a])
from mpi4py import MPI  # noqa: E402
from petsc4py import PETSc  # noqa: E402

from petsheet.discretize.dmesh import DistributedSheet  # noqa: E402
from petsheet.energy.hessian import Hessian  # noqa: E402
from petsheet.log import setup_logging  # noqa: E402
from petsheet.model.scene import load_scene  # noqa: E402
from petsheet.model.sheet import build_lattice  # noqa: E402
from petsheet.solve.minimizer import Minimizer  # noqa: E402
from petsheet.solve.problem import Problem  # noqa: E402


def main():
    scene = load_scene(sys.argv[1], [a for a in sys.argv[2:] if "=" in a])
    setup_logging(20, rank=MPI.COMM_WORLD.rank)
    opts = PETSc.Options()
    mode = opts.getString("j0", "gn")
    every = opts.getInt("j0_every", 0)
    ds = DistributedSheet(build_lattice(scene.W), PETSc.COMM_WORLD)
    P = Problem(scene, ds)
    m = Minimizer(P, scene.solver)
    tao = m.tao
    q = P.initial_state()
    H, reassembled = None, [0]
    if mode != "none":
        H = Hessian(P)
        J0 = H.gauss_newton_matrix() if mode == "gn" else H.mat
        H.assemble(q, J0, gauss_newton=mode == "gn")
        tao.setLMVMH0(J0)
        ksp = tao.getLMVMH0KSP()
        ksp.setOptionsPrefix("j0_")
        ksp.setFromOptions()
        monitor = m._monitor

        def refresh(t):
            monitor(t)
            it = t.getIterationNumber()
            if every and it > 0 and it % every == 0:
                H.assemble(t.getSolution(), J0, gauss_newton=mode == "gn")
                reassembled[0] += 1

        tao.cancelMonitor()
        tao.setMonitor(refresh)
    t0 = time.perf_counter()
    res = m.solve(q)
    if PETSc.COMM_WORLD.rank == 0:
        print(f"RESULT mode={mode} every={every} reassemblies={reassembled[0]} reason={res.reason} "
              f"it={res.iterations} evals={res.n_evals} E={res.energy:.12e} g={res.gnorm:.3e} "
              f"paper={res.paper_gsum:.3e} wall={time.perf_counter() - t0:.1f}", flush=True)
    if H is not None and opts.hasName("j0_view"):
        tao.getLMVMH0KSP().view()


if __name__ == "__main__":
    main()
