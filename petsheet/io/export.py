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
    import meshio

    from .atomic import WriteFailed, atomic_write, reason
    from .output import target_problem, write_xdmf
    from .reader import ResultFile

    out = out if out is not None else os.path.splitext(path)[0] + ".vtu"
    with ResultFile(path) as f:
        pts, tri = f.full("state/positions"), f.full("sheet/triangles")
        data = {"deflection": f.full("state/deflection")}
        for k in ("strain", "bend", "substrate", "wall"):
            data[k] = f.full(f"vertex/{k}")
        if f.has("vertex/reaction"):
            data["reaction"] = f.full("vertex/reaction")
    err = target_problem(out, protect=(path,), what="export")
    if err:
        raise PetsheetError(err + " (name another target with -o)")
    ext = os.path.splitext(out)[1]

    def write(tmp):
        try:
            if ext.lower() in XDMF_EXTENSIONS:
                write_xdmf(path, len(pts), len(tri), xdmf_path=tmp)
            else:
                meshio.write(tmp, meshio.Mesh(pts, [("triangle", tri)], point_data=data))
        except (OSError, RuntimeError, ValueError):
            raise
        except (Exception, SystemExit) as exc:  # meshio raises many types (and may exit)
            raise WriteFailed(reason(exc, tmp, out)) from None

    def temp(p):  # the extension tells meshio the format
        root, e = os.path.splitext(p)
        return f"{root}.tmp{os.getpid()}{e}"

    # A mesh file takes at most about twice its arrays' bytes (VTU's base64 takes 4/3).
    need = 2 * (pts.nbytes + tri.nbytes + sum(v.nbytes for v in data.values()))
    return atomic_write(out, write, what="export", keep_on_rename_failure=False, temp=temp, need=need)
