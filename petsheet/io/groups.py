"""Adding a group to a finished result file, atomically: ``/analysis``, ``/stability``.

The file is copied, the group is written into the copy (replacing one of the same
name) and the copy is renamed over the original: a reader sees the old file or the
new one, never a half-written group.  A file without write permission is left alone.
"""
from __future__ import annotations

import os
import shutil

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
    """Put ``data`` in the group ``/name`` of ``path`` (copy, modify, rename).

    Raises OSError when the copy cannot be written or renamed; no copy is left then.
    """
    import h5py

    tmp = f"{path}.{name}.tmp"
    try:
        shutil.copyfile(path, tmp)
        shutil.copymode(path, tmp)
        with h5py.File(tmp, "a") as f:
            if name in f:
                del f[name]
            _store(f.create_group(name), data)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def store_group(path: str, name: str, data: dict):
    """:func:`write_group` unless the file is read-only; returns None when stored, else why not."""
    if not os.stat(path).st_mode & 0o222:
        return "the file is read-only"
    try:
        write_group(path, name, data)
    except OSError as exc:
        return exc.strerror or str(exc)
    return None
