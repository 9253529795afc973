r"""Typed results: the words and records every stage of petsheet shares.

A low-level module (it imports nothing from petsheet): the solver, the HDF5 writer,
the post-processing, the studies and the command line all speak of a run's status,
its confinement and its solver type in these Enums, and of a solve's outcome in
:class:`Result`.  The Enums are ``str``-valued: ``Status.CONVERGED == "converged"``,
``str(Status.CONVERGED) == "converged"``, and what is written to an HDF5 file's
attributes is the plain string, with the meaning it always had (``docs/hdf5.md``).

The energies are in units of :math:`k a^2`: :math:`E = E_\mathrm{strain} +
E_\mathrm{bend} + E_\mathrm{substrate} + E_\mathrm{wall}` (:class:`Energies`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum
from typing import Any, Optional

import numpy as np


class _StrEnum(str, Enum):
    """A ``str`` Enum whose ``str()`` and format are its value (on every Python version)."""

    __str__ = str.__str__
    __format__ = str.__format__

    @classmethod
    def values(cls) -> tuple:
        """Every member's value, in definition order."""
        return tuple(m.value for m in cls)


class Status(_StrEnum):
    """A result file's (and a solve's) ``status``.

    ``converged``: TAO met a tolerance; ``stopped``: a limit or a line-search halt
    (the state is kept, not a stationary point); ``diverged``: a non-finite energy
    (the last finite state is kept); ``interrupted``: a signal stopped it;
    ``running``: a checkpoint written during a solve; ``initial``: an unsolved state.
    """

    CONVERGED = "converged"
    STOPPED = "stopped"
    DIVERGED = "diverged"
    INTERRUPTED = "interrupted"
    RUNNING = "running"
    INITIAL = "initial"

    @property
    def done(self) -> bool:
        """A finished solve (converged, or stopped at a limit): a study does not redo it."""
        return self in DONE

    @property
    def resumable(self) -> bool:
        """A solve cut short whose file is its own restart (interrupted, or a checkpoint)."""
        return self in (Status.INTERRUPTED, Status.RUNNING)


#: The statuses of a finished solve.
DONE = (Status.CONVERGED, Status.STOPPED)


class Confinement(_StrEnum):
    """The scene's ``confinement``: none, a stamp (two hard shells, ``|h| <= delta``, as
    variable bounds), or penalty walls (a one-sided quadratic energy)."""

    NONE = "none"
    STAMP = "stamp"
    PENALTY = "penalty"

    @property
    def confined(self) -> bool:
        """Whether shells bound the sheet (stamp or penalty): the contact is measured."""
        return self is not Confinement.NONE


class SolverType(_StrEnum):
    """petsheet's own names for ``solver.type``; every other value is a TAO type's name.

    ``auto``: BQNLS, or the hybrid when ``solver.paper_gtol > 0``;
    ``lbfgs``: petsheet's L-BFGS (``petsheet.solve.lbfgs``, TAO type ``python``; BQNLS
    on a stamp); ``newton``: BNTR with Steihaug-Toint CG and a shifted Cholesky
    preconditioner; ``hybrid``: BQNLS down to ``solver.switch_gatol``, then ``newton``.
    """

    AUTO = "auto"
    LBFGS = "lbfgs"
    NEWTON = "newton"
    HYBRID = "hybrid"


@dataclass(frozen=True)
class Energies:
    """The energy of a state by term, in units of :math:`k a^2`.

    Attributes
    ----------
    strain, bend, substrate, wall : float
        The terms (0 for a term the scene does not have).
    total : float
        Their sum, as the solver minimised it.
    """

    strain: float = 0.0
    bend: float = 0.0
    substrate: float = 0.0
    wall: float = 0.0
    total: float = 0.0

    @classmethod
    def from_totals(cls, totals: dict) -> "Energies":
        """From the ``/energy`` attributes of a result file (or the writer's totals)."""
        return cls(**{k: float(totals.get(k, 0.0)) for k in ("strain", "bend", "substrate", "wall", "total")})


@dataclass
class Result:
    """What one solve did, and a handle on the state it reached.

    Attributes
    ----------
    status : Status
    reason : str
        TAO's converged reason (``CONVERGED_GATOL`` ...), or petsheet's
        (``CONVERGED_PAPER_GTOL``, ``DIVERGED_NONFINITE``, ``INTERRUPTED_SIGTERM``,
        ``PETSC_ERROR``).
    iterations, evaluations : int
        The minimizer's iterations and energy evaluations.
    wall_time : float
        Seconds of the solve (rank 0's clock).
    energies : Energies
        At the final state.
    paper_gradient_sum : float
        The paper's measure :math:`\\sum_\\alpha |\\nabla_\\alpha E|` at the final
        state, in units of :math:`k a`.
    gnorm : float
        TAO's gradient 2-norm at the end.
    tao_type : str
        The TAO type(s) that ran (``bqnls+bntr`` for the hybrid;
        ``python:petsheet.solve.lbfgs.LBFGS`` for petsheet's L-BFGS).
    path : str or None
        The result file written, if any.
    scene : Scene or None
        The scene solved.
    history : ndarray
        Columns iteration, energy, gradient norm, time.
    n_hessians, n_krylov : int
        Hessian assemblies and Krylov iterations (Newton types).
    """

    status: Status
    reason: str
    iterations: int
    evaluations: int
    wall_time: float
    energies: Energies = field(default_factory=Energies)
    paper_gradient_sum: float = math.nan
    gnorm: float = math.nan
    tao_type: str = ""
    path: Optional[str] = None
    scene: Any = field(default=None, repr=False)
    history: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)), repr=False)
    n_hessians: int = 0
    n_krylov: int = 0
    _state: Any = field(default=None, repr=False, compare=False)

    def __post_init__(self):
        self.status = Status(self.status)

    @property
    def converged(self) -> bool:
        """Whether TAO met a tolerance (or the paper's rule)."""
        return self.status is Status.CONVERGED

    def _need_state(self, what):
        if self._state is None:
            raise ValueError(f"{what}: this Result holds no state (it was read from a file, or released)")
        return self._state

    def save(self, path: str, xdmf: bool = False) -> str:
        """Write the solved state as a petsheet result file (collective over the solve's ranks).

        Parameters
        ----------
        path : str
            The ``.h5`` file; written atomically (a temporary name, then renamed).
        xdmf : bool
            Also write the XDMF sidecar ParaView opens.

        Returns
        -------
        str
            ``path``, which becomes the ``path`` attribute.
        """
        self._need_state("save").save(path, self, xdmf)
        self.path = path
        return path

    def positions(self, root: Optional[int] = 0) -> Optional[np.ndarray]:
        """The Cartesian positions of every vertex, in the global vertex order (collective).

        Parameters
        ----------
        root : int or None
            The rank that receives the whole array (the others get None); None
            returns this rank's own rows only (its slab of the global order).

        Returns
        -------
        (N, 3) ndarray or None
        """
        return self._need_state("positions").positions(root)

    def release(self) -> None:
        """Drop the state (its PETSc vectors and the distributed sheet); the record stays."""
        if self._state is not None:
            self._state.release()
        self._state = None
