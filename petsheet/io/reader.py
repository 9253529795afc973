"""The one reader of result files: export, restart, analysis and sweep all read through it.

A :class:`ResultFile` opens a petsheet result (``docs/hdf5.md``), checks its schema
and hands out what is asked for: attributes, whole datasets (rank 0 of a serial
reader), or one rank's contiguous *slab* of rows, so that under mpirun every rank
reads only its own rows.  With several ranks and an MPI-enabled h5py the file is
opened collectively through the ``mpio`` driver (MPI-IO, what a parallel file
system wants); else each rank opens it read-only on its own, which HDF5 allows.

Every failure is a :class:`~petsheet.errors.PetsheetError` with one line that names
the file; ``agree`` (:mod:`petsheet.errors`) makes a check that may fail on one rank fail on all.
"""
from __future__ import annotations

import math

import numpy as np

from ..errors import PetsheetError, agree
from .schema import check_schema, h5py_parallel


#: The per-vertex datasets a reader checks: their trailing shape (after N rows).  Each is
#: floating point; ``sheet/triangles`` is (T, 3) integers, each the index of a vertex.
ROWS = {"sheet/reference_positions": (2,), "state/q": (3,), "state/positions": (3,), "state/deflection": (),
        "vertex/strain": (), "vertex/bend": (), "vertex/substrate": (), "vertex/wall": (),
        "vertex/gradient": (3,), "vertex/active": (), "vertex/reaction": (), "vertex/reaction_bottom": (),
        "vertex/reaction_top": (), "vertex/reaction_vector": (3,)}
TRIANGLES = "sheet/triangles"


def _plain(v):
    v = v.item() if hasattr(v, "item") and np.ndim(v) == 0 else v
    return v.decode(errors="replace") if isinstance(v, bytes) else v


class ResultFile:
    """A petsheet result file open for reading (a context manager).

    Parameters
    ----------
    path : str
    comm : mpi4py communicator, optional
        The ranks that read it together (collective open); None: this process alone.
    what : str
        How messages name the file (``"restart "``, ``"sweep point "``).
    """

    def __init__(self, path: str, comm=None, what: str = ""):
        import h5py

        self.path, self.comm, self.what = path, comm, what
        try:
            if comm is not None and comm.size > 1 and h5py_parallel():
                self.f = h5py.File(path, "r", driver="mpio", comm=comm)
            else:
                self.f = h5py.File(path, "r")
        except (OSError, ValueError, RuntimeError) as exc:
            raise PetsheetError(f"{what}{path!r}: cannot read HDF5 ({exc})") from None
        try:
            check_schema(self.f, path, what)
        except (OSError, RuntimeError, KeyError) as exc:
            self.f.close()
            raise PetsheetError(f"{what}{path!r}: cannot read HDF5 ({exc})") from None
        except PetsheetError:
            self.f.close()
            raise

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        self.f.close()

    # ------------------------------------------------------------------------------
    @property
    def attrs(self) -> dict:
        """The root attributes, as plain Python values."""
        return {k: _plain(v) for k, v in self.f.attrs.items()}

    @property
    def params(self) -> dict:
        """``/parameters`` as floats (its one string, the topography's kind, is :attr:`topography`)."""
        self.require("parameters")
        return {k: float(v) for k, v in self.f["parameters"].attrs.items() if not isinstance(v, (str, bytes))}

    @property
    def topography(self) -> str:
        """The substrate's kind, ``/parameters`` attribute ``topography`` (files from before the
        topographies: "sphere", or "plane" for R = inf)."""
        kind = self.f["parameters"].attrs.get("topography") if "parameters" in self.f else None
        if kind is None:
            return "plane" if math.isinf(self.params.get("R", math.inf)) else "sphere"
        return _plain(kind)

    @property
    def energy(self) -> dict:
        """The attributes of ``/energy``."""
        self.require("energy")
        return dict(self.f["energy"].attrs)

    def has(self, name: str) -> bool:
        try:
            return name in self.f
        except (OSError, RuntimeError, KeyError) as exc:  # a damaged link table
            raise PetsheetError(f"{self.what}{self.path!r}: cannot read /{name} ({exc})") from None

    def require(self, *names):
        """Raise PetsheetError naming the first of ``names`` that the file lacks."""
        for n in names:
            if not self.has(n):
                raise PetsheetError(f"{self.what}{self.path!r}: incomplete petsheet file (missing /{n})")

    def shape(self, name: str) -> tuple:
        self.require(name)
        try:
            return self.f[name].shape
        except (OSError, ValueError, TypeError, RuntimeError, AttributeError) as exc:
            raise PetsheetError(f"{self.what}{self.path!r}: cannot read /{name} ({exc})") from None

    @property
    def n_vertices(self) -> int:
        return self.shape("sheet/reference_positions")[0]

    def _fail(self, name, why):
        raise PetsheetError(f"{self.what}{self.path!r}: /{name} {why}")

    def _check(self, name):
        """The dataset ``name``, its shape and type checked against the schema (:data:`ROWS`)."""
        self.require(name)
        try:
            d = self.f[name]
            shape, kind = d.shape, d.dtype.kind
        except (OSError, ValueError, TypeError, RuntimeError, AttributeError) as exc:
            raise PetsheetError(f"{self.what}{self.path!r}: cannot read /{name} ({exc})") from None
        if name in ROWS:
            n = self.n_vertices if name != "sheet/reference_positions" else (shape[0] if shape else 0)
            want = (n,) + ROWS[name]
            if shape != want:
                self._fail(name, f"has shape {shape}, expected {want}")
            if kind != "f" and not (name == "vertex/active" and kind in "iu"):
                self._fail(name, f"is stored as {d.dtype}, expected floating point")
        elif name == TRIANGLES:
            if len(shape) != 2 or shape[1] != 3:
                self._fail(name, f"has shape {shape}, expected (T, 3)")
            if kind not in "iu":
                self._fail(name, f"is stored as {d.dtype}, expected integer vertex indices")
        return d

    def _read(self, name, sel):
        d = self._check(name)
        try:
            data = d[sel]
        except (OSError, ValueError, TypeError, RuntimeError) as exc:  # a damaged or foreign dataset
            raise PetsheetError(f"{self.what}{self.path!r}: cannot read /{name} ({exc})") from None
        if name == TRIANGLES and data.size:
            n = self.n_vertices
            bad = (data < 0) | (data >= n)
            if bad.any():
                self._fail(name, f"holds vertex index {int(data[bad][0])}, outside 0 .. {n - 1} "
                                 f"(a damaged file)")
            if data.ndim == 2 and ((data[:, 0] == data[:, 1]) | (data[:, 1] == data[:, 2])
                                   | (data[:, 0] == data[:, 2])).any():
                self._fail(name, "holds a triangle with a repeated vertex (a damaged file)")
        return data

    def full(self, name: str) -> np.ndarray:
        """A whole dataset (for small files and serial tools)."""
        return self._read(name, ...)

    def slab(self, name: str, lo: int, hi: int) -> np.ndarray:
        """Rows ``[lo, hi)`` of a dataset: one rank's own part."""
        return self._read(name, slice(lo, hi))

    def rows(self, name: str, idx: np.ndarray) -> np.ndarray:
        """The rows ``idx`` (any order, repeats allowed) of a dataset."""
        d = self._check(name)
        idx = np.asarray(idx, dtype=np.int64)
        if len(idx) == 0:
            return np.empty((0,) + d.shape[1:], dtype=d.dtype)
        u, inv = np.unique(idx, return_inverse=True)
        lo, hi = int(u[0]), int(u[-1]) + 1
        if hi - lo <= 4 * len(u) + 1024:  # nearly contiguous: one slab is cheapest
            return self._read(name, slice(lo, hi))[u - lo][inv]
        return self._read(name, u)[inv]  # h5py's point selection wants increasing indices


def read_state(path: str, X: np.ndarray, R: float, a: float, lo: int = 0, n: int | None = None, comm=None,
               target=None, R1: float = math.inf, R2: float = math.inf):
    """Solver coordinates ``q`` stored in an earlier result, rows ``[lo, lo + len(X))`` (for restarts).

    Each rank reads only its own slab (:class:`~petsheet.io.reader.ResultFile`): the
    file must hold the scene's sheet, the same vertex count ``n``, the same reference
    positions (checked on each rank's slab; they fix the lattice spacing too) and the same R.

    Parameters
    ----------
    path : str
    X : (n_rows, 2) array
        The scene's reference positions of the rows read, in global vertex order.
    R, a : float
        The scene's sphere radius and lattice spacing.
    R1, R2 : float
        The scene's quadric radii (inf for a sphere or a plane).
    lo, n : int
        The first row read and the scene's vertex count (default: all of ``X``).
    comm : mpi4py communicator, optional
        The ranks reading together; a failure on any rank is raised on all.
    target : Target, optional
        The scene's rest geometry: the file's (root attributes; flat when absent) must match.
    """
    where = f"restart {path!r}"
    n = len(X) if n is None else n
    hi = lo + len(X)
    f = agree(comm, ResultFile, path, comm, "restart ")

    def check():
        f.require("state/q", "sheet/reference_positions", "parameters")
        shape = f.shape("state/q")
        if len(shape) != 2 or shape[0] != n:
            raise PetsheetError(f"{where}: has {shape[0] if shape else 0} vertices, the scene has {n}")
        if shape != (n, 3):
            raise PetsheetError(f"{where}: state/q has shape {shape}, expected ({n}, 3) (u, v, h per vertex)")
        p = f.params
        old_R, old_a = (p.get(k, math.nan) for k in ("R", "a"))
        if old_R != R:
            raise PetsheetError(f"{where}: was solved at R = {old_R}, the scene has R = {R}")
        old_q = tuple(p.get(k, math.inf) for k in ("R1", "R2"))
        if old_q != (R1, R2):
            raise PetsheetError(f"{where}: was solved on the quadric R1, R2 = {old_q[0]}, {old_q[1]}, the scene "
                                f"has R1, R2 = {R1}, {R2} (inf, inf: a sphere or a plane)")
        if old_a != a:
            raise PetsheetError(f"{where}: was solved with lattice spacing a = {old_a}, the scene has a = {a}")
        if target is not None:
            at = f.attrs
            old_t = (str(at.get("target", "flat")), float(at.get("R_target", math.nan)), int(at.get("charge", 0)))
            new_t = tuple(target.attrs().values())
            same = old_t[0] == new_t[0] and old_t[2] == new_t[2] and (
                old_t[1] == new_t[1] or (math.isnan(old_t[1]) and math.isnan(new_t[1])))
            if not same:
                raise PetsheetError(f"{where}: was solved for the target {old_t[0]} (R_target = {old_t[1]}, "
                                    f"charge = {old_t[2]}), the scene's is {new_t[0]} (R_target = {new_t[1]}, "
                                    f"charge = {new_t[2]})")
        q, X_old = f.slab("state/q", lo, hi), f.slab("sheet/reference_positions", lo, hi)
        scale = max(1.0, float(np.abs(X).max())) if len(X) else 1.0
        if X_old.shape != X.shape or not np.allclose(X_old, X, rtol=0.0, atol=1e-9 * scale):
            raise PetsheetError(f"{where}: its reference sheet differs from the scene's (another mesh or lattice)")
        if not np.all(np.isfinite(q)):
            raise PetsheetError(f"{where}: state/q holds NaN or Inf")
        return q

    try:
        return agree(comm, check)
    finally:
        f.close()
