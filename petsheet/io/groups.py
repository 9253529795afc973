"""Adding a group to a finished result file: ``/analysis``, ``/stability``.

The group is added to a copy of the file, which is renamed over it when complete
(:func:`~petsheet.io.atomic.atomic_write`, the route of every write): a reader sees
the old file or the new one, and a failure (a full disk) leaves the old one as it
was.  The copy is a reflink where the filesystem offers one and an in-kernel copy
elsewhere; the space it and the group take is reserved before HDF5 writes.  A file
without write permission is left alone.
"""
from __future__ import annotations

import os

import numpy as np


def _store(g, d: dict):
    """Mappings become groups, arrays and lists datasets, strings and scalars attributes."""
    import h5py

    for key, v in d.items():
        if isinstance(v, dict):
            _store(g.create_group(key), v)
        elif isinstance(v, (list, tuple, np.ndarray)):
            if len(v) and isinstance(v[0], str):
                g.create_dataset(key, data=np.array(v, dtype=h5py.string_dtype()))
            else:
                a = np.asarray(v)
                g.create_dataset(key, data=a if a.dtype.kind in "iub" else a.astype(float))
        elif v is not None:
            g.attrs[key] = v


def _arrays(d: dict):
    for v in d.values():
        if isinstance(v, dict):
            yield from _arrays(v)
        elif isinstance(v, (list, tuple, np.ndarray)):
            yield np.asarray(v) if not (len(v) and isinstance(v[0], str)) else np.zeros(sum(map(len, v)) + 8 * len(v))
        elif isinstance(v, str):
            yield np.zeros(len(v) + 8, dtype=np.uint8)


def write_group(path: str, name: str, data: dict):
    """Put ``data`` in the group ``/name`` of ``path``, replacing any old one (one process).

    Raises PetsheetError (one line) when the file cannot be rewritten; ``path`` is
    then unchanged.
    """
    import h5py

    from .atomic import atomic_write, hdf5_bytes

    def edit(tmp):
        with h5py.File(tmp, "a") as f:
            if name in f:
                del f[name]
            _store(f.create_group(name), data)

    atomic_write(path, edit, change=True, need=hdf5_bytes(_arrays(data), n_objects=len(data)),
                 what=f"/{name} of")


def store_group(path: str, name: str, data: dict):
    """:func:`write_group` unless the file is read-only; returns None when stored, else why not.

    A failed write (a full disk) raises PetsheetError: the file is unchanged.
    """
    if not os.stat(path).st_mode & 0o222:
        return "the file is read-only"
    write_group(path, name, data)
    return None
