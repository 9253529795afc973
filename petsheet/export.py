"""``petsheet export``: a result file as a mesh (VTU, or anything meshio writes)."""
from __future__ import annotations

import os

from .errors import PetsheetError


def export(path: str, out: str | None = None) -> str:
    """Write the final sheet of ``path`` with its per-vertex fields; return the file name."""
    import h5py
    import meshio

    out = out or os.path.splitext(path)[0] + ".vtu"
    try:
        with h5py.File(path, "r") as f:
            if "schema_version" not in f.attrs:
                raise PetsheetError(f"{path!r}: not a petsheet result file")
            pts = f["state/positions"][...]
            tri = f["sheet/triangles"][...]
            data = {"deflection": f["state/deflection"][...]}
            for k in ("strain", "bend", "contact"):
                data[k] = f[f"vertex/{k}"][...]
    except OSError as exc:
        raise PetsheetError(f"{path!r}: cannot read HDF5: {exc}") from None
    except KeyError as exc:
        raise PetsheetError(f"{path!r}: missing dataset {exc}") from None
    try:
        meshio.write(out, meshio.Mesh(pts, [("triangle", tri)], point_data=data))
    except Exception as exc:
        raise PetsheetError(f"export {out!r}: {exc}") from None
    return out
