"""Checks of the distributed set-up, the slab restart and the parallel analysis (need ranks).

Each compares a parallel result against an independent one-rank construction:
the sheet every rank builds whole (:func:`petsheet.model.sheet.build_lattice`), the
whole-file serial reads, the analysis on COMM_SELF.  Any failure aborts every rank.
"""
import numpy as np

from check_ranks import SCENES


def _serial_reference(s, sheet, qfull, backend):
    from petsc4py import PETSc

    from petsheet.discretize.dmesh import DistributedSheet
    from petsheet.solve.problem import Problem

    ds1 = DistributedSheet(sheet, PETSc.COMM_SELF)
    P1 = Problem(s, ds1, backend=backend)
    q1 = ds1.from_global_array(qfull)
    g1 = q1.duplicate()
    return P1.evaluate(q1, g1), g1.getArray().reshape(-1, 3).copy()


def check_generation(comm, how="lattice"):
    """Energy and gradient of a rank-generated (or root-scattered) sheet against the whole one."""
    from petsc4py import PETSc

    from petsheet.discretize.chart import Chart
    from petsheet.discretize.dmesh import DistributedSheet
    from petsheet.model.scene import parse_scene
    from petsheet.model.sheet import build_lattice
    from petsheet.solve.problem import Problem

    for name, text in SCENES.items():
        for backend in ("numpy", "c"):
            s = parse_scene(text)
            sheet = build_lattice(s.W)
            rng = np.random.default_rng(11)
            qfull = Chart(s.R).project_plane(sheet.X) + rng.normal(scale=0.1, size=(sheet.n_vertices, 3))
            if s.confinement == "stamp":
                qfull[:, 2] = np.clip(qfull[:, 2], -s.delta, s.delta)
            if how == "lattice":
                ds = DistributedSheet.from_lattice(s.W, s.a, PETSc.COMM_WORLD)
            else:
                ds = DistributedSheet.from_root(sheet if comm.rank == 0 else None, PETSc.COMM_WORLD)
            assert np.array_equal(ds.X_owned, sheet.X[ds.lo:ds.hi])  # the global order is today's
            assert ds.n_owned > 0 and (len(ds.ghosts) > 0 or comm.size == 1)
            P = Problem(s, ds, backend=backend)
            q = ds.from_global_array(qfull)
            g = q.duplicate()
            E = P.evaluate(q, g)
            gfull = ds.gather(g)
            if comm.rank == 0:
                E1, g1 = _serial_reference(s, sheet, qfull, backend)
                err = np.linalg.norm(gfull - g1) / np.linalg.norm(g1)
                assert abs(E - E1) <= 1e-12 * abs(E1), (name, backend, E, E1)
                assert err <= 1e-12, (name, backend, err)
                print(f"ok generation ({how}) {name}/{backend} on {comm.size} ranks: "
                      f"dE/E = {abs(E - E1) / abs(E1):.1e}, |dg|/|g| = {err:.1e}", flush=True)
