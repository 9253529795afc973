"""HDF5 output: one schema (``docs/hdf5.md``), written in parallel, atomically.

Every rank writes the rows of the vertices it owns, a contiguous slab of the
global vertex order, through h5py's ``mpio`` driver when h5py is built with MPI
(Debian's python3-h5py-mpi under mpirun).  Without it, one rank writes directly
and several ranks fall back to gathering on rank 0 (logged).  The file is
written to a temporary name and renamed when complete
(:mod:`petsheet.io.atomic`), so a file on disk is always whole.  An XDMF sidecar lets ParaView open the mesh.
"""
from __future__ import annotations

import os
import time

import numpy as np

from .. import __version__
from ..errors import PetsheetError, root_call
from .atomic import Guard, WriteFailed, atomic_write, hdf5_bytes, temp_name
from ..profiling import event
from ..results import Status
from ..log import get_logger
from .schema import RANK_COLUMNS, RANK_UNITS, SCHEMA_VERSION, h5py_parallel

log = get_logger(__name__)


def sidecar_name(path: str) -> str:
    """The XDMF sidecar of a result file: ``path`` with the extension ``.xdmf``."""
    return os.path.splitext(path)[0] + ".xdmf"


def target_problem(path: str, protect=(), what: str = "output"):
    """Why ``path`` cannot be written as a new file, or None if it can.

    The check is the real one: a file is created (and removed) in the target's
    directory under the name the writer's temporary file will have, so a path
    that passes here does not fail when the finished file is written.

    Parameters
    ----------
    path : str
    protect : sequence of str
        Input files that the target must not be (it would overwrite them).
    what : str
        How the messages name the target.
    """
    if not path or path.endswith(("/", os.sep)) or os.path.basename(path) in (".", ".."):
        return f"{what} {path!r}: not a file name"
    if os.path.isdir(path):
        return f"{what} {path!r}: is a directory"
    d = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(d):
        return f"{what} {path!r}: directory {d!r} does not exist"
    if os.path.exists(path):
        for p in protect:
            if p and os.path.exists(p) and os.path.samefile(p, path):
                return f"{what} {path!r}: is the input {p!r}, which it would overwrite"
        if not os.access(path, os.W_OK):
            return f"{what} {path!r}: not writable"
    probe = temp_name(path)
    try:
        os.close(os.open(probe, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644))
        os.remove(probe)
    except OSError as exc:
        return f"{what} {path!r}: cannot create a file in {d!r}: {exc.strerror}"
    return None


def check_writable(path: str, comm, protect=(), xdmf: bool = False) -> None:
    """Raise PetsheetError on every rank if ``path`` (or its sidecar) cannot be written.

    Called before solving, so that no solve is lost to its output path.

    Parameters
    ----------
    path : str
        The result file.
    comm : mpi4py communicator
    protect : sequence of str
        Input files (the scene, the mesh) that the output must not overwrite.
    xdmf : bool
        Whether the XDMF sidecar will be written too.
    """
    def problem():
        err = target_problem(path, protect)
        if err is None and xdmf:
            side = sidecar_name(path)
            if os.path.abspath(side) == os.path.abspath(path):
                err = (f"output {path!r}: the result is HDF5 and {side!r} is the name of its XDMF "
                       f"sidecar: name the result .h5 (or set output.xdmf = false)")
            else:
                err = target_problem(side, protect, what="output sidecar")
        if err:
            raise PetsheetError(err)

    root_call(comm, problem)


class Writer:
    """Write one petsheet result file collectively, into the temporary file of :func:`~petsheet.io.atomic.atomic_write`.

    Every method is called on every rank; each is one step of a
    :class:`~petsheet.io.atomic.Guard`, so that a failed write on one rank stops all
    ranks at the same step (:class:`~petsheet.io.atomic.WriteFailed`).

    Parameters
    ----------
    tmp : str
        The temporary file (the same name on every rank).
    comm : mpi4py communicator
    """

    def __init__(self, tmp: str, comm):
        import h5py

        self.tmp, self.comm = tmp, comm
        self.guard = Guard(comm)
        self.parallel = comm.size > 1 and h5py_parallel()
        self.gather = comm.size > 1 and not self.parallel
        if self.gather:
            log.info("h5py has no MPI support here: gathering the output on rank 0")
        self.f = None

        def open_():
            if self.parallel:
                self.f = h5py.File(tmp, "w", driver="mpio", comm=comm)
            elif comm.rank == 0:
                self.f = h5py.File(tmp, "w")

        self.guard.step(open_)

    # Collective helpers -------------------------------------------------------------
    def attrs(self, where: str, values: dict):
        """Set attributes (identical on all ranks) of a group."""
        def do():
            if self.f is None:
                return
            g = self.f.require_group(where) if where != "/" else self.f
            for k, v in values.items():
                g.attrs[k] = v

        self.guard.step(do)

    def slab(self, name: str, local: np.ndarray, start: int, total: int, attrs=None):
        """A dataset of ``total`` rows; this rank's rows go to ``[start, start + len)``."""
        local = np.ascontiguousarray(local)
        if self.gather:
            parts = self.comm.gather((start, local), root=0)

            def do():
                if self.comm.rank == 0:
                    full = np.empty((total,) + local.shape[1:], dtype=local.dtype)
                    for s0, p in parts:
                        full[s0:s0 + len(p)] = p
                    self._write(name, full, attrs)

            self.guard.step(do)
            return

        def do():
            if self.f is None:
                return
            dset = self.f.create_dataset(name, shape=(total,) + local.shape[1:], dtype=local.dtype)
            if len(local):
                dset[start:start + len(local)] = local
            for k, v in (attrs or {}).items():
                dset.attrs[k] = v

        self.guard.step(do)

    def whole(self, name: str, data: np.ndarray, attrs=None):
        """A dataset that every rank holds identically (rank 0 writes it)."""
        data = np.asarray(data)

        def do():
            if self.f is None:
                return
            if self.parallel:
                dset = self.f.create_dataset(name, shape=data.shape, dtype=data.dtype)
                if self.comm.rank == 0 and data.size:
                    dset[...] = data
                for k, v in (attrs or {}).items():
                    dset.attrs[k] = v
            else:
                self._write(name, data, attrs)

        self.guard.step(do)

    def _write(self, name, data, attrs):
        dset = self.f.create_dataset(name, data=data)
        for k, v in (attrs or {}).items():
            dset.attrs[k] = v

    def close(self):
        """Close the temporary file (collective); :func:`~petsheet.io.atomic.atomic_write` renames it."""
        f, self.f = self.f, None
        self.guard.step(lambda: f.close() if f is not None else None)

    def abort(self):
        """Close the file after a failed step, ignoring further errors (it is removed)."""
        f, self.f = self.f, None
        if f is not None:
            try:
                f.close()
            except (OSError, RuntimeError, ValueError):
                pass


@event("psWrite")
def write_result(path, scene, problem, q, result, obs, extra_attrs=None, xdmf=True) -> str:
    """Write a complete result file for the state ``q`` and its observables (collective).

    The writer only writes: every measured quantity comes in ``obs``
    (:func:`petsheet.solve.observables.observe`).  The file is written by
    :func:`~petsheet.io.atomic.atomic_write`: a failure (a full disk) leaves any
    earlier file of that name whole and is one line on every rank.

    Parameters
    ----------
    path : str
    scene : Scene
    problem : Problem
        Its distributed sheet gives the layout; nothing is evaluated here.
    q : PETSc.Vec
        Solver coordinates of the owned vertices.
    result : Result or None
        What the minimizer reported (None: an unsolved state).
    obs : Observables
        What was measured on ``q``.

    Returns
    -------
    str
        The file written: ``path``, or a file of its name in the working directory
        when ``path``'s directory vanished and could not be created again (logged).
    """
    ds = problem.ds
    comm = ds.mpi
    lo, N = ds.lo, ds.n_global
    qa = q.getArray(readonly=True).reshape(-1, 3)
    status = Status(result.status if result is not None else Status.INITIAL).value  # a plain str in the file
    root = {
        "petsheet_version": __version__, "schema_version": SCHEMA_VERSION,
        "scene": scene.to_toml(), "nprocs": comm.size, "status": status,
        "reason": result.reason if result is not None else "",
        "iterations": result.iterations if result is not None else 0,
        "function_evaluations": result.n_evals if result is not None else 0,
        "wall_time": comm.bcast(result.wall if result is not None else 0.0, root=0),
        "tao_type": extra_attrs.pop("tao_type", "") if extra_attrs else "",
        "created": comm.bcast(time.strftime("%Y-%m-%dT%H:%M:%S%z") if comm.rank == 0 else None, root=0),
        "n_vertices": N, "confinement": str(scene.confinement), "terms": ",".join(t.name for t in problem.terms),
        "kernel": problem.kernel,
    }
    target = scene.target
    if not target.flat:  # a flat sheet's file is as it always was
        root.update(target.attrs())
    root.update(extra_attrs or {})
    T = ds.n_triangles
    hist = result.history if result is not None else np.zeros((0, 4))
    # Bytes per vertex: 16 float columns, 7 more for a confined sheet; three int64 per triangle.
    need = (8 * N * (16 + (7 if obs.confined else 0)) + 24 * T
            + hdf5_bytes([hist, obs.ranks], n_objects=30))

    def body(tmp):
        w = Writer(tmp, comm)
        try:
            _write_body(w, ds, qa, lo, N, T, root, scene, problem, obs, hist)
            w.close()
        except WriteFailed:
            w.abort()
            raise

    written = atomic_write(path, body, comm, need=need)
    if xdmf and comm.rank == 0:
        try:
            write_xdmf(written, N, T)
        except OSError as exc:  # the result itself is complete: say so, do not fail
            log.warning("could not write the XDMF sidecar %r (%s); the result %r is complete",
                        sidecar_name(written), exc.strerror, written)
    return written


def _write_body(w, ds, qa, lo, N, T, root, scene, problem, obs, hist):
    """Every dataset and attribute of a result file, through the writer ``w``."""
    w.attrs("/", root)
    w.attrs("parameters", {**{k: float(v) for k, v in scene.groups().items()}, "topography": scene.topography})

    def rows(name, owned, attrs=None):  # the owned rows, as this rank's block [lo, hi) of the global order
        w.slab(name, ds.to_file_block(np.ascontiguousarray(owned)), lo, N, attrs)

    rows("sheet/reference_positions", ds.X_owned)
    w.slab("sheet/triangles", ds.tri_slab.astype(np.int64), ds.tri_range[0], T)
    if not scene.target.flat:
        _write_rest_geometry(w, ds)
    if scene.quadric:
        rows("state/q", qa, {"columns": "u, v, h (Monge footprint, normal offset from the quadric)"})
        rows("state/positions", obs.positions, {"frame": "the quadric's apex at the origin"})
        rows("state/deflection", qa[:, 2].copy(), {"definition": "normal distance from the quadric"})
    else:
        rows("state/q", qa, {"columns": "u, v, h (gnomonic coordinates, radial offset)"})
        rows("state/positions", obs.positions, {"frame": "sphere centre at the origin" if not problem.chart.flat
                                                else "substrate plane z = 0"})
        rows("state/deflection", qa[:, 2].copy(), {"definition": "|x| - R (flat: z)"})
    for name in ("strain", "bend", "substrate", "wall"):
        rows(f"vertex/{name}", obs.vertex[name], {"unit": "k a^2"})
    if obs.confined:
        reaction = obs.reaction
        rows("vertex/active", obs.active, {"values": "-1 bottom shell, 0 free, +1 top shell"})
        rows("vertex/reaction", reaction,
             {"unit": "k a", "definition": "radial force of the shells on the vertex: > 0 from the bottom shell"})
        rows("vertex/reaction_bottom", np.where(reaction > 0, reaction, 0.0), {"unit": "k a"})
        rows("vertex/reaction_top", np.where(reaction < 0, -reaction, 0.0), {"unit": "k a"})
        rows("vertex/reaction_vector", reaction[:, None] * obs.normal,
             {"unit": "k a", "definition": "force of the shells on the vertex: reaction times the radial unit vector"})
    rows("vertex/gradient", obs.gradient, {"columns": "dE/du, dE/dv, dE/dh"})
    w.attrs("energy", obs.totals)
    w.whole("ranks", obs.ranks, {"columns": ", ".join(RANK_COLUMNS), "units": ", ".join(RANK_UNITS)})
    w.whole("history", hist, {"columns": "iteration, energy, gnorm, time"})


def _write_rest_geometry(w, ds):
    """The rest lengths of the bonds and the rest angles of the hinges (a non-flat target).

    Each rank writes the elements it evaluates, in rank order: ``sheet/bonds`` and
    ``sheet/rest_lengths``, ``sheet/hinge_edges`` (the shared edge, global vertex pairs,
    sorted) and ``sheet/rest_angles`` (zero for a disclination).
    """
    from ..model.target import shared_edges

    comm = ds.mpi
    ids = ds.local_file_ids

    def table(name, local, attrs):
        start = comm.exscan(len(local)) or 0
        w.slab(name, np.ascontiguousarray(local), start, comm.allreduce(len(local)), attrs)

    table("sheet/bonds", ids[ds.bonds.astype(np.int64)], {"columns": "global vertex pair"})
    table("sheet/rest_lengths", np.asarray(ds.rest, dtype=float), {"unit": "a", "rows": "sheet/bonds"})
    T = ds.triangles
    edges = np.sort(ids[shared_edges(T[ds.hinges[:, 0]], T[ds.hinges[:, 1]]).astype(np.int64)], axis=1)
    table("sheet/hinge_edges", edges, {"columns": "global vertex pair of the hinge's shared edge"})
    theta0 = ds.hinge_theta0 if ds.hinge_theta0 is not None else np.zeros(len(ds.hinges))
    table("sheet/rest_angles", np.asarray(theta0, dtype=float),
          {"unit": "rad", "rows": "sheet/hinge_edges",
           "definition": "signed rest dihedral angle atan2(e.(n_a x n_b), n_a.n_b)"})


def write_xdmf(path: str, n_vertices: int, n_triangles: int, xdmf_path: str | None = None):
    """An XDMF file that opens the result ``path`` in ParaView; the heavy data stay in ``path``.

    Parameters
    ----------
    path : str
        The result file it refers to.
    n_vertices, n_triangles : int
    xdmf_path : str, optional
        Where to write it; by default the sidecar beside ``path``.  It refers to
        ``path`` relative to its own directory.
    """
    xdmf_path = xdmf_path or sidecar_name(path)
    name = os.path.relpath(os.path.abspath(path), os.path.dirname(os.path.abspath(xdmf_path)))
    attrs = "".join(
        f'<Attribute Name="{a}" Center="Node"><DataItem Dimensions="{n_vertices}" '
        f'Format="HDF" NumberType="Float" Precision="8">{name}:/{d}</DataItem></Attribute>'
        for a, d in (("deflection", "state/deflection"), ("strain", "vertex/strain"),
                     ("bend", "vertex/bend"), ("substrate", "vertex/substrate")))
    text = f"""<?xml version="1.0" ?>
<Xdmf Version="3.0"><Domain><Grid Name="sheet" GridType="Uniform">
<Topology TopologyType="Triangle" NumberOfElements="{n_triangles}">
<DataItem Dimensions="{n_triangles} 3" Format="HDF" NumberType="Int" Precision="8">{name}:/sheet/triangles</DataItem>
</Topology>
<Geometry GeometryType="XYZ">
<DataItem Dimensions="{n_vertices} 3" Format="HDF" NumberType="Float" Precision="8">{name}:/state/positions</DataItem>
</Geometry>
{attrs}
</Grid></Domain></Xdmf>
"""
    with open(xdmf_path, "w") as fh:
        fh.write(text)
    return xdmf_path
