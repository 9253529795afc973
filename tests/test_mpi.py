"""Tests that need ranks: they run scripts under mpirun -n 2 and -n 3 (timeouts guard hangs)."""
import os
import sys

import numpy as np
import pytest

from conftest import ROOT, run_cmd
from petsheet.discretize.dmesh import ownership_ranges
from petsheet.model.sheet import build_lattice


@pytest.mark.parametrize("nprocs", [2, 3])
def test_rank_equivalence(nprocs, tmp_path):
    r = run_cmd([sys.executable, os.path.join(ROOT, "tests", "mpi", "check_ranks.py"), str(tmp_path)],
                np_=nprocs, timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert r.stdout.count("ok evaluation") == 6
    assert r.stdout.count("ok hessian") == 7
    assert "ok balance" in r.stdout and "ok solve" in r.stdout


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
