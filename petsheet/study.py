r"""Studies that drive solves from above: the stability threshold search.

**Threshold** (``petsheet stability --threshold SCENE --param epsilon``): the bare
state (``perturbation = 0``: the solver keeps the lattice's symmetry) is followed along
the parameter by continuation, and :math:`f(p)`, the lowest non-rigid eigenvalue of a
mode with :math:`m \ne 0`, is bracketed where it changes sign and refined by regula
falsi (Illinois) in :math:`\ln p`.

Every point is one result file (with its ``/stability``) and a row of ``threshold.csv``.
"""
from __future__ import annotations

import math
import os

from petsc4py import PETSc

from .azimuth import BARE_TOL, WRINKLE_GROWTH, WRINKLE_TOL, asymmetry, edge_wrinkles
from .errors import PetsheetError, root_call
from .log import get_logger
from .solve.eigen import lowest_nonaxisymmetric

log = get_logger(__name__)

THRESHOLD_COLUMNS = ["index", "value", "epsilon_over_chi", "delta_over_t", "lowest", "m", "status", "iterations",
                     "asymmetry", "edge_wrinkles", "bare", "file"]


def threshold(scene_path: str, param: str, values=(), outdir: str = "threshold", overrides=(), comm=None,
              k: int = 4, rtol: float = 1e-3, max_refine: int = 16, force: bool = False) -> dict:
    """Where the bare state's lowest non-axisymmetric eigenvalue crosses zero along ``param`` (collective).

    Parameters
    ----------
    scene_path : str
        The scene; its ``sheet.perturbation`` is set to 0 (the bare state).
    param : str
        The scene key to follow (``epsilon``, ``delta``, or any, dotted or not).
    values : sequence of float
        The scan, from the stable side towards the unstable one; by default the
        scene's value times 2^-j, j = 0..11 (2^j for ``delta``: a wider gap frees the
        sheet, a narrower one holds it on the shells).
    outdir : str
        One result file per point (with its ``/stability``) and ``threshold.csv``.
    k : int
        Non-rigid eigenpairs per point.
    rtol : float
        The bracket's relative width at which the refinement stops.

    Returns
    -------
    dict
        ``value`` (the crossing, linear in ln p between the last bracket), ``bracket``,
        ``m``, ``epsilon_over_chi``, ``delta_over_t``, ``points`` (every row).
    """
    from .app import solve_scene
    from .model.scene import load_scene
    from .post.commands import check
    from .sweep import _make_outdir, param_key, point_path

    comm = comm if comm is not None else PETSc.COMM_WORLD
    mpi = comm.tompi4py()
    key = param_key(param)
    name = key.split(".")[-1]
    over = list(overrides) + ["sheet.perturbation=0"]
    base = load_scene(scene_path, over)
    if not values:
        p0 = base.groups().get(name)
        if p0 is None or not p0 > 0:
            raise PetsheetError(f"--threshold: the scene has no positive {name!r}: give --values")
        step = 2.0 if name == "delta" else 0.5
        values = [p0 * step**j for j in range(12)]
    values = [float(v) for v in values]
    if any(not v > 0 for v in values):
        raise PetsheetError("--threshold: the values must be positive (the refinement is in ln p)")
    root_call(mpi, _make_outdir, outdir)
    rows = []
    stable = None  # (row, path) of the last point on the stable bare branch

    def solve_bare(scene, path, restart):
        res, _, problem, q = solve_scene(scene, comm=comm, output=path, restart=restart, force=force)
        if res.status == "interrupted":
            raise KeyboardInterrupt
        ds = problem.ds
        h = q.getArray(readonly=True)[2::3]
        asym = math.nan if scene.mesh else asymmetry(ds.X_owned, h, ds.mpi)
        wr = math.nan if scene.mesh else edge_wrinkles(ds.X_owned, h, ds.mpi)
        return res, problem, q, asym, wr

    def point(v, restart):
        scene = load_scene(scene_path, over + [f"{key}={v!r}"])
        path = point_path(outdir, len(rows), key, v)
        log.info("threshold point %d: %s = %.6g%s", len(rows), key, v, f" (from {restart})" if restart else "")
        res, problem, q, asym, wr = solve_bare(scene, path, restart)
        ref = stable[0]["edge_wrinkles"] if stable else math.inf
        held = lambda asym, wr: asym <= BARE_TOL and wr <= max(WRINKLE_GROWTH * ref, WRINKLE_TOL)  # noqa: E731
        if restart and not held(asym, wr):
            # Past the threshold the bare state is a saddle, and the rounding of a state started
            # near it can grow into wrinkles; the flat sheet keeps the lattice's symmetry longer.
            log.info("threshold point %d left the bare state (asymmetry %.2g, edge wrinkles %.2g): solving "
                     "again from the flat sheet", len(rows), asym, wr)
            res, problem, q, asym, wr = solve_bare(scene, path, None)
        bare = scene.mesh is not None or held(asym, wr)
        if not bare:
            # Not even from the flat sheet: the bare state cannot be held here (it is unstable
            # within the symmetric states, to a wrinkle of m a multiple of 6): past the threshold.
            log.warning("threshold point %d: the bare state cannot be held at %s = %g (asymmetry %.2g, edge "
                        "wrinkles %.2g): counted as past the threshold", len(rows), key, v, asym, wr)
        if res.status != "converged":
            log.warning("threshold point %d did not converge (%s): its eigenvalues are not those of a "
                        "stationary state", len(rows), res.status)
        st = check(problem, q, path, k)
        lam, m = lowest_nonaxisymmetric(st)
        g = scene.groups()
        row = {"index": len(rows), "value": v, "lowest": lam, "m": m, "status": res.status,
               "iterations": res.iterations, "asymmetry": asym, "edge_wrinkles": wr, "bare": bare,
               "file": os.path.basename(path),
               "epsilon_over_chi": g["epsilon"] / g["chi"] if 0 < g["chi"] < math.inf else math.nan,
               "delta_over_t": g["delta"] / g["thickness"] if "delta" in g and g["thickness"] > 0 else math.nan}
        rows.append(row)
        root_call(mpi, _write_rows, rows, outdir)
        log.info("threshold point %d: %s = %.6g, lowest non-axisymmetric eigenvalue %.4g (m = %d)",
                 row["index"], key, v, lam, m)
        return row, path

    unstable = None
    for v in values:
        row, path = point(v, stable[1] if stable else None)
        if math.isnan(row["lowest"]) and row["bare"]:
            raise PetsheetError(f"--threshold: no mode with m != 0 among the {k} lowest at {key} = {v:g} "
                                "(raise -k)")
        if row["bare"] and row["lowest"] >= 0:
            stable = (row, path)
            continue
        unstable = (row, path)
        break
    if stable is None:
        raise PetsheetError(f"--threshold: the bare state is unstable already at {key} = {values[0]:g}: "
                            "start the values on the stable side")
    if unstable is None:
        raise PetsheetError(f"--threshold: the bare state stays stable over {values[0]:g} .. {values[-1]:g}")

    def crossing(a, b):  # the zero of f, linear in ln p, between rows a (f >= 0) and b (f < 0)
        xa, xb = math.log(a["value"]), math.log(b["value"])
        if not b["bare"]:  # no bare-state eigenvalue at b: bisection
            return math.exp(0.5 * (xa + xb))
        fa, fb = a["lowest"] * a.get("_w", 1.0), b["lowest"] * b.get("_w", 1.0)
        return math.exp(xa + fa / (fa - fb) * (xb - xa))

    side = None
    for _ in range(max_refine):
        a, b = stable[0], unstable[0]
        if abs(math.log(a["value"] / b["value"])) < rtol:
            break
        v = crossing(a, b)
        row, path = point(v, stable[1])
        if row["bare"] and row["lowest"] >= 0:
            stable = (row, path)
            if side == "stable":  # Illinois: the end that stayed keeps half its weight
                unstable[0]["_w"] = 0.5 * unstable[0].get("_w", 1.0)
            side = "stable"
        else:
            unstable = (row, path)
            if side == "unstable":
                stable[0]["_w"] = 0.5 * stable[0].get("_w", 1.0)
            side = "unstable"
    for r in (stable[0], unstable[0]):
        r.pop("_w", None)
    a, b = stable[0], unstable[0]
    value = crossing(a, b)
    scene = load_scene(scene_path, over + [f"{key}={value!r}"])
    g = scene.groups()
    out = {"parameter": key, "value": value, "bracket": (a["value"], b["value"]), "m": b["m"], "m_stable": a["m"],
           "epsilon_over_chi": g["epsilon"] / g["chi"] if 0 < g["chi"] < math.inf else math.nan,
           "delta_over_t": g["delta"] / g["thickness"] if "delta" in g and g["thickness"] > 0 else math.nan,
           "points": rows}
    log.info("threshold: %s = %.6g (bracket %.6g .. %.6g, %d solves), epsilon/chi = %.4g (ITFT 2^-8 = %.4g), "
             "delta/t = %.4g, m = %d", key, value, a["value"], b["value"], len(rows), out["epsilon_over_chi"],
             2.0**-8, out["delta_over_t"], out["m"])
    return out


def _write_rows(rows, outdir):
    import csv

    path = os.path.join(outdir, "threshold.csv")
    tmp = path + ".tmp"
    with open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=THRESHOLD_COLUMNS, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow(r)
    os.replace(tmp, path)
