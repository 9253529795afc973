"""The variant matrix: {numpy, C} x {1, 2, 3 ranks} for the energy, the gradient and a
short solve, each a test item of its own (`parallel` marker; conftest.py).

The reference is the same scene evaluated on one process with the numpy terms:
rank independence and the compiled kernel's equality to the reference are exact
identities, so the tolerance is rounding (1e-12).
"""
import numpy as np
import pytest
from petsc4py import PETSc

SCENES = {
    "winkler": "[sheet]\nW = 9\nperturbation = 0.2\nseed = 4\n[physics]\nR = 40\nkappa = 0.3\nK = 0.2\n",
    "stamp": ('terms = ["strain", "bend"]\nconfinement = "stamp"\n[sheet]\nW = 9\nperturbation = 0.2\n'
              "[physics]\nR = 40\nkappa = 0.3\ndelta = 0.05\n"),
}


def build(text, comm, backend):
    from petsheet.discretize.dmesh import DistributedSheet
    from petsheet.model.scene import parse_scene
    from petsheet.model.sheet import build_lattice
    from petsheet.solve.problem import Problem

    s = parse_scene(text)
    ds = DistributedSheet(build_lattice(s.W), comm)
    return ds, Problem(s, ds, backend=backend)


def reference(text):
    ds, P = build(text, PETSc.COMM_SELF, "numpy")
    q = P.initial_state()
    g = q.duplicate()
    E = P.evaluate(q, g)
    return E, g.getArray().reshape(-1, 3).copy(), P.last_parts


def gathered(ds, v):
    return np.concatenate(ds.mpi.allgather(v.getArray(readonly=True).reshape(-1, 3).copy()))


VARIANTS = [pytest.param(n, b, marks=pytest.mark.parallel(nprocs=n), id=f"{b}-np{n}")
            for n in (1, 2, 3) for b in ("numpy", "c")]


@pytest.mark.parametrize("scene", sorted(SCENES))
@pytest.mark.parametrize("nprocs, backend", VARIANTS)
def test_energy_and_gradient(nprocs, backend, scene):
    E1, g1, parts1 = reference(SCENES[scene])
    ds, P = build(SCENES[scene], PETSc.COMM_WORLD, backend)
    assert ds.mpi.size == nprocs
    q = P.initial_state()
    g = q.duplicate()
    E = P.evaluate(q, g)
    assert E == pytest.approx(E1, rel=1e-12)
    for k, v in parts1.items():
        assert P.last_parts[k] == pytest.approx(v, rel=1e-12, abs=1e-300)
    gall = gathered(ds, g)
    assert np.linalg.norm(gall - g1) <= 1e-12 * np.linalg.norm(g1)


@pytest.mark.parametrize("nprocs, backend", VARIANTS)
def test_short_solve(nprocs, backend):
    # 30 quasi-Newton steps: the same energy on every rank count to the solver's rounding
    # (a different partition sums in a different order, so not bitwise), and below the start.
    from petsheet.model.scene import parse_scene
    from petsheet.solve.minimizer import Minimizer

    text = SCENES["stamp"] + "[solver]\nmax_it = 30\ngatol = 1e-12\n"
    E1, _, _ = reference(text)
    ds, P = build(text, PETSc.COMM_WORLD, backend)
    q = P.initial_state()
    res = Minimizer(P, parse_scene(text).solver).solve(q)
    assert res.iterations == 30 and res.energy < E1
    h = q.getArray(readonly=True).reshape(-1, 3)[:, 2]
    assert np.all(np.abs(h) <= 0.05)
    if nprocs == 1 and backend == "numpy":
        return
    ds0, P0 = build(text, PETSc.COMM_SELF, "numpy")
    q0 = P0.initial_state()
    res0 = Minimizer(P0, parse_scene(text).solver).solve(q0)
    assert res.energy == pytest.approx(res0.energy, rel=1e-6)
