"""Adding a group to a finished result file: ``/analysis``, ``/stability``.

The group is written in place, under a temporary name beside the old one, and only
when it is complete is the old group unlinked and the new one renamed over it (two
link operations): a reader sees the old group or the new one, never a half-written
one, and the file is never copied (it may hold 10^8 vertices).  A file without write
permission is left alone.  (HDF5 does not reclaim the old group's few kilobytes;
``h5repack`` does.)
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


def write_group(path: str, name: str, data: dict):
    """Put ``data`` in the group ``/name`` of ``path`` (write beside, then relink; one process).

    Raises OSError when the file cannot be opened for writing; a group left half
    written by a crash has the temporary name and is replaced by the next write.
    """
    import h5py

    tmp = f"{name}.tmp"
    with h5py.File(path, "a") as f:
        if tmp in f:
            del f[tmp]
        _store(f.create_group(tmp), data)
        f.flush()
        if name in f:
            del f[name]
        f.move(tmp, name)


def store_group(path: str, name: str, data: dict):
    """:func:`write_group` unless the file is read-only; returns None when stored, else why not."""
    if not os.stat(path).st_mode & 0o222:
        return "the file is read-only"
    try:
        write_group(path, name, data)
    except OSError as exc:
        return exc.strerror or str(exc)
    return None
