"""petsheet as a library: load a scene, solve it, analyse the result.

The command line is a thin layer over these calls (``petsheet run`` is
:func:`load_scene` then :func:`solve`), so a result solved here and saved equals,
bit for bit in energy, the same scene run through ``petsheet run`` on the same
number of ranks.  Every function is collective over ``comm``: under ``mpirun``
each rank calls it alike and holds only its own part of the sheet.

Example
-------
>>> import petsheet
>>> scene = petsheet.load_scene(text, overrides={"sheet.W": 12})   # doctest: +SKIP
>>> result = petsheet.solve(scene)                                  # doctest: +SKIP
>>> result.status, result.energies.total                            # doctest: +SKIP
"""
from __future__ import annotations

import os
from typing import Mapping, Optional, Sequence, Union

from .errors import PetsheetError
from .results import Result, Stability

__all__ = ["load_scene", "solve", "analyze", "stability"]


def _override_strings(overrides) -> list:
    """``--set`` strings of a mapping ``{"section.key": value}`` (values as TOML literals), or
    of a sequence of ``"section.key=value"`` strings (taken as they are)."""
    from .model.scene import _toml_value

    if overrides is None:
        return []
    if isinstance(overrides, Mapping):
        out = []
        for key, value in overrides.items():
            try:
                out.append(f"{key}={_toml_value(value)}")
            except TypeError:
                raise PetsheetError(f"override {key!r} = {value!r}: not a TOML value") from None
        return out
    if isinstance(overrides, str):
        return [overrides]
    return list(overrides)


def _is_text(source: str) -> bool:
    """A scene document rather than a path: not a file, and holding what TOML has and paths lack."""
    return not os.path.isfile(source) and any(c in source for c in "\n=[")


def load_scene(path_or_text: Union[str, os.PathLike, None] = None,
               overrides: Union[Mapping, Sequence[str], None] = None):
    """Read and validate a scene.

    Parameters
    ----------
    path_or_text : str or path-like, optional
        A scene file, or a scene's TOML text itself; None is the embedded default
        scene (what ``petsheet run`` alone solves).
    overrides : mapping or sequence of str, optional
        Keys to set, as ``{"sheet.W": 12, "solver.gatol": 1e-7}`` or as ``--set``
        strings ``["sheet.W=12"]``; setting one form of a parameter pair (``kappa``
        or ``epsilon`` ...) replaces the other, as ``--set`` does.

    Returns
    -------
    petsheet.model.scene.Scene

    Raises
    ------
    PetsheetError
        For a scene that is not valid, with a one-line message naming the key.
    """
    from .model import scene as sc

    sets = _override_strings(overrides)
    if path_or_text is None:
        return sc.parse_scene(sc.default_scene_text(), sets, origin="default scene")
    source = os.fspath(path_or_text)
    if _is_text(source):
        return sc.parse_scene(source, sets, origin="scene text")
    return sc.load_scene(source, sets)


def _petsc_comm(comm):
    """A PETSc communicator from None (COMM_WORLD), a PETSc one or an mpi4py one."""
    from petsc4py import PETSc

    if comm is None:
        return PETSc.COMM_WORLD
    if isinstance(comm, PETSc.Comm):
        return comm
    from mpi4py import MPI

    if MPI.Comm.Compare(comm, PETSc.COMM_WORLD.tompi4py()) == MPI.IDENT:
        return PETSc.COMM_WORLD
    return PETSc.Comm(comm)


def solve(scene, comm=None, restart: Optional[str] = None, output: Optional[str] = None, *,
          backend: Optional[str] = None, force: bool = False, escape: bool = False) -> Result:
    """Minimise a scene's energy.

    Parameters
    ----------
    scene : Scene or str
        A scene (:func:`load_scene`), or what :func:`load_scene` reads.
    comm : PETSc.Comm or mpi4py communicator, optional
        The ranks that solve together (default: all, ``COMM_WORLD``).
    restart : str, optional
        An earlier result file to start from (default: the scene's ``sheet.restart``).
    output : str, optional
        The result file to write when the solve ends (checkpoints, if the scene asks
        for them, go there too).  None writes nothing: :meth:`~petsheet.results.Result.save` writes later.
    backend : {"c", "numpy"}, optional
        The energy kernel (default: the scene's).
    force : bool
        Solve even above the estimated available memory.
    escape : bool
        Push the restart state along its lowest negative Hessian mode first.

    Returns
    -------
    petsheet.results.Result
        The status, the counts, the energies; ``save(path)`` and ``positions()`` reach
        the state.

    Raises
    ------
    PetsheetError
        For bad input (the TAO type, the output path, the memory, the restart file).
    """
    from .app import run_scene

    if not hasattr(scene, "solver"):
        scene = load_scene(scene)
    return run_scene(scene, comm=_petsc_comm(comm), output=output, restart=restart, backend=backend,
                     write=output is not None, force=force, escape=escape)


def _mpi_comm(comm):
    """An mpi4py communicator from None (COMM_WORLD), an mpi4py one or a PETSc one."""
    from mpi4py import MPI

    if comm is None:
        return MPI.COMM_WORLD
    return comm.tompi4py() if hasattr(comm, "tompi4py") else comm


def _path_of(result_or_path, what: str) -> str:
    if isinstance(result_or_path, Result):
        if result_or_path.path is None:
            raise PetsheetError(f"{what}: the result was not written: save it first (Result.save(path))")
        return result_or_path.path
    return os.fspath(result_or_path)


def analyze(result_or_path, comm=None):
    """The paper's observables of a result against theory (collective; each rank reads its slab).

    Parameters
    ----------
    result_or_path : petsheet.results.Result or str
        A solved :class:`~petsheet.results.Result` that was written (``output=`` or ``save``), or a
        result file.
    comm : mpi4py or PETSc communicator, optional
        The ranks that share the work (default: all).

    Returns
    -------
    petsheet.results.Analysis
        L_over_W, m_edge, lambda_edge, the stress and wrinkle profiles, the energies
        against ITFT, the stamp's zones.  ``petsheet analyze`` stores its
        ``to_dict()`` as ``/analysis`` and prints it with ``--json``.
    """
    from .post.analysis import analyze as measure, load

    mpi = _mpi_comm(comm)
    path = _path_of(result_or_path, "analyze")
    return measure(load(path, mpi if mpi.size > 1 else None))


def stability(result_or_path, k: int = 6, comm=None, plots: Optional[str] = None) -> Stability:
    """The lowest Hessian eigenpairs of a state: a minimum or a saddle (collective).

    A :class:`~petsheet.results.Result` still holding its state is analysed in memory; a result file is
    read back distributed (no rank holds the whole sheet).  When there is a file, the
    eigenpairs and modes are stored in its ``/stability`` group, as ``petsheet
    stability`` does.

    Parameters
    ----------
    result_or_path : petsheet.results.Result or str
    k : int
        Non-rigid eigenpairs wanted (>= 1).
    comm : PETSc.Comm or mpi4py communicator, optional
        For a file: the ranks that share the work (default: all).
    plots : str, optional
        A directory for top views of the lowest modes.

    Returns
    -------
    petsheet.results.Stability
        Eigenvalues, rigid flags, azimuthal numbers and the verdict (an Enum).
    """
    from .post import commands

    if k < 1:
        raise PetsheetError(f"-k {k}: must be >= 1")
    if isinstance(result_or_path, Result) and result_or_path._state is not None:
        st, status = result_or_path._state, str(result_or_path.status)
        return Stability.of(commands.check(st.problem, st.q, result_or_path.path, k, plots, status=status),
                            result_or_path.path, status)
    path = _path_of(result_or_path, "stability")
    pc = _petsc_comm(comm)
    _, status = commands.stored_scene(path, pc)
    return Stability.of(commands.stability(path, k, pc, plots), path, status)
