"""Stability: the lowest Hessian eigenpairs (SLEPc) against a dense eigensolver, the rigid
modes, bounds, minimum against saddle, ranks, and the command line."""
import os

import h5py
import numpy as np
import pytest
from petsc4py import PETSc

from conftest import run_cli, solve

os.environ.setdefault("SLEPC_DIR", "/usr/lib/slepcdir/slepc3.18/x86_64-linux-gnu-real")

WINKLER = ("[sheet]\nW = 6\nperturbation = 0.05\n[physics]\nR = 30\nkappa = 0.05\nK = 0.02\n"
           "[solver]\ngatol = 1e-10\n")
STAMP = ('terms = ["strain", "bend"]\nconfinement = "stamp"\n[sheet]\nW = 7\nperturbation = 0.02\n'
         "[physics]\nR = 30\nkappa = 0.05\ndelta = 0.05\n[solver]\ngatol = 1e-10\n")


def dense(P, q, free=None):
    from petsheet.energy.hessian import Hessian

    D = Hessian(P).assemble(q).convert("dense").getDenseArray()
    if free is not None:
        D = D[np.ix_(free, free)]
    return np.linalg.eigvalsh(0.5 * (D + D.T)), np.abs(D).sum(axis=1).max()


@pytest.mark.parametrize("text", [WINKLER, STAMP], ids=["winkler", "stamp"])
def test_eigenvalues_against_a_dense_eigensolver(text):
    from petsheet.post.stability import analyse, free_coordinates

    res, P, q, _ = solve(text)
    assert res.status == "converged"
    st = analyse(P, q, k=5)
    free = free_coordinates(P, q)
    w, norm = dense(P, q, free if P.bounded else None)
    n_rigid = int(st.rigid.sum())
    # The rigid rotations are exact null modes: as many eigenvalues at rounding level.
    assert n_rigid == 3
    assert np.all(np.abs(st.eigenvalues[st.rigid]) < 1e-9 * norm)
    assert np.sum(np.abs(w) < 1e-9 * norm) == n_rigid
    # The non-rigid ones are the dense spectrum's next five.
    assert np.allclose(st.eigenvalues[~st.rigid], w[n_rigid:n_rigid + 5], rtol=1e-8, atol=1e-12 * norm)
    assert st.verdict == "minimum"
    if P.bounded:
        assert st.n_held > 0 and st.n_free == len(free)


def test_axisymmetric_state_past_the_threshold_is_a_saddle_and_the_wrinkled_one_a_minimum():
    # epsilon/chi = 1.5e-3 < 2^-8 (lambda = 7a): the axisymmetric state (no perturbation: the solver keeps
    # the lattice's symmetry) is unstable to wrinkling; the wrinkled state from noise is not.
    from petsheet.post.stability import analyse

    text = ("[sheet]\nW = 18\nperturbation = {p}\n[physics]\nW_over_R = 0.1\nchi_inv = 10\nepsilon = 1.5e-4\n"
            "[solver]\ngatol = 1e-9\nmax_it = 30000\n")
    res, P, q, _ = solve(text.format(p=0.0))
    st = analyse(P, q, k=2)
    assert st.verdict == "saddle" and st.lowest < -100 * st.tolerance
    assert st.m[~st.rigid][0] > 6  # a wrinkling mode, not a rigid or lattice one
    res, P, q, _ = solve(text.format(p=0.01))
    assert analyse(P, q, k=2).verdict == "minimum"


@pytest.mark.parallel(nprocs=2)
def test_the_same_eigenvalues_on_two_ranks():
    from petsheet.discretize.dmesh import DistributedSheet
    from petsheet.model.scene import parse_scene
    from petsheet.model.sheet import build_lattice
    from petsheet.post.stability import analyse
    from petsheet.solve.problem import Problem

    res, P1, q1, _ = solve(WINKLER)  # one process, then the same state on every rank
    ref = analyse(P1, q1, k=4).eigenvalues
    full = q1.getArray(readonly=True).reshape(-1, 3)
    s = parse_scene(WINKLER)
    ds = DistributedSheet(build_lattice(s.W), PETSc.COMM_WORLD)
    P = Problem(s, ds)
    st = analyse(P, ds.from_global_array(full), k=4)
    # The lattice's symmetry makes pairs degenerate, and a Krylov method may return a
    # degenerate eigenvalue once (it sees one vector of each eigenspace): compare the
    # distinct values.
    distinct = lambda v: np.unique(np.round(v / ref[3], 8))[:3]  # noqa: E731
    assert np.allclose(distinct(st.eigenvalues[~st.rigid]), distinct(ref[3:]), rtol=1e-7)


def test_the_command_line_writes_stability(tmp_path):
    out = tmp_path / "w.h5"
    scene = tmp_path / "w.toml"
    scene.write_text(WINKLER)
    assert run_cli("run", str(scene), "-o", str(out)).returncode == 0
    r = run_cli("stability", str(out), "-k", "3", "--plots", str(tmp_path / "figs"), np_=2)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "verdict: minimum" in r.stderr
    with h5py.File(out) as f:
        g = f["stability"]
        assert g["eigenvalues"].shape == (6,) and g["modes"].shape == (6, f.attrs["n_vertices"], 3)
        assert list(g["rigid"][...]) == [1, 1, 1, 0, 0, 0] and g.attrs["verdict"] == "minimum"
    assert (tmp_path / "figs" / "stability_mode1.png").exists()
    r = run_cli("stability", str(tmp_path / "nothing.h5"))
    assert r.returncode == 2 and "Traceback" not in r.stderr
