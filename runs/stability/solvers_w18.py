"""The W = 18a solver comparison of docs/notes/stability.md: Krylov-Schur on H against shift and
invert at the test scene's saddle and minimum (run from the repository root, one rank)."""
import os
import sys

from petsc4py import PETSc

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "tests"))
from conftest import solve  # noqa: E402

from petsheet.solve.eigen import analyse  # noqa: E402

text = open(os.path.join(os.path.dirname(__file__), "w18.toml")).read()
opts = PETSc.Options()
for p in (0.0, 0.01):
    res, P, q, _ = solve(text.replace("perturbation = 0.0", f"perturbation = {p}"))
    for label, extra in (("shift-invert", {}), ("Krylov-Schur on H", {"stability_st_type": "shift",
                                                                     "stability_eps_smallest_real": None})):
        for k, v in extra.items():
            opts[k] = v
        st = analyse(P, q, k=2)
        print(f"perturbation {p}: {label}: {st.method}, {st.iterations} restarts, {st.wall:.2f} s, "
              f"lowest {st.lowest:.4g}, {st.verdict}")
        for k in extra:
            del opts[k]
