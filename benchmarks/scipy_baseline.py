"""What a user would do instead: scipy's L-BFGS-B on the same energy.

    scipy_baseline.py SCENE GATOL {numpy,c} [--set k=v ...]

The energy is petsheet's own Problem on one process (numpy reference or compiled
kernel); the start is petsheet's initial state; the stopping rule is petsheet's:
stop at the first evaluation whose gradient 2-norm is <= GATOL (in units of k a),
with L-BFGS-B's history m = 10 and its own tolerances switched off.  Prints JSON.
"""
import json
import sys
import time

import numpy as np


class Done(Exception):
    pass


def main():
    scene_path, gatol, backend = sys.argv[1], float(sys.argv[2]), sys.argv[3]
    sets = [sys.argv[i + 1] for i, a in enumerate(sys.argv) if a == "--set"]
    from petsc4py import PETSc
    from scipy.optimize import minimize

    from petsheet.app import build_sheet
    from petsheet.discretize.dmesh import DistributedSheet
    from petsheet.log import setup_logging
    from petsheet.solve.problem import Problem
    from petsheet.model.scene import load_scene

    setup_logging(30, rank=0)
    s = load_scene(scene_path, sets)
    ds = DistributedSheet(build_sheet(s), PETSc.COMM_SELF)
    P = Problem(s, ds, backend=backend)
    q = P.initial_state()
    g = q.duplicate()
    tol = gatol * s.k * s.a
    state = {"n": 0, "best": None}

    def fun(z):
        q.getArray()[:] = z
        E = P.evaluate(q, g)
        ga = g.getArray().copy()
        state["n"] += 1
        gn = float(np.linalg.norm(ga))
        state["last"] = (E, gn)
        if gn <= tol:
            state["best"] = (z.copy(), E, gn)
            raise Done
        return E, ga

    z0 = q.getArray().copy()
    t0 = time.perf_counter()
    status = "converged"
    try:
        r = minimize(fun, z0, jac=True, method="L-BFGS-B",
                     options={"maxcor": 10, "maxiter": 10**7, "maxfun": 10**7, "ftol": 0.0, "gtol": 0.0})
        status = "stopped: " + str(r.message)
        E, gn = state["last"]
    except Done:
        _, E, gn = state["best"]
    wall = time.perf_counter() - t0
    print(json.dumps({"solver": f"scipy L-BFGS-B ({backend} energy)", "backend": backend, "status": status,
                      "evals": state["n"], "wall_s": wall, "energy": E, "gnorm": gn,
                      "n_vertices": ds.n_global}))


if __name__ == "__main__":
    main()
