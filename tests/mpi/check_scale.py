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
            if how in ("lattice", "curve"):
                ds = DistributedSheet.from_lattice(s.W, s.a, PETSc.COMM_WORLD,
                                                   partition="rows" if how == "lattice" else "curve")
            else:
                ds = DistributedSheet.from_root(sheet if comm.rank == 0 else None, PETSc.COMM_WORLD)
            assert np.array_equal(ds.X_owned, sheet.X[ds.file_ids])  # the global order is today's
            assert np.array_equal(ds.to_file_block(ds.X_owned), sheet.X[ds.lo:ds.hi])  # the file's slab
            assert ds.n_owned > 0 and (len(ds.ghosts) > 0 or comm.size == 1)
            assert comm.allreduce(ds.n_owned) == sheet.n_vertices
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


def _solved_file(comm, tmpdir, text, name):
    """A short solve of ``text`` written by all ranks of ``comm`` (10 iterations)."""
    from petsc4py import PETSc

    from petsheet.app import solve_scene
    from petsheet.model.scene import parse_scene

    path = f"{tmpdir}/{name}"
    s = parse_scene(text + "[solver]\nmax_it = 10\n", [])
    solve_scene(s, comm=PETSc.COMM_WORLD, output=path)
    comm.Barrier()
    return s, path


def check_restart(comm, tmpdir):
    """Each rank's restart slab equals the file's rows; a mismatch on one rank fails all ranks."""
    import h5py

    from petsheet.discretize.dmesh import DistributedSheet
    from petsheet.errors import PetsheetError
    from petsheet.io.reader import read_state
    from petsc4py import PETSc

    s, path = _solved_file(comm, tmpdir, SCENES["winkler"], "r.h5")
    ds = DistributedSheet.from_lattice(s.W, s.a, PETSc.COMM_WORLD)
    q = read_state(path, ds.X_owned, s.R, s.a, lo=ds.lo, n=ds.n_global, comm=comm)
    with h5py.File(path, "r") as f:  # the independent whole read
        assert np.array_equal(q, f["state/q"][...][ds.lo:ds.hi])
    X = ds.X_owned.copy()
    if comm.rank == comm.size - 1:
        X[-1] += 0.5  # only the last rank's slab differs
    try:
        read_state(path, X, s.R, s.a, lo=ds.lo, n=ds.n_global, comm=comm)
    except PetsheetError as exc:
        assert "reference sheet differs" in str(exc)
    else:
        raise AssertionError("a differing slab on one rank was accepted")
    if comm.rank == 0:
        print(f"ok restart slabs on {comm.size} ranks", flush=True)


def check_analysis(comm, tmpdir):
    """The analysis on P ranks, each reading its slab, equals the one-rank analysis of the file."""
    import math

    from mpi4py import MPI

    from petsheet.post.analysis import analyze, load

    for name in ("winkler", "flat", "stamp"):
        text = SCENES[name].replace("W = 9", "W = 14")
        _, path = _solved_file(comm, tmpdir, text, f"a_{name}.h5")
        par = analyze(load(path, comm))
        if comm.rank == 0:
            ser = analyze(load(path))

            def same(a, b, where):
                if isinstance(a, dict):
                    assert set(a) == set(b), where
                    for k in a:
                        same(a[k], b[k], f"{where}/{k}")
                elif isinstance(a, (list, tuple)):
                    assert len(a) == len(b), where
                    for i, (x, y) in enumerate(zip(a, b)):
                        same(x, y, f"{where}[{i}]")
                elif isinstance(a, float):
                    # Round-off of sums taken in another order: 1e-10 relative, or 1e-11 absolute
                    # (lengths in units of a: noise-level amplitudes of ~1e-8 a after detrending).
                    assert a == b or (math.isnan(a) and math.isnan(b)) or abs(a - b) <= 1e-10 * abs(b) \
                        or abs(a - b) <= 1e-11, (where, a, b)
                else:
                    assert a == b, (where, a, b)

            same(par.to_dict(), ser.to_dict(), name)
            print(f"ok analysis {name} on {comm.size} ranks", flush=True)
        comm.Barrier()


def check_curve_files(comm, tmpdir):
    """A curve-partitioned solve writes the file a one-rank row-band solve writes; it restarts from it."""
    import h5py
    from petsc4py import PETSc

    from petsheet.app import solve_scene
    from petsheet.discretize.dmesh import DistributedSheet
    from petsheet.io.reader import read_state
    from petsheet.model.scene import parse_scene

    text = SCENES["winkler"] + "[solver]\nmax_it = 5\n"
    opts = PETSc.Options()
    opts.setValue("petsheet_partition", "curve")
    try:
        s = parse_scene(text)
        solve_scene(s, comm=PETSc.COMM_WORLD, output=f"{tmpdir}/curve.h5")
        comm.Barrier()
        # The restart's path (app.solve_scene): the file block read, then routed to the owners.
        ds = DistributedSheet.from_lattice(s.W, s.a, PETSc.COMM_WORLD)
        q = ds.from_file_block(read_state(f"{tmpdir}/curve.h5", ds.to_file_block(ds.X_owned), s.R, s.a,
                                          lo=ds.lo, n=ds.n_global, comm=comm))
        assert not ds.contiguous or comm.size == 1
        v = ds.create_global()
        v.getArray()[:] = q.ravel()
        q_all = ds.gather(v)
    finally:
        opts.delValue("petsheet_partition")
    comm.Barrier()
    if comm.rank == 0:
        solve_scene(parse_scene(text), comm=PETSc.COMM_SELF, output=f"{tmpdir}/rows.h5")
        with h5py.File(f"{tmpdir}/curve.h5") as a, h5py.File(f"{tmpdir}/rows.h5") as b:
            for name in ("sheet/reference_positions", "sheet/triangles"):
                assert np.array_equal(a[name][...], b[name][...]), name
            for name in ("state/q", "state/positions", "vertex/strain", "vertex/bend", "vertex/gradient"):
                x, y = a[name][...], b[name][...]
                assert np.abs(x - y).max() <= 1e-10 * max(np.abs(y).max(), 1e-300), name
            assert a.attrs["iterations"] == b.attrs["iterations"] == 5
            assert abs(a["energy"].attrs["total"] - b["energy"].attrs["total"]) <= 1e-12 * abs(b["energy"].attrs["total"])
            assert np.array_equal(q_all, a["state/q"][...])  # the restart reads the state back exactly
        print(f"ok curve partition files on {comm.size} ranks", flush=True)
    comm.Barrier()
