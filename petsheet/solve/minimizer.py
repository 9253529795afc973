r"""The minimizer: a thin wrapper around TAO, and nothing else.

Settings become a table of PETSc options (:func:`solver_options`), in force for the
TAO's set-up and its whole solve and removed afterwards
(:class:`~petsheet.solve.options.OptionsManager`); whatever the command line
already set wins (Firedrake's rule), so plain ``-tao_type``, ``-tao_gatol``,
``-tao_monitor`` ... work as everywhere in PETSc, and options that no solver
read are reported as a warning.  The TAO reads them under its own prefix, ``sheet_``
(a hybrid's stages ``sheet_qn_`` and ``sheet_newton_``): the plain spellings reach it
through the manager, the prefixed ones (``-sheet_newton_tao_max_it``) only that TAO.  The
default (``solver.type = "auto"``) is petsheet's own L-BFGS (``"lbfgs"``, TAO type
``python``: :mod:`petsheet.solve.lbfgs`, run by TAO with its line search, monitors and
tests), whose iteration makes three fused passes over the stored pairs where BQNLS makes
about 50 vector operations; a stamp, whose bounds it does not take, gets BQNLS.  Either has
an LMVM history of 7 (as many iterations as 10, each cheaper: docs/notes/performance.md)
and the initial-Hessian scaling chosen by tolerance (diagonal down to gatol 5e-8, scalar
below; measured, see :func:`lmvm_scale_type`), with iteration and
evaluation limits high enough that a real run is not cut off at PETSc's defaults (50
iterations for the BNK family).  The BNK types' active-set estimate is off
(``-tao_bnk_as_type none``): one LMVM application per iteration instead of two, the same
iterates without bounds and as many iterations on a stamp (measured).

The TAO types that use a Hessian (BNTR, BNLS, BNTL, NLS, NTR, NTL, TRON) get the
exact one of :mod:`petsheet.energy.hessian`, assembled at every Newton step.
``solver.type = "newton"`` is BNTR with Steihaug-Toint CG preconditioned by a sparse
Cholesky factorization (MUMPS) of the Hessian, shifted until the factor is positive
definite (:mod:`petsheet.solve.newton`; the Hessian is indefinite while a sheet
wrinkles); ``"hybrid"`` runs the L-BFGS (BQNLS on a stamp) down to ``solver.switch_gatol`` and then that
Newton configuration, with at most 300 Krylov iterations per step.  Measurements:
docs/notes/newton.md.

The paper's stopping rule can be switched on (``solver.paper_gtol = 5e-7`` is the
paper's value, :data:`PAPER_GTOL`): stop when

.. math::  \sum_\alpha |\nabla_\alpha E| < \tau\,k a,

the sum over vertices of the Euclidean norm of each vertex's *Cartesian* gradient
(the paper's derivative), :math:`\nabla_\alpha E = J_\alpha^{-T} \partial E/\partial q_\alpha`
with the chart's Jacobian :math:`J = \partial x/\partial q` (:func:`cartesian_gradient`).
On a stamp the gradient is the projected one: at a vertex on a shell whose gradient
pushes into it, the shell's reaction cancels the radial part (the shell's normal is
the radial direction, the chart's :math:`h`), and the tangential rest counts.  With the
rule on, TAO's own gradient tolerances are off unless the command line sets them, so
the run stops by the paper's rule (or a limit).  The monitor computes the sum (a pass over
the state) only where the rule can be met, :math:`|g|_2 < c\,\tau k a` with the chart's bound
:math:`c` (:meth:`Minimizer._chart_bound`), and for log lines and checkpoints.  Whether on or not, the sum is computed
at the final state of every solve and reported (``Result.paper_gsum``, the HDF5 root
attribute ``paper_gradient_sum``, the final log line).
"""
from __future__ import annotations

import dataclasses
import math
import re
import signal
import time
from dataclasses import dataclass, field

import numpy as np
from petsc4py import PETSc

from ..discretize.chart import Chart
from ..errors import PetsheetError
from ..log import get_logger
from ..results import SolverType, Status
from .newton import InertiaShift, factor_options, shift_unit
from .lbfgs import DEFAULT_HISTORY as LBFGS_HISTORY, LBFGS_CLASS, LBFGS_PREFIX
from .options import HYBRID_PREFIXES, SHEET_PREFIX, OptionsManager, spellings
from .problem import Problem

from mpi4py import MPI

_MAX = MPI.MAX


def petsc_message(exc: Exception) -> str:
    """The last, most specific line of a PETSc error, as one line."""
    lines = [ln.strip().lstrip("[0]").strip() for ln in str(exc).splitlines() if ln.strip()]
    return lines[-1] if lines else str(exc)

log = get_logger(__name__)

_REASONS = {getattr(PETSc.TAO.Reason, n): n for n in dir(PETSc.TAO.Reason) if n.isupper()}
# (the first name of an aliased code wins: CONVERGED_ITERATING, not ITERATING)
_KSP_REASONS = {getattr(PETSc.KSP.ConvergedReason, n): n
                for n in reversed(dir(PETSc.KSP.ConvergedReason)) if n.isupper()}
# "python" is petsheet's own L-BFGS (solve.lbfgs) run by TAO.
QUASI_NEWTON = ("bqnls", "blmvm", "lmvm", "bqnktr", "bqnktl", "bqnkls", "python")
# The BNK types' Bertsekas active-set estimate applies the LMVM matrix a second time per
# iteration, so it is off (-tao_bnk_as_type none; "bertsekas" puts it back).  Without bounds
# its active set is empty: the same iterates.  On a stamp it did not pay for itself
# (benchmarks/run.py's "floor" and "to_gatol": 13,788 iterations to gatol 1e-6 over seven
# stamps of W = 40-100a with it, 13,821 without, each 17-24 % cheaper; the energies agree
# to 3e-7).
ACTIVE_SET_TYPES = ("bqnls", "bqnkls", "bqnktr", "bqnktl")
# ``solver.type = "lbfgs"``: petsheet's L-BFGS (solve.lbfgs), a TAO of type python.
LBFGS_ALIAS = SolverType.LBFGS
# TAO types that call the Hessian: they get petsheet's exact, assembled one.
NEWTON_TYPES = ("bnls", "bntr", "bntl", "nls", "ntr", "ntl", "tron")
# ``solver.type = "newton"``: petsheet's measured-best Newton-Krylov configuration
# (docs/notes/newton.md).  Each option is a default: the command line and solver.options win.
NEWTON_ALIAS = SolverType.NEWTON
# ``solver.type = "hybrid"``: the L-BFGS (BQNLS on a stamp) down to ``solver.switch_gatol``, then "newton".
HYBRID = SolverType.HYBRID
HYBRID_NEWTON_OPTIONS = {"tao_bnk_ksp_max_it": 300}
# The paper's stopping threshold: sum over vertices of |dE/dx| below 5e-7 k a.
PAPER_GTOL = 5e-7
# PETSc's error on a non-finite objective or gradient, in its 3.18 and its 3.25+ wording.
NONFINITE_ERROR = re.compile(r"\b(inf|infinity) or nan\b", re.IGNORECASE)
NEWTON_OPTIONS = {
    "tao_type": "bntr",
    "tao_bnk_ksp_type": "stcg",
    **factor_options("tao_bnk_"),  # MUMPS Cholesky of H + sigma I (block-Jacobi ICC without MUMPS)
}


_BLOCK = 8192  # vertices per block of Minimizer.paper_gradient_sum


def _lib():
    """libpetsc through ctypes (None where it cannot be found)."""
    from ..energy.hessian import libpetsc

    return libpetsc()


def tao_name(tao) -> str:
    """A TAO's type as results record it; a python TAO with its context's class
    (``python:petsheet.solve.lbfgs.LBFGS``)."""
    t = tao.getType()
    if t == "python":
        try:
            return f"python:{tao.getPythonType()}"
        except (PETSc.Error, AttributeError):
            pass
    return t


def reason_name(code: int) -> str:
    """TAO's converged reason as text (``CONVERGED_GATOL`` ...)."""
    return _REASONS.get(int(code), str(int(code)))


def status_of(code: int) -> Status:
    """Converged, diverged (NaN) or stopped (limits, line-search failure), from TAO's reason."""
    if code > 0:
        return Status.CONVERGED
    if code == PETSc.TAO.Reason.DIVERGED_NAN:
        return Status.DIVERGED
    return Status.STOPPED


TAO_TYPES = sorted(getattr(PETSc.TAO.Type, n) for n in dir(PETSc.TAO.Type) if n.isupper())
SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

# TAO types that cannot minimise a sheet's energy as petsheet poses it (PETSc 3.18),
# with the reason the refusal gives; every other type runs.  Measured on the
# default scene: each of these crashes, aborts or returns a meaningless state.
REFUSED = {t: "solves bound-constrained quadratic programs; a sheet's energy is not quadratic"
           for t in ("gpcg", "bqpip")}
REFUSED.update({t: "solves least-squares problems (residuals and their Jacobian), not an energy minimisation"
                for t in ("brgn", "pounders")})
REFUSED.update({t: "solves constrained problems (constraint functions), which a sheet does not have"
                for t in ("ipm", "pdipm", "almm", "lcl")})
REFUSED.update({t: "solves complementarity problems (a constraint function), not an energy minimisation"
                for t in ("ssils", "ssfls", "asils", "asfls")})
REFUSED.update({
    "admm": "splits the objective into two user functions, which a sheet energy is not",
    "shell": "runs a user-supplied solve routine, which petsheet does not have",
    "bmrm": "is a bundle method for regularised risk; on a sheet energy it stops at once, unsolved",
    "owlqn": "is for L1-regularised problems; on a sheet energy its iterates climb without bound",
})
# Types that take variable bounds; an unbounded type has a bounded twin or is refused
# for a stamp (TAO would silently ignore the bounds).
TAKES_BOUNDS = ("blmvm", "bqnls", "bncg", "bqnkls", "bqnktl", "bqnktr", "bnls", "bntr", "bntl", "tron",
                "gpcg", "bqpip")
BOUNDED_TWIN = {"lmvm": "blmvm", "cg": "bncg", "nls": "bnls", "ntr": "bntr", "ntl": "bntl", "python": "bqnls"}
WORKING = [t for t in TAO_TYPES if t not in REFUSED]


def stage_prefixes(settings) -> tuple:
    """The options prefixes of the TAOs a solve of ``settings`` creates, stage by stage (:mod:`.options`)."""
    return HYBRID_PREFIXES if settings.type == HYBRID else (SHEET_PREFIX,)


def chosen_tao_type(settings, prefix: str | None = None) -> str:
    """The TAO type asked for: the command line's (its most specific spelling for the stage's
    ``prefix``, the first stage's by default: :func:`~.options.spellings`), else
    ``solver.options``', else ``solver.type``."""
    opts = PETSc.Options()
    prefix = stage_prefixes(settings)[0] if prefix is None else prefix
    for key in spellings("tao_type", prefix):
        if opts.hasName(key):
            return opts.getString(key)
    table = {key.lstrip("-"): value for key, value in settings.options.items()}
    # The aliases: "newton" is its TAO type; "hybrid" starts as a quasi-Newton (its Newton stage
    # is resolved as "newton" when it is created).
    alias = {NEWTON_ALIAS: NEWTON_OPTIONS["tao_type"], HYBRID: "bqnls", LBFGS_ALIAS: "python"}
    return str(table.get("tao_type", alias.get(settings.type, settings.type)))


def resolve_tao_type(settings, bounded: bool, prefix: str | None = None):
    """The TAO type to run, and a note when it differs from the one asked for.

    Parameters
    ----------
    settings : SolverSettings
    bounded : bool
        Whether the problem has variable bounds (a stamp).
    prefix : str, optional
        The TAO's options prefix (:func:`stage_prefixes`; the first stage's by default).

    Returns
    -------
    (str, str or None)
        The type, and the note to log when an unbounded type was mapped to its
        bounded twin.

    Raises
    ------
    PetsheetError
        For a name that is not a TAO type, a type that cannot minimise a sheet
        energy, or an unbounded type without a bounded twin on a bounded problem.
    """
    asked = chosen_tao_type(settings, prefix)
    usable = ", ".join(WORKING)
    if asked not in TAO_TYPES:
        raise PetsheetError(f"-tao_type / solver.type {asked!r} is not a TAO type (petsheet runs: {usable})")
    if asked in REFUSED:
        raise PetsheetError(f"-tao_type / solver.type {asked!r} {REFUSED[asked]} (petsheet runs: {usable})")
    if not bounded or asked in TAKES_BOUNDS:
        return asked, None
    twin = BOUNDED_TWIN.get(asked)
    if twin is None:
        ok = ", ".join(t for t in WORKING if t in TAKES_BOUNDS)
        raise PetsheetError(f"-tao_type / solver.type {asked!r} cannot take the stamp's bounds "
                            f"(|h| <= delta): use one that does ({ok})")
    return twin, f"TAO type '{asked}' ignores variable bounds: the stamp is solved with its bounded twin '{twin}'"


def cartesian_gradient(R: float, q: np.ndarray, gq: np.ndarray) -> np.ndarray:
    r"""The Cartesian gradient :math:`J^{-T} g_q` per vertex of the sphere's chart of radius ``R``
    (:meth:`petsheet.discretize.chart.Chart.cartesian_gradient`; a solve uses its own chart's)."""
    return Chart(R, compiled=False).cartesian_gradient(q, gq)


@dataclass
class Result:
    """What a solve did: status, TAO's reason, counts and the history."""

    status: Status
    reason: str
    iterations: int
    n_evals: int
    wall: float
    energy: float
    gnorm: float
    history: np.ndarray = field(repr=False)  # columns: iteration, energy, gnorm, time
    n_hessians: int = 0  # Hessian assemblies (Newton types)
    n_krylov: int = 0  # Krylov iterations, all solves (Newton types)
    unused_options: list = field(default_factory=list)  # inserted options no PETSc object read
    paper_gsum: float = math.nan  # the paper's measure at the final state: sum_alpha |dE/dx_alpha|, k a


# Measured (docs/notes/performance.md): PETSc's diagonal J0 scaling reaches
# gatol 1e-6 in 3.5-4.5x fewer iterations than scalar scaling on wrinkling sheets, but
# below ~1e-7 its line searches grow long (64,091 evaluations for 11,214 iterations
# at 1e-8 on the default scene, against 18,760 with scalar): so "auto" picks by tolerance.
AUTO_SCALAR_BELOW = 5e-8


# PETSc's LMVM types keep history 10: on stamps (BQNLS) 7 took 7 % more iterations
# (docs/notes/performance.md).
LMVM_HISTORY = 10


def lmvm_history(settings, ttype: str) -> int:
    """The LMVM history size of the TAO type ``ttype``: the scene's, or for 0 the measured
    default (petsheet's L-BFGS, TAO type ``python``: :data:`LBFGS_HISTORY`; PETSc's own
    LMVM types: :data:`LMVM_HISTORY`)."""
    if settings.history > 0:
        return settings.history
    return LBFGS_HISTORY if ttype == "python" else LMVM_HISTORY


def lmvm_scale_type(settings) -> str:
    """The LMVM initial-Hessian scaling: the scene's choice, or by tolerance for "auto"."""
    if settings.scale_type != "auto":
        return settings.scale_type
    return "scalar" if 0 < settings.gatol < AUTO_SCALAR_BELOW else "diagonal"


def stray_solver_options() -> list:
    """Unprefixed KSP and PC options in the database that no object has read.

    Every KSP and PC petsheet makes has a prefix (TAO's Newton types ``sheet_tao_bnk_``,
    ``sheet_tao_nls_``, ...; stability ``stability_st_``), so ``-ksp_type`` or ``-pc_type``
    alone reaches none of them: said once the solve ends, not silently dropped.
    """
    from .options import option_used

    keys = [k for k in PETSc.Options().getAll() if k.startswith(("ksp_", "pc_"))]
    return sorted(k for k in keys if option_used(k) is False)


def lmvm_prefix(ttype: str) -> str:
    """The options prefix of the LMVM matrix of a quasi-Newton TAO type.

    PETSc 3.18 (checked with ``-tao_view`` and ``-options_left``): the BQNK family
    (bqnkls, bqnktr, bqnktl) shares ``tao_bqnk_``; bqnls, blmvm and lmvm use their own
    name.  A prefix no object reads is caught by the unused-options warning.
    """
    if ttype == "python":
        return LBFGS_PREFIX
    return "tao_bqnk_" if ttype.startswith("bqnk") else f"tao_{ttype}_"


def solver_options(settings, k: float = 1.0, a: float = 1.0, ttype: str | None = None) -> dict:
    """The PETSc options of one TAO stage: petsheet's defaults, then ``solver.options``.

    ``tao_type`` is the type :func:`resolve_tao_type` chose (``ttype``); the command
    line wins over every other key (:class:`~petsheet.solve.options.OptionsManager`).
    """
    ttype = ttype or chosen_tao_type(settings)
    table = {}
    if settings.type == NEWTON_ALIAS:  # the measured-best Newton-Krylov options, as defaults
        table.update({key: v for key, v in NEWTON_OPTIONS.items() if key != "tao_type"})
    ka = k * a  # gradient tolerances are given in units of k a
    # With the paper's rule on, it alone stops the run: TAO's norms are off (the command
    # line may still set them).
    norms = settings.paper_gtol <= 0
    table.update({"tao_gatol": settings.gatol * ka if norms else 0.0,
                  "tao_grtol": settings.grtol if norms else 0.0,
                  "tao_gttol": settings.gttol if norms else 0.0,
                  "tao_max_it": settings.max_it, "tao_max_funcs": settings.max_funcs})
    if ttype in QUASI_NEWTON:
        # PETSc >= 3.10 names the history size "hist_size" (older: num_vecs).
        pre = lmvm_prefix(ttype)
        table[pre + "mat_lmvm_hist_size"] = lmvm_history(settings, ttype)
        if not ttype.startswith("bqnk"):  # the BQNK family's default matrix, SR1, has no J0 scaling
            table[pre + "mat_lmvm_scale_type"] = lmvm_scale_type(settings)
    if ttype in ACTIVE_SET_TYPES:
        table["tao_bnk_as_type"] = "none"
    if ttype == "python":
        table["tao_python_type"] = LBFGS_CLASS
    table.update({key.lstrip("-"): value for key, value in settings.options.items()})
    table["tao_type"] = ttype
    return table


class Minimizer:
    """TAO on a :class:`~petsheet.solve.problem.Problem`.

    Parameters
    ----------
    problem : Problem
    settings : SolverSettings
    """

    def __init__(self, problem: Problem, settings, handlers=()):
        self.problem, self.settings = problem, settings
        self.handlers = list(handlers)  # solve.handlers.Handler: checkpoints and the like, on cadences
        ds = problem.ds
        s = problem.scene
        self.paper_tol = settings.paper_gtol * s.k * s.a
        self.g = ds.create_global()
        b = problem.bounds()
        self.lb, self.ub = b if b is not None else (None, None)
        self.hessian = None
        self.shift = None  # solve.newton.InertiaShift, for pc_matrix = shifted
        self._ksp_max_it = {}  # KSP handle -> its own cap, restored after a capped solve
        self._n_seen = 0  # Krylov records already passed to the shift
        self.n_krylov = self.n_hessians = 0
        self.managers = []  # one OptionsManager per stage, in force for its set-up and solve
        # Newton types: one row per Krylov solve [iterations, KSP reason, step norm |d|, factor age]
        # (|d| equals the trust-region radius when the reason is CONVERGED_STEP_LENGTH),
        # and the trust-region radius at every iteration (iteration, radius).
        self.krylov_solves = []
        self.radius_history = []
        self._post_solve = []  # the ctypes post-solve callbacks (solve.minimizer._watch_krylov)
        if settings.type == HYBRID:
            # Quasi-Newton down to switch_gatol, then Newton: each stage is its own TAO.
            # The switch is TAO's gatol even when the paper's rule is on (the monitor checks the
            # rule in both stages).  Under the rule the scene's gatol stops nothing (TAO's gatol
            # is off), so it does not move the switch either: Newton from |g| = 1e-5 instead of
            # 1e-6 took 86 steps for the paper's scene (docs/notes/newton.md), from 1e-6 a few.
            # The quasi-Newton stage is petsheet's L-BFGS, or BQNLS where bounds need it.
            switch = settings.switch_gatol if self.paper_tol > 0 else max(settings.switch_gatol, settings.gatol)
            first = dataclasses.replace(settings, type="bqnls" if self.lb is not None else LBFGS_ALIAS.value,
                                        gatol=switch, paper_gtol=0.0)
            self.stages = [self._create_tao(first, HYBRID_PREFIXES[0])]
            if settings.gatol < settings.switch_gatol or self.paper_tol > 0:
                # Inexact Newton steps: capping STCG turned the W = 100a end phase from a
                # loss against BQNLS into a tie (docs/notes/newton.md).  The scene's options win.
                opts = {**HYBRID_NEWTON_OPTIONS, **settings.options}
                # newton_max_it caps the polish alone: in a soft landscape (a stamp near
                # detachment) the Newton stage can creep for hundreds of steps.
                self.stages.append(self._create_tao(dataclasses.replace(
                    settings, type=NEWTON_ALIAS, options=opts, max_it=settings.newton_max_it or settings.max_it),
                    HYBRID_PREFIXES[1]))
        else:
            self.stages = [self._create_tao(settings)]
        self.ttype = "+".join(tao_name(t) for t in self.stages)
        self.tao = self.stages[-1]
        self.history = []
        self.paper_history = []  # (iteration, sum_alpha |dE/dx_alpha|, time) while the rule is on
        self.paper_met = False
        self.status_override = None
        self.petsc_error = None  # the message, when PETSc raised inside the solve
        self._signal = 0
        self._it0 = 0  # iterations of the stages before the running one
        self._last_good = ds.create_global()
        self._t0 = time.perf_counter()
        self._next_log = 0.0

    def _create_tao(self, settings, prefix: str = SHEET_PREFIX) -> PETSc.TAO:
        """A TAO for ``settings`` reading its options under ``prefix``, with the problem's
        callbacks (and Hessian for Newton types).

        The type is resolved first (:func:`resolve_tao_type`): a type that cannot
        minimise a sheet is refused in one line, an unbounded one runs as its bounded
        twin on a stamp (and says so)."""
        s = self.problem.scene
        ttype, note = resolve_tao_type(settings, self.lb is not None, prefix)
        if note:
            log.warning("%s", note)
        manager = OptionsManager(solver_options(settings, s.k, s.a, ttype),
                                 forced=("tao_type",), prefix=prefix)
        self.managers.append(manager)
        tao = PETSc.TAO().create(comm=self.problem.ds.comm)
        tao.setOptionsPrefix(prefix)  # before the type: its sub-objects take it when created
        tao.setType(ttype)
        tao.setObjectiveGradient(self._objgrad, self.g)
        if self.lb is not None:
            tao.setVariableBounds((self.lb, self.ub))
        if ttype in NEWTON_TYPES:
            if self.hessian is None:
                from ..energy.hessian import Hessian

                self.hessian = Hessian(self.problem)
                # The preconditioner's matrix (docs/notes/newton.md): by default the Hessian shifted
                # until its factor is positive definite (solve.newton); or the Hessian itself;
                # or its positive semi-definite Gauss-Newton part.
                pm = "shifted" if settings.pc_matrix == "auto" else settings.pc_matrix
                self.pmat = self.hessian.mat if pm == "hessian" else self.hessian.gauss_newton_matrix()
                if pm == "shifted":
                    # A factor serves several steps only in BNTR without bounds (solve.newton).
                    every = settings.refactor_every if ttype == "bntr" and self.lb is None else 1
                    if every != settings.refactor_every:
                        log.info("solver.refactor_every = %d applies to bntr without bounds: "
                                 "one factorization per Newton step here", settings.refactor_every)
                    self.shift = InertiaShift(shift_unit(s), refactor_every=every)
            tao.setHessian(self._hessian, self.hessian.mat, self.pmat)
            self._watch_krylov(tao.getKSP())
        tao.setMonitor(self._monitor)
        # The options are in force again for the solve (Minimizer.solve): TAO, KSP and PC
        # read some of them only there (viewers, block Jacobi's sub-solver options).
        with manager.inserted():
            try:
                tao.setFromOptions()
            except PETSc.Error as exc:
                raise PetsheetError(f"bad PETSc option: {petsc_message(exc)}") from None
        return tao

    def _objgrad(self, tao, x, g):
        return self.problem.evaluate(x, g)

    def _hessian(self, tao, x, H, P):
        self.n_hessians += 1
        self.hessian.assemble(x, H)
        if self.shift is not None:
            # The Krylov solves since the last call (BNTR re-solves after a rejected step) set
            # the shift of the preconditioner's matrix, and whether the old factor serves
            # another step (P left untouched).
            fresh = self.shift.refresh(self.krylov_solves[self._n_seen:])
            self._n_seen = len(self.krylov_solves)
            if fresh:
                self.shift.apply(H, P, self.shift.sigma)
            if self.shift.refactor_every > 1:
                # With an old factor a solve is capped at krylov_limit (STCG then returns its
                # last iterate, still a descent step): one more iteration costs as much as
                # 1/20 of a factorization (docs/notes/newton.md), and the next step refactors.
                ksp = tao.getKSP()
                own = self._ksp_max_it.get(ksp.handle)
                if own is None:  # this KSP's cap before petsheet touched it (the user's, or PETSc's)
                    own = self._ksp_max_it[ksp.handle] = ksp.getTolerances()[3]
                    self.shift.krylov_limit = min(self.shift.krylov_limit, own)
                ksp.setTolerances(max_it=own if fresh else self.shift.krylov_limit)
        elif P.handle != H.handle:
            self.hessian.assemble(x, P, gauss_newton=True)
        if self.settings.near_null and tao.getKSP().getPC().getType() == "gamg":
            self.hessian.set_near_null_space(x, mats=(P,))

    def _watch_krylov(self, ksp: PETSc.KSP):
        """Record every Krylov solve of ``ksp`` (``KSPSetPostSolve``, through ctypes).

        A monitor would miss a solve that stops before its first iteration (STCG with an
        indefinite preconditioner), and a trust-region CG that stops at its first
        iteration does not call it again, so the record is taken after each solve.
        """
        lib = _lib()
        if lib is None:
            log.warning("libpetsc not found: Krylov solves are not recorded")
            return
        import ctypes

        proto = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p)

        def post(_k, _b, _x, _ctx):
            try:
                self._record_krylov(ksp)
            except Exception:  # never raise through C; the record is diagnostic
                pass
            return 0

        self._post_solve.append(proto(post))  # the callback must live as long as the KSP
        lib.KSPSetPostSolve(ctypes.c_void_p(ksp.handle), self._post_solve[-1], None)

    def _record_krylov(self, ksp: PETSc.KSP):
        """One row of :attr:`krylov_solves`: iterations, reason, step norm ``|d|`` (``KSPCGGetNormD``),
        and the age of the preconditioner's factor in Newton steps (0: built for this step;
        None without the shifted preconditioner)."""
        its = int(ksp.getIterationNumber())
        code = int(ksp.getConvergedReason())
        reason = _KSP_REASONS.get(code, str(code))
        d = math.nan
        lib = _lib()
        if lib is not None and ksp.getType() in ("stcg", "gltr", "nash"):
            import ctypes

            cd = ctypes.c_double(math.nan)
            lib.KSPCGGetNormD(ctypes.c_void_p(ksp.handle), ctypes.byref(cd))
            d = cd.value
        self.n_krylov += its
        self.krylov_solves.append([its, reason, d, self.shift.age if self.shift is not None else None])

    def _trust_radius(self, tao) -> float:
        """TAO's current trust-region radius (``TaoGetCurrentTrustRegionRadius``), NaN if unknown."""
        lib = _lib()
        if lib is None:
            return math.nan
        import ctypes

        r = ctypes.c_double(math.nan)
        lib.TaoGetCurrentTrustRegionRadius(ctypes.c_void_p(tao.handle), ctypes.byref(r))
        return r.value

    def paper_gradient_sum(self, x: PETSc.Vec, g: PETSc.Vec) -> float:
        """The paper's measure, sum over vertices of the Cartesian |dE/dx| (projected on a stamp).

        ``g`` is the gradient in solver coordinates at ``x``.  On a stamp the radial
        (``h``) component is dropped where a vertex sits on a shell and the gradient
        pushes into it (PETSc's bound projection, ``VecBoundGradientProjection``).
        """
        xall = x.getArray(readonly=True).reshape(-1, 3)
        gall = g.getArray(readonly=True).reshape(-1, 3)
        bounds = None
        if self.lb is not None:
            bounds = (self.lb.getArray(readonly=True).reshape(-1, 3), self.ub.getArray(readonly=True).reshape(-1, 3))
        local = 0.0
        # In blocks of vertices: the temporaries of a whole sheet would raise the solve's
        # peak memory by ~100 B per vertex (measured at W = 300a), more than BQNLS's vectors.
        for i in range(0, len(xall), _BLOCK):
            xa, ga = xall[i:i + _BLOCK], gall[i:i + _BLOCK].copy()
            if bounds is not None:
                lo, hi = bounds[0][i:i + _BLOCK], bounds[1][i:i + _BLOCK]
                ga[(xa <= lo) & (ga > 0)] = 0.0
                ga[(xa >= hi) & (ga < 0)] = 0.0
            G = self.problem.chart.cartesian_gradient(xa, ga)
            local += float(np.sqrt((G * G).sum(axis=1)).sum())
        return self.problem.ds.mpi.allreduce(local)

    def _height_max(self, x: PETSc.Vec) -> float:
        """The largest height h of the owned vertices (-inf without any)."""
        h = x.getArray(readonly=True)[2::3]
        return float(h.max()) if len(h) else -math.inf

    def _chart_bound(self, hmax: float) -> float:
        r"""A bound :math:`c` with :math:`\sum_\alpha |\nabla_\alpha E| \ge |g|_2 / c`.

        Per vertex the pull-back gives :math:`g_h = \hat n\cdot G` and
        :math:`(g_u, g_v) = \frac{R+h}{s}(T_x, T_y)` with :math:`T \perp \hat n`, so
        :math:`|g_\alpha| \le c_\alpha |G_\alpha|`, :math:`c_\alpha = \max(1, (R+h_\alpha)/s_\alpha)
        \le 1 + \max(h_\alpha, 0)/R` (:math:`s \ge R`); then
        :math:`\sum_\alpha |G_\alpha| \ge \sum_\alpha |g_\alpha| / c \ge |g|_2 / c`.  While
        :math:`|g|_2 \ge c\,\tau k a` the paper's rule cannot be met, and its sum is not computed.
        """
        R = self.problem.scene.R
        return 1.0 if math.isinf(R) else 1.0 + max(hmax, 0.0) / R

    def _monitor(self, tao):
        it = tao.getIterationNumber() + self._it0
        f, gnorm, _ = tao.getSolutionNorm()
        t = time.perf_counter() - self._t0
        x = tao.getSolution()
        st = self.settings
        mpi = self.problem.ds.mpi
        finite = math.isfinite(f) and math.isfinite(gnorm)
        # The first call, not iteration 0: some types call the monitor again before iterating.
        log_now = len(self.history) == 0 or (it > 0 and it % st.monitor_every == 0) or t >= self._next_log
        # One small reduction per iteration keeps every rank's decision identical (elementwise
        # maxima: the signal, a non-finite value, the log line, each handler, and the largest
        # height h over the sheet for the paper's rule).
        hmax = self._height_max(x) if self.paper_tol > 0 else 0.0
        local = np.array([self._signal, int(not finite), int(log_now), hmax]
                         + [int(h.due(it, t)) for h in self.handlers], dtype=float)
        flags = np.empty_like(local)
        mpi.Allreduce(local, flags, op=_MAX)
        sig, log_now, hmax, due = int(flags[0]), bool(flags[2]), float(flags[3]), flags[4:] > 0
        if flags[1]:
            # A non-finite energy at an accepted point: the end of solve() puts the last finite
            # state back (not here: newer PETSc locks the solution read-only during monitors).
            self.status_override = Status.DIVERGED
            self._nonfinite_message(it)
            tao.setConvergedReason(PETSc.TAO.Reason.DIVERGED_USER)
            return
        x.copy(self._last_good)
        self.problem.accept(f)
        self.history.append((it, f, gnorm, t))
        if self.hessian is not None and tao.getType() in NEWTON_TYPES:
            self.radius_history.append((it, self._trust_radius(tao)))
        sg = math.nan
        if self.paper_tol > 0 and (gnorm < self.paper_tol * self._chart_bound(hmax) or log_now or due.any()):
            # TAO's gradient at the accepted point (projected by TAO on a stamp); computed where
            # the rule can be met, and for the log line and a checkpoint.
            sg = self.paper_gradient_sum(x, tao.getGradient()[0])
            self.paper_history.append((it, sg, t))
        if log_now:
            self._next_log = t + st.monitor_seconds
            log.info("it %7d  E = %.12e  |g| = %.3e  evals %7d  %8.1f s%s%s",
                     it, f, gnorm, self.problem.n_evals, t,
                     f"  hessians {self.n_hessians}  krylov {self.n_krylov}"
                     if self.hessian is not None else "",
                     f"  sum|dE/dx| = {sg / (self.paper_tol / st.paper_gtol):.3e} k a" if sg == sg else "")
        if sig:
            self.status_override = Status.INTERRUPTED
            name = signal.Signals(sig).name
            log.warning("%s received at iteration %d: writing a checkpoint and stopping", name, it)
            tao.setConvergedReason(PETSc.TAO.Reason.DIVERGED_USER)
            return
        for h, now in zip(self.handlers, due):
            if now:
                h.run(x, it, t)
        if self.paper_tol > 0 and sg < self.paper_tol:
            self.paper_met = True
            tao.setConvergedReason(PETSc.TAO.Reason.CONVERGED_USER)

    def _nonfinite_message(self, it):
        log.error("energy or gradient became non-finite at iteration %d: likely a degenerate "
                  "(zero-area) triangle or a step that blew up (a line search that does not back "
                  "off, such as -tao_ls_type unit); the last finite state is kept", it)

    def _on_signal(self, signum, frame):
        self._signal = int(signum)

    def solve(self, x0: PETSc.Vec) -> Result:
        """Minimise from ``x0`` (overwritten with the solution).

        SIGINT, SIGTERM and SIGHUP stop the solve at the next iteration on every rank
        (status ``interrupted``); a non-finite energy stops it with status
        ``diverged`` and the last finite state in ``x0``.
        """
        self._t0 = time.perf_counter()
        self._next_log = 0.0
        for h in self.handlers:
            h.start()
        n0 = self.problem.n_evals
        h0, k0 = self.n_hessians, self.n_krylov
        self._it0 = 0
        previous = {s: signal.signal(s, self._on_signal) for s in SIGNALS}
        ran = []
        try:
            for tao, manager in zip(self.stages, self.managers):
                self.tao = tao
                ran.append(manager)
                tao.setSolution(x0)
                if self.shift is not None:
                    self.shift.age = None  # a stage's first Hessian is factored afresh
                with manager.inserted():
                    tao.solve()
                if tao is not self.stages[-1]:
                    if self.status_override or int(tao.getConvergedReason()) <= 0 or self.paper_met:
                        break  # a stage that did not converge, or met the paper's rule, ends the solve
                    self._it0 += tao.getIterationNumber()
                    log.info("stage %s done after %d iterations: switching to %s", tao.getType(),
                             tao.getIterationNumber(), self.stages[-1].getType())
        except PETSc.Error as exc:
            # TAO refuses a non-finite energy at an accepted point (on every rank alike, since
            # the energy is global): that is a divergence.  PETSc 3.18 says "Inf or NaN",
            # 3.25 and later "infinity or NaN".
            if NONFINITE_ERROR.search(str(exc)):
                self.status_override = Status.DIVERGED
                self._nonfinite_message(self.tao.getIterationNumber())
            else:
                # Anything else PETSc raises inside the solve (a viewer option it reads only
                # at the end, a failing sub-solver): keep the state reached and say why.
                self.status_override = Status.STOPPED
                self.petsc_error = petsc_message(exc)
                log.warning("error: PETSc stopped the solve: %s (the state reached is kept)", self.petsc_error)
        finally:
            for s, h in previous.items():
                signal.signal(s, h)
        unused = sorted({key for m in ran for key in (m.unused() or ())})
        if unused:
            log.warning("warning: PETSc options set by petsheet or the scene that no solver read: %s "
                        "(a prefix no object uses, or an option of another solver type)",
                        ", ".join("-" + key for key in unused))
        stray = stray_solver_options()
        if stray:
            log.warning("warning: PETSc options that no solver of petsheet read: %s (petsheet's solvers read "
                        "KSP and PC options under their own prefix: -%sksp_type, -stability_st_ksp_type, ...)",
                        ", ".join("-" + k for k in stray), self._ksp_prefix())
        wall = self.problem.ds.mpi.bcast(time.perf_counter() - self._t0, root=0)
        code = int(self.tao.getConvergedReason())
        f, gnorm, _ = self.tao.getSolutionNorm()
        reason = reason_name(code)
        if code == PETSc.TAO.Reason.CONVERGED_USER and self.paper_met:
            reason = "CONVERGED_PAPER_GTOL"
        status = self.status_override or status_of(code)
        if status is Status.INTERRUPTED:
            reason = "INTERRUPTED_" + signal.Signals(self._signal or signal.SIGTERM).name
        elif self.petsc_error:
            reason = "PETSC_ERROR"
        elif status is Status.DIVERGED and self.status_override:
            reason = "DIVERGED_NONFINITE"
            self._last_good.copy(x0)
        # The paper's measure at the final state, from a fresh gradient (one evaluation,
        # not counted: TAO's gradient vector may hold a trial point's or a projected one).
        f_final = self.problem._evaluate(x0, self.g)
        paper_gsum = self.paper_gradient_sum(x0, self.g) / (self.problem.scene.k * self.problem.scene.a)
        if not math.isfinite(f) or self.petsc_error:  # TAO reports 0, 0 after an error inside its solve
            f = f_final
            gnorm = self.g.norm()
        hist = np.array(self.history, dtype=float).reshape(-1, 4)
        res = Result(status=status, reason=reason, iterations=self._it0 + int(self.tao.getIterationNumber()),
                     n_evals=self.problem.n_evals - n0, wall=wall, energy=float(f),
                     gnorm=float(gnorm), history=hist,
                     n_hessians=self.n_hessians - h0,
                     n_krylov=self.n_krylov - k0, paper_gsum=paper_gsum,
                     unused_options=unused)
        log.info("TAO %s stopped: %s after %d iterations, %d evaluations, %.2f s (E = %.12e, |g| = %.3e, "
                 "paper's sum |dE/dx| = %.3e k a%s)", self.ttype, res.reason, res.iterations, res.n_evals, wall,
                 res.energy, res.gnorm, paper_gsum,
                 f", rule {self.settings.paper_gtol:g} {'met' if paper_gsum < self.settings.paper_gtol else 'not met'}"
                 if self.paper_tol > 0 else "")
        if self.hessian is not None:
            log.info("Newton: %d Hessians (%d assemblies, %.2f s), %d Krylov iterations (%.1f per Hessian)%s",
                     res.n_hessians, self.hessian.n_assemblies, self.hessian.time, res.n_krylov,
                     res.n_krylov / max(res.n_hessians, 1),
                     f", {self.shift.n_factors} preconditioner factorizations (since set-up)"
                     if self.shift is not None else "")
        return res

    def _ksp_prefix(self) -> str:
        """The options prefix of the Newton stage's KSP as the command line spells it, without
        the TAO's own (``tao_bnk_`` when no stage has one)."""
        for tao in self.stages:
            try:
                prefix = tao.getKSP().getOptionsPrefix()
            except (PETSc.Error, AttributeError):
                prefix = None
            if prefix:
                return prefix[len(tao.getOptionsPrefix() or ""):]
        return "tao_bnk_"

    def result_attrs(self, result: Result | None = None) -> dict:
        """The solver's root attributes of a result file: the TAO type and the paper's measure
        (of ``result``; for a checkpoint, the last one the monitor computed, or NaN)."""
        if result is not None:
            gsum = result.paper_gsum
        else:
            ka = self.problem.scene.k * self.problem.scene.a
            gsum = self.paper_history[-1][1] / ka if self.paper_history else math.nan
        return {"tao_type": self.ttype, "paper_gradient_sum": float(gsum),
                "paper_gtol": float(self.settings.paper_gtol)}

    def destroy(self):
        for tao in self.stages:
            tao.destroy()
        if self.hessian is not None:
            if self.pmat.handle != self.hessian.mat.handle:
                self.pmat.destroy()
            self.hessian.destroy()
