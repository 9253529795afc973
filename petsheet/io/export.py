"""``petsheet export``: a result file as a mesh (VTU, or anything meshio writes).

An XDMF target (``.xdmf``, ``.xmf``) is petsheet's own XDMF file referring to the
result: meshio's XDMF writer would put its heavy data in ``TARGET.h5``, which for
``petsheet export OUT.h5 -o OUT.xdmf`` is the result itself.
"""
from __future__ import annotations

import os

from ..errors import PetsheetError

XDMF_EXTENSIONS = (".xdmf", ".xmf")


def export(path: str, out: str | None = None) -> str:
    """Write the final sheet of ``path`` with its per-vertex fields; return the file name.

    Parameters
    ----------
    path : str
        A petsheet result file (never modified).
    out : str, optional
        The mesh file; by default ``path`` with the extension ``.vtu``.  It is
        written under a temporary name and renamed, so an existing file is either
        kept or replaced whole.
    """
    import h5py
    import meshio

    from .output import check_schema, target_problem, write_xdmf

    out = out if out is not None else os.path.splitext(path)[0] + ".vtu"
    try:
        with h5py.File(path, "r") as f:
            check_schema(f, path)
            pts = f["state/positions"][...]
            tri = f["sheet/triangles"][...]
            data = {"deflection": f["state/deflection"][...]}
            for k in ("strain", "bend", "substrate", "wall"):
                data[k] = f[f"vertex/{k}"][...]
            if "vertex/reaction" in f:
                data["reaction"] = f["vertex/reaction"][...]
    except OSError as exc:
        raise PetsheetError(f"{path!r}: cannot read HDF5: {exc}") from None
    except KeyError as exc:
        raise PetsheetError(f"{path!r}: missing dataset {exc}") from None
    err = target_problem(out, protect=(path,), what="export")
    if err:
        raise PetsheetError(err + " (name another target with -o)")
    root, ext = os.path.splitext(out)
    tmp = f"{root}.tmp{os.getpid()}{ext}"  # the extension tells meshio the format
    try:
        if ext.lower() in XDMF_EXTENSIONS:
            write_xdmf(path, len(pts), len(tri), xdmf_path=tmp)
        else:
            meshio.write(tmp, meshio.Mesh(pts, [("triangle", tri)], point_data=data))
        os.replace(tmp, out)
    except (Exception, SystemExit) as exc:  # meshio raises many types (and may exit)
        if os.path.exists(tmp):
            os.remove(tmp)
        raise PetsheetError(f"export {out!r}: {exc}") from None
    return out
