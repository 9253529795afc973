"""Tests that need ranks: each runs under mpirun -n 2 or -n 3 as its own item (the parallel
marker of conftest.py; a failing rank aborts the others, a timeout guards hangs)."""
import os
import sys

import numpy as np
import pytest

from conftest import ROOT, run_cmd
from petsheet.discretize.dmesh import ownership_ranges
from petsheet.model.sheet import build_lattice


RANKS = [pytest.param(n, marks=pytest.mark.parallel(nprocs=n), id=f"np{n}") for n in (2, 3)]


@pytest.mark.parametrize("check", ["evaluation", "hessian", "target", "balance", "solve"])
@pytest.mark.parametrize("nprocs", RANKS)
def test_rank_equivalence(nprocs, check, tmp_path):
    # Each check of tests/mpi/check_ranks.py is its own item, run under mpirun -n nprocs
    # (the parallel marker): energies, gradients and Hessians equal to one rank's, the
    # ownership balance, and a parallel solve written in parallel against a serial one.
    from mpi4py import MPI

    sys.path.insert(0, os.path.join(ROOT, "tests", "mpi"))
    import check_ranks

    comm = MPI.COMM_WORLD
    assert comm.size == nprocs
    if check == "solve":  # one directory for every rank: rank 0's
        check_ranks.check_solve(comm, comm.bcast(str(tmp_path), root=0))
    else:
        getattr(check_ranks, f"check_{check}")(comm)


@pytest.mark.parametrize("nprocs", [2, 3, 4])
def test_balance_of_ownership(nprocs):
    n = build_lattice(100.0).n_vertices
    counts = np.diff(ownership_ranges(n, nprocs))
    assert counts.sum() == n
    assert counts.max() - counts.min() <= 1  # block rows, exact to one vertex


def test_failure_on_one_rank_ends_all(tmp_path):
    # An exception on one rank only must end every rank quickly with a non-zero status.
    script = tmp_path / "fail.py"
    script.write_text(
        "import sys\nsys.argv = ['petsheet', '-o', sys.argv[1]]\n"
        "from mpi4py import MPI\n"
        "import petsheet.solve.problem as p\n"
        "orig = p.Problem.evaluate\n"
        "def bad(self, q, g):\n"
        "    if MPI.COMM_WORLD.rank == 1 and self.n_evals == 5:\n"
        "        raise RuntimeError('injected failure on rank 1')\n"
        "    return orig(self, q, g)\n"
        "p.Problem.evaluate = bad\n"
        "from petsheet.cli import main\nsys.exit(main())\n")
    r = run_cmd([sys.executable, str(script), str(tmp_path / "o.h5")], np_=2, timeout=120)
    assert r.returncode != 0
    assert "injected failure on rank 1" in r.stderr
