"""Stability: the lowest Hessian eigenpairs (SLEPc) against a dense eigensolver, the rigid
modes, bounds, minimum against saddle, ranks, and the command line."""
import os

import h5py
import numpy as np
import pytest
from petsc4py import PETSc

from conftest import run_cli, scene_from, solve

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
    from petsheet.solve.eigen import analyse, free_coordinates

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
    from petsheet.solve.eigen import analyse

    text = ("[sheet]\nW = 18\nperturbation = {p}\n[physics]\nW_over_R = 0.1\nchi_inv = 10\nepsilon = 1.5e-4\n"
            "[solver]\ngatol = 1e-9\nmax_it = 30000\n")
    res, P, q, _ = solve(text.format(p=0.0))
    st = analyse(P, q, k=2)
    assert st.verdict == "saddle" and st.lowest < -100 * st.tolerance
    assert st.m[~st.rigid][0] > 6  # a wrinkling mode, not a rigid or lattice one
    res, P, q, _ = solve(text.format(p=0.01))
    assert analyse(P, q, k=2).verdict == "minimum"


@pytest.mark.parametrize("nprocs", [pytest.param(2, marks=pytest.mark.parallel(nprocs=2)),
                                    pytest.param(3, marks=pytest.mark.parallel(nprocs=3))])
def test_the_same_eigenvalues_on_several_ranks(nprocs):
    from petsheet.discretize.dmesh import DistributedSheet
    from petsheet.model.scene import parse_scene
    from petsheet.model.sheet import build_lattice
    from petsheet.solve.eigen import analyse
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


# ---------------------------------------------------------------- rigid modes
def rotation_tangents(P, q, theta=1e-5):
    """The three rotations about the sphere's centre, by finite rotation of the positions and
    central differences in the chart (no Hessian code): (n, 3) arrays, and the energy change."""
    from scipy.spatial.transform import Rotation

    ch, R = P.chart, P.scene.R
    qa = q.getArray(readonly=True).reshape(-1, 3)
    y = ch.to_cartesian(qa) + np.array([0.0, 0.0, R])  # from the centre
    g = q.duplicate()
    e0 = P.evaluate(q, g)
    out, de = [], []
    for axis in np.eye(3):
        qs = []
        for t in (theta, -theta):
            yr = Rotation.from_rotvec(t * axis).apply(y)
            qs.append(ch.from_cartesian(yr - np.array([0.0, 0.0, R])))
        out.append((qs[0] - qs[1]) / (2 * theta))
        qr = q.duplicate()
        qr.getArray()[:] = qs[0].ravel()
        de.append(P.evaluate(qr, g) - e0)
    return out, np.array(de), e0


@pytest.mark.parametrize("text", [WINKLER, STAMP], ids=["winkler", "stamp"])
def test_the_rigid_modes_are_the_rotations_about_the_centre(text):
    from petsheet.solve.eigen import analyse, free_coordinates

    res, P, q, _ = solve(text)
    st = analyse(P, q, k=2)
    tangents, de, e0 = rotation_tangents(P, q)
    # The energy is invariant under a finite rotation (rounding only) ...
    assert np.all(np.abs(de) < 1e-12 * abs(e0))
    # ... and the three reported rigid modes span its tangents, restricted to the free coordinates.
    free = np.zeros(q.getSize(), dtype=bool)
    free[free_coordinates(P, q)] = True
    B = np.array([md.ravel() for md, rg in zip(st.modes, st.rigid) if rg]).T
    assert B.shape[1] == 3 and np.allclose(B.T @ B, np.eye(3), atol=1e-10)
    for t in tangents:
        t = t.ravel() * free
        assert np.linalg.norm(t - B @ (B.T @ t)) < 1e-6 * np.linalg.norm(t)
    # No non-rigid mode lies in that span (they are orthogonal to it).
    M = np.array([md.ravel() for md, rg in zip(st.modes, st.rigid) if not rg]).T
    assert np.abs(B.T @ M).max() < 1e-8


# ---------------------------------------------------------------- saddle flagged, escaped
SADDLE = ("[sheet]\nW = 18\nperturbation = 0\n[physics]\nW_over_R = 0.1\nchi_inv = 10\nepsilon = 1.5e-4\n"
          "[solver]\ngatol = 1e-9\nmax_it = 30000\n")


def asymmetry_of(path):
    """How far the state of a result file breaks the lattice's symmetry (0 for the bare state)."""
    from mpi4py import MPI

    from petsheet.azimuth import asymmetry

    with h5py.File(path) as f:
        return asymmetry(f["sheet/reference_positions"][...], f["state/q"][:, 2], MPI.COMM_SELF)


def test_a_saddle_is_flagged_and_escapes_to_a_lower_minimum(tmp_path):
    # epsilon/chi = 1.5e-3, past this sheet's threshold (1.63e-3): the bare state, which the
    # solver keeps from the flat sheet, is a saddle; --escape leaves it for a wrinkled minimum.
    scene = tmp_path / "s.toml"
    scene.write_text(SADDLE)
    s, e = str(tmp_path / "s.h5"), str(tmp_path / "e.h5")
    r = run_cli("run", str(scene), "-o", s, "--check-stability")
    assert r.returncode == 0, r.stderr[-2000:]
    assert "verdict: saddle" in r.stderr
    with h5py.File(s) as f:
        assert f["stability"].attrs["verdict"] == "saddle" and f["stability"].attrs["lowest"] < 0
        e_saddle = f["energy"].attrs["total"]
    assert asymmetry_of(s) < 1e-6  # the bare state, not a wrinkled one
    r = run_cli("analyze", s)
    assert r.returncode == 0 and "stability: saddle" in r.stdout
    r = run_cli("run", str(scene), "--restart", s, "--escape", "-o", e, np_=2)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "escape: the mode from /stability" in r.stderr
    with h5py.File(e) as f:
        assert f.attrs["status"] == "converged"
        assert f["stability"].attrs["verdict"] == "minimum" and f["stability"].attrs["lowest"] > 0
        e_min = f["energy"].attrs["total"]
    assert e_min < e_saddle - 1e-4 * abs(e_saddle)  # well below the saddle, far above rounding
    assert asymmetry_of(e) > 1e-2  # wrinkled
    r = run_cli("run", str(scene), "--escape", "-o", str(tmp_path / "x.h5"))
    assert r.returncode == 2 and "--restart" in r.stderr and "Traceback" not in r.stderr


def test_escape_from_a_minimum_solves_from_it_as_it_is(tmp_path):
    out = tmp_path / "w.h5"
    scene = tmp_path / "w.toml"
    scene.write_text(WINKLER)
    assert run_cli("run", str(scene), "-o", str(out)).returncode == 0
    r = run_cli("run", str(scene), "--restart", str(out), "--escape", "-o", str(tmp_path / "w2.h5"))
    assert r.returncode == 0 and "the state is a minimum" in r.stderr
    with h5py.File(out) as f0, h5py.File(tmp_path / "w2.h5") as f1:
        assert f1["stability"].attrs["verdict"] == "minimum"
        assert abs(f1["energy"].attrs["total"] - f0["energy"].attrs["total"]) < 1e-10 * f0["energy"].attrs["total"]


# ---------------------------------------------------------------- the wrinkling threshold
THRESHOLD = SADDLE.replace("W = 18", "W = 12")


def dense_lowest(epsilon):
    """The lowest eigenvalue of the bare state's Hessian off the rotations, and its mode's m: a fresh
    solve from the flat sheet, the rotations by finite differences (lifted to the top of the
    spectrum), LAPACK's dense eigensolver."""
    from scipy.linalg import eigh

    from petsheet.energy.hessian import Hessian

    text = THRESHOLD.replace("epsilon = 1.5e-4", f"epsilon = {epsilon!r}")
    res, P, q, _ = solve(text)
    assert res.status == "converged"
    T, _ = np.linalg.qr(np.array([t.ravel() for t in rotation_tangents(P, q)[0]]).T)
    D = Hessian(P).assemble(q).convert("dense").getDenseArray()
    D = 0.5 * (D + D.T)
    D += 10 * np.abs(D).sum(axis=1).max() * (T @ T.T)
    w, V = eigh(D, subset_by_index=[0, 0])
    dh = V[:, 0].reshape(-1, 3)[:, 2]
    X = P.ds.X_owned
    off = np.hypot(X[:, 0], X[:, 1]) > 1e-9
    th = np.arctan2(X[off, 1], X[off, 0])
    m = int(np.argmax([abs(np.exp(-1j * m * th) @ dh[off]) for m in range(200)]))
    return w[0], m


def test_the_threshold_against_a_dense_root_finder(tmp_path):
    from scipy.optimize import brentq

    from petsc4py import PETSc

    from petsheet.study import threshold

    scene = tmp_path / "t.toml"
    scene.write_text(THRESHOLD)
    out = tmp_path / "thr"
    res = threshold(str(scene), "epsilon", [1e-4, 5e-5], str(out), comm=PETSc.COMM_SELF, k=4)
    found, m = res.value, res.m
    # The reference: Brent's method on LAPACK's lowest eigenvalue, each a fresh solve.
    seen = {}

    def f(e):
        seen[e] = dense_lowest(e)
        return seen[e][0]

    ref = brentq(f, 5e-5, 1e-4, xtol=1e-12, rtol=1e-4)
    assert abs(found / ref - 1) < 2e-3  # the finder stops at a relative bracket of 1e-3
    nearest = min(seen, key=lambda e: abs(e - ref))
    assert m == seen[nearest][1] and m > 6
    rows = (out / "threshold.csv").read_text().splitlines()
    assert len(rows) == len(res.points) + 1 and rows[0].startswith("index,value")
    assert res.bracket[0] > found > res.bracket[1]


def test_the_threshold_command_line_refuses_bad_input(tmp_path):
    scene = tmp_path / "t.toml"
    scene.write_text(THRESHOLD)
    for args, why in (([str(scene)], "--param"),
                      ([str(scene), "--param", "nonsense"], "unknown parameter"),
                      ([str(scene), "--param", "epsilon", "--values", "-1"], "positive"),
                      ([], "needs a scene")):
        r = run_cli("threshold", *args, "-o", str(tmp_path / "thr"), np_=2)
        assert r.returncode == 2 and why in r.stderr and "Traceback" not in r.stderr, r.stderr[-1500:]
    # The old spelling still works, and says it is deprecated.
    r = run_cli("stability", "--threshold", str(scene), "--param", "nonsense", "-o", str(tmp_path / "thr"))
    assert r.returncode == 2 and "deprecated" in r.stderr and "unknown parameter" in r.stderr, r.stderr[-1500:]


def test_a_threshold_rerun_keeps_its_finished_points_and_refuses_a_changed_scene(tmp_path):
    """Rerun over its finished points, the search solves nothing: each point is logged as done, every
    file stays byte for byte as it was, and the outcome is the same; a changed scene is refused."""
    import logging

    from petsheet.errors import PetsheetError
    from petsheet.study import PointState, threshold

    scene = tmp_path / "t.toml"
    scene.write_text(THRESHOLD)
    out = tmp_path / "thr"
    first = threshold(str(scene), "epsilon", [1e-4, 5e-5], str(out), comm=PETSc.COMM_SELF, k=4, rtol=0.05)
    assert all(o.state is PointState.NEW for o in first.outcomes) and len(first.outcomes) >= 3
    files = sorted(p for p in out.iterdir() if p.suffix == ".h5")
    assert len(files) == len(first.outcomes)
    before = {p.name: p.read_bytes() for p in files}
    stamps = {p.name: p.stat().st_mtime_ns for p in files}
    logger, seen = logging.getLogger("petsheet"), []
    handler = logging.Handler(logging.INFO)
    handler.emit = lambda record: seen.append(record.getMessage())
    level = logger.level
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    try:
        again = threshold(str(scene), "epsilon", [1e-4, 5e-5], str(out), comm=PETSc.COMM_SELF, k=4, rtol=0.05)
    finally:
        logger.removeHandler(handler)
        logger.setLevel(level)
    assert [o.state for o in again.outcomes] == [PointState.DONE] * len(first.outcomes)
    assert sum("done already, kept" in m for m in seen) == len(first.outcomes)
    assert {p.name: p.read_bytes() for p in files} == before
    assert {p.name: p.stat().st_mtime_ns for p in files} == stamps
    assert (again.value, again.bracket, again.m) == (first.value, first.bracket, first.m)
    assert again.points == first.points
    # Another scene over the same directory: refused, nothing solved or written.
    with pytest.raises(PetsheetError, match="solved for another scene"):
        threshold(str(scene), "epsilon", [1e-4, 5e-5], str(out), overrides=["physics.chi_inv=12"],
                  comm=PETSc.COMM_SELF, k=4, rtol=0.05)
    assert {p.name: p.read_bytes() for p in files} == before


# ---------------------------------------------------------------- a stored state, read back distributed
@pytest.mark.parametrize("nprocs", [pytest.param(n, marks=pytest.mark.parallel(nprocs=n), id=f"np{n}")
                                    for n in (2, 3)])
def test_a_stored_state_is_read_back_distributed(nprocs, tmp_path, monkeypatch):
    """``petsheet stability OUT.h5`` builds no whole sheet: each rank holds its owned rows and their
    ghosts only (the run's distributed set-up), and reads back exactly the state that was solved."""
    from mpi4py import MPI

    import petsheet.discretize.dmesh as dmesh
    import petsheet.model.sheet as msheet
    from petsheet.app import solve_scene
    from petsheet.model.sheet import count_lattice_vertices
    from petsheet.post.commands import check, load_state

    comm = MPI.COMM_WORLD
    assert comm.size == nprocs
    path = os.path.join(comm.bcast(str(tmp_path), root=0), "w.h5")
    scene = scene_from(WINKLER.replace("W = 6", "W = 12"))
    _, _, P0, q0 = solve_scene(scene, comm=PETSc.COMM_WORLD, output=path)
    solved = q0.getArray(readonly=True).copy()

    def whole(*args, **kwargs):
        raise AssertionError("the whole sheet was built")

    monkeypatch.setattr(msheet, "build_lattice", whole)
    monkeypatch.setattr(dmesh, "build_sheet", whole)
    _, P, q = load_state(path, PETSc.COMM_WORLD)
    ds, N = P.ds, count_lattice_vertices(12.0, 1.0)
    assert ds.n_global == N and comm.allreduce(ds.n_owned) == N
    assert len(ds.X_owned) == ds.n_owned == ds.hi - ds.lo
    # Owned plus at most two lattice rows of ghosts on either side (a row: <= 2W/a + 1 vertices).
    assert ds.n_owned < ds.n_local <= ds.n_owned + 2 * 2 * (2 * 12 + 1) < N
    assert len(P._x) == ds.n_local
    assert np.array_equal(q.getArray(readonly=True), solved)  # the same partition: bit for bit
    st = check(P, q, None, k=3)
    assert st.verdict == "minimum"
