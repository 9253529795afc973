"""The result file's schema: its version, the check every reader makes, the per-rank table's columns.

The lowest module of :mod:`petsheet.io`: the writer (:mod:`~petsheet.io.output`) and the
reader (:mod:`~petsheet.io.reader`) both import it, and it imports neither.
"""
from __future__ import annotations

import numpy as np

from ..errors import PetsheetError

SCHEMA_VERSION = 2  # 2: vertex/substrate, vertex/wall, vertex/reaction (was vertex/contact); /ranks by quantity

#: The per-rank table's columns (``/ranks``) and their units.
RANK_COLUMNS = ("rank", "n_owned", "strain", "bend", "substrate", "wall", "reaction_bottom", "reaction_top")
RANK_UNITS = ("", "vertices", "k a^2", "k a^2", "k a^2", "k a^2", "k a", "k a")


def h5py_parallel() -> bool:
    """True when h5py can write one file from many ranks (mpio driver)."""
    import h5py

    return bool(h5py.get_config().mpi)


def check_schema(f, path: str, what: str = "") -> None:
    """Raise PetsheetError unless the open HDF5 file ``f`` is a petsheet result of this schema.

    Parameters
    ----------
    f : h5py.File
    path : str
        Its name, for the message.
    what : str
        A prefix for the message (``"restart "``).
    """
    v = f.attrs.get("schema_version")
    if v is None:
        raise PetsheetError(f"{what}{path!r}: not a petsheet result file")
    v = v.item() if hasattr(v, "item") else v
    if isinstance(v, bytes):
        v = v.decode(errors="replace")
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
        raise PetsheetError(f"{what}{path!r}: schema version {v!r} is not an integer: "
                            "not a petsheet result file")
    if int(v) != SCHEMA_VERSION:
        raise PetsheetError(f"{what}{path!r}: schema version {int(v)}, "
                            f"this petsheet reads version {SCHEMA_VERSION}")
