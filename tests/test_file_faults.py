"""Files under attack: a full disk, a vanished directory, damaged results and meshes.

Every write of a result file goes by one route (:mod:`petsheet.io.atomic`); here a
write fails at each of its points -- each dataset, attribute, copy, reservation and
close of ``run``, ``analyze``, ``stability``, ``sweep`` and ``export`` -- and the file
from before the command must be intact after it (byte for byte).  The failures are
injected (an ENOSPC raised where the write would happen) and, where this machine lets
root mount a small tmpfs, real: the disk is filled.  "Refused" is exit status 2, one
line on stderr, no traceback (tests/test_user_faults.py).
"""
import errno
import os
import shutil
import subprocess
import sys

import h5py
import numpy as np
import pytest

from conftest import run_cli, run_cmd
from test_user_faults import WINKLER, digest, refused, scene_file, solved

ENOSPC = os.strerror(errno.ENOSPC)


# ----------------------------------------------------------------------------- injection
class Inject:
    """Count the write points of the temporary files and fail (ENOSPC) at the ``at``-th.

    A write point is a dataset creation, an attribute set, a file close, a copy, a
    space reservation or a mesh write; only files named like a temporary count.  With
    ``hdf5_only`` (several ranks) only HDF5's points count: under MPI-IO every rank
    makes them in the same order, so the ``at``-th is the same step on every rank
    (the copy and the reservation are rank 0's alone).
    """

    def __init__(self, monkeypatch, at=0, hdf5_only=False):
        self.at, self.calls = at, 0
        import meshio

        def point():
            self.calls += 1
            if self.calls == self.at:
                raise OSError(errno.ENOSPC, ENOSPC)

        def tmp(name):
            return ".tmp" in os.path.basename(str(name))

        def wrap(orig, name_of):
            def f(*a, **k):
                if tmp(name_of(*a)):
                    point()
                return orig(*a, **k)
            return f

        file_name = lambda obj, *_: obj.file.filename  # noqa: E731
        monkeypatch.setattr(h5py.Group, "create_dataset", wrap(h5py.Group.create_dataset, file_name))
        monkeypatch.setattr(h5py.Group, "create_group", wrap(h5py.Group.create_group, file_name))
        def attr_file(am, *_):
            try:
                return h5py.h5f.get_name(am._id).decode()
            except Exception:  # a closed object: not a write into a file
                return ""

        monkeypatch.setattr(h5py.AttributeManager, "__setitem__", wrap(h5py.AttributeManager.__setitem__, attr_file))

        orig_close = h5py.File.close

        def close(f):
            name = f.filename if f.id.valid else ""
            orig_close(f)
            if tmp(name):
                point()  # the flush at close failed: the data never reached the disk

        monkeypatch.setattr(h5py.File, "close", close)
        if hdf5_only:
            return
        monkeypatch.setattr(os, "copy_file_range", wrap(os.copy_file_range, lambda fi, fo, n: f".tmp{fo}"))
        monkeypatch.setattr(os, "posix_fallocate", wrap(os.posix_fallocate, lambda fd, *_: f".tmp{fd}"))
        monkeypatch.setattr(meshio, "write", wrap(meshio.write, lambda p, *_: p))


def files(d):
    return {p: digest(os.path.join(d, p)) for p in sorted(os.listdir(d))
            if os.path.isfile(os.path.join(d, p))}


def every_point(monkeypatch, d, command, keep):
    """Run ``command`` with a failure at each write point in turn; the files ``keep`` in ``d``
    stay byte for byte, no temporary is left, and anything new is removed before the next
    point (every pass starts from the same files); returns the number of points (collective)."""
    from mpi4py import MPI

    from petsheet.errors import PetsheetError

    comm = MPI.COMM_WORLD
    start = files(d)
    assert set(keep) <= set(start)
    n = 0
    while True:
        n += 1
        with monkeypatch.context() as m:
            inj = Inject(m, at=n, hdf5_only=comm.size > 1)
            try:
                command()
                failed = None
            except PetsheetError as exc:
                failed = str(exc)
        comm.Barrier()  # rank 0 has cleaned up
        if comm.allreduce(inj.calls, op=MPI.MAX) < n:  # no failure was injected: every point has been tried
            assert failed is None, failed
            return n - 1
        assert failed is not None and ENOSPC in failed and "\n" not in failed, (n, failed)
        now = files(d)
        assert {k: now.get(k) for k in keep} == {k: start[k] for k in keep}, (n, failed)
        assert not [p for p in os.listdir(d) if ".tmp" in p], (n, os.listdir(d))
        comm.Barrier()
        if comm.rank == 0:
            for p in set(now) - set(start):
                os.remove(os.path.join(d, p))
        comm.Barrier()
        assert n < 300


@pytest.fixture
def result(tmp_path):
    """A small converged Winkler result, solved once per test by the command line."""
    return solved(tmp_path)


def test_every_write_point_of_analyze_keeps_the_file(result, monkeypatch):
    from petsheet.post.commands import analyze

    count = every_point(monkeypatch, result.parent, lambda: analyze(str(result)), [result.name])
    assert count >= 10  # datasets and attributes of /analysis, the copy, the reservation, the close
    with h5py.File(result) as f:
        assert "analysis" in f  # the last pass, without a failure, stored it


def test_every_write_point_of_stability_keeps_the_file(result, monkeypatch):
    from petsc4py import PETSc

    from petsheet.post.commands import stability

    count = every_point(monkeypatch, result.parent, lambda: stability(str(result), 2, PETSc.COMM_SELF),
                        [result.name])
    assert count >= 10
    with h5py.File(result) as f:
        assert "stability" in f


def test_every_write_point_of_export_keeps_the_file(result, monkeypatch, tmp_path):
    from petsheet.io.export import export

    mesh = tmp_path / "old.vtu"
    mesh.write_text("an older export")
    count = every_point(monkeypatch, tmp_path, lambda: export(str(result), str(mesh)), [result.name, mesh.name])
    assert count >= 2  # the reservation and meshio's write
    assert mesh.read_text() != "an older export"


def _write_again(result):
    """``write_result`` of a solved state over ``result`` (what run and its checkpoints do)."""
    from petsc4py import PETSc

    from petsheet.app import solve_scene
    from petsheet.io.output import write_result
    from petsheet.model.scene import parse_scene
    from petsheet.solve.observables import observe

    scene = parse_scene(WINKLER, ["solver.max_it=5"])
    res, _, problem, q = solve_scene(scene, comm=PETSc.COMM_WORLD, write=False)
    return lambda: write_result(str(result), scene, problem, q, res, observe(problem, q), {})


def test_every_write_point_of_run_keeps_the_file(result, monkeypatch):
    count = every_point(monkeypatch, result.parent, _write_again(result), [result.name])
    assert count >= 20  # every dataset and attribute of a result
    with h5py.File(result) as f:
        assert f.attrs["iterations"] <= 5  # the last pass replaced it


def _written_on_every_rank(tmp_path):
    """``(comm, directory, target, write)``: rank 0's directory, a result written there (the
    file from before) and the write that replaces it (collective)."""
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    d = comm.bcast(str(tmp_path) if comm.rank == 0 else None)
    target = os.path.join(d, "r.h5")
    write = _write_again(target)
    write()
    return comm, d, target, write


@pytest.mark.parallel(nprocs=2)
def test_every_write_point_of_run_keeps_the_file_on_two_ranks(tmp_path, monkeypatch):
    comm, d, target, write = _written_on_every_rank(tmp_path)
    count = every_point(monkeypatch, d, write, ["r.h5"])
    assert comm.allgather(count) == [count] * comm.size  # every rank stopped at the same point
    assert count >= 20


@pytest.mark.parallel(nprocs=2)
def test_a_write_failure_on_one_rank_stops_every_rank(tmp_path, monkeypatch):
    from petsheet.errors import PetsheetError

    comm, d, target, write = _written_on_every_rank(tmp_path)
    before = digest(target) if comm.rank == 0 else None
    calls = [0]
    orig = h5py.Dataset.__setitem__

    def setitem(dset, *a):  # rank 1's third data write (its own slab, MPI-IO) fails
        if ".tmp" in dset.file.filename and comm.rank == 1:
            calls[0] += 1
            if calls[0] == 3:
                raise OSError(errno.ENOSPC, ENOSPC)
        return orig(dset, *a)

    monkeypatch.setattr(h5py.Dataset, "__setitem__", setitem)
    with pytest.raises(PetsheetError, match=ENOSPC):
        write()
    comm.Barrier()
    if comm.rank == 0:
        assert digest(target) == before
        assert not [p for p in os.listdir(d) if ".tmp" in p]


def test_every_write_point_of_sweep_keeps_its_files(tmp_path, monkeypatch):
    from petsheet.sweep import run_sweep

    scene = scene_file(tmp_path)
    out = tmp_path / "sw"
    run_sweep(str(scene), "epsilon", [1e-4], str(out), plots=False)
    points = sorted(p for p in os.listdir(out) if p.startswith("000_"))

    def resume():
        try:
            run_sweep(str(scene), "epsilon", [1e-4, 2e-4], str(out), plots=False)
        finally:  # each summary is whole: the old one or the new one, never a part
            with h5py.File(out / "summary.h5") as f:
                assert len(f["value"]) in (1, 2)
            assert (out / "summary.csv").read_text().startswith("index,")

    count = every_point(monkeypatch, out, resume, points)
    assert count >= 20  # the new point's file and both summaries
    assert len(h5py.File(out / "summary.h5")["value"]) == 2


# ----------------------------------------------------------------------------- a real full disk
@pytest.fixture
def small_disk(tmp_path):
    """A 4 MiB tmpfs (root only; skipped where it cannot be mounted)."""
    d = tmp_path / "disk"
    d.mkdir()
    if os.geteuid() != 0 or not shutil.which("mount"):
        pytest.skip("mounting a small tmpfs needs root: the injected failures above cover the write points")
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(d)], capture_output=True, text=True)
    if r.returncode:
        pytest.skip(f"cannot mount a tmpfs here ({r.stderr.strip()}): the injected failures cover the write points")
    yield d
    subprocess.run(["umount", "-l", str(d)], capture_output=True)


def fill(d, leave):
    """Fill the filesystem of ``d`` until ``leave`` bytes are free."""
    st = os.statvfs(d)
    free = st.f_bavail * st.f_frsize
    with open(os.path.join(d, "ballast"), "ab") as fh:
        fh.write(b"\0" * max(free - leave, 0))
    st = os.statvfs(d)
    assert st.f_bavail * st.f_frsize <= leave + st.f_frsize


@pytest.mark.parametrize("room", ["none", "copy"])
@pytest.mark.parametrize("command", ["analyze", "stability", "export", "run", "run --check-stability"])
def test_a_full_disk_is_one_line_and_the_result_is_whole(small_disk, result, command, room, tmp_path):
    target = small_disk / "r.h5"
    shutil.copy(result, target)
    size = os.path.getsize(target)
    fill(small_disk, 0 if room == "none" else size + 8192)  # "copy": the copy fits, the group does not
    before = digest(target)
    args = {"analyze": ["analyze", str(target)], "stability": ["stability", str(target)],
            "export": ["export", str(result), "-o", str(small_disk / "r.vtu")],
            "run": ["run", str(scene_file(tmp_path)), "-o", str(target)],
            "run --check-stability": ["run", str(scene_file(tmp_path)), "-o", str(target), "--check-stability"],
            }[command]
    r = run_cli(*args)
    if command == "export" and room == "copy":  # a small mesh fits where a copy of the result would
        assert r.returncode == 0, r.stderr
        assert digest(target) == before
        return
    line = refused(r)
    assert ENOSPC in line and ".tmp" not in line
    assert digest(target) == before
    assert not [p for p in os.listdir(small_disk) if ".tmp" in p]
    with h5py.File(target) as f:  # readable, as it was
        assert f.attrs["status"] == "converged"


@pytest.mark.parametrize("np_", [2])
def test_a_full_disk_under_mpirun_is_one_line(small_disk, result, np_):
    target = small_disk / "r.h5"
    shutil.copy(result, target)
    fill(small_disk, 0)
    before = digest(target)
    for args in (["analyze", str(target)], ["stability", str(target)]):
        r = run_cli(*args, np_=np_, timeout=120)
        assert r.returncode != 0 and "Traceback" not in r.stderr, r.stderr
        assert ENOSPC in r.stderr
        assert digest(target) == before


# ----------------------------------------------------------------------------- a vanished directory
VANISH = """
import os, shutil, sys
import petsheet.solve.minimizer as m
from mpi4py import MPI
orig = m.Minimizer.solve
where, how = sys.argv[1:3]
def solve(self, q):
    r = orig(self, q)
    if MPI.COMM_WORLD.rank == 0:  # the directory goes while the solve runs
        shutil.rmtree(where)
        if how == "blocked":  # and cannot come back: a file took its name
            open(where, "w").close()
    MPI.COMM_WORLD.Barrier()
    return r
m.Minimizer.solve = solve
sys.argv = ["petsheet"] + sys.argv[3:]
from petsheet.cli import main
sys.exit(main())
"""


@pytest.mark.parametrize("np_", [None, 2])
@pytest.mark.parametrize("how", ["recreated", "blocked"])
def test_a_vanished_output_directory_does_not_lose_the_result(tmp_path, np_, how):
    script = tmp_path / "vanish.py"
    script.write_text(VANISH)
    scene = scene_file(tmp_path)
    work = tmp_path / "work"
    work.mkdir()
    out = tmp_path / "vanish"
    out.mkdir()
    r = run_cmd([sys.executable, str(script), str(out), how, "run", str(scene), "-o", str(out / "out.h5")],
                np_=np_, timeout=120, cwd=str(work))
    assert r.returncode == 0, r.stderr[-3000:]
    assert "Traceback" not in r.stderr
    where = out / "out.h5" if how == "recreated" else work / "out.h5"
    with h5py.File(where) as f:
        assert f.attrs["status"] == "converged"
    assert f"wrote {where if how == 'blocked' else out / 'out.h5'}" in r.stderr, r.stderr[-2000:]
    assert "vanished" in r.stderr


# ----------------------------------------------------------------------------- damaged results
def damaged(tmp_path, result, how):
    bad = tmp_path / f"bad-{how}.h5"
    shutil.copy(result, bad)
    with h5py.File(bad, "a") as f:
        if how == "triangle index":
            t = f["sheet/triangles"]
            t[len(t) - 1, 1] = 10**6  # the last triangle: on the last rank's slab
        elif how == "negative index":
            f["sheet/triangles"][0, 0] = -3
        elif how == "int32 q":
            q = f["state/q"][...]
            del f["state/q"]
            f["state/q"] = q.astype(np.int32)
        elif how == "short positions":
            x = f["state/positions"][...]
            del f["state/positions"]
            f["state/positions"] = x[:-5]
    return bad


@pytest.mark.parametrize("np_", [None, 2, 3])
@pytest.mark.parametrize("how", ["triangle index", "negative index", "short positions"])
def test_a_damaged_result_fails_together_on_every_rank(tmp_path, result, how, np_):
    bad = damaged(tmp_path, result, how)
    before = digest(bad)
    r = run_cli("analyze", str(bad), np_=np_, timeout=120)  # a hang fails by timeout
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr[-3000:]
    assert sum(ln.startswith("petsheet: error") for ln in r.stderr.splitlines()) == 1, r.stderr
    assert "damaged" in r.stderr or "shape" in r.stderr
    if np_ is None:
        refused(run_cli("export", str(bad), "-o", str(tmp_path / "x.vtu")))
    assert digest(bad) == before


@pytest.mark.parametrize("command", ["restart", "stability"])
def test_an_integer_state_is_refused(tmp_path, result, command):
    bad = damaged(tmp_path, result, "int32 q")
    args = (["run", str(scene_file(tmp_path)), "--restart", str(bad), "-o", str(tmp_path / "o.h5")]
            if command == "restart" else ["stability", str(bad)])
    refused(run_cli(*args), "/state/q is stored as int32, expected floating point")


# ----------------------------------------------------------------------------- damaged meshes
def _mesh_scene(tmp_path, cells, points=None):
    import meshio

    pts = points if points is not None else 3.0 * np.array(
        [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0], [2, 1, 0.]])
    meshio.write(str(tmp_path / "m.vtu"), meshio.Mesh(pts, cells))
    return scene_file(tmp_path, '[sheet]\nmesh = "m.vtu"\n[physics]\nR = 100\n', "m.toml")


def test_a_mesh_of_triangles_and_quads_is_refused(tmp_path):
    scene = _mesh_scene(tmp_path, [("triangle", np.array([[1, 4, 5], [1, 5, 2]])),
                                   ("quad", np.array([[0, 1, 2, 3]]))])
    refused(run_cli("run", str(scene), "-o", str(tmp_path / "o.h5")), "1 quad")
    assert not (tmp_path / "o.h5").exists()


def test_a_mesh_with_a_nan_point_or_no_triangles_is_named(tmp_path):
    pts = 3.0 * np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.]])
    pts[3, 0] = np.nan
    scene = _mesh_scene(tmp_path, [("triangle", np.array([[0, 1, 2], [0, 2, 3]]))], pts)
    refused(run_cli("run", str(scene), "-o", str(tmp_path / "o.h5")), "point 3 has a coordinate that is NaN")
    scene = _mesh_scene(tmp_path, [("triangle", np.zeros((0, 3), dtype=int))])
    refused(run_cli("run", str(scene), "-o", str(tmp_path / "o.h5")), "has no triangles")


def test_a_damaged_stability_group_or_a_missing_scene_is_one_line(tmp_path):
    scene = scene_file(tmp_path)
    res = tmp_path / "s.h5"
    r = run_cli("run", str(scene), "-o", str(res), "--check-stability")
    assert r.returncode == 0, r.stderr[-2000:]
    with h5py.File(res, "a") as f:
        g = f["stability"]
        lam = g["eigenvalues"][...]
        lam[np.flatnonzero(~g["rigid"][...].astype(bool))[0]] = -1.0  # a stored saddle
        g["eigenvalues"][...] = lam
        modes = g["modes"][...]
        del g["modes"]
        g["modes"] = modes[:, :-3]  # three vertices short
    refused(run_cli("run", str(scene), "--restart", str(res), "--escape", "-o", str(tmp_path / "e.h5")),
            "do not fit a sheet")
    with h5py.File(res, "a") as f:
        del f.attrs["scene"]
    refused(run_cli("stability", str(res)), "holds no scene")
