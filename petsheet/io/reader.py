"""The one reader of result files: export, restart, analysis and sweep all read through it.

A :class:`ResultFile` opens a petsheet result (``docs/hdf5.md``), checks its schema
and hands out what is asked for: attributes, whole datasets (rank 0 of a serial
reader), or one rank's contiguous *slab* of rows, so that under mpirun every rank
reads only its own rows.  With several ranks and an MPI-enabled h5py the file is
opened collectively through the ``mpio`` driver (MPI-IO, what a parallel file
system wants); else each rank opens it read-only on its own, which HDF5 allows.

Every failure is a :class:`~petsheet.errors.PetsheetError` with one line that names
the file; :func:`agree` makes a check that may fail on one rank fail on all.
"""
from __future__ import annotations

import numpy as np

from ..errors import PetsheetError


def agree(comm, fn, *args, **kwargs):
    """Run ``fn`` on every rank; if it raises PetsheetError on any rank, raise it on all.

    The first rank's message wins, so every rank says the same.  ``comm`` may be None (serial).
    """
    value, err = None, None
    try:
        value = fn(*args, **kwargs)
    except PetsheetError as exc:
        err = str(exc)
    if comm is not None and comm.size > 1:
        errs = [e for e in comm.allgather(err) if e is not None]
        err = errs[0] if errs else None
    if err is not None:
        raise PetsheetError(err)
    return value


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

        from .output import check_schema, h5py_parallel

        self.path, self.comm, self.what = path, comm, what
        try:
            if comm is not None and comm.size > 1 and h5py_parallel():
                self.f = h5py.File(path, "r", driver="mpio", comm=comm)
            else:
                self.f = h5py.File(path, "r")
        except (OSError, ValueError) as exc:
            raise PetsheetError(f"{what}{path!r}: cannot read HDF5 ({exc})") from None
        try:
            check_schema(self.f, path, what)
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
        """``/parameters`` as floats."""
        self.require("parameters")
        return {k: float(v) for k, v in self.f["parameters"].attrs.items()}

    @property
    def energy(self) -> dict:
        """The attributes of ``/energy``."""
        self.require("energy")
        return dict(self.f["energy"].attrs)

    def has(self, name: str) -> bool:
        return name in self.f

    def require(self, *names):
        """Raise PetsheetError naming the first of ``names`` that the file lacks."""
        for n in names:
            if n not in self.f:
                raise PetsheetError(f"{self.what}{self.path!r}: incomplete petsheet file (missing /{n})")

    def shape(self, name: str) -> tuple:
        self.require(name)
        return self.f[name].shape

    @property
    def n_vertices(self) -> int:
        return self.shape("sheet/reference_positions")[0]

    def _read(self, name, sel):
        self.require(name)
        try:
            return self.f[name][sel]
        except (OSError, ValueError, TypeError) as exc:  # a damaged or foreign dataset
            raise PetsheetError(f"{self.what}{self.path!r}: cannot read /{name} ({exc})") from None

    def full(self, name: str) -> np.ndarray:
        """A whole dataset (for small files and serial tools)."""
        return self._read(name, ...)

    def slab(self, name: str, lo: int, hi: int) -> np.ndarray:
        """Rows ``[lo, hi)`` of a dataset: one rank's own part."""
        return self._read(name, slice(lo, hi))

    def rows(self, name: str, idx: np.ndarray) -> np.ndarray:
        """The rows ``idx`` (any order, repeats allowed) of a dataset."""
        self.require(name)
        idx = np.asarray(idx, dtype=np.int64)
        if len(idx) == 0:
            return np.empty((0,) + self.f[name].shape[1:], dtype=self.f[name].dtype)
        u, inv = np.unique(idx, return_inverse=True)
        lo, hi = int(u[0]), int(u[-1]) + 1
        if hi - lo <= 4 * len(u) + 1024:  # nearly contiguous: one slab is cheapest
            return self._read(name, slice(lo, hi))[u - lo][inv]
        return self._read(name, u)[inv]  # h5py's point selection wants increasing indices
