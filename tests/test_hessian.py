"""The exact Hessian: products against finite differences of the gradient (which is
itself tested against the energy in test_energy), entry by entry on a tiny sheet,
symmetry, exact preallocation, and the rotations about the sphere's centre as null
modes at a converged Winkler state."""
import math

import numpy as np
import pytest
from petsc4py import PETSc

from petsheet.discretize.dmesh import DistributedSheet
from petsheet.energy.hessian import Hessian, chart_curvature, chart_jacobian
from petsheet.solve.problem import Problem
from petsheet.model.scene import parse_scene
from conftest import CURVED as SCENE
from conftest import fd_gradient, hessian_fd_error
from petsheet.model.sheet import build_lattice

PENALTY = "delta = 0.1\nK_w = 50.0"


def make(terms=("strain", "bend", "substrate"), conf="none", R=25.0, W=7, backend="numpy", extra=""):
    """A small sheet; ``backend`` picks the energy terms (the Hessian is chosen apart)."""
    s = parse_scene(SCENE.format(terms=list(terms), conf=conf, R=R, W=W, extra=extra))
    ds = DistributedSheet(build_lattice(s.W), PETSc.COMM_SELF)
    return Problem(s, ds, backend=backend)


def dense(M):
    return M.convert("dense", PETSc.Mat()).getDenseArray().copy()


CASES = [(("strain",), "none", ""), (("bend",), "none", ""), (("substrate",), "none", ""),
         (("strain", "bend"), "penalty", PENALTY), (("strain", "bend", "substrate"), "none", "")]


@pytest.mark.parametrize("compiled", [False, True])
@pytest.mark.parametrize("R", [25.0, math.inf])
@pytest.mark.parametrize("terms,conf,extra", CASES)
def test_hessian_vector_product_finite_difference(terms, conf, extra, R, compiled, rng):
    P = make(terms, conf, R, extra=extra)
    q = P.initial_state()
    H = Hessian(P, compiled=compiled)
    M = H.assemble(q)
    err = hessian_fd_error(P, q, rng, M=M)
    assert err < 1e-6, err
    assert M.isSymmetric(1e-14 * M.norm(PETSc.NormType.FROBENIUS))
    info = M.getInfo()
    assert info["nz_used"] == info["nz_allocated"] and info["mallocs"] == 0


def test_penalty_walls_engaged():
    # The wall case above only tests something if vertices sit beyond the walls.
    P = make(("strain", "bend"), "penalty", extra=PENALTY)
    h = P.initial_state().getArray().reshape(-1, 3)[:, 2]
    assert np.count_nonzero(np.abs(h) > 0.1) > 10


@pytest.mark.parametrize("R", [25.0, math.inf])
def test_compiled_matches_reference(R, rng):
    P = make(R=R, backend="c")
    q = P.initial_state()
    q.getArray()[:] += rng.normal(scale=0.1, size=q.getLocalSize())
    A = dense(Hessian(P, compiled=False).assemble(q))
    B = dense(Hessian(P, compiled=True).assemble(q))
    assert np.abs(A - B).max() <= 1e-13 * np.abs(A).max()


@pytest.mark.parametrize("backend", ["numpy", "c"])
def test_hessian_entrywise(backend):
    # Every column of the Hessian of the full energy on a tiny curved sheet.
    P = make(W=3, R=12.0, backend=backend)
    q = P.initial_state()
    A = dense(Hessian(P).assemble(q))
    n = q.getSize()
    F = np.empty((n, n))
    for j in range(n):
        e = q.duplicate()
        e.set(0.0)
        e.getArray()[j] = 1.0
        F[:, j] = fd_gradient(P, q, e, 1e-5).getArray()
    assert np.abs(A - F).max() <= 1e-7 * np.abs(F).max()
    assert np.array_equal(A, A.T) or np.abs(A - A.T).max() <= 1e-15 * np.abs(A).max()


@pytest.mark.parametrize("R", [30.0, 1e4])
def test_chart_second_derivatives(R, rng):
    # J and the curvature term against differences of the chart map itself.
    from petsheet.discretize.chart import Chart

    c = Chart(R, compiled=False)
    q = np.column_stack([rng.uniform(-5, 5, (20, 2)), rng.uniform(-1, 1, 20)])
    g = rng.normal(size=q.shape)
    J, C = chart_jacobian(R, q), chart_curvature(R, q, g)
    eps = 1e-4 * max(1.0, R / 100)
    for j in range(3):
        dq = np.zeros(3)
        dq[j] = eps
        xp, xm = c.to_cartesian(q + dq), c.to_cartesian(q - dq)
        assert np.allclose((xp - xm) / (2 * eps), J[:, :, j], rtol=1e-7, atol=1e-9)
        Jp, Jm = chart_jacobian(R, q + dq), chart_jacobian(R, q - dq)
        fd = np.einsum("ni,nik->nk", g, (Jp - Jm) / (2 * eps))
        assert np.allclose(fd, C[:, :, j], rtol=1e-6, atol=1e-9 / min(1.0, 100 / R))


@pytest.fixture(scope="module")
def converged_winkler():
    from petsheet.app import solve_scene

    s = parse_scene("[sheet]\nW = 9\nperturbation = 0.05\nseed = 2\n[physics]\nR = 40\nkappa = 0.3\n"
                    "K = 0.2\n[solver]\ngatol = 1e-11\n")
    res, _, P, q = solve_scene(s, comm=PETSc.COMM_SELF, write=False)
    assert res.status == "converged"
    return P, q


def test_rotations_about_the_centre_are_null_modes(converged_winkler):
    P, q = converged_winkler
    H = Hessian(P)
    M = H.assemble(q)
    scale = M.norm(PETSc.NormType.FROBENIUS) / math.sqrt(q.getSize())
    Hr = q.duplicate()
    for r in H.rotation_modes(q):
        M.mult(r, Hr)
        assert Hr.norm() <= 1e-8 * scale * r.norm(), Hr.norm() / (scale * r.norm())
    # A translation is not one: the Winkler term holds the sheet at |x| = R.
    for t in H.translation_modes(q):
        M.mult(t, Hr)
        assert Hr.norm() > 1e-4 * scale * t.norm()
    ns = H.set_near_null_space(q)
    vecs = ns.getVecs()
    assert len(vecs) == 6 and M.getNearNullSpace().handle == ns.handle
    G = np.array([[a.dot(b) for b in vecs] for a in vecs])
    assert np.allclose(G, np.eye(6), atol=1e-12)


@pytest.mark.parametrize("nprocs", [pytest.param(n, marks=pytest.mark.parallel(nprocs=n), id=f"np{n}")
                                    for n in (1, 2, 3)])
def test_values_written_in_place_equal_matsetvalues(nprocs):
    # The in-place writer (the owned rows' values straight into the AIJ arrays, ghost
    # rows through PETSc's stash) against PETSc's own MatSetValuesBlockedLocal.
    from petsheet.energy.hessian import _DirectWriter

    s = parse_scene(SCENE.format(terms=["strain", "bend", "substrate"], conf="none", R=25.0, W=7, extra=""))
    ds = DistributedSheet(build_lattice(s.W), PETSc.COMM_WORLD)
    P = Problem(s, ds, backend="c")
    q = P.initial_state()
    H = Hessian(P)
    for gn in (False, True):
        A = H.assemble(q, H.mat, gauss_newton=gn)
        assert isinstance(H._writers[A.handle], _DirectWriter)
        B = H.mat.duplicate(copy=False)
        H._writers[B.handle] = None  # this one through MatSetValues
        H.assemble(q, B, gauss_newton=gn)
        D = A.copy()
        D.axpy(-1.0, B)
        assert D.norm() <= 1e-15 * A.norm()
        assert A.getInfo()["mallocs"] == 0
        B.destroy()
        D.destroy()
