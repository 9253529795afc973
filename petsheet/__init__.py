"""petsheet: PETSc/TAO solver for Seung--Nelson sheets on curved topography.

The data flows one way, and the tree follows it:

* :mod:`petsheet.model`: scene -> reference sheet (lattice or mesh);
* :mod:`petsheet.discretize`: the distributed sheet and the solver's chart;
* :mod:`petsheet.energy`: the terms (numpy reference and compiled kernel);
* :mod:`petsheet.solve`: problem, minimizer (TAO), the post-solve measurements, the
  eigen-solve and the escape step;
* :mod:`petsheet.io`: the HDF5 result file, restarts, the added groups, export;
* :mod:`petsheet.post`: analysis, figures and the post-processing commands.

Two leaves serve every layer: :mod:`petsheet.theory` (the bare state, ITFT, the
stamping scalings) and :mod:`petsheet.azimuth` (azimuthal bins and Fourier sums).
:mod:`petsheet.app` runs the chain for one scene, :mod:`petsheet.sweep` for a
parameter sweep, :mod:`petsheet.study` the threshold search, and :mod:`petsheet.cli`
is the command line.  Nothing imports upwards (``tests/test_imports.py``).

The Python API (:mod:`petsheet.api`), which the command line itself calls::

    import petsheet
    scene = petsheet.load_scene("runs/stamp.toml", overrides={"sheet.W": 12})
    result = petsheet.solve(scene, output="stamp.h5")   # a petsheet.Result

Its names are loaded on first use, so ``import petsheet`` does not start PETSc;
the typed records and Enums live in :mod:`petsheet.results`.
"""
#: Semantic version (CHANGELOG.md); pyproject.toml reads it from here.
__version__ = "0.4.0"

# name -> the module that defines it (imported on first access, PEP 562)
_LAZY = {
    "load_scene": "api", "analyze": "api", "stability": "api",
    "Result": "results", "Energies": "results", "Status": "results", "Confinement": "results",
    "SolverType": "results", "Analysis": "results", "Zones": "results", "Stability": "results",
    "Verdict": "results",
    "Scene": "model.scene", "PetsheetError": "errors",
}
__all__ = sorted(_LAZY)


def __getattr__(name):
    """The API's names, imported when first used."""
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'petsheet' has no attribute {name!r}")
    import importlib

    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(list(globals()) + list(_LAZY))


# ``petsheet.solve`` names both the subpackage (problem, minimizer, observables) and the
# API's :func:`petsheet.api.solve`: importing a subpackage binds its name on the parent,
# so the package itself is made callable, calling the API's function.
import types as _types

from . import solve as _solve_package  # noqa: E402  (the package's __init__ imports nothing)


class _CallableSolve(_types.ModuleType):
    def __call__(self, *args, **kwargs):
        import importlib

        return importlib.import_module(f"{__name__}.api").solve(*args, **kwargs)


_solve_package.__class__ = _CallableSolve
