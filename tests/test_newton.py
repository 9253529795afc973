"""Newton-Krylov through TAO with the exact Hessian: the Newton types, the 'newton' and
'hybrid' solver types, bounds (stamps), and the options they set."""
import numpy as np
import pytest
from petsc4py import PETSc

from conftest import scene_from, solve

WINKLER = """
[sheet]
W = 9
perturbation = 0.05
seed = 2
[physics]
R = 40
kappa = 0.3
K = 0.2
[solver]
gatol = 1e-9
"""

STAMP = """
terms = ["strain", "bend"]
confinement = "stamp"
[sheet]
W = 10.0
perturbation = 0.01
[physics]
R = 60
kappa = 0.01
delta = 0.1
[solver]
gatol = 1e-8
"""


@pytest.fixture(scope="module")
def reference():
    res, P, q, _ = solve(WINKLER)
    assert res.status == "converged"
    return res


@pytest.mark.parametrize("ttype", ["newton", "bntr", "bnls", "bntl", "hybrid"])
def test_newton_types_reach_the_quasi_newton_minimum(ttype, reference):
    text = WINKLER.replace("[solver]", f'[solver]\ntype = "{ttype}"')
    res, P, q, _ = solve(text)
    assert res.status == "converged", res.reason
    assert res.energy == pytest.approx(reference.energy, rel=1e-9)
    assert res.n_hessians > 0 and res.n_krylov > 0
    if ttype != "hybrid":
        assert res.iterations < reference.iterations / 3  # quadratic, not linear convergence


def test_hybrid_switches_at_switch_gatol():
    text = WINKLER.replace("[solver]", '[solver]\ntype = "hybrid"\nswitch_gatol = 1e-5')
    res, P, q, _ = solve(text)
    assert res.status == "converged" and res.n_hessians > 0
    # Below switch_gatol there is no Newton stage.
    res2, _, _, _ = solve(text.replace("gatol = 1e-9", "gatol = 1e-4"))
    assert res2.status == "converged" and res2.n_hessians == 0


@pytest.mark.parametrize("ttype", ["newton", "hybrid"])
def test_newton_with_stamp_bounds(ttype):
    ref, Pr, qr, _ = solve(STAMP)
    res, P, q, _ = solve(STAMP.replace("[solver]", f'[solver]\ntype = "{ttype}"\nswitch_gatol = 1e-6'))
    assert res.status == "converged", res.reason
    h = q.getArray().reshape(-1, 3)[:, 2]
    assert np.all(np.abs(h) <= 0.1 + 1e-15)
    assert np.count_nonzero(np.abs(h) >= 0.1 - 1e-12) > 0  # the bounds are active
    assert res.energy == pytest.approx(ref.energy, rel=1e-6)


def test_newton_options_are_read(tmp_path):
    # The alias's options reach TAO's KSP under the BNK prefix (checked with a view, not
    # assumed), including block Jacobi's sub-solver, which is read only inside the solve.
    from petsheet.discretize.dmesh import DistributedSheet
    from petsheet.solve.minimizer import Minimizer
    from petsheet.solve.problem import Problem
    from petsheet.model.sheet import build_lattice

    s = scene_from(WINKLER.replace("[solver]", '[solver]\ntype = "newton"'))
    ds = DistributedSheet(build_lattice(s.W), PETSc.COMM_SELF)
    P = Problem(s, ds)
    m = Minimizer(P, s.solver)
    ksp = m.tao.getKSP()
    assert m.tao.getType() == "bntr" and ksp.getType() == "stcg" and ksp.getPC().getType() == "bjacobi"
    assert m.tao.getMaximumIterations() >= 1000  # not BNK's 50
    assert not PETSc.Options().hasName("tao_bnk_ksp_type")  # the scene's options are forgotten
    res = m.solve(P.initial_state())
    assert res.status == "converged"
    path = str(tmp_path / "ksp.txt")
    viewer = PETSc.Viewer().createASCII(path, comm=PETSc.COMM_SELF)
    ksp.view(viewer)
    viewer.destroy()
    text = open(path).read()
    assert "type: icc" in text and "type: ilu" not in text, text
    assert not PETSc.Options().hasName("tao_bnk_sub_pc_type")  # forgotten after the solve
    m.destroy()


def test_gauss_newton_matrix_is_positive_semidefinite():
    from petsheet.discretize.dmesh import DistributedSheet
    from petsheet.energy.hessian import Hessian
    from petsheet.solve.problem import Problem
    from petsheet.model.sheet import build_lattice

    s = scene_from(WINKLER.replace("perturbation = 0.05", "perturbation = 0.3"))
    ds = DistributedSheet(build_lattice(s.W), PETSc.COMM_SELF)
    P = Problem(s, ds)
    q = P.initial_state()
    H = Hessian(P)
    A = H.assemble(q).convert("dense", PETSc.Mat()).getDenseArray()
    G = H.assemble(q, H.gauss_newton_matrix(), gauss_newton=True).convert("dense", PETSc.Mat()).getDenseArray()
    assert np.linalg.eigvalsh(A).min() < 0  # the perturbed sheet's Hessian is indefinite
    assert np.linalg.eigvalsh(G).min() > -1e-12 * np.abs(G).max()
    Hn = Hessian(P, compiled=False)
    Gn = Hn.assemble(q, Hn.gauss_newton_matrix(), gauss_newton=True).convert("dense", PETSc.Mat()).getDenseArray()
    assert np.abs(G - Gn).max() <= 1e-13 * np.abs(G).max()
